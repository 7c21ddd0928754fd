"""Configuration of the synthetic scene generator and its presets.

Families:

* ``"dtu_ring"`` - a set of objects (primitives and a bumpy blob) on a gently rolling base,
  seen from rings of cameras on a hemisphere; units mm, cameras ~ 560-680 mm from the
  centre, DTU-like depth range ``425 + k * 2.5`` (k < 192).
* ``"indoor"`` - a room (floor, walls, ceiling) with furniture, cameras inside on a loop
  looking outwards; units m; depth range from the rendered depths (``depth_range="auto"``).
* ``"sphere"`` / ``"plane"`` - one analytic object (a finely tessellated sphere of radius
  ``object_size[1]`` at the origin / a flat square of side ``base_size`` in z = 0) seen by
  the ring cameras: ground truth that can be checked against closed-form intersections.

* ``"objects"`` / ``"room"`` / ``"outdoor"`` / ``"weak"`` - the cluttered world built to
  transfer to photographs (:mod:`aramvs.synth.world`): many objects of varied shapes and
  scales, backgrounds, photographic and procedural textures, varied light, glossy surfaces,
  object rings and hand-held trajectories, scene scales from ``scale_range``, camera effects.

Fields that a family does not use are ignored by it (the docstring of each field says who
reads it). Derive variants with :func:`dataclasses.replace`, e.g.
``replace(preset("dtu_ring"), seed=3, num_views=49)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from aramvs.errors import ConfigError

FAMILIES = ("dtu_ring", "indoor", "sphere", "plane", "objects", "room", "outdoor", "weak")

#: Families of the cluttered world (:mod:`aramvs.synth.world`).
WORLD_FAMILIES = ("objects", "room", "outdoor", "weak")


def weights_valid(weights, families) -> bool:
    """Whether ``weights`` are relative frequencies of ``families``: one finite number >= 0
    per family (no bools), not all 0."""
    return (isinstance(weights, tuple) and len(weights) == len(families)
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x >= 0
                    for x in weights)
            and sum(weights) > 0)


def share_valid(p) -> bool:
    """Whether ``p`` is a share: a number in [0, 1] (no bools)."""
    return isinstance(p, (int, float)) and not isinstance(p, bool) and 0.0 <= p <= 1.0


@dataclass(frozen=True)
class SynthConfig:
    """Everything that defines a synthetic scene; the same config and seed give identical files.

    Attributes:
        family: one of :data:`FAMILIES`.
        seed: master seed (geometry, materials, cameras, samples and noise derive from it).
        num_views: number of cameras N.
        width, height: image size in pixels.
        fov_deg: horizontal field of view (24.96 deg gives DTU's f = 1446 px at 640 px width).
        principal_jitter: std (px) of a random principal point offset per view.
        supersample: colour rays per pixel side (s x s rays averaged; depth from the centre ray).
        units: unit of the scene coordinates, recorded in scene.json ("mm" or "m").
        num_objects: primitives (dtu_ring) or pieces of furniture (indoor).
        bumpy_object: dtu_ring: add a displaced blob at the centre.
        object_size: (min, max) object radius; sphere family: the sphere radius is the max.
        scene_radius: dtu_ring: objects are placed inside this disc around the origin.
        base_size: dtu_ring: side of the square base; plane family: side of the plane.
        base_relief: dtu_ring: height amplitude of the base's bumps (0 = flat).
        tessellation: segments around round primitives (spheres get half as many rings).
        room_size: indoor: (x, y, z) room extent.
        feature_size: base texture wavelength in scene units.
        texture_strength: (min, max) contrast of textured objects, in [0, 1].
        weak_fraction: fraction of objects given a nearly uniform texture (>= 1 if > 0).
        weak_strength: contrast of those weakly textured objects.
        strength_variation: max depth of the weak patches inside textured objects, in [0, 1].
        octaves: noise octaves of the patterns.
        shading: Lambertian shading (False: flat albedo).
        light_dir: direction towards the world light.
        ambient: ambient fraction of the shading.
        shadows: cast shadows (doubles the rays).
        background: RGB of rays that hit nothing.
        image_noise: std of per-view Gaussian noise added to the [0, 1] colours (0: none;
            non-zero makes images differ per view, as real sensors do).
        ring_elevations_deg: ring families: elevation of each ring of cameras.
        azimuth_span_deg: ring families: azimuth range covered by each ring.
        camera_distance: ring families: (min, max) distance from the target.
        target_height: ring families: height of the look-at point above the origin.
        target_jitter: ring families: std of the per-view look-at point shift.
        roll_deg: ring families: std of the per-view camera roll.
        inside_radius: indoor: radius of the camera loop around the room centre.
        camera_height: indoor: (min, max) camera height.
        pitch_deg: indoor: (min, max) camera pitch (negative looks down).
        depth_range: "fixed" (depth_min, depth_interval, num_planes for every view),
            "auto" (per view, from its rendered depths widened by depth_margin) or
            "percentile" (per view, the ``depth_percentiles`` of its rendered depths widened
            by depth_margin, as ranges from sparse SfM points are; with
            ``mask_out_of_range`` the pixels outside are not supervised).
        depth_min, depth_interval: fixed range: planes at depth_min + k * depth_interval.
        num_planes: planes of the range in the cam files (both modes).
        depth_margin: auto / percentile range: relative widening of the rendered depths' range.
        depth_percentiles: percentile range: (low, high) percentiles of the rendered depths.
        mask_out_of_range: masks mark only surface pixels inside the view's depth range.
        gt_point_spacing: gt/points.ply has an expected density of 1 / spacing**2 samples
            per unit area (stratified per triangle).; world families: in units of the drawn scene extent
        visibility_tolerance: relative depth tolerance of the point visibility test.
        num_sources: sources listed per view in pair.txt.
        pair_theta0, pair_sigma1, pair_sigma2: MVSNet view-score kernel: a shared surface
            sample with triangulation angle theta (deg) adds exp(-(theta - theta0)^2 /
            (2 sigma^2)), sigma = sigma1 below theta0 and sigma2 above.
        pair_samples: at most this many GT samples are used to score pairs.
        scale_range: world families: (min, max) extent of the scene in scene units, drawn
            log-uniformly (cameras, objects and depth ranges follow).
        num_objects_range: world families: (min, max) number of clutter objects.
        fov_range: world families: (min, max) horizontal field of view in degrees.
        photo_fraction: world families: share of materials with a photographic texture
            (scikit-image's bundled photos, :mod:`aramvs.synth.photos`).
        specular_fraction: world families: share of objects with a view-dependent highlight.
        clearance_retries: world families: camera draws tried after the first while some view
            is blocked (inside a closed surface, behind a one-sided wall, or pressed against a
            surface: :mod:`aramvs.synth.clearance`); 0 keeps the first draw unprobed.
        clearance_max_back, clearance_max_near: the shares of a view's probe rays that may hit
            a back face / a surface nearer than the family's clearance distance.
        camera_effects: apply per-view camera effects to the written images (exposure,
            white balance, vignetting, blur, noise, JPEG; :mod:`aramvs.synth.effects`).
    """

    family: str = "dtu_ring"
    seed: int = 0
    num_views: int = 30
    width: int = 640
    height: int = 512
    fov_deg: float = 24.96
    principal_jitter: float = 0.0
    supersample: int = 3
    units: str = "mm"
    # objects
    num_objects: int = 5
    bumpy_object: bool = True
    object_size: tuple[float, float] = (22.0, 45.0)
    scene_radius: float = 110.0
    base_size: float = 520.0
    base_relief: float = 3.0
    tessellation: int = 96
    room_size: tuple[float, float, float] = (6.0, 5.0, 2.8)
    # textures
    feature_size: float = 12.0
    texture_strength: tuple[float, float] = (0.5, 1.0)
    weak_fraction: float = 0.25
    weak_strength: float = 0.03
    strength_variation: float = 0.7
    octaves: int = 5
    # light
    shading: bool = True
    light_dir: tuple[float, float, float] = (0.3, -0.4, 0.87)
    ambient: float = 0.35
    shadows: bool = False
    background: tuple[float, float, float] = (0.05, 0.05, 0.05)
    image_noise: float = 0.0
    # cameras
    ring_elevations_deg: tuple[float, ...] = (30.0, 50.0)
    azimuth_span_deg: float = 150.0
    camera_distance: tuple[float, float] = (560.0, 680.0)
    target_height: float = 25.0
    target_jitter: float = 5.0
    roll_deg: float = 2.0
    inside_radius: float = 0.6
    camera_height: tuple[float, float] = (1.3, 1.7)
    pitch_deg: tuple[float, float] = (-20.0, 5.0)
    # depth range
    depth_range: str = "fixed"
    depth_min: float = 425.0
    depth_interval: float = 2.5
    num_planes: int = 192
    depth_margin: float = 0.05
    mask_out_of_range: bool = True
    # ground truth and pairs
    gt_point_spacing: float = 0.5
    visibility_tolerance: float = 0.005
    num_sources: int = 10
    pair_theta0: float = 5.0
    pair_sigma1: float = 1.0
    pair_sigma2: float = 10.0
    pair_samples: int = 20000
    # world families
    scale_range: tuple[float, float] = (0.3, 50.0)
    num_objects_range: tuple[int, int] = (6, 18)
    fov_range: tuple[float, float] = (22.0, 65.0)
    photo_fraction: float = 0.5
    specular_fraction: float = 0.35
    camera_effects: bool = False
    depth_percentiles: tuple[float, float] = (1.0, 99.0)
    clearance_retries: int = 12
    clearance_max_back: float = 0.05
    clearance_max_near: float = 0.2

    def __post_init__(self):
        def bad(name, why):
            raise ConfigError(f"SynthConfig.{name}: {why}, got {getattr(self, name)!r}")

        if self.family not in FAMILIES:
            bad("family", f"must be one of {FAMILIES}")
        for name in ("num_views", "width", "height", "supersample", "num_planes", "octaves",
                     "tessellation", "pair_samples"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                bad(name, "must be a positive integer")
        if not isinstance(self.seed, int) or self.seed < 0:
            bad("seed", "must be a non-negative integer")
        if self.num_planes < 2:
            bad("num_planes", "must be >= 2")
        if self.tessellation < 8:
            bad("tessellation", "must be >= 8")
        if self.octaves > 8:
            bad("octaves", "must be <= 8")
        if not 0.0 < self.fov_deg < 170.0:
            bad("fov_deg", "must be in (0, 170)")
        if self.num_objects < 0:
            bad("num_objects", "must be >= 0")
        lo, hi = self.object_size
        if not 0 < lo <= hi:
            bad("object_size", "must be (min, max) with 0 < min <= max")
        a, b = self.texture_strength
        if not 0.0 <= a <= b <= 1.0:
            bad("texture_strength", "must be (min, max) inside [0, 1]")
        for name in ("weak_fraction", "weak_strength", "strength_variation", "ambient"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                bad(name, "must be in [0, 1]")
        for name in ("scene_radius", "base_size", "feature_size", "gt_point_spacing", "depth_interval"):
            if not getattr(self, name) > 0:
                bad(name, "must be positive")
        if self.base_relief < 0 or self.image_noise < 0 or self.principal_jitter < 0:
            raise ConfigError("SynthConfig: base_relief, image_noise and principal_jitter must be >= 0")
        if self.depth_range not in ("fixed", "auto", "percentile"):
            bad("depth_range", "must be 'fixed', 'auto' or 'percentile'")
        lo_p, hi_p = self.depth_percentiles
        if not 0.0 <= lo_p < hi_p <= 100.0:
            bad("depth_percentiles", "must be (low, high) with 0 <= low < high <= 100")
        s0, s1 = self.scale_range
        if not 0 < s0 <= s1:
            bad("scale_range", "must be (min, max) with 0 < min <= max")
        n0, n1 = self.num_objects_range
        if not (isinstance(n0, int) and isinstance(n1, int) and 0 <= n0 <= n1):
            bad("num_objects_range", "must be integers (min, max) with 0 <= min <= max")
        f0, f1 = self.fov_range
        if not 0.0 < f0 <= f1 < 170.0:
            bad("fov_range", "must be (min, max) inside (0, 170)")
        if not isinstance(self.clearance_retries, int) or self.clearance_retries < 0:
            bad("clearance_retries", "must be an integer >= 0")
        for name in ("photo_fraction", "specular_fraction", "clearance_max_back", "clearance_max_near"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                bad(name, "must be in [0, 1]")
        if self.depth_min <= 0:
            bad("depth_min", "must be positive")
        d0, d1 = self.camera_distance
        if not 0 < d0 <= d1:
            bad("camera_distance", "must be (min, max) with 0 < min <= max")
        if not self.ring_elevations_deg or not all(-89.0 < e < 89.0 for e in self.ring_elevations_deg):
            bad("ring_elevations_deg", "must be a non-empty tuple of angles in (-89, 89)")
        if any(s <= 0 for s in self.room_size):
            bad("room_size", "must be positive")
        if self.family == "indoor":
            rx, ry, rz = self.room_size
            if self.inside_radius <= 0 or self.inside_radius > 0.4 * min(rx, ry):
                bad("inside_radius", "must be positive and below 0.4 x the smaller room side")
            h0, h1 = self.camera_height
            if not 0 < h0 <= h1 < rz:
                bad("camera_height", "must be (min, max) inside the room height")
        if self.num_sources < 1:
            bad("num_sources", "must be >= 1")
        if self.visibility_tolerance <= 0 or self.depth_margin < 0:
            raise ConfigError("SynthConfig: visibility_tolerance must be > 0 and depth_margin >= 0")
        if not math.isfinite(sum(self.light_dir)) or sum(c * c for c in self.light_dir) < 1e-12:
            bad("light_dir", "must be a non-zero finite vector")

    @property
    def fixed_depth_max(self) -> float:
        """Far end of the fixed range: ``depth_min + depth_interval * (num_planes - 1)``."""
        return self.depth_min + self.depth_interval * (self.num_planes - 1)

    def to_dict(self) -> dict:
        """JSON-ready dict of every field (tuples become lists)."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "SynthConfig":
        """Inverse of :meth:`to_dict` (e.g. from a scene.json); unknown keys are refused."""
        names = {f.name: f for f in fields(cls)}
        unknown = set(d) - set(names)
        if unknown:
            raise ConfigError(f"SynthConfig: unknown fields {sorted(unknown)}")
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**kw)


_PRESETS = {
    # DTU-like: 640 x 512, f = 1446 px, 2 rings of 15 views, 425 + k * 2.5 mm.
    "dtu_ring": SynthConfig(),
    # A room of 5 x 4 x 2.6 m, 65 deg field of view, depth range from the rendered depths.
    "indoor": SynthConfig(
        family="indoor", units="m", fov_deg=65.0, num_objects=12, object_size=(0.25, 0.6),
        camera_height=(1.2, 1.6), pitch_deg=(-32.0, -5.0), room_size=(5.0, 4.0, 2.6), inside_radius=0.5,
        tessellation=64, feature_size=0.08, texture_strength=(0.45, 1.0), weak_fraction=0.3,
        light_dir=(0.35, 0.25, 0.9), ambient=0.45, depth_range="auto", depth_min=0.3,
        depth_interval=0.02, num_planes=192, gt_point_spacing=0.01, camera_distance=(1.0, 1.0),
        target_height=0.0, target_jitter=0.0, roll_deg=1.0,
    ),
    # The cluttered world (aramvs.synth.world): object rings, rooms, streets, weak texture.
    "objects": SynthConfig(
        family="objects", units="scene", num_views=20, supersample=2, tessellation=48, weak_fraction=0.12,
        weak_strength=0.04, texture_strength=(0.35, 1.0), strength_variation=0.6, image_noise=0.0,
        principal_jitter=2.0, depth_range="percentile", depth_margin=0.1, shadows=True, camera_effects=True,
        gt_point_spacing=0.004, pair_samples=8000, visibility_tolerance=0.01, num_planes=192,
    ),
    "room": SynthConfig(
        family="room", units="m", num_views=20, supersample=2, tessellation=40, weak_fraction=0.2,
        weak_strength=0.04, texture_strength=(0.35, 1.0), strength_variation=0.6, principal_jitter=2.0,
        num_objects_range=(8, 20), depth_range="percentile", depth_margin=0.1, shadows=True, camera_effects=True,
        gt_point_spacing=0.02, pair_samples=8000, visibility_tolerance=0.01, num_planes=192,
    ),
    "outdoor": SynthConfig(
        family="outdoor", units="m", num_views=20, supersample=2, tessellation=32, weak_fraction=0.15,
        weak_strength=0.04, texture_strength=(0.35, 1.0), strength_variation=0.6, principal_jitter=2.0,
        depth_range="percentile", depth_margin=0.1, shadows=True, camera_effects=True, gt_point_spacing=0.1,
        pair_samples=8000, visibility_tolerance=0.01, num_planes=192,
    ),
    "weak": SynthConfig(
        family="weak", units="scene", num_views=20, supersample=2, tessellation=48, weak_fraction=0.7,
        weak_strength=0.03, texture_strength=(0.2, 0.6), strength_variation=0.8, photo_fraction=0.2,
        specular_fraction=0.6, principal_jitter=2.0, depth_range="percentile", depth_margin=0.1, shadows=True,
        camera_effects=True, gt_point_spacing=0.004, pair_samples=8000, visibility_tolerance=0.01, num_planes=192,
    ),
    # Small and fast, for tests: 160 x 128 (DTU's quarter resolution), 8 views.
    "tiny": SynthConfig(
        width=160, height=128, num_views=8, supersample=2, num_objects=3, tessellation=48,
        gt_point_spacing=2.0, pair_samples=5000, azimuth_span_deg=120.0,
    ),
}

PRESETS = tuple(_PRESETS)


def preset(name: str, **overrides) -> SynthConfig:
    """A named configuration (:data:`PRESETS`), optionally with fields replaced.

    Raises:
        ConfigError: for an unknown name or field.
    """
    if name not in _PRESETS:
        raise ConfigError(f"unknown synthetic preset {name!r}; available: {', '.join(PRESETS)}")
    try:
        return replace(_PRESETS[name], **overrides)
    except TypeError as e:
        raise ConfigError(f"preset({name!r}): {e}") from None
