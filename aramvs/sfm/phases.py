"""The COLMAP phases of :func:`aramvs.sfm.run.run_sfm`, one function each, on pycolmap:
pair lists (exhaustive in blocks, sequential with quadratic steps), EXIF focal lengths,
feature extraction (with a true cap on the features per image), matching with geometric
verification (guided where the feature counts are small), the verified-pair census,
incremental mapping and undistortion. Each takes the imported ``pycolmap`` module and
explicit settings, and shows its own progress bar.
"""
from __future__ import annotations

import contextlib
import sqlite3
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
from tqdm import tqdm

from aramvs.fsutil import write_text_atomic
from aramvs.sfm.config import SfMConfig
from aramvs.sfm.inputs import InputImages


def chunks(seq: Sequence, n: int) -> Iterator[Sequence]:
    for i in range(0, len(seq), n):
        yield seq[i:i + n]


def exhaustive_pairs(names: Sequence[str], block: int = 8) -> list[list[tuple[str, str]]]:
    """Every unordered pair of ``names``, in blocks (one block = the pairs between two
    groups of ``block`` images, which share their loaded features)."""
    groups = list(chunks(list(names), block))
    out = []
    for a in range(len(groups)):
        for b in range(a, len(groups)):
            pairs = [(x, y) for i, x in enumerate(groups[a]) for j, y in enumerate(groups[b]) if a != b or j > i]
            if pairs:
                out.append(pairs)
    return out


def sequential_pairs(names: Sequence[str], overlap: int, *, quadratic: bool = True) -> list[tuple[str, str]]:
    """Each image with its ``overlap`` successors in order and, with ``quadratic``, with the
    ones ``2**k`` further on (k < overlap): COLMAP's sequential matching for video frames."""
    n = len(names)
    steps = set(range(1, overlap + 1))
    if quadratic:
        steps |= {1 << k for k in range(overlap) if (1 << k) < n}
    return [(names[i], names[i + s]) for i in range(n) for s in sorted(steps) if i + s < n]


def exif_focals(pycolmap, images: InputImages, reader) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for im in images.images:
        try:
            cam = pycolmap.infer_camera_from_image(im.path, reader)
        except Exception:  # unreadable metadata: treated as no EXIF
            out[im.name] = None
            continue
        out[im.name] = float(cam.focal_length) if cam.has_prior_focal_length else None
    return out


def keypoint_scales(keypoints: np.ndarray) -> np.ndarray:
    """Scale of each COLMAP keypoint (rows ``x, y, a11, a12, a21, a22``): the mean length of
    the affine shape's two columns, as ``FeatureKeypoint::ComputeScale``."""
    kp = np.asarray(keypoints, np.float64)
    return 0.5 * (np.hypot(kp[:, 2], kp[:, 4]) + np.hypot(kp[:, 3], kp[:, 5]))


def largest_scale_subset(keypoints: np.ndarray, n: int) -> np.ndarray:
    """Indices (ascending) of the ``n`` largest-scale keypoints (all of them when there are
    no more than ``n``); ties keep the earlier rows."""
    if len(keypoints) <= n:
        return np.arange(len(keypoints))
    order = np.argsort(-keypoint_scales(keypoints), kind="stable")
    return np.sort(order[:n])


def cap_features(pycolmap, db: Path, names: Sequence[str], max_features: int) -> dict[str, tuple[int, int]]:
    """Cut the features of the images ``names`` in the database to at most ``max_features``,
    keeping the largest scales (COLMAP's rule; its own ``max_num_features`` keeps whole scale
    levels and every orientation, up to ~2.7x the limit). Returns ``name: (found, kept)``."""
    counts: dict[str, tuple[int, int]] = {}
    cut: dict[int, tuple[np.ndarray, object, np.ndarray]] = {}
    with pycolmap.Database.open(db) as d:
        for name in names:
            iid = d.read_image_with_name(name).image_id
            n = d.num_keypoints_for_image(iid)
            counts[name] = (n, min(n, max_features))
            if n <= max_features:
                continue
            kp, desc = d.read_keypoints(iid), d.read_descriptors(iid)
            keep = largest_scale_subset(kp, max_features)
            cut[iid] = (np.ascontiguousarray(kp[keep]), desc.type, np.ascontiguousarray(desc.data[keep]))
    if not cut:
        return counts
    # pycolmap writes keypoints and descriptors of an image once only: the old rows go first
    with contextlib.closing(sqlite3.connect(db)) as con, con:
        for table in ("keypoints", "descriptors"):
            con.executemany(f"DELETE FROM {table} WHERE image_id = ?", [(int(i),) for i in cut])
    with pycolmap.Database.open(db) as d:
        for iid, (kp, kind, desc) in cut.items():
            d.write_keypoints(iid, kp)
            d.write_descriptors(iid, pycolmap.FeatureDescriptors(kind, desc))
    return counts


def extract_features(pycolmap, db: Path, images: InputImages, groups: list[list[str]], config: SfMConfig,
             per_image: bool, progress: bool) -> dict[str, tuple[int, int]]:
    """SIFT features of every image into ``db``, at most ``config.max_features`` each.
    Returns ``name: (features COLMAP found, features kept)``."""
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = config.camera_model
    reader.default_focal_length_factor = config.focal_factor
    ext = pycolmap.FeatureExtractionOptions()
    ext.max_image_size = config.max_image_size
    ext.num_threads = config.num_threads
    ext.sift.max_num_features = config.max_features
    ext.sift.peak_threshold = config.peak_threshold
    step = 4 if config.num_threads == -1 else max(2 * config.num_threads, 1)
    counts: dict[str, tuple[int, int]] = {}
    with tqdm(total=len(images.images), desc="sfm features", unit="image", dynamic_ncols=True,
              disable=not progress) as bar:
        for group in groups:
            cam_id = -1
            for chunk in chunks(group, step):
                reader.existing_camera_id = cam_id
                mode = pycolmap.CameraMode.PER_IMAGE if per_image else pycolmap.CameraMode.SINGLE
                pycolmap.extract_features(db, images.folder, image_names=list(chunk), camera_mode=mode,
                                          reader_options=reader, extraction_options=ext)
                if not per_image and cam_id == -1:
                    with pycolmap.Database.open(db) as d:
                        cam_id = d.read_image_with_name(chunk[0]).camera_id
                counts.update(cap_features(pycolmap, db, chunk, config.max_features))
                bar.update(len(chunk))
    return counts


def match_pairs(pycolmap, db: Path, work: Path, names: list[str], matcher: str, config: SfMConfig,
           progress: bool, features: dict[str, int] | None = None) -> tuple[int, int]:
    """Match the pairs of ``matcher`` and verify them; guided matching for the pairs
    :meth:`SfMConfig.guided_for` allows, given the ``features`` per image name (None: read
    from the database). Returns (pairs matched, pairs of them with guided matching)."""
    if matcher == "exhaustive":
        blocks = exhaustive_pairs(names)
    else:
        blocks = list(chunks(sequential_pairs(names, config.sequential_overlap), 64))
    total = sum(len(b) for b in blocks)
    if features is None:
        with pycolmap.Database.open(db) as d:
            features = {im.name: d.num_keypoints_for_image(im.image_id) for im in d.read_all_images()}
    options = {}
    for guided in (False, True):
        mo = pycolmap.FeatureMatchingOptions()
        mo.num_threads = config.num_threads
        mo.guided_matching = guided
        mo.max_num_matches = max(mo.max_num_matches, config.max_features)
        options[guided] = mo
    vo = pycolmap.TwoViewGeometryOptions()
    vo.ransac.random_seed = config.seed
    pairing = pycolmap.ImportedPairingOptions()
    pairing.match_list_path = str(work / "pairs.txt")
    n_guided = 0
    with tqdm(total=total, desc=f"sfm matching ({matcher})", unit="pair", dynamic_ncols=True,
              disable=not progress) as bar:
        for block in blocks:
            split = {False: [], True: []}
            for a, b in block:
                split[config.guided_for(features.get(a, 0), features.get(b, 0))].append((a, b))
            n_guided += len(split[True])
            for guided, pairs in split.items():
                if not pairs:
                    continue
                write_text_atomic(work / "pairs.txt", "".join(f"{a} {b}\n" for a, b in pairs))
                pycolmap.match_image_pairs(db, matching_options=options[guided], pairing_options=pairing,
                                           verification_options=vo)
                bar.update(len(pairs))
    (work / "pairs.txt").unlink(missing_ok=True)
    return total, n_guided


def verified_pairs(pycolmap, db: Path) -> tuple[dict[str, int], dict[str, tuple[int, str]], int]:
    """Per image name: how many images it has a verified geometry with, and its best one."""
    with pycolmap.Database.open(db) as d:
        names = {im.image_id: im.name for im in d.read_all_images()}
        pair_ids, counts = d.read_two_view_geometry_num_inliers()
    partners: dict[str, int] = {n: 0 for n in names.values()}
    best: dict[str, tuple[int, str]] = {}
    n_ok = 0
    for pid, cnt in zip(pair_ids, counts):
        a, b = pid if isinstance(pid, tuple) else pycolmap.pair_id_to_image_pair(pid)
        if cnt <= 0:
            continue
        n_ok += 1
        for x, y in ((names[a], names[b]), (names[b], names[a])):
            partners[x] += 1
            if cnt > best.get(x, (0, ""))[0]:
                best[x] = (int(cnt), y)
    return partners, best, n_ok


def map_images(pycolmap, db: Path, images_dir: Path, out: Path, n_images: int, config: SfMConfig, progress: bool):
    opts = pycolmap.IncrementalPipelineOptions()
    opts.random_seed = config.seed
    opts.num_threads = config.num_threads
    opts.mapper.abs_pose_min_num_inliers = config.min_inliers
    opts.ba_refine_extra_params = config.refine_distortion
    opts.mapper.abs_pose_refine_extra_params = config.refine_distortion
    opts.min_model_size = min(opts.min_model_size, config.min_images)
    opts.extract_colors = True
    bar = tqdm(total=n_images, desc="sfm mapping", unit="image", dynamic_ncols=True, disable=not progress)
    count = [0]

    def step(k: int) -> None:
        count[0] += k
        bar.n = min(count[0], n_images)
        bar.refresh()

    try:
        models = pycolmap.incremental_mapping(db, images_dir, out, options=opts,
                                              initial_image_pair_callback=lambda: step(2),
                                              next_image_callback=lambda: step(1))
    finally:
        bar.close()
    return models


def undistort(pycolmap, model_dir: Path, images_dir: Path, out: Path, names: list[str], config: SfMConfig,
               progress: bool) -> None:
    uo = pycolmap.UndistortCameraOptions()
    uo.max_image_size = config.undistort_max_size
    with tqdm(total=len(names), desc="sfm undistortion", unit="image", dynamic_ncols=True,
              disable=not progress) as bar:
        for chunk in chunks(names, 8):
            pycolmap.undistort_images(out, model_dir, images_dir, image_names=list(chunk), undistort_options=uo,
                                      num_threads=config.num_threads)
            bar.update(len(chunk))


__all__ = ["exhaustive_pairs", "sequential_pairs", "exif_focals", "extract_features", "cap_features",
           "keypoint_scales", "largest_scale_subset", "match_pairs", "verified_pairs",
           "map_images", "undistort", "chunks"]
