"""The planar cost volume's texture sampler (``aramvs/ops/_cost_volume_tex.py``): when it is
chosen, that it runs, its texels, and that gradients do not depend on it. Its values are
checked against the twin by every test of ``test_cost_volume.py`` that takes ``layout``
(the "planar-texture" case)."""
from __future__ import annotations

import pytest
import torch

from aramvs import runtime
from aramvs.bench.cases_cost_volume import CostVolumeCase, make_inputs
from aramvs.ops import homography_warp_variance

SMALL = [
    CostVolumeCase("b2v3", 2, 3, 6, 5, 12, 16, per_pixel=True),
    CostVolumeCase("b2v2c20", 2, 2, 20, 3, 9, 10, per_pixel=True),  # several planar chunks, the last partial
]


class TestTextureSampler:
    """When the texture sampler is chosen, that it runs, its texels, and that gradients do
    not depend on it."""

    @staticmethod
    def _stand_in(device, dtype, depth_dtype=torch.float32, shape=(1, 2, 32, 240, 320), D=64):
        from types import SimpleNamespace

        B, V, C, H, W = shape
        ref = SimpleNamespace(device=torch.device(device), dtype=dtype, shape=(B, C, H, W))
        src = SimpleNamespace(shape=shape)
        return ref, src, SimpleNamespace(dtype=depth_dtype, shape=(B, D, H, W))

    def test_default_not_where_the_means_are_kept(self):
        from aramvs.ops import _cost_volume_tex

        with runtime.override(cv_sampler=None):
            assert _cost_volume_tex.sampler(*self._stand_in("cuda", torch.bfloat16), save_mean=True) == "exact"
        with runtime.override(cv_sampler="texture"):
            assert _cost_volume_tex.sampler(*self._stand_in("cuda", torch.bfloat16), save_mean=True) == "texture"

    def test_default_only_for_many_samples(self):
        from aramvs.ops import _cost_volume_tex

        with runtime.override(cv_sampler=None):
            # 2 views x 32 x 16 x 120 x 160 = 19.7 M source samples: below MIN_SAMPLES
            assert _cost_volume_tex.sampler(*self._stand_in("cuda", torch.bfloat16, shape=(1, 2, 32, 120, 160),
                                                            D=16)) == "exact"
            with runtime.override(cv_sampler="texture"):  # asked for: whatever the size
                assert _cost_volume_tex.sampler(*self._stand_in("cuda", torch.bfloat16, shape=(1, 2, 32, 120, 160),
                                                                D=16)) == "texture"

    @pytest.mark.parametrize("device,dtype,want", [
        ("cuda", torch.bfloat16, "texture"), ("cuda", torch.float16, "texture"), ("cuda", torch.float32, "exact"),
        ("cpu", torch.bfloat16, "exact"), ("cpu", torch.float32, "exact"),
    ])
    def test_default_choice(self, device, dtype, want):
        from aramvs.ops import _cost_volume_tex

        with runtime.override(cv_sampler=None):
            assert _cost_volume_tex.sampler(*self._stand_in(device, dtype)) == want

    def test_asked_for_but_not_possible(self):
        from aramvs.ops import _cost_volume_tex

        with runtime.override(cv_sampler="texture"):
            assert _cost_volume_tex.sampler(*self._stand_in("cpu", torch.float32)) == "texture"
            assert _cost_volume_tex.sampler(*self._stand_in("cpu", torch.float64, torch.float64)) == "exact"
            # 2 views x 8 groups of 4 channels x 4097 rows: past the 65536 rows of a texture
            tall = self._stand_in("cuda", torch.bfloat16, shape=(1, 2, 32, 4096, 64))
            assert _cost_volume_tex.sampler(*tall) == "exact"
        with runtime.override(cv_sampler="exact"):
            assert _cost_volume_tex.sampler(*self._stand_in("cuda", torch.bfloat16)) == "exact"

    @pytest.mark.parametrize("sampler,calls", [("texture", 1), ("exact", 0)])
    def test_texture_kernel_runs_when_chosen(self, sampler, calls, monkeypatch):
        from aramvs.ops import _cost_volume_tex

        seen = []
        real = _cost_volume_tex.forward_texture
        monkeypatch.setattr(_cost_volume_tex, "forward_texture", lambda *a: seen.append(1) or real(*a))
        inputs = make_inputs(SMALL[0], dtype=torch.bfloat16, seed=3)
        with runtime.override(cv_layout="planar", cv_sampler=sampler):
            homography_warp_variance(**inputs, backend="warp")
        assert len(seen) == calls

    def test_texel_stack(self):
        """Tile t = (view, group of 4 channels) holds its channels in rows t * (H + 1) ..
        t * (H + 1) + H - 1, then a zero row; channels past C are zero."""
        from aramvs.ops._cost_volume_tex import _stack

        BV, C, H, W = 3, 6, 4, 5
        src = torch.randn(BV, C, H, W)
        texels = _stack(src, H, W)
        G = 2
        assert texels.shape == (BV * G * (H + 1), W, 4)
        tiles = texels.view(BV, G, H + 1, W, 4)
        assert not tiles[:, :, H].any()
        for n in range(BV):
            for c in range(C):
                torch.testing.assert_close(tiles[n, c // 4, :H, :, c % 4], src[n, c], rtol=0, atol=0)
        assert not tiles[:, 1, :H, :, 2:].any()  # channels 6 and 7 do not exist

    def test_16_bit_features_give_half_texels_and_saturate(self):
        """bf16 features become float16 texels (the same values within float16's range, the
        largest finite float16 beyond it); float16 features stay as they are."""
        from aramvs.ops._cost_volume_tex import HALF_MAX, _stack

        src = torch.randn(2, 4, 3, 5).to(torch.bfloat16)
        src[0, 1, 2, 3], src[1, 0, 0, 0] = 1e6, -3e38
        texels = _stack(src, 3, 5)
        assert texels.dtype == torch.float16
        tiles = texels.view(2, 1, 4, 5, 4)
        assert tiles[0, 0, 2, 3, 1].item() == HALF_MAX and tiles[1, 0, 0, 0, 0].item() == -HALF_MAX
        want = src.float().clamp(-HALF_MAX, HALF_MAX).to(torch.float16)
        torch.testing.assert_close(tiles[:, 0, :3].permute(0, 3, 1, 2), want, rtol=0, atol=0)
        assert _stack(src.float().to(torch.float16), 3, 5).dtype == torch.float16

    @pytest.mark.parametrize("save_mean", [True, False])
    @pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
    def test_gradients_do_not_depend_on_the_sampler(self, dtype, save_mean):
        """The backward is exact whichever sampler made the forward: after a texture forward
        it recomputes the means (none are kept from it), else it may take the exact
        forward's (cv_save_mean)."""
        case = SMALL[1]
        grads = {}
        for sampler in ("exact", "texture"):
            inputs = make_inputs(case, dtype=dtype, seed=5, requires_grad=True)
            with runtime.override(cv_layout="planar", cv_sampler=sampler, cv_save_mean=save_mean):
                out = homography_warp_variance(**inputs, backend="warp")
                g = torch.randn(out.shape, generator=torch.Generator().manual_seed(6)).to(out.dtype)
                grads[sampler] = torch.autograd.grad(out, (inputs["ref_feat"], inputs["src_feats"], inputs["depth"]), g)
        for a, b in zip(grads["exact"], grads["texture"]):
            if save_mean:  # the exact forward's means against recomputed ones: rounding apart
                torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
            else:
                torch.testing.assert_close(a, b, rtol=0, atol=0)
