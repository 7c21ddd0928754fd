"""homography_warp_variance: Warp kernel vs torch twin, gradcheck, known answers, errors."""
from __future__ import annotations

import pytest
import torch

from aramvs import runtime
from aramvs.kernels import _launch
from aramvs.ops import _cost_volume_warp, homography_warp_variance
from aramvs.ops._cost_volume_torch import relative_projections, source_coordinates
from aramvs.bench.cases_cost_volume import CostVolumeCase, make_inputs, ring_cameras

SMALL = [
    CostVolumeCase("b1v1", 1, 1, 3, 4, 9, 11, per_pixel=False),
    CostVolumeCase("b2v3", 2, 3, 6, 5, 12, 16, per_pixel=True),
    CostVolumeCase("b1v4c9", 1, 4, 9, 3, 10, 7, per_pixel=True),  # C not a multiple of 4
    CostVolumeCase("b3v2", 3, 2, 4, 6, 8, 13, per_pixel=False),
    CostVolumeCase("b2v2c20", 2, 2, 20, 3, 9, 10, per_pixel=True),  # several planar chunks, the last partial
]


@pytest.fixture(params=["vec4", "planar", "planar-texture"])
def layout(request):
    """Run a test with each Warp kernel layout (channels-last vec4: CPU default; planar: CUDA),
    and the planar layout's forward with its sources sampled through a texture (on the CPU
    Warp's software sampler, exact: the CUDA default for 16-bit features)."""
    name = request.param
    with runtime.override(cv_layout=name.split("-")[0], cv_sampler="texture" if name.endswith("texture") else "exact"):
        yield name.split("-")[0]


def _both(inputs):
    out_w = homography_warp_variance(**inputs, backend="warp")
    out_t = homography_warp_variance(**inputs, backend="torch")
    return out_w, out_t


def _proj(K, E):
    P = torch.eye(4, dtype=torch.float64)
    P[:3, :3] = K
    return P @ E


class TestHomographyWarpVariance:
    @pytest.mark.parametrize("case", SMALL, ids=lambda c: c.name)
    @pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
    def test_matches_twin_forward_backward(self, case, dtype, layout, seed):
        inputs = make_inputs(case, dtype=dtype, seed=seed, requires_grad=True)
        out_w, out_t = _both(inputs)
        assert out_w.shape == (case.B, case.C, case.D, case.H, case.W)
        tol = dict(rtol=1e-4, atol=1e-4) if dtype == torch.float32 else dict(rtol=1e-10, atol=1e-10)
        torch.testing.assert_close(out_w, out_t, **tol, msg=f"forward differs (seed {seed})")
        g = torch.randn(out_w.shape, generator=torch.Generator().manual_seed(seed + 1), dtype=dtype)
        wrt = (inputs["ref_feat"], inputs["src_feats"], inputs["depth"])
        gw = torch.autograd.grad(out_w, wrt, g)
        gt = torch.autograd.grad(out_t, wrt, g)
        for name, a, b in zip(("ref_feat", "src_feats", "depth"), gw, gt):
            torch.testing.assert_close(a, b, **tol, msg=f"grad {name} differs (seed {seed})")

    @pytest.mark.parametrize("layout_name", ["vec4", "planar"])
    def test_tiled_cpu_launches_match_twin(self, layout_name, seed):
        """Several CPU tiles, the later ones at a non-zero channel offset, forward and backward."""
        case = CostVolumeCase("tiled", 2, 2, 20, 3, 9, 10, per_pixel=True)
        inputs = make_inputs(case, dtype=torch.float64, seed=seed, requires_grad=True)
        with runtime.override(cpu_threads=3, cv_layout=layout_name):
            if layout_name == "vec4":
                tiles = _launch.plan_tiles(-(-case.C // 4), inputs["ref_feat"])
            else:
                from aramvs.kernels import cost_volume_planar as k

                tiles = _launch.plan_tiles(-(-case.C // k.CHUNK), inputs["ref_feat"])
            assert len(tiles) == 3 and tiles[1][0] > 0, tiles
            out_w = homography_warp_variance(**inputs, backend="warp")
            g = torch.randn(out_w.shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
            wrt = (inputs["ref_feat"], inputs["src_feats"], inputs["depth"])
            gw = torch.autograd.grad(out_w, wrt, g)
        out_t = homography_warp_variance(**inputs, backend="torch")
        gt = torch.autograd.grad(out_t, wrt, g)
        torch.testing.assert_close(out_w, out_t, rtol=1e-10, atol=1e-10, msg=f"forward (seed {seed})")
        for name, a, b in zip(("ref_feat", "src_feats", "depth"), gw, gt):
            torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10, msg=f"grad {name} (seed {seed})")

    def test_partial_visibility_is_exercised(self):
        inputs = make_inputs(SMALL[1], seed=3)
        x, y, valid = source_coordinates(relative_projections(inputs["ref_proj"], inputs["src_projs"]), inputs["depth"])
        H, W = SMALL[1].H, SMALL[1].W
        inside = valid & (x >= 0) & (x <= W - 1) & (y >= 0) & (y <= H - 1)
        frac = inside.double().mean().item()
        assert 0.2 < frac < 0.98, frac

    def test_gradcheck_warp_float64(self, layout):
        case = CostVolumeCase("gc", 1, 2, 3, 2, 5, 6, per_pixel=True)
        inputs = make_inputs(case, dtype=torch.float64, seed=11, requires_grad=True)
        rp, sp = inputs["ref_proj"], inputs["src_projs"]

        def f(ref, src, depth):
            return homography_warp_variance(ref, src, rp, sp, depth, backend="warp")

        assert torch.autograd.gradcheck(f, (inputs["ref_feat"], inputs["src_feats"], inputs["depth"]))

    @pytest.mark.parametrize("case", SMALL[:3], ids=lambda c: c.name)
    @pytest.mark.parametrize("backend", ["warp", "torch"])
    def test_channels_last_output_same_values(self, case, backend, layout):
        """channels_last=True: the same volume in channels_last_3d memory (written directly by
        the vec4 kernel for B == 1), from channels-last features too, with the same gradients."""
        inputs = make_inputs(case, seed=3, requires_grad=True)
        plain = homography_warp_variance(**inputs, backend=backend)
        cl_inputs = dict(inputs, ref_feat=inputs["ref_feat"].contiguous(memory_format=torch.channels_last))
        out = homography_warp_variance(**cl_inputs, backend=backend, channels_last=True)
        assert out.is_contiguous(memory_format=torch.channels_last_3d)
        torch.testing.assert_close(out, plain, rtol=0, atol=0)
        g = torch.randn(out.shape, generator=torch.Generator().manual_seed(5))
        wrt = (inputs["ref_feat"], inputs["src_feats"], inputs["depth"])
        want = torch.autograd.grad(plain, wrt, g, retain_graph=True)
        # a contiguous gradient, and one in channels_last_3d memory (what the 3D convs give back)
        for gg in (g, g.contiguous(memory_format=torch.channels_last_3d)):
            for a, b in zip(torch.autograd.grad(out, wrt, gg, retain_graph=True), want):
                torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-6)

    @pytest.mark.parametrize("case", SMALL, ids=lambda c: c.name)
    @pytest.mark.parametrize("half", [torch.bfloat16, torch.float16], ids=str)
    @pytest.mark.parametrize("channels_last", [False, True], ids=["contiguous", "channels_last"])
    def test_16_bit_features_match_twin(self, case, half, channels_last, layout, seed):
        """bf16/fp16 features (autocast's) with float32 depths: a volume of their type, the
        float32 volume of the same feature values rounded once; gradients of their type."""
        inputs = make_inputs(case, seed=seed)
        for k in ("ref_feat", "src_feats"):
            inputs[k] = inputs[k].to(half).requires_grad_()
        inputs["depth"].requires_grad_()
        out_w = homography_warp_variance(**inputs, backend="warp", channels_last=channels_last)
        out_t = homography_warp_variance(**inputs, backend="torch", channels_last=channels_last)
        assert out_w.dtype == out_t.dtype == half
        fmt = torch.channels_last_3d if channels_last else torch.contiguous_format
        assert out_w.is_contiguous(memory_format=fmt) and out_t.is_contiguous(memory_format=fmt)
        full = homography_warp_variance(**dict(inputs, ref_feat=inputs["ref_feat"].float(),
                                               src_feats=inputs["src_feats"].float()), backend="torch")
        assert torch.equal(out_t, full.to(half))
        # float32 sums in another order: equal after rounding but where a sum lies within its
        # last bits of a rounding boundary (one 16-bit step)
        step = 2.0 ** -7 if half == torch.bfloat16 else 2.0 ** -10
        torch.testing.assert_close(out_w.float(), full, rtol=step, atol=1e-6, msg=f"forward differs (seed {seed})")
        assert (out_w != out_t).float().mean() < 0.01
        g = torch.randn(out_w.shape, generator=torch.Generator().manual_seed(seed + 1)).to(half)
        wrt = (inputs["ref_feat"], inputs["src_feats"], inputs["depth"])
        gw = torch.autograd.grad(out_w, wrt, g)
        gt = torch.autograd.grad(out_t, wrt, g)
        for name, a, b in zip(("ref_feat", "src_feats", "depth"), gw, gt):
            assert a.dtype == b.dtype == (half if name != "depth" else torch.float32)
            torch.testing.assert_close(a.float(), b.float(), rtol=4 * step, atol=1e-3 * float(b.abs().max()),
                                       msg=f"grad {name} differs (seed {seed})")

    def test_opcheck_registration(self, layout):
        case = CostVolumeCase("oc", 1, 2, 5, 3, 6, 7, per_pixel=True)
        inp = make_inputs(case, dtype=torch.float64, seed=5)
        rel = relative_projections(inp["ref_proj"], inp["src_projs"])[:, :, :3, :].reshape(-1, 12).contiguous()
        args = (inp["ref_feat"].requires_grad_(), inp["src_feats"].requires_grad_(), rel, inp["depth"].requires_grad_(),
                layout)
        # channels_last and save_mean left to their defaults, and set
        for extra in ((), (True,), (True, True), (False, True)):
            torch.library.opcheck(torch.ops.aramvs.cost_volume.default, args + extra,
                                  test_utils=("test_schema", "test_autograd_registration", "test_faketensor"))

    @pytest.mark.parametrize("backend", ["warp", "torch"])
    def test_identity_cameras_fronto_parallel(self, backend, layout):
        """All cameras identical: every view samples the same pixel at every depth."""
        B, V, C, D, H, W = 1, 3, 4, 3, 6, 8
        K = torch.tensor([[10.0, 0, 3.5], [0, 10.0, 2.5], [0, 0, 1]], dtype=torch.float64)
        P = _proj(K, torch.eye(4, dtype=torch.float64))
        g = torch.Generator().manual_seed(1)
        ref = torch.randn(B, C, H, W, dtype=torch.float64, generator=g)
        src = torch.randn(B, V, C, H, W, dtype=torch.float64, generator=g)
        depth = torch.tensor([1.0, 2.0, 5.0], dtype=torch.float64).view(1, D, 1, 1).expand(B, D, H, W)
        out = homography_warp_variance(ref, src, P.expand(B, 4, 4), P.expand(B, V, 4, 4), depth, backend=backend)
        expect = torch.cat([ref.unsqueeze(1), src], 1).var(1, unbiased=False)
        for d in range(D):
            torch.testing.assert_close(out[:, :, d], expect, rtol=1e-10, atol=1e-10)

    @pytest.mark.parametrize("backend", ["warp", "torch"])
    def test_pure_translation_integer_shift(self, backend, layout):
        """Source shifted by baseline b: at depth f*b/k the warp is an exact k-pixel shift."""
        B, C, H, W, f, b, k = 1, 3, 5, 12, 20.0, 0.5, 2
        K = torch.tensor([[f, 0, 5.0], [0, f, 2.0], [0, 0, 1]], dtype=torch.float64)
        Es = torch.eye(4, dtype=torch.float64)
        Es[0, 3] = -b  # source centre at (+b, 0, 0)
        ref = torch.randn(B, C, H, W, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
        src = torch.zeros(B, 1, C, H, W, dtype=torch.float64)
        src[..., : W - k] = ref[..., k:]  # src(u - k) = ref(u)
        z_true = f * b / k
        depth = torch.tensor([z_true, 0.7 * z_true], dtype=torch.float64).view(1, 2, 1, 1).expand(B, 2, H, W)
        out = homography_warp_variance(ref, src, _proj(K, torch.eye(4, dtype=torch.float64)).expand(B, 4, 4),
                                       _proj(K, Es).expand(B, 1, 4, 4), depth, backend=backend)
        # at the true depth the two views agree wherever u - k >= 0: zero variance
        torch.testing.assert_close(out[:, :, 0, :, k:], torch.zeros_like(out[:, :, 0, :, k:]), atol=1e-12, rtol=0)
        assert out[:, :, 1, :, k:].abs().mean() > 0.1
        # left of the image border the source samples zero: var of (ref, 0)
        torch.testing.assert_close(out[:, :, 0, :, 0], (ref[..., 0] / 2) ** 2, atol=1e-12, rtol=0)

    @pytest.mark.parametrize("backend", ["warp", "torch"])
    def test_points_behind_source_contribute_zero(self, backend, layout):
        B, C, H, W = 1, 2, 4, 5
        K = torch.tensor([[8.0, 0, 2.0], [0, 8.0, 1.5], [0, 0, 1]], dtype=torch.float64)
        Eback = torch.diag(torch.tensor([-1.0, 1.0, -1.0, 1.0], dtype=torch.float64))  # looks the other way
        Eback[2, 3] = -0.5  # and sits a bit in front of the reference
        g = torch.Generator().manual_seed(3)
        ref = torch.randn(B, C, H, W, dtype=torch.float64, generator=g, requires_grad=True)
        src = torch.randn(B, 1, C, H, W, dtype=torch.float64, generator=g, requires_grad=True)
        depth = torch.full((B, 3, H, W), 2.0, dtype=torch.float64, requires_grad=True)
        out = homography_warp_variance(ref, src, _proj(K, torch.eye(4, dtype=torch.float64)).expand(B, 4, 4),
                                       _proj(K, Eback).expand(B, 1, 4, 4), depth, backend=backend)
        r = ref.detach().unsqueeze(2).expand_as(out)
        torch.testing.assert_close(out, r * r / 2 - (r / 2) ** 2)
        gs, gd = torch.autograd.grad(out.sum(), (src, depth))
        assert gs.abs().max() == 0 and gd.abs().max() == 0

    @pytest.mark.parametrize("backend", ["warp", "torch"])
    def test_variance_is_clamped_at_zero(self, backend, layout):
        """Nearly equal views: E[f^2] - E[f]^2 rounds below zero in float32; the op clamps."""
        B, V, C, H, W = 1, 3, 6, 5, 7
        g = torch.Generator().manual_seed(6)
        base = 1000.0 + 1e-3 * torch.randn(B, C, H, W, generator=g)
        K = torch.tensor([[10.0, 0, 3.0], [0, 10.0, 2.0], [0, 0, 1]], dtype=torch.float64)
        P = _proj(K, torch.eye(4, dtype=torch.float64))
        depth = torch.full((B, 2, H, W), 2.0, requires_grad=True)
        views = base.unsqueeze(1) + 1e-3 * torch.randn(B, V, C, H, W, generator=g)
        ref = base.clone().requires_grad_()
        src = views.clone().requires_grad_()
        n = V + 1
        s, s2 = base.clone(), base * base  # the unclamped formula, accumulated view by view
        for v in range(V):
            s, s2 = s + views[:, v], s2 + views[:, v] * views[:, v]
        raw = s2 / n - (s / n) ** 2
        assert bool((raw < 0).any()), "the inputs do not exercise the clamp"
        out = homography_warp_variance(ref, src, P.expand(B, 4, 4), P.expand(B, V, 4, 4), depth, backend=backend)
        assert bool((out >= 0).all())
        gr, gs, gd = torch.autograd.grad(out.sum(), (ref, src, depth))
        assert all(bool(torch.isfinite(t).all()) for t in (gr, gs, gd))

    def test_clamped_gradient_is_zero_in_both_backends(self):
        """Where the clamp is active the gradient is zero (torch.clamp_min and the kernels)."""
        B, V, C, H, W = 1, 1, 4, 3, 4
        K = torch.tensor([[10.0, 0, 1.5], [0, 10.0, 1.0], [0, 0, 1]], dtype=torch.float64)
        P = _proj(K, torch.eye(4, dtype=torch.float64))
        base = torch.full((B, C, H, W), 0.1, dtype=torch.float32)
        depth = torch.full((B, 1, H, W), 2.0)
        ref = base.clone().requires_grad_()
        src = base.unsqueeze(1).clone().requires_grad_()
        raw = (2 * base * base) / 2 - ((2 * base) / 2) ** 2
        grads = {}
        for name, backend, lay in (("torch", "torch", None), ("vec4", "warp", "vec4"), ("planar", "warp", "planar")):
            with runtime.override(cv_layout=lay):
                out = homography_warp_variance(ref, src, P.expand(B, 4, 4), P.expand(B, V, 4, 4), depth,
                                               backend=backend)
                grads[name] = torch.autograd.grad(out.sum(), (ref, src))
        for a, b in zip(grads["vec4"], grads["torch"]):
            torch.testing.assert_close(a, b, rtol=0, atol=1e-6)
        for a, b in zip(grads["planar"], grads["torch"]):
            torch.testing.assert_close(a, b, rtol=0, atol=1e-6)
        assert float(raw.abs().max()) < 1e-6  # equal views: the exact variance is zero

    def test_non_finite_features_at_the_border_match_twin(self, layout):
        """Inf / NaN in the border pixels of a source: out-of-image taps are skipped, never
        multiplied by a zero weight, so both kernels give the twin's values (NaN where the
        twin's bilinear sample reads them, the twin's numbers elsewhere)."""
        B, C, H, W, f, b = 1, 9, 5, 12, 20.0, 0.5
        K = torch.tensor([[f, 0, 5.0], [0, f, 2.0], [0, 0, 1]], dtype=torch.float64)
        Es = torch.eye(4, dtype=torch.float64)
        Es[0, 3] = -b
        g = torch.Generator().manual_seed(4)
        ref = torch.randn(B, C, H, W, dtype=torch.float64, generator=g)
        src = torch.randn(B, 1, C, H, W, dtype=torch.float64, generator=g)
        src[..., :, 0] = float("inf")
        src[..., -1, :] = float("nan")
        depth = torch.tensor([f * b / 0.5, f * b / 1.3, f * b / 11.6], dtype=torch.float64).view(1, 3, 1, 1)
        depth = depth.expand(B, 3, H, W).contiguous()
        args = (ref, src, _proj(K, torch.eye(4, dtype=torch.float64)).expand(B, 4, 4), _proj(K, Es).expand(B, 1, 4, 4),
                depth)
        out_w = homography_warp_variance(*args, backend="warp")
        out_t = homography_warp_variance(*args, backend="torch")
        assert bool(out_t.isnan().any()) and bool(torch.isfinite(out_t).any())
        torch.testing.assert_close(out_w, out_t, rtol=1e-10, atol=1e-10, equal_nan=True)

    @pytest.mark.parametrize("backend", ["warp", "torch"])
    def test_reads_nothing_back_from_the_device(self, backend):
        """The op runs on fake tensors (no values): no isfinite/det read-backs, no host sync."""
        from torch._subclasses.fake_tensor import FakeTensorMode

        inputs = make_inputs(SMALL[1], seed=2, requires_grad=True)
        with FakeTensorMode() as mode:
            fake = {k: mode.from_tensor(v) for k, v in inputs.items()}
            out = homography_warp_variance(**fake, backend=backend)
            assert out.shape == (2, 6, 5, 12, 16)
            grads = torch.autograd.grad(out.sum(), (fake["ref_feat"], fake["src_feats"], fake["depth"]))
        assert [tuple(g.shape) for g in grads] == [tuple(inputs[k].shape) for k in ("ref_feat", "src_feats", "depth")]

    @pytest.mark.parametrize("layout_name", ["vec4", "planar"])
    def test_only_requested_gradients_are_computed(self, layout_name):
        """The backward op builds only the gradients autograd asks for; skipped ones stay zero."""
        inp = make_inputs(SMALL[-1], dtype=torch.float64, seed=4)
        rel = relative_projections(inp["ref_proj"], inp["src_projs"], dtype=torch.float64)
        rel = rel[:, :, :3, :].reshape(-1, 12).contiguous()
        args = (inp["ref_feat"], inp["src_feats"], rel, inp["depth"])
        out, mean = torch.ops.aramvs.cost_volume(*args, layout_name, False, True)
        assert mean.numel() == (out.numel() if layout_name == "planar" else 0)  # only planar keeps means
        none = out.new_empty(0)
        grad = torch.randn(out.shape, generator=torch.Generator().manual_seed(7), dtype=torch.float64)
        full = torch.ops.aramvs.cost_volume_backward(grad, *args, True, True, True, layout_name, none, none)
        assert all(bool(g.abs().sum() > 0) for g in full)
        # with the forward's means: the same gradients from one pass over the sources
        saved = torch.ops.aramvs.cost_volume_backward(grad, *args, True, True, True, layout_name, out, mean)
        for a, b in zip(saved, full):
            torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
        for want in ((False, False, True), (True, False, False), (False, True, False)):
            for o, m in ((none, none), (out, mean)):
                part = torch.ops.aramvs.cost_volume_backward(grad, *args, *want, layout_name, o, m)
                for w, p, f in zip(want, part, full):
                    if w:
                        torch.testing.assert_close(p, f, rtol=1e-12, atol=1e-12)
                    else:
                        assert not bool(p.abs().any())
        # and autograd passes the flags: only the depth requires a gradient here
        seen = []
        real = _cost_volume_warp._backward_planar if layout_name == "planar" else _cost_volume_warp._backward_vec4
        name = "_backward_planar" if layout_name == "planar" else "_backward_vec4"

        def spy(grad_, ref, src, rel_, depth, want_ref, want_src, want_depth, *saved):
            seen.append((want_ref, want_src, want_depth))
            return real(grad_, ref, src, rel_, depth, want_ref, want_src, want_depth, *saved)

        depth = inp["depth"].clone().requires_grad_()
        mp = pytest.MonkeyPatch()
        mp.setattr(_cost_volume_warp, name, spy)
        try:
            with runtime.override(cv_layout=layout_name):
                out = homography_warp_variance(inp["ref_feat"], inp["src_feats"], inp["ref_proj"], inp["src_projs"],
                                               depth, backend="warp")
                (gd,) = torch.autograd.grad(out, (depth,), grad)
        finally:
            mp.undo()
        assert seen == [(False, False, True)]
        torch.testing.assert_close(gd, full[2], rtol=1e-12, atol=1e-12)

    def test_relative_projections_round_once(self):
        """float32 cameras with float64 features: the float64 maps are not rounded to float32 on
        the way (the double rounding this used to do)."""
        rp, sp = ring_cameras(1, 2, 30, 40, dtype=torch.float32)
        once = relative_projections(rp, sp, dtype=torch.float64)
        torch.testing.assert_close(once, relative_projections(rp.double(), sp.double()), rtol=0, atol=0)
        twice = relative_projections(rp, sp).double()
        assert not torch.equal(once, twice)
        assert relative_projections(rp, sp).dtype == torch.float32

    # ------------------------------------------------------------------ error paths
    def _good(self):
        return make_inputs(SMALL[1], seed=2)

    @pytest.mark.parametrize("name,bad", [
        ("ref_feat", lambda t: t[0]),
        ("src_feats", lambda t: t[:, :, :-1]),
        ("ref_proj", lambda t: t[..., :3]),
        ("src_projs", lambda t: t[:, :1]),
        ("depth", lambda t: t[..., :-1]),
    ])
    def test_wrong_shape_names_argument(self, name, bad):
        inputs = self._good()
        inputs[name] = bad(inputs[name])
        with pytest.raises(ValueError, match=name):
            homography_warp_variance(**inputs)

    def test_16_bit_features_need_a_float32_depth(self):
        inputs = self._good()
        inputs = dict(inputs, ref_feat=inputs["ref_feat"].bfloat16(), src_feats=inputs["src_feats"].bfloat16(),
                      depth=inputs["depth"].double())
        with pytest.raises(ValueError, match="depth must be float32 with torch.bfloat16 features"):
            homography_warp_variance(**inputs)

    def test_wrong_dtype(self):
        inputs = self._good()
        inputs["src_feats"] = inputs["src_feats"].double()
        with pytest.raises(ValueError, match="src_feats"):
            homography_warp_variance(**inputs)
        inputs = self._good()
        inputs["depth"] = inputs["depth"].long()
        with pytest.raises(ValueError, match="depth"):
            homography_warp_variance(**inputs)

    def test_wrong_device(self):
        inputs = self._good()
        inputs["depth"] = inputs["depth"].to("meta")
        with pytest.raises(ValueError, match="depth"):
            homography_warp_variance(**inputs)

    @pytest.mark.parametrize("H,W", [(1, 8), (8, 1), (1, 1)])
    def test_one_pixel_wide_or_high_is_refused(self, H, W):
        inputs = make_inputs(CostVolumeCase("thin", 1, 1, 3, 2, H, W, per_pixel=False), seed=1)
        for backend in ("warp", "torch"):
            with pytest.raises(ValueError, match=r"ref_feat must be at least 2x2 pixels"):
                homography_warp_variance(**inputs, backend=backend)

    def test_layouts_agree_and_partial_chunks(self):
        """Both kernel layouts give the same volume and depth gradient (C = 20: the planar
        layout's last chunk of 8 channels is partial, the vec4 layout's last block full)."""
        inputs = make_inputs(SMALL[-1], dtype=torch.float64, seed=4, requires_grad=True)
        outs = {}
        for lay in ("vec4", "planar"):
            with runtime.override(cv_layout=lay):
                out = homography_warp_variance(**inputs, backend="warp")
                (gd,) = torch.autograd.grad(out.square().sum(), (inputs["depth"],))
            outs[lay] = (out, gd)
        for a, b in zip(outs["vec4"], outs["planar"]):
            torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10)

    def test_bad_backend(self):
        with pytest.raises(ValueError, match="backend"):
            homography_warp_variance(**self._good(), backend="cuda")


def test_ring_cameras_look_at_origin():
    rp, sp = ring_cameras(1, 4, 30, 40, dtype=torch.float64)
    origin = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
    for P in [rp[0], *sp[0]]:
        p = P @ origin
        assert abs(p[0] / p[2] - 19.5) < 1e-6 and abs(p[1] / p[2] - 14.5) < 1e-6 and p[2] > 0
