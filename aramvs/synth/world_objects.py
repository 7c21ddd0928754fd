"""The ``objects`` / ``weak`` families of the cluttered world: a DTU-like object ring."""
from __future__ import annotations

import math

import numpy as np

from aramvs.synth import meshes as M
from aramvs.synth import shapes as S
from aramvs.synth.cameras import intrinsics, look_at
from aramvs.synth.config import SynthConfig
from aramvs.synth.world_common import Builder, clutter, ground_height, loguniform, wall

__all__ = ["objects_scene"]


def objects_scene(cfg: SynthConfig, rng: dict, b: Builder) -> tuple:
    """Geometry of the ``objects`` / ``weak`` families; returns (draw_cameras, scale) (see :func:`aramvs.synth.world.build_world`)."""
    g, c = rng["geometry"], rng["cameras"]
    extent = loguniform(g, *cfg.scale_range)
    rc = 0.5 * extent  # cluster radius
    base_size = rc * g.uniform(6.0, 12.0)
    style = g.choice(["flat", "relief", "table"], p=[0.4, 0.4, 0.2])
    if style == "relief":
        h = ground_height(g, base_size, rc * g.uniform(0.02, 0.12))
        cells = 160
        b.add(M.heightfield(base_size, base_size, cells, cells, h), "base", "heightfield", size=base_size / 4,
              role="ground")
    else:
        def h(x, y):
            return np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape)
        b.add(M.plane(base_size, base_size), "base", "plane", size=base_size / 4, role="ground")
        if style == "table":  # the floor far below, seen past the table's edge
            b.add(M.transform(M.plane(base_size * 4, base_size * 4), t=(0, 0, -rc * g.uniform(2.0, 5.0))),
                  "floor", "plane", size=base_size, role="ground")
    if g.random() < 0.6:  # walls / far planes behind the cluster
        for k in range(int(g.integers(1, 4))):
            az = g.uniform(0, 2 * np.pi)
            dist = rc * g.uniform(2.5, 7.0)
            wh = rc * g.uniform(3.0, 8.0)
            centre = (dist * math.cos(az), dist * math.sin(az), 0.5 * wh - rc * 0.1)
            b.add(wall(rc * g.uniform(4.0, 12.0), wh, centre, (-math.cos(az), -math.sin(az))), f"wall_{k}",
                  "plane", size=wh / 2, role="background")
    if g.random() < 0.5:  # a larger hero object, as DTU's scans have
        kind = ("blob", "rock", "bowl", "arch", "sphere", "steps")[int(g.integers(6))]
        hero = S.random_shape(kind, rc * g.uniform(0.35, 0.6), cfg.tessellation, g)
        b.add(M.transform(hero, t=(g.normal(0, 0.1 * rc), g.normal(0, 0.1 * rc), 0.0)), f"hero_{kind}", kind,
              size=rc)
    lo, hi = cfg.num_objects_range
    clutter(b, g, cfg, count=int(g.integers(lo, hi + 1)), radius=rc, size_range=(0.08 * rc, 0.4 * rc), ground=h,
             overlap=0.35, prefix="")
    # cameras: one to three rings looking at the cluster
    def draw():
        fov = float(c.uniform(*cfg.fov_range))
        k = c.uniform(0.9, 1.7)
        dist = rc * k / math.tan(math.radians(fov) / 2)
        # Neighbouring views are DTU-like: 6-16 deg apart along a ring, rings 8-15 deg apart in
        # elevation, so that a reference's best sources see most of what it sees (wide rings
        # with few views gave views that shared too little for matching to be learned).
        rings = int(c.integers(1, 4))
        elevs = float(c.uniform(15.0, 45.0)) + np.concatenate([[0.0], np.cumsum(c.uniform(8.0, 15.0, rings - 1))])
        ring_step = float(c.uniform(6.0, 16.0))
        start = c.uniform(0, 360.0)
        target = np.array([0.0, 0.0, rc * c.uniform(0.05, 0.35)])
        counts = [cfg.num_views // rings + (1 if r < cfg.num_views % rings else 0) for r in range(rings)]
        cams = []
        for r, (el, n) in enumerate(zip(elevs, counts)):
            step = ring_step if ring_step * n < 360.0 else 360.0 / n
            for j in range(n):
                az = math.radians(start + j * step + (0.5 * step if r % 2 else 0.0))
                e = math.radians(el + c.normal(0, 2.0))
                d = dist * c.uniform(0.9, 1.1)
                eye = target + d * np.array([math.cos(e) * math.cos(az), math.cos(e) * math.sin(az), math.sin(e)])
                tgt = target + c.normal(0, 0.12 * rc, 3)
                E = look_at(eye, tgt, roll=math.radians(float(c.normal(0, 3.0))))
                cams.append((intrinsics(cfg.width, cfg.height, fov, principal_jitter=cfg.principal_jitter, rng=c), E))
        return tuple(cams), 0.2 * dist * 0.9  # clearance: a fifth of the nearest ring distance

    return draw, extent
