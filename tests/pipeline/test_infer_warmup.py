"""The background warm-up pass of `aramvs infer` (CUDA; the CPU runs the same code)."""
from __future__ import annotations

import threading

import pytest
import torch

from aramvs.checkpoint import build_model, load_checkpoint
from aramvs.errors import ConfigError
from aramvs.pipeline._infer_warmup import BackgroundWarmup, stand_in_inputs, warmup_size
from aramvs.pipeline.infer import InferConfig, _start_warmup, _warmup_wanted


class TestWarmupSize:
    def test_dtu_setting(self):
        assert warmup_size(1280, 4, 64) == (256, 320)
        assert warmup_size(1280, 2, 64) == (512, 640)

    def test_default_size_and_floor(self):
        assert warmup_size(None, 1, 64) == (960, 1280)
        assert warmup_size(1280, 1000, 64) == (64, 64)
        assert warmup_size(100, 1, 1) == (75, 100)


class TestStandInInputs:
    def test_shapes_and_rig(self):
        images, K, E, rng = stand_in_inputs(3, (64, 128), torch.device("cpu"))
        assert images.shape == (1, 3, 3, 64, 128) and not images.any()
        assert K.shape == (1, 3, 3, 3) and E.shape == (1, 3, 4, 4) and rng.shape == (1, 2)
        assert all(t.dtype == torch.float32 for t in (images, K, E, rng))
        torch.testing.assert_close(K[0, 0], torch.tensor([[128.0, 0, 64], [0, 128, 32], [0, 0, 1]]))
        # distinct camera centres along x, rotation the identity
        assert torch.equal(E[0, :, :3, :3], torch.eye(3).expand(3, 3, 3))
        assert E[0, :, 0, 3].tolist() == pytest.approx([0.0, -0.1, -0.2])
        assert rng[0].tolist() == [1.0, 3.0]


class TestBackgroundWarmup:
    @pytest.fixture()
    def model(self, ckpt):
        return build_model(load_checkpoint(ckpt), backend="auto").train()

    def test_runs_the_network_once_on_its_thread(self, model):
        seen = []

        def spy(module, args, kwargs, out):
            seen.append((tuple(args[0].shape), kwargs.get("check_values"), module.backend, module.training,
                         threading.current_thread().name))

        handle = model.register_forward_hook(spy, with_kwargs=True)
        try:
            warm = BackgroundWarmup(model, torch.device("cpu"), "off", 3, (64, 128)).start()
            waited = warm.join()
        finally:
            handle.remove()
        assert warm.error is None and warm.seconds > 0 and waited >= 0
        # the torch kernels (Warp loads meanwhile), eval mode, no camera check read back
        assert seen == [((1, 3, 3, 64, 128), False, "torch", False, "aramvs-warmup")]
        assert model.backend == "auto" and not model.training  # its backend back; eval as the run needs

    def test_a_failure_is_kept_for_the_first_view(self, model):
        class Broken(torch.nn.Module):
            backend = "warp"

            def forward(self, *args, **kwargs):
                raise RuntimeError("boom")

        broken = Broken()
        warm = BackgroundWarmup(broken, torch.device("cpu"), "off", 2, (64, 64)).start()
        warm.join()
        assert warm.seconds is None and warm.error == "RuntimeError: boom"
        assert broken.backend == "warp"


class TestWarmupWanted:
    class _Net:
        backend = "auto"

        def check_camera_values(self):
            pass

    def test_cuda_network(self):
        assert _warmup_wanted(self._Net(), InferConfig(warmup_scale=4), torch.device("cuda"))

    def test_not_without_scale_cuda_or_network(self):
        cfg = InferConfig(warmup_scale=4)
        assert not _warmup_wanted(self._Net(), InferConfig(), torch.device("cuda"))
        assert not _warmup_wanted(self._Net(), cfg, torch.device("cpu"))
        assert not _warmup_wanted(object(), cfg, torch.device("cuda"))
        assert _start_warmup(self._Net(), cfg, torch.device("cpu")) is None

    @pytest.mark.parametrize("bad", [-1, True, 2.0, "4"])
    def test_config_refuses(self, bad):
        with pytest.raises(ConfigError, match="warmup_scale"):
            InferConfig(warmup_scale=bad)


class TestInferWithWarmup:
    def test_same_maps_and_the_wait_timed(self, scene, ckpt, tmp_path, monkeypatch):
        """The warm-up where it is wanted (forced here on the CPU): joined before the model
        is used, its wait in the timings, the maps the same numbers as without it."""
        from aramvs.data.pfm import read_pfm
        from aramvs.pipeline import infer

        cfg = dict(num_src=2, views=(0, 1), previews=False, io_threads=0)
        runs = {}
        for name, scale in (("plain", 0), ("warm", 2)):
            model = build_model(load_checkpoint(ckpt), backend="torch")
            monkeypatch.setattr(infer, "_warmup_wanted", lambda m, c, d: bool(c.warmup_scale))
            timings = {}
            infer.infer_scene(scene, model, tmp_path / name, InferConfig(warmup_scale=scale, **cfg),
                              progress=False, timings=timings)
            runs[name] = timings
        assert "warmup" in runs["warm"] and "warmup" not in runs["plain"]
        assert runs["warm"]["warmup"] <= runs["warm"]["setup"]
        for v in (0, 1):
            a = read_pfm(tmp_path / "plain" / "depth_est" / f"{v:08d}.pfm")
            b = read_pfm(tmp_path / "warm" / "depth_est" / f"{v:08d}.pfm")
            assert (a == b).all()

    def test_joined_when_the_scene_fails_to_open(self, ckpt, tmp_path, monkeypatch):
        from aramvs.errors import SceneFormatError
        from aramvs.pipeline import infer

        model = build_model(load_checkpoint(ckpt), backend="auto")
        monkeypatch.setattr(infer, "_warmup_wanted", lambda m, c, d: True)
        (tmp_path / "empty").mkdir()
        with pytest.raises((SceneFormatError, ConfigError)):
            infer.infer_scene(tmp_path / "empty", model, tmp_path / "o", InferConfig(num_src=2, warmup_scale=2),
                              progress=False)
        assert not any(t.name == "aramvs-warmup" for t in threading.enumerate())
        assert model.backend == "auto"
