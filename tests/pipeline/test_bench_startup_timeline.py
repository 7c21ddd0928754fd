"""bench/startup_timeline.py: `aramvs infer`'s start-up steps of every thread on one clock."""
from __future__ import annotations

import json

import torch

from aramvs.data import images
from aramvs.kernels import _launch
from aramvs.pipeline import _infer_read, infer
from bench import startup_timeline


class TestStartupTimeline:
    def test_steps_of_every_thread_until_the_views_shown(self, scene, ckpt, tmp_path, capsys):
        before = (infer.infer_scene, infer.launch_view, infer.move_module, _infer_read.load_item,
                  images.read_resized, torch.empty, _launch.preload)
        rec = tmp_path / "timeline.json"
        rc = startup_timeline.main(["--views-shown", "2", "--json", str(rec), "--", "infer", str(scene),
                                    "--checkpoint", str(ckpt), "--out", str(tmp_path / "o"), "--num-src", "2",
                                    "--views", "0-3", "--no-progress", "--backend", "torch", "--io-threads", "2"])
        assert rc == 0
        printed = capsys.readouterr().out
        assert "start-up timeline, ms from infer_scene's call, up to the launch of view 1" in printed
        d = json.loads(rec.read_text())
        steps = d["steps"]
        names = [s["step"] for s in steps]
        # the clock starts at infer_scene's call; its steps follow in the order the code takes them
        assert steps[0]["step"] == "infer_scene" and steps[0]["start_ms"] == 0.0
        assert names.index("open_scene") < names.index("start_reader") < names.index("the model's move (move_module)") \
            < names.index("launch_view (queue a view)")
        # the reads ran on the reading threads, the images decoded there or on the decoders
        reads = [s for s in steps if s["step"] == "read: an item (load_item)"]
        assert reads and all(s["thread"].startswith("aramvs-read") for s in reads)
        assert any(s["step"] == "decode: one image read and resized" for s in steps)
        # recorded up to the second launch: two launches, none after
        launches = [s for s in steps if s["step"] == "launch_view (queue a view)"]
        assert len(launches) == 2 and all(s["start_ms"] <= d["until_ms"] for s in steps)
        assert all(0 <= s["ms"] and s["start_ms"] <= s["end_ms"] for s in steps)
        assert d["ticker"] and all(r["ticks"] > 0 and r["late_max_ms"] >= r["late_mean_ms"] for r in d["ticker"])
        # everything put back
        assert (infer.infer_scene, infer.launch_view, infer.move_module, _infer_read.load_item,
                images.read_resized, torch.empty, _launch.preload) == before
        assert "pin_memory" not in torch.Tensor.__dict__ and not startup_timeline._events

    def test_usage(self, capsys):
        assert startup_timeline.main(["--json", "x"]) == 2
        assert "startup_timeline" in capsys.readouterr().err
