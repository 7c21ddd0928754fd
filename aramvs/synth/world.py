"""The cluttered synthetic world: scene families built to transfer to photographs.

Families (``SynthConfig.family``):

* ``"objects"`` - a DTU-like object ring: 6-18 objects of mixed kinds and sizes (thin parts,
  concavities, stacks, occlusions) on a table, a relief or a floor, often with walls or far
  planes behind, seen from one to three rings of cameras looking at the cluster.
* ``"room"`` - a furnished room (furniture, clutter on tables, posters, rugs) seen along a
  hand-held trajectory that walks through the room, turning and pitching as people do.
* ``"outdoor"`` - a street or plaza of buildings, trees, cars, fences and rocks on uneven
  ground with far planes, seen from a walk at eye height or a drone orbit.
* ``"weak"`` - the object ring with mostly weakly textured, often glossy surfaces.

Every family draws its scene scale log-uniformly from ``SynthConfig.scale_range`` (the
scene's extent in scene units, 0.3 to 50 by default), its field of view from ``fov_range``,
its light (direction, colour, ambient level, shadows), and its materials: procedural
patterns, photographic textures (``photo_fraction``), weak texture (``weak_fraction``) and
view-dependent highlights (``specular_fraction``). All draws come from the config's seed.
"""
from __future__ import annotations

import math

import numpy as np

from aramvs.synth import meshes as M
from aramvs.synth import shapes as S
from aramvs.synth.cameras import intrinsics, look_at
from aramvs.synth.config import WORLD_FAMILIES, SynthConfig
from aramvs.synth.render import Light
from aramvs.synth.textures import Material, random_material, weak_material

__all__ = ["WORLD_FAMILIES", "build_world", "walk_cameras", "world_light", "world_material"]


class Builder:
    """Collects object meshes, their names/kinds and per-object material hints."""

    def __init__(self):
        self.meshes: list[M.TriMesh] = []
        self.objects: list[dict] = []

    def add(self, mesh: M.TriMesh, name: str, kind: str, *, size: float, role: str = "object") -> int:
        """Add one object; ``size`` (its characteristic length) scales its textures."""
        oid = len(self.objects)
        self.meshes.append(M.with_object_id(mesh, oid))
        self.objects.append({"id": oid, "name": name, "kind": kind, "size": float(size), "role": role})
        return oid


def loguniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


# ---------------------------------------------------------------------------- materials
def world_material(rng: np.random.Generator, cfg: SynthConfig, size: float, photos, *, weak: bool,
                   glossy: bool) -> Material:
    """A material for an object of characteristic length ``size``.

    Args:
        photos: the :class:`~aramvs.synth.photos.PhotoTextures` (None: procedural only).
        weak: a nearly uniform surface (faint texture, no photo).
        glossy: add a Blinn-Phong highlight.
    """
    feature = size * loguniform(rng, 0.04, 0.25)
    if weak:
        m = weak_material(rng, feature_size=feature * 3, strength=float(rng.uniform(0.0, 2.0 * cfg.weak_strength)))
        fields = m.to_dict()
    else:
        pats = ("fbm", "stripes", "checker", "marble", "cells")
        m = random_material(rng, feature_size=feature, strength=float(rng.uniform(*cfg.texture_strength)),
                            variation=float(cfg.strength_variation * rng.uniform(0.0, 1.0)), patterns=pats,
                            octaves=cfg.octaves, saturation=float(rng.uniform(0.2, 0.8)))
        fields = m.to_dict()
        if photos is not None and rng.random() < cfg.photo_fraction:
            layer = int(rng.integers(photos.count))
            fields.update(tex_id=layer, tex_freq=round(1.0 / (size * loguniform(rng, 0.3, 2.5)), 9),
                          tex_rgb=bool(photos.rgb[layer] and rng.random() < 0.8),
                          tex_amount=round(float(rng.uniform(0.65, 1.0)), 6))
    if glossy:
        fields.update(specular=round(float(rng.uniform(0.1, 0.9)), 6),
                      shininess=round(loguniform(rng, 8.0, 200.0), 6))
    return Material(**fields)


def world_materials(rng: np.random.Generator, cfg: SynthConfig, objects: list[dict], photos) -> list[Material]:
    """One material per object; ``objects[i]["weak"]`` and ``["glossy"]`` record the draws."""
    mats = []
    for o in objects:
        weak = bool(rng.random() < cfg.weak_fraction) and o["role"] != "far"
        glossy = bool(rng.random() < cfg.specular_fraction) and o["role"] == "object"
        o["weak"], o["glossy"] = weak, glossy
        mats.append(world_material(rng, cfg, o["size"], photos, weak=weak, glossy=glossy))
    return mats


def world_light(rng: np.random.Generator, cfg: SynthConfig, *, outdoor: bool = False,
                shadow_distance: float | None = None) -> Light:
    """Key light from the upper hemisphere, tinted; coloured ambient; usually shadows."""
    az, el = rng.uniform(0, 2 * np.pi), math.radians(rng.uniform(20.0, 80.0))
    d = (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el))
    warm = float(rng.uniform(-1.0, 1.0))
    color = tuple(round(c, 6) for c in (1.0 + 0.12 * warm, 1.0, 1.0 - 0.18 * warm))
    tint = float(rng.uniform(-1.0, 1.0))
    sky = tuple(round(c, 6) for c in (1.0 - 0.1 * tint, 1.0, 1.0 + 0.12 * tint))
    if outdoor:
        bottom = tuple(round(float(x), 6) for x in rng.uniform(0.55, 0.8, 3))
        top = tuple(round(float(x), 6) for x in (rng.uniform(0.35, 0.6), rng.uniform(0.55, 0.75), rng.uniform(0.8, 1.0)))
    else:
        g = float(rng.uniform(0.0, 0.35)) if rng.random() < 0.6 else 0.0
        bottom = (round(g, 6),) * 3
        top = tuple(round(min(1.0, g * float(rng.uniform(0.8, 1.6))), 6) for _ in range(3))
    return Light(direction=tuple(round(c, 9) for c in d), ambient=round(float(rng.uniform(0.15, 0.55)), 6),
                 shading=True, shadows=bool(rng.random() < 0.85), background=bottom, background_top=top,
                 color=color, sky=sky, shadow_distance=shadow_distance)


# ---------------------------------------------------------------------------- geometry
def _spot(rng, placed, radius, sample, overlap: float, tries: int = 60):
    """An (x, y) from ``sample`` whose disc overlaps placed discs by at most ``overlap`` of the radii."""
    for _ in range(tries):
        x, y = sample()
        if all(math.hypot(x - px, y - py) > (1.0 - overlap) * (radius + pr) for px, py, pr in placed):
            return x, y
    return None


def _ground_height(rng: np.random.Generator, size: float, relief: float):
    n = 6
    c = rng.uniform(-0.45, 0.45, (n, 2)) * size
    w = rng.uniform(0.08, 0.25, n) * size
    a = rng.uniform(-1.0, 1.0, n) * relief

    def h(x, y):
        x, y = np.asarray(x, float), np.asarray(y, float)
        out = np.zeros(np.broadcast(x, y).shape)
        for i in range(n):
            out = out + a[i] * np.exp(-((x - c[i, 0]) ** 2 + (y - c[i, 1]) ** 2) / (2 * w[i] ** 2))
        return out

    return h


def _clutter(b: Builder, rng, cfg: SynthConfig, *, count: int, radius: float, size_range, ground,
             overlap: float, prefix: str, centre=(0.0, 0.0), stack_prob: float = 0.2) -> list[tuple]:
    """Scatter ``count`` random shapes in a disc; some stacked on earlier ones."""
    tess = cfg.tessellation
    placed: list[tuple[float, float, float]] = []
    tops: list[tuple[float, float, float, float]] = []  # x, y, top z, footprint
    cx, cy = centre
    for i in range(count):
        kind = S.SHAPES[int(rng.integers(len(S.SHAPES)))]
        r = loguniform(rng, *size_range)
        shape = S.random_shape(kind, r, tess, rng)
        fp = S.footprint(shape)
        if tops and rng.random() < stack_prob:
            x, y, z, tfp = tops[int(rng.integers(len(tops)))]
            if fp < 1.2 * tfp:
                b.add(M.transform(shape, t=(x, y, z - 0.005 * r)), f"{prefix}{kind}_{i}", kind, size=2 * r)
                continue

        def sample():
            rad = radius * math.sqrt(rng.random())
            ang = rng.uniform(0, 2 * np.pi)
            return cx + rad * math.cos(ang), cy + rad * math.sin(ang)

        spot = _spot(rng, placed, fp, sample, overlap)
        if spot is None:
            continue
        x, y = spot
        z = float(ground(x, y))
        moved = M.transform(shape, t=(x, y, z))
        b.add(moved, f"{prefix}{kind}_{i}", kind, size=2 * r)
        placed.append((x, y, fp))
        tops.append((x, y, float(moved.vertices[:, 2].max()), fp))
    return placed


def _wall(width: float, height: float, centre, facing) -> M.TriMesh:
    """A vertical rectangle centred at ``centre`` whose front faces direction ``facing`` (xy)."""
    n = np.array([facing[0], facing[1], 0.0])
    n /= np.linalg.norm(n)
    up = np.array([0.0, 0.0, 1.0])
    R = np.stack([np.cross(up, n), up, n], axis=1)
    return M.transform(M.plane(width, height), R, t=centre)


def objects_scene(cfg: SynthConfig, rng: dict, b: Builder) -> tuple:
    """Geometry of the ``objects`` / ``weak`` families; returns (draw_cameras, scale) (see :func:`build_world`)."""
    g, c = rng["geometry"], rng["cameras"]
    extent = loguniform(g, *cfg.scale_range)
    rc = 0.5 * extent  # cluster radius
    base_size = rc * g.uniform(6.0, 12.0)
    style = g.choice(["flat", "relief", "table"], p=[0.4, 0.4, 0.2])
    if style == "relief":
        h = _ground_height(g, base_size, rc * g.uniform(0.02, 0.12))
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
            b.add(_wall(rc * g.uniform(4.0, 12.0), wh, centre, (-math.cos(az), -math.sin(az))), f"wall_{k}",
                  "plane", size=wh / 2, role="background")
    if g.random() < 0.5:  # a larger hero object, as DTU's scans have
        kind = ("blob", "rock", "bowl", "arch", "sphere", "steps")[int(g.integers(6))]
        hero = S.random_shape(kind, rc * g.uniform(0.35, 0.6), cfg.tessellation, g)
        b.add(M.transform(hero, t=(g.normal(0, 0.1 * rc), g.normal(0, 0.1 * rc), 0.0)), f"hero_{kind}", kind,
              size=rc)
    lo, hi = cfg.num_objects_range
    _clutter(b, g, cfg, count=int(g.integers(lo, hi + 1)), radius=rc, size_range=(0.08 * rc, 0.4 * rc), ground=h,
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


def _catmull_rom(points: np.ndarray, samples: int) -> np.ndarray:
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
    dense = _catmull_rom(np.column_stack([waypoints, np.zeros(len(waypoints))]), 400)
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
        b.add(_wall(width, rz, centre, n), name, "plane", size=rz / 2, role="background")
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
        spot = _spot(g, placed, fp, lambda: (g.uniform(-hx, hx), g.uniform(-hy, hy)), overlap=0.0)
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


def outdoor_scene(cfg: SynthConfig, rng: dict, b: Builder) -> tuple:
    """Geometry of the ``outdoor`` family and its walks / drone orbits; returns (draw_cameras, scale)."""
    g, c = rng["geometry"], rng["cameras"]
    f = loguniform(g, 0.3, 1.0)  # 15 .. 50 m across
    size = 140.0 * f
    h = _ground_height(g, size, g.uniform(0.0, 1.5) * f)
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
    _clutter(b, g, cfg, count=int(g.integers(6, 16)), radius=20.0 * f, size_range=(0.3 * f, 1.5 * f), ground=h,
             overlap=0.0, prefix="prop_", stack_prob=0.1)
    for k in range(int(g.integers(2, 5))):  # far planes: a skyline
        az, dist = g.uniform(0, 2 * np.pi), g.uniform(90, 200) * f
        wh = g.uniform(15, 50) * f
        b.add(_wall(g.uniform(60, 160) * f, wh, (dist * math.cos(az), dist * math.sin(az), wh / 2 - 2 * f),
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


def build_world(cfg: SynthConfig, rng: dict, photos) -> tuple:
    """(builder, materials, cameras, light, scale) of a world family scene."""
    b = Builder()
    shadow = None
    if cfg.family in ("objects", "weak"):
        draw, scale = objects_scene(cfg, rng, b)
    elif cfg.family == "room":
        draw, scale = room_scene(cfg, rng, b)
        shadow = 0.15 * scale  # the ceiling would shade everything: contact shadows only
    elif cfg.family == "outdoor":
        draw, scale = outdoor_scene(cfg, rng, b)
    else:
        raise ValueError(f"not a world family: {cfg.family!r}")
    cams = clear_cameras(cfg, M.merge(b.meshes), draw)
    mats = world_materials(rng["materials"], cfg, b.objects, photos)
    light = world_light(rng["materials"], cfg, outdoor=cfg.family == "outdoor", shadow_distance=shadow)
    return b, mats, cams, light, scale
