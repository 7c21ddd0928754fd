"""Write a synthetic scene with exact ground truth in the MVSNet scene layout.

Layout of ``out_dir``::

    images/00000000.png      RGB, 8 bit
    cams/00000000_cam.txt    K, E, "depth_min depth_interval num_planes depth_max"
    pair.txt                 10 best sources per view (scored on shared GT surface samples)
    depths/00000000.pfm      exact z-depth of the pixel-centre ray, 0 where it hits nothing
    masks/00000000.png       255 where the depth is valid (a surface, inside the view's
                             depth range when mask_out_of_range), else 0
    gt/mesh.ply              the whole scene as one triangle mesh (binary PLY)
    gt/points.ply            uniform surface samples: x y z nx ny nz red green blue views
                             (views = number of views that see the sample)
    gt/scene.json            config, seed, units, bounding box, objects, materials, version

The folder is written into a temporary sibling and renamed into place when complete.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np
import torch

from aramvs.data.cams import Camera, write_cam
from aramvs.data.pairs import write_pairs
from aramvs.data.pfm import write_pfm
from aramvs.errors import ConfigError
from aramvs.synth.config import SynthConfig
from aramvs.synth.effects import apply_effects, draw_params
from aramvs.synth.meshes import sample_surface
from aramvs.pointcloud import write_ply_elements as write_ply  # vertex properties + faces
from aramvs.synth.render import Renderer
from aramvs.synth.scenes import SceneSpec, build_scene, streams
from aramvs.synth.views import pair_scores, select_sources

SYNTH_VERSION = 4  # bump when the same config would produce different files


def _depth_range(cfg: SynthConfig, depth: np.ndarray) -> tuple[float, float, float]:
    """(depth_min, depth_interval, depth_max) of one view."""
    if cfg.depth_range in ("auto", "percentile"):
        valid = depth[depth > 0]
        if valid.size:
            if cfg.depth_range == "auto":
                lo, hi = float(valid.min()), float(valid.max())
            else:
                lo, hi = (float(v) for v in np.percentile(valid, cfg.depth_percentiles))
            lo, hi = lo * (1.0 - cfg.depth_margin), hi * (1.0 + cfg.depth_margin)
            lo, hi = float(f"{lo:.6g}"), float(f"{hi:.6g}")
            if hi > lo > 0:
                return lo, (hi - lo) / (cfg.num_planes - 1), hi
    return cfg.depth_min, cfg.depth_interval, cfg.fixed_depth_max


#: World families: a DTU millimetre corresponds to extent / DTU_EXTENT_MM scene units.
DTU_EXTENT_MM = 400.0


def _png(path: Path, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError(f"PNG encoding failed for {path}")
    path.write_bytes(buf.tobytes())


def _to_uint8(rgb: np.ndarray, noise: float, rng: np.random.Generator) -> np.ndarray:
    if noise > 0:
        rgb = rgb + rng.normal(0.0, noise, rgb.shape).astype(np.float32)
    return np.rint(np.clip(rgb, 0.0, 1.0) * 255.0).astype(np.uint8)


def _prepare_target(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out}: folder exists and is not empty (pass overwrite=True to replace it)")


def _commit(tmp: Path, out: Path) -> None:
    """Rename the finished ``tmp`` onto ``out`` (an old folder is moved aside, then removed)."""
    old = None
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        os.replace(out, old)
    try:
        os.replace(tmp, out)
    except BaseException:
        if old is not None:
            os.replace(old, out)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _scene_json(cfg: SynthConfig, spec: SceneSpec, device: str, n_points: int, lo, hi, spacing: float) -> str:
    from aramvs import __version__

    import warp

    objects = [dict(o, material=m.to_dict()) for o, m in zip(spec.objects, spec.materials)]
    doc = {
        "generator": "aramvs.synth",
        "version": SYNTH_VERSION,
        "aramvs_version": __version__,
        "warp_version": warp.__version__,
        "device": device,
        "family": cfg.family,
        "seed": cfg.seed,
        "units": cfg.units,
        "bbox": {"min": [float(x) for x in lo], "max": [float(x) for x in hi]},
        "num_views": len(spec.cameras),
        "image_size": {"width": cfg.width, "height": cfg.height},
        "conventions": {
            "extrinsics": "world-to-camera [R|t]; projection [[K,0],[0,1]] @ E",
            "pixel_centres": "integer coordinates (ray of pixel (u,v) is K^-1 [u, v, 1])",
            "depth": "camera-z of the pixel-centre ray's first hit; 0 = no surface",
            "mask": "255 = surface" + (" inside the view's depth range" if cfg.mask_out_of_range else ""),
            "colour": "solid 3D textures (procedural, or photos projected triplanarly) and a fixed world "
                      "light: view-independent, except highlights of glossy materials"
                      + ("; per-view camera effects" if cfg.camera_effects else ""),
        },
        "mesh": {"file": "gt/mesh.ply", "vertices": int(len(spec.mesh.vertices)), "faces": spec.mesh.num_faces},
        "points": {
            "file": "gt/points.ply", "count": n_points, "spacing": spacing,
            "density_per_unit_area": 1.0 / spacing ** 2,
            "sampling": "stratified: floor(area / spacing^2 + U) uniform samples per triangle",
            "properties": ["x", "y", "z", "nx", "ny", "nz", "red", "green", "blue", "views"],
            "views": "number of views that see the sample (depth test, relative tolerance "
                     f"{cfg.visibility_tolerance})",
        },
        "light": {"direction": list(spec.light.direction), "ambient": spec.light.ambient,
                  "shading": spec.light.shading, "shadows": spec.light.shadows,
                  "background": list(spec.light.background)},
        "objects": objects,
        "config": cfg.to_dict(),
    }
    if spec.extent is not None:
        doc["extent"] = spec.extent
        doc["dtu_mm"] = spec.extent / DTU_EXTENT_MM
        doc["textures"] = list(spec.texture_names)
        doc["light"].update(color=list(spec.light.color), sky=list(spec.light.sky),
                            background_top=list(spec.light.background_top or spec.light.background))
    return json.dumps(doc, indent=1, sort_keys=True) + "\n"


def generate_scene(config: SynthConfig, out_dir: str | Path, *, device: str = "cpu", progress: bool = True,
                   overwrite: bool = False) -> Path:
    """Render ``config``'s scene with its ground truth into ``out_dir`` (layout: module docstring).

    Args:
        config: the scene (see :mod:`aramvs.synth.config` and :func:`aramvs.synth.preset`).
        out_dir: target folder; must be absent or empty unless ``overwrite``.
        device: Warp device for rendering ("cpu", "cuda", "cuda:N"). The same config on the
            same device gives byte-identical files; CPU and CUDA may differ in the last bits.
        progress: show a progress bar over the views.
        overwrite: replace a non-empty ``out_dir`` (only once the new scene is complete).

    Returns:
        The scene folder.

    Raises:
        FileExistsError: ``out_dir`` is a file, or a non-empty folder without ``overwrite``.
        ConfigError: bad config or unavailable device.
    """
    if not isinstance(config, SynthConfig):
        raise ConfigError(f"generate_scene needs a SynthConfig, got {type(config).__name__}")
    out = Path(out_dir)
    _prepare_target(out, overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    spec = build_scene(config)
    renderer = Renderer(spec.mesh, spec.materials, spec.light, device=device, textures=spec.textures)
    rngs = streams(config.seed)
    effects = draw_params(len(spec.cameras), rngs["noise"]) if config.camera_effects else None
    spacing = config.gt_point_spacing * (spec.extent if spec.extent is not None else 1.0)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private; the scene gets ordinary permissions
    try:
        for sub in ("images", "cams", "depths", "masks", "gt"):
            (tmp / sub).mkdir()
        depths = []
        views = range(len(spec.cameras))
        if progress:
            from tqdm import tqdm

            views = tqdm(views, desc=f"synth {config.family}", unit="view")
        for i in views:
            K, E = spec.cameras[i]
            r = renderer.render(K, E, config.height, config.width, supersample=config.supersample)
            dmin, dint, dmax = _depth_range(config, r.depth)
            valid = r.depth > 0
            if config.mask_out_of_range:
                valid &= (r.depth >= dmin) & (r.depth <= dmax)
            name = f"{i:08d}"
            image = r.image
            if effects is not None:
                one = {k: v[i:i + 1] for k, v in effects.items()}
                image = apply_effects(torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))[None], one)
                image = image[0].permute(1, 2, 0).numpy()
            _png(tmp / "images" / f"{name}.png", _to_uint8(image, config.image_noise, rngs["noise"])[..., ::-1])
            _png(tmp / "masks" / f"{name}.png", np.where(valid, 255, 0).astype(np.uint8))
            write_pfm(tmp / "depths" / f"{name}.pfm", r.depth)
            write_cam(tmp / "cams" / f"{name}_cam.txt",
                      Camera(K=K, E=E, depth_min=dmin, depth_max=dmax, depth_interval=dint,
                             num_planes=config.num_planes))
            depths.append(r.depth)
        pts, nrm, face = sample_surface(spec.mesh, spacing, rngs["points"])
        obj = spec.mesh.object_id[face]
        col = renderer.shade_points(pts, nrm, obj)
        vis = renderer.visibility(pts, spec.cameras, depths, tolerance=config.visibility_tolerance)
        nviews = vis.sum(axis=0)
        seen = np.flatnonzero(nviews > 0)
        pick = seen if len(seen) <= config.pair_samples else np.sort(
            rngs["points"].choice(seen, config.pair_samples, replace=False))
        centres = np.stack([-E[:3, :3].T @ E[:3, 3] for _, E in spec.cameras])
        scores = pair_scores(pts[pick], centres, vis[:, pick], theta0=config.pair_theta0,
                             sigma1=config.pair_sigma1, sigma2=config.pair_sigma2)
        write_pairs(tmp / "pair.txt", select_sources(scores, config.num_sources))
        write_ply(tmp / "gt" / "mesh.ply",
                  {k: spec.mesh.vertices[:, j].astype(np.float32) for j, k in enumerate("xyz")},
                  spec.mesh.faces, comments=(f"aramvs.synth v{SYNTH_VERSION} units {config.units}",))
        c8 = np.rint(np.clip(col, 0, 1) * 255).astype(np.uint8)
        pdata = {k: pts[:, j].astype(np.float32) for j, k in enumerate("xyz")}
        pdata.update({k: nrm[:, j].astype(np.float32) for j, k in enumerate(("nx", "ny", "nz"))})
        pdata.update({k: c8[:, j] for j, k in enumerate(("red", "green", "blue"))})
        pdata["views"] = np.minimum(nviews, 255).astype(np.uint8)
        write_ply(tmp / "gt" / "points.ply", pdata,
                  comments=(f"aramvs.synth v{SYNTH_VERSION} units {config.units} spacing {spacing:.6g}",))
        lo, hi = spec.mesh.bounds()
        (tmp / "gt" / "scene.json").write_text(_scene_json(config, spec, renderer.device, len(pts), lo, hi, spacing),
                                               encoding="utf-8")
        _prepare_target(out, overwrite)
        _commit(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
