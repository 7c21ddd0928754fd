"""Ray-cast rendering of a triangle mesh with solid textures (Warp; CPU or CUDA).

* Rays go through integer pixel centres: pixel (u, v) looks along ``K^-1 [u, v, 1]``.
* Depth is the camera-z of the centre ray's first hit (exact up to float32 rounding: the
  camera-frame ray has z component 1, so the hit parameter is the depth); 0 where the ray
  misses.
* Colour is the mean of ``s x s`` sub-pixel rays at offsets ``(k - (s - 1) / 2) / s``; with
  odd ``s`` the centre ray is one of them.
* Diffuse shading is view-independent (Lambert with a fixed, coloured world light, a
  coloured ambient term, optional cast shadows), so the same surface point has the same
  diffuse colour in every view; materials with ``specular > 0`` add a view-dependent
  Blinn-Phong highlight in rendered images (not in :meth:`Renderer.shade_points`).
* Materials may carry a photographic texture (a layer of ``textures``, projected
  triplanarly, see :mod:`aramvs.synth.photos`).

On the CPU, Warp runs a launch on one thread; rows are split into tiles launched from a
thread pool (``ARAMVS_CPU_THREADS``, else torch's thread count).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from aramvs.errors import ConfigError
from aramvs.synth.meshes import TriMesh
from aramvs.synth.textures import Material


@dataclass(frozen=True)
class Light:
    """A directional world light.

    Attributes:
        direction: (3,) direction towards the light (normalised on use).
        ambient: ambient fraction in [0, 1]: colour = albedo * (ambient + (1 - ambient) * max(n.l, 0)).
        shading: False renders the unshaded albedo.
        shadows: cast shadows (one extra ray per sample).
        background: RGB of rays that hit nothing (looking down).
        background_top: RGB of missing rays looking up (linear in the ray's world z in
            between); None = ``background`` everywhere.
        color: RGB of the directional light.
        sky: RGB of the ambient light.
        shadow_distance: occluders farther than this along the shadow ray cast no shadow
            (None: any distance). Lets a closed room have contact shadows under a ceiling.
    """

    direction: tuple[float, float, float] = (0.3, -0.4, 0.87)
    ambient: float = 0.35
    shading: bool = True
    shadows: bool = False
    background: tuple[float, float, float] = (0.05, 0.05, 0.05)
    background_top: tuple[float, float, float] | None = None
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    sky: tuple[float, float, float] = (1.0, 1.0, 1.0)
    shadow_distance: float | None = None


@dataclass(frozen=True)
class RenderResult:
    """One rendered view.

    Attributes:
        image: float32 [H, W, 3] RGB (linear, not clipped).
        depth: float32 [H, W] z-depth of the centre ray, 0 where it missed.
        object_id: int32 [H, W] object hit by the centre ray, -1 where it missed.
    """

    image: np.ndarray
    depth: np.ndarray
    object_id: np.ndarray


def _kernels():
    from aramvs.kernels import _launch

    _launch.warp()
    from aramvs.kernels import synth as k

    return k


def resolve_device(device) -> str:
    """Warp device name for ``device`` ("cpu", "cuda", "cuda:N" or a torch.device)."""
    from aramvs.kernels import _launch

    wp = _launch.warp()
    name = str(device)
    if name == "cuda":
        name = "cuda:0"
    try:
        wp.get_device(name)
    except Exception as e:  # unknown or absent device
        raise ConfigError(f"device {name!r} is not available to Warp here ({e})") from None
    return name


class Renderer:
    """Holds a mesh (with its BVH) and materials on one device; renders views and queries points.

    Args:
        mesh: the scene.
        materials: one per object id (``mesh.object_id`` indexes it).
        light: the world light.
        device: "cpu" or "cuda[:N]".
        textures: float32 [T, S, S, 3] photographic texture layers in [0, 1] (materials
            index them by ``tex_id``); None when no material uses one.
    """

    def __init__(self, mesh: TriMesh, materials: Sequence[Material], light: Light = Light(), *, device="cpu",
                 textures: np.ndarray | None = None):
        k = _kernels()
        from aramvs.kernels import _launch

        wp = _launch.warp()
        self._wp, self._k = wp, k
        self.device = resolve_device(device)
        _launch.preload(k.render_kernel, self.device)  # the module's kernels, loaded once under a lock
        if mesh.num_faces == 0:
            raise ConfigError("cannot render an empty mesh")
        if int(mesh.object_id.max()) >= len(materials) or int(mesh.object_id.min()) < 0:
            raise ConfigError(f"mesh object ids span [{mesh.object_id.min()}, {mesh.object_id.max()}] "
                              f"but {len(materials)} materials were given")
        dev = self.device
        self._points = wp.array(mesh.vertices.astype(np.float32), dtype=wp.vec3, device=dev)
        self._indices = wp.array(mesh.faces.astype(np.int32).ravel(), dtype=int, device=dev)
        self._normals = wp.array(mesh.normals.astype(np.float32), dtype=wp.vec3, device=dev)
        self._face_obj = wp.array(mesh.object_id.astype(np.int32), dtype=int, device=dev)
        self._mesh = wp.Mesh(points=self._points, indices=self._indices)
        self._materials = wp.array([self._material(m) for m in materials], dtype=k.MaterialW, device=dev)
        self._textures = self._texture_array(textures, materials)
        self._light = self._light_struct(light)
        lo, hi = mesh.bounds()
        self.extent = float(np.linalg.norm(hi - lo))

    # ------------------------------------------------------------------ structs
    def _material(self, m: Material):
        wp, s = self._wp, self._k.MaterialW()
        s.pattern = m.pattern_id
        s.color_a = wp.vec3(*m.color_a)
        s.color_b = wp.vec3(*m.color_b)
        s.freq = float(m.freq)
        s.strength = float(m.strength)
        s.variation = float(m.variation)
        s.var_freq = float(m.var_freq)
        s.octaves = int(m.octaves)
        s.seed = wp.uint32(int(m.seed) & 0xFFFFFFFF)
        s.axis = wp.vec3(*m.axis)
        s.offset = wp.vec3(*m.offset)
        s.tex_id = int(m.tex_id)
        s.tex_freq = float(m.tex_freq)
        s.tex_rgb = int(bool(m.tex_rgb))
        s.tex_amount = float(m.tex_amount) if m.tex_id >= 0 else 0.0
        s.specular = float(m.specular)
        s.shininess = float(m.shininess)
        return s

    def _texture_array(self, textures: np.ndarray | None, materials: Sequence[Material]):
        wp = self._wp
        used = [m.tex_id for m in materials if m.tex_id >= 0 and m.tex_amount > 0]
        if textures is None:
            if used:
                raise ConfigError(f"materials use photographic texture layers {sorted(set(used))} but no "
                                  f"textures were given")
            textures = np.zeros((1, 2, 2, 3), np.float32)
        textures = np.asarray(textures, dtype=np.float32)
        if textures.ndim != 4 or textures.shape[3] != 3 or textures.shape[1] != textures.shape[2] \
                or textures.shape[1] < 2:
            raise ConfigError(f"textures must be float32 [T, S, S, 3] with S >= 2, got {textures.shape}")
        if used and max(used) >= textures.shape[0]:
            raise ConfigError(f"a material uses texture layer {max(used)} but only {textures.shape[0]} "
                              f"layers were given")
        return wp.array(np.ascontiguousarray(textures), dtype=wp.vec3, device=self.device)

    def _light_struct(self, light: Light):
        wp, s = self._wp, self._k.LightW()
        d = np.asarray(light.direction, dtype=np.float64)
        if not np.isfinite(d).all() or np.linalg.norm(d) < 1e-12:
            raise ConfigError(f"light direction must be a non-zero vector, got {light.direction}")
        if not 0.0 <= light.ambient <= 1.0:
            raise ConfigError(f"light ambient must be in [0, 1], got {light.ambient}")
        s.direction = wp.vec3(*(d / np.linalg.norm(d)).tolist())
        s.ambient = float(light.ambient)
        s.shading = int(bool(light.shading))
        s.shadows = int(bool(light.shadows))
        s.background = wp.vec3(*[float(c) for c in light.background])
        top = light.background if light.background_top is None else light.background_top
        s.background_top = wp.vec3(*[float(c) for c in top])
        s.color = wp.vec3(*[float(c) for c in light.color])
        s.sky = wp.vec3(*[float(c) for c in light.sky])
        if light.shadow_distance is not None and not light.shadow_distance > 0:
            raise ConfigError(f"light shadow_distance must be positive or None, got {light.shadow_distance}")
        s.shadow_dist = 1.0e30 if light.shadow_distance is None else float(light.shadow_distance)
        return s

    def _camera(self, K: np.ndarray, E: np.ndarray):
        wp, s = self._wp, self._k.CameraW()
        K = np.asarray(K, dtype=np.float64)
        E = np.asarray(E, dtype=np.float64)
        if K.shape != (3, 3) or E.shape != (4, 4):
            raise ConfigError(f"camera needs K [3, 3] and E [4, 4], got {K.shape} and {E.shape}")
        if not np.allclose(K[2], [0, 0, 1]):
            raise ConfigError(f"intrinsics last row must be [0, 0, 1], got {K[2].tolist()}")
        kinv = np.linalg.inv(K)
        kinv[2] = [0.0, 0.0, 1.0]  # exact: the camera-frame ray has z = 1
        R, t = E[:3, :3], E[:3, 3]
        s.kinv = wp.mat33(*kinv.ravel().tolist())
        s.r_cw = wp.mat33(*R.T.ravel().tolist())
        s.centre = wp.vec3(*(-R.T @ t).tolist())
        return s

    # ------------------------------------------------------------------ queries
    def render(self, K: np.ndarray, E: np.ndarray, height: int, width: int, *, supersample: int = 3,
               max_depth: float | None = None) -> RenderResult:
        """Render one view.

        Args:
            K: [3, 3] intrinsics (pixel centres on integers); E: [4, 4] world-to-camera.
            height, width: image size.
            supersample: colour rays per pixel side (>= 1).
            max_depth: ignore hits farther along the ray than this (default: unlimited).
        """
        depth, color, obj = self._render_arrays(K, E, height, width, supersample, max_depth)
        return RenderResult(image=color.numpy().astype(np.float32), depth=depth.numpy().astype(np.float32),
                            object_id=obj.numpy().astype(np.int32))

    def render_torch(self, K: np.ndarray, E: np.ndarray, height: int, width: int, *, supersample: int = 3,
                     max_depth: float | None = None):
        """:meth:`render` without leaving the device: torch tensors on the renderer's device.

        Returns:
            (image float32 [H, W, 3], depth float32 [H, W], object_id int32 [H, W]).
        """
        import torch

        depth, color, obj = self._render_arrays(K, E, height, width, supersample, max_depth)
        wp = self._wp
        img = wp.to_torch(color).view(torch.float32).reshape(height, width, 3)
        return img, wp.to_torch(depth), wp.to_torch(obj)

    def _render_arrays(self, K, E, height: int, width: int, supersample: int, max_depth):
        from aramvs.kernels import _launch
        import torch

        wp, k = self._wp, self._k
        if supersample < 1:
            raise ConfigError(f"supersample must be >= 1, got {supersample}")
        if height < 1 or width < 1:
            raise ConfigError(f"image size must be positive, got {height}x{width}")
        cam = self._camera(K, E)
        dev = self.device
        depth = wp.zeros((height, width), dtype=float, device=dev)
        color = wp.zeros((height, width), dtype=wp.vec3, device=dev)
        obj = wp.zeros((height, width), dtype=int, device=dev)
        max_t = float(max_depth) if max_depth is not None else 1.0e30

        def tile(_i, r0, r1):
            if r1 > r0:
                wp.launch(k.render_kernel, dim=(r1 - r0, width),
                          inputs=[self._mesh.id, self._indices, self._normals, self._face_obj, self._materials,
                                  self._textures, cam, self._light, r0, supersample, max_t],
                          outputs=[depth[r0:r1], color[r0:r1], obj[r0:r1]], device=dev)

        like = torch.empty(0, device="cpu" if dev == "cpu" else dev)
        _launch.run_tiles(tile, height, like, min_tile=8)
        wp.synchronize_device(dev)
        return depth, color, obj

    def shade_points(self, points: np.ndarray, normals: np.ndarray, object_id: np.ndarray) -> np.ndarray:
        """Shaded colour [P, 3] of surface points (outward normals [P, 3], object ids [P])."""
        wp, k = self._wp, self._k
        n = len(points)
        if n == 0:
            return np.zeros((0, 3), np.float32)
        out = wp.zeros(n, dtype=wp.vec3, device=self.device)
        wp.launch(k.shade_points_kernel, dim=n,
                  inputs=[self._mesh.id, wp.array(np.asarray(points, np.float32), dtype=wp.vec3, device=self.device),
                          wp.array(np.asarray(normals, np.float32), dtype=wp.vec3, device=self.device),
                          wp.array(np.asarray(object_id, np.int32), dtype=int, device=self.device),
                          self._materials, self._textures, self._light, 1.0e-5 * self.extent],
                  outputs=[out], device=self.device)
        return out.numpy()

    def closest_distance(self, points: np.ndarray, max_dist: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Unsigned distance [P] from points to the mesh and the nearest face [P] (-1: none within max_dist)."""
        wp, k = self._wp, self._k
        n = len(points)
        md = float(max_dist) if max_dist is not None else 2.0 * self.extent + 1.0
        dist = wp.zeros(n, dtype=float, device=self.device)
        face = wp.zeros(n, dtype=int, device=self.device)
        if n:
            wp.launch(k.closest_kernel, dim=n,
                      inputs=[self._mesh.id, wp.array(np.asarray(points, np.float32), dtype=wp.vec3, device=self.device), md],
                      outputs=[dist, face], device=self.device)
        return dist.numpy(), face.numpy()

    def visibility(self, points: np.ndarray, cameras: Sequence[tuple[np.ndarray, np.ndarray]],
                   depths: Sequence[np.ndarray], *, tolerance: float = 0.005) -> np.ndarray:
        """bool [N, P]: which views see which points (the Warp twin of :func:`aramvs.synth.views.visibility`)."""
        wp, k = self._wp, self._k
        n = len(points)
        if len(cameras) != len(depths):
            raise ConfigError(f"visibility: {len(cameras)} cameras but {len(depths)} depth maps")
        if n == 0 or not cameras:
            return np.zeros((len(cameras), n), dtype=bool)
        projs = []
        for K, E in cameras:
            K4 = np.eye(4)
            K4[:3, :3] = K
            projs.append((K4 @ E).astype(np.float32))
        dev = self.device
        vis = wp.zeros((len(cameras), n), dtype=wp.uint8, device=dev)
        wp.launch(k.visibility_kernel, dim=(len(cameras), n),
                  inputs=[wp.array(np.asarray(points, np.float32), dtype=wp.vec3, device=dev),
                          wp.array(np.stack(projs), dtype=wp.mat44, device=dev),
                          wp.array(np.stack(depths).astype(np.float32), dtype=float, device=dev), float(tolerance)],
                  outputs=[vis], device=dev)
        return vis.numpy().view(np.bool_)  # 0 / 1 bytes: a zero-copy bool view

    def cast(self, origins: np.ndarray, dirs: np.ndarray, max_t: float = 1.0e30) -> tuple[np.ndarray, np.ndarray]:
        """First hit of each ray: parameter t [P] in multiples of ``|dir|`` (0: miss) and face [P] (-1)."""
        return cast_rays(self._mesh, origins, dirs, self.device, max_t)


def cast_rays(mesh, origins: np.ndarray, dirs: np.ndarray, device: str,
              max_t: float = 1.0e30) -> tuple[np.ndarray, np.ndarray]:
    """First hit of each ray in a ``wp.Mesh`` on ``device``: t [P] in multiples of ``|dir|``
    (0: miss) and face [P] (-1: miss); :meth:`Renderer.cast` without the materials."""
    k = _kernels()
    from aramvs.kernels import _launch

    wp = _launch.warp()
    n = len(origins)
    t = wp.zeros(n, dtype=float, device=device)
    face = wp.zeros(n, dtype=int, device=device)
    if n:
        wp.launch(k.ray_hits_kernel, dim=n,
                  inputs=[mesh.id, wp.array(np.asarray(origins, np.float32), dtype=wp.vec3, device=device),
                          wp.array(np.asarray(dirs, np.float32), dtype=wp.vec3, device=device), float(max_t)],
                  outputs=[t, face], device=device)
    return t.numpy(), face.numpy()
