"""The ``room`` family of the cluttered world: a furnished room seen along hand-held walks."""
from __future__ import annotations

import numpy as np

from aramvs.synth import meshes as M
from aramvs.synth import shapes as S
from aramvs.synth.config import SynthConfig
from aramvs.synth.world_cameras import walk_cameras
from aramvs.synth.world_common import Builder, free_spot, loguniform, wall

__all__ = ["room_scene"]


def room_scene(cfg: SynthConfig, rng: dict, b: Builder) -> tuple:
    """Geometry of the ``room`` family and its hand-held trajectories; returns (draw_cameras, scale)."""
    from aramvs.synth.scenes import furniture

    g, c = rng["geometry"], rng["cameras"]
    f = loguniform(g, 0.6, 1.6)
    rx, ry, rz = g.uniform(3.0, 9.0) * f, g.uniform(3.0, 7.0) * f, g.uniform(2.3, 3.4) * f
    b.add(M.plane(rx, ry), "floor", "plane", size=min(rx, ry) / 3, role="ground")
    b.add(M.transform(M.flip(M.plane(rx, ry)), t=(0, 0, rz)), "ceiling", "plane", size=min(rx, ry) / 3,
          role="background")
    for name, n, width, half in (("wall_s", (0, 1), rx, ry / 2), ("wall_n", (0, -1), rx, ry / 2),
                                 ("wall_w", (1, 0), ry, rx / 2), ("wall_e", (-1, 0), ry, rx / 2)):
        centre = (-n[0] * half, -n[1] * half, rz / 2)
        b.add(wall(width, rz, centre, n), name, "plane", size=rz / 2, role="background")
        for k in range(int(g.integers(0, 3))):  # posters / frames / shelves on the wall
            w, hh = g.uniform(0.3, 1.4) * f, g.uniform(0.3, 1.0) * f
            along = g.uniform(-0.4, 0.4) * width
            t = np.array(centre) + np.array([-n[1], n[0], 0.0]) * along
            t[2] = g.uniform(0.9, 1.8) * f
            slab = M.box((w, hh, g.uniform(0.01, 0.2) * f))
            R = np.stack([np.cross([0, 0, 1.0], [n[0], n[1], 0.0]), [0, 0, 1.0], [n[0], n[1], 0.0]], axis=1)
            b.add(M.transform(slab, R, t=t + np.array([n[0], n[1], 0.0]) * 0.05 * f), f"{name}_deco{k}", "box",
                  size=max(w, hh))
    if g.random() < 0.6:
        rug = M.box((g.uniform(1.0, 0.6 * rx), g.uniform(1.0, 0.6 * ry), 0.01 * f))
        b.add(M.transform(rug, M.rotation((0, 0, 1), g.uniform(0, np.pi)), t=(g.uniform(-0.2, 0.2) * rx, 0, 0.004)),
              "rug", "box", size=1.0 * f)
    kinds = ("table", "cabinet", "column", "ball", "plant", "stool", "shelf", "lamp", "donut")
    placed = []
    lo, hi = cfg.num_objects_range
    for i in range(int(g.integers(lo, hi + 1))):
        if g.random() < 0.5:
            kind = kinds[int(g.integers(len(kinds)))]
            parts = furniture(kind, g.uniform(0.25, 0.6) * f, rz, cfg.tessellation, g)
        else:
            kind = S.SHAPES[int(g.integers(len(S.SHAPES)))]
            r = loguniform(g, 0.1, 0.45) * f
            parts = [(S.random_shape(kind, r, cfg.tessellation, g), kind, kind)]
        fp = max(S.footprint(p) for p, _, _ in parts)
        hx, hy = rx / 2 - fp - 0.05, ry / 2 - fp - 0.05
        if hx <= 0 or hy <= 0:
            continue
        spot = free_spot(g, placed, fp, lambda: (g.uniform(-hx, hx), g.uniform(-hy, hy)), overlap=0.0)
        if spot is None:
            continue
        for part, pname, pkind in parts:
            b.add(M.transform(part, t=(spot[0], spot[1], 0.0)), f"{kind}_{i}_{pname}", pkind,
                  size=max(2 * S.footprint(part), 0.1 * f))
        placed.append((spot[0], spot[1], fp))

    def draw():
        fov = float(c.uniform(max(cfg.fov_range[0], 40.0), max(cfg.fov_range[1], 75.0)))
        k = int(c.integers(3, 6))
        way = np.column_stack([c.uniform(-0.35, 0.35, k) * rx, c.uniform(-0.35, 0.35, k) * ry])
        centre = None
        if c.random() < 0.25 and placed:  # walk around a piece of furniture, looking at it
            px, py, _ = placed[int(c.integers(len(placed)))]
            centre = (px, py, 0.6 * f)
        cams = walk_cameras(cfg, c, way, height=(1.1 * f, 1.8 * f), fov=fov, step_range=(0.04 * f, 0.15 * f),
                            pitch_range=(-35.0, 8.0), look_at_point=centre)
        return cams, 0.3 * f  # clearance: about a quarter of the eye height

    return draw, max(rx, ry)
