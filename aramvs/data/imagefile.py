"""Cheap structural checks of PNG and JPEG files (no decoding).

:func:`image_size` parses the PNG or JPEG header itself and checks that the file is
complete (PNG ``IEND`` chunk; JPEG end-of-image marker after the first scan), so a scene of
hundreds of views is validated in milliseconds; :func:`image_sizes` checks many files on a
few threads (on slow file systems each file's open and reads wait on the storage). The size
is the stored pixel grid (EXIF orientation is not applied; see :mod:`aramvs.data.images`).
"""
from __future__ import annotations

import struct
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from aramvs.errors import SceneFormatError
from aramvs.fsutil import read_ends, read_file

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
_PNG_SIG = b"\x89PNG\r\n\x1a\n"
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_HEAD = 1 << 16  # bytes read first when looking for a header
_MAX_SIDE = 1 << 16  # PNG allows 2^31; no MVS image is wider than 65536 pixels
# threads of image_sizes: the files' reads overlap (the parsing is a few microseconds a file)
SIZE_THREADS = 8


class _NeedMore(Exception):
    """The header continues past the bytes given."""


def _png_size(data: bytes, path: Path) -> tuple[int, int]:
    if len(data) < 33:
        raise SceneFormatError(path, "truncated PNG header")
    length, ctype = struct.unpack(">I4s", data[8:16])
    if ctype != b"IHDR" or length != 13:
        raise SceneFormatError(path, "corrupt PNG: first chunk is not IHDR")
    w, h = struct.unpack(">II", data[16:24])
    if not (0 < w <= _MAX_SIDE and 0 < h <= _MAX_SIDE):
        raise SceneFormatError(path, f"corrupt PNG: size {w}x{h}")
    return h, w


def _jpeg_header(data: bytes, path: Path) -> tuple[int, int, int]:
    """``(H, W, offset of the first scan)``; raises _NeedMore when ``data`` ends early."""
    pos, size = 2, None
    n = len(data)
    while True:
        if pos >= n:
            raise _NeedMore
        if data[pos] != 0xFF:
            raise SceneFormatError(path, f"corrupt JPEG: no marker at byte {pos}")
        while pos < n and data[pos] == 0xFF:
            pos += 1
        if pos >= n:
            raise _NeedMore
        marker = data[pos]
        pos += 1
        if marker == 0x01 or marker == 0xD8 or 0xD0 <= marker <= 0xD7:
            continue
        if marker == 0xD9:
            raise SceneFormatError(path, "corrupt JPEG: end of image before any scan")
        if marker == 0x00:
            raise SceneFormatError(path, f"corrupt JPEG: invalid marker at byte {pos - 1}")
        if pos + 2 > n:
            raise _NeedMore
        seg = (data[pos] << 8) | data[pos + 1]
        if seg < 2:
            raise SceneFormatError(path, f"corrupt JPEG: segment length {seg} at byte {pos}")
        if marker in _SOF:
            if pos + 7 > n:
                raise _NeedMore
            if seg < 8:
                raise SceneFormatError(path, "corrupt JPEG: short frame header")
            h, w = (data[pos + 3] << 8) | data[pos + 4], (data[pos + 5] << 8) | data[pos + 6]
            if h == 0 or w == 0:
                raise SceneFormatError(path, f"unsupported JPEG: frame size {w}x{h}")
            size = (h, w)
        elif marker == 0xDA:
            if size is None:
                raise SceneFormatError(path, "corrupt JPEG: scan before the frame header")
            return size[0], size[1], pos
        pos += seg


#: Largest image accepted (pixels): 2**28 = 268 M pixels, i.e. 16384 x 16384; larger headers
#: are refused before anything is decoded or allocated.
MAX_IMAGE_PIXELS = 1 << 28


def _size(head: bytes, tail: bytes, total: int, path: Path) -> tuple[int, int]:
    """Size from the first bytes ``head`` and last bytes ``tail`` of a ``total``-byte file;
    raises _NeedMore when the header continues past ``head``."""
    h, w = _raw_size(head, tail, total, path)
    if h * w > MAX_IMAGE_PIXELS:
        raise SceneFormatError(path, f"image of {w}x{h} pixels exceeds the limit of {MAX_IMAGE_PIXELS} pixels "
                                     f"(aramvs.data.imagefile.MAX_IMAGE_PIXELS); downscale it first")
    return h, w


def _raw_size(head: bytes, tail: bytes, total: int, path: Path) -> tuple[int, int]:
    tail_start = total - len(tail)
    if head.startswith(_PNG_SIG):
        h, w = _png_size(head, path)
        i = tail.rfind(b"IEND")
        if i < 0 or tail_start + i < 33:
            raise SceneFormatError(path, "truncated PNG (no IEND chunk)")
        return h, w
    if head.startswith(b"\xff\xd8"):
        try:
            h, w, sos = _jpeg_header(head, path)
        except _NeedMore:
            if len(head) >= total:
                raise SceneFormatError(path, "truncated JPEG header") from None
            raise
        i = tail.rfind(b"\xff\xd9")
        if i < 0 or tail_start + i < sos:
            raise SceneFormatError(path, "truncated JPEG (no end-of-image marker after the scan)")
        return h, w
    raise SceneFormatError(path, f"not a PNG or JPEG file (starts with {head[:8]!r})")


def image_size_from_bytes(data: bytes, path: str | Path = "<image>") -> tuple[int, int]:
    """``(H, W)`` of a whole PNG/JPEG file given as bytes.

    Raises:
        SceneFormatError: unknown format, corrupt or truncated header, missing end marker.
    """
    return _size(data, data, len(data), Path(path))


def image_size(path: str | Path) -> tuple[int, int]:
    """``(H, W)`` of a PNG or JPEG file without decoding it, checking it is complete.

    Reads the first and last 64 KiB (the whole file only when the header is longer).
    """
    path = Path(path)
    try:
        head, tail, total = read_ends(path, _HEAD)  # five system calls (each gives up the lock)
        try:
            return _size(head, tail, total, path)
        except _NeedMore:
            data = read_file(path)
            return _size(data, data, len(data), path)
    except OSError as e:
        raise SceneFormatError(path, f"cannot read image: {e.strerror or e}") from None


def image_sizes(paths, threads: int = SIZE_THREADS) -> list[tuple[int, int]]:
    """``(H, W)`` of each file of ``paths`` (:func:`image_size`), read on up to ``threads`` threads.

    Each file's open and reads wait on the storage, and each gives up the interpreter lock and
    waits to get it back. On the GPU machines the 98 files of dtu_scan24 (images and masks)
    took 0.6-0.9 s one after the other, beside Warp's import (bench/RESULTS.md, thirtieth
    session). Beside a thread running Python on the 2-core CPU: 1.27 s on one thread, 0.27 s on
    eight, 0.33 on sixteen (3.4 and 9.3 ms alone; bench/RESULTS.md, thirty-eighth session). The
    sizes come back in the order of ``paths``.

    Raises:
        SceneFormatError: of the first file in ``paths``' order that fails.
    """
    paths = list(paths)
    if threads <= 1 or len(paths) < 2:
        return [image_size(p) for p in paths]
    with ThreadPoolExecutor(min(threads, len(paths)), thread_name_prefix="aramvs-size") as pool:
        futures = [pool.submit(image_size, p) for p in paths]
        return [f.result() for f in futures]
