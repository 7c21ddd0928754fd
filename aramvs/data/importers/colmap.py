"""COLMAP sparse models to the MVSNet scene layout.

Cameras must be pinhole: ``PINHOLE`` and ``SIMPLE_PINHOLE``, or ``SIMPLE_RADIAL``,
``RADIAL``, ``OPENCV``, ``FULL_OPENCV`` whose distortion parameters are all zero. Anything
else is refused with a pointer to ``colmap image_undistorter``, whose output
(``dense/sparse`` + ``dense/images``) imports directly.

COLMAP puts the centre of the top-left pixel at (0.5, 0.5); this code base puts pixel
centres on integers, so ``pixel_offset`` (0.5) is subtracted from the principal point
(MVSNet's colmap2mvsnet skips this, a half-pixel shift).

Sources: MVSNet's score over shared points (:func:`~aramvs.data.viewselect.score_pairs_from_points`,
theta0 5, sigma1 1, sigma2 10, the 10 best with a positive score). Depth range per view:
the 1st and 99th percentiles of the depths of the points it sees, times 0.9 and 1.1
(:func:`~aramvs.data.viewselect.depth_range_from_points`; colmap2mvsnet's 0.75 and 1.25
made SfM ranges about 2x too wide); a view that sees no point in front of it falls back to all
points in front of it that project into its image.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from aramvs.data.cams import validate_camera
from aramvs.data.imagefile import image_size
from aramvs.data.importers._output import check_name, common_size, interval_camera, prepare_output, write_scene
from aramvs.data.importers.colmap_model import ColmapCamera, qvec_to_rotation, read_colmap_model
from aramvs.data.viewselect import ViewScoring, depth_range_from_points, score_pairs_from_points, select_sources
from aramvs.errors import ConfigError, SceneFormatError
from aramvs.fsutil import safe_child
from aramvs.geometry import resize_intrinsics

_RADIAL = {"SIMPLE_RADIAL": 3, "RADIAL": 3, "OPENCV": 4, "FULL_OPENCV": 4}  # index of the first distortion value
_UNDISTORT = ("run `colmap image_undistorter --image_path IMAGES --input_path SPARSE --output_path DENSE` "
              "and import DENSE/sparse with DENSE/images")


def pinhole_intrinsics(cam: ColmapCamera, where: Path, *, pixel_offset: float = 0.5) -> np.ndarray:
    """[3, 3] K of a pinhole(-equivalent) COLMAP camera in this code base's pixel convention.

    Raises:
        SceneFormatError: for a distorting or non-pinhole model.
    """
    p = cam.params
    if cam.model in _RADIAL:
        dist = p[_RADIAL[cam.model]:]
        if np.any(dist != 0):
            raise SceneFormatError(where, f"camera {cam.id} ({cam.model}) has non-zero distortion "
                                   f"{dist.tolist()}: {_UNDISTORT}")
    if cam.model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"):
        fx = fy = p[0]
        cx, cy = p[1], p[2]
    elif cam.model in ("PINHOLE", "OPENCV", "FULL_OPENCV"):
        fx, fy, cx, cy = p[:4]
    else:
        raise SceneFormatError(where, f"camera {cam.id} uses the {cam.model} model, which is not a pinhole: {_UNDISTORT}")
    return np.array([[fx, 0.0, cx - pixel_offset], [0.0, fy, cy - pixel_offset], [0.0, 0.0, 1.0]])


def import_colmap(model_dir: str | Path, images_dir: str | Path, out_dir: str | Path, *, format: str = "auto",
                  scoring: ViewScoring = ViewScoring(), percentiles: tuple[float, float] = (1.0, 99.0),
                  near_factor: float = 0.9, far_factor: float = 1.1, num_planes: int = 192,
                  depth_range: tuple[float, float] | None = None, pixel_offset: float = 0.5,
                  resize_mismatched: bool = False, overwrite: bool = False, progress: bool = True) -> Path:
    """Convert a COLMAP sparse model and its (undistorted) images to a new scene folder.

    Args:
        model_dir: folder with cameras/images/points3D as ``.bin`` or ``.txt``.
        images_dir: the folder the model's image names are relative to.
        out_dir: a new (or empty) folder; see ``overwrite``.
        format: ``"auto"``, ``"bin"`` or ``"txt"``.
        scoring: view-selection weighting and the number of sources (10).
        percentiles, near_factor, far_factor: the per-view depth range (module docstring).
        num_planes: the plane count written in the cam files' depth line.
        depth_range: a fixed ``(min, max)`` for every view instead.
        pixel_offset: subtracted from COLMAP's principal point (0.5, see the module).
        resize_mismatched: images whose size differs from the most common one are resized
            to it (re-encoded as PNG, intrinsics adjusted); otherwise that is an error.
        overwrite: allow a non-empty ``out_dir`` (files of an earlier import are replaced).
        progress: show a progress bar.

    Returns:
        ``out_dir``. Views are the model's images sorted by name; ``image_names.txt`` maps
        ids back to names.
    """
    model_dir, images_dir = Path(model_dir), Path(images_dir)
    if depth_range is not None and not 0 < depth_range[0] < depth_range[1]:
        raise ConfigError(f"depth_range must be (min, max) with 0 < min < max, got {depth_range}")
    model = read_colmap_model(model_dir, format=format)
    where = model.images_file
    if not model.images:
        raise SceneFormatError(where, "the model has no registered images")
    order = sorted(model.images.values(), key=lambda im: im.name)
    index = {im.id: k for k, im in enumerate(order)}
    cam_file = where.with_name("cameras" + where.suffix)
    srcs, Ks, Es, sizes = [], [], [], []
    for im in order:
        check_name(im.name, where)
        p = safe_child(images_dir, im.name, source=where)
        if not p.is_file():
            raise SceneFormatError(p, f"image {im.id} ({im.name}) of {where.name} not found in {images_dir}")
        cam = model.cameras[im.camera_id]
        hw = image_size(p)
        if hw != (cam.height, cam.width):
            raise SceneFormatError(p, f"image is {hw[1]}x{hw[0]} but camera {cam.id} is {cam.width}x{cam.height}: "
                                   "pass the images the model was made from (undistorted ones for dense/sparse)")
        K = pinhole_intrinsics(cam, cam_file, pixel_offset=pixel_offset)
        E = np.eye(4)
        E[:3, :3] = qvec_to_rotation(im.qvec)
        E[:3, 3] = im.tvec
        try:
            validate_camera(K, E, where)
        except SceneFormatError as e:
            raise SceneFormatError(where, f"image {im.id} ({im.name}): {e.reason}") from None
        srcs.append(p)
        Ks.append(K)
        Es.append(E)
        sizes.append(hw)
    target = common_size(sizes, srcs, resize_mismatched)
    Ks = [K if hw == target else resize_intrinsics(K, hw, target) for K, hw in zip(Ks, sizes)]
    pts = model.points
    ids = np.array(sorted(index), np.int64)
    views = np.array([index[i] for i in ids.tolist()], np.int64)[np.searchsorted(ids, pts.track_images)] \
        if len(pts.track_images) else np.zeros(0, np.int64)
    Es_a = np.array(Es)
    centres = -np.einsum("nji,nj->ni", Es_a[:, :3, :3], Es_a[:, :3, 3])
    scores = score_pairs_from_points(centres, pts.xyz, pts.track_ptr, views, scoring)
    pairs = {i: s for i, s in enumerate(select_sources(scores, scoring.num_src))}
    cams = []
    owner = np.repeat(np.arange(len(pts.xyz)), np.diff(pts.track_ptr))
    z_obs = np.einsum("tc,tc->t", pts.xyz[owner], Es_a[views, 2, :3]) + Es_a[views, 2, 3]
    by_view = np.argsort(views, kind="stable")
    bounds = np.searchsorted(views[by_view], np.arange(len(order) + 1))
    for k, im in enumerate(order):
        rng = depth_range
        if rng is None:
            rng = depth_range_from_points(z_obs[by_view[bounds[k]:bounds[k + 1]]], percentiles=percentiles,
                                          near_factor=near_factor, far_factor=far_factor)
        if rng is None:
            rng = depth_range_from_points(_visible_depths(pts.xyz, Ks[k], Es[k], target), percentiles=percentiles,
                                          near_factor=near_factor, far_factor=far_factor)
        if rng is None:
            raise SceneFormatError(where, f"image {im.id} ({im.name}): no 3D point in front of the camera, so no "
                                   "depth range; pass depth_range=(min, max)")
        cams.append(interval_camera(Ks[k], Es[k], rng[0], rng[1], num_planes))
    out = prepare_output(out_dir, [model_dir, images_dir, *srcs], overwrite=overwrite)
    write_scene(out, cams, pairs, srcs, [im.name for im in order], sizes=sizes, target=target, progress=progress)
    return out


def _visible_depths(xyz: np.ndarray, K: np.ndarray, E: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """Depths of the points in front of a camera that project inside its image."""
    cam = xyz @ E[:3, :3].T + E[:3, 3]
    z = cam[:, 2]
    front = z > 0
    uv = cam[front] @ K.T
    u, v = uv[:, 0] / uv[:, 2], uv[:, 1] / uv[:, 2]
    inside = (u >= -0.5) & (u <= hw[1] - 0.5) & (v >= -0.5) & (v <= hw[0] - 0.5)
    return z[front][inside]
