"""Backend dispatch for the public ops: "auto" | "warp" | "torch".

``"auto"`` picks Warp on CUDA and, on the CPU, whichever backend ``aramvs bench``
(aramvs/bench/ops.py) measured faster for that op (table below, from bench/RESULTS.md),
with its own entries for when gradients are off (inference). The runtime configuration's
``backend`` (``ARAMVS_BACKEND``, see :mod:`aramvs.runtime`) overrides "auto" for the whole
process (useful for A/B runs).
"""
from __future__ import annotations

import torch

from aramvs.runtime import BACKENDS, runtime

# CPU choice of "auto" per op, from the measurements in bench/RESULTS.md (2-core CPU).
CPU_AUTO: dict[str, str] = {
    "cost_volume": "warp",
    "adia_hypotheses": "warp",
    "depth_regression": "torch",
    "fusion": "warp",
}
# ... and where it differs with gradients off (inference: the forward alone counts). Depth
# regression's Warp forward is even with torch's on a quiet CPU but is one launch instead of
# ~20 small parallel torch ops, which cost ~10x more when other work shares the cores
# (whole model: 700 -> 75 ms over the four stages; RESULTS.md, "CPU inference profile").
CPU_AUTO_NO_GRAD: dict[str, str] = {
    "depth_regression": "warp",
}


def resolve(backend: str, device: torch.device, op: str) -> str:
    """The concrete backend ("warp" or "torch") for ``op`` on ``device``."""
    from aramvs.errors import ConfigError

    if backend not in BACKENDS:
        raise ConfigError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        backend = runtime().backend
    if backend == "auto":
        from aramvs.kernels import _launch

        if device.type == "cuda":
            return "warp" if _launch.available(device) else "torch"
        choice = CPU_AUTO.get(op, "torch")
        if not torch.is_grad_enabled():
            choice = CPU_AUTO_NO_GRAD.get(op, choice)
        if choice == "warp" and not _launch.available(device):
            return "torch"
        return choice
    if backend == "warp":
        from aramvs.kernels import _launch

        if not _launch.available(device):
            raise ConfigError(f"backend='warp' requested but Warp cannot run on {device} here "
                              f"(is warp-lang installed, with a {device.type} backend?); use backend='torch'")
    return backend


def direct_call(*tensors: torch.Tensor) -> bool:
    """True where a Warp op may call its implementation directly instead of through its
    registered ``torch.library.custom_op``: nothing for autograd to record (grad mode off,
    or no input requires grad) and no torch.compile tracing.

    The result is the same function on the same inputs, but the custom-op dispatcher imports
    ``torch._dynamo`` on its first call in a process: 3 s of the first inference view on the
    2-core CPU and ~4.5 s on the H100 machine (bench/RESULTS.md, "Warp on the GPU"), paid by
    every ``aramvs infer`` / ``fuse`` run. Training and compiled graphs keep the op.
    """
    if torch.compiler.is_compiling() or not plain(*tensors):
        return False
    return not (torch.is_grad_enabled() and any(t.requires_grad for t in tensors))


def plain(*tensors: torch.Tensor) -> bool:
    """True where every tensor is a plain ``torch.Tensor`` (not a fake or other subclass
    tensor, which only the registered custom op, with its fake registration, can take)."""
    return all(type(t) is torch.Tensor for t in tensors)


def direct_backward(*tensors: torch.Tensor) -> bool:
    """True where an autograd formula may call a Warp op's backward implementation directly
    instead of its registered ``*_backward`` custom op: plain tensors, no torch.compile
    tracing. Same function, without the custom-op dispatcher's ~0.1 ms a call."""
    return not torch.compiler.is_compiling() and plain(*tensors)
