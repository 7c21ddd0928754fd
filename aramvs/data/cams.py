"""MVSNet camera files (``cams/00000000_cam.txt``).

Layout::

    extrinsic
    r11 r12 r13 t1        (4 x 4 world-to-camera)
    ...
    0 0 0 1

    intrinsic
    fx 0 cx               (3 x 3)
    0 fy cy
    0 0 1

    DEPTH_MIN DEPTH_INTERVAL [NUM_PLANES [DEPTH_MAX]]     or     DEPTH_MIN DEPTH_MAX

The last line comes in two forms in the wild. MVSNet's DTU cameras (``425 2.5``), its
Tanks-and-Temples cameras and the shipped Middlebury conversions write
``min interval``; BlendedMVS writes ``min interval planes max``; several converters write
``min max``. Three or four values are unambiguous. For two values ``a b``,
``last_line="auto"`` reads:

* ``min interval`` when ``b < a``: a ``min max`` reading would be an empty range, so the
  interval reading is the only valid one (DTU ``425 2.5``);
* ``min max`` when ``b > a``: an interval reading would mean a range more than
  ``num_planes - 1`` (191) times the near depth, which no real scene has.

Pass ``last_line="interval"`` or ``"max"`` to force one reading. In the interval form
without a plane count the range is ``[min, min + interval * (num_planes - 1)]`` with
``default_num_planes`` (192, MVSNet's). :func:`format_cam` always writes the explicit
four-value form when the interval is known, so files written here are never ambiguous.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aramvs.data._text import decode_text, to_float, token_lines
from aramvs.errors import SceneFormatError
from aramvs.fsutil import read_file, write_text_atomic

DEFAULT_NUM_PLANES = 192
MAX_PLANES = 100_000  # a sanity bound on the plane count of a cam file (MVSNet uses <= 512)
_F32_MAX = float(np.finfo(np.float32).max)


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated view: intrinsics, world-to-camera extrinsics and its depth range."""

    K: np.ndarray  # [3, 3] float64
    E: np.ndarray  # [4, 4] float64, world-to-camera
    depth_min: float
    depth_max: float
    depth_interval: float | None = None
    num_planes: int | None = None

    @property
    def P(self) -> np.ndarray:
        """[4, 4] world-to-pixel projection ``[[K, 0], [0, 1]] @ E``."""
        K4 = np.eye(4)
        K4[:3, :3] = self.K
        return K4 @ self.E

    @property
    def centre(self) -> np.ndarray:
        """[3] camera centre in world coordinates."""
        R, t = self.E[:3, :3], self.E[:3, 3]
        return -R.T @ t

    @property
    def axis(self) -> np.ndarray:
        """[3] unit viewing direction (the camera's +z axis) in world coordinates."""
        return self.E[2, :3] / np.linalg.norm(self.E[2, :3])


def parse_cam(text: str, path: str | Path = "<cam>", *, last_line: str = "auto",
              default_num_planes: int = DEFAULT_NUM_PLANES) -> Camera:
    """Parse the text of a camera file; see the module docstring for the format.

    Raises:
        SceneFormatError: naming ``path`` and the line for any malformed or invalid content
            (missing blocks, non-numbers, NaN/Inf, singular intrinsics, a non-rotation,
            an empty depth range).
    """
    path = Path(path)
    if last_line not in ("auto", "interval", "max"):
        raise ValueError(f"last_line must be 'auto', 'interval' or 'max', got {last_line!r}")
    rows = token_lines(text)
    heads: dict[str, int] = {}
    for k, (n, toks) in enumerate(rows):
        word = toks[0].lower()
        if len(toks) == 1 and word in ("extrinsic", "intrinsic"):
            if word in heads:
                raise SceneFormatError(path, f"second '{word}' header", line=n)
            heads[word] = k
    for word in ("extrinsic", "intrinsic"):
        if word not in heads:
            raise SceneFormatError(path, f"missing '{word}' header")

    def block(word: str, nrows: int, ncols: int) -> np.ndarray:
        k0 = heads[word]
        block_rows = rows[k0 + 1:k0 + 1 + nrows]
        for n, toks in block_rows:
            if len(toks) != ncols:
                raise SceneFormatError(path, f"{word} rows must have {ncols} numbers, got {len(toks)}", line=n)
        if len(block_rows) < nrows:
            raise SceneFormatError(path, f"{word} needs {nrows} rows, file ends after {len(block_rows)}",
                                   line=rows[-1][0])
        return np.array([[to_float(t, path, n) for t in toks] for n, toks in block_rows])

    E = block("extrinsic", 4, 4)
    K = block("intrinsic", 3, 3)
    used = {heads["extrinsic"] + i for i in range(5)} | {heads["intrinsic"] + i for i in range(4)}
    rest = [(n, t) for k, (n, t) in enumerate(rows) if k not in used]
    if not rest:
        raise SceneFormatError(path, "missing depth range line (DEPTH_MIN DEPTH_INTERVAL ...)")
    k_after = heads["intrinsic"] + 4
    after = [r for k, r in enumerate(rows) if k >= k_after and k not in used]
    n, toks = after[0] if after else rest[0]  # MVSNet order: the depth line follows the intrinsics
    extra = [r for r in rest if r[0] != n]
    if extra:
        raise SceneFormatError(path, f"unexpected content {' '.join(extra[0][1])[:40]!r}", line=extra[0][0])
    if not 2 <= len(toks) <= 4:
        raise SceneFormatError(path, f"depth line must have 2 to 4 numbers, got {len(toks)}", line=n)
    vals = [to_float(t, path, n) for t in toks]
    interval = planes = None
    if len(vals) == 2:
        a, b = vals
        mode = last_line if last_line != "auto" else ("interval" if b < a else "max")
        if mode == "interval":
            interval, planes = b, default_num_planes
            dmin, dmax = a, a + b * (planes - 1)
        else:
            dmin, dmax = a, b
    else:
        dmin, interval, planes_f = vals[0], vals[1], vals[2]
        if planes_f != int(planes_f) or not 2 <= planes_f <= MAX_PLANES:
            raise SceneFormatError(path, f"number of planes must be an integer in [2, {MAX_PLANES}], "
                                   f"got {toks[2][:20]}", line=n)
        planes = int(planes_f)
        dmax = vals[3] if len(vals) == 4 else dmin + interval * (planes - 1)
    if interval is not None and not interval > 0:
        raise SceneFormatError(path, f"depth interval must be positive, got {interval:g}", line=n)
    if not dmin > 0:
        raise SceneFormatError(path, f"depth_min must be positive, got {dmin:g}", line=n)
    if not dmin < dmax:
        raise SceneFormatError(path, f"depth_min ({dmin:g}) must be smaller than depth_max ({dmax:g})", line=n)
    if not dmax <= _F32_MAX:
        raise SceneFormatError(path, f"depth_max {dmax:g} does not fit float32", line=n)
    validate_camera(K, E, path)
    return Camera(K=K, E=E, depth_min=float(dmin), depth_max=float(dmax),
                  depth_interval=None if interval is None else float(interval), num_planes=planes)


def validate_camera(K: np.ndarray, E: np.ndarray, where: str | Path = "<camera>") -> None:
    """Refuse non-finite or float32-overflowing values, singular intrinsics (fx, fy and
    det(K) must be positive) and extrinsics whose rotation is not a rotation (tolerance
    1e-3 on R R^T = I, det R > 0)."""
    K = np.asarray(K, dtype=np.float64)
    E = np.asarray(E, dtype=np.float64)
    if K.shape != (3, 3) or E.shape != (4, 4):
        raise SceneFormatError(where, f"camera must be K [3, 3] and E [4, 4], got {K.shape} and {E.shape}")
    if not (np.isfinite(K).all() and np.isfinite(E).all()):
        raise SceneFormatError(where, "camera contains NaN or Inf")
    if np.abs(K).max() > _F32_MAX or np.abs(E).max() > _F32_MAX:
        raise SceneFormatError(where, "camera values do not fit float32")
    if not np.allclose(K[2], [0, 0, 1], atol=1e-6):
        raise SceneFormatError(where, f"intrinsic last row must be [0 0 1], got {K[2].tolist()}")
    if not (K[0, 0] > 1e-9 and K[1, 1] > 1e-9 and np.linalg.det(K) > 1e-12):
        raise SceneFormatError(where, f"singular intrinsics (fx={K[0, 0]:g}, fy={K[1, 1]:g}, "
                               f"det={np.linalg.det(K):g}; need fx, fy > 0 and det > 0)")
    if not np.allclose(E[3], [0, 0, 0, 1], atol=1e-6):
        raise SceneFormatError(where, f"extrinsic last row must be [0 0 0 1], got {E[3].tolist()}")
    R = E[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-3) or np.linalg.det(R) < 0:
        raise SceneFormatError(where, "extrinsic rotation is not orthonormal with det +1")


def read_cam(path: str | Path, **kw) -> Camera:
    """Read a camera file (keywords as :func:`parse_cam`); errors name the file and line."""
    path = Path(path)
    try:
        data = read_file(path)
    except OSError as e:
        raise SceneFormatError(path, f"cannot read camera file: {e.strerror or e}") from None
    return parse_cam(decode_text(data, path, "camera file"), path, **kw)


def format_cam(cam: Camera) -> str:
    """Text of a camera file; writes ``min interval planes max`` when known, else ``min max``.

    Numbers are written with 17 significant digits, so a file read back gives the same
    float64 values.
    """
    lines = ["extrinsic"]
    lines += [" ".join(f"{v:.17g}" for v in row) for row in cam.E]
    lines += ["", "intrinsic"]
    lines += [" ".join(f"{v:.17g}" for v in row) for row in cam.K]
    lines.append("")
    if cam.depth_interval is not None and cam.num_planes is not None:
        lines.append(f"{cam.depth_min:.17g} {cam.depth_interval:.17g} {cam.num_planes} {cam.depth_max:.17g}")
    else:
        lines.append(f"{cam.depth_min:.17g} {cam.depth_max:.17g}")
    return "\n".join(lines) + "\n"


def write_cam(path: str | Path, cam: Camera) -> None:
    """Write a camera file atomically."""
    write_text_atomic(path, format_cam(cam))
