"""Photos to a calibrated MVSNet scene: structure from motion with pycolmap (COLMAP).

Phases, each with a progress bar and a timing in the result:

1. features: SIFT per image (CPU), at most ``max_features`` each (the largest scales),
   intrinsics grouped by :func:`~aramvs.sfm.inputs.camera_groups`; images without an EXIF
   focal length start from ``focal_factor * max(W, H)``.
2. matching: exhaustive (every pair) or sequential (each image with its successors in
   name order), then two-view geometric verification and, with ``guided_matching``, a
   second matching pass under the verified epipolar geometry for the pairs whose images
   have at most ``guided_max_features`` features each.
3. mapping: COLMAP's incremental mapper (bundle adjustment refines focal length and
   distortion). When it ends with several disconnected models the largest is used; the
   images outside it are listed (with their best verified match) and left out.
4. undistortion: the registered images and the model become pinhole.
5. scene: :func:`~aramvs.data.importers.colmap.import_colmap` writes ``images/``, ``cams/``
   (views in sorted image-name order), ``image_names.txt``, ``pair.txt`` and depth ranges
   from the sparse points. Undistorted images of another size than the most common one
   are resized to it (intrinsics adjusted).

Work files (database, sparse models, undistorted images, ``summary.json``) go to
``work_dir``. A second run with the same images and settings finds ``summary.json`` and
the scene and returns the stored result instead of recomputing.
"""
from __future__ import annotations

import contextlib
import json
import shutil
import time
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterator

from aramvs.data.imagefile import image_size
from aramvs.data.importers.colmap import import_colmap
from aramvs.errors import ConfigError, DependencyError, SfMError
from aramvs.fsutil import write_text_atomic
from aramvs.sfm.config import SfMConfig
from aramvs.sfm.inputs import InputImages, camera_groups, collect_images
from aramvs.sfm.phases import exif_focals, extract_features, map_images, match_pairs, undistort, verified_pairs

_MARKER = ".aramvs-sfm"
_WORK_FILES = ("database.db", "database.db-wal", "database.db-shm", "summary.json", "pairs.txt")
_RETRY_DIR = "retry"
_WORK_DIRS = ("sparse", "dense", _RETRY_DIR)
_SUMMARY_VERSION = 3


def import_pycolmap():
    """``pycolmap``, or a :class:`DependencyError` that says how to install it."""
    try:
        import pycolmap
    except ImportError as e:
        raise DependencyError(f"structure from motion needs pycolmap ({e}): pip install 'aramvs[sfm]' "
                              "(./bootstrap.sh installs it)") from None
    return pycolmap


@dataclass(frozen=True)
class SfMResult:
    """What structure from motion found.

    Attributes:
        scene_dir: the written scene (MVSNet layout).
        work_dir: database, models and undistorted images.
        images: usable input images (name order); skipped: ``(name, reason)`` of the rest.
        registered: names of the images in the scene, in view order.
        unregistered: ``(name, reason)`` of usable images that are not in the scene.
        models: registered-image counts of every model COLMAP found, largest first.
        points: sparse points of the chosen model; reprojection_error: its mean, pixels.
        cameras: per COLMAP camera of the model: model name, size and parameters after
            bundle adjustment (before undistortion).
        no_exif: images whose focal length started from the image size.
        matcher: the matcher used; pairs: image pairs matched; verified_pairs: pairs with a
            verified two-view geometry; guided_pairs: pairs matched with guided matching.
        features: SIFT features per image of the pass used: ``min``, ``median``, ``max`` of
            the kept ones, ``found_max`` (the most COLMAP returned for one image) and
            ``capped`` (images cut to ``max_features``).
        seconds: time of each phase.
        notes: what a user should know (left-out images, several models, priors, resizes).
        config: the settings of the pass whose model is used.
        retried: the first pass registered too few images (``retry_below``) and a second,
            more permissive one ran (its phases are in ``seconds`` as ``"retry ..."``, its
            work files in ``work_dir/retry``); the notes say which pass is used.
        reused: the result of an earlier run with the same images and settings.
    """

    scene_dir: str
    work_dir: str
    images: list[str]
    skipped: list[tuple[str, str]]
    registered: list[str]
    unregistered: list[tuple[str, str]]
    models: list[int]
    points: int
    reprojection_error: float
    cameras: list[dict]
    no_exif: list[str]
    matcher: str
    pairs: int
    verified_pairs: int
    seconds: dict[str, float]
    notes: list[str] = field(default_factory=list)
    config: dict = field(default_factory=dict)
    guided_pairs: int = 0
    features: dict = field(default_factory=dict)
    retried: bool = False
    reused: bool = False

    @property
    def registered_fraction(self) -> float:
        return len(self.registered) / max(len(self.images), 1)

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["registered_fraction"] = self.registered_fraction
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SfMResult":
        kw = {k: d[k] for k in cls.__dataclass_fields__ if k in d and k != "reused"}
        kw["skipped"] = [tuple(x) for x in kw.get("skipped", [])]
        kw["unregistered"] = [tuple(x) for x in kw.get("unregistered", [])]
        return cls(**kw)


def _fingerprint(images: InputImages, config: SfMConfig) -> dict:
    return {"version": _SUMMARY_VERSION, "images": [[im.name, list(im.size), im.path.stat().st_size]
                                                    for im in images.images],
            "config": config.to_dict()}


@contextlib.contextmanager
def _colmap_log(pycolmap, verbose: bool) -> Iterator[None]:
    """COLMAP's INFO/WARNING log lines are hidden unless ``verbose`` (errors still show)."""
    old = pycolmap.logging.minloglevel
    if not verbose:
        pycolmap.logging.minloglevel = 2
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = old


def _prepare(scene_dir: Path, work_dir: Path, images_dir: Path, overwrite: bool) -> None:
    """Refuse outputs that hold the input or user files; clear an earlier run's work files."""
    for out in (scene_dir, work_dir):
        r, ri = out.resolve(), images_dir.resolve()
        if r == ri or ri.is_relative_to(r):
            raise ConfigError(f"output folder {out} contains the image folder {images_dir}: choose a new folder")
        if out.exists() and not out.is_dir():
            raise ConfigError(f"output {out} exists and is not a folder")
    rs, rw = scene_dir.resolve(), work_dir.resolve()
    if rw == rs or rw.is_relative_to(rs) or rs.is_relative_to(rw):
        raise ConfigError(f"the work folder {work_dir} and the scene folder {scene_dir} must not contain each other")
    if scene_dir.is_dir() and any(scene_dir.iterdir()) and not overwrite:
        raise ConfigError(f"scene folder {scene_dir} is not empty; choose a new folder or pass overwrite=True "
                          "(--overwrite)")
    if work_dir.is_dir() and any(work_dir.iterdir()):
        if not (work_dir / _MARKER).is_file():
            raise ConfigError(f"work folder {work_dir} is not empty and was not made by aramvs sfm; choose a new folder")
        for name in _WORK_FILES:
            (work_dir / name).unlink(missing_ok=True)
        for name in _WORK_DIRS:
            if (work_dir / name).is_dir():
                shutil.rmtree(work_dir / name)
    work_dir.mkdir(parents=True, exist_ok=True)
    (work_dir / _MARKER).write_text("work files of aramvs sfm (safe to delete)\n")


@dataclass(frozen=True, eq=False)
class _Pass:
    """Features, matching and mapping with one config, in ``folder`` (database, sparse/)."""

    folder: Path
    config: SfMConfig
    matcher: str
    pairs: int
    guided: int
    features: dict[str, tuple[int, int]]
    verified: int
    partners: dict[str, int]
    best_match: dict[str, tuple[int, str]]
    models: dict
    seconds: dict[str, float]

    @property
    def order(self) -> list:
        """Model ids, most registered images (then points) first."""
        return sorted(self.models, key=lambda k: (self.models[k].num_reg_images(), self.models[k].num_points3D()),
                      reverse=True)

    @property
    def counts(self) -> list[int]:
        return [self.models[k].num_reg_images() for k in self.order]

    @property
    def best_id(self):
        return self.order[0]

    @property
    def best(self):
        return self.models[self.best_id]

    @property
    def registered(self) -> list[str]:
        if not self.models:
            return []
        return sorted(self.best.images[i].name for i in self.best.reg_image_ids())

    @property
    def num_registered(self) -> int:
        return self.counts[0] if self.models else 0

    @property
    def focal_factor(self) -> float | None:
        """The largest model's longest focal length over the longer image side (None: no model)."""
        if not self.models:
            return None
        return max(float(c.mean_focal_length()) / max(c.width, c.height) for c in self.best.cameras.values())


def _run_pass(pycolmap, images: InputImages, folder: Path, config: SfMConfig, groups: list[list[str]],
              progress: bool) -> _Pass:
    folder.mkdir(parents=True, exist_ok=True)
    pycolmap.set_random_seed(config.seed)
    db = folder / "database.db"
    seconds = {}
    t0 = time.perf_counter()
    features = extract_features(pycolmap, db, images, groups, config, config.camera_mode == "per-image", progress)
    seconds["features"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    matcher = config.matcher_for(len(images.images))
    n_pairs, n_guided = match_pairs(pycolmap, db, folder, images.names, matcher, config, progress,
                                    {name: kept for name, (_, kept) in features.items()})
    partners, best_match, n_verified = verified_pairs(pycolmap, db)
    seconds["matching"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    models = map_images(pycolmap, db, images.folder, folder / "sparse", len(images.images), config, progress) \
        if n_verified else {}
    seconds["mapping"] = time.perf_counter() - t0
    return _Pass(folder, config, matcher, n_pairs, n_guided, features, n_verified, partners, best_match, dict(models),
                 seconds)


def _feature_stats(features: dict[str, tuple[int, int]]) -> dict:
    if not features:
        return {}
    kept = sorted(k for _, k in features.values())
    return {"min": kept[0], "median": kept[len(kept) // 2], "max": kept[-1],
            "found_max": max(f for f, _ in features.values()), "capped": sum(f > k for f, k in features.values())}


def default_work_dir(scene_dir: str | Path) -> Path:
    """``SCENE_sfm`` beside the scene folder ``SCENE``."""
    scene_dir = Path(scene_dir)
    return scene_dir.parent / f"{scene_dir.name}_sfm"


def run_sfm(images_dir: str | Path, scene_dir: str | Path, config: SfMConfig = SfMConfig(), *,
            work_dir: str | Path | None = None, overwrite: bool = False, progress: bool = True,
            notify: Callable[[str], None] | None = None, verbose: bool = False) -> SfMResult:
    """Structure from motion on a folder of photos, written as an MVSNet scene.

    Args:
        images_dir: the photos (JPEG/PNG, top level of the folder).
        scene_dir: the scene to write: a new or empty folder (apart from ``work_dir``).
        config: the SfM settings.
        work_dir: database, sparse models and undistorted images, outside ``scene_dir``
            (default: :func:`default_work_dir`, ``SCENE_sfm`` beside it).
        overwrite: allow a non-empty ``scene_dir`` (files of an earlier import are
            replaced, nothing else) and redo an earlier run.
        progress: progress bars.
        notify: called with each note for the user as it arises (left-out images, several
            models, focal-length priors, resized views); the notes are also in the result.
        verbose: show COLMAP's own log.

    Returns:
        The :class:`SfMResult` (also written to ``work_dir/summary.json``).

    Raises:
        ConfigError: bad folders or too few usable images.
        SfMError: too few images matched or registered.
        DependencyError: pycolmap is not installed.
    """
    images_dir, scene_dir = Path(images_dir), Path(scene_dir)
    work = Path(work_dir) if work_dir is not None else default_work_dir(scene_dir)
    images = collect_images(images_dir, min_images=config.min_images)
    fp = _fingerprint(images, config)
    if not overwrite and (work / "summary.json").is_file() and (scene_dir / "pair.txt").is_file():
        try:
            stored = json.loads((work / "summary.json").read_text())
        except (OSError, ValueError):
            stored = {}
        if stored.get("fingerprint") == fp:
            return replace(SfMResult.from_dict(stored["result"]), reused=True)
    pycolmap = import_pycolmap()
    _prepare(scene_dir, work, images_dir, overwrite)
    notes: list[str] = []

    def note(msg: str) -> None:
        notes.append(msg)
        if notify is not None:
            notify(msg)

    if images.skipped:
        note(f"{len(images.skipped)} file(s) of {images_dir} left out: "
             + "; ".join(f"{n} ({why})" for n, why in images.skipped[:10])
             + (" ..." if len(images.skipped) > 10 else ""))
    sizes = images.sizes()
    if len(sizes) > 1:
        note(f"images come in {len(sizes)} sizes: " + ", ".join(f"{w}x{h} ({n})" for (h, w), n in sizes.most_common())
             + "; each size gets its own camera and the scene is resized to the most common size")
    seconds: dict[str, float] = {}
    with _colmap_log(pycolmap, verbose):
        t0 = time.perf_counter()
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = config.camera_model
        reader.default_focal_length_factor = config.focal_factor
        exif = exif_focals(pycolmap, images, reader)
        no_exif = [n for n, f in exif.items() if f is None]
        if no_exif:
            hw = images.images[0].size if len(sizes) == 1 else None
            example = (f" ({config.focal_factor * max(hw):.0f} px for {hw[1]}x{hw[0]})" if hw else "")
            which = "all images have" if len(no_exif) == len(images.images) else f"{len(no_exif)} images have"
            note(f"{which} no EXIF focal length: their focal length starts from {config.focal_factor:g} x the "
                 f"longer image side{example} and is refined by bundle adjustment")
        groups = camera_groups(images, config.camera_mode, exif)
        t_exif = time.perf_counter() - t0
        run = _run_pass(pycolmap, images, work, config, groups, progress)
        seconds.update(run.seconds)
        seconds["features"] += t_exif
        retried = config.wants_retry(run.num_registered, len(images.images))
        if retried:
            retry_cfg = config.retry_config(run.focal_factor)
            changes = [f"peak threshold {retry_cfg.peak_threshold:g}", f"min inliers {retry_cfg.min_inliers}"]
            if retry_cfg.refine_distortion != config.refine_distortion:
                changes.append(f"distortion fixed at zero (focal length {run.focal_factor:.1f} x the longer side: "
                               "too narrow a field of view to tell distortion from focal length)")
            first = f"{run.num_registered} of {len(images.images)} images" + (
                f" (models of {', '.join(map(str, run.counts))})" if len(run.counts) > 1 else "")
            again = _run_pass(pycolmap, images, work / _RETRY_DIR, retry_cfg, groups, progress)
            seconds.update({f"retry {k}": v for k, v in again.seconds.items()})
            better = again.num_registered > run.num_registered
            note(f"the first pass registered {first}; a second pass with {', '.join(changes)} registered "
                 f"{again.num_registered}" + ("" if better else "; the first pass is kept"))
            if better:
                run = again
        matcher, n_pairs, n_verified, models = run.matcher, run.pairs, run.verified, run.models
        partners, best_match = run.partners, run.best_match
        if n_verified == 0:
            raise SfMError(f"{images_dir}: no pair of the {len(images.images)} images shares enough matching "
                           "features; the photos must overlap (same scene, 60-80 % in common between neighbours)")
        if not models:
            raise SfMError(f"{images_dir}: COLMAP found no initial image pair ({n_verified} verified pairs of "
                           f"{n_pairs}); the photos need more overlap or texture (or try camera mode 'per-image', "
                           "a lower peak threshold, or matcher 'exhaustive')")
        best_id, rec, registered, counts = run.best_id, run.best, run.registered, run.counts
        if len(models) > 1:
            note(f"COLMAP found {len(models)} disconnected models ({', '.join(map(str, counts))} images); using the "
                 f"largest ({counts[0]} images): the others share too few matches with it")
        in_other = {rec2.images[i].name for k in run.order[1:] for rec2 in [models[k]] for i in rec2.reg_image_ids()}
        unregistered = []
        for name in images.names:
            if name in registered:
                continue
            if name in in_other:
                why = "in a smaller, disconnected model"
            elif partners.get(name, 0) == 0:
                why = "no verified match with any other image"
            else:
                n, other = best_match[name]
                why = f"could not be registered (verified matches with {partners[name]} images, best {n} with {other})"
            unregistered.append((name, why))
        if unregistered:
            note(f"{len(unregistered)} of {len(images.images)} images did not register and are left out: "
                 + "; ".join(f"{n}: {why}" for n, why in unregistered[:20]) + (" ..." if len(unregistered) > 20 else ""))
        if len(registered) < config.min_images:
            raise SfMError(f"{images_dir}: only {len(registered)} of {len(images.images)} images registered "
                           f"(at least {config.min_images} needed); the photos need more overlap or texture")
        cameras = [{"id": int(cid), "model": cam.model_name if hasattr(cam, "model_name") else str(cam.model),
                    "width": int(cam.width), "height": int(cam.height), "params": [float(x) for x in cam.params]}
                   for cid, cam in sorted(rec.cameras.items())]
        model_dir = run.folder / "sparse" / str(best_id)

        t0 = time.perf_counter()
        undistort(pycolmap, model_dir, images_dir, work / "dense", registered, config, progress)
        seconds["undistortion"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    dense = work / "dense"
    und_sizes = {name: image_size(dense / "images" / name) for name in registered}
    if len(set(und_sizes.values())) > 1:
        (th, tw), n = Counter(und_sizes.values()).most_common(1)[0]
        m = len(registered) - n
        note(f"undistorted images come in {len(set(und_sizes.values()))} sizes; {m} {'is' if m == 1 else 'are'} "
             f"resized to the most common, {tw}x{th} (intrinsics adjusted)")
    import_colmap(dense / "sparse", dense / "images", scene_dir, num_planes=config.num_planes,
                  resize_mismatched=True, overwrite=True, progress=progress)
    seconds["scene"] = time.perf_counter() - t0
    result = SfMResult(scene_dir=str(scene_dir), work_dir=str(work), images=images.names,
                       skipped=list(images.skipped), registered=registered, unregistered=unregistered,
                       models=counts, points=int(rec.num_points3D()),
                       reprojection_error=float(rec.compute_mean_reprojection_error()), cameras=cameras,
                       no_exif=no_exif, matcher=matcher, pairs=n_pairs, verified_pairs=n_verified,
                       seconds=seconds, notes=notes, config=run.config.to_dict(),
                       retried=retried, guided_pairs=run.guided, features=_feature_stats(run.features))
    write_text_atomic(work / "summary.json", json.dumps({"fingerprint": fp, "result": result.to_dict()}, indent=1))
    return result


__all__ = ["SfMResult", "run_sfm", "default_work_dir", "import_pycolmap"]
