"""Pieces shared by the data sets: building the item dict, choosing sources, list files,
and bringing ground truth stored at another resolution onto the image grid."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from aramvs.data._text import read_text, token_lines
from aramvs.data.images import ImagePlan, plan_image, read_image
from aramvs.errors import ConfigError, SceneFormatError
from aramvs.fsutil import safe_child


@dataclass(frozen=True)
class SourceSampling:
    """How a training set picks ``num_src`` sources from a reference's ranked list.

    Attributes:
        mode: ``"top"`` takes the best ``num_src`` (MVSNet, CasMVSNet); ``"random"`` draws
            ``num_src`` of the best ``pool`` without replacement, kept in rank order.
        pool: candidates for ``"random"`` (at least ``num_src`` are always considered).
        seed: with the item index and the epoch (``set_epoch``) it fixes the draw, so a run
            is reproducible whatever the number of DataLoader workers.
    """

    mode: str = "top"
    pool: int = 10
    seed: int = 0

    def __post_init__(self):
        if self.mode not in ("top", "random"):
            raise ConfigError(f"src_sampling must be 'top' or 'random', got {self.mode!r}")
        if self.pool < 1:
            raise ConfigError(f"src_pool must be >= 1, got {self.pool}")

    def pick(self, srcs: Sequence[int], num: int, index: int, epoch: int) -> list[int]:
        if self.mode == "top" or len(srcs) <= num:
            return list(srcs[:num])
        cand = list(srcs[:max(self.pool, num)])
        rng = np.random.default_rng([self.seed, epoch, index])
        chosen = np.sort(rng.choice(len(cand), size=num, replace=False))
        return [cand[i] for i in chosen]


def read_name_list(path: Path, root: Path) -> list[str]:
    """Names (one per line, e.g. ``scan1`` or a BlendedMVS id) from a list file; every name
    must be a safe child of ``root``."""
    names = []
    for n, toks in token_lines(read_text(path, "list file"), comment="#"):
        if len(toks) != 1:
            raise SceneFormatError(path, f"expected one name per line, got {' '.join(toks)[:40]!r}", line=n)
        safe_child(root, toks[0], source=path)
        names.append(toks[0])
    if not names:
        raise SceneFormatError(path, "list file names no scenes")
    return names


def fit_gt(a: np.ndarray, hw: tuple[int, int], path: Path, *, upsample: str = "nearest") -> np.ndarray:
    """Bring a GT depth map or mask onto an image grid of size ``hw``.

    Supported sizes: the image's; 1/2, 1/4 or 1/8 of it (MVSNet's ``Depths``: pixel i of
    the small map is image pixel ``f * i``, the stride convention of its cameras), filled
    by ``upsample="nearest"`` (each pixel takes the nearest stored sample) or ``"sparse"``
    (only pixels ``[::f, ::f]`` carry GT, the rest is 0 / False); and at least twice the
    image (DTU ``Depths_raw`` 1600x1200 for 640x512 images): halved by taking every second
    pixel, then centre-cropped, MVSNet's training-image recipe.
    """
    h, w = a.shape
    H, W = hw
    if (h, w) == (H, W):
        return a
    for f in (2, 4, 8):
        if (h * f, w * f) == (H, W):
            if upsample == "sparse":
                out = np.zeros((H, W), a.dtype)
                out[::f, ::f] = a
                return out
            iy = np.minimum((np.arange(H) + f // 2) // f, h - 1)
            ix = np.minimum((np.arange(W) + f // 2) // f, w - 1)
            return a[iy[:, None], ix[None, :]]
    if h >= 2 * H and w >= 2 * W:
        half = a[::2, ::2]
        y0, x0 = (half.shape[0] - H) // 2, (half.shape[1] - W) // 2
        return np.ascontiguousarray(half[y0:y0 + H, x0:x0 + W])
    raise SceneFormatError(path, f"ground truth is {w}x{h}; the image is {W}x{H} (supported: the same size, "
                           "1/2, 1/4 or 1/8 of it, or at least twice it for the halve-and-centre-crop recipe)")


_TORCH_DTYPES = {np.float32: torch.float32, np.float64: torch.float64, np.uint8: torch.uint8,
                 np.float16: torch.float16}


def _pinned_empty(shape: tuple, dtype: torch.dtype) -> torch.Tensor:
    """An uninitialised page-locked host tensor (torch's pinned-memory cache reuses freed ones)."""
    return torch.empty(shape, dtype=dtype, pin_memory=True)


def build_item(image_paths: Sequence[Path], Ks: Sequence[np.ndarray], Es: Sequence[np.ndarray],
               depth_range: tuple[float, float], *, view_id: int, scene: str, plan_kw: dict,
               depth: np.ndarray | None = None, mask: np.ndarray | None = None,
               plan: ImagePlan | None = None, read: Callable[[Path], np.ndarray] | None = None,
               pin_images: bool = False, resized: bool = False, only: Sequence[int] | None = None) -> dict:
    """The data-set item (see the project brief): reference first, then the sources.

    ``depth`` and ``mask`` are at the image's resolution before the plan; the item's
    ``mask`` is ``mask & (depth > 0)`` (either part when the other is missing), its
    ``image_valid`` (bool [H, W]) the pixels that come from the image rather than padding.
    ``read`` reads one image (default :func:`~aramvs.data.images.read_image`). With
    ``pin_images`` the images are stacked straight into page-locked memory (CUDA: the copy
    to the device then overlaps, and no second copy of them is made to pin them).
    ``resized``: ``read`` gives the images already through ``plan``'s resize
    (:func:`~aramvs.data.images.read_resized`, and its check of their size); ``plan`` is then
    required.
    ``only``: read and stack only the images at these positions (a consumer that reads no
    others, e.g. inference whose feature pool holds the other views' maps): the item's
    "images" is then [len(only), C, h, w], those images in the order of their positions, and
    its "images_read" lists the positions (sorted; :func:`item_image` finds one); the item's
    views are still all of them (``intrinsics`` [N, 3, 3]: :func:`item_views`). ``plan`` is
    then required. Page-locked, the stack so takes one or two images' memory instead of
    all of them (torch's pinned-memory cache rounds a block up to a power of two: 128 MiB
    for seven 1280x960 images, 16 MiB for one).
    """
    n_views = len(image_paths)
    if only is not None:
        only = tuple(sorted(set(int(k) for k in only)))
        if plan is None or not only or not all(0 <= k < n_views for k in only):
            raise ValueError(f"build_item: only={only} needs a plan and positions in 0..{n_views - 1}")
        image_paths = [image_paths[k] for k in only]
    imgs = [(read or read_image)(p) for p in image_paths]
    if resized:
        if plan is None:
            raise ValueError("build_item: resized images need their plan")
        hw = plan.in_hw
        for p, im in zip(image_paths, imgs):
            if im.shape[:2] != tuple(plan.resized_hw):
                raise SceneFormatError(p, f"resized image is {im.shape[1]}x{im.shape[0]}, the plan resizes to "
                                          f"{plan.resized_hw[1]}x{plan.resized_hw[0]}")
    else:
        hw = imgs[0].shape[:2]
        for p, im in zip(image_paths, imgs):
            if im.shape[:2] != hw:
                raise SceneFormatError(p, f"image is {im.shape[1]}x{im.shape[0]}, the reference "
                                       f"{image_paths[0].name} is {hw[1]}x{hw[0]}")
    plan = plan or plan_image(hw, **plan_kw)
    dtype = _TORCH_DTYPES.get(imgs[0].dtype.type)
    if pin_images and dtype is not None:  # another dtype: stacked as below (its consumer pins it)
        C = imgs[0].shape[2] if imgs[0].ndim == 3 else 1
        images = _pinned_empty((len(imgs), C) + tuple(plan.out_hw), dtype)
        plan.stack_chw(imgs, out=images.numpy(), resized=resized)
    else:
        images = torch.from_numpy(plan.stack_chw(imgs, resized=resized))
    item = {
        "images": images,
        "intrinsics": torch.from_numpy(np.stack([plan.intrinsics(K) for K in Ks]).astype(np.float32)),
        "extrinsics": torch.from_numpy(np.stack(Es).astype(np.float32)),
        "depth_range": torch.tensor(depth_range, dtype=torch.float32),
    }
    image_valid = np.zeros(plan.out_hw, bool)
    image_valid[plan.valid_window] = True
    item["image_valid"] = torch.from_numpy(image_valid)  # image, not padding
    valid = None
    if depth is not None:
        if depth.shape != hw:
            raise ValueError(f"build_item: depth is {depth.shape}, images {hw}")
        d = plan.nearest(depth.astype(np.float32))
        item["depth"] = torch.from_numpy(d)
        valid = d > 0
    if mask is not None:
        if mask.shape != hw:
            raise ValueError(f"build_item: mask is {mask.shape}, images {hw}")
        m = plan.nearest(mask.astype(bool))
        valid = m if valid is None else valid & m
    if valid is not None:
        item["mask"] = torch.from_numpy(np.ascontiguousarray(valid))
    item["view_id"] = int(view_id)
    item["scene"] = str(scene)
    if only is not None:
        item["images_read"] = only
    return item


def item_views(item: dict) -> int:
    """The number of views N of an item (also of one with only some images read:
    :func:`build_item`'s ``only``)."""
    return int(item["intrinsics"].shape[0])


def item_image(images: torch.Tensor, images_read: Sequence[int] | None, pos: int) -> torch.Tensor:
    """The image of view ``pos`` of an item's ``images`` ([n, C, H, W], or batched [B, n, C, H,
    W]: then [B, C, H, W]), given its "images_read" (None: every view's image, n = N).

    Raises:
        ValueError: the view's image was not read.
    """
    k = pos
    if images_read is not None:
        if pos not in images_read:
            raise ValueError(f"internal: the image of view {pos} was not read (only {list(images_read)})")
        k = list(images_read).index(pos)
    return images[k] if images.dim() == 4 else images[:, k]
