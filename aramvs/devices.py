"""Device names of the command line and the library: "auto", "cpu", "cuda", "cuda:N".

Below both the training loop and the pipelines (and used by the command line), so no layer
reaches sideways into another for it.
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

import torch


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """``--device`` value -> torch.device: "auto" (the local rank's GPU, else the CPU),
    "cpu", "cuda", "cuda:N". Unknown names and missing GPUs raise a ConfigError."""
    from aramvs.errors import ConfigError

    if name == "auto":
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    try:
        dev = torch.device(name)
    except (RuntimeError, TypeError):
        raise ConfigError(f"--device {name!r} is not a device name (use auto, cpu, cuda or cuda:N)") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"--device {name}: CUDA is not available here (torch {torch.__version__}, "
                              f"CUDA build {torch.version.cuda})")
        if dev.index is None:
            dev = torch.device(f"cuda:{local_rank}")
        if dev.index >= torch.cuda.device_count():
            raise ConfigError(f"--device {name}: only {torch.cuda.device_count()} CUDA device(s) here")
    elif dev.type != "cpu":
        raise ConfigError(f"--device {name}: only cpu and cuda devices are supported")
    return dev


@contextmanager
def exact_float32() -> Iterator[None]:
    """Float32 arithmetic without TF32 inside the block, as on the CPU.

    torch lets cuDNN run float32 convolutions in TF32 on Ampere and Hopper by default
    (``torch.backends.cudnn.allow_tf32``); their 10-bit mantissa moves 7 % of this model's
    DTU pixels by more than a depth interval (bench/RESULTS.md, the H200 re-time). Scores that
    must equal the CPU's (the in-loop validation) run inside this block. The flags are process
    settings, restored on leaving; on the CPU they change nothing.
    """
    cudnn, matmul = torch.backends.cudnn.allow_tf32, torch.backends.cuda.matmul.allow_tf32
    torch.backends.cudnn.allow_tf32 = False
    torch.backends.cuda.matmul.allow_tf32 = False
    try:
        yield
    finally:
        torch.backends.cudnn.allow_tf32 = cudnn
        torch.backends.cuda.matmul.allow_tf32 = matmul


#: where :func:`move_module` places each tensor in its dtype's block: torch's caching
#: allocator hands out blocks aligned so, and kernels (cuDNN's among them) pick their
#: variants by the pointer's alignment, so the moved tensors compute as separately allocated ones
MOVE_ALIGN_BYTES = 512


def move_module(module: torch.nn.Module, device: torch.device | str) -> torch.nn.Module:
    """``module.to(device)`` for a CUDA ``device`` in one host-to-device copy per dtype.

    ``Module.to`` makes one copy (and one device allocation) per parameter and buffer: 408
    for the network. Each is a call into torch that lets go of the interpreter lock and waits
    to get it back, and at `aramvs infer`'s start the lock is shared by a dozen threads
    (Warp's import and kernel loading, the reading and decoding threads, the library priming):
    on the GPU machines the model's move took 0.5-0.8 s of the set-up. In one copy it took
    0.23-0.37 s where the start was lighter, but alone it made the whole command no faster (the
    move then waited for the CUDA context and the lock in other calls: bench/RESULTS.md,
    thirty-seventh session). Here the tensors are packed into one host block per dtype (each
    at a :data:`MOVE_ALIGN_BYTES` boundary), copied once, and every parameter and buffer
    becomes a view of its block on the device (parameters keep their objects: ``.data`` is
    replaced). The values, shapes, strides, dtypes and ``requires_grad`` are those
    ``Module.to`` gives.

    Falls back to ``module.to(device)`` where the one-copy move does not apply: a non-CUDA
    device, a tensor that is not contiguous or is on another device already, gradients held.

    Args:
        module: the module (changed in place, as ``Module.to`` changes it).
        device: the target device.

    Returns:
        ``module``.
    """
    device = torch.device(device)
    if device.type != "cuda":
        return module.to(device)
    if device.index is None:
        device = torch.device("cuda", torch.cuda.current_device())
    return _move_packed(module, device)


def _move_packed(module: torch.nn.Module, device: torch.device) -> torch.nn.Module:
    """:func:`move_module`'s one-copy move to ``device`` (any device: tests run it on the CPU)."""
    slots = []  # (owner, name, tensor, is_parameter)
    for owner in module.modules():
        for name, p in owner._parameters.items():
            if p is not None:
                slots.append((owner, name, p, True))
        for name, b in owner._buffers.items():
            if b is not None:
                slots.append((owner, name, b, False))
    if not slots or any(t.device.type != "cpu" or not t.is_contiguous() or (s and t.grad is not None)
                        for _, _, t, s in slots):
        return module.to(device)
    # one place per distinct tensor (a tied parameter is one tensor in two modules)
    place: dict[int, tuple[torch.dtype, int]] = {}
    sizes: dict[torch.dtype, int] = {}
    for _, _, t, _ in slots:
        if id(t) in place:
            continue
        align = max(1, MOVE_ALIGN_BYTES // t.element_size())
        off = -(-sizes.get(t.dtype, 0) // align) * align
        place[id(t)] = (t.dtype, off)
        sizes[t.dtype] = off + t.numel()
    with torch.no_grad():  # the parameters' values only: no autograd record of the packing
        host = {dt: torch.zeros(n, dtype=dt) for dt, n in sizes.items()}
        for _, _, t, _ in slots:
            dt, off = place[id(t)]
            host[dt][off:off + t.numel()].copy_(t.reshape(-1))
        blocks = {dt: h.to(device) for dt, h in host.items()}
        moved: dict[int, torch.Tensor] = {}
        for owner, name, t, is_param in slots:
            new = moved.get(id(t))
            if new is None:
                dt, off = place[id(t)]
                new = moved[id(t)] = torch.as_strided(blocks[dt], t.shape, t.stride(), off)
            if is_param:
                t.data = new
            else:
                owner._buffers[name] = new
    return module
