"""Scene builders: geometry, materials and cameras of each family, from a config and a seed.

World frame: z up. ``dtu_ring`` scenes stand on a base around the origin; ``indoor`` rooms
span ``[-x/2, x/2] x [-y/2, y/2] x [0, z]``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aramvs.synth import meshes as M
from aramvs.synth import shapes as S
from aramvs.synth.cameras import inside_cameras, intrinsics, ring_cameras
from aramvs.synth.config import WORLD_FAMILIES, SynthConfig
from aramvs.synth.render import Light
from aramvs.synth.textures import Material, random_material, weak_material
from aramvs.synth.world_common import ground_height


@dataclass(frozen=True)
class SceneSpec:
    """A built scene.

    Attributes:
        mesh: all surfaces merged (``mesh.object_id`` indexes ``objects`` and ``materials``).
        materials: one per object.
        objects: one dict per object: ``{"id", "name", "kind", "weak"}``.
        cameras: one ``(K [3, 3], E [4, 4])`` per view.
        light: the world light.
        textures: float32 [T, S, S, 3] photographic texture layers the materials index
            (None: procedural textures only).
        texture_names: [T] names of the layers.
        extent: world families: the drawn scene extent (scene units); None otherwise.
    """

    mesh: M.TriMesh
    materials: tuple[Material, ...]
    objects: tuple[dict, ...]
    cameras: tuple[tuple[np.ndarray, np.ndarray], ...]
    light: Light
    textures: np.ndarray | None = None
    texture_names: tuple[str, ...] = ()
    extent: float | None = None


def streams(seed: int) -> dict[str, np.random.Generator]:
    """Independent generators per concern, so changing one part does not reshuffle the others."""
    names = ("geometry", "materials", "cameras", "points", "noise")
    seqs = np.random.SeedSequence(seed).spawn(len(names))
    return {n: np.random.default_rng(s) for n, s in zip(names, seqs)}


class _Builder:
    """Collects object meshes and their names/kinds."""

    def __init__(self):
        self.meshes: list[M.TriMesh] = []
        self.objects: list[dict] = []

    def add(self, mesh: M.TriMesh, name: str, kind: str) -> int:
        oid = len(self.objects)
        self.meshes.append(M.with_object_id(mesh, oid))
        self.objects.append({"id": oid, "name": name, "kind": kind})
        return oid


_bumps = S.bumps


def _primitive(kind: str, r: float, tess: int, rng: np.random.Generator) -> M.TriMesh:
    """A primitive of size ~ r at the origin, randomly oriented (for placement on a floor)."""
    spin = M.rotation((0, 0, 1), rng.uniform(0, 2 * np.pi))
    if kind == "sphere":
        return M.sphere(r, tess)
    if kind == "ellipsoid":
        return M.transform(M.sphere(r, tess), spin, scale=(1.0, rng.uniform(0.6, 0.9), rng.uniform(0.55, 0.85)))
    if kind == "box":
        return M.transform(M.box(2 * r * rng.uniform(0.55, 0.85, 3)), spin)
    if kind == "cylinder":
        cyl = M.cylinder(0.6 * r, 2 * r * rng.uniform(0.7, 1.3), tess)
        if rng.random() < 0.4:  # lying on its side
            cyl = M.transform(cyl, M.rotation((1, 0, 0), np.pi / 2))
        return M.transform(cyl, spin)
    if kind == "torus":
        tor = M.torus(0.72 * r, 0.26 * r, tess, max(8, tess // 2))
        tilt = M.rotation((1, 0, 0), rng.uniform(0, np.pi / 3))
        return M.transform(tor, spin @ tilt)
    raise ValueError(f"unknown primitive kind {kind!r}")


def _place_on(mesh: M.TriMesh, x: float, y: float, ground: float, sink: float) -> M.TriMesh:
    """Translate so that the mesh's lowest point is ``sink`` below ``ground`` at (x, y)."""
    zmin = mesh.vertices[:, 2].min()
    return M.transform(mesh, t=(x, y, ground - sink - zmin))


def _footprint(mesh: M.TriMesh) -> float:
    return float(np.linalg.norm(mesh.vertices[:, :2], axis=1).max())


def _free_spot(rng, placed, radius, sample_xy, tries=200, accept=None):
    """A position from ``sample_xy`` whose disc of ``radius`` misses the placed discs (None if none)."""
    for _ in range(tries):
        x, y = sample_xy()
        if accept is not None and not accept(x, y):
            continue
        if all(math.hypot(x - px, y - py) > radius + pr for px, py, pr in placed):
            return x, y
    return None


def _ring_rig(cfg: SynthConfig, rng: np.random.Generator) -> tuple:
    Es = ring_cameras(cfg.num_views, target=(0.0, 0.0, cfg.target_height), elevations_deg=cfg.ring_elevations_deg,
                      distance_range=cfg.camera_distance, azimuth_span_deg=cfg.azimuth_span_deg,
                      azimuth_start_deg=-90.0 - 0.5 * min(cfg.azimuth_span_deg, 360.0),
                      target_jitter=cfg.target_jitter, roll_deg=cfg.roll_deg, rng=rng)
    return tuple((intrinsics(cfg.width, cfg.height, cfg.fov_deg, principal_jitter=cfg.principal_jitter, rng=rng), E)
                 for E in Es)


def _dtu_geometry(cfg: SynthConfig, rng: np.random.Generator, b: _Builder) -> None:
    tess = cfg.tessellation
    if cfg.base_relief > 0:
        h = ground_height(rng, cfg.base_size, cfg.base_relief, count=7, width=(0.06, 0.18))
        cells = max(8, int(round(cfg.base_size / (cfg.feature_size / 3.0))))
        cells = min(cells, 256)
        base = M.heightfield(cfg.base_size, cfg.base_size, cells, cells, h)
    else:
        def h(x, y):
            return np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape)
        base = M.plane(cfg.base_size, cfg.base_size)
    b.add(base, "base", "heightfield" if cfg.base_relief > 0 else "plane")
    placed = []
    lo, hi = cfg.object_size
    if cfg.bumpy_object:
        rb = 1.35 * hi
        blob = M.sphere(rb, 2 * tess)
        blob = M.displace(blob, _bumps(rng, rb, amplitude=0.08))
        blob = M.transform(blob, M.rotation((0, 0, 1), rng.uniform(0, 2 * np.pi)),
                           scale=(1.0, rng.uniform(0.75, 1.0), rng.uniform(0.7, 0.95)))
        fx, fy = rng.normal(0, 0.1 * cfg.scene_radius, 2)
        b.add(_place_on(blob, fx, fy, float(h(fx, fy)), 0.12 * rb), "blob", "displaced_sphere")
        placed.append((fx, fy, _footprint(blob)))
    kinds = ["sphere", "box", "cylinder", "torus", "ellipsoid"]
    order = [kinds[i] for i in rng.permutation(len(kinds))]
    for i in range(cfg.num_objects):
        kind = order[i % len(order)]
        prim = _primitive(kind, rng.uniform(lo, hi), tess, rng)
        fp = _footprint(prim)

        def xy():
            rad = cfg.scene_radius * math.sqrt(rng.random())
            ang = rng.uniform(0, 2 * np.pi)
            return rad * math.cos(ang), rad * math.sin(ang)

        spot = _free_spot(rng, placed, fp + 0.03 * hi, xy)
        if spot is None:
            continue
        x, y = spot
        sink = cfg.base_relief + 0.03 * fp
        b.add(_place_on(prim, x, y, float(h(x, y)), sink), f"{kind}_{i}", kind)
        placed.append((x, y, fp))


def _room_geometry(cfg: SynthConfig, rng: np.random.Generator, b: _Builder) -> None:
    rx, ry, rz = cfg.room_size
    b.add(M.plane(rx, ry), "floor", "plane")
    b.add(M.transform(M.flip(M.plane(rx, ry)), t=(0, 0, rz)), "ceiling", "plane")
    up = np.array([0.0, 0.0, 1.0])
    for name, n, width, half in (("wall_south", (0, 1, 0), rx, ry / 2), ("wall_north", (0, -1, 0), rx, ry / 2),
                                 ("wall_west", (1, 0, 0), ry, rx / 2), ("wall_east", (-1, 0, 0), ry, rx / 2)):
        n = np.asarray(n, float)
        R = np.stack([np.cross(up, n), up, n], axis=1)
        b.add(M.transform(M.plane(width, rz), R, t=-n * half + up * rz / 2), name, "plane")
    lo, hi = cfg.object_size
    tess = cfg.tessellation
    keep_out = cfg.inside_radius + 0.3
    margin = 0.05
    placed = []
    kinds = ["table", "cabinet", "column", "ball", "plant", "stool", "shelf", "lamp", "donut"]
    order = [kinds[i] for i in rng.permutation(len(kinds))]
    for i in range(cfg.num_objects):
        kind = order[i % len(order)]
        r = rng.uniform(lo, hi)
        parts = furniture(kind, r, rz, tess, rng)
        fp = max(_footprint(p) for p, _, _ in parts)

        hx, hy = rx / 2 - fp - margin, ry / 2 - fp - margin
        if hx <= 0 or hy <= 0:
            continue

        def xy():
            return rng.uniform(-hx, hx), rng.uniform(-hy, hy)

        spot = _free_spot(rng, placed, fp + 0.05, xy, accept=lambda x, y: math.hypot(x, y) > keep_out + fp)
        if spot is None:
            continue
        x, y = spot
        for part, pname, pkind in parts:
            name = f"{kind}_{i}" if len(parts) == 1 else f"{kind}_{i}_{pname}"
            b.add(M.transform(part, t=(x, y, 0.0)), name, pkind)
        placed.append((x, y, fp))


def furniture(kind: str, r: float, room_h: float, tess: int, rng) -> list[tuple[M.TriMesh, str, str]]:
    """Parts (mesh at the origin standing on z = 0 with a small sink, part name, kind) of one piece."""
    sink = 0.005
    spin = M.rotation((0, 0, 1), rng.uniform(0, 2 * np.pi))
    if kind == "table":
        a, c, ht = r, r * rng.uniform(0.6, 0.9), rng.uniform(0.65, 0.8)
        top = M.transform(M.box((2 * a, 2 * c, 0.04)), t=(0, 0, ht - 0.02))
        legs = [M.transform(M.box((0.05, 0.05, ht - 0.04 + sink)), t=(sx * (a - 0.06), sy * (c - 0.06), (ht - 0.04 - sink) / 2))
                for sx in (-1, 1) for sy in (-1, 1)]
        table = M.transform(M.merge([top] + legs), spin)
        on = _primitive(["torus", "sphere", "box"][int(rng.integers(3))], 0.25 * c, tess, rng)
        on = _place_on(on, 0.0, 0.0, ht, 0.002)
        on = M.transform(on, t=(rng.uniform(-0.4, 0.4) * c, rng.uniform(-0.4, 0.4) * c, 0))
        return [(table, "table", "boxes"), (on, "tabletop_object", "primitive")]
    if kind in ("cabinet", "shelf"):
        size = (2 * r, 2 * r * rng.uniform(0.3, 0.6), rng.uniform(0.8, 1.0) * (1.9 if kind == "shelf" else 0.9))
        return [(M.transform(_place_on(M.box(size), 0, 0, 0, sink), spin), kind, "box")]
    if kind == "column":
        return [(_place_on(M.cylinder(0.35 * r, room_h + 2 * sink, tess), 0, 0, 0, sink), kind, "cylinder")]
    if kind == "ball":
        return [(_place_on(M.sphere(0.6 * r, tess), 0, 0, 0, sink), kind, "sphere")]
    if kind == "stool":
        return [(_place_on(M.cylinder(0.5 * r, rng.uniform(0.4, 0.5), tess), 0, 0, 0, sink), kind, "cylinder")]
    if kind == "plant":
        pot_h = rng.uniform(0.3, 0.45)
        pot = _place_on(M.cylinder(0.4 * r, pot_h, tess), 0, 0, 0, sink)
        fr = 0.75 * r
        leaves = M.displace(M.sphere(fr, 2 * tess), _bumps(rng, fr, amplitude=0.12))
        leaves = _place_on(leaves, 0, 0, pot_h - sink, 0.2 * fr)
        return [(pot, "pot", "cylinder"), (leaves, "leaves", "displaced_sphere")]
    if kind == "lamp":
        hgt = rng.uniform(1.2, 1.6)
        pole = _place_on(M.cylinder(0.03, hgt, max(8, tess // 4)), 0, 0, 0, sink)
        shade = _place_on(M.cylinder(0.45 * r, 0.3 * r, tess), 0, 0, hgt - 0.1 * r, 0.0)
        base = _place_on(M.cylinder(0.3 * r, 0.03, tess), 0, 0, 0, sink)
        return [(M.merge([pole, base]), "stand", "cylinders"), (shade, "shade", "cylinder")]
    if kind == "donut":
        tor = M.transform(M.torus(0.7 * r, 0.25 * r, tess, max(8, tess // 2)), spin @ M.rotation((1, 0, 0), np.pi / 2))
        return [(_place_on(tor, 0, 0, 0, sink), kind, "torus")]
    raise ValueError(f"unknown furniture kind {kind!r}")


def _materials(cfg: SynthConfig, objects: list[dict], rng: np.random.Generator,
               forced_weak: tuple[str, ...] = (), forced_strong: tuple[str, ...] = ()) -> list[Material]:
    n = len(objects)
    free = [o["id"] for o in objects if o["name"] not in forced_weak and o["name"] not in forced_strong]
    weak = {o["id"] for o in objects if o["name"] in forced_weak}
    if cfg.weak_fraction > 0 and free:
        k = max(1 if not weak else 0, int(round(cfg.weak_fraction * n)) - len(weak))
        k = min(k, len(free))
        weak |= {free[i] for i in rng.permutation(len(free))[:k]}
    mats = []
    for o in objects:
        if o["id"] in weak:
            m = weak_material(rng, feature_size=cfg.feature_size * 2, strength=cfg.weak_strength)
        else:
            s = float(rng.uniform(*cfg.texture_strength))
            v = float(cfg.strength_variation * rng.uniform(0.5, 1.0))
            pats = ("stripes", "checker") if o["name"] == "floor" else ("fbm", "stripes", "checker", "marble", "cells")
            m = random_material(rng, feature_size=cfg.feature_size, strength=s, variation=v, patterns=pats,
                                octaves=cfg.octaves)
        o["weak"] = o["id"] in weak
        mats.append(m)
    return mats


def build_scene(cfg: SynthConfig) -> SceneSpec:
    """Geometry, materials, cameras and light of the scene that ``cfg`` (and its seed) define."""
    rng = streams(cfg.seed)
    if cfg.family in WORLD_FAMILIES:
        from aramvs.synth.world import build_world

        photos = None
        if cfg.photo_fraction > 0:
            from aramvs.synth.photos import load_photo_textures

            photos = load_photo_textures()
        b, mats, cams, light, extent = build_world(cfg, rng, photos)
        return SceneSpec(mesh=M.merge(b.meshes), materials=tuple(mats), objects=tuple(b.objects), cameras=cams,
                         light=light, textures=None if photos is None else photos.layers,
                         texture_names=() if photos is None else photos.names, extent=float(extent))
    b = _Builder()
    weak_names: tuple[str, ...] = ()
    strong_names: tuple[str, ...] = ()
    if cfg.family == "dtu_ring":
        _dtu_geometry(cfg, rng["geometry"], b)
        strong_names = ("base",)
    elif cfg.family == "indoor":
        _room_geometry(cfg, rng["geometry"], b)
        weak_names = ("ceiling", ("wall_south", "wall_north", "wall_west", "wall_east")[int(rng["materials"].integers(4))])
        strong_names = ("floor",)
    elif cfg.family == "sphere":
        b.add(M.sphere(cfg.object_size[1], cfg.tessellation), "sphere", "sphere")
    elif cfg.family == "plane":
        b.add(M.plane(cfg.base_size, cfg.base_size), "plane", "plane")
    else:  # guarded by SynthConfig
        raise ValueError(cfg.family)
    if cfg.family in ("sphere", "plane"):
        mats = [random_material(rng["materials"], feature_size=cfg.feature_size, strength=cfg.texture_strength[1],
                                variation=0.0, patterns=("fbm",), octaves=cfg.octaves)]
        b.objects[0]["weak"] = False
    else:
        mats = _materials(cfg, b.objects, rng["materials"], weak_names, strong_names)
    if cfg.family == "indoor":
        rx, ry, _ = cfg.room_size
        Es = inside_cameras(cfg.num_views, centre=(0.0, 0.0, 0.0), radius=cfg.inside_radius,
                            height_range=cfg.camera_height, pitch_deg_range=cfg.pitch_deg,
                            yaw_jitter_deg=3.0, rng=rng["cameras"])
        cams = tuple((intrinsics(cfg.width, cfg.height, cfg.fov_deg, principal_jitter=cfg.principal_jitter,
                                 rng=rng["cameras"]), E) for E in Es)
    else:
        cams = _ring_rig(cfg, rng["cameras"])
    light = Light(direction=tuple(cfg.light_dir), ambient=cfg.ambient, shading=cfg.shading, shadows=cfg.shadows,
                  background=tuple(cfg.background))
    return SceneSpec(mesh=M.merge(b.meshes), materials=tuple(mats), objects=tuple(b.objects), cameras=cams, light=light)
