"""Middlebury multi-view stereo sets (``*_par.txt``) to the MVSNet scene layout.

``*_par.txt``: the number of images ``N``, then one line per image
``name k11 k12 k13 k21 k22 k23 k31 k32 k33 r11 r12 r13 r21 r22 r23 r31 r32 r33 t1 t2 t3``;
the projection is ``K [R | t]`` with ``[R | t]`` world-to-camera, which is the MVSNet
extrinsic as it stands (K is kept as given, no pixel-centre shift).

The sets ship no points, so sources are chosen by the triangulation angle at the scene
centre (the bounding-box centre) with MVSNet's G weighting, excluding zero-baseline pairs
(the ring sets contain one viewpoint twice) and pairs whose optical axes differ by more
than 90 degrees; see :mod:`aramvs.data.viewselect`. Each view's depth range covers the
bounding box (nearest corner x 0.95, farthest x 1.05), which the README.txt beside the
par file gives; pass ``bbox`` or a fixed ``depth_range`` otherwise.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aramvs.data._text import leading_count, read_text, to_float, token_lines
from aramvs.data.cams import validate_camera
from aramvs.data.imagefile import image_size
from aramvs.data.importers._output import check_name, common_size, interval_camera, prepare_output, write_scene
from aramvs.data.viewselect import (ViewScoring, axes_centre, depth_range_from_box, score_pairs_from_geometry,
                                    select_sources)
from aramvs.errors import ConfigError, SceneFormatError
from aramvs.fsutil import safe_child
from aramvs.geometry import resize_intrinsics

_TRIPLE = re.compile(r"\(\s*([^()\s,]+)[\s,]+([^()\s,]+)[\s,]+([^()\s,]+)\s*\)")


@dataclass(frozen=True, eq=False)
class ParEntry:
    """One line of a par file."""

    name: str
    K: np.ndarray  # [3, 3]
    E: np.ndarray  # [4, 4] world-to-camera
    line: int


def parse_middlebury_par(text: str, path: str | Path = "<par>") -> list[ParEntry]:
    """Parse a ``*_par.txt``; errors name the file and line."""
    path = Path(path)
    rows = token_lines(text)
    count = leading_count(rows, path, "par", "images")
    if len(rows) - 1 != count:
        raise SceneFormatError(path, f"header says {count} images, file has {len(rows) - 1} lines",
                               line=rows[-1][0])
    out, names = [], set()
    for n, toks in rows[1:]:
        if len(toks) != 22:
            raise SceneFormatError(path, f"expected 'name' + 21 numbers (K, R, t), got {len(toks)} tokens", line=n)
        name = toks[0]
        if name in names:
            raise SceneFormatError(path, f"image {name!r} listed twice", line=n)
        names.add(name)
        v = np.array([to_float(t, path, n) for t in toks[1:]])
        E = np.eye(4)
        E[:3, :3] = v[9:18].reshape(3, 3)
        E[:3, 3] = v[18:21]
        K = v[:9].reshape(3, 3)
        try:
            validate_camera(K, E, path)
        except SceneFormatError as e:
            raise SceneFormatError(path, f"image {name}: {e.reason}", line=n) from None
        out.append(ParEntry(name, K, E, n))
    return out


def read_middlebury_par(path: str | Path) -> list[ParEntry]:
    return parse_middlebury_par(read_text(path, "par file"), path)


def read_middlebury_bbox(readme: str | Path) -> tuple[np.ndarray, np.ndarray] | None:
    """The bounding box of a Middlebury README.txt (two ``(x y z)`` triples after the words
    "bounding box"), or None if it has none."""
    readme = Path(readme)
    text = read_text(readme, "README")
    at = text.lower().find("bounding box")
    if at < 0:
        return None
    found = _TRIPLE.findall(text[at:])
    if len(found) < 2:
        raise SceneFormatError(readme, "'bounding box' is not followed by two (x y z) triples")
    lo, hi = (np.array([to_float(t, readme, None, "bounding-box coordinate") for t in f]) for f in found[:2])
    return np.minimum(lo, hi), np.maximum(lo, hi)


def import_middlebury(par_file: str | Path, out_dir: str | Path, *, images_dir: str | Path | None = None,
                      bbox: str | tuple | None = "auto", depth_range: tuple[float, float] | None = None,
                      scoring: ViewScoring = ViewScoring(), near_factor: float = 0.95, far_factor: float = 1.05,
                      num_planes: int = 192, min_baseline: float = 1e-3, max_axis_angle: float = 90.0,
                      resize_mismatched: bool = False, overwrite: bool = False, progress: bool = True) -> Path:
    """Convert a Middlebury set to a new MVSNet-layout scene folder.

    Args:
        par_file: the ``*_par.txt``.
        out_dir: a new (or empty) folder; see ``overwrite``.
        images_dir: where the images named in the par file are (default: beside it).
        bbox: ``"auto"`` reads README.txt beside the par file; or ``(min_xyz, max_xyz)``;
            or None (then ``depth_range`` is required).
        depth_range: a fixed ``(min, max)`` for every view, overriding the box.
        scoring: the angle weighting and number of sources (10).
        near_factor, far_factor: margins of the box's depth range.
        num_planes: the plane count written in the cam files' depth line.
        min_baseline, max_axis_angle: pair exclusions, see
            :func:`~aramvs.data.viewselect.score_pairs_from_geometry`.
        resize_mismatched: resize images of another size than the most common one to it
            (intrinsics adjusted) instead of raising.
        overwrite: allow a non-empty ``out_dir`` (files of an earlier import are replaced).
        progress: show a progress bar.

    Returns:
        ``out_dir``, loadable with :meth:`aramvs.data.scene.Scene.load`. View ``i`` is the
        par file's ``i``-th line; ``image_names.txt`` maps ids back to names.
    """
    par_file = Path(par_file)
    entries = read_middlebury_par(par_file)
    if not entries:
        raise SceneFormatError(par_file, "par file lists no images")
    images_dir = Path(images_dir) if images_dir is not None else par_file.parent
    srcs = []
    for e in entries:
        check_name(e.name, par_file)
        p = safe_child(images_dir, e.name, source=par_file)
        if not p.is_file():
            raise SceneFormatError(p, f"image {e.name!r} of {par_file.name}:{e.line} not found")
        srcs.append(p)
    sizes = [image_size(p) for p in srcs]  # also checks every image is a complete PNG/JPEG
    target = common_size(sizes, srcs, resize_mismatched)
    box = None
    if isinstance(bbox, str):
        if bbox != "auto":
            raise ConfigError(f"bbox must be 'auto', (min_xyz, max_xyz) or None, got {bbox!r}")
        readme = par_file.parent / "README.txt"
        box = read_middlebury_bbox(readme) if readme.is_file() else None
    elif bbox is not None:
        lo, hi = (np.asarray(b, np.float64).reshape(3) for b in bbox)
        if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (hi > lo).all()):
            raise ConfigError(f"bbox must be finite (min_xyz, max_xyz) with min < max, got {bbox}")
        box = (lo, hi)
    if depth_range is None and box is None:
        raise ConfigError(f"no bounding box for {par_file} (no README.txt with one): pass bbox=(min_xyz, max_xyz) "
                          "or depth_range=(min, max)")
    if depth_range is not None and not 0 < depth_range[0] < depth_range[1]:
        raise ConfigError(f"depth_range must be (min, max) with 0 < min < max, got {depth_range}")
    cams = []
    for e, hw in zip(entries, sizes):
        rng = depth_range if depth_range is not None else depth_range_from_box(e.E, *box, near_factor=near_factor,
                                                                               far_factor=far_factor)
        if rng is None:
            raise SceneFormatError(par_file, f"image {e.name}: the bounding box is not in front of the camera",
                                   line=e.line)
        K = e.K if hw == target else resize_intrinsics(e.K, hw, target)
        cams.append(interval_camera(K, e.E, rng[0], rng[1], num_planes))
    centres = np.array([c.centre for c in cams])
    axes = np.array([c.axis for c in cams])
    centre = 0.5 * (box[0] + box[1]) if box is not None else axes_centre(centres, axes)
    scores = score_pairs_from_geometry(centres, axes, centre, scoring, min_baseline=min_baseline,
                                       max_axis_angle=max_axis_angle)
    pairs = {i: s for i, s in enumerate(select_sources(scores, scoring.num_src))}
    out = prepare_output(out_dir, [par_file, images_dir, *srcs], overwrite=overwrite)
    write_scene(out, cams, pairs, srcs, [e.name for e in entries], sizes=sizes, target=target, progress=progress)
    return out
