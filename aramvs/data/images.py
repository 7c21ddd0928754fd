"""Reading images, masks and depth maps, and fitting them to the network's size.

Images are decoded as stored: EXIF orientation tags are ignored, because calibrations
(COLMAP, MVSNet) refer to the stored pixel grid. Every failure is a
:class:`~aramvs.errors.SceneFormatError` naming the file.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from aramvs.data.imagefile import IMAGE_SUFFIXES, image_size, image_size_from_bytes
from aramvs.data.pfm import read_pfm
from aramvs.errors import ConfigError, SceneFormatError
from aramvs.fsutil import read_file
from aramvs.geometry import crop_intrinsics, resize_intrinsics

__all__ = ["read_image", "read_mask", "read_depth", "image_size", "ImagePlan", "plan_image"]


def _read_bytes(path: Path, what: str) -> bytes:
    try:
        return read_file(path)  # four system calls (each gives up the interpreter lock)
    except OSError as e:
        raise SceneFormatError(path, f"cannot read {what}: {e.strerror or e}") from None


def _decode(path: Path, flags: int, what: str) -> np.ndarray:
    data = _read_bytes(path, what)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        image_size_from_bytes(data, path)
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags) if data else None
    if img is None:
        raise SceneFormatError(path, f"cannot decode {what} (corrupt or unsupported format)")
    return img


def _unit(img: np.ndarray) -> np.ndarray:
    """float32 in [0, 1]; the integer scales divided in place (the same values as
    ``img.astype(np.float32) / 255.0``, one array fewer)."""
    if img.dtype in (np.uint8, np.uint16):
        f = img.astype(np.float32)
        f /= 255.0 if img.dtype == np.uint8 else 65535.0
        return f
    return np.clip(img.astype(np.float32), 0.0, 1.0)


def read_image(path: str | Path) -> np.ndarray:
    """Read a colour image.

    Returns:
        float32 [H, W, 3] RGB in [0, 1] (8-bit / 255, 16-bit / 65535; grey is replicated,
        alpha dropped).

    Raises:
        SceneFormatError: missing, truncated, corrupt or undecodable file, naming it.
    """
    path = Path(path)
    flags = cv2.IMREAD_COLOR | cv2.IMREAD_ANYDEPTH | cv2.IMREAD_IGNORE_ORIENTATION
    img = _decode(path, flags, "image")
    # BGR -> RGB on the stored integers (a quarter of the bytes of the float image)
    img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if img.ndim == 3 and img.shape[2] == 3 else img[..., ::-1]
    return np.ascontiguousarray(_unit(img))


def read_resized(plan: ImagePlan, path: str | Path) -> np.ndarray:
    """:func:`read_image` of ``path`` through ``plan``'s resize (:meth:`ImagePlan.resized`):
    float32 [h, w, 3] at the plan's resized size, for :meth:`ImagePlan.stack_chw` with
    ``resized=True``.

    Raises:
        SceneFormatError: as :func:`read_image`; or the image is not of the plan's input size
            (naming the file).
    """
    img = read_image(path)
    if img.shape[:2] != tuple(plan.in_hw):
        raise SceneFormatError(path, f"image is {img.shape[1]}x{img.shape[0]}, the scene's images are "
                                     f"{plan.in_hw[1]}x{plan.in_hw[0]}")
    return plan.resized(img)


def read_mask(path: str | Path, threshold: float = 127.0) -> np.ndarray:
    """Read a mask image: True where any colour channel exceeds ``threshold``.

    Args:
        threshold: on the 8-bit scale (16-bit masks are compared against
            ``threshold * 257``). 127 for black/white object masks; MVSNet's DTU
            ``depth_visual`` masks use 10.

    Returns:
        bool [H, W].
    """
    path = Path(path)
    img = _decode(path, cv2.IMREAD_UNCHANGED | cv2.IMREAD_IGNORE_ORIENTATION, "mask")
    if img.ndim == 3:
        img = img[..., :3].max(axis=2) if img.shape[2] >= 3 else img[..., 0]
    scale = 257.0 if img.dtype == np.uint16 else 1.0
    return img.astype(np.float32) > threshold * scale


def read_depth(path: str | Path) -> np.ndarray:
    """Read a ground-truth depth map (PFM, one channel).

    Returns:
        float32 [H, W]; non-finite and non-positive values become 0 (invalid).
    """
    path = Path(path)
    d = read_pfm(path)
    if d.ndim != 2:
        raise SceneFormatError(path, f"depth map must have one channel (Pf), got {d.shape[2]}")
    return np.where(np.isfinite(d) & (d > 0), d, 0).astype(np.float32)


@dataclass(frozen=True)
class ImagePlan:
    """How one image size maps to the network's input: an optional resize, then a window.

    The window starts at ``(y0, x0)`` of the resized image and has size ``out_hw``; negative
    offsets and windows reaching past the border are padding (zeros for images, 0 = invalid
    for depth, False for masks). Intrinsics follow through
    :func:`~aramvs.geometry.resize_intrinsics` and
    :func:`~aramvs.geometry.crop_intrinsics` (negative offsets for padding).
    """

    in_hw: tuple[int, int]
    resized_hw: tuple[int, int]
    y0: int
    x0: int
    out_hw: tuple[int, int]

    @property
    def is_identity(self) -> bool:
        return self.in_hw == self.resized_hw == self.out_hw and self.y0 == 0 and self.x0 == 0

    @property
    def valid_window(self) -> tuple[slice, slice]:
        """The output pixels that come from the image (not padding), as slices."""
        (h, w), (H, W) = self.resized_hw, self.out_hw
        return (slice(max(-self.y0, 0), min(h - self.y0, H)), slice(max(-self.x0, 0), min(w - self.x0, W)))

    def intrinsics(self, K: np.ndarray) -> np.ndarray:
        """[3, 3] intrinsics of the output image given those of the input."""
        K2 = resize_intrinsics(K, self.in_hw, self.resized_hw) if self.resized_hw != self.in_hw else np.array(K, np.float64)
        return crop_intrinsics(K2, self.x0, self.y0)

    def _check(self, a: np.ndarray, what: str) -> None:
        if a.shape[:2] != self.in_hw:
            raise ValueError(f"ImagePlan: {what} is {a.shape[:2]}, the plan is for {self.in_hw}")

    def _window(self, a: np.ndarray) -> np.ndarray:
        (h, w), (H, W) = self.resized_hw, self.out_hw
        if (h, w) == (H, W) and self.y0 == 0 and self.x0 == 0:
            return a
        out = np.zeros((H, W) + a.shape[2:], a.dtype)
        ys, xs = self.valid_window
        out[ys, xs] = a[ys.start + self.y0:ys.stop + self.y0, xs.start + self.x0:xs.stop + self.x0]
        return out

    def image(self, img: np.ndarray) -> np.ndarray:
        """[H, W, C] image -> [h, w, C]: area filter when shrinking, bilinear when enlarging
        (both use the pixel-centre convention of ``resize_intrinsics``)."""
        self._check(img, "image")
        return self._window(self._resized(img))

    def resized(self, img: np.ndarray) -> np.ndarray:
        """[H, W, C] image at the plan's input size -> [h, w, C] at its resized size (the resize
        alone, no window): what :meth:`stack_chw` takes with ``resized=True``, e.g. cached
        once per image for the several items that use it (:func:`read_resized`)."""
        self._check(img, "image")
        return self._resized(img)

    def _resized(self, img: np.ndarray) -> np.ndarray:
        if self.resized_hw == self.in_hw:
            return img
        shrink = self.resized_hw[0] * self.resized_hw[1] < self.in_hw[0] * self.in_hw[1]
        return cv2.resize(img, self.resized_hw[::-1], interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)

    def stack_chw(self, imgs, out: np.ndarray | None = None, resized: bool = False) -> np.ndarray:
        """[H, W, C] images -> one [N, C, h, w] array, the same values as stacking
        :meth:`image` of each and moving the channels first, written straight into the
        result (one copy per image instead of three): ``out`` where given (C-contiguous, of
        that shape and the images' dtype; e.g. page-locked memory), else a new array.
        ``resized``: the images are already through :meth:`resized` (the same values result)."""
        imgs = list(imgs)
        for img in imgs:
            if not resized:
                self._check(img, "image")
            elif img.shape[:2] != self.resized_hw:
                raise ValueError(f"ImagePlan: a resized image is {img.shape[:2]}, the plan resizes to {self.resized_hw}")
        C = imgs[0].shape[2] if imgs and imgs[0].ndim == 3 else 1
        shape = (len(imgs), C) + tuple(self.out_hw)
        dtype = imgs[0].dtype if imgs else np.float32
        ys, xs = self.valid_window
        if out is None:
            out = np.zeros(shape, dtype)
        else:
            if out.shape != shape or out.dtype != dtype or not out.flags.c_contiguous:
                raise ValueError(f"ImagePlan.stack_chw: out must be a C-contiguous {dtype} array of shape {shape}, "
                                 f"got {out.dtype} {out.shape}")
            # only the padding is zeroed: the window is written below
            out[:, :, ys.stop:] = 0
            out[:, :, :ys.stop, xs.stop:] = 0
            if ys.start or xs.start:
                out[:, :, :ys.start] = 0
                out[:, :, :, :xs.start] = 0
        src = (slice(ys.start + self.y0, ys.stop + self.y0), slice(xs.start + self.x0, xs.stop + self.x0))
        for n, img in enumerate(imgs):
            win = (img if resized else self._resized(img))[src]
            out[n][:, ys, xs] = win.reshape(win.shape[:2] + (C,)).transpose(2, 0, 1)
        return out

    def nearest(self, a: np.ndarray) -> np.ndarray:
        """[H, W] depth or mask -> [h, w] by nearest neighbour: output pixel i takes the input
        pixel whose area contains its centre, ``floor((i + 0.5) * H / h)``."""
        self._check(a, "map")
        if self.resized_hw != self.in_hw:
            (H, W), (h, w) = self.in_hw, self.resized_hw
            iy = np.minimum(((np.arange(h) + 0.5) * (H / h)).astype(np.int64), H - 1)
            ix = np.minimum(((np.arange(w) + 0.5) * (W / w)).astype(np.int64), W - 1)
            a = a[iy[:, None], ix[None, :]]
        return self._window(a)


def plan_image(in_hw: tuple[int, int], *, max_size: int | None = None, multiple: int = 64,
               fit: str = "pad", anchor: str = "topleft") -> ImagePlan:
    """Plan the resize and crop/pad that bring an image to a multiple of ``multiple``.

    Args:
        in_hw: (H, W) of the image.
        max_size: if set and the longer side exceeds it, resize (keeping the aspect ratio)
            so that the longer side is ``max_size``. Never enlarges.
        multiple: the output sides are multiples of this (64: the network's coarsest
            stride times its U-Net depth). 1 disables the fit.
        fit: ``"pad"`` (default) grows each side to the next multiple, so every pixel of
            the image is kept and gets a depth; ``"crop"`` shrinks to the previous multiple
            (MVSNet's training crops), dropping border pixels.
        anchor: ``"topleft"`` (default) pads or crops at the bottom and right only, so
            pixel coordinates and the principal point are unchanged and the depth of the
            original image is ``depth[:H, :W]``; ``"centre"`` splits the difference
            evenly (MVSNet's centre crop).

    Raises:
        ConfigError: for bad arguments or an image smaller than ``multiple`` with
            ``fit="crop"``.
    """
    if fit not in ("pad", "crop"):
        raise ConfigError(f"fit must be 'pad' or 'crop', got {fit!r}")
    if anchor not in ("topleft", "centre"):
        raise ConfigError(f"anchor must be 'topleft' or 'centre', got {anchor!r}")
    if not (isinstance(multiple, int) and multiple >= 1):
        raise ConfigError(f"multiple must be a positive integer, got {multiple!r}")
    if max_size is not None and not (isinstance(max_size, int) and max_size >= 1):
        raise ConfigError(f"max_size must be a positive integer or None, got {max_size!r}")
    H, W = int(in_hw[0]), int(in_hw[1])
    if H <= 0 or W <= 0:
        raise ConfigError(f"image size must be positive, got {in_hw}")
    h, w = H, W
    if max_size is not None and max(H, W) > max_size:
        s = max_size / max(H, W)
        h, w = max(1, round(H * s)), max(1, round(W * s))
    if fit == "pad":
        oh, ow = math.ceil(h / multiple) * multiple, math.ceil(w / multiple) * multiple
    else:
        oh, ow = (h // multiple) * multiple, (w // multiple) * multiple
        if oh == 0 or ow == 0:
            raise ConfigError(f"image {h}x{w} (after resizing) is smaller than multiple={multiple}; "
                              "use fit='pad'")
    y0, x0 = (0, 0) if anchor == "topleft" else ((h - oh) // 2, (w - ow) // 2)
    return ImagePlan(in_hw=(H, W), resized_hw=(h, w), y0=y0, x0=x0, out_hw=(oh, ow))
