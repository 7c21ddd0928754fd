"""Reading ahead and writing behind in `aramvs infer` (aramvs.pipeline._infer_io)."""
from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from aramvs.cli.main import main as cli
from aramvs.errors import AramvsError, ConfigError
from aramvs.pipeline._infer_io import ImageCache, Prefetcher, WriteError, Writer

from _pipelinefixtures import output_files as _files


class TestImageCache:
    def test_reads_each_path_once_while_it_fits(self):
        reads = []

        def read(path):
            reads.append(path)
            return np.full((2, 2, 3), len(reads), np.float32)

        c = ImageCache(read, capacity=2)
        a = c("a")
        assert c("a") is a and c("b") is not a
        assert c("a") is a  # "a" used last: "b" is the one to go
        c("c")
        assert reads == ["a", "b", "c"] and (c.hits, c.misses) == (2, 3)
        c("b")
        assert reads[-1] == "b" and c.misses == 4
        with pytest.raises(ValueError):
            a[0, 0, 0] = 5  # shared, so read-only

    def test_an_error_is_not_cached(self):
        calls = []

        def read(path):
            calls.append(path)
            raise OSError("gone")

        c = ImageCache(read, capacity=4)
        for _ in range(2):
            with pytest.raises(OSError):
                c("x")
        assert calls == ["x", "x"]

    def test_threads_get_the_right_images(self):
        c = ImageCache(lambda p: np.full((4, 4, 3), float(p), np.float32), capacity=5)
        bad = []

        def worker(seed):
            g = np.random.default_rng(seed)
            for p in g.integers(0, 12, 300):
                if c(str(p))[0, 0, 0] != p:
                    bad.append(p)

        ts = [threading.Thread(target=worker, args=(s,)) for s in range(4)]
        [t.start() for t in ts]
        [t.join() for t in ts]
        assert not bad and c.hits + c.misses == 1200

    def test_an_image_being_read_is_waited_for_not_read_again(self):
        reads, started, release = [], threading.Event(), threading.Event()

        def read(path):
            reads.append(path)
            started.set()
            release.wait(5)
            return np.zeros((2, 2, 3), np.float32)

        c = ImageCache(read, capacity=4)
        got = []
        first = threading.Thread(target=lambda: got.append(c("a")))
        first.start()
        assert started.wait(5)
        second = threading.Thread(target=lambda: got.append(c("a")))
        second.start()
        time.sleep(0.05)  # the second caller is now waiting on the first one's read
        release.set()
        first.join(5)
        second.join(5)
        assert reads == ["a"] and len(got) == 2 and got[0] is got[1]
        assert (c.hits, c.misses) == (1, 1)

    def test_waiters_get_the_readers_error(self):
        started, release = threading.Event(), threading.Event()

        def read(path):
            started.set()
            release.wait(5)
            raise OSError(f"{path}: unreadable")

        c = ImageCache(read, capacity=4)
        errors = []

        def call():
            try:
                c("x")
            except OSError as e:
                errors.append(str(e))

        ts = [threading.Thread(target=call)]
        ts[0].start()
        assert started.wait(5)
        ts.append(threading.Thread(target=call))
        ts[1].start()
        time.sleep(0.05)
        release.set()
        [t.join(5) for t in ts]
        assert errors == ["x: unreadable", "x: unreadable"]


    def test_prefetch_decodes_side_by_side_once(self):
        started, release = threading.Barrier(3, timeout=5), threading.Event()
        reads = []

        def read(path):
            reads.append(path)
            started.wait()  # all three reads run at once, or this times out
            release.wait(5)
            return np.full((2, 2, 3), ord(path), np.float32)

        c = ImageCache(read, capacity=8)
        c.start_decoders(3)
        c.prefetch(["a", "b", "c"])
        release.set()
        assert [c(p)[0, 0, 0] for p in ("a", "b", "c")] == [97.0, 98.0, 99.0]
        c.prefetch(["a", "b"])  # cached: not read again
        c.close()
        assert sorted(reads) == ["a", "b", "c"] and c.misses == 3

    def test_prefetch_without_decoders_reads_nothing(self):
        reads = []
        c = ImageCache(lambda p: reads.append(p) or np.zeros((1, 1, 3), np.float32), capacity=4)
        c.prefetch(["a"])
        assert reads == []
        c("a")
        assert reads == ["a"]

    def test_a_failed_prefetch_is_raised_by_the_later_read(self):
        calls = []

        def read(path):
            calls.append(path)
            raise OSError(f"{path}: unreadable")

        c = ImageCache(read, capacity=4)
        c.start_decoders(2)
        c.prefetch(["x"])
        c.close()  # the prefetch has run (and failed) by now
        with pytest.raises(OSError, match="x: unreadable"):
            c("x")
        assert calls == ["x", "x"]


class TestPrefetcher:
    @pytest.mark.parametrize("depth", [0, 1, 3])
    def test_yields_every_index_in_order(self, depth):
        p = Prefetcher(lambda i: {"i": i}, [4, 2, 7, 1], depth)
        assert [(i, item["i"]) for i, item in p] == [(4, 4), (2, 2), (7, 7), (1, 1)]
        p.close()

    def test_loads_ahead_on_another_thread(self):
        seen = []
        main = threading.get_ident()

        def load(i):
            seen.append((i, threading.get_ident() != main))
            return i

        p = Prefetcher(load, range(5), depth=2)
        it = iter(p)
        assert next(it) == (0, 0)
        deadline = time.time() + 5
        while len(seen) < 3 and time.time() < deadline:
            time.sleep(0.01)
        assert [i for i, _ in seen][:3] == [0, 1, 2]  # two read ahead of the one in use
        assert all(other for _, other in seen)
        assert [i for i, _ in it] == [1, 2, 3, 4]
        p.close()

    def test_start_reads_before_the_iteration(self):
        started = threading.Event()
        seen = []

        def load(i):
            seen.append(i)
            started.set()
            return i

        p = Prefetcher(load, range(5), depth=1)
        p.start()
        assert started.wait(5)  # no iteration yet
        assert [i for i, _ in p] == [0, 1, 2, 3, 4]  # nothing read twice or skipped
        assert sorted(seen) == [0, 1, 2, 3, 4]
        p.close()

    def test_start_without_threads_reads_nothing(self):
        seen = []
        p = Prefetcher(lambda i: seen.append(i) or i, range(3), depth=0)
        p.start()
        assert seen == []
        assert [i for i, _ in p] == [0, 1, 2]
        p.close()

    def test_several_workers_load_at_once_and_yield_in_order(self):
        inside, most, lock = [0], [0], threading.Lock()

        def load(i):
            with lock:
                inside[0] += 1
                most[0] = max(most[0], inside[0])
            time.sleep(0.02 * (3 - i % 3))  # later items may finish first
            with lock:
                inside[0] -= 1
            return i

        p = Prefetcher(load, range(9), depth=3, workers=3)
        assert [i for i, _ in p] == list(range(9))
        p.close()
        assert most[0] >= 2  # loads overlapped

    def test_a_read_error_surfaces_at_its_own_item(self):
        def load(i):
            if i == 2:
                raise ValueError("view 2 is broken")
            return i

        got = []
        p = Prefetcher(load, range(5), depth=2)
        with pytest.raises(ValueError, match="view 2 is broken"):
            for i, _ in p:
                got.append(i)
        p.close()
        assert got == [0, 1]

    def test_close_stops_early(self):
        loaded = []
        p = Prefetcher(lambda i: loaded.append(i) or i, range(100), depth=2)
        for i, _ in p:
            if i == 1:
                break
        p.close()
        assert len(loaded) <= 5


class TestWriter:
    @pytest.mark.parametrize("threads", [0, 1, 3])
    def test_jobs_run_and_finish_in_submission_order(self, threads):
        written, finished = [], []
        w = Writer(threads, depth=2)
        for v in range(8):
            w.submit(v, lambda v=v: (time.sleep(0.01 * (v % 3)), written.append(v)), lambda v=v: finished.append(v))
        w.finish()
        w.close()
        assert sorted(written) == list(range(8))
        assert finished == list(range(8))  # done callbacks in order, whatever order the writes ended

    def test_pending_writes_are_bounded(self):
        gate = threading.Event()
        running = []
        w = Writer(1, depth=2)
        t = threading.Thread(target=lambda: [w.submit(v, lambda v=v: (running.append(v), gate.wait(5)), lambda: None)
                                             for v in range(5)])
        t.start()
        time.sleep(0.3)
        assert t.is_alive()  # the third submit waits for a free slot
        gate.set()
        t.join(5)
        w.finish()
        w.close()
        assert running == [0, 1, 2, 3, 4]

    @pytest.mark.parametrize("threads", [0, 2])
    def test_an_os_error_names_the_view(self, threads):
        def job(v):
            if v == 3:
                raise OSError(28, "No space left on device", "out/depth_est/00000003.pfm")

        done = []
        w = Writer(threads, depth=2)
        with pytest.raises(WriteError, match=r"view 3: .*No space left on device.*00000003\.pfm") as e:
            for v in range(6):
                w.submit(v, lambda v=v: job(v), lambda v=v: done.append(v))
            w.finish()
        w.close()
        assert isinstance(e.value, AramvsError) and e.value.view == 3
        assert done == [0, 1, 2]

    @pytest.mark.parametrize("threads", [0, 1, 3])
    def test_the_parts_before_the_job(self, threads):
        """A view's parts run (side by side with threads), its job after all of them."""
        log, lock = [], threading.Lock()

        def part(v, k):
            time.sleep(0.02 * ((v + k) % 3))
            with lock:
                log.append((v, "part", k))

        def job(v):
            with lock:
                assert {k for (u, what, k) in log if u == v and what == "part"} == {0, 1, 2}
                log.append((v, "job", None))

        finished = []
        w = Writer(threads, depth=2)
        for v in range(6):
            w.submit(v, lambda v=v: job(v), lambda v=v: finished.append(v),
                     before=tuple(lambda v=v, k=k: part(v, k) for k in range(3)))
        w.finish()
        w.close()
        assert finished == list(range(6)) and sum(what == "job" for _, what, _ in log) == 6
        if threads == 0:  # in the calling thread: in order
            assert log[:4] == [(0, "part", 0), (0, "part", 1), (0, "part", 2), (0, "job", None)]

    def test_parts_run_side_by_side(self):
        barrier = threading.Barrier(3, timeout=5)  # passes only if three parts run at once
        w = Writer(3, depth=2)
        done = []
        w.submit(0, lambda: done.append("job"), lambda: done.append("logged"),
                 before=tuple(barrier.wait for _ in range(3)))
        w.finish()
        w.close()
        assert done == ["job", "logged"]

    @pytest.mark.parametrize("threads", [0, 2])
    def test_a_failed_part_skips_the_job_and_names_the_view(self, threads):
        ran = []

        def bad():
            raise OSError(13, "Permission denied", "out/depth_est/00000001.png")

        w = Writer(threads, depth=2)
        with pytest.raises(WriteError, match=r"view 1: .*Permission denied.*00000001\.png"):
            w.submit(0, lambda: ran.append(0), lambda: None, before=(lambda: None,))
            w.submit(1, lambda: ran.append(1), lambda: None, before=(lambda: None, bad))
            w.finish()
        w.close()
        assert ran == [0]

    def test_close_runs_the_queued_views_to_their_end(self):
        """Closed after another error (finish never called), a queued view's job still runs
        after its parts: the views before the error are complete on disk."""
        gate = threading.Event()
        ran = []
        w = Writer(2, depth=4)
        w.submit(0, lambda: ran.append("job 0"), lambda: None, before=(lambda: gate.wait(5), lambda: None))
        threading.Timer(0.2, gate.set).start()
        w.close()
        assert ran == ["job 0"]

    def test_other_errors_pass_unchanged(self):
        w = Writer(1, depth=1)
        w.submit(0, lambda: 1 / 0, lambda: None)
        with pytest.raises(ZeroDivisionError):
            w.finish()
        w.close()


# ---- through infer_scene and the CLI ---------------------------------------------------------

ARGS = ["--num-src", "2", "--no-progress", "--device", "cpu"]


class TestInferIOThreads:
    def test_same_files_with_and_without_threads(self, scene, ckpt, tmp_path, capsys):
        outs = {}
        for n in (0, 3):
            outs[n] = tmp_path / f"io{n}"
            assert cli(["infer", str(scene), "--checkpoint", str(ckpt), "--out", str(outs[n]),
                        "--io-threads", str(n), *ARGS]) == 0
            printed = capsys.readouterr().out
            assert "end to end" in printed and "ms a view" in printed and "waiting for writes" in printed
        a, b = _files(outs[0]), _files(outs[3])
        assert len([k for k in a if k.endswith(".pfm")]) == 12
        assert a.keys() == b.keys() and all(a[k] == b[k] for k in a)
        logged = [line for line in (outs[3] / "infer_log.jsonl").read_text().splitlines() if line]
        assert len(logged) == 6

    @pytest.mark.parametrize("threads", [0, 2])
    def test_timings_add_up(self, scene, ckpt, tmp_path, threads, monkeypatch):
        """Each part is measured, none is negative, and together they do not exceed the
        total; a slow writer shows up as waiting for writes (threads) or as the writing
        itself (none), not as network time."""
        import time as time_mod

        import aramvs.pipeline.infer as infer_mod
        from aramvs.checkpoint import build_model, load_checkpoint
        from aramvs.pipeline.infer import InferConfig, infer_scene

        real = infer_mod.view_writes

        def slow(*a, **k):
            first, last = real(*a, **k)
            return first, lambda: (time_mod.sleep(0.2), last())

        monkeypatch.setattr(infer_mod, "view_writes", slow)
        model = build_model(load_checkpoint(ckpt), backend="torch").eval()
        t: dict = {}
        recs = infer_scene(scene, model, tmp_path / "o", InferConfig(num_src=2, io_threads=threads, previews=False),
                           progress=False, timings=t)
        assert set(t) == {"setup", "setup_writers", "setup_scene", "setup_model", "read_wait", "network", "network_device",
                          "device_wait", "device_idle", "write_wait", "drain", "total", "features_computed",
                          "features_reused"}
        assert all(v >= 0 for v in t.values())
        assert t["setup_scene"] + t["setup_model"] <= t["setup"] + 1e-9
        parts = t["setup"] + t["read_wait"] + t["network"] + t["write_wait"] + t["drain"]
        assert parts <= t["total"] + 1e-6
        # on the CPU the network's host time is its time: nothing is left running when it returns
        assert t["network"] == pytest.approx(sum(r["seconds"] for r in recs))
        assert t["network_device"] == pytest.approx(sum(r["seconds"] for r in recs))
        assert t["device_wait"] == 0.0 and t["device_idle"] == 0.0
        # each view's wait for its item, logged with I/O threads: together the loop's
        waits = [r.get("read_wait") for r in recs]
        if threads:
            assert sum(waits) == pytest.approx(t["read_wait"], abs=1e-4) and min(waits) >= 0
        else:
            assert waits == [None] * len(recs)
        # six views of 0.2 s writing each: in the calling thread, or queued behind two writers
        waited = t["write_wait"] + t["drain"]
        assert waited >= (1.15 if threads == 0 else 0.2)
        from aramvs.cli.infer import timing_line

        line = timing_line(t)
        assert "network" in line and "last writes" in line and "model to the device" in line

    def test_a_failed_write_names_the_view_and_keeps_the_others_whole(self, scene, ckpt, tmp_path, monkeypatch,
                                                                       capsys):
        import aramvs.data.pfm as pfm_mod

        real = pfm_mod.write_pfm

        def full_disk(path, image):
            if Path(path).name == "00000002.pfm" and Path(path).parent.name == "confidence":
                raise OSError(28, "No space left on device", str(path))
            return real(path, image)

        monkeypatch.setattr(pfm_mod, "write_pfm", full_disk)
        out = tmp_path / "out"
        assert cli(["infer", str(scene), "--checkpoint", str(ckpt), "--out", str(out), "--io-threads", "2", *ARGS]) == 2
        err = capsys.readouterr().err
        assert "view 2" in err and "No space left on device" in err and "00000002.pfm" in err
        assert not list(out.rglob("*.tmp*"))
        assert not (out / "depth_est" / "00000002.pfm").exists()  # not marked done
        for v in (0, 1):
            assert (out / "depth_est" / f"{v:08d}.pfm").is_file() and (out / "confidence" / f"{v:08d}.pfm").is_file()
        monkeypatch.setattr(pfm_mod, "write_pfm", real)
        assert cli(["infer", str(scene), "--checkpoint", str(ckpt), "--out", str(out), *ARGS]) == 0
        ref = tmp_path / "ref"
        assert cli(["infer", str(scene), "--checkpoint", str(ckpt), "--out", str(ref), *ARGS]) == 0
        a, b = _files(ref), _files(out)
        assert all(a[k] == b[k] for k in a if k.endswith(".pfm")) and a.keys() == b.keys()

    def test_a_broken_image_is_named(self, scene, ckpt, tmp_path, capsys):
        import shutil

        broken = tmp_path / "scene"
        shutil.copytree(scene, broken)
        img = sorted((broken / "images").iterdir())[3]
        img.write_bytes(b"not an image")
        assert cli(["infer", str(broken), "--checkpoint", str(ckpt), "--out", str(tmp_path / "o"), *ARGS]) == 2
        assert img.name in capsys.readouterr().err

    def test_default_io_threads(self):
        from aramvs.pipeline.infer import default_io_threads

        cuda, cpu = torch.device("cuda"), torch.device("cpu")
        assert [default_io_threads(cuda, n) for n in (1, 2, 8, 12, 16, 64)] == [2, 2, 6, 10, 14, 14]
        assert default_io_threads(cpu, 64) == 0

    @pytest.mark.parametrize("bad", [-1, 1.5, True])
    def test_bad_io_threads(self, bad):
        from aramvs.pipeline.infer import InferConfig

        with pytest.raises(ConfigError, match="io_threads"):
            InferConfig(io_threads=bad)
        with pytest.raises(ConfigError, match="image_cache_mib"):
            InferConfig(image_cache_mib=bad)

    def test_every_image_read_once_with_the_cache(self, scene):
        from aramvs.pipeline._infer_read import load_item, open_scene
        from aramvs.pipeline.infer import InferConfig

        ds = open_scene(Path(scene), Path(scene).parent / "o", InferConfig(num_src=2))
        for i in range(len(ds)):
            ds[i]
        assert ds.image_reader.misses == len(ds.scenes[0].views)
        # the same with the images prefetched by decoder threads, as infer_scene loads items
        ds = open_scene(Path(scene), Path(scene).parent / "o", InferConfig(num_src=2))
        ds.image_reader.start_decoders(2)
        try:
            for i in range(len(ds)):
                item = load_item(ds, i, pin=False)
                assert item["images"].shape[0] == len(ds.image_paths(i)) == 3
        finally:
            ds.image_reader.close()
        assert ds.image_reader.misses == len(ds.scenes[0].views)
        tiny = open_scene(Path(scene), Path(scene).parent / "o", InferConfig(num_src=2, image_cache_mib=0))
        assert tiny.image_reader.capacity == 2 * 3  # two references' views whatever the budget

    def test_depth_maps_are_what_the_network_gave(self, scene, ckpt, tmp_path):
        """The host arrays handed to the writer threads are copies cut to the valid window,
        not views into buffers the next view reuses."""
        from aramvs.checkpoint import build_model, load_checkpoint
        from aramvs.data.datasets import SceneDataset
        from aramvs.data.pfm import read_pfm
        from aramvs.pipeline.infer import InferConfig, infer_scene

        model = build_model(load_checkpoint(ckpt), backend="torch").eval()
        infer_scene(scene, model, tmp_path / "o", InferConfig(num_src=2, io_threads=2, previews=False), progress=False)
        ds = SceneDataset(scene, num_src=2, allow_fewer=True, load_gt=False, multiple=64)
        for i in (0, 4):
            item = ds[i]
            with torch.no_grad():
                res = model(*(item[k].unsqueeze(0) for k in ("images", "intrinsics", "extrinsics", "depth_range")))
            ys, xs = ds.plan(i).valid_window
            want = res["depth"][0].numpy()[ys, xs]
            got = read_pfm(tmp_path / "o" / "depth_est" / f"{ds.items[i][1]:08d}.pfm")
            np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)

