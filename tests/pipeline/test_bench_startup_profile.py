"""bench/startup_profile.py: the one-time costs of `aramvs infer`, step by step (CPU run)."""
from __future__ import annotations

import json

from bench.startup_profile import main


class TestStartupProfile:
    def test_steps_views_and_record(self, scene, tmp_path, capsys):
        out = tmp_path / "startup.json"
        assert main([str(scene), "--device", "cpu", "--amp", "off", "--max-size", "128", "--num-src", "2",
                     "--views", "2", "--backend", "torch", "--json", str(out)]) == 0
        printed = capsys.readouterr().out
        assert "| scene opened |" in printed and "host queueing the pass ms" in printed
        rec = json.loads(out.read_text())
        whats = [r["what"] for r in rec["rows"]]
        assert "import torch" in whats and any(w.startswith("view 0: network") for w in whats)
        assert [v["view"] for v in rec["views"]] == [0, 1]
        # on the CPU the pass has finished when it returns: the host's time is the device's
        assert all(v["host_queue_ms"] == v["device_ms"] > 0 for v in rec["views"])
        assert rec["sync_points"] is None  # --sync-debug is for CUDA

    def test_first_view_on_a_thread_first(self, scene, tmp_path):
        out = tmp_path / "startup.json"
        assert main([str(scene), "--device", "cpu", "--amp", "off", "--max-size", "128", "--num-src", "2",
                     "--views", "2", "--backend", "torch", "--first-on-thread", "--json", str(out)]) == 0
        rows = json.loads(out.read_text())["rows"]
        whats = [r["what"] for r in rows]
        k = whats.index("view 0 on a thread of its own first: network")
        assert rows[k]["s"] > 0
        # the main thread's first view comes after it and computes its features itself
        assert k < whats.index("view 0: read") and any(w.startswith("view 0: network (3 features") for w in whats)

    def test_torch_profile_of_the_first_view(self, scene, tmp_path, capsys):
        out = tmp_path / "startup.json"
        assert main([str(scene), "--device", "cpu", "--amp", "off", "--max-size", "128", "--num-src", "2",
                     "--views", "2", "--backend", "torch", "--torch-profile", "--json", str(out)]) == 0
        assert "torch.profiler over the first view (by own host time)" in capsys.readouterr().out
        table = json.loads(out.read_text())["torch_profile"]
        # the first view's operators by their own time
        assert "Self CPU time total" in table and table.count("aten::") >= 10
