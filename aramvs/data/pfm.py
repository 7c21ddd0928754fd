"""PFM (portable float map) depth files, as written by MVSNet and its successors.

Header: ``PF`` (3 channels) or ``Pf`` (1 channel), newline, ``W H``, newline, the scale
(negative: little-endian data), newline; then ``W * H * C`` float32 values, bottom row
first. The magnitude of the scale is ignored (as every MVS tool does). Trailing bytes after
the raster are ignored.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from aramvs.errors import SceneFormatError
from aramvs.fsutil import read_file, write_bytes_atomic

_HEADER = re.compile(rb"(\d{1,9})\s+(\d{1,9})\s*")
_SCALE = re.compile(rb"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d{1,4})?")
MAX_PIXELS = 1 << 28  # 268 M pixels: far beyond any MVS image; refuses absurd headers
_HEADER_BYTES = 4096  # a PFM header is three short lines; more than this is not a PFM


def _parse_header(data: bytes, path: Path) -> tuple[int, int, int, bool, int]:
    """``(H, W, C, little_endian, raster_offset)`` from the start of a PFM file."""
    lines = []
    pos = 0
    for _ in range(3):
        nl = data.find(b"\n", pos, _HEADER_BYTES)
        if nl < 0:
            raise SceneFormatError(path, "truncated or malformed PFM header (three lines expected)")
        lines.append(data[pos:nl].strip())
        pos = nl + 1
    kind = lines[0]
    if kind not in (b"PF", b"Pf"):
        raise SceneFormatError(path, f"not a PFM file (magic {kind[:8]!r}, expected PF or Pf)", line=1)
    m = _HEADER.fullmatch(lines[1])
    if not m:
        raise SceneFormatError(path, f"bad PFM size line {lines[1][:40]!r}", line=2)
    w, h = int(m.group(1)), int(m.group(2))
    if w <= 0 or h <= 0 or w * h > MAX_PIXELS:
        raise SceneFormatError(path, f"bad PFM size {w}x{h}", line=2)
    if not _SCALE.fullmatch(lines[2]):
        raise SceneFormatError(path, f"bad PFM scale {lines[2][:40]!r}", line=3)
    scale = float(lines[2])
    if not np.isfinite(scale) or scale == 0:
        raise SceneFormatError(path, f"bad PFM scale {scale}", line=3)
    return h, w, (3 if kind == b"PF" else 1), scale < 0, pos


def parse_pfm(data: bytes, path: str | Path = "<pfm>") -> np.ndarray:
    """Decode the bytes of a PFM file.

    Returns:
        float32 [H, W] ("Pf") or [H, W, 3] ("PF"), top row first.

    Raises:
        SceneFormatError: for a truncated or malformed file, naming ``path``.
    """
    path = Path(path)
    h, w, ch, little, pos = _parse_header(data, path)
    n = w * h * ch
    if len(data) - pos < 4 * n:
        raise SceneFormatError(path, f"truncated PFM data: {len(data) - pos} bytes for {w}x{h}x{ch} floats")
    arr = np.frombuffer(data, dtype="<f4" if little else ">f4", count=n, offset=pos).astype(np.float32)
    arr = arr.reshape(h, w, ch) if ch == 3 else arr.reshape(h, w)
    return np.ascontiguousarray(np.flipud(arr))


def read_pfm(path: str | Path) -> np.ndarray:
    """Read a PFM file.

    Returns:
        float32 [H, W] ("Pf") or [H, W, 3] ("PF"), top row first.

    Raises:
        SceneFormatError: for a missing, truncated or malformed file, naming it.
    """
    path = Path(path)
    try:
        data = read_file(path)
    except OSError as e:
        raise SceneFormatError(path, f"cannot read PFM: {e.strerror or e}") from None
    return parse_pfm(data, path)


def pfm_shape(path: str | Path) -> tuple[int, int, int]:
    """``(H, W, C)`` of a PFM file from its header, checking that the raster is complete.

    Reads only the header (and the file size), so it is cheap for validating a scene.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(_HEADER_BYTES)
            f.seek(0, 2)
            size = f.tell()
    except OSError as e:
        raise SceneFormatError(path, f"cannot read PFM: {e.strerror or e}") from None
    h, w, ch, _, pos = _parse_header(head, path)
    if size - pos < 4 * h * w * ch:
        raise SceneFormatError(path, f"truncated PFM data: {size - pos} bytes for {w}x{h}x{ch} floats")
    return h, w, ch


def write_pfm(path: str | Path, image: np.ndarray) -> None:
    """Write a float map (atomically) as little-endian PFM; [H, W] or [H, W, 3]."""
    a = np.asarray(image, dtype=np.float32)
    if a.ndim == 3 and a.shape[2] == 3:
        kind = b"PF"
    elif a.ndim == 2:
        kind = b"Pf"
    else:
        raise ValueError(f"write_pfm: image must be [H, W] or [H, W, 3], got {a.shape}")
    h, w = a.shape[:2]
    if h == 0 or w == 0:
        raise ValueError(f"write_pfm: empty image {a.shape}")
    header = kind + b"\n" + f"{w} {h}\n".encode() + b"-1.0\n"
    body = np.ascontiguousarray(np.flipud(a)).astype("<f4").tobytes()
    write_bytes_atomic(path, header + body)
