"""Loading inference's Warp kernels ahead of the first view, on a background thread.

The first Warp op of a process imports and initialises Warp and loads its kernel modules
(on the 2-core CPU about 0.5 s of the first view's network time; bench/RESULTS.md). Started
where a command begins, :func:`load_kernels_async` does that while the scene is opened and
the first views are read, so the first view waits for what is left of it only. The main
thread's first launch takes the same locks (:mod:`aramvs.kernels._launch`) and so waits for
a load in progress instead of starting a second one.

A shorter thread switch interval while the load runs (0.2 ms, so that the threads opening the
scene got the interpreter lock sooner from Warp's import) moved the wait from opening the scene
to the first view and was no faster end to end; it was removed again (bench/RESULTS.md,
thirty-third session).
"""
from __future__ import annotations

import threading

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
