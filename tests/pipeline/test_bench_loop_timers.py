"""bench/loop_timers.py: `aramvs infer` with timers around its main thread's calls."""
from __future__ import annotations

import json

import torch

from aramvs.pipeline import infer
from bench import loop_timers


class TestLoopTimers:
    def test_rows_per_phase_and_everything_put_back(self, scene, ckpt, tmp_path, capsys):
        before = (torch.empty, torch.Tensor.copy_, infer.launch_view, torch.cuda.Event.__new__)
        rec = tmp_path / "timers.json"
        rc = loop_timers.main(["--json", str(rec), "--", "infer", str(scene), "--checkpoint", str(ckpt),
                               "--out", str(tmp_path / "o"), "--num-src", "2", "--views", "0-3", "--no-progress",
                               "--backend", "torch"])
        assert rc == 0
        printed = capsys.readouterr().out
        assert "end to end" in printed and "main thread, wrapped calls (2 warm views" in printed
        d = json.loads(rec.read_text())
        rows = {(r["phase"], r["call"]): r for r in d["rows"]}
        # one launch in each of the first two phases, the other two views warm
        assert rows[("view 0", "launch_view")]["calls"] == 1 and rows[("view 1", "launch_view")]["calls"] == 1
        warm = rows[("warm", "launch_view")]
        assert warm["calls"] == 2 and warm["ms_per_warm_view"] > 0
        assert warm["median_ms"] <= warm["max_ms"] and ("setup", "open_scene") in rows
        # the wrappers are gone again: torch and the pipeline are as they were
        assert (torch.empty, torch.Tensor.copy_, infer.launch_view, torch.cuda.Event.__new__) == before
        assert "copy_" not in torch.Tensor.__dict__ and not loop_timers._times

    def test_usage(self, capsys):
        assert loop_timers.main(["--json", "x"]) == 2
        assert "loop_timers" in capsys.readouterr().err

    def test_which_names_the_imported_pipeline(self, capsys):
        from aramvs.pipeline import _infer_graph, infer

        assert loop_timers.main(["--which"]) == 0
        out = capsys.readouterr().out
        assert infer.__file__ in out and _infer_graph.__file__ in out
