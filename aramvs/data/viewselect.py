"""Choosing source views and depth ranges for importers.

With sparse points (COLMAP) pairs are scored as in MVSNet: for views i and j,
``score(i, j) = sum over points p seen by both of G(theta_ij(p))`` with theta the
triangulation angle at p (degrees) and

    G(theta) = exp(-(theta - theta0)^2 / (2 sigma1^2))   if theta <= theta0
               exp(-(theta - theta0)^2 / (2 sigma2^2))   otherwise,

``theta0 = 5, sigma1 = 1, sigma2 = 10``: angles near 5 degrees score highest, smaller ones
fall off fast (little parallax), larger ones slowly (more occlusion and distortion).

Without points (Middlebury) the same G is applied to the triangulation angle at one scene
point (the bounding-box centre, or the point nearest to all optical axes), and pairs whose
baseline is (near) zero or whose optical axes differ by more than ``max_axis_angle`` are
excluded.

Depth ranges: from points, the ``percentiles`` (1, 99) of the depths of the points a view
sees, times ``near_factor`` / ``far_factor`` (0.9 / 1.1, a 10 % relative margin; the
percentiles drop outlying points, the margin covers surface the sparse points miss).
MVSNet's colmap2mvsnet uses 0.75 / 1.25, which on an SfM ring around a small object
(Middlebury dino) made the range 2.2x the calibrated one and the fused cloud collapse;
from a bounding box, the nearest and farthest corner depths times 0.95 / 1.05.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aramvs.errors import ConfigError


@dataclass(frozen=True)
class ViewScoring:
    """The triangulation-angle score and source count (MVSNet's defaults)."""

    theta0: float = 5.0
    sigma1: float = 1.0
    sigma2: float = 10.0
    num_src: int = 10

    def __post_init__(self):
        if not (self.sigma1 > 0 and self.sigma2 > 0):
            raise ConfigError(f"sigma1 and sigma2 must be positive, got {self.sigma1}, {self.sigma2}")
        if self.num_src < 1:
            raise ConfigError(f"num_src must be >= 1, got {self.num_src}")

    def g(self, theta: np.ndarray) -> np.ndarray:
        """G(theta) for angles in degrees."""
        theta = np.asarray(theta, dtype=np.float64)
        sigma = np.where(theta <= self.theta0, self.sigma1, self.sigma2)
        return np.exp(-((theta - self.theta0) ** 2) / (2 * sigma ** 2))


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-300)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(_unit(a) * _unit(b), axis=-1), -1.0, 1.0)))


def score_pairs_from_points(centres: np.ndarray, xyz: np.ndarray, track_ptr: np.ndarray, track_views: np.ndarray,
                            scoring: ViewScoring = ViewScoring(), *, chunk: int = 1 << 21) -> np.ndarray:
    """MVSNet's pair scores from sparse points.

    Args:
        centres: [N, 3] camera centres.
        xyz: [P, 3] points.
        track_ptr: [P + 1] CSR offsets: point p is seen by ``track_views[ptr[p]:ptr[p+1]]``.
        track_views: [T] view indices in 0..N-1.
        chunk: bound on the (point, view, view) triples evaluated at once (memory).

    Returns:
        [N, N] symmetric scores, zero diagonal.
    """
    N = len(centres)
    S = np.zeros((N, N))
    lengths = np.diff(track_ptr)
    for L in np.unique(lengths):
        if L < 2:
            continue
        pts = np.nonzero(lengths == L)[0]
        a, b = np.triu_indices(int(L), 1)
        step = max(1, chunk // int(L * L))
        for s in range(0, len(pts), step):
            p = pts[s:s + step]
            views = track_views[track_ptr[p][:, None] + np.arange(L)[None, :]]  # [n, L]
            rays = xyz[p][:, None, :] - centres[views]  # [n, L, 3]
            g = scoring.g(_angle_deg(rays[:, a], rays[:, b]))  # [n, pairs]
            np.add.at(S, (views[:, a].ravel(), views[:, b].ravel()), g.ravel())
    S = S + S.T
    np.fill_diagonal(S, 0.0)
    return S


def axes_centre(centres: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """The point nearest (least squares) to all optical axes: the object of a ring or
    turntable capture. Raises ConfigError when the axes are (near) parallel."""
    A = np.zeros((3, 3))
    rhs = np.zeros(3)
    for c, d in zip(centres, _unit(axes)):
        M = np.eye(3) - np.outer(d, d)
        A += M
        rhs += M @ c
    if np.linalg.cond(A) > 1e8:
        raise ConfigError("optical axes are (nearly) parallel: no scene centre; give a bounding box")
    return np.linalg.solve(A, rhs)


def score_pairs_from_geometry(centres: np.ndarray, axes: np.ndarray, target: np.ndarray,
                              scoring: ViewScoring = ViewScoring(), *, min_baseline: float = 1e-3,
                              max_axis_angle: float = 90.0) -> np.ndarray:
    """Pair scores without points: ``G`` of the triangulation angle at ``target``.

    Args:
        centres: [N, 3]; axes: [N, 3] viewing directions; target: [3] a scene point.
        min_baseline: pairs closer than this fraction of the mean distance to ``target``
            score 0 (the same viewpoint twice gives no parallax).
        max_axis_angle: pairs whose optical axes differ by more (degrees) score 0.

    Returns:
        [N, N] symmetric scores, zero diagonal.
    """
    rays = target[None, :] - centres
    theta = _angle_deg(rays[:, None, :], rays[None, :, :])
    S = scoring.g(theta)
    dist = np.linalg.norm(rays, axis=1)
    base = np.linalg.norm(centres[:, None, :] - centres[None, :, :], axis=-1)
    S[base <= min_baseline * 0.5 * (dist[:, None] + dist[None, :])] = 0.0
    S[_angle_deg(axes[:, None, :], axes[None, :, :]) > max_axis_angle] = 0.0
    np.fill_diagonal(S, 0.0)
    return S


def select_sources(scores: np.ndarray, num_src: int = 10, *, min_score: float = 0.0) -> list[list[tuple[int, float]]]:
    """For every view the (up to) ``num_src`` best-scoring others with score > min_score.

    Returns:
        per view, ``[(index, score), ...]`` best first (ties: lower index first).
    """
    out = []
    for i, row in enumerate(scores):
        order = np.argsort(-row, kind="stable")
        out.append([(int(j), float(row[j])) for j in order if j != i and row[j] > min_score][:num_src])
    return out


def depth_range_from_points(z: np.ndarray, *, percentiles: tuple[float, float] = (1.0, 99.0),
                            near_factor: float = 0.9, far_factor: float = 1.1) -> tuple[float, float] | None:
    """Robust depth range of one view from the depths ``z`` of the points it sees.

    Args:
        z: depths of the view's sparse points (non-finite and non-positive ones are ignored).
        percentiles: (low, high) in percent; points outside them do not widen the range.
        near_factor, far_factor: relative margins applied to the low / high percentile.

    Raises:
        ConfigError: unless 0 <= low < high <= 100 and 0 < near_factor <= 1 <= far_factor.

    Returns:
        ``(percentile_lo * near_factor, percentile_hi * far_factor)`` over positive depths,
        or None when no point lies in front of the camera.
    """
    if not 0 <= percentiles[0] < percentiles[1] <= 100:
        raise ConfigError(f"percentiles must satisfy 0 <= low < high <= 100, got {percentiles}")
    if not 0 < near_factor <= 1 <= far_factor:
        raise ConfigError(f"need 0 < near_factor <= 1 <= far_factor, got {near_factor}, {far_factor}")
    z = np.asarray(z, dtype=np.float64)
    z = z[np.isfinite(z) & (z > 0)]
    if z.size == 0:
        return None
    lo, hi = np.percentile(z, percentiles)
    lo, hi = float(lo * near_factor), float(hi * far_factor)
    if not hi > lo:  # a single point: widen around it
        lo, hi = float(z.min() * near_factor), float(z.max() * far_factor)
    return lo, hi


def box_corners(box_min, box_max) -> np.ndarray:
    """[8, 3] corners of an axis-aligned box."""
    lo, hi = np.asarray(box_min, np.float64), np.asarray(box_max, np.float64)
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def depth_range_from_box(E: np.ndarray, box_min, box_max, *, near_factor: float = 0.95,
                         far_factor: float = 1.05) -> tuple[float, float] | None:
    """Depth range of a camera (world-to-camera ``E`` [4, 4]) covering a box: nearest and
    farthest corner depths times the factors. None when the camera is inside or behind."""
    c = box_corners(box_min, box_max)
    z = c @ E[2, :3] + E[2, 3]
    if not z.min() > 0:
        return None
    return float(z.min() * near_factor), float(z.max() * far_factor)
