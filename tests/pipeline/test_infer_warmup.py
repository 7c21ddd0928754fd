"""The network's first pass run beside the set-up of `aramvs infer` (aramvs.pipeline._infer_warmup)."""
from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from aramvs.errors import ConfigError
from aramvs.pipeline._infer_io import Prefetcher
from aramvs.pipeline._infer_warmup import WarmUp


class TestWarmUp:
    def test_runs_on_another_thread_and_lowers_the_switch_interval_meanwhile(self):
        before = sys.getswitchinterval()
        seen = {}
        go = threading.Event()

        def run():
            seen["thread"] = threading.current_thread().name
            seen["interval"] = sys.getswitchinterval()
            go.wait(5)

        w = WarmUp(run, switch_interval=1e-4)
        w.start()
        time.sleep(0.05)
        go.set()
        assert w.wait() >= 0 and w.error is None and w.seconds >= 0.04
        assert seen == {"thread": "aramvs-warmup", "interval": pytest.approx(1e-4)}
        assert sys.getswitchinterval() == before
        assert w.wait() == 0.0  # once

    def test_errors_are_kept_not_raised(self):
        w = WarmUp(lambda: 1 / 0)
        w.start()
        w.wait()
        assert isinstance(w.error, ZeroDivisionError)
        with pytest.raises(RuntimeError, match="already started"):
            w.start()

    def test_wait_without_start(self):
        assert WarmUp(lambda: None).wait() == 0.0


class TestPrefetcherStart:
    def test_start_reads_before_the_iteration(self):
        started = []
        p = Prefetcher(lambda i: started.append(i) or i, range(5), depth=2, workers=1)
        try:
            p.start()
            deadline = time.time() + 5
            while len(started) < 3 and time.time() < deadline:
                time.sleep(0.01)
            assert started == [0, 1, 2]  # depth + 1 ahead, before anything was asked for
            assert [i for i, _ in p] == [0, 1, 2, 3, 4]
        finally:
            p.close()


def test_stand_in_has_the_items_shapes_and_geometry(scene):
    from aramvs.pipeline.infer import InferConfig, _open_scene

    ds = _open_scene(Path(scene), Path(scene).parent / "o", InferConfig(num_src=2))
    for i in (0, 3):
        real, stand = ds[i], ds.stand_in(i)
        assert stand["images"].shape == real["images"].shape and not stand["images"].any()
        for k in ("intrinsics", "extrinsics", "depth_range"):
            torch.testing.assert_close(stand[k], real[k])


def _maps(out: Path) -> dict[str, np.ndarray]:
    from aramvs.data.pfm import read_pfm

    return {str(p.relative_to(out)): read_pfm(p) for p in sorted(out.rglob("*.pfm"))}


class TestInferWarmUp:
    def _run(self, scene, ckpt, out, **kw):
        from aramvs.checkpoint import build_model, load_checkpoint
        from aramvs.pipeline.infer import InferConfig, infer_scene

        model = build_model(load_checkpoint(ckpt), backend="torch").eval()
        t: dict = {}
        infer_scene(scene, model, out, InferConfig(num_src=2, previews=False, io_threads=2, **kw), progress=False,
                    timings=t)
        return t

    def test_same_maps_with_and_without(self, scene, ckpt, tmp_path):
        t_off = self._run(scene, ckpt, tmp_path / "off", warmup=False)
        t_on = self._run(scene, ckpt, tmp_path / "on", warmup=True)
        assert "warmup_wait" not in t_off and t_on["warmup_wait"] >= 0
        a, b = _maps(tmp_path / "off"), _maps(tmp_path / "on")
        assert len(a) == 12 and a.keys() == b.keys()
        assert all(np.array_equal(a[k], b[k]) for k in a)
        from aramvs.cli.infer import timing_line

        assert "waiting for the warm-up" in timing_line(t_on)

    def test_a_failing_warm_up_changes_nothing(self, scene, ckpt, tmp_path, monkeypatch):
        from aramvs.data.datasets import SceneDataset

        def broken(self, index):
            raise OSError("stand-in failed (test)")

        monkeypatch.setattr(SceneDataset, "stand_in", broken)
        self._run(scene, ckpt, tmp_path / "on", warmup=True)
        assert len(_maps(tmp_path / "on")) == 12

    def test_bad_setting(self):
        from aramvs.pipeline.infer import InferConfig

        with pytest.raises(ConfigError, match="warmup"):
            InferConfig(warmup="yes")
