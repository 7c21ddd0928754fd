"""Colour maps for depth, confidence and error maps, and atomic PNG writing.

Every function returns uint8 RGB images [H, W, 3]; invalid pixels are black. Inputs may be
numpy arrays or torch tensors (any device). Colour tables come from OpenCV's
``applyColorMap`` (TURBO, VIRIDIS, INFERNO, ...) or, for the signed error map, from a
built-in blue-white-red table.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from aramvs.errors import ConfigError
from aramvs.fsutil import atomic_path
from aramvs.tensors import to_numpy

COLORMAPS = {
    "turbo": cv2.COLORMAP_TURBO, "jet": cv2.COLORMAP_JET, "viridis": cv2.COLORMAP_VIRIDIS,
    "inferno": cv2.COLORMAP_INFERNO, "magma": cv2.COLORMAP_MAGMA, "plasma": cv2.COLORMAP_PLASMA,
    "hot": cv2.COLORMAP_HOT, "bone": cv2.COLORMAP_BONE, "gray": None,
}


def _diverging_lut() -> np.ndarray:
    """[256, 3] RGB: blue (-1) -> white (0) -> red (+1), linear in each half."""
    t = np.linspace(-1.0, 1.0, 256)
    blue, white, red = np.array([33, 102, 172.0]), np.array([247, 247, 247.0]), np.array([178, 24, 43.0])
    lut = np.where(t[:, None] < 0, white + (-t[:, None]) * (blue - white), white + t[:, None] * (red - white))
    return np.round(lut).astype(np.uint8)


_DIVERGING = _diverging_lut()


def _map2d(x, name: str) -> np.ndarray:
    a = to_numpy(x, name)
    if a.ndim == 3 and a.shape[0] == 1:
        a = a[0]
    if a.ndim != 2:
        raise ConfigError(f"{name}: expected a map [H, W], got shape {a.shape}")
    return a.astype(np.float64)


def _valid(a: np.ndarray, valid, positive: bool) -> np.ndarray:
    v = np.isfinite(a)
    if positive:
        v &= a > 0
    if valid is not None:
        m = to_numpy(valid, "valid").astype(bool)
        if m.shape != a.shape:
            raise ConfigError(f"valid mask {m.shape} does not match the map {a.shape}")
        v &= m
    return v


def apply_colormap(values01: np.ndarray, valid: np.ndarray, colormap: str = "turbo") -> np.ndarray:
    """Map values in [0, 1] (clipped) to uint8 RGB [H, W, 3]; pixels where ``valid`` is False -> black."""
    if colormap not in COLORMAPS:
        raise ConfigError(f"unknown colormap {colormap!r}; choose from {sorted(COLORMAPS)}")
    u8 = np.round(np.clip(np.nan_to_num(values01), 0.0, 1.0) * 255).astype(np.uint8)
    if COLORMAPS[colormap] is None:
        rgb = np.repeat(u8[..., None], 3, axis=2)
    else:
        rgb = cv2.applyColorMap(u8, COLORMAPS[colormap])[..., ::-1]
    rgb = np.ascontiguousarray(rgb)
    rgb[~valid] = 0
    return rgb


def robust_range(values, valid=None, percentiles: tuple[float, float] = (2.0, 98.0)) -> tuple[float, float]:
    """(low, high) percentiles of the valid (finite, > 0) values; (0, 1) when there are none."""
    a = np.asarray(to_numpy(values, "values"), dtype=np.float64)
    v = _valid(a, valid, positive=True)
    if not v.any():
        return 0.0, 1.0
    lo, hi = np.percentile(a[v], percentiles)
    return float(lo), float(hi)


def colorize_depth(depth, valid=None, *, value_range: tuple[float, float] | None = None,
                   percentiles: tuple[float, float] = (2.0, 98.0), colormap: str = "turbo",
                   near_is_warm: bool = True) -> np.ndarray:
    """Depth map [H, W] -> RGB uint8 [H, W, 3].

    Args:
        depth: depth (0 / non-finite = invalid).
        valid: optional bool [H, W]; False pixels are black too.
        value_range: fixed (near, far); default: robust ``percentiles`` of the valid depth.
        colormap: one of :data:`COLORMAPS`.
        near_is_warm: near depths red (TURBO's hot end), far blue.
    """
    d = _map2d(depth, "depth")
    v = _valid(d, valid, positive=True)
    lo, hi = value_range if value_range is not None else robust_range(d, v, percentiles)
    t = (d - lo) / max(hi - lo, 1e-12)
    return apply_colormap(1.0 - t if near_is_warm else t, v, colormap)


def colorize_confidence(conf, valid=None, *, colormap: str = "viridis") -> np.ndarray:
    """Confidence / probability map in [0, 1] -> RGB uint8; non-finite pixels black."""
    c = _map2d(conf, "confidence")
    return apply_colormap(c, _valid(c, valid, positive=False), colormap)


def colorize_error(error, valid=None, *, vmax: float, signed: bool = False,
                   colormap: str = "inferno") -> np.ndarray:
    """Error map -> RGB uint8 on a fixed scale (comparable across images).

    Args:
        error: [H, W] error (e.g. ``pred - gt`` for signed, ``|pred - gt|`` otherwise).
        valid: bool [H, W] of pixels with GT; others (and non-finite) are black.
        vmax: the error mapped to the end of the scale (larger values saturate).
        signed: blue (negative) - white (0) - red (positive) over [-vmax, vmax]; otherwise
            ``colormap`` over [0, vmax].
    """
    if not vmax > 0:
        raise ConfigError(f"vmax must be > 0, got {vmax}")
    e = _map2d(error, "error")
    v = _valid(e, valid, positive=False)
    if not signed:
        return apply_colormap(np.abs(e) / vmax, v, colormap)
    idx = np.round((np.clip(np.nan_to_num(e) / vmax, -1, 1) + 1) * 127.5).astype(np.int64)
    rgb = _DIVERGING[idx]
    rgb[~v] = 0
    return rgb


def to_uint8_image(image) -> np.ndarray:
    """RGB image [H, W, 3] / [3, H, W] / [H, W] (uint8, or float in [0, 1]) -> uint8 [H, W, 3]."""
    a = to_numpy(image, "image")
    chw = a.ndim == 3 and a.shape[0] in (1, 3) and a.shape[2] not in (1, 3)
    if a.ndim == 3 and a.dtype == np.float32:
        # the values converted in the array's own layout (a [3, H, W] network input is read
        # plane by plane, not across its strides), the channels moved last as bytes
        u = _float32_to_uint8(a)
        if chw:
            return cv2.merge(list(u)) if u.shape[0] == 3 else np.repeat(u[0][..., None], 3, axis=2)
        a = u
    elif chw:
        a = np.transpose(a, (1, 2, 0))
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ConfigError(f"image must be [H, W, 3], [3, H, W] or [H, W], got {a.shape}")
    if a.dtype != np.uint8:
        a = np.round(np.clip(np.nan_to_num(a.astype(np.float64)), 0.0, 1.0) * 255).astype(np.uint8)
    return np.ascontiguousarray(a)


def _float32_to_uint8(a: np.ndarray) -> np.ndarray:
    """round(clip(nan_to_num(a), 0, 1) * 255) as uint8, of float32 ``a``, in float32: x * 255
    rounded to float32 lies on the same side of every k + 0.5 as in float64 unless it lands on
    it exactly; those few values are redone in float64 (so the bytes are the float64 formula's).
    ``fmax``/``fmin`` clip with NaN to 0 and the infinities to the ends, in two passes."""
    b = np.fmax(a, np.float32(0.0))
    np.fmin(b, np.float32(1.0), out=b)
    b *= 255
    r = np.rint(b)
    np.subtract(b, r, out=b)
    half = np.abs(b, out=b) == 0.5
    if half.any():
        r[half] = np.round(np.clip(a[half].astype(np.float64), 0.0, 1.0) * 255)
    return r.astype(np.uint8)


#: PNG settings of colour-mapped maps (:func:`write_png` ``mapped=True``): no row filter, zlib
#: level 1. A map's colours repeat along rows and columns, so the filters OpenCV tries by default
#: gain little: on the 2-core CPU a noisy synthetic 1280x960 depth preview encoded in 38 against
#: 53 ms (1.5 against 2.3 MB), the demo's smoother maps (upsampled to 1280x960) in 15-19 against
#: 24-48 ms and 2-3x smaller (bench/RESULTS.md, thirty-seventh session). Photos keep OpenCV's default.
MAPPED_PNG = (cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE, cv2.IMWRITE_PNG_COMPRESSION, 1)


def write_png(path: str | Path, image, *, mapped: bool = False) -> Path:
    """Write an RGB image (see :func:`to_uint8_image`) as PNG, atomically; ``mapped``: the
    image is a colour-mapped map (a depth, confidence or error preview), written with
    :data:`MAPPED_PNG` (the same pixels, encoded faster and smaller)."""
    rgb = to_uint8_image(image)
    path = Path(path)
    with atomic_path(path, suffix=".png") as tmp:
        if not cv2.imwrite(str(tmp), rgb[..., ::-1], list(MAPPED_PNG) if mapped else []):
            raise OSError(f"cannot write PNG {path}")
    return path
