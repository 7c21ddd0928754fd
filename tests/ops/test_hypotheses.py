"""ADIA hypotheses and depth regression: Warp kernels vs torch twins, gradients, known answers."""
from __future__ import annotations

import math
import zlib

import pytest
import torch

from aramvs import runtime
from aramvs.kernels import _launch
from aramvs.ops import _hypotheses_torch as ref
from aramvs.ops import _hypotheses_warp, adia_hypotheses, depth_regression
from aramvs.bench.cases_hypotheses import make_inputs

warp_cpu = pytest.mark.skipif(not _launch.available("cpu"), reason="Warp's CPU backend is not available")
# the Warp-vs-twin tests also run on CUDA where there is one (the GPU build of Warp has no CPU backend)
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def _need_warp(device: str) -> None:
    if not _launch.available(device):
        pytest.skip(f"Warp cannot run on {device} here")

DTYPES = [torch.float32, torch.float64]
TOL = {torch.float32: dict(rtol=1e-5, atol=1e-4), torch.float64: dict(rtol=1e-10, atol=1e-9)}
SIZES = [(1, 2, 1, 1), (2, 5, 3, 7), (1, 16, 9, 33), (3, 8, 4, 5)]
VARIANTS = [(m, f) for m in ("zscore", "linear") for f in ("paper", "authors")]


def _close(a: torch.Tensor, b: torch.Tensor, dtype: torch.dtype) -> None:
    """assert_close with the absolute tolerance scaled by the magnitude of ``b``.

    Depths are in millimetres (hundreds), so float32 sums carry absolute errors of that order
    times the machine epsilon, whichever backend computes them.
    """
    tol = TOL[dtype]
    scale = max(1.0, float(b.detach().abs().max())) if b.numel() else 1.0
    torch.testing.assert_close(a, b, rtol=tol["rtol"], atol=tol["atol"] * scale)


def _seed(*parts) -> int:
    """A seed that depends on the test parameters (stable across runs, unlike hash())."""
    return zlib.crc32(repr(parts).encode()) % 10_000


def _adia(inp, backend, mode="zscore", form="paper"):
    return adia_hypotheses(inp["depth"], inp["sigma"], inp["num_planes"], mode=mode, form=form, backend=backend)


class TestAdiaHypotheses:
    @pytest.mark.parametrize("dtype", DTYPES)
    @pytest.mark.parametrize("size", SIZES)
    @pytest.mark.parametrize("mode,form", VARIANTS)
    @pytest.mark.parametrize("device", DEVICES)
    def test_warp_matches_twin_forward_backward(self, dtype, size, mode, form, device):
        _need_warp(device)
        B, D, H, W = size
        seed = _seed(size, mode, form, dtype)
        inp = make_inputs("adia", B, D, H, W, device=device, dtype=dtype, seed=seed, requires_grad=True)
        out_w = _adia(inp, "warp", mode, form)
        out_t = _adia(inp, "torch", mode, form)
        assert out_w.shape == (B, D, H, W) and out_w.dtype == dtype
        _close(out_w, out_t, dtype)
        cot = torch.randn(out_w.shape, generator=torch.Generator().manual_seed(seed + 1), dtype=dtype).to(device)
        g_w = torch.autograd.grad(out_w, (inp["depth"], inp["sigma"]), cot)
        g_t = torch.autograd.grad(out_t, (inp["depth"], inp["sigma"]), cot)
        for a, b in zip(g_w, g_t):
            _close(a, b, dtype)

    @warp_cpu
    @pytest.mark.parametrize("mode,form", VARIANTS)
    @pytest.mark.parametrize("D", [2, 5, 6])
    def test_degenerate_negative_depth_matches_twin(self, mode, form, D):
        # depth < -sigma makes the step negative (the softmax maximum moves): still the twin's maths
        inp = make_inputs("adia", 2, D, 3, 4, dtype=torch.float64, seed=D, depth_range=(-5.0, -1.0))
        depth = inp["depth"].requires_grad_()
        sigma = (0.5 * inp["sigma"].abs() / 3.0).requires_grad_()
        outs = [adia_hypotheses(depth, sigma, D, mode=mode, form=form, backend=b) for b in ("warp", "torch")]
        _close(outs[0], outs[1], torch.float64)
        cot = torch.randn(outs[0].shape, generator=torch.Generator().manual_seed(D), dtype=torch.float64)
        for a, b in zip(*(torch.autograd.grad(o, (depth, sigma), cot) for o in outs)):
            _close(a, b, torch.float64)

    @warp_cpu
    @pytest.mark.parametrize("mode,form", VARIANTS)
    @pytest.mark.parametrize("backend", ["warp", "torch"])
    def test_gradcheck(self, mode, form, backend):
        # depths ~1 and sigmas at least 5 % off the kink sigma == depth (both sides occur)
        inp = make_inputs("adia", 2, 5, 3, 4, dtype=torch.float64, seed=7, requires_grad=True,
                          depth_range=(0.5, 2.0))
        assert bool((inp["sigma"] > inp["depth"]).any()) and bool((inp["sigma"] < inp["depth"]).any())
        fn = lambda d, s: adia_hypotheses(d, s, 5, mode=mode, form=form, backend=backend)  # noqa: E731
        assert torch.autograd.gradcheck(fn, (inp["depth"], inp["sigma"]), eps=1e-6, atol=1e-7)

    @warp_cpu
    def test_kink_subgradients_match_twin(self):
        # ties depth == sigma, sigma == floor, and sigma below the floor (zero gradient there)
        f = ref.SIGMA_FLOOR
        for dtype in DTYPES:
            depth = torch.tensor([[[1.0, 2.0, 0.5, 3.0]]], dtype=dtype, requires_grad=True)
            sigma = torch.tensor([[[1.0, f, 0.0, -1.0]]], dtype=dtype, requires_grad=True)
            cot = torch.linspace(-1, 2, 6 * 4, dtype=dtype).reshape(1, 6, 1, 4)
            grads = {}
            for backend in ("warp", "torch"):
                out = adia_hypotheses(depth, sigma, 6, backend=backend)
                grads[backend] = torch.autograd.grad(out, (depth, sigma), cot)
            for a, b in zip(grads["warp"], grads["torch"]):
                torch.testing.assert_close(a, b, **TOL[dtype])
            g_sigma = grads["warp"][1][0, 0]
            assert g_sigma[2] == 0 and g_sigma[3] == 0  # below the floor
            assert g_sigma[0] != 0 and g_sigma[1] != 0  # ties: the gradient flows to sigma

    @warp_cpu
    @pytest.mark.parametrize("backend", ["warp", "torch"])
    def test_known_answer(self, backend):
        # pixel 0: L=2, s=4 clips: range [0, 6], step 2; pixel 1: L=10, s=2: range [8, 12], step 4/3
        depth = torch.tensor([[[2.0, 10.0]]], dtype=torch.float64)
        sigma = torch.tensor([[[4.0, 2.0]]], dtype=torch.float64)
        D = 4
        for mode in ("zscore", "linear"):
            for form in ("paper", "authors"):
                out = adia_hypotheses(depth, sigma, D, mode=mode, form=form, backend=backend)
                for px, (L, s, low, step) in enumerate([(2.0, 4.0, 0.0, 2.0), (10.0, 2.0, 8.0, 4.0 / 3.0)]):
                    h = [low + i * step for i in range(D)]
                    mid = low + 1.5 * step
                    z = [(hi - L) if form == "paper" else abs(hi - mid) for hi in h]
                    z = [zi / s for zi in z] if mode == "zscore" else z
                    e = [math.exp(zi) for zi in z]
                    want = [hi + step * ei / sum(e) for hi, ei in zip(h, e)]
                    torch.testing.assert_close(out[0, :, 0, px], torch.tensor(want, dtype=torch.float64))

    @warp_cpu
    @pytest.mark.parametrize("backend", ["warp", "torch"])
    @pytest.mark.parametrize("form", ["paper", "authors"])
    def test_range_end_to_end_and_increasing(self, backend, form):
        inp = make_inputs("adia", 2, 8, 6, 5, dtype=torch.float64, seed=3)
        L, s = inp["depth"].clone(), inp["sigma"].clone()
        s[0, 0, :] = 50 * L[0, 0, :]  # large sigma: the lower bound clips at 0
        out = adia_hypotheses(L, s, 8, form=form, backend=backend)
        low = L - torch.minimum(L, s)
        step = (torch.minimum(L, s) + s) / 7
        assert bool((out[:, 1:] - out[:, :-1] > 0).all())
        assert bool((out[:, 0] >= low).all()) and bool((out[:, 0] < low + step).all())
        assert bool((out[:, -1] >= L + s).all()) and bool((out[:, -1] < L + s + step).all())
        clipped = s > L
        assert bool(clipped[0, 0].all()) and bool((~clipped).any())
        assert bool((out[:, 0][clipped] < step[clipped]).all())  # starts within one step of 0
        # every plane lies in [h_i, h_i + step)
        i = torch.arange(8, dtype=L.dtype).view(1, 8, 1, 1)
        h = low.unsqueeze(1) + i * step.unsqueeze(1)
        assert bool((out >= h).all()) and bool((out < h + step.unsqueeze(1)).all())

    @warp_cpu
    @pytest.mark.parametrize("backend", ["warp", "torch"])
    def test_linear_differs_from_zscore_unless_sigma_is_one(self, backend):
        depth = torch.full((1, 2, 2), 3.0, dtype=torch.float64)
        sigma = torch.tensor([[[1.0, 1.0], [0.5, 2.5]]], dtype=torch.float64)
        zs = adia_hypotheses(depth, sigma, 6, mode="zscore", backend=backend)
        li = adia_hypotheses(depth, sigma, 6, mode="linear", backend=backend)
        torch.testing.assert_close(zs[0, :, 0], li[0, :, 0], rtol=0, atol=0)
        assert float((zs[0, :, 1] - li[0, :, 1]).abs().amax(0).min()) > 1e-3

    @warp_cpu
    def test_non_contiguous_inputs(self):
        inp = make_inputs("adia", 2, 6, 5, 4, dtype=torch.float64, seed=9)
        depth = inp["depth"].transpose(1, 2).requires_grad_()  # [2, 4, 5], not contiguous
        sigma = inp["sigma"].transpose(1, 2)
        outs = [adia_hypotheses(depth, sigma, 6, backend=b) for b in ("warp", "torch")]
        _close(outs[0], outs[1], torch.float64)
        cot = torch.rand(outs[0].shape, dtype=torch.float64, generator=torch.Generator().manual_seed(9))
        cot = cot.transpose(2, 3).contiguous().transpose(2, 3)
        (g_w,), (g_t,) = (torch.autograd.grad(o, depth, cot) for o in outs)
        _close(g_w, g_t, torch.float64)

    @warp_cpu
    @pytest.mark.parametrize("mode,form", [("zscore", "paper"), ("linear", "authors")])
    def test_tiled_cpu_launches_match_twin(self, mode, form, seed):
        """Three CPU tiles, two at a non-zero pixel offset, forward and backward."""
        inp = make_inputs("adia", 1, 4, 100, 124, dtype=torch.float64, seed=seed, requires_grad=True)
        with runtime.override(cpu_threads=3):
            tiles = _launch.plan_tiles(100 * 124, inp["depth"], min_tile=_hypotheses_warp.MIN_TILE_PIXELS)
            assert len(tiles) == 3 and tiles[1][0] > 0, tiles
            out_w = _adia(inp, "warp", mode, form)
            cot = torch.randn(out_w.shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
            g_w = torch.autograd.grad(out_w, (inp["depth"], inp["sigma"]), cot)
        out_t = _adia(inp, "torch", mode, form)
        g_t = torch.autograd.grad(out_t, (inp["depth"], inp["sigma"]), cot)
        _close(out_w, out_t, torch.float64)
        for a, b in zip(g_w, g_t):
            _close(a, b, torch.float64)

    @warp_cpu
    def test_custom_op_registration(self):
        # schema, fake tensor, autograd registration and AOT dispatch (what torch.compile needs)
        a = make_inputs("adia", 1, 3, 2, 3, dtype=torch.float64, seed=4, requires_grad=True)
        torch.library.opcheck(torch.ops.aramvs.adia_hypotheses.default, (a["depth"], a["sigma"], 3, True, False))

    @pytest.mark.parametrize("kwargs,name", [
        (dict(depth=torch.ones(2, 3)), "depth"),
        (dict(sigma=torch.ones(1, 3, 5)), "sigma"),
        (dict(depth=torch.ones(1, 3, 4, dtype=torch.float16)), "depth"),
        (dict(sigma=torch.ones(1, 3, 4, dtype=torch.int32)), "sigma"),
        (dict(sigma=torch.ones(1, 3, 4, dtype=torch.float64)), "sigma"),
        (dict(sigma=torch.ones(1, 3, 4, device="meta")), "sigma"),
        (dict(depth=[[1.0]]), "depth"),
        (dict(num_planes=1), "num_planes"),
        (dict(num_planes=0), "num_planes"),
        (dict(num_planes=4.0), "num_planes"),
        (dict(mode="gauss"), "mode"),
        (dict(form="paper2"), "form"),
        (dict(backend="cuda"), "backend"),
    ])
    def test_errors_name_the_argument(self, kwargs, name):
        args = dict(depth=torch.ones(1, 3, 4), sigma=torch.ones(1, 3, 4), num_planes=4)
        args.update(kwargs)
        opts = {k: args.pop(k) for k in ("mode", "form", "backend") if k in args}
        with pytest.raises(ValueError, match=name):
            adia_hypotheses(args["depth"], args["sigma"], args["num_planes"], **opts)


def _near_integer_index(prob, tol=1e-4):
    """Pixels whose expected plane index is within ``tol`` of an integer (floor is a tie)."""
    idx = torch.arange(prob.shape[1], dtype=prob.dtype).view(1, -1, 1, 1)
    e = (prob * idx).sum(1)
    return (e - e.round()).abs() < tol


@pytest.fixture(params=["default", "per_plane"])
def regression_bwd_kernel(request, monkeypatch):
    """Each Warp regression test runs with the device's default backward kernel (on the CPU
    the per-pixel one) and with the per-(pixel, plane) kernel that CUDA uses."""
    if request.param == "per_plane":
        monkeypatch.setattr(_hypotheses_warp, "REGRESSION_BWD_PER_PLANE", True)
    return request.param


class TestDepthRegression:
    @pytest.mark.parametrize("dtype", DTYPES)
    @pytest.mark.parametrize("size", SIZES)
    @pytest.mark.parametrize("which", ["both", "depth", "sigma"])
    @pytest.mark.parametrize("device", DEVICES)
    def test_warp_matches_twin_forward_backward(self, dtype, size, which, device, regression_bwd_kernel):
        _need_warp(device)
        B, D, H, W = size
        seed = _seed(size, which, dtype)
        inp = make_inputs("regression", B, D, H, W, device=device, dtype=dtype, seed=seed, requires_grad=True)
        args = (inp["prob"], inp["hypotheses"])
        out_w = depth_regression(*args, sigma_scale=1.3, backend="warp")
        out_t = depth_regression(*args, sigma_scale=1.3, backend="torch")
        tie = _near_integer_index(inp["prob"].detach().cpu()).to(device)
        for a, b in zip(out_w[:2], out_t[:2]):
            assert a.shape == (B, H, W) and a.dtype == dtype
            _close(a, b, dtype)
        _close(out_w[2][~tie], out_t[2][~tie], dtype)
        assert not out_w[2].requires_grad and not out_t[2].requires_grad
        gen = torch.Generator().manual_seed(seed + 1)
        cots = [torch.randn(B, H, W, generator=gen, dtype=dtype).to(device) for _ in range(2)]
        pick = {"both": (0, 1), "depth": (0,), "sigma": (1,)}[which]
        grads = []
        for out in (out_w, out_t):
            loss = sum((out[k] * cots[k]).sum() for k in pick)
            grads.append(torch.autograd.grad(loss, args))
        for a, b in zip(*grads):
            _close(a, b, dtype)

    @warp_cpu
    @pytest.mark.parametrize("backend", ["warp", "torch"])
    def test_gradcheck(self, backend, regression_bwd_kernel):
        inp = make_inputs("regression", 2, 5, 2, 3, dtype=torch.float64, seed=11, requires_grad=True,
                          depth_range=(1.0, 3.0))
        fn = lambda p, d: depth_regression(p, d, backend=backend)[:2]  # noqa: E731
        assert torch.autograd.gradcheck(fn, (inp["prob"], inp["hypotheses"]), eps=1e-6, atol=1e-7)

    @warp_cpu
    @pytest.mark.parametrize("which", ["both", "depth", "sigma"])
    def test_eager_function_and_custom_op_give_the_same_gradients(self, which, monkeypatch):
        """Eager training runs the regression as an autograd.Function (less host time);
        torch.compile runs the registered custom op. Same forward and backward functions:
        the same numbers, whichever outputs the loss uses; gradcheck through the op too."""
        inp = make_inputs("regression", 2, 5, 3, 4, dtype=torch.float64, seed=12, requires_grad=True,
                          depth_range=(1.0, 3.0))
        args = (inp["prob"], inp["hypotheses"])
        pick = {"both": (0, 1), "depth": (0,), "sigma": (1,)}[which]
        calls = []
        real = _hypotheses_warp._regression_op

        def run():
            out = depth_regression(*args, sigma_scale=1.2, backend="warp")
            return out, torch.autograd.grad(sum(out[k].sum() * (k + 1) for k in pick), args)

        monkeypatch.setattr(torch.ops.aramvs, "depth_regression", lambda *a: calls.append(1) or real(*a),
                            raising=False)
        eager = run()
        assert calls == []  # not through the custom op
        monkeypatch.setattr(_hypotheses_warp, "direct_backward", lambda *t: False)
        through_op = run()
        assert calls == [1]
        for a, b in zip(eager[0] + eager[1], through_op[0] + through_op[1]):
            assert torch.equal(a, b)
        fn = lambda p, d: depth_regression(p, d, backend="warp")[:2]  # noqa: E731
        assert torch.autograd.gradcheck(fn, args, eps=1e-6, atol=1e-7)

    @warp_cpu
    def test_eager_function_checks_in_place_changes(self):
        inp = make_inputs("regression", 1, 4, 2, 3, seed=13, requires_grad=True)
        prob = inp["prob"].detach().clone().requires_grad_()
        p = prob * 1.0
        depth = depth_regression(p, inp["hypotheses"], backend="warp")[0]
        with torch.no_grad():
            p.mul_(2.0)
        with pytest.raises(RuntimeError, match="modified by an inplace operation"):
            depth.sum().backward()

    @warp_cpu
    @pytest.mark.parametrize("backend", ["warp", "torch"])
    def test_known_answers(self, backend):
        D, scale = 6, 1.5
        planes = (2.0 + 0.5 * torch.arange(D, dtype=torch.float64)).view(1, D, 1, 1).expand(1, D, 2, 3).contiguous()
        # uniform probabilities over equally spaced planes: depth = mean, sigma = 1.5 * std
        prob = torch.full_like(planes, 1.0 / D)
        depth, sigma, conf = depth_regression(prob, planes, sigma_scale=scale, backend=backend)
        std = math.sqrt(sum((0.5 * j - 1.25) ** 2 for j in range(D)) / D)
        torch.testing.assert_close(depth, torch.full_like(depth, 3.25))
        torch.testing.assert_close(sigma, torch.full_like(sigma, scale * std))
        torch.testing.assert_close(conf, torch.full_like(conf, 4.0 / D))  # k = floor(2.5) = 2: planes 1..4
        # one-hot at plane j: depth = that plane, sigma at the floor (zero gradient), confidence 1
        for j in (0, 2, D - 1):
            prob = torch.zeros_like(planes)
            prob[:, j] = 1.0
            prob.requires_grad_()
            depth, sigma, conf = depth_regression(prob, planes, sigma_scale=scale, backend=backend)
            torch.testing.assert_close(depth, torch.full_like(depth, 2.0 + 0.5 * j))
            torch.testing.assert_close(sigma, torch.full_like(sigma, scale * math.sqrt(ref.VAR_FLOOR)))
            torch.testing.assert_close(conf, torch.ones_like(conf))
            (g,) = torch.autograd.grad(sigma.sum(), prob)
            assert bool((g == 0).all())
        # mass 0.7 at plane 0 and 0.3 at plane 5: k = floor(1.5) = 1, window 0..3 holds 0.7
        prob = torch.zeros_like(planes)
        prob[:, 0], prob[:, 5] = 0.7, 0.3
        torch.testing.assert_close(depth_regression(prob, planes, backend=backend)[2], torch.full_like(conf, 0.7))
        prob[:, 0], prob[:, 5] = 0.3, 0.7  # k = floor(3.5) = 3, window 2..5 holds 0.7
        torch.testing.assert_close(depth_regression(prob, planes, backend=backend)[2], torch.full_like(conf, 0.7))

    @warp_cpu
    @pytest.mark.parametrize("wanted", ["prob", "hypotheses"])
    def test_gradient_only_where_wanted(self, wanted, monkeypatch, regression_bwd_kernel):
        """Only the input that requires grad gets a gradient computed (the other is never
        built: the backward op returns an empty stand-in), and it matches the twin's."""
        inp = make_inputs("regression", 1, 4, 3, 5, seed=2)
        args = {"prob": inp["prob"], "hypotheses": inp["hypotheses"]}
        args[wanted] = args[wanted].clone().requires_grad_()
        seen = []
        real = _hypotheses_warp._regression_backward

        def spy(*a):
            g_prob, g_hyp = real(*a)
            seen.append((a[7], a[8], g_prob.numel(), g_hyp.numel()))  # want_prob, want_hyp
            return g_prob, g_hyp

        monkeypatch.setattr(_hypotheses_warp, "_regression_backward", spy)
        depth, sigma, _ = depth_regression(args["prob"], args["hypotheses"], backend="warp")
        (g,) = torch.autograd.grad(depth.sum() + sigma.sum(), args[wanted])
        n = inp["prob"].numel()
        assert seen == ([(True, False, n, 0)] if wanted == "prob" else [(False, True, 0, n)])
        d_t, s_t, _ = depth_regression(args["prob"], args["hypotheses"], backend="torch")
        (g_t,) = torch.autograd.grad(d_t.sum() + s_t.sum(), args[wanted])
        _close(g, g_t, torch.float32)

    @warp_cpu
    def test_tiled_cpu_launches_match_twin(self, seed, regression_bwd_kernel):
        """Three CPU tiles, two at a non-zero pixel offset, forward and backward."""
        inp = make_inputs("regression", 2, 5, 96, 130, dtype=torch.float64, seed=seed, requires_grad=True)
        args = (inp["prob"], inp["hypotheses"])
        with runtime.override(cpu_threads=3):
            tiles = _launch.plan_tiles(96 * 130, inp["prob"], min_tile=_hypotheses_warp.MIN_TILE_PIXELS)
            assert len(tiles) == 3 and tiles[1][0] > 0, tiles
            out_w = depth_regression(*args, backend="warp")
            gen = torch.Generator().manual_seed(seed)
            cots = [torch.randn(2, 96, 130, generator=gen, dtype=torch.float64) for _ in range(2)]
            g_w = torch.autograd.grad((out_w[0] * cots[0]).sum() + (out_w[1] * cots[1]).sum(), args)
        out_t = depth_regression(*args, backend="torch")
        g_t = torch.autograd.grad((out_t[0] * cots[0]).sum() + (out_t[1] * cots[1]).sum(), args)
        tie = _near_integer_index(inp["prob"].detach())
        for a, b in zip(out_w[:2], out_t[:2]):
            _close(a, b, torch.float64)
        _close(out_w[2][~tie], out_t[2][~tie], torch.float64)
        for a, b in zip(g_w, g_t):
            _close(a, b, torch.float64)

    @warp_cpu
    def test_non_contiguous_inputs(self):
        inp = make_inputs("regression", 1, 5, 4, 6, dtype=torch.float64, seed=8)
        prob = inp["prob"].transpose(2, 3).requires_grad_()  # [1, 5, 6, 4], not contiguous
        hyp = inp["hypotheses"].transpose(2, 3)
        outs = [depth_regression(prob, hyp, backend=b) for b in ("warp", "torch")]
        for a, b in zip(*outs):
            _close(a, b, torch.float64)
        cot = torch.rand(1, 4, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(8)).transpose(1, 2)
        (g_w,), (g_t,) = (torch.autograd.grad(o[0] + 2 * o[1], prob, cot) for o in outs)
        _close(g_w, g_t, torch.float64)

    @warp_cpu
    def test_custom_op_registration(self):
        # schema, fake tensor, autograd registration and AOT dispatch (what torch.compile needs)
        inp = make_inputs("regression", 1, 3, 2, 3, dtype=torch.float64, seed=4, requires_grad=True)
        torch.library.opcheck(torch.ops.aramvs.depth_regression.default, (inp["prob"], inp["hypotheses"], 1.5))

    @pytest.mark.parametrize("kwargs,name", [
        (dict(prob=torch.ones(1, 3, 4)), "prob"),
        (dict(hypotheses=torch.ones(1, 5, 3, 4)), "hypotheses"),
        (dict(prob=torch.ones(1, 0, 3, 4), hypotheses=torch.ones(1, 0, 3, 4)), "prob"),
        (dict(prob=torch.ones(1, 4, 3, 4, dtype=torch.int64)), "prob"),
        (dict(hypotheses=torch.ones(1, 4, 3, 4, dtype=torch.float64)), "hypotheses"),
        (dict(hypotheses=torch.ones(1, 4, 3, 4, device="meta")), "hypotheses"),
        (dict(sigma_scale=0.0), "sigma_scale"),
        (dict(sigma_scale=float("nan")), "sigma_scale"),
        (dict(sigma_scale="1.5"), "sigma_scale"),
        (dict(backend="gpu"), "backend"),
    ])
    def test_errors_name_the_argument(self, kwargs, name):
        args = dict(prob=torch.full((1, 4, 3, 4), 0.25), hypotheses=torch.ones(1, 4, 3, 4))
        args.update(kwargs)
        opts = {k: args.pop(k) for k in ("sigma_scale", "backend") if k in args}
        with pytest.raises(ValueError, match=name):
            depth_regression(args["prob"], args["hypotheses"], **opts)
