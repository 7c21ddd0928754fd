"""Camera clearance: find views whose camera sits inside, or pressed against, the geometry.

A hand-held path drawn through a furnished room, or a camera ring drawn around a cluster
with walls behind it, can put a camera inside a piece of furniture, behind a wall or a few
centimetres from a surface. Such a view shows the inside of a box or a blank wall: no
method can match it, and as a training sample or a source view it only adds noise (world v3
had one in nine room and outdoor views like that). :func:`probe_views` casts a coarse grid
of rays from each camera; :func:`blocked_views` flags the views where too many rays hit a
back face (the camera is inside a closed surface or behind a one-sided wall) or hit nearer
than the scene's clearance distance. :func:`aramvs.synth.world.build_world` redraws the
cameras of a scene until none is flagged.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from aramvs.synth.meshes import TriMesh

__all__ = ["ClearanceConfig", "MeshProbe", "ViewProbe", "blocked_views", "probe_views"]


@dataclass(frozen=True)
class ClearanceConfig:
    """When a view counts as blocked.

    Attributes:
        grid: (columns, rows) of probe rays per view, spread over the image.
        max_back: largest share of probe rays allowed to hit a back face.
        max_near: largest share of probe rays allowed to hit nearer than the clearance
            distance (z-depth, scene units; the scene family sets it from its scale).
        retries: camera draws tried after the first before the least blocked one is kept.
    """

    grid: tuple[int, int] = (32, 24)
    max_back: float = 0.05
    max_near: float = 0.2
    retries: int = 12


@dataclass(frozen=True)
class ViewProbe:
    """Probe rays of one view.

    Attributes:
        depth: float32 [R] z-depth of each ray's first hit, 0 where it hit nothing.
        back: bool [R] the first hit is a back face (its normal points away from the camera).
        object_id: int32 [R] object hit, -1 where nothing was hit.
    """

    depth: np.ndarray
    back: np.ndarray
    object_id: np.ndarray


def _probe_device() -> str:
    """Warp's CPU device where it has one (a GPU-only Warp build has no CPU compiler), else CUDA."""
    from aramvs.kernels import _launch
    from aramvs.kernels import synth as k

    wp = _launch.warp()
    try:
        _launch.preload(k.ray_hits_kernel, "cpu")
        return "cpu"
    except Exception:  # no CPU backend in this Warp build
        if not wp.is_cuda_available():
            raise
        _launch.preload(k.ray_hits_kernel, "cuda:0")
        return "cuda:0"


class MeshProbe:
    """A scene mesh made ready for probing once (its BVH and face normals), then probed for as
    many camera draws as needed.

    Args:
        mesh: the scene (vertices, faces, object ids).
    """

    def __init__(self, mesh: TriMesh):
        from aramvs.kernels import _launch

        wp = _launch.warp()
        self.device = _probe_device()
        V = np.asarray(mesh.vertices, np.float64)
        F = np.asarray(mesh.faces, np.int64)
        self._normals = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
        self._object_id = np.asarray(mesh.object_id)
        self._points = wp.array(V.astype(np.float32), dtype=wp.vec3, device=self.device)
        self._indices = wp.array(F.astype(np.int32).ravel(), dtype=int, device=self.device)
        self._mesh = wp.Mesh(points=self._points, indices=self._indices)

    def views(self, cameras: Sequence[tuple[np.ndarray, np.ndarray]], *,
              grid: tuple[int, int] = (32, 24)) -> list[ViewProbe]:
        """Cast ``grid`` rays from every camera (see :func:`probe_views`)."""
        from aramvs.synth.render import cast_rays

        cols, rows = grid
        origins, dirs = [], []
        for K, E in cameras:
            K, E = np.asarray(K, np.float64), np.asarray(E, np.float64)
            u, v = np.meshgrid((np.arange(cols) + 0.5) * 2.0 * K[0, 2] / cols,
                               (np.arange(rows) + 0.5) * 2.0 * K[1, 2] / rows)
            pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], 1)
            d_cam = pix @ np.linalg.inv(K).T  # z = 1: the hit parameter is the z-depth
            R, t = E[:3, :3], E[:3, 3]
            dirs.append(d_cam @ R)  # R^T d per ray
            origins.append(np.broadcast_to(-R.T @ t, d_cam.shape))
        d = np.concatenate(dirs)
        n = len(d)
        t_np, f_np = cast_rays(self._mesh, np.concatenate(origins), d, self.device)
        hit = f_np >= 0
        back = np.zeros(n, bool)
        back[hit] = np.einsum("ij,ij->i", self._normals[f_np[hit]], d[hit]) > 0
        oid = np.full(n, -1, np.int32)
        oid[hit] = self._object_id[f_np[hit]]
        depth = np.where(hit, t_np, 0.0).astype(np.float32)
        r = cols * rows
        return [ViewProbe(depth=depth[i * r:(i + 1) * r], back=back[i * r:(i + 1) * r],
                          object_id=oid[i * r:(i + 1) * r]) for i in range(len(cameras))]


def probe_views(mesh: TriMesh, cameras: Sequence[tuple[np.ndarray, np.ndarray]], *,
                grid: tuple[int, int] = (32, 24)) -> list[ViewProbe]:
    """Cast ``grid`` rays from every camera into ``mesh`` (one draw; :class:`MeshProbe` for several).

    Args:
        mesh: the scene (vertices, faces, object ids).
        cameras: (K [3, 3], world-to-camera E [4, 4]) per view; the image size is taken as
            twice the principal point.
        grid: (columns, rows) of rays per view.

    Returns:
        One :class:`ViewProbe` per camera.
    """
    return MeshProbe(mesh).views(cameras, grid=grid)


def blocked_views(probes: Sequence[ViewProbe], near: float, config: ClearanceConfig = ClearanceConfig()) -> np.ndarray:
    """bool [V]: the views that see a back face or a surface nearer than ``near`` too often.

    Args:
        probes: :func:`probe_views` of the scene's cameras.
        near: the clearance distance (z-depth, scene units).
        config: the shares allowed.
    """
    out = np.zeros(len(probes), bool)
    for i, p in enumerate(probes):
        hit = p.depth > 0
        out[i] = p.back.mean() > config.max_back or (hit & (p.depth < near)).mean() > config.max_near
    return out
