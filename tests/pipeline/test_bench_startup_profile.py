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
