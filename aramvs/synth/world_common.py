"""Building blocks of the cluttered world (:mod:`aramvs.synth.world`): the object builder,
log-uniform draws, spot search, ground relief, scattered clutter and walls."""
from __future__ import annotations

import math

import numpy as np

from aramvs.synth import meshes as M
from aramvs.synth import shapes as S
from aramvs.synth.config import SynthConfig

__all__ = ["Builder", "clutter", "free_spot", "ground_height", "loguniform", "wall"]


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


def free_spot(rng, placed, radius, sample, overlap: float, tries: int = 60):
    """An (x, y) from ``sample`` whose disc overlaps placed discs by at most ``overlap`` of the radii."""
    for _ in range(tries):
        x, y = sample()
        if all(math.hypot(x - px, y - py) > (1.0 - overlap) * (radius + pr) for px, py, pr in placed):
            return x, y
    return None


def ground_height(rng: np.random.Generator, size: float, relief: float, *, count: int = 6,
                  width: tuple[float, float] = (0.08, 0.25)):
    """Height function h(x, y) of a rolling ground: ``count`` Gaussian bumps of height up to
    ``relief`` and widths ``width`` (fractions of ``size``) over a ``size``-wide square."""
    n = count
    c = rng.uniform(-0.45, 0.45, (n, 2)) * size
    w = rng.uniform(*width, n) * size
    a = rng.uniform(-1.0, 1.0, n) * relief

    def h(x, y):
        x, y = np.asarray(x, float), np.asarray(y, float)
        out = np.zeros(np.broadcast(x, y).shape)
        for i in range(n):
            out = out + a[i] * np.exp(-((x - c[i, 0]) ** 2 + (y - c[i, 1]) ** 2) / (2 * w[i] ** 2))
        return out

    return h


def clutter(b: Builder, rng, cfg: SynthConfig, *, count: int, radius: float, size_range, ground,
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

        spot = free_spot(rng, placed, fp, sample, overlap)
        if spot is None:
            continue
        x, y = spot
        z = float(ground(x, y))
        moved = M.transform(shape, t=(x, y, z))
        b.add(moved, f"{prefix}{kind}_{i}", kind, size=2 * r)
        placed.append((x, y, fp))
        tops.append((x, y, float(moved.vertices[:, 2].max()), fp))
    return placed


def wall(width: float, height: float, centre, facing) -> M.TriMesh:
    """A vertical rectangle centred at ``centre`` whose front faces direction ``facing`` (xy)."""
    n = np.array([facing[0], facing[1], 0.0])
    n /= np.linalg.norm(n)
    up = np.array([0.0, 0.0, 1.0])
    R = np.stack([np.cross(up, n), up, n], axis=1)
    return M.transform(M.plane(width, height), R, t=centre)
