"""A small pass of the network on a background thread from the start of `aramvs infer` (CUDA).

A process's first pass at the DTU setting costs about a second beyond a warm one, and most of
it does not depend on the shapes: cuDNN's and the other libraries' first use, each of their
kernels loaded on its first launch (bench/RESULTS.md, thirty-second session: after a pass at
320x256 the first full-size view took 0.20-0.28 s instead of 1.1-1.3 s). Run in the loop's
thread before the first view, such a pass cost what it saved (the same session), and two
warm-ups at the view's own size before it were slower too (twenty-seventh and twenty-eighth
sessions): the one on a thread then needed Warp, whose import it waited for.

:class:`BackgroundWarmup` therefore starts at the top of
:func:`aramvs.pipeline.infer.infer_scene`, before the scene is opened: it moves the model to
the device (which starts the CUDA context) and runs it once with the torch kernel backend on
stand-in inputs (zero images, a synthetic rig: :func:`stand_in_inputs`) at a fraction of the
run's size, while Warp is imported and its kernels loaded on their own thread, the scene is
opened and the first images are read. The loop joins it before it uses the model; the
convolutions, the 3D U-Nets and the rest of torch's kernels are then loaded. What stays for the
first real view is what depends on the exact shapes (cuDNN's plan for each one) and Warp's
first launches.

Whatever the pass raises is kept, not raised: the first real view meets the same error and
reports it as it would without the warm-up.
"""
from __future__ import annotations

import threading
import time
from contextlib import nullcontext

import numpy as np
import torch


def warmup_size(max_size: int | None, scale: int, multiple: int) -> tuple[int, int]:
    """(H, W) of the warm-up pass: a 4:3 image whose longer side is ``max_size`` (1280 when
    None), divided by ``scale`` and rounded to ``multiple``, each side at least ``multiple``."""
    long_side = max_size or 1280
    m = max(1, multiple)
    return tuple(max(m, round(n / scale / m) * m) for n in (0.75 * long_side, long_side))


def stand_in_inputs(views: int, hw: tuple[int, int], device: torch.device) -> tuple[torch.Tensor, ...]:
    """The network's four inputs, batched, for a synthetic rig: ``views`` zero images of
    [3, H, W] (reference first), pinhole intrinsics with the focal length of the width,
    world-to-camera extrinsics along a baseline of 0.1 per view, depth range [1, 3].

    Returns:
        images [1, V, 3, H, W], intrinsics [1, V, 3, 3], extrinsics [1, V, 4, 4],
        depth_range [1, 2], float32 on ``device``.
    """
    H, W = hw
    K = np.array([[W, 0, W / 2], [0, W, H / 2], [0, 0, 1]], dtype=np.float32)
    E = np.repeat(np.eye(4, dtype=np.float32)[None], views, axis=0)
    E[:, 0, 3] = -0.1 * np.arange(views, dtype=np.float32)
    out = (torch.zeros(1, views, 3, H, W), torch.from_numpy(np.repeat(K[None], views, axis=0))[None],
           torch.from_numpy(E)[None], torch.tensor([[1.0, 3.0]]))
    return tuple(t.to(device) for t in out)


class BackgroundWarmup:
    """Move ``model`` to ``device`` and run it once, on a thread of its own (see module docstring).

    Args:
        model: an :class:`aramvs.model.ARAIMVSNet` (anywhere; it is moved to ``device`` and
            put in eval mode, as the run would).
        device: the run's device (CUDA, where it pays; the CPU runs it too).
        amp: "bf16" (autocast) or "off", as the views run.
        views: views per pass (1 + sources).
        hw: the pass's (H, W) (:func:`warmup_size`).

    Until :meth:`join` has returned, nothing else may use the model: its parameters are
    being moved and its kernel backend is "torch" for the pass. :attr:`seconds` is the pass's
    time on its thread (the move included), :attr:`error` why it failed, if it did.
    """

    def __init__(self, model, device: torch.device, amp: str, views: int, hw: tuple[int, int]):
        self.model, self.device, self.amp, self.views, self.hw = model, torch.device(device), amp, views, hw
        self.seconds: float | None = None
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="aramvs-warmup", daemon=True)

    def start(self) -> BackgroundWarmup:
        self._thread.start()
        return self

    def _run(self) -> None:
        t0 = time.perf_counter()
        model = self.model
        backend = model.backend
        cuda = self.device.type == "cuda"
        try:
            # the thread's current device is the run's (torchrun ranks)
            with torch.cuda.device(self.device) if cuda else nullcontext():
                model.to(self.device).eval()
                inputs = stand_in_inputs(self.views, self.hw, self.device)
                cast = (torch.autocast("cuda", dtype=torch.bfloat16, cache_enabled=False)
                        if self.amp == "bf16" and cuda else nullcontext())
                model.backend = "torch"  # Warp is still being imported on its own thread
                try:
                    with torch.no_grad(), cast:
                        model(*inputs, check_values=False)
                finally:
                    model.backend = backend
                if cuda:
                    torch.cuda.current_stream(self.device).synchronize()  # the device idle again when joined
        except Exception as e:  # noqa: BLE001 - the first real view reports it
            self.error = f"{type(e).__name__}: {e}"
            return
        self.seconds = time.perf_counter() - t0

    def join(self) -> float:
        """Wait for the pass; return the seconds waited."""
        t0 = time.perf_counter()
        self._thread.join()
        return time.perf_counter() - t0
