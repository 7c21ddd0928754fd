"""Half-size training batches (aramvs.synth.downsample) and the stream that makes them."""
from __future__ import annotations

import pytest
import torch

from aramvs.errors import ConfigError
from aramvs.synth.downsample import half_depth, half_intrinsics, half_size_batch
from aramvs.synth.stream import StreamConfig, SynthStream

SMALL = dict(size=(64, 64), views=4, pool=2, uses_per_scene=2, supersample=1, src_pool=3)


def _K(W: int, H: int, f: float = 80.0) -> torch.Tensor:
    return torch.tensor([[f, 0.0, (W - 1) / 2 + 1.3], [0.0, 1.1 * f, (H - 1) / 2 - 0.7], [0.0, 0.0, 1.0]],
                        dtype=torch.float64)


def _plane_depth(K: torch.Tensor, H: int, W: int, n=(0.3, -0.2, 1.0), d=5.0) -> torch.Tensor:
    """Depth of the plane n . X = d seen by a camera at the origin, pixel centres at integers."""
    v, u = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij")
    rays = torch.stack([u, v, torch.ones_like(u)], -1) @ torch.linalg.inv(K).T  # z = 1
    return d / (rays @ torch.tensor(n, dtype=torch.float64))


class TestHalfIntrinsics:
    def test_pixel_centre_convention(self):
        """A point seen at full-size pixel x is seen at (x + 0.5) / 2 - 0.5 at half size."""
        K = _K(64, 48)
        X = torch.tensor([0.4, -0.3, 3.0], dtype=torch.float64)
        full, half = K @ X, half_intrinsics(K) @ X
        full, half = full[:2] / full[2], half[:2] / half[2]
        torch.testing.assert_close(half, (full + 0.5) / 2 - 0.5)

    def test_batched_shapes(self):
        K = _K(64, 48).expand(2, 3, 3, 3)
        assert half_intrinsics(K).shape == (2, 3, 3, 3)
        torch.testing.assert_close(half_intrinsics(K)[1, 2], half_intrinsics(_K(64, 48)))


class TestHalfDepth:
    def test_exact_on_a_plane(self):
        """The harmonic block mean is the plane's depth at the block centre seen with the
        halved intrinsics: the labels stay exact."""
        H, W = 48, 64
        K = _K(W, H)
        full = _plane_depth(K, H, W)[None]
        got, ok = half_depth(full, torch.ones_like(full, dtype=torch.bool), max_spread=0.5)
        want = _plane_depth(half_intrinsics(K), H // 2, W // 2)[None]
        assert ok.all()
        torch.testing.assert_close(got, want, rtol=1e-12, atol=0)

    def test_edges_and_holes_are_left_out(self):
        depth = torch.full((1, 8, 8), 2.0)
        depth[:, :, 5:] = 4.0  # a step inside the block of columns 4-5
        depth[0, 0, 0] = 0.0  # no geometry
        mask = depth > 0
        mask[0, 6, 6] = False  # unsupervised (outside the depth range)
        d, ok = half_depth(depth, mask)
        want = torch.ones(1, 4, 4, dtype=torch.bool)
        want[0, :, 2] = False
        want[0, 0, 0] = False
        want[0, 3, 3] = False
        assert torch.equal(ok, want)
        assert (d[~ok] == 0).all() and torch.allclose(d[0, 1, 0], torch.tensor(2.0))
        assert torch.allclose(d[0, 1, 3], torch.tensor(4.0))

    def test_spread_threshold(self):
        depth = torch.tensor([[[1.0, 1.015], [1.0, 1.015]]])
        mask = torch.ones_like(depth, dtype=torch.bool)
        assert half_depth(depth, mask, max_spread=0.02)[1].all()
        assert not half_depth(depth, mask, max_spread=0.01)[1].any()


class TestHalfSizeBatch:
    def _batch(self, B=2, V=3, H=8, W=12):
        g = torch.Generator().manual_seed(0)
        depth = 1.0 + torch.rand(B, H, W, generator=g) * 0.001
        return {"images": torch.rand(B, V, 3, H, W, generator=g), "intrinsics": _K(W, H).float().expand(B, V, 3, 3),
                "extrinsics": torch.eye(4).expand(B, V, 4, 4), "depth_range": torch.tensor([[0.5, 2.0]] * B),
                "depth": depth, "mask": depth > 0}

    def test_shapes_and_block_means(self):
        b = self._batch()
        h = half_size_batch(b)
        assert h["images"].shape == (2, 3, 3, 4, 6) and h["depth"].shape == h["mask"].shape == (2, 4, 6)
        torch.testing.assert_close(h["images"][1, 2, 0, 1, 2], b["images"][1, 2, 0, 2:4, 4:6].mean())
        assert torch.equal(h["extrinsics"], b["extrinsics"]) and torch.equal(h["depth_range"], b["depth_range"])
        assert h["mask"].all()

    def test_errors(self):
        with pytest.raises(ConfigError, match="unknown keys"):
            half_size_batch({**self._batch(), "supervised": True})
        with pytest.raises(ConfigError, match="even sizes"):
            half_size_batch(self._batch(H=9))


class TestStreamHalfSize:
    def test_every_batch_at_half_size(self):
        s = SynthStream(StreamConfig(families=("objects",), half_size_prob=1.0, **SMALL))
        b = s.batch(2)
        assert b["images"].shape == (2, 3, 3, 32, 32) and b["depth"].shape == (2, 32, 32)
        assert b["mask"].float().mean() > 0.1
        lo, hi = b["depth_range"][:, 0, None, None], b["depth_range"][:, 1, None, None]
        d, m = b["depth"], b["mask"]
        assert ((d >= lo) & (d <= hi))[m].all()

    def test_share_and_exact_resume(self):
        cfg = StreamConfig(families=("objects", "room"), half_size_prob=0.5, **SMALL)
        s = SynthStream(cfg)
        sizes = [s.batch(1)["images"].shape[-1] for _ in range(12)]
        assert set(sizes) == {32, 64}
        r = SynthStream(cfg, state=s.state_dict())
        for _ in range(4):
            a, b = s.batch(2), r.batch(2)
            assert all(torch.equal(a[k], b[k]) for k in a)

    def test_off_by_default_keeps_the_sequence(self):
        """half_size_prob 0 draws nothing extra: the stream is the one of before."""
        a = SynthStream(StreamConfig(families=("objects",), **SMALL)).batch(2)
        b = SynthStream(StreamConfig(families=("objects",), half_size_prob=0.0, **SMALL)).batch(2)
        assert all(torch.equal(a[k], b[k]) for k in a)

    @pytest.mark.parametrize("kw", [dict(half_size_prob=1.5), dict(half_size_prob=-0.1), dict(half_size_prob=True),
                                    dict(half_size_prob=0.5, size=(66, 65)), dict(half_max_spread=0.0)])
    def test_bad_config(self, kw):
        with pytest.raises(ConfigError, match="half"):
            StreamConfig(families=("objects",), **{**SMALL, **kw})
