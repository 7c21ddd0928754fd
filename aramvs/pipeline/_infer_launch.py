"""One view's network pass in :func:`aramvs.pipeline.infer.infer_scene`, queued without waiting.

On CUDA, :func:`launch_view` queues the view's copies to the device, the network and the
copies of its two maps back into page-locked host memory, and returns at once: nothing in
it waits for the device. The loop then reads, checks and launches the next view while the
device still works on this one, and only afterwards waits for this view's maps
(:meth:`LaunchedView.wait`). The device so never idles while the host copies maps, checks
memory, queues writes or takes the next item (the loop before waited for the device twice a
view: before the network, to time it, and for each map it copied back). A view's network
time is then the device's time between two events around the network, not the host's.

The camera values are checked on the item's host copies before anything is queued (the
network's own check reads a flag back from the device, which would make the host wait for
the view before), by the reading thread where the item carries the result
(:func:`camera_error`): each of the check's small torch calls lets go of the interpreter lock
and waits to get it back, which the loop's thread, beside the reading and writing threads,
should not. On the CPU everything runs in the call; the maps are the same numbers either way.
"""
from __future__ import annotations

import time
from contextlib import nullcontext
from dataclasses import dataclass

import torch

from aramvs.data.datasets import item_views
from aramvs.errors import ResourceError, SceneFormatError
from aramvs.ops.cost_volume import cached_texture_bytes
from aramvs.pipeline._infer_graph import INPUTS


@dataclass
class LaunchedView:
    """A view whose network pass and map copies are queued (CUDA) or done (CPU).

    Attributes:
        maps: "depth" and "confidence", float32 [H, W] host tensors (page-locked on CUDA:
            their values are there once :meth:`wait` has returned).
        outputs: the network's output dict on the device, kept only when asked for
            (``keep_outputs``), else None.
        peak_mb: the device's peak memory during the pass in MiB (CUDA), else None.
        host_seconds: the host's time in :func:`launch_view` (queueing the pass, on CUDA).
    """

    maps: dict[str, torch.Tensor]
    outputs: dict | None
    peak_mb: float | None
    host_seconds: float
    _seconds: float | None = None
    _events: tuple | None = None  # (start, end, copied) CUDA events
    _marks: tuple | None = None  # (start, copied), kept once waited for (:meth:`idle_since`)

    def wait(self) -> float:
        """Block until the maps are on the host; return the network's seconds (CUDA: the
        device's time between the events before and after the pass)."""
        if self._events is not None:
            start, end, copied = self._events
            copied.synchronize()
            self._seconds = start.elapsed_time(end) / 1000.0
            self._events = None
            self._marks = (start, copied)
        return self._seconds

    def idle_since(self, before: "LaunchedView | None") -> float:
        """Seconds the device's stream waited between ``before``'s last map copy and this
        view's start (both waited for; CUDA, the views queued one after the other on one
        stream): the time the host was late in queueing this view. 0.0 without ``before`` or
        on the CPU."""
        if before is None or self._marks is None or before._marks is None:
            return 0.0
        return max(before._marks[1].elapsed_time(self._marks[0]) / 1000.0, 0.0)


def camera_error(model, item: dict) -> str | None:
    """Why the item's camera or depth range values are unusable for ``model``, or None
    (also for a model without the check, the plane sweep). Thread-safe: the check is a
    static method of the network reading the item's host tensors."""
    check = getattr(model, "check_camera_values", None)
    if check is None:
        return None
    try:
        check(item["intrinsics"][None], item["extrinsics"][None], item["depth_range"][None])
    except ValueError as e:
        return str(e)
    return None


def launch_view(model, item: dict, device: torch.device, amp: str, vid: int, *, confidence: str = "final",
                features=None, step: int = 0, keep_outputs: bool = False, graphed=None) -> LaunchedView:
    """Queue one item's network pass and the copies of its maps to the host.

    Args:
        model: the network (or the plane sweep), in eval mode on ``device``.
        item: a dataset item (unbatched: images [V, 3, H, W], page-locked on CUDA). Where
            it holds "camera_error" (:func:`camera_error`, taken by the reading thread),
            the camera values are not checked again; where it holds "batched" (the four
            network inputs with a batch dimension of 1, :func:`aramvs.pipeline._infer_read.load_item`),
            those are the pass's inputs.
        amp: "bf16" (autocast on CUDA) or "off".
        vid: the reference view (for the out-of-memory message).
        confidence: "final" (the last stage's) or "stage1" (the coarse stage's).
        features: a :class:`aramvs.pipeline._infer_features.FeatureCache` with ``step`` the
            item's place in its schedule, or None (the whole network on the item's views).
        step: the item's place in the schedule of the feature cache, or of the graph
            runner's feature pool.
        keep_outputs: keep the network's output dict on the device (for ``on_view``).
        graphed: a :class:`aramvs.pipeline._infer_graph.GraphedNetwork` of ``model`` to run the
            pass (from its CUDA graphs), or None (the model itself). Its outputs are
            overwritten by its next call: not with ``keep_outputs`` or ``features``.

    Raises:
        ResourceError: the device ran out of memory for the view (names the settings to lower).
        SceneFormatError: the view's camera or depth range values are unusable (names the view).
    """
    if graphed is not None and (keep_outputs or features is not None):
        raise ValueError("internal: a graphed pass neither keeps its outputs nor takes cached features")
    t0 = time.perf_counter()
    cuda = device.type == "cuda"
    extra = {}
    if hasattr(model, "check_camera_values"):
        # on the host copies: the pass on the device then reads nothing back
        err = item["camera_error"] if "camera_error" in item else camera_error(model, item)
        if err is not None:
            raise SceneFormatError(None, f"reference view {vid}: {err}")
        extra["check_values"] = False
    # batched by the reading thread where it read the item (four calls fewer on this thread)
    batch = item["batched"] if "batched" in item else {k: item[k].unsqueeze(0) for k in INPUTS}
    if graphed is None:  # the graph runner copies the host tensors itself (straight into its graph's inputs)
        batch = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
    events = None
    if cuda:
        if graphed is None:
            torch.cuda.reset_peak_memory_stats(device)
        events = tuple(torch.cuda.Event(enable_timing=True) for _ in range(3))
        events[0].record()
    try:
        if graphed is not None:
            res = graphed(*(batch[k] for k in INPUTS), step=step, packed=item.get("packed"),
                          images_read=item.get("images_read"))
        else:
            with torch.no_grad(), (torch.autocast("cuda", dtype=torch.bfloat16)
                                   if amp == "bf16" and cuda else nullcontext()):
                if features is not None:
                    extra["features"] = features.features(step, batch["images"][0])
                res = model(batch["images"], batch["intrinsics"], batch["extrinsics"], batch["depth_range"], **extra)
    except torch.cuda.OutOfMemoryError:
        n, (H, W) = item_views(item), item["images"].shape[-2:]
        raise ResourceError(f"view {vid}: out of GPU memory at {W}x{H} with {n} views and planes "
                            f"{model.config.num_planes}; lower --max-size, --num-src or --planes") from None
    conf = res["confidence"] if confidence == "final" else res["confidence_per_stage"][:, 0]
    on_device = {"depth": res["depth"][0], "confidence": conf[0]}
    if not cuda:
        maps = {k: v.float() for k, v in on_device.items()}
        secs = time.perf_counter() - t0
        return LaunchedView(maps, res if keep_outputs else None, None, secs, _seconds=secs)
    events[1].record()
    maps = {}
    for k, v in on_device.items():
        maps[k] = torch.empty(v.shape, dtype=torch.float32, pin_memory=True)
        maps[k].copy_(v if v.dtype == torch.float32 else v.float(), non_blocking=True)
    events[2].record()
    # the allocator's peak is known on the host as soon as the pass is queued (the graph
    # runner's: a replay allocates nothing, its capture's peak is the pass's)
    peak = graphed.last_peak_bytes if graphed is not None else torch.cuda.max_memory_allocated(device)
    peak = (peak + cached_texture_bytes()) / 2**20
    return LaunchedView(maps, res if keep_outputs else None, peak, time.perf_counter() - t0, _events=events)
