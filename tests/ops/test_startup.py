"""aramvs.ops.startup: inference's Warp modules and the device's libraries loaded on background threads."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from aramvs.errors import ConfigError
from aramvs.kernels import _launch
from aramvs.ops import homography_warp_variance
from aramvs.ops.startup import load_kernels_async, prime_libraries, prime_libraries_async

REPO = Path(__file__).resolve().parents[2]


class TestLoadKernelsAsync:
    def test_torch_backend_starts_nothing(self):
        assert load_kernels_async("torch", "cpu") is None

    def test_bad_backend_is_a_clear_error(self):
        with pytest.raises(ConfigError, match="backend must be one of"):
            load_kernels_async("cuda", "cpu")

    @pytest.mark.skipif(not _launch.available("cpu"), reason="Warp's CPU backend is not installed")
    def test_loads_the_cost_volume_and_hypothesis_modules(self):
        # in a fresh process, so that no earlier test has loaded the modules already
        script = textwrap.dedent("""
            from aramvs.kernels import _launch
            from aramvs.ops.startup import load_kernels_async
            assert not _launch._loaded
            t = load_kernels_async("auto", "cpu")
            assert t is not None and t.daemon
            t.join(timeout=300)
            assert not t.is_alive()
            from aramvs.kernels import cost_volume, hypotheses
            for kernel in (cost_volume.cost_volume_fwd, hypotheses.adia_fwd, hypotheses.regression_fwd):
                assert (id(kernel.module), "cpu") in _launch._loaded, kernel.key
            print("OK")
        """)
        r = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0 and r.stdout.strip().endswith("OK"), r.stderr

    @pytest.mark.skipif(not _launch.available("cpu"), reason="Warp's CPU backend is not installed")
    def test_the_planar_layout_imports_no_other_layouts_kernels(self):
        # each kernel module's import declares its overloads (Python holding the interpreter
        # lock): the planar layout's load leaves the vec4 module alone
        script = textwrap.dedent("""
            import sys
            from aramvs.kernels import _launch
            from aramvs.ops.startup import load_kernels_async
            t = load_kernels_async("warp", "cpu")
            t.join(timeout=300)
            from aramvs.kernels import cost_volume_planar, hypotheses
            for kernel in (cost_volume_planar.cost_volume_fwd_planar, hypotheses.adia_fwd):
                assert (id(kernel.module), "cpu") in _launch._loaded, kernel.key
            assert "aramvs.kernels.cost_volume" not in sys.modules
            assert "aramvs.kernels.cost_volume_tex" not in sys.modules  # CUDA's texture sampler
            print("OK")
        """)
        env = {**os.environ, "ARAMVS_CV_LAYOUT": "planar"}
        r = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=300,
                           env=env)
        assert r.returncode == 0 and r.stdout.strip().endswith("OK"), r.stderr

    @pytest.mark.skipif(not _launch.available("cpu"), reason="Warp's CPU backend is not installed")
    def test_ops_run_while_it_loads(self):
        # the main thread's first launch waits on the same lock instead of loading twice
        g = torch.Generator().manual_seed(0)
        ref, src = torch.rand(1, 8, 6, 7, generator=g), torch.rand(1, 2, 8, 6, 7, generator=g)
        proj = torch.eye(4).expand(1, 4, 4).contiguous()
        depth = torch.linspace(1.0, 2.0, 4).view(1, 4, 1, 1).expand(1, 4, 6, 7).contiguous()
        t = load_kernels_async("warp", "cpu")
        out = homography_warp_variance(ref, src, proj, proj.unsqueeze(1).expand(1, 2, 4, 4).contiguous(), depth,
                                       backend="warp")
        t.join(timeout=300)
        assert out.shape == (1, 8, 4, 6, 7) and torch.isfinite(out).all()
        expected = homography_warp_variance(ref, src, proj, proj.unsqueeze(1).expand(1, 2, 4, 4).contiguous(), depth,
                                            backend="torch")
        torch.testing.assert_close(out, expected)


class TestPrimeLibraries:
    def test_the_cpu_starts_nothing(self):
        timings: dict = {}
        prime_libraries("cpu", "bf16", timings)
        assert timings == {}
        assert prime_libraries_async("cpu") is None

    def test_no_cuda_device_starts_nothing(self, monkeypatch):
        monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
        assert prime_libraries_async("cuda") is None

    def test_the_thread_swallows_errors(self, monkeypatch):
        import aramvs.ops.startup as startup

        monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
        monkeypatch.setattr(torch.cuda, "is_initialized", lambda: False)
        seen = []

        def failing(dev, amp, timings=None):
            seen.append((dev, amp))
            raise RuntimeError("no cuDNN here")

        monkeypatch.setattr(startup, "prime_libraries", failing)
        t = prime_libraries_async("cuda", "off")
        assert t is not None and t.daemon
        t.join(timeout=30)
        assert not t.is_alive() and seen == [(torch.device("cuda", 0), "off")]

    def test_infer_primes_for_the_network_only(self, monkeypatch, tmp_path):
        import aramvs.pipeline.infer as infer_mod
        from aramvs.eval.baselines import PlaneSweepMVS

        calls = []
        monkeypatch.setattr(infer_mod, "prime_libraries_async", lambda dev, amp: calls.append((str(dev), amp)))

        class Stop(Exception):
            pass

        def stop(*a, **k):
            raise Stop

        monkeypatch.setattr(infer_mod, "open_scene", stop)
        model = torch.nn.Module()
        model.extract_features = lambda images: []
        model.backend = "torch"
        for m, want in ((model, [("cpu", "bf16")]), (PlaneSweepMVS(), [])):
            calls.clear()
            with pytest.raises(Stop):
                infer_mod.infer_scene(tmp_path, m, tmp_path / "out", infer_mod.InferConfig(amp="bf16"
                                      if m is model else "off"), progress=False)
            assert calls == want

    @pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
    def test_the_kernel_families_run(self, dtype):
        from aramvs.ops.startup import _torch_kernels

        _torch_kernels(torch.ones(1, 4, 3, 8, 8, dtype=dtype))  # on the CPU: the same calls, no error

    @pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
    @pytest.mark.parametrize("amp", ["bf16", "off"])
    def test_each_family_runs_on_cuda(self, amp):
        timings: dict = {}
        prime_libraries("cuda", amp, timings)
        assert set(timings) == {
            "context and inputs", "conv2d", "conv_transpose2d", "conv3d", "conv_transpose3d", "linear", "inverse",
            "torch kernels", "synchronize"}
        assert all(v >= 0 for v in timings.values())
