"""PyTorch data sets producing the project's item dict.

Every item is a dict (see the project brief):

* ``"images"`` float32 [V+1, 3, H, W] RGB in [0, 1], reference first;
* ``"intrinsics"`` float32 [V+1, 3, 3] at the item's image resolution (after any resize,
  crop or pad); ``"extrinsics"`` float32 [V+1, 4, 4] world-to-camera;
* ``"depth_range"`` float32 [2]: (min, max) of the reference camera;
* optional ``"depth"`` float32 [H, W] (0 = invalid) and ``"mask"`` bool [H, W] (pixels to
  supervise: GT depth > 0 and, where a mask file exists, the mask);
* ``"image_valid"`` bool [H, W]: pixels that come from the image, not padding;
* ``"view_id"`` int (the reference) and ``"scene"`` str.

An item read with only some of its images (``SceneDataset.item(index, only=...)``, for
inference whose feature pool holds the other views' maps) holds ``"images"`` [n, 3, H, W],
those images in the order of its ``"images_read"`` positions; :func:`item_image` gives a view's
image of any item and :func:`item_views` its number of views (V+1).

:class:`SceneDataset` serves MVSNet-layout scenes (test time, or training on converted
data); :class:`~aramvs.data.dtu.DTUTrainDataset` and
:class:`~aramvs.data.blendedmvs.BlendedMVSDataset` read the two standard training sets in
their published layouts.
"""
from __future__ import annotations

import warnings
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from aramvs.data._items import SourceSampling, build_item, item_image, item_views
from aramvs.data.blendedmvs import BlendedMVSDataset
from aramvs.data.cams import DEFAULT_NUM_PLANES
from aramvs.data.dtu import DTUTrainDataset
from aramvs.data.images import ImagePlan, plan_image, read_depth, read_mask
from aramvs.data.scene import Scene
from aramvs.errors import ConfigError, SceneFormatError

__all__ = ["SceneDataset", "DTUTrainDataset", "BlendedMVSDataset", "SourceSampling", "item_image", "item_views"]


class SceneDataset(Dataset):
    """Every view of one or more MVSNet-layout scenes as a reference with its sources.

    Args:
        scenes: a scene folder, a :class:`Scene`, or a sequence of them.
        num_src: sources per reference, the best ones of pair.txt; None (default) uses all
            that pair.txt lists (any number: meant for test time with batch size 1).
            References without any usable source are skipped with a warning and listed
            in ``skipped`` as ``(scene name, view id)``.
        allow_fewer: with ``num_src`` set, references with fewer usable sources get what
            they have instead of raising (items then differ in V: use batch size 1).
        skip_fewer: with ``num_src`` set, references with fewer usable sources are skipped
            (listed in ``skipped``, with a warning) instead of raising: for training, where
            every item must have ``num_src`` sources (e.g. a rendered scene in which one
            view sees little of what the others see).
        max_size, multiple, fit, anchor: image fitting, see
            :func:`~aramvs.data.images.plan_image` (default: pad bottom/right to a
            multiple of 64, no resize).
        load_gt: include ``"depth"`` / ``"mask"`` when the scene has ``depths/`` or
            ``masks/`` (a view without a depth file gets an all-invalid depth map, one
            without a mask file no mask restriction).
        mask_threshold: 8-bit level above which a mask pixel is valid.
        src_sampling, src_pool, seed: with ``num_src`` set, ``"random"`` draws the
            ``num_src`` sources of an item from its best ``src_pool`` afresh each epoch
            (:meth:`set_epoch`; a training augmentation), ``"top"`` (default) takes the
            best; see :class:`~aramvs.data._items.SourceSampling`.
        last_line, default_num_planes, degenerate: passed to :meth:`Scene.load`.
        image_reader: reads one image file into float32 [H, W, 3] RGB in [0, 1]
            (default :func:`~aramvs.data.images.read_image`); e.g. a cache shared by the
            references of a scene (inference reads each image once).
        pin_images: stack each item's images straight into page-locked memory (for a CUDA
            consumer: the copy to the device can overlap, and no pinned copy is made after).
            Settable after construction (``ds.pin_images``).

    ``ds.images_resized`` (False; settable): ``image_reader`` gives the images already
    through the scene's plan (:func:`~aramvs.data.images.read_resized`; one scene, or readers
    that know each scene's plan), so a cached image is resized once, not once per item.

    Raises:
        SceneFormatError: a scene is malformed, or a reference has fewer than ``num_src``
            sources and ``allow_fewer`` is False (the message names pair.txt's line).
    """

    def __init__(self, scenes: str | Path | Scene | Sequence[str | Path | Scene], *, num_src: int | None = None,
                 allow_fewer: bool = False, skip_fewer: bool = False, max_size: int | None = None, multiple: int = 64, fit: str = "pad",
                 anchor: str = "topleft", load_gt: bool = True, mask_threshold: float = 127.0,
                 src_sampling: str = "top", src_pool: int = 10, seed: int = 0,
                 last_line: str = "auto", default_num_planes: int = DEFAULT_NUM_PLANES, degenerate: str = "drop",
                 image_reader: Callable[[Path], np.ndarray] | None = None, pin_images: bool = False):
        if isinstance(scenes, (str, Path, Scene)):
            scenes = [scenes]
        if not scenes:
            raise ConfigError("SceneDataset needs at least one scene")
        if num_src is not None and num_src < 1:
            raise ConfigError(f"num_src must be >= 1 or None, got {num_src}")
        self.scenes = [s if isinstance(s, Scene) else
                       Scene.load(s, last_line=last_line, default_num_planes=default_num_planes, degenerate=degenerate)
                       for s in scenes]
        self.plan_kw = dict(max_size=max_size, multiple=multiple, fit=fit, anchor=anchor)
        self.plans = [plan_image(s.image_size, **self.plan_kw) for s in self.scenes]
        self.load_gt = load_gt
        self.image_reader = image_reader
        self.pin_images = bool(pin_images)
        self.images_resized = False
        self.mask_threshold = mask_threshold
        self.sampling = SourceSampling(src_sampling, src_pool, seed)
        self.num_src = num_src
        self.epoch = 0
        self.items: list[tuple[int, int, list[int]]] = []
        self.skipped: list[tuple[str, int]] = []
        if allow_fewer and skip_fewer:
            raise ConfigError("SceneDataset: allow_fewer and skip_fewer exclude each other")
        for k, scene in enumerate(self.scenes):
            for ref in scene.references:
                srcs = scene.sources(ref, num_src, allow_fewer=allow_fewer or skip_fewer)
                if srcs and num_src is not None and self.sampling.mode == "random":
                    srcs = scene.sources(ref)[:max(src_pool, num_src)]  # the pool to draw from
                if srcs and not (skip_fewer and num_src is not None and len(srcs) < num_src):
                    self.items.append((k, ref, srcs))
                else:
                    self.skipped.append((scene.name, ref))
        if self.skipped:
            why = f"fewer than {num_src} usable source views" if skip_fewer else "no source view"
            warnings.warn(f"{len(self.skipped)} reference view(s) have {why} and are skipped: "
                          f"{self.skipped[:10]}", stacklevel=2)
        if not self.items:
            raise SceneFormatError(self.scenes[0].root / "pair.txt", "no reference view has a source view")

    def __len__(self) -> int:
        return len(self.items)

    def set_epoch(self, epoch: int) -> None:
        """Change the random source draw (``src_sampling="random"``) for a new epoch."""
        self.epoch = int(epoch)

    def plan(self, index: int) -> ImagePlan:
        """The resize/crop/pad plan of item ``index`` (e.g. to crop a padded depth map back)."""
        return self.plans[self.items[index][0]]

    def _views(self, index: int):
        k, ref, srcs = self.items[index]
        if self.num_src is not None:
            srcs = self.sampling.pick(srcs, self.num_src, index, self.epoch)
        scene = self.scenes[k]
        return k, ref, scene, [scene.views[v] for v in [ref] + srcs]

    def view_ids(self, index: int) -> list[int]:
        """The view ids item ``index`` uses, reference first (the order of its images)."""
        k, ref, srcs = self.items[index]
        if self.num_src is not None:
            srcs = self.sampling.pick(srcs, self.num_src, index, self.epoch)
        return [ref] + list(srcs)

    def image_paths(self, index: int) -> list[Path]:
        """The image files item ``index`` reads, reference first (e.g. to start decoding
        them early)."""
        return [v.image for v in self._views(index)[3]]

    def __getitem__(self, index: int) -> dict:
        return self.item(index)

    def item(self, index: int, only: Sequence[int] | None = None) -> dict:
        """Item ``index`` (``ds[index]``); with ``only``, of its images only those at these
        positions are read and stacked (:func:`~aramvs.data._items.build_item`)."""
        k, ref, scene, views = self._views(index)
        depth = mask = None
        if self.load_gt:
            rv = views[0]
            if scene.has_depth:
                depth = read_depth(rv.depth) if rv.depth is not None else _zeros(scene.image_size)
                _check_shape(depth, scene.image_size, rv.depth)
            if scene.has_mask:
                mask = read_mask(rv.mask, self.mask_threshold) if rv.mask is not None else np.ones(scene.image_size, bool)
                _check_shape(mask, scene.image_size, rv.mask)
        cam = views[0].camera
        return build_item([v.image for v in views], [v.camera.K for v in views], [v.camera.E for v in views],
                          (cam.depth_min, cam.depth_max), view_id=ref, scene=scene.name, plan_kw=self.plan_kw,
                          depth=depth, mask=mask, plan=self.plans[k], read=self.image_reader,
                          pin_images=self.pin_images, resized=self.images_resized, only=only)


def _zeros(hw):
    return np.zeros(hw, np.float32)


def _check_shape(a, hw, path) -> None:
    if a.shape != tuple(hw):
        raise SceneFormatError(path, f"is {a.shape[1]}x{a.shape[0]}, the scene's images are {hw[1]}x{hw[0]}")
