"""bench/profile_loop.py: `aramvs infer` with its main thread under cProfile."""
from __future__ import annotations

import json

from bench.profile_loop import main


class TestProfileLoop:
    def test_tables_after_the_commands_output(self, scene, ckpt, tmp_path, capsys):
        rec = tmp_path / "loop.json"
        rc = main(["--top", "5", "--json", str(rec), "--", "infer", str(scene), "--checkpoint", str(ckpt),
                   "--out", str(tmp_path / "o"), "--num-src", "2", "--views", "0,1", "--no-progress",
                   "--backend", "torch"])
        assert rc == 0
        printed = capsys.readouterr().out
        assert "end to end" in printed and "main thread, top 5 by own time" in printed
        d = json.loads(rec.read_text())
        assert d["exit"] == 0 and len(d["own"]) == 5 and len(d["cumulative"]) == 5
        # the command's whole run is under the profiler: infer_scene is among the largest cumulative
        assert any("infer_scene" in r["function"] for r in d["cumulative"])
        assert all(r["own_s"] <= r["cumulative_s"] + 1e-9 for r in d["own"])

    def test_usage(self, capsys):
        assert main(["--top", "3"]) == 2
        assert "profile_loop" in capsys.readouterr().err
