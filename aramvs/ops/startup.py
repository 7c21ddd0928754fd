"""Loading inference's Warp kernels and the device's libraries ahead of the first view, on
background threads.

The first Warp op of a process imports and initialises Warp and loads its kernel modules
(on the 2-core CPU about 0.5 s of the first view's network time; bench/RESULTS.md). Started
where a command begins, :func:`load_kernels_async` does that while the scene is opened and
the first views are read, so the first view waits for what is left of it only. The main
thread's first launch takes the same locks (:mod:`aramvs.kernels._launch`) and so waits for
a load in progress instead of starting a second one.

:func:`prime_libraries_async` does the same for what torch loads at the first use of an
operation on CUDA: the device's context, cuDNN's libraries for the 2D and 3D convolutions
and deconvolutions, cuBLAS's for the linear layers, the batched 4 x 4 inverse, and the
modules of torch's own kernels that the network's first pass launches (reductions,
element-wise ops, sampling; each first launch loads its module, 10-40 ms apiece on the GPU
machines). One tiny call each, on a stream of its own. Those calls release the interpreter
lock while they load (as torch's start of the context does: bench/lock_profile.py), so they
overlap Warp's import instead of waiting for it. On an H100 the first view's network time fell
from 0.98 to 0.46-0.51 s (bench/RESULTS.md, thirty-fifth session). The warm-up passes tried
before (the whole network on stand-in inputs) made hundreds of calls, each waiting for the
lock, and cost what they saved (twenty-seventh to thirty-second sessions).

A shorter thread switch interval while the load runs (0.2 ms, so that the threads opening the
scene got the interpreter lock sooner from Warp's import) moved the wait from opening the scene
to the first view and was no faster end to end; it was removed again (bench/RESULTS.md,
thirty-third session).
"""
from __future__ import annotations

import threading
import time

import torch

from aramvs.errors import ConfigError
from aramvs.runtime import BACKENDS


def load_kernels_async(backend: str, device: torch.device | str) -> threading.Thread | None:
    """Start loading the Warp modules that inference on ``device`` may launch.

    Args:
        backend: the model's kernel backend ("auto" | "warp" | "torch").
        device: where the model runs.

    Returns:
        The started daemon thread (join it to wait), or None for ``backend="torch"`` or a
        CUDA device where torch sees none.
        Nothing is raised from the thread: where Warp cannot run, the first real op
        reports it (or "auto" falls back to torch) as it would without this.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "torch":
        return None
    from aramvs.kernels import _launch  # Warp itself is imported by the thread

    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        return None  # the first op reports it
    # named here: "cuda" is this thread's current device (torchrun ranks set theirs), not
    # the new thread's default (device 0)
    name = _launch.wp_device_name(dev)
    t = threading.Thread(target=_load, args=(name,), name="aramvs-warp-load", daemon=True)
    t.start()
    return t


def _load(name: str) -> None:
    try:
        from aramvs.kernels import _launch

        dev = torch.device(name)

        if not _launch.available(dev):
            return
        from aramvs.kernels import hypotheses
        from aramvs.ops._cost_volume_warp import layout

        # only the layout's own kernel modules: each import declares its overloads, Python
        # that holds the interpreter lock (the other layout's module is not used here)
        kernels = [hypotheses.adia_fwd]
        if layout(dev) == "planar":
            from aramvs.kernels import cost_volume_planar

            kernels.append(cost_volume_planar.cost_volume_fwd_planar)
            if dev.type == "cuda":  # the texture sampler, the default for autocast's 16-bit features
                from aramvs.kernels import cost_volume_tex

                kernels.append(cost_volume_tex.cost_volume_fwd_tex)
        else:
            from aramvs.kernels import cost_volume

            kernels.append(cost_volume.cost_volume_fwd)
        for kernel in kernels:
            _launch.preload(kernel, name)
    except Exception:  # noqa: BLE001 - a head start only; the first real op reports errors
        return


def prime_libraries(device: torch.device | str, amp: str = "bf16", timings: dict | None = None) -> None:
    """Load what the network's first pass would load on a CUDA ``device``: the context, then
    one tiny call each of a 2D and a 3D convolution and deconvolution (channels-last, in the
    network's dtype), a linear layer, a batched 4 x 4 inverse and torch's kernel families
    (:func:`_torch_kernels`), on a stream of its own, waited for.

    Args:
        device: the CUDA device (a CPU device does nothing).
        amp: "bf16" (the calls in bfloat16, as autocast runs the convolutions) or "off" (float32).
        timings: if given, filled with each step's seconds ("conv2d", ..., "torch kernels").

    Errors are raised (:func:`prime_libraries_async` swallows them).
    """
    dev = torch.device(device)
    if dev.type != "cuda":
        return
    dt = torch.bfloat16 if amp == "bf16" else torch.float32
    F = torch.nn.functional
    cl2, cl3 = torch.channels_last, torch.channels_last_3d
    t = time.perf_counter()

    def done(name: str) -> None:
        nonlocal t
        if timings is not None:
            now = time.perf_counter()
            timings[name] = now - t
            t = now

    stream = torch.cuda.Stream(dev)
    with torch.no_grad(), torch.cuda.stream(stream):
        x2 = torch.zeros(1, 8, 16, 16, device=dev, dtype=dt).contiguous(memory_format=cl2)
        w2 = torch.zeros(8, 8, 3, 3, device=dev, dtype=dt).contiguous(memory_format=cl2)
        done("context and inputs")
        F.conv2d(x2, w2, padding=1)
        done("conv2d")
        F.conv_transpose2d(x2, w2, stride=2, padding=1, output_padding=1)
        done("conv_transpose2d")
        x3 = torch.zeros(1, 8, 4, 16, 16, device=dev, dtype=dt).contiguous(memory_format=cl3)
        w3 = torch.zeros(8, 8, 3, 3, 3, device=dev, dtype=dt).contiguous(memory_format=cl3)
        F.conv3d(x3, w3, padding=1)
        done("conv3d")
        F.conv_transpose3d(x3, w3, stride=2, padding=1, output_padding=1)
        done("conv_transpose3d")
        m = torch.zeros(16, 16, device=dev, dtype=dt)
        F.linear(m, m)
        F.linear(m.float(), m.float())
        done("linear")
        torch.linalg.inv(torch.eye(4, device=dev).expand(2, 4, 4))
        done("inverse")
        for x in (torch.ones(1, 4, 3, 8, 8, device=dev), torch.ones(1, 4, 3, 8, 8, device=dev, dtype=dt)):
            _torch_kernels(x)
        done("torch kernels")
    stream.synchronize()
    done("synchronize")


def _torch_kernels(t: torch.Tensor) -> None:
    """One call of each of torch's kernel families the network's pass launches, on ``t``
    [1, C, D, H, W] (its dtype's instantiations live in the same modules as the others')."""
    F = torch.nn.functional
    plane = t[:, :, 0]  # [1, C, H, W]
    t.amin(2), t.amax(2), t.sum(2), t.abs(), torch.minimum(t, t), torch.isfinite(t).all(), t.mean()
    torch.softmax(t, 2), torch.cat([t, t], 1), torch.where(t > 0, t, -t), t.clamp(0, 1), torch.exp(t)
    torch.rsqrt(t), torch.relu_(t.clone()), torch.sqrt(t), t * t + t, (t / 2).floor()
    idx = torch.zeros(1, 4, 1, 8, 8, dtype=torch.long, device=t.device)
    t.gather(2, idx), t.index_select(2, idx[0, 0, 0, 0, :1])
    torch.linspace(0, 1, 8, device=t.device, dtype=t.dtype), torch.arange(8, device=t.device)
    F.batch_norm(plane, torch.zeros(4, device=t.device), torch.ones(4, device=t.device), training=False)
    grid = torch.zeros(1, 8, 8, 2, device=t.device, dtype=t.dtype)
    F.grid_sample(plane, grid, align_corners=True)
    F.grid_sample(t, torch.zeros(1, 3, 8, 8, 3, device=t.device, dtype=t.dtype), align_corners=True)
    F.interpolate(plane, scale_factor=2, mode="bilinear", align_corners=False)
    F.interpolate(plane, scale_factor=2, mode="nearest")
    F.avg_pool2d(plane, 2), F.max_pool2d(plane, 2), F.pad(plane, (1, 1, 1, 1))


def prime_libraries_async(device: torch.device | str, amp: str = "bf16") -> threading.Thread | None:
    """:func:`prime_libraries` on a daemon thread, started; None where ``device`` is not CUDA
    or torch sees none. Nothing is raised from the thread: the network's first view reports
    whatever fails there as it would without it."""
    dev = torch.device(device)
    if dev.type != "cuda" or not torch.cuda.is_available():
        return None
    if dev.index is None:  # the calling thread's device (torchrun ranks set theirs, which starts CUDA)
        dev = torch.device("cuda", torch.cuda.current_device() if torch.cuda.is_initialized() else 0)
    t = threading.Thread(target=_prime, args=(dev, amp), name="aramvs-prime", daemon=True)
    t.start()
    return t


def _prime(dev: torch.device, amp: str) -> None:
    try:
        prime_libraries(dev, amp)
    except Exception:  # noqa: BLE001 - a head start only
        return
