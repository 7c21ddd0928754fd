"""View selection scores and depth ranges."""
from __future__ import annotations

import numpy as np
import pytest

from aramvs.data.viewselect import (ViewScoring, axes_centre, box_corners, depth_range_from_box,
                                    depth_range_from_points, score_pairs_from_geometry, score_pairs_from_points,
                                    select_sources)
from aramvs.errors import ConfigError


class TestViewScoring:
    def test_g_known_values(self):
        s = ViewScoring()
        assert s.g(5.0) == 1.0
        assert s.g(4.0) == pytest.approx(np.exp(-0.5))  # sigma1 = 1 below theta0
        assert s.g(15.0) == pytest.approx(np.exp(-0.5))  # sigma2 = 10 above
        assert s.g(0.0) == pytest.approx(np.exp(-12.5))
        with pytest.raises(ConfigError):
            ViewScoring(sigma1=0)
        with pytest.raises(ConfigError):
            ViewScoring(num_src=0)


class TestScorePairsFromPoints:
    def test_matches_brute_force(self, rng):
        N, P = 6, 300
        centres = rng.normal(0, 3, (N, 3))
        xyz = rng.normal(0, 1, (P, 3))
        tracks = [np.sort(rng.choice(N, int(rng.integers(1, N + 1)), replace=False)) for _ in range(P)]
        ptr = np.concatenate([[0], np.cumsum([len(t) for t in tracks])])
        views = np.concatenate(tracks)
        s = ViewScoring()
        S = score_pairs_from_points(centres, xyz, ptr, views, s, chunk=50)  # small chunks: several passes
        ref = np.zeros((N, N))
        for p, t in enumerate(tracks):
            for i in t:
                for j in t:
                    if i != j:
                        a, b = xyz[p] - centres[i], xyz[p] - centres[j]
                        th = np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
                        ref[i, j] += s.g(th)
        np.testing.assert_allclose(S, ref, rtol=1e-10, atol=1e-12)

    def test_no_points(self):
        S = score_pairs_from_points(np.zeros((3, 3)), np.zeros((0, 3)), np.zeros(1, np.int64), np.zeros(0, np.int64))
        assert S.shape == (3, 3) and not S.any()


class TestSelectSources:
    def test_order_threshold_count(self):
        S = np.array([[0, 1, 3, 0], [1, 0, 2, 2], [3, 2, 0, 1], [0, 2, 1, 0]], float)
        out = select_sources(S, 2)
        assert out[0] == [(2, 3.0), (1, 1.0)]
        assert out[1] == [(2, 2.0), (3, 2.0)]  # ties: lower index first
        assert select_sources(S, 10)[0] == [(2, 3.0), (1, 1.0)]  # zero scores are not sources


class TestDepthRangeFromPoints:
    def test_percentiles_and_margins(self, rng):
        z = rng.uniform(2, 4, 1000)
        z[:5] = [-1, np.nan, 0, 100, 1e-3]
        lo, hi = depth_range_from_points(z)
        zz = z[np.isfinite(z) & (z > 0)]
        assert lo == pytest.approx(np.percentile(zz, 1) * 0.9) and hi == pytest.approx(np.percentile(zz, 99) * 1.1)
        assert depth_range_from_points(z, percentiles=(0, 100), near_factor=1, far_factor=1) == (zz.min(), zz.max())
        assert depth_range_from_points(np.array([-1.0])) is None
        lo, hi = depth_range_from_points(np.array([2.0]))
        assert lo == pytest.approx(1.8) and hi == pytest.approx(2.2)

    def test_outliers_do_not_widen(self, rng):
        # a surface at depths 2..3 seen through 300 points, plus one stray point far behind and one
        # just in front of the camera (bad triangulations): the range stays within 10 % of the surface
        # (the old 0.75 / 1.25 margins gave 1.5..3.75)
        z = np.concatenate([rng.uniform(2, 3, 300), [40.0, 0.05]])
        lo, hi = depth_range_from_points(z)
        assert 2 * 0.9 <= lo < 2.0 and 3.0 < hi <= 3 * 1.1
        assert depth_range_from_points(z[:300]) == pytest.approx((lo, hi), rel=0.01)

    @pytest.mark.parametrize("kw", [dict(percentiles=(99, 1)), dict(percentiles=(-1, 99)), dict(near_factor=1.1),
                                    dict(far_factor=0.9), dict(near_factor=0.0)])
    def test_bad_parameters(self, kw):
        with pytest.raises(ConfigError):
            depth_range_from_points(np.array([1.0, 2.0]), **kw)


class TestDepthRangeFromBox:
    def test_corners(self):
        E = np.eye(4)
        E[2, 3] = 10.0
        assert depth_range_from_box(E, [-1, -1, -1], [1, 1, 1]) == pytest.approx((9 * 0.95, 11 * 1.05))
        E[2, 3] = 0.5
        assert depth_range_from_box(E, [-1, -1, -1], [1, 1, 1]) is None
        assert box_corners([0, 0, 0], [1, 2, 3]).max(axis=0).tolist() == [1, 2, 3]


class TestAxesCentre:
    def test_ring(self, rng):
        target = rng.normal(size=3)
        a = np.linspace(0, 2 * np.pi, 8, endpoint=False)
        centres = target + np.stack([3 * np.cos(a), np.full(8, 0.5), 3 * np.sin(a)], 1)
        np.testing.assert_allclose(axes_centre(centres, target - centres), target, atol=1e-9)
        with pytest.raises(ConfigError, match="parallel"):
            axes_centre(centres, np.tile([0, 0, 1.0], (8, 1)))


class TestScorePairsFromGeometry:
    def test_angles_baseline_axes(self):
        a = np.radians([0, 5, 20, 0, 120])
        centres = np.stack([np.sin(a), np.zeros(5), -np.cos(a)], 1) * 4
        centres[3] += 1e-9  # the same viewpoint as view 0
        axes = -centres
        S = score_pairs_from_geometry(centres, axes, np.zeros(3))
        assert S[0, 1] == pytest.approx(1.0, abs=1e-6)  # 5 degrees: the optimum
        assert S[0, 2] == pytest.approx(ViewScoring().g(20.0))
        assert S[0, 3] == 0 and S[3, 0] == 0  # zero baseline
        assert S[0, 4] == 0  # axes 120 degrees apart
        np.testing.assert_allclose(S, S.T)
