"""Fuse a folder of depth maps into one coloured point cloud (PLY) with per-view masks.

Reads what ``aramvs infer`` writes (``DIR/depth_est``, ``DIR/confidence``, and the cameras
and images matching the depth maps in ``DIR/cams``, ``DIR/images``); for depth maps from
elsewhere the scene's own cameras and images are used, both scaled to the depth maps'
size (depth maps of the whole, possibly resized, image).
"""
from __future__ import annotations

import os
import re
import shutil
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from aramvs.errors import ConfigError, SceneFormatError


@dataclass
class FusedCloud:
    points: np.ndarray  # [P, 3] float32
    colors: np.ndarray  # [P, 3] uint8
    view_ids: list[int]
    counts: list[dict]  # per view: view, photometric, geometric, final
    #: wall seconds of the parts: "read" (maps, cameras, images to the device), "fuse" (the
    #: fusion op, synchronised), "write" (masks and PLY)
    seconds: dict = field(default_factory=dict)


#: Depth / confidence maps are named by view id; anything else (e.g. a temporary file left by
#: a killed run) is ignored.
MAP_NAME = re.compile(r"^\d+\.pfm$")


def depth_map_files(folder: Path) -> list[Path]:
    """``folder/*.pfm`` named by view id, sorted by id."""
    return sorted((p for p in folder.glob("*.pfm") if MAP_NAME.match(p.name)), key=lambda p: int(p.stem))


def _camera_and_image(vid: int, depth_dir: Path, scene, hw: tuple[int, int]):
    """K, E and the RGB image of a view at the depth map's size ``hw``.

    Both come from the same place: the depth folder's cams/ and images/ (written by
    ``aramvs infer`` for exactly these depth maps), else the scene, whose image and K are
    resized to the depth map (depth maps of a resized, uncropped image).
    """
    import cv2

    from aramvs.data.cams import read_cam
    from aramvs.data.images import read_image
    from aramvs.geometry import resize_intrinsics

    cam_file = depth_dir / "cams" / f"{vid:08d}_cam.txt"
    img_file = depth_dir / "images" / f"{vid:08d}.png"
    if cam_file.is_file() and img_file.is_file():
        cam, img = read_cam(cam_file), read_image(img_file)
        if img.shape[:2] != hw:
            raise SceneFormatError(img_file, f"view {vid}: image {img.shape[:2]} does not match its depth map {hw}")
        return cam.K.copy(), cam.E, img
    if scene is None:
        missing = cam_file if not cam_file.is_file() else img_file
        raise SceneFormatError(missing, f"view {vid}: missing; pass the scene folder to take cameras and images from it")
    if vid not in scene.views:
        raise SceneFormatError(scene.root, f"view {vid} has a depth map but is not a view of the scene")
    view = scene.views[vid]
    img = read_image(view.image)
    K = view.camera.K.copy()
    if img.shape[:2] != hw:
        K = resize_intrinsics(K, img.shape[:2], hw)
        img = cv2.resize(img, hw[::-1], interpolation=cv2.INTER_AREA)
    return K, view.camera.E, img


def _rgb8(img: np.ndarray) -> np.ndarray:
    """The 8-bit colours fusion gives a float image (``round(255 * value)``, as
    :func:`aramvs.ops.fusion.fuse_depth_maps` does): a quarter of the bytes to stack and to
    move to the device (49 views at 1600x1216: 286 MB instead of 1.1 GB), the same points."""
    return np.round(img.astype(np.float64) * 255.0).clip(0, 255).astype(np.uint8)


def read_threads() -> int:
    """Threads that read a depth folder's views: the cores torch may use."""
    return max(1, torch.get_num_threads())


def load_depth_folder(depth_dir: Path, scene_dir: Path | None):
    """An inference folder's maps with their cameras, images and source lists, ready to fuse.

    Returns:
        (ids, depths, confidences, Ks, Es, images, sources): the view ids in order; per view
        the [H, W] depth and confidence, K [3, 3] at the maps' size, world-to-camera E
        [4, 4], the image [H, W, 3] uint8 RGB; and per view the indices (into ``ids``) of its
        pair.txt sources that were inferred too.
    """
    from aramvs.data.pairs import read_pairs
    from aramvs.data.pfm import read_pfm
    from aramvs.data.scene import Scene

    dmaps = depth_map_files(depth_dir / "depth_est")
    if not dmaps:
        raise SceneFormatError(depth_dir / "depth_est", "no depth maps (<view id>.pfm) to fuse")
    ids = [int(p.stem) for p in dmaps]
    scene = Scene.load(scene_dir) if scene_dir is not None else None
    if (depth_dir / "pair.txt").is_file():
        pairs = read_pairs(depth_dir / "pair.txt")
    elif scene is not None:
        pairs = scene.pairs
    else:
        raise SceneFormatError(depth_dir, "no pair.txt (neither in the depth folder nor a scene given)")

    def load(vid: int, p: Path):
        d = read_pfm(p)
        cp = depth_dir / "confidence" / p.name
        if not cp.is_file():
            raise SceneFormatError(cp, f"view {vid}: confidence map missing")
        c = read_pfm(cp)
        if d.ndim != 2 or c.shape != d.shape:
            raise SceneFormatError(cp, f"view {vid}: confidence {c.shape} does not match depth {d.shape}")
        K, E, img = _camera_and_image(vid, depth_dir, scene, d.shape)
        return d, c, K, E, _rgb8(img)

    # the views are read on threads (file reads and OpenCV's decoding release the GIL);
    # map() keeps the order and raises the first failing view's error
    with ThreadPoolExecutor(max(1, min(len(ids), read_threads(), 8))) as pool:
        views = list(pool.map(load, ids, dmaps))
    depths, confs, Ks, Es, images = (list(x) for x in zip(*views))
    shapes = {d.shape for d in depths}
    if len(shapes) > 1:
        raise SceneFormatError(depth_dir / "depth_est", f"depth maps of different sizes {sorted(shapes)} "
                                                        f"(from runs with different --max-size?)")
    index = {v: i for i, v in enumerate(ids)}
    sources = [[index[s] for s, _ in pairs.get(v, []) if s in index] for v in ids]
    return ids, depths, confs, Ks, Es, images, sources


def fuse_depth_folder(depth_dir: Path, config, *, scene_dir: Path | None = None,
                      device: str | torch.device = "cpu", backend: str = "auto", progress: bool = True):
    """Fuse an inference folder's maps (:func:`load_depth_folder`) in memory, writing nothing.

    Returns:
        (ids, extrinsics, result): the view ids in order, their world-to-camera E [N, 4, 4]
        (float64 numpy) and the :class:`~aramvs.ops.fusion.FusionResult` on ``device``.
    """
    ids, Es, res, _ = _fuse_depth_folder_timed(depth_dir, config, scene_dir=scene_dir, device=device,
                                               backend=backend, progress=progress)
    return ids, Es, res


def _sync(dev: torch.device) -> None:
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def _fuse_depth_folder_timed(depth_dir: Path, config, *, scene_dir, device, backend, progress):
    """:func:`fuse_depth_folder` plus wall seconds of reading and of the fusion op."""
    from aramvs.ops.fusion import fuse_depth_maps

    dev = torch.device(device)
    t0 = time.perf_counter()
    ids, depths, confs, Ks, Es, images, sources = load_depth_folder(depth_dir, scene_dir)
    tensors = (torch.from_numpy(np.stack(depths)).to(dev), torch.from_numpy(np.stack(confs)).to(dev),
               torch.from_numpy(np.stack(images)).to(dev),
               torch.from_numpy(np.stack(Ks)).float().to(dev), torch.from_numpy(np.stack(Es)).float().to(dev))
    _sync(dev)
    t1 = time.perf_counter()
    res = fuse_depth_maps(*tensors, sources, config, backend=backend, progress=progress)
    _sync(dev)
    t2 = time.perf_counter()
    return ids, np.stack(Es).astype(np.float64), res, {"read": t1 - t0, "fuse": t2 - t1}


def fuse_folder(depth_dir: str | Path, out_ply: str | Path, config=None, *, scene_dir: str | Path | None = None,
                mask_dir: str | Path | None = None, device: str | torch.device = "cpu", backend: str = "auto",
                progress: bool = True, overwrite: bool = False) -> FusedCloud:
    """Fuse ``depth_dir``'s depth maps; write ``out_ply`` and per-view mask PNGs.

    Args:
        depth_dir: output folder of ``aramvs infer`` (or any folder with depth_est/ and
            confidence/ PFMs plus cams/images, or a ``scene_dir`` supplying them).
        out_ply: the point cloud to write (binary PLY, x y z + RGB).
        overwrite: replace an existing PLY / mask files; without it they are refused, so
            no file a user has (a GT cloud, a scene's masks/) is ever overwritten.
        config: a :class:`aramvs.ops.fusion.FusionConfig` (default thresholds).
        mask_dir: where to write ``{id:08d}.png`` kept-pixel masks (default: next to the
            PLY, ``<name>_masks/``).
    """
    from aramvs.ops.fusion import FusionConfig
    from aramvs.pointcloud import write_ply
    from aramvs.viz import write_png

    config = config or FusionConfig()
    depth_dir = Path(depth_dir)
    scene_dir = Path(scene_dir) if scene_dir else None
    out_ply = Path(out_ply)
    mask_dir = Path(mask_dir) if mask_dir else out_ply.with_name(out_ply.stem + "_masks")
    if not overwrite:
        if out_ply.exists():
            raise ConfigError(f"{out_ply} exists; choose another --out or pass --overwrite")
        if mask_dir.is_dir() and any(mask_dir.iterdir()):
            raise ConfigError(f"mask folder {mask_dir} is not empty; choose another --masks or pass --overwrite")
    if mask_dir.is_dir():
        foreign = [q.name for q in mask_dir.iterdir() if not re.match(r"^\d{8}\.png$", q.name)]
        if foreign:
            raise ConfigError(f"mask folder {mask_dir} holds other files ({foreign[:3]}); --overwrite only replaces "
                              f"a mask folder written by aramvs fuse; choose another --masks")
    ids, _, res, seconds = _fuse_depth_folder_timed(depth_dir, config, scene_dir=scene_dir, device=device,
                                                    backend=backend, progress=progress)
    t_write = time.perf_counter()
    points = res.points.cpu().numpy()
    colors = res.colors.cpu().numpy()
    masks = res.masks.cpu().numpy()
    counts = [{"view": vid, "photometric": int(res.photometric_counts[i]), "geometric": int(res.geometric_counts[i]),
               "final": int(res.final_counts[i]), "pixels": int(masks[i].size)} for i, vid in enumerate(ids)]
    # masks go to a temporary folder renamed into place, the PLY last: an interrupted run
    # leaves nothing under the final names, and running it again completes the job
    mask_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{mask_dir.name}.", suffix=".tmp", dir=mask_dir.parent))
    try:
        for i, vid in enumerate(ids):
            write_png(tmp / f"{vid:08d}.png", masks[i].astype(np.float32))
        if mask_dir.exists():
            shutil.rmtree(mask_dir)  # only reached with overwrite=True or an empty folder
        os.replace(tmp, mask_dir)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    write_ply(out_ply, points, colors)
    seconds["write"] = time.perf_counter() - t_write
    return FusedCloud(points, colors, ids, counts, seconds)


def counts_table(cloud: FusedCloud) -> str:
    lines = ["| view | photometric | geometric | kept | kept % |", "|---|---|---|---|---|"]
    for c in cloud.counts:
        lines.append(f"| {c['view']} | {c['photometric']} | {c['geometric']} | {c['final']} | "
                     f"{100.0 * c['final'] / max(c['pixels'], 1):.1f} |")
    lines.append(f"| all {len(cloud.counts)} | {sum(c['photometric'] for c in cloud.counts)} | "
                 f"{sum(c['geometric'] for c in cloud.counts)} | {len(cloud.points)} points | |")
    return "\n".join(lines)
