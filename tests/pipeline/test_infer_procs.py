"""Writer processes of `aramvs infer` and the shared memory their arrays travel in
(aramvs.pipeline._infer_procs)."""
from __future__ import annotations

import multiprocessing
import os
import pickle
import time
from functools import partial
from multiprocessing.shared_memory import SharedMemory
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from aramvs.errors import ConfigError
from aramvs.pipeline import _infer_procs
from aramvs.pipeline._infer_io import WriteError, Writer
from aramvs.pipeline._infer_outputs import view_arrays, view_writes, write_maps, write_view
from aramvs.pipeline._infer_procs import SharedArrays, SharedBlocks, WriterProcesses

from _pipelinefixtures import output_files as _files

def _gone(before=frozenset(), timeout=30.0) -> bool:
    """Whether the child processes beyond ``before`` have exited within ``timeout`` s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if set(multiprocessing.active_children()) <= set(before):
            return True
        time.sleep(0.05)
    return False


SHAPES = {"depth": ((5, 7), np.float32), "image": ((5, 7, 3), np.uint8)}


@pytest.fixture(scope="class")
def procs():
    """Two writer processes for a class's tests."""
    p = WriterProcesses(2, views=4)
    yield p
    p.close()


class TestSharedBlocks:
    def test_arrays_are_writable_aligned_and_hold_the_small_ones(self):
        blocks = SharedBlocks(1 << 20)
        try:
            a = blocks.arrays(SHAPES, {"K": np.eye(3)})
            assert isinstance(a, SharedArrays) and set(a) == {"K", "depth", "image"} and len(a) == 3
            a["depth"][:] = np.arange(35, dtype=np.float32).reshape(5, 7)
            a["image"][:] = 7
            assert a["depth"].dtype == np.float32 and a["depth"].shape == (5, 7) and a["depth"][4, 6] == 34
            assert a["image"].shape == (5, 7, 3) and (a["image"] == 7).all()
            assert a["image"].ctypes.data % _infer_procs.ALIGN == 0 and a["depth"].ctypes.data % _infer_procs.ALIGN == 0
            np.testing.assert_array_equal(a["K"], np.eye(3))
        finally:
            blocks.close()

    def test_pickled_it_is_the_name_and_layout_and_maps_the_same_memory(self):
        blocks = SharedBlocks(1 << 20)
        try:
            a = blocks.arrays(SHAPES, {"K": np.eye(3)})
            a["depth"][:] = 3.5
            raw = pickle.dumps(a)
            assert len(raw) < 1000  # not the arrays' bytes
            b = pickle.loads(raw)
            np.testing.assert_array_equal(b["depth"], a["depth"])
            a["depth"][0, 0] = -1.0
            assert b["depth"][0, 0] == -1.0  # one memory
        finally:
            blocks.close()

    def test_a_released_block_is_used_again(self):
        blocks = SharedBlocks(1 << 20)
        try:
            a = blocks.arrays(SHAPES, {})
            b = blocks.arrays(SHAPES, {})
            assert a.block is not b.block and blocks.nbytes == a.block.size + b.block.size
            blocks.release(a)
            blocks.release(a)  # twice: still one free block
            c = blocks.arrays(SHAPES, {})
            assert c.block is a.block
            d = blocks.arrays(SHAPES, {})
            assert d.block not in (a.block, b.block)
            blocks.release({"depth": np.zeros(3)})  # not a block's: ignored
        finally:
            blocks.close()

    def test_none_beyond_the_limit_or_the_free_space(self, monkeypatch):
        blocks = SharedBlocks(1 << 20)
        try:
            _, need = _infer_procs._layout(SHAPES)
            small = SharedBlocks(need)
            assert small.arrays(SHAPES, {}) is not None and small.arrays(SHAPES, {}) is None
            assert small.fallbacks == 1
            small.close()
            monkeypatch.setattr(_infer_procs, "shared_memory_free", lambda path=_infer_procs.SHM_DIR: 1 << 20)
            assert blocks.arrays(SHAPES, {}) is None and blocks.fallbacks == 1  # the reserve is kept
        finally:
            blocks.close()

    def test_close_removes_the_blocks(self):
        blocks = SharedBlocks(1 << 20)
        name = blocks.arrays(SHAPES, {}).block.name
        blocks.close()
        with pytest.raises(FileNotFoundError):
            SharedMemory(name=name)
        assert blocks.nbytes == 0


class TestViewArrays:
    def test_copies_into_the_allocator_the_same_arrays(self):
        item = {"intrinsics": torch.eye(3)[None].repeat(2, 1, 1), "reference_image": np.full((4, 6, 3), 9, np.uint8)}
        plan = SimpleNamespace(valid_window=(slice(1, 5), slice(2, 8)))
        maps = {"depth": torch.arange(48.0).reshape(6, 8), "confidence": torch.rand(6, 8)}
        plain = view_arrays(item, plan, maps)
        blocks = SharedBlocks(1 << 20)
        try:
            shared = view_arrays(item, plan, maps, alloc=blocks.arrays)
            assert isinstance(shared, SharedArrays)
            for key in ("depth", "confidence", "image", "K"):
                np.testing.assert_array_equal(shared[key], plain[key])
            assert shared["K"][0, 2] == -2 and shared["K"][1, 2] == -1
            maps["depth"].zero_()  # copies, not views of the maps
            assert shared["depth"][0, 0] == 10
            blocks.limit_bytes = 0
            assert isinstance(view_arrays(item, plan, maps, alloc=blocks.arrays), dict)  # no block: new arrays
        finally:
            blocks.close()


def _arrays(rng, h=24, w=32):
    depth = (500 + 50 * rng.random((h, w))).astype(np.float32)
    depth[:3] = 0
    return {"depth": depth, "confidence": rng.random((h, w)).astype(np.float32), "K": np.eye(3) * 30,
            "image": (rng.random((h, w, 3)) * 255).astype(np.uint8)}


def _folders(root):
    for sub in ("depth_est", "confidence", "cams", "images"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    return root


CAM = SimpleNamespace(E=np.eye(4), depth_min=425.0, depth_max=935.0, depth_interval=2.5, num_planes=192)
CONFIG = SimpleNamespace(previews=True)


class TestWriterProcesses:
    def test_they_start_at_once_without_torch(self, procs):
        pids = set(procs.ready(timeout=120))
        assert len(multiprocessing.active_children()) == 2  # both started, before any job
        assert pids and os.getpid() not in pids
        loaded = procs.executor.submit(partial(eval, "'torch' in __import__('sys').modules")).result(timeout=60)
        assert loaded is False

    def test_the_same_files_as_the_threads(self, procs, tmp_path):
        rng = np.random.default_rng(0)
        views = {v: _arrays(rng) for v in range(5)}
        for v, arrays in views.items():
            write_view(_folders(tmp_path / "threads"), v, arrays, CAM, CONFIG)
        out = _folders(tmp_path / "procs")
        w = Writer(0, depth=3, processes=procs)
        done = []
        for v, arrays in views.items():
            shared = view_arrays({"intrinsics": torch.from_numpy(arrays["K"][None]), "reference_image": arrays["image"]},
                                 SimpleNamespace(valid_window=(slice(0, 24), slice(0, 32))),
                                 {k: torch.from_numpy(arrays[k]) for k in ("depth", "confidence")}, alloc=w.arrays)
            assert isinstance(shared, SharedArrays)
            first, last = view_writes(out, v, shared, CAM, CONFIG)
            w.submit(v, last, partial(done.append, v), before=first, arrays=shared)
        w.finish()
        w.close()
        assert done == list(range(5))
        a, b = _files(tmp_path / "threads"), _files(out)
        assert len(a) == 30 and a.keys() == b.keys() and all(a[k] == b[k] for k in a)
        assert 1 <= len(procs.blocks._all) <= procs.views + 1  # blocks used again

    def test_an_os_error_in_a_process_names_the_view_and_file(self, procs, tmp_path):
        (tmp_path / "file").write_text("not a folder")
        arrays = _arrays(np.random.default_rng(1))
        w = Writer(0, depth=2, processes=procs)
        w.submit(0, partial(write_maps, tmp_path / "ok.pfm", tmp_path / "ok_c.pfm", arrays), lambda: None)
        w.submit(4, partial(write_maps, tmp_path / "file" / "d.pfm", tmp_path / "file" / "c.pfm", arrays),
                 lambda: None)
        with pytest.raises(WriteError, match=r"view 4: .*file") as e:
            w.finish()
        w.close()
        assert e.value.view == 4 and isinstance(e.value.__cause__, OSError)
        assert (tmp_path / "ok.pfm").is_file()

    def test_a_process_that_dies_is_a_write_error_of_its_view(self, tmp_path):
        before = set(multiprocessing.active_children())
        p = WriterProcesses(1, views=2)
        try:
            w = Writer(0, depth=2, processes=p)
            w.submit(7, partial(os._exit, 3), lambda: None)
            with pytest.raises(WriteError, match="view 7") as e:
                w.finish()
            assert "terminated" in str(e.value) or "abruptly" in str(e.value)
            w.close()
        finally:
            p.close()
        assert _gone(before)

    def test_bad_count(self):
        with pytest.raises(ValueError, match="processes"):
            WriterProcesses(0, views=2)


ARGS = ["--num-src", "2", "--no-progress", "--device", "cpu"]


class TestInferWriteProcesses:
    def test_same_files_as_the_threads_and_nothing_left(self, scene, ckpt, tmp_path):
        from aramvs.checkpoint import build_model, load_checkpoint
        from aramvs.pipeline.infer import InferConfig, infer_scene

        model = build_model(load_checkpoint(ckpt), backend="torch").eval()
        t: dict = {}
        infer_scene(scene, model, tmp_path / "procs", InferConfig(num_src=2, io_threads=2, write_processes=2),
                    progress=False, timings=t)
        infer_scene(scene, model, tmp_path / "threads", InferConfig(num_src=2, io_threads=2, write_processes=0),
                    progress=False)
        a, b = _files(tmp_path / "threads"), _files(tmp_path / "procs")
        assert len([k for k in a if k.endswith(".pfm")]) == 12
        assert a.keys() == b.keys() and all(a[k] == b[k] for k in a)
        assert len((tmp_path / "procs" / "infer_log.jsonl").read_text().splitlines()) == 6
        assert t["setup_writers"] >= 0 and t["setup_writers"] <= t["setup"]
        assert _gone()
        assert not list((tmp_path / "procs").rglob("*.tmp*"))

    def test_short_shared_memory_sends_the_arrays_pickled(self, scene, ckpt, tmp_path, monkeypatch):
        from aramvs.checkpoint import build_model, load_checkpoint
        from aramvs.pipeline.infer import InferConfig, infer_scene

        monkeypatch.setattr(_infer_procs, "shared_memory_free", lambda path=_infer_procs.SHM_DIR: 0)
        model = build_model(load_checkpoint(ckpt), backend="torch").eval()
        infer_scene(scene, model, tmp_path / "procs", InferConfig(num_src=2, io_threads=1, write_processes=1,
                                                                  views=(0, 1)), progress=False)
        infer_scene(scene, model, tmp_path / "plain", InferConfig(num_src=2, io_threads=0, views=(0, 1)),
                    progress=False)
        a, b = _files(tmp_path / "plain"), _files(tmp_path / "procs")
        assert len(a) > 8 and a.keys() == b.keys() and all(a[k] == b[k] for k in a)

    def test_an_early_error_stops_the_processes(self, scene, ckpt):
        from aramvs.checkpoint import build_model, load_checkpoint
        from aramvs.pipeline.infer import InferConfig, infer_scene

        model = build_model(load_checkpoint(ckpt), backend="torch").eval()
        with pytest.raises(ConfigError, match="must not be the scene folder"):
            infer_scene(scene, model, scene, InferConfig(num_src=2, io_threads=2, write_processes=2), progress=False)
        assert _gone()

    def test_no_processes_without_io_threads(self):
        from aramvs.pipeline.infer import InferConfig, _writer_processes

        assert _writer_processes(InferConfig(io_threads=0, write_processes=4), torch.device("cpu"), 0) is None
        assert _writer_processes(InferConfig(write_processes=0), torch.device("cuda"), 8) is None

    def test_threads_by_default(self):
        from aramvs.pipeline.infer import InferConfig

        assert InferConfig().write_processes == 0

    @pytest.mark.parametrize("bad", [-1, 1.5, True])
    def test_bad_write_processes(self, bad):
        from aramvs.pipeline.infer import InferConfig

        with pytest.raises(ConfigError, match="write_processes"):
            InferConfig(write_processes=bad)
        with pytest.raises(ConfigError, match="write_processes"):
            InferConfig(write_processes=None)

    def test_the_cli_flag(self, scene, ckpt, tmp_path):
        from aramvs.cli.main import main as cli

        assert cli(["infer", str(scene), "--checkpoint", str(ckpt), "--out", str(tmp_path / "o"), "--views", "0",
                    "--io-threads", "1", "--write-processes", "1", *ARGS]) == 0
        assert (tmp_path / "o" / "depth_est" / "00000000.pfm").is_file()
        assert _gone()
