"""The ``outdoor`` family of the cluttered world: a street or plaza, walks and drone orbits."""
from __future__ import annotations

import math

import numpy as np

from aramvs.synth import meshes as M
from aramvs.synth import shapes as S
from aramvs.synth.cameras import intrinsics, look_at
from aramvs.synth.config import SynthConfig
from aramvs.synth.world_cameras import walk_cameras
from aramvs.synth.world_common import Builder, clutter, ground_height, loguniform, wall

__all__ = ["outdoor_scene"]


def outdoor_scene(cfg: SynthConfig, rng: dict, b: Builder) -> tuple:
    """Geometry of the ``outdoor`` family and its walks / drone orbits; returns (draw_cameras, scale)."""
    g, c = rng["geometry"], rng["cameras"]
    f = loguniform(g, 0.3, 1.0)  # 15 .. 50 m across
    size = 140.0 * f
    h = ground_height(g, size, g.uniform(0.0, 1.5) * f)
    b.add(M.heightfield(size, size, 96, 96, h), "ground", "heightfield", size=3.0 * f, role="ground")
    street = g.random() < 0.6
    half_w = g.uniform(5.0, 12.0) * f
    placed = []
    for i in range(int(g.integers(6, 16))):
        w, d, ht = g.uniform(4, 15) * f, g.uniform(4, 12) * f, g.uniform(3, 20) * f
        if street:
            x, y = g.uniform(-35, 35) * f, (half_w + d / 2) * (1 if g.random() < 0.5 else -1)
        else:
            a, rad = g.uniform(0, 2 * np.pi), g.uniform(14, 35) * f
            x, y = rad * math.cos(a), rad * math.sin(a)
        if any(math.hypot(x - px, y - py) < 0.6 * (max(w, d) + pr) for px, py, pr in placed):
            continue
        parts = [M.transform(M.box((w, d, ht)), t=(0, 0, ht / 2))]
        if g.random() < 0.4:  # a setback storey
            parts.append(M.transform(M.box((w * 0.7, d * 0.7, ht * 0.4)), t=(0, 0, ht + ht * 0.2)))
        bld = M.transform(M.merge(parts), M.rotation((0, 0, 1), g.normal(0, 0.15) if street else g.uniform(0, np.pi)))
        b.add(M.transform(bld, t=(x, y, float(h(x, y)) - 0.3 * f)), f"building_{i}", "box", size=min(w, ht))
        placed.append((x, y, max(w, d) / 2))
    for i in range(int(g.integers(3, 12))):  # trees
        x, y = g.uniform(-40, 40) * f, g.uniform(-40, 40) * f
        if street and abs(y) > half_w:
            continue
        trunk_h, cr = g.uniform(2.0, 4.0) * f, g.uniform(1.2, 3.0) * f
        trunk = M.transform(M.cylinder(g.uniform(0.12, 0.3) * f, trunk_h, 16), t=(0, 0, trunk_h / 2))
        crown = M.displace(M.sphere(cr, 48), S.bumps(g, cr, count=12, amplitude=0.15))
        crown = M.transform(crown, t=(0, 0, trunk_h + 0.7 * cr))
        z = float(h(x, y))
        b.add(M.transform(trunk, t=(x, y, z - 0.1 * f)), f"tree_{i}_trunk", "cylinder", size=trunk_h)
        b.add(M.transform(crown, t=(x, y, z)), f"tree_{i}_crown", "displaced_sphere", size=2 * cr)
    clutter(b, g, cfg, count=int(g.integers(6, 16)), radius=20.0 * f, size_range=(0.3 * f, 1.5 * f), ground=h,
             overlap=0.0, prefix="prop_", stack_prob=0.1)
    for k in range(int(g.integers(2, 5))):  # far planes: a skyline
        az, dist = g.uniform(0, 2 * np.pi), g.uniform(90, 200) * f
        wh = g.uniform(15, 50) * f
        b.add(wall(g.uniform(60, 160) * f, wh, (dist * math.cos(az), dist * math.sin(az), wh / 2 - 2 * f),
                    (-math.cos(az), -math.sin(az))), f"far_{k}", "plane", size=wh, role="far")
    def draw():
        fov = float(c.uniform(max(cfg.fov_range[0], 35.0), max(cfg.fov_range[1], 75.0)))
        if c.random() < 0.55:  # a walk along the street / through the plaza at eye height
            k = int(c.integers(2, 5))
            xs = np.sort(c.uniform(-30, 30, k)) * f
            ys = c.uniform(-0.6, 0.6, k) * (half_w if street else 10.0 * f)
            cams = walk_cameras(cfg, c, np.column_stack([xs, ys]), height=(1.4 * f + 0.2, 2.0 * f + 0.3), fov=fov,
                                step_range=(0.3 * f, 1.2 * f), pitch_range=(-15.0, 10.0))
            return cams, 0.3 * (1.4 * f + 0.2)  # clearance: about a quarter of the eye height
        else:  # a drone orbiting a point
            centre = np.array([c.uniform(-10, 10) * f, c.uniform(-10, 10) * f, 0.0])
            rad, alt = c.uniform(15, 40) * f, c.uniform(8, 30) * f
            span = math.radians(c.uniform(4.0, 10.0) * max(cfg.num_views - 1, 1))  # 4-10 deg a view
            a0 = c.uniform(0, 2 * np.pi)
            cams = []
            for j in range(cfg.num_views):
                a = a0 + span * j / max(cfg.num_views - 1, 1)
                eye = centre + np.array([rad * math.cos(a), rad * math.sin(a), alt * c.uniform(0.95, 1.05)])
                E = look_at(eye, centre + c.normal(0, 2.0 * f, 3), roll=math.radians(float(c.normal(0, 2.0))))
                cams.append((intrinsics(cfg.width, cfg.height, fov, principal_jitter=cfg.principal_jitter, rng=c), E))
            return tuple(cams), 0.1 * math.hypot(rad, alt)

    return draw, size / 3
