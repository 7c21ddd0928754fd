"""What :func:`aramvs.pipeline.infer.infer_scene` writes of a finished view: its host arrays cut
to the valid window, its files (camera, image, previews, then the two maps that mark it done)
and its line of the run's log."""
from __future__ import annotations

import json
from functools import partial
from pathlib import Path
from typing import Callable, Mapping

import numpy as np


def reference_image(item: dict, plan) -> np.ndarray:
    """The item's reference image inside the padding as uint8 [h, w, 3], as ``images/`` gets
    it (:func:`aramvs.viz.to_uint8_image` of the network's input)."""
    from aramvs.data.datasets import item_image
    from aramvs.viz import to_uint8_image

    ys, xs = plan.valid_window
    ref = item_image(item["images"], item.get("images_read"), 0)
    return np.ascontiguousarray(to_uint8_image(ref[:, ys, xs].numpy()))


def view_arrays(item: dict, plan, maps: dict, alloc=None) -> Mapping:
    """What :func:`write_view` writes of a view, as host arrays cut back to the valid window.

    The arrays are copies: the item's images and the maps sit in page-locked buffers on CUDA,
    which go back to torch's pinned-memory cache (for the next views' reads and copies) as
    soon as the loop lets go of them, not when a writer thread gets to the view. Held by the
    writers' queue instead, every view read needed fresh page-locked memory (128 MiB at
    1280x960 with seven views), whose allocation holds the driver's lock while the pages
    are locked. The reference image is the item's "reference_image" where the reading thread
    made it (:func:`aramvs.pipeline._infer_read.load_item`), so this thread copies only the maps;
    else it is made here (:func:`reference_image`).

    Args:
        item: the view's dataset item (its host images and intrinsics).
        plan: the item's resize plan (its ``valid_window``: the image inside the padding).
        maps: "depth" and "confidence", float32 [H, W] host tensors
            (:class:`aramvs.pipeline._infer_launch.LaunchedView`'s, once it has been waited for).
        alloc: where the copies go: ``alloc(shapes, small)`` (shapes: name -> (shape, dtype);
            small: the arrays passed as they are) returns writable arrays of those shapes,
            e.g. in shared memory for writer processes
            (:meth:`aramvs.pipeline._infer_procs.SharedBlocks.arrays`), or None for new arrays.
    """
    ys, xs = plan.valid_window
    K = item["intrinsics"][0].double().numpy().copy()
    K[0, 2] -= xs.start
    K[1, 2] -= ys.start
    image = item.get("reference_image")
    if image is None:
        image = reference_image(item, plan)
    depth, conf = maps["depth"].numpy()[ys, xs], maps["confidence"].numpy()[ys, xs]
    out = alloc({"depth": (depth.shape, depth.dtype), "confidence": (conf.shape, conf.dtype),
                 "image": (image.shape, image.dtype)}, {"K": K}) if alloc is not None else None
    if out is None:
        return {"depth": depth.copy(), "confidence": conf.copy(), "K": K, "image": image}
    for key, a in (("depth", depth), ("confidence", conf), ("image", image)):
        np.copyto(out[key], a)
    return out


def view_writes(out: Path, vid: int, arrays: Mapping, cam, config) -> tuple[tuple[Callable[[], None], ...],
                                                                            Callable[[], None]]:
    """The view's writes as ``(first, last)``: ``first`` the jobs that may run side by side
    (the camera with the image, each preview), ``last`` the depth and confidence maps, to
    run after all of them (their presence marks the view as done). The jobs are picklable
    (module functions with their arguments), so writer processes can run them; they read
    their arrays from ``arrays`` when they run."""
    from aramvs.data.cams import Camera

    camera = Camera(K=np.asarray(arrays["K"]), E=cam.E, depth_min=cam.depth_min, depth_max=cam.depth_max,
                    depth_interval=cam.depth_interval, num_planes=cam.num_planes)
    name = f"{vid:08d}"
    first = [partial(write_camera_and_image, out / "cams" / f"{name}_cam.txt", out / "images" / f"{name}.png",
                     camera, arrays)]
    if config.previews:
        first.append(partial(write_preview, out / "depth_est" / f"{name}.png", "depth", arrays))
        first.append(partial(write_preview, out / "confidence" / f"{name}.png", "confidence", arrays))
    last = partial(write_maps, out / "depth_est" / f"{name}.pfm", out / "confidence" / f"{name}.pfm", arrays)
    return tuple(first), last


def write_camera_and_image(cam_path: Path, image_path: Path, camera, arrays: Mapping) -> None:
    """The view's camera file and its image (``arrays["image"]``) as PNG."""
    from aramvs.data.cams import write_cam
    from aramvs.viz import write_png

    write_cam(cam_path, camera)
    write_png(image_path, arrays["image"])


def write_preview(path: Path, which: str, arrays: Mapping) -> None:
    """The colour-mapped preview of ``arrays[which]`` ("depth" or "confidence") as PNG."""
    from aramvs.viz import colorize_confidence, colorize_depth, write_png

    colorize = colorize_depth if which == "depth" else colorize_confidence
    write_png(path, colorize(arrays[which]), mapped=True)


def write_maps(depth_path: Path, conf_path: Path, arrays: Mapping) -> None:
    """The confidence map, then the depth map, as PFM (the two mark the view as done)."""
    from aramvs.data.pfm import write_pfm

    write_pfm(conf_path, arrays["confidence"])
    write_pfm(depth_path, arrays["depth"])


def write_view(out: Path, vid: int, arrays: Mapping, cam, config) -> None:
    """The view's camera, image, previews and maps, one after the other in this thread; the
    depth and confidence maps last (:func:`view_writes`)."""
    first, last = view_writes(out, vid, arrays, cam, config)
    for job in first:
        job()
    last()


def log_record(log, rec: dict) -> None:
    log.write(json.dumps(rec) + "\n")
    log.flush()
