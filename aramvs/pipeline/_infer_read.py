"""How :func:`aramvs.pipeline.infer.infer_scene` opens a scene and reads its items.

:func:`open_scene` makes the scene's dataset (its image cache shared by the references),
:func:`reader` reads the items ahead on background threads (:class:`~aramvs.pipeline._infer_io.Prefetcher`)
and :func:`load_item` is what each reading thread does with one item: its images decoded
side by side, stacked straight into page-locked memory on CUDA, and the view's host work
the loop's thread would otherwise do (the camera check, the uint8 reference image).
"""
from __future__ import annotations

from pathlib import Path

import torch

from aramvs.errors import ConfigError
from aramvs.data.datasets import item_views
from aramvs.pipeline._infer_graph import INPUTS, pack_inputs, unpack_inputs
from aramvs.pipeline._infer_io import ImageCache, Prefetcher
from aramvs.pipeline._infer_launch import camera_error
from aramvs.pipeline._infer_outputs import reference_image


def open_scene(scene_dir: Path, out: Path, config, multiple: int = 64):
    """The scene as a dataset of (reference, best sources) items at the inference size,
    padded to ``multiple`` (the network needs 64; the plane sweep takes any size: 1), for
    the settings ``config`` (an :class:`aramvs.pipeline.infer.InferConfig`). Its images are
    read through a cache of the resized images (:class:`~aramvs.pipeline._infer_io.ImageCache`
    of :func:`~aramvs.data.images.read_resized`)."""
    from aramvs.data.datasets import SceneDataset

    if out.resolve() == scene_dir.resolve():
        raise ConfigError(f"infer: the output folder {out} must not be the scene folder (nothing of the input is overwritten)")
    from functools import partial

    from aramvs.data.images import read_resized

    ds = SceneDataset(scene_dir, num_src=config.num_src, allow_fewer=True, max_size=config.max_size, load_gt=False,
                      multiple=multiple)
    # each image decoded and resized once, on the decoder threads (in parallel for the first
    # item), and kept resized: an item's images are then only copied into its stack
    plan = ds.plans[0]
    h, w = plan.resized_hw
    # at least two references' views; up to image_cache_mib of resized float32 images
    capacity = max(2 * (config.num_src + 1), (config.image_cache_mib << 20) // (12 * h * w))
    ds.image_reader = ImageCache(partial(read_resized, plan), capacity=capacity)
    ds.images_resized = True
    return ds


def reader(ds, indices, pin: bool, threads: int, model=None, needed=None) -> Prefetcher:
    """The items ``indices`` of ``ds`` read ahead on ``threads`` threads (0: in the calling
    thread), prepared for ``model`` (:func:`load_item`; ``needed``: its argument, called with
    the item's place in ``indices``). As many readers as writers: on a GPU one thread
    decoding each reference's new images was slower than the network (bench/RESULTS.md, the
    H200 re-time)."""
    steps = {i: k for k, i in enumerate(indices)}
    return Prefetcher(lambda i: load_item(ds, i, pin, model, (lambda: needed(steps[i])) if needed else None),
                      indices, depth=max(2, threads) if threads else 0, workers=threads)


def load_item(ds, index: int, pin: bool, model=None, needed=None) -> dict:
    """Dataset item ``index`` (its images decoded side by side where the dataset's image
    cache has decoder threads); its tensors in page-locked memory when ``pin`` (CUDA), so
    the copy to the device can overlap.

    With ``model``, the reading thread also does the view's host work that the loop's thread
    would otherwise do between launches: "camera_error", the check of its camera values
    (:func:`~aramvs.pipeline._infer_launch.camera_error`), "reference_image", the
    reference image inside the padding as the uint8 [h, w, 3] that ``images/`` gets
    (:func:`~aramvs.pipeline._infer_outputs.reference_image`), and "batched", the network's
    four inputs as views with a batch dimension of 1 (each torch call the loop's thread makes
    waits for the interpreter lock on its way back: bench/RESULTS.md, thirty-second session),
    and on CUDA "packed", the small inputs in one page-locked buffer
    (:func:`~aramvs.pipeline._infer_graph.pack_inputs`) for the graph runner, of which the
    batched small inputs are views: what goes to the device is page-locked in two blocks
    (the images and it), and the reading thread makes a dozen torch calls fewer (each lets
    go of the interpreter lock and waits to get it back: bench/RESULTS.md, thirty-eighth session).

    ``needed()``, where given, names the positions of the images the item's pass will read
    (:meth:`aramvs.pipeline._infer_pool.FeaturePool.images_needed`; None: all): only those are
    decoded and stacked (``SceneDataset.item(index, only=...)``), and the item's
    "images_read" lists them.
    """
    only = needed() if needed is not None else None
    if isinstance(ds.image_reader, ImageCache):
        paths = ds.image_paths(index)
        ds.image_reader.prefetch(paths if only is None else [paths[k] for k in only])
    item = ds.item(index, only=only) if only is not None else ds[index]
    if model is not None:
        item["camera_error"] = camera_error(model, item)
        item["reference_image"] = reference_image(item, ds.plan(index))
    # the CUDA graph's small inputs in one buffer (one copy a replay)
    packed = None
    if pin and model is not None:
        packed = pack_inputs(item["intrinsics"], item["extrinsics"], item["depth_range"])
    if packed is not None:
        packed = packed.pin_memory()
        images = item["images"]  # pinned already where the dataset stacks them so (ds.pin_images)
        K, E, r, _ = unpack_inputs(packed, item_views(item))
        item["packed"] = packed
        item["batched"] = {"images": (images if images.is_pinned() else images.pin_memory()).unsqueeze(0),
                           "intrinsics": K, "extrinsics": E, "depth_range": r}
        return item
    if pin:
        item = {k: (v.pin_memory() if isinstance(v, torch.Tensor) and not v.is_pinned() else v)
                for k, v in item.items()}
    if model is not None:
        item["batched"] = {k: item[k].unsqueeze(0) for k in INPUTS}
    return item
