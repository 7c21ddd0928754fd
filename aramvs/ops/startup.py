"""Loading inference's Warp kernels and the device's libraries ahead of the first view, on
background threads.

The first Warp op of a process imports and initialises Warp and loads its kernel modules
(on the 2-core CPU about 0.5 s of the first view's network time; bench/RESULTS.md). Started
where a command begins, :func:`load_kernels_async` does that while the scene is opened and
the first views are read, so the first view waits for what is left of it only. The main
thread's first launch takes the same locks (:mod:`aramvs.kernels._launch`) and so waits for
a load in progress instead of starting a second one.

:func:`prime_libraries_async` does the same for the libraries torch loads at the first use of
an operation family on CUDA (cuDNN's for the 2D and 3D convolutions and deconvolutions,
cuBLAS's for the linear layers): one tiny call of each on a stream of its own. Those calls
release the interpreter lock while the libraries load, so they overlap Warp's import
instead of waiting for it; the warm-up passes tried before (the whole network on stand-in
inputs) made hundreds of calls, each waiting for the lock, and cost what they saved
(bench/RESULTS.md, twenty-seventh to thirty-second sessions).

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
        from aramvs.kernels import cost_volume, cost_volume_planar, hypotheses
        from aramvs.ops._cost_volume_warp import layout

        kernels = [hypotheses.adia_fwd]
        if layout(dev) == "planar":
            kernels.append(cost_volume_planar.cost_volume_fwd_planar)
            if dev.type == "cuda":  # the texture sampler, the default for autocast's 16-bit features
                from aramvs.kernels import cost_volume_tex

                kernels.append(cost_volume_tex.cost_volume_fwd_tex)
        else:
            kernels.append(cost_volume.cost_volume_fwd)
        for kernel in kernels:
            _launch.preload(kernel, name)
    except Exception:  # noqa: BLE001 - a head start only; the first real op reports errors
        return


def prime_libraries(device: torch.device | str, amp: str = "bf16", timings: dict | None = None) -> None:
    """Load the libraries behind the network's operation families on a CUDA ``device``: one
    tiny call each of a 2D and a 3D convolution and deconvolution (channels-last, in the
    network's dtype) and of a linear layer, on a stream of its own, waited for.

    Args:
        device: the CUDA device (a CPU device does nothing).
        amp: "bf16" (the calls in bfloat16, as autocast runs the convolutions) or "off" (float32).
        timings: if given, filled with each call's seconds ("conv2d", ..., "linear").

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
        done("linear")
    stream.synchronize()
    done("synchronize")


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
