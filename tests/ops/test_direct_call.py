"""The Warp ops' direct path: without autograd or torch.compile they skip the custom-op
dispatcher (whose first call imports torch._dynamo, seconds per process), same results."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from aramvs.bench import cases_hypotheses
from aramvs.bench.cases_cost_volume import CostVolumeCase, make_inputs
from aramvs.kernels import _launch
from aramvs.ops import _backend, _cost_volume_warp, _hypotheses_warp, adia_hypotheses, depth_regression
from aramvs.ops import homography_warp_variance

pytestmark = pytest.mark.skipif(not _launch.available(torch.device("cpu")), reason="Warp CPU backend missing")

ROOT = Path(__file__).resolve().parents[2]
CASE = CostVolumeCase("b2v3", 2, 3, 6, 5, 12, 16, per_pixel=True)


class TestDirectCall:
    def test_rule(self):
        x, y = torch.zeros(2), torch.zeros(2, requires_grad=True)
        assert _backend.direct_call(x)
        assert not _backend.direct_call(x, y)
        with torch.no_grad():
            assert _backend.direct_call(x, y)
        assert _backend.direct_call()

    @pytest.mark.parametrize("module,name", [(_cost_volume_warp, "cost_volume"), (_hypotheses_warp, "adia"),
                                             (_hypotheses_warp, "regression")])
    def test_same_results_as_the_registered_op(self, module, name, monkeypatch):
        def run():
            with torch.no_grad():
                if name == "cost_volume":
                    return (homography_warp_variance(**make_inputs(CASE, seed=3), backend="warp"),)
                if name == "adia":
                    return (adia_hypotheses(**cases_hypotheses.make_inputs("adia", 2, 8, 9, 13, seed=3),
                                            backend="warp"),)
                return depth_regression(**cases_hypotheses.make_inputs("regression", 2, 8, 9, 13, seed=3),
                                        backend="warp")

        direct = run()
        monkeypatch.setattr(module, "direct_call", lambda *t: False)
        through_op = run()
        assert len(direct) == len(through_op)
        for a, b in zip(direct, through_op):
            assert torch.equal(a, b)

    def test_gradients_still_go_through_the_op(self, monkeypatch):
        calls = []
        real = _cost_volume_warp._cost_volume_impl
        monkeypatch.setattr(_cost_volume_warp, "_cost_volume_impl", lambda *a: calls.append(1) or real(*a))
        inp = make_inputs(CASE, seed=4, requires_grad=True)
        out = homography_warp_variance(**inp, backend="warp")
        out.sum().backward()
        assert inp["ref_feat"].grad is not None and inp["ref_feat"].grad.abs().sum() > 0
        assert calls == [1]  # the op's body ran it (autograd recorded the op), not the direct path twice

    def test_inference_does_not_import_dynamo(self):
        code = (
            "import sys, torch\n"
            "from aramvs.model import ARAIMVSNet, ModelConfig\n"
            "m = ARAIMVSNet(ModelConfig(num_planes=(8, 8, 4, 4)), backend='warp').eval()\n"
            "img = torch.rand(1, 3, 3, 64, 64)\n"
            "K = torch.tensor([[70.0, 0, 31.5], [0, 70.0, 31.5], [0, 0, 1]]).expand(1, 3, 3, 3)\n"
            "E = torch.eye(4).repeat(1, 3, 1, 1)\n"
            "E[0, 1, 0, 3] = 0.05; E[0, 2, 0, 3] = -0.05\n"
            "with torch.no_grad():\n"
            "    m(img, K.contiguous(), E, torch.tensor([[1.0, 3.0]]))\n"
            "print('dynamo' if 'torch._dynamo' in sys.modules else 'no dynamo')\n"
        )
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        assert r.stdout.strip().splitlines()[-1] == "no dynamo"


class TestDirectBackward:
    def test_rule(self):
        from torch._subclasses.fake_tensor import FakeTensorMode

        x = torch.zeros(2)
        assert _backend.direct_backward(x, x)
        assert not _backend.direct_backward(x, torch.nn.Parameter(torch.zeros(2)))
        with FakeTensorMode() as mode:
            assert not _backend.direct_backward(mode.from_tensor(x))

    @pytest.mark.parametrize("name", ["cost_volume", "adia", "regression"])
    def test_same_gradients_as_the_registered_backward_op(self, name, monkeypatch):
        def grads():
            if name == "cost_volume":
                inp = make_inputs(CASE, seed=5, requires_grad=True)
                outs, wrt = (homography_warp_variance(**inp, backend="warp"),), [inp["ref_feat"], inp["src_feats"],
                                                                                  inp["depth"]]
            else:
                inp = cases_hypotheses.make_inputs(name, 2, 8, 9, 13, seed=5)
                wrt = [t.requires_grad_() for t in inp.values() if torch.is_tensor(t) and t.is_floating_point()]
                fn = adia_hypotheses if name == "adia" else depth_regression
                outs = fn(**inp, backend="warp")
                outs = (outs,) if torch.is_tensor(outs) else outs[:2]
            cot = [torch.randn(o.shape, generator=torch.Generator().manual_seed(6)) for o in outs]
            return torch.autograd.grad(outs, wrt, cot)

        module = _cost_volume_warp if name == "cost_volume" else _hypotheses_warp
        direct = grads()
        monkeypatch.setattr(module, "direct_backward", lambda *t: False)
        through_op = grads()
        for a, b in zip(direct, through_op, strict=True):
            assert torch.equal(a, b)


class TestOverloads:
    def test_every_launched_kernel_has_both_float_overloads(self):
        from aramvs.kernels import cost_volume, cost_volume_planar, fusion, hypotheses

        kernels = [cost_volume.cost_volume_fwd, cost_volume.cost_volume_bwd, cost_volume_planar.cost_volume_fwd_planar,
                   cost_volume_planar.cost_volume_bwd_planar, fusion.fusion_consistency, hypotheses.adia_fwd,
                   hypotheses.adia_bwd, hypotheses.regression_fwd, hypotheses.regression_bwd]
        for kernel in kernels:
            for dt in (torch.float32, torch.float64):
                assert not _launch.overload(kernel, dt).is_generic, kernel.key

    def test_a_dtype_without_overload_is_a_clear_error(self):
        from aramvs.kernels import hypotheses

        with pytest.raises(TypeError, match="regression_bwd has no overload for torch.int32"):
            _launch.overload(hypotheses.regression_bwd, torch.int32)
