"""Object-mask scores of a reconstruction: how much of the object it covers, how much of it is
object, and how much of the fused cloud lies inside the masks' visual hull.

For a scene with object masks (DTU scan 24's ``masks/``, white = object), but no GT depth:

* coverage (a): share of object-mask pixels that keep a depth after fusion;
* precision (b): share of kept pixels that lie inside the object masks;
* hull share (c): share of fused points inside the visual hull carved from the masks. A
  point is inside when it projects into the object mask in every view where it lands inside
  the image; points that land inside fewer than ``min_views`` images are undetermined and
  left out of the share (counted apart).

The functions take arrays; :func:`aramvs.pipeline.masks.score_mask_folder` reads a folder.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from aramvs.errors import ConfigError


def resize_crop_mask(mask: np.ndarray, scale: float, offset: tuple[int, int], size: tuple[int, int]) -> np.ndarray:
    """A mask at the resolution of a rescaled and cropped image (e.g. DTU's 640x512 crop).

    The mask is resized by ``scale`` (area filter, kept where at least half the area is
    object), then the window of ``size`` = (width, height) at ``offset`` = (x0, y0) is cut.

    Args:
        mask: bool [H, W].

    Returns:
        bool [size[1], size[0]].

    Raises:
        ConfigError: the window does not fit the resized mask.
    """
    if mask.ndim != 2:
        raise ConfigError(f"resize_crop_mask: mask must be [H, W], got {mask.shape}")
    if not scale > 0:
        raise ConfigError(f"resize_crop_mask: scale must be > 0, got {scale}")
    H, W = mask.shape
    h, w = int(round(H * scale)), int(round(W * scale))
    m = mask.astype(np.float32)
    if (h, w) != (H, W):
        m = cv2.resize(m, (w, h), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    x0, y0 = offset
    if x0 < 0 or y0 < 0 or x0 + size[0] > w or y0 + size[1] > h:
        raise ConfigError(f"resize_crop_mask: a {size[0]}x{size[1]} window at ({x0}, {y0}) does not fit the "
                          f"{w}x{h} mask (a {W}x{H} mask scaled by {scale})")
    return m[y0:y0 + size[1], x0:x0 + size[0]] >= 0.5


@dataclass(frozen=True)
class PixelMaskScores:
    """Pixel counts of kept-depth masks against object masks, pooled over views.

    Attributes:
        object_pixels: object-mask pixels; kept_pixels: pixels with a depth after fusion;
        kept_in_object: both.
    """

    object_pixels: int
    kept_pixels: int
    kept_in_object: int

    @property
    def coverage(self) -> float:
        """(a) share of object pixels that keep a depth (NaN without object pixels)."""
        return self.kept_in_object / self.object_pixels if self.object_pixels else float("nan")

    @property
    def precision(self) -> float:
        """(b) share of kept pixels inside the object masks (NaN without kept pixels)."""
        return self.kept_in_object / self.kept_pixels if self.kept_pixels else float("nan")

    def __add__(self, other: "PixelMaskScores") -> "PixelMaskScores":
        return PixelMaskScores(self.object_pixels + other.object_pixels, self.kept_pixels + other.kept_pixels,
                               self.kept_in_object + other.kept_in_object)

    def to_dict(self) -> dict:
        return {"coverage": self.coverage, "precision": self.precision, "object_pixels": self.object_pixels,
                "kept_pixels": self.kept_pixels, "kept_in_object": self.kept_in_object}


def pixel_mask_scores(kept: np.ndarray, obj: np.ndarray, *, where: str = "view") -> PixelMaskScores:
    """Counts of one view: ``kept`` and ``obj`` are bool [H, W] of the same shape."""
    if kept.shape != obj.shape or kept.ndim != 2:
        raise ConfigError(f"{where}: kept mask {kept.shape} and object mask {obj.shape} must be the same [H, W]")
    kept, obj = kept.astype(bool), obj.astype(bool)
    return PixelMaskScores(int(obj.sum()), int(kept.sum()), int((kept & obj).sum()))


@dataclass(frozen=True)
class HullScores:
    """Fused points against the visual hull of the object masks.

    Attributes:
        points: all points; determined: those inside at least ``min_views`` images;
        inside: determined points inside the hull; min_views: the requirement.
    """

    points: int
    determined: int
    inside: int
    min_views: int

    @property
    def share(self) -> float:
        """(c) share of determined points inside the hull (NaN when none is determined)."""
        return self.inside / self.determined if self.determined else float("nan")

    def to_dict(self) -> dict:
        return {"hull_share": self.share, "points": self.points, "determined": self.determined,
                "inside": self.inside, "min_views": self.min_views}


def visual_hull_inside(points: np.ndarray, Ks: np.ndarray, Es: np.ndarray, masks: np.ndarray, *,
                       min_views: int = 3, chunk: int = 1 << 20, device=None) -> tuple[np.ndarray, np.ndarray]:
    """Which points lie inside the visual hull of object masks.

    A point projects to the nearest pixel of every view; a view counts when the point is in
    front of the camera and the pixel inside the image. The point is inside the hull when
    every counting view's mask is set there, and determined when at least ``min_views``
    views count.

    Args:
        points: [P, 3] world points.
        Ks: [N, 3, 3] intrinsics at the masks' resolution; Es: [N, 4, 4] world-to-camera.
        masks: bool [N, H, W] object masks.
        min_views: least number of views a point must land in to be determined (>= 1).
        chunk: points per batch (memory).
        device: None: NumPy; a torch device ("cpu", "cuda"): the same arithmetic in float64
            torch there (the DTU scan's 9 M points x 49 views: seconds on a GPU instead of
            most of a minute), with the same results.

    Returns:
        (inside bool [P] (False for undetermined points), views int [P]: how many views count).
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    Ks, Es, masks = np.asarray(Ks, np.float64), np.asarray(Es, np.float64), np.asarray(masks, bool)
    if masks.ndim != 3 or Ks.shape != (len(masks), 3, 3) or Es.shape != (len(masks), 4, 4):
        raise ConfigError(f"visual_hull_inside: need masks [N, H, W], Ks [N, 3, 3], Es [N, 4, 4]; got "
                          f"{masks.shape}, {Ks.shape}, {Es.shape}")
    if min_views < 1:
        raise ConfigError(f"visual_hull_inside: min_views must be >= 1, got {min_views}")
    if device is not None:
        inside, views = _hull_torch(points, Ks, Es, masks, chunk, device)
        return inside & (views >= min_views), views
    N, H, W = masks.shape
    inside = np.ones(len(points), bool)
    views = np.zeros(len(points), np.int32)
    for a in range(0, len(points), chunk):
        p = points[a:a + chunk]
        ok_all = np.ones(len(p), bool)
        cnt = np.zeros(len(p), np.int32)
        for k in range(N):
            cam = p @ Es[k, :3, :3].T + Es[k, :3, 3]
            z = cam[:, 2]
            front = z > 1e-9
            uvw = cam @ Ks[k].T
            zs = np.where(front, uvw[:, 2], 1.0)
            u = np.rint(uvw[:, 0] / zs)
            v = np.rint(uvw[:, 1] / zs)
            seen = front & (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
            ui, vi = u[seen].astype(np.int64), v[seen].astype(np.int64)
            hit = np.zeros(len(p), bool)
            hit[seen] = masks[k, vi, ui]
            ok_all &= ~seen | hit
            cnt += seen
        inside[a:a + chunk] = ok_all
        views[a:a + chunk] = cnt
    return inside & (views >= min_views), views


def _hull_torch(points: np.ndarray, Ks: np.ndarray, Es: np.ndarray, masks: np.ndarray, chunk: int, device):
    """:func:`visual_hull_inside`'s loop in float64 torch on ``device`` (round half to even
    like ``np.rint``, so both paths pick the same pixels)."""
    import torch

    dev = torch.device(device)
    N, H, W = masks.shape
    R = torch.from_numpy(np.ascontiguousarray(Es[:, :3, :3])).to(dev)
    t = torch.from_numpy(np.ascontiguousarray(Es[:, :3, 3])).to(dev)
    K = torch.from_numpy(np.ascontiguousarray(Ks)).to(dev)
    M = torch.from_numpy(np.ascontiguousarray(masks)).to(dev).reshape(N, H * W)
    inside = np.ones(len(points), bool)
    views = np.zeros(len(points), np.int32)
    for a in range(0, len(points), chunk):
        p = torch.from_numpy(np.ascontiguousarray(points[a:a + chunk])).to(dev)
        ok_all = torch.ones(len(p), dtype=torch.bool, device=dev)
        cnt = torch.zeros(len(p), dtype=torch.int32, device=dev)
        for k in range(N):
            cam = p @ R[k].T + t[k]
            front = cam[:, 2] > 1e-9
            uvw = cam @ K[k].T
            zs = torch.where(front, uvw[:, 2], torch.ones_like(uvw[:, 2]))
            u = torch.round(uvw[:, 0] / zs)
            v = torch.round(uvw[:, 1] / zs)
            seen = front & (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
            idx = torch.where(seen, v * W + u, torch.zeros_like(u)).to(torch.int64)
            hit = M[k][idx] & seen
            ok_all &= ~seen | hit
            cnt += seen.to(torch.int32)
        inside[a:a + chunk] = ok_all.cpu().numpy()
        views[a:a + chunk] = cnt.cpu().numpy()
    return inside, views


def hull_scores(points: np.ndarray, Ks: np.ndarray, Es: np.ndarray, masks: np.ndarray, *,
                min_views: int = 3, device=None) -> HullScores:
    """(c) of the module docstring: see :func:`visual_hull_inside` for the arguments."""
    inside, views = visual_hull_inside(points, Ks, Es, masks, min_views=min_views, device=device)
    return HullScores(int(len(views)), int((views >= min_views).sum()), int(inside.sum()), int(min_views))
