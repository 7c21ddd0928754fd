"""One view's queued network pass (aramvs.pipeline._infer_launch) and infer's loop that keeps a
view in flight while it finishes the one before (as on CUDA; here forced on the CPU)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from aramvs.errors import ResourceError
from aramvs.pipeline._infer_launch import LaunchedView, launch_view


def _files(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and p.suffix in (".pfm", ".png", ".txt")}


@pytest.fixture(scope="module")
def model_and_item(scene, ckpt):
    from aramvs.checkpoint import build_model, load_checkpoint
    from aramvs.data.datasets import SceneDataset

    model = build_model(load_checkpoint(ckpt), backend="torch").eval()
    ds = SceneDataset(scene, num_src=2, allow_fewer=True, load_gt=False, multiple=64)
    return model, ds[1]


class TestLaunchView:
    def test_maps_are_the_networks(self, model_and_item):
        model, item = model_and_item
        launched = launch_view(model, item, torch.device("cpu"), "off", 1)
        assert isinstance(launched, LaunchedView) and launched.outputs is None and launched.peak_mb is None
        secs = launched.wait()
        assert secs > 0 and launched.wait() == secs == launched.host_seconds
        with torch.no_grad():
            res = model(*(item[k].unsqueeze(0) for k in ("images", "intrinsics", "extrinsics", "depth_range")))
        H, W = item["images"].shape[-2:]
        for k in ("depth", "confidence"):
            got = launched.maps[k]
            assert got.dtype == torch.float32 and got.shape == (H, W) and got.device.type == "cpu"
            torch.testing.assert_close(got, res[k][0], rtol=1e-5, atol=1e-5)

    def test_stage1_confidence_and_kept_outputs(self, model_and_item):
        model, item = model_and_item
        launched = launch_view(model, item, torch.device("cpu"), "off", 1, confidence="stage1", keep_outputs=True)
        launched.wait()
        out = launched.outputs
        assert out is not None and "depth" in out
        torch.testing.assert_close(launched.maps["confidence"], out["confidence_per_stage"][0, 0].float())
        assert not torch.equal(launched.maps["confidence"], out["confidence"][0].float())

    def test_out_of_memory_names_the_view_and_the_settings(self, model_and_item, monkeypatch):
        model, item = model_and_item

        def oom(*a, **k):
            raise torch.cuda.OutOfMemoryError("CUDA out of memory")

        monkeypatch.setattr(model, "forward", oom)
        with pytest.raises(ResourceError, match=r"view 7: out of GPU memory .*--max-size"):
            launch_view(model, item, torch.device("cpu"), "off", 7)


class TestViewsInFlight:
    """The loop with one view in flight (CUDA's order), forced on the CPU."""

    def test_cuda_keeps_one_view_in_flight(self):
        from aramvs.pipeline.infer import _views_in_flight

        assert _views_in_flight(torch.device("cuda")) == 1 and _views_in_flight(torch.device("cpu")) == 0

    @pytest.fixture
    def lagged(self, monkeypatch):
        """Record the order of launches and waits with one view in flight."""
        import aramvs.pipeline.infer as infer_mod

        events = []
        real_launch = infer_mod.launch_view

        def launch(model, item, device, amp, vid, **kw):
            events.append(("launch", vid))
            launched = real_launch(model, item, device, amp, vid, **kw)
            real_wait = launched.wait

            def wait():
                events.append(("wait", vid))
                return real_wait()

            launched.wait = wait
            return launched

        monkeypatch.setattr(infer_mod, "_views_in_flight", lambda device: 1)
        monkeypatch.setattr(infer_mod, "launch_view", launch)
        return events

    @pytest.mark.parametrize("threads", [0, 2])
    def test_same_files_and_order(self, scene, ckpt, tmp_path, lagged, threads, monkeypatch):
        from aramvs.checkpoint import build_model, load_checkpoint
        from aramvs.pipeline.infer import InferConfig, infer_scene

        model = build_model(load_checkpoint(ckpt), backend="torch").eval()
        cfg = InferConfig(num_src=2, io_threads=threads)
        seen = []
        t: dict = {}
        recs = infer_scene(scene, model, tmp_path / "lag", cfg, progress=False, timings=t,
                           on_view=lambda vid, out, window: seen.append((vid, out["depth"].shape)))
        vids = [r["view"] for r in recs]
        assert [r["status"] for r in recs] == ["done"] * 6 and len(seen) == 6
        assert [v for v, _ in seen] == vids  # on_view got every view's outputs, in order
        # view k+1 is launched before view k is waited for
        want = [("launch", vids[0])]
        for a, b in zip(vids, vids[1:]):
            want += [("launch", b), ("wait", a)]
        assert lagged == want + [("wait", vids[-1])]
        assert t["network_device"] == pytest.approx(sum(r["seconds"] for r in recs))
        import aramvs.pipeline.infer as infer_mod

        monkeypatch.setattr(infer_mod, "_views_in_flight", lambda device: 0)  # the CPU's own order
        ref = tmp_path / "ref"
        infer_scene(scene, model, ref, cfg, progress=False)
        a, b = _files(ref), _files(tmp_path / "lag")
        assert len([k for k in a if k.endswith(".pfm")]) == 12
        assert a.keys() == b.keys() and all(a[k] == b[k] for k in a)

    def test_a_failed_read_still_writes_the_view_in_flight(self, scene, ckpt, tmp_path, lagged, monkeypatch):
        """The view launched before a failing read is finished (written) before the error."""
        import aramvs.pipeline.infer as infer_mod
        from aramvs.checkpoint import build_model, load_checkpoint
        from aramvs.errors import SceneFormatError
        from aramvs.pipeline.infer import InferConfig, infer_scene

        real_load = infer_mod._load_item

        def load(ds, index, pin):
            if ds.items[index][1] == 2:
                raise SceneFormatError("images/00000002.png", "not an image (test)")
            return real_load(ds, index, pin)

        monkeypatch.setattr(infer_mod, "_load_item", load)
        model = build_model(load_checkpoint(ckpt), backend="torch").eval()
        out = tmp_path / "o"
        for threads in (0, 2):
            lagged.clear()
            with pytest.raises(SceneFormatError, match="00000002.png"):
                infer_scene(scene, model, out / str(threads), InferConfig(num_src=2, io_threads=threads),
                            progress=False)
            assert lagged == [("launch", 0), ("launch", 1), ("wait", 0), ("wait", 1)]
            for v in (0, 1):
                assert (out / str(threads) / "depth_est" / f"{v:08d}.pfm").is_file()

    def test_a_failed_launch_still_writes_the_view_in_flight(self, scene, ckpt, tmp_path, lagged, monkeypatch):
        import aramvs.pipeline.infer as infer_mod
        from aramvs.checkpoint import build_model, load_checkpoint
        from aramvs.pipeline.infer import InferConfig, infer_scene

        model = build_model(load_checkpoint(ckpt), backend="torch").eval()
        lagging_launch = infer_mod.launch_view

        def launch(model, item, device, amp, vid, **kw):
            if vid == 2:
                raise ResourceError("view 2: out of GPU memory (test)")
            return lagging_launch(model, item, device, amp, vid, **kw)

        monkeypatch.setattr(infer_mod, "launch_view", launch)
        out = tmp_path / "o"
        with pytest.raises(ResourceError, match="view 2"):
            infer_scene(scene, model, out, InferConfig(num_src=2, io_threads=2), progress=False)
        assert [v for what, v in lagged if what == "wait"] == [0, 1]
        for v in (0, 1):
            assert (out / "depth_est" / f"{v:08d}.pfm").is_file() and (out / "confidence" / f"{v:08d}.pfm").is_file()
        assert not (out / "depth_est" / "00000002.pfm").exists()
        np.testing.assert_equal(sorted(p.name for p in (out / "depth_est").glob("*.pfm")),
                                ["00000000.pfm", "00000001.pfm"])


class TestHostChecks:
    def test_bad_cameras_are_named_before_anything_is_queued(self, model_and_item, monkeypatch):
        from aramvs.errors import SceneFormatError

        model, item = model_and_item
        bad = dict(item)
        bad["intrinsics"] = item["intrinsics"].clone()
        bad["intrinsics"][1, 1, 1] = 0.0
        called = []
        monkeypatch.setattr(model, "forward", lambda *a, **k: called.append(k))
        with pytest.raises(SceneFormatError, match=r"reference view 4: intrinsics of batch item 0, view 1 is singular"):
            launch_view(model, bad, torch.device("cpu"), "off", 4)
        assert not called

    def test_the_network_is_told_not_to_read_back(self, model_and_item, monkeypatch):
        model, item = model_and_item
        real = model.forward
        seen = []

        def spy(*a, **k):
            seen.append(k.get("check_values"))
            return real(*a, **k)

        monkeypatch.setattr(model, "forward", spy)
        launch_view(model, item, torch.device("cpu"), "off", 1).wait()
        assert seen == [False]

    def test_a_graphed_pass_keeps_nothing(self, model_and_item):
        model, item = model_and_item
        with pytest.raises(ValueError, match="graphed"):
            launch_view(model, item, torch.device("cpu"), "off", 1, keep_outputs=True, graphed=object())


class TestGraphChoice:
    def test_config(self):
        from aramvs.errors import ConfigError
        from aramvs.pipeline.infer import InferConfig

        assert InferConfig().cuda_graphs is True
        with pytest.raises(ConfigError, match="cuda_graphs"):
            InferConfig(cuda_graphs=1)

    def test_only_the_network_on_cuda_without_cache_or_callback(self, model_and_item, monkeypatch):
        import aramvs.pipeline._infer_graph as graph_mod
        from aramvs.eval.baselines import PlaneSweepMVS
        from aramvs.pipeline.infer import InferConfig, _graphed

        model, _ = model_and_item
        made = []
        monkeypatch.setattr(graph_mod, "GraphedNetwork", lambda m, amp, dev: made.append((m, amp, dev)) or "g")
        cuda, cpu = torch.device("cuda"), torch.device("cpu")
        cfg = InferConfig(amp="bf16")
        assert _graphed(model, cfg, cuda, None, None) == "g" and made == [(model, "bf16", cuda)]
        assert _graphed(model, cfg, cpu, None, None) is None
        assert _graphed(model, InferConfig(cuda_graphs=False), cuda, None, None) is None
        assert _graphed(model, cfg, cuda, object(), None) is None  # the feature cache
        assert _graphed(model, cfg, cuda, None, lambda *a: None) is None  # on_view
        assert _graphed(PlaneSweepMVS(), cfg, cuda, None, None) is None
        assert len(made) == 1

    def test_cli_flag(self, scene, ckpt, tmp_path, monkeypatch):
        import aramvs.pipeline.infer as infer_mod
        from aramvs.cli.main import main as cli

        seen = []
        real = infer_mod.infer_scene

        def spy(scene_dir, model, out, config, **kw):
            seen.append(config.cuda_graphs)
            return real(scene_dir, model, out, config, **kw)

        monkeypatch.setattr(infer_mod, "infer_scene", spy)
        args = ["--num-src", "2", "--views", "0", "--no-progress", "--backend", "torch"]
        assert cli(["infer", str(scene), "--checkpoint", str(ckpt), "--out", str(tmp_path / "a"), *args]) == 0
        assert cli(["infer", str(scene), "--checkpoint", str(ckpt), "--out", str(tmp_path / "b"), *args,
                    "--no-cuda-graphs"]) == 0
        assert seen == [True, False]


class _FakeTexture:
    def __init__(self, **kw):
        self.filled = 0

    def copy_from(self, array):
        self.filled += 1


class _FakeWarp:
    """What the texture cache uses of Warp, without a GPU."""
    float16, float32 = "f16", "f32"

    class TextureFilterMode:
        LINEAR = 1

    class TextureAddressMode:
        BORDER = 1

    def __init__(self):
        self.syncs = 0
        self.Texture2D = _FakeTexture

    def synchronize_device(self, device):
        self.syncs += 1

    def ScopedStream(self, stream, sync_enter=False):
        from contextlib import nullcontext

        return nullcontext()

    def from_torch(self, t):
        return t


class TestHeldTextures:
    """The cost volume's texture cache keeps a held stream's textures (a CUDA graph reads them)."""

    def test_held_streams_are_never_dropped(self, monkeypatch):
        from types import SimpleNamespace

        from aramvs.ops import _cost_volume_tex as tex

        monkeypatch.setattr(tex, "_cache", type(tex._cache)())
        monkeypatch.setattr(tex, "_held", {})
        monkeypatch.setattr(tex, "MAX_TEXTURES", 3)
        wp = _FakeWarp()
        graph, other = SimpleNamespace(cuda_stream=111), SimpleNamespace(cuda_stream=222)
        tex.hold_textures(111)
        kept = [tex._texture(wp, torch.zeros(4 + i, 8, 4), "cuda:0", graph) for i in range(2)]
        for i in range(5):  # other shapes on another stream come and go
            tex._texture(wp, torch.zeros(10 + i, 8, 4), "cuda:0", other)
        assert len(tex._cache) == 3 and wp.syncs == 4
        assert [tex._texture(wp, torch.zeros(4 + i, 8, 4), "cuda:0", graph) for i in range(2)] == kept
        assert sum(k[1] == 111 for k in tex._cache) == 2
        tex.release_textures(111)
        for i in range(3):
            tex._texture(wp, torch.zeros(20 + i, 8, 4), "cuda:0", other)
        assert not any(k[1] == 111 for k in tex._cache) and len(tex._cache) == 3

    def test_holds_are_counted(self, monkeypatch):
        from aramvs.ops import _cost_volume_tex as tex

        monkeypatch.setattr(tex, "_held", {})
        tex.hold_textures(5)
        tex.hold_textures(5)
        tex.release_textures(5)
        assert tex._held == {5: 1}
        tex.release_textures(5)
        assert tex._held == {}


@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA graphs need a GPU")
class TestGraphedNetworkCUDA:
    def test_replays_give_the_eager_maps(self, scene, ckpt, tmp_path):
        from aramvs.checkpoint import build_model, load_checkpoint
        from aramvs.pipeline.infer import InferConfig, infer_scene

        dev = torch.device("cuda")
        model = build_model(load_checkpoint(ckpt), backend="auto").to(dev).eval()
        outs, t = {}, {}
        for graphs in (False, True):
            outs[graphs] = tmp_path / str(graphs)
            infer_scene(scene, model, outs[graphs], InferConfig(num_src=2, cuda_graphs=graphs), device=dev,
                        progress=False, timings=t)
        assert t["graph_replays"] == 5  # six views: the first eager, the second captured and replayed
        a, b = _files(outs[False]), _files(outs[True])
        assert a.keys() == b.keys() and all(a[k] == b[k] for k in a if k.endswith(".pfm"))


class TestGraphedPassIsUsed:
    def test_infer_runs_the_views_through_the_graph_runner(self, scene, ckpt, tmp_path, monkeypatch):
        """With a graph runner (CUDA), every view's pass goes through it, and it is closed."""
        import aramvs.pipeline.infer as infer_mod
        from aramvs.checkpoint import build_model, load_checkpoint
        from aramvs.pipeline.infer import InferConfig, infer_scene

        model = build_model(load_checkpoint(ckpt), backend="torch").eval()

        class Runner:  # stands in for GraphedNetwork on the CPU: the eager pass, counted
            failure, replays, closed, calls = None, 0, False, 0

            def __call__(self, *inputs):
                Runner.calls += 1
                with torch.no_grad():
                    return model(*inputs, check_values=False)

            def peak_bytes(self):
                return 0

            def close(self):
                Runner.closed = True

        monkeypatch.setattr(infer_mod, "_graphed", lambda *a: Runner())
        t: dict = {}
        infer_scene(scene, model, tmp_path / "o", InferConfig(num_src=2, feature_cache_mib=0), progress=False,
                    timings=t)
        assert Runner.calls == 6 and Runner.closed and t["graph_replays"] == 0


class TestViewArrays:
    def test_copies_cut_to_the_window(self, scene):
        """Nothing handed to the writers shares memory with the item or the maps (their
        page-locked buffers go back to the cache at once on CUDA)."""
        from aramvs.data.datasets import SceneDataset
        from aramvs.pipeline._infer_outputs import view_arrays

        ds = SceneDataset(scene, num_src=2, allow_fewer=True, load_gt=False, multiple=64)
        item = ds[2]
        H, W = item["images"].shape[-2:]
        maps = {"depth": torch.rand(H, W), "confidence": torch.rand(H, W)}
        arrays = view_arrays(item, ds.plan(2), maps)
        ys, xs = ds.plan(2).valid_window
        np.testing.assert_array_equal(arrays["depth"], maps["depth"].numpy()[ys, xs])
        np.testing.assert_array_equal(arrays["confidence"], maps["confidence"].numpy()[ys, xs])
        np.testing.assert_array_equal(arrays["image"], item["images"][0].numpy()[:, ys, xs])
        for k, src in (("depth", maps["depth"]), ("confidence", maps["confidence"]), ("image", item["images"])):
            assert not np.shares_memory(arrays[k], src.numpy()), k
            assert arrays[k].flags.c_contiguous


class _FakeStream:
    def __init__(self, device=None):
        self.cuda_stream = 4242
        self.waits = 0

    def wait_stream(self, other):
        self.waits += 1

    def synchronize(self):
        pass


class _FakeGraph:
    def __init__(self):
        self.replays = 0

    def replay(self):
        self.replays += 1


class TestGraphedNetworkFlow:
    """GraphedNetwork's steps per input shape (eager, capture, replays; the fallback), with
    torch.cuda's stream and graph calls stood in for on the CPU: the order of calls, not the
    device's work (that is tested on CUDA and in bench/gpu_round.sh PART=8)."""

    @pytest.fixture
    def fake_cuda(self, monkeypatch):
        from contextlib import contextmanager, nullcontext

        state = {"capture_error": None, "captures": 0}
        stream = _FakeStream()

        @contextmanager
        def graph(g, stream=None, capture_error_mode="global"):
            assert capture_error_mode == "thread_local"
            state["captures"] += 1
            if state["capture_error"] is not None:
                raise state["capture_error"]
            yield

        monkeypatch.setattr(torch.cuda, "Stream", lambda device=None: stream)
        monkeypatch.setattr(torch.cuda, "current_stream", lambda device=None: stream)
        monkeypatch.setattr(torch.cuda, "stream", lambda s: nullcontext())
        monkeypatch.setattr(torch.cuda, "CUDAGraph", _FakeGraph)
        monkeypatch.setattr(torch.cuda, "graph", graph)
        monkeypatch.setattr(torch.cuda, "reset_peak_memory_stats", lambda device=None: None)
        monkeypatch.setattr(torch.cuda, "max_memory_allocated", lambda device=None: 123)
        monkeypatch.setattr(torch.Tensor, "record_stream", lambda self, s: None)
        return state

    @staticmethod
    def _model():
        calls = []

        class Model:
            def __call__(self, images, K, E, r, check_values=True):
                assert check_values is False
                calls.append(images.clone())
                return {"depth": images.sum((1, 2))}

        return Model(), calls

    def _inputs(self, value, shape=(1, 3, 3, 4, 4)):
        return (torch.full(shape, float(value)), torch.eye(3).expand(1, 3, 3, 3), torch.eye(4).expand(1, 3, 4, 4),
                torch.tensor([[1.0, 2.0]]))

    def test_eager_then_capture_then_replays(self, fake_cuda):
        from aramvs.ops import _cost_volume_tex
        from aramvs.pipeline._infer_graph import GraphedNetwork

        model, calls = self._model()
        g = GraphedNetwork(model, "off", torch.device("cuda"))
        assert _cost_volume_tex._held.get(4242) == 1  # the graph's textures are kept
        first = g(*self._inputs(1))
        assert len(calls) == 1 and g.replays == 0 and fake_cuda["captures"] == 0
        second = g(*self._inputs(2))  # captured from static copies of its inputs, then replayed
        assert len(calls) == 2 and torch.equal(calls[1], torch.full((1, 3, 3, 4, 4), 2.0))
        assert g.replays == 1 and fake_cuda["captures"] == 1 and g.peak_bytes() == 123
        third = g(*self._inputs(3))  # copied into the static inputs, replayed: no Python pass
        assert len(calls) == 2 and g.replays == 2 and third is second
        assert torch.equal(g._shapes[next(iter(g._shapes))].inputs["images"], torch.full((1, 3, 3, 4, 4), 3.0))
        assert first is not second and g.failure is None
        g.close()
        assert 4242 not in _cost_volume_tex._held and not g._shapes
        g.close()  # twice is fine

    def test_a_failed_capture_runs_eagerly_from_then_on(self, fake_cuda):
        from aramvs.pipeline._infer_graph import GraphedNetwork

        model, calls = self._model()
        g = GraphedNetwork(model, "off", torch.device("cuda"))
        g(*self._inputs(1))
        fake_cuda["capture_error"] = RuntimeError("operation not permitted when stream is capturing\nmore")
        out = g(*self._inputs(2))
        assert g.failure == "RuntimeError: operation not permitted when stream is capturing"
        assert torch.equal(out["depth"], torch.full((1, 4, 4), 2.0 * 9)) and len(calls) == 2
        g(*self._inputs(3))
        assert len(calls) == 3 and g.replays == 0 and fake_cuda["captures"] == 1
        g.close()

    def test_shapes_beyond_the_kept_graphs_run_eagerly(self, fake_cuda):
        from aramvs.pipeline import _infer_graph
        from aramvs.pipeline._infer_graph import GraphedNetwork

        model, calls = self._model()
        g = GraphedNetwork(model, "off", torch.device("cuda"))
        for size in range(4, 4 + _infer_graph.MAX_GRAPHS + 1):
            for value in (1, 2, 3):
                g(*self._inputs(value, (1, 3, 3, size, size)))
        # two shapes: eager, capture, replay each; the third shape: three eager passes
        assert g.replays == 2 * _infer_graph.MAX_GRAPHS and len(calls) == 2 * _infer_graph.MAX_GRAPHS + 3
        assert len(g._shapes) == _infer_graph.MAX_GRAPHS
        g.close()
