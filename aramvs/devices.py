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
