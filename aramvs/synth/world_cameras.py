"""Camera paths of the cluttered world (:mod:`aramvs.synth.world`): hand-held walks along a
smooth path, and the redraw of cameras that geometry blocks."""
from __future__ import annotations

import math

import numpy as np

from aramvs.synth import meshes as M
from aramvs.synth.cameras import intrinsics, look_at
from aramvs.synth.config import SynthConfig

__all__ = ["catmull_rom", "clear_cameras", "walk_cameras"]


def catmull_rom(points: np.ndarray, samples: int) -> np.ndarray:
    """``samples`` points along a Catmull-Rom spline through ``points`` [K, 3] (ends clamped)."""
    p = np.concatenate([points[:1], points, points[-1:]])
    segs = len(points) - 1
    t = np.linspace(0, segs, samples)
    i = np.minimum(t.astype(int), segs - 1)
    u = (t - i)[:, None]
    p0, p1, p2, p3 = p[i], p[i + 1], p[i + 2], p[i + 3]
    return 0.5 * ((2 * p1) + (-p0 + p2) * u + (2 * p0 - 5 * p1 + 4 * p2 - p3) * u ** 2 + (-p0 + 3 * p1 - 3 * p2 + p3) * u ** 3)


def walk_cameras(cfg: SynthConfig, c: np.random.Generator, waypoints: np.ndarray, *, height, fov: float,
                 step_range, pitch_range, look_at_point=None) -> tuple:
    """Hand-held views along a smooth path through ``waypoints`` [K, 2] (xy).

    Consecutive views are ``step_range`` apart (the path is cut to fit ``num_views``); the
    camera mostly looks along the path, with a slowly varying yaw offset (up to 30 deg),
    pitch and roll, or at ``look_at_point`` when given.
    """
    n = cfg.num_views
    dense = catmull_rom(np.column_stack([waypoints, np.zeros(len(waypoints))]), 400)
    seg = np.linalg.norm(np.diff(dense, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    step = float(c.uniform(*step_range))
    length = min(arc[-1], step * (n - 1))
    s0 = c.uniform(0, max(arc[-1] - length, 0.0))
    s = s0 + np.linspace(0, length, n)
    pos = np.stack([np.interp(s, arc, dense[:, k]) for k in range(2)], 1)
    tang = np.stack([np.interp(np.minimum(s + 1e-3 * max(length, 1e-6) + 1e-6, arc[-1]), arc, dense[:, k]) for k in range(2)], 1) - pos
    phase = c.uniform(0, 2 * np.pi, 3)
    # yaw, pitch and height drift by 0.3-1.2 cycles per 60 steps, however many views are drawn
    freq = c.uniform(0.3, 1.2, 3) / max(60.0 * step, 1e-6) * 2 * np.pi
    yaw_amp = math.radians(c.uniform(0.0, 30.0))
    z0 = float(c.uniform(*height))
    cams = []
    for k in range(n):
        eye = np.array([pos[k, 0], pos[k, 1], z0 + 0.05 * z0 * math.sin(freq[2] * s[k] + phase[2])])
        if look_at_point is not None:
            tgt = np.asarray(look_at_point, float) + c.normal(0, 0.05, 3) * z0
        else:
            t = tang[k] / max(np.linalg.norm(tang[k]), 1e-12)
            yaw = math.atan2(t[1], t[0]) + yaw_amp * math.sin(freq[0] * s[k] + phase[0])
            pitch = math.radians(np.interp(math.sin(freq[1] * s[k] + phase[1]), [-1, 1], pitch_range))
            d = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])
            tgt = eye + d
        E = look_at(eye, tgt, roll=math.radians(float(c.normal(0, 2.5))))
        cams.append((intrinsics(cfg.width, cfg.height, fov, principal_jitter=cfg.principal_jitter, rng=c), E))
    return tuple(cams)


def clear_cameras(cfg: SynthConfig, mesh: M.TriMesh, draw) -> tuple:
    """Cameras from ``draw`` (a family's camera draw: () -> (cameras, clearance distance)) that
    no geometry blocks.

    The first draw is kept when no view is blocked (:func:`aramvs.synth.clearance.blocked_views`:
    inside a closed surface, behind a one-sided wall, or pressed against a surface); otherwise
    the cameras are drawn again, up to ``cfg.clearance_retries`` times, from the same seeded
    stream, and the first unblocked draw (else the least blocked one) is kept.
    ``clearance_retries = 0`` keeps the first draw unprobed.
    """
    from aramvs.synth.clearance import ClearanceConfig, MeshProbe, blocked_views

    cams, near = draw()
    if cfg.clearance_retries <= 0:
        return cams
    rule = ClearanceConfig(max_back=cfg.clearance_max_back, max_near=cfg.clearance_max_near,
                           retries=cfg.clearance_retries)
    probe = MeshProbe(mesh)  # the geometry stays; only the cameras are drawn again
    best = None
    for attempt in range(rule.retries + 1):
        n = int(blocked_views(probe.views(cams, grid=rule.grid), near, rule).sum())
        if best is None or n < best[0]:
            best = (n, cams)
        if n == 0 or attempt == rule.retries:
            break
        cams, near = draw()
    return best[1]
