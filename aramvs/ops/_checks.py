"""Argument checks shared by the public ops: clear ValueErrors that name the argument."""
from __future__ import annotations

from typing import Sequence

import torch

FLOAT_DTYPES = (torch.float32, torch.float64)
# what features may also be (the cost volume reads them as they come from autocast)
HALF_DTYPES = (torch.bfloat16, torch.float16)


def tensor(name: str, t, shape: Sequence[int | str | None], *, finite: bool = False,
           half: bool = False) -> torch.Tensor:
    """Check that ``t`` is a float32/float64 tensor (``half``: or bfloat16/float16) of the
    given symbolic shape.

    ``shape`` entries are ints (exact), strings (a named size, reported in the message) or
    None (any size).
    """
    if not isinstance(t, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor, got {type(t).__name__}")
    if t.dim() != len(shape):
        want = "[" + ", ".join(str(s) if s is not None else "*" for s in shape) + "]"
        raise ValueError(f"{name} must have shape {want} ({len(shape)} dims), got {list(t.shape)}")
    for i, (s, n) in enumerate(zip(shape, t.shape)):
        if isinstance(s, int) and s != n:
            raise ValueError(f"{name} must have size {s} in dim {i}, got shape {list(t.shape)}")
    if t.dtype not in FLOAT_DTYPES + (HALF_DTYPES if half else ()):
        kinds = "float32, float64, bfloat16 or float16" if half else "float32 or float64"
        raise ValueError(f"{name} must be {kinds}, got {t.dtype}")
    if finite and not bool(torch.isfinite(t).all()):
        raise ValueError(f"{name} contains NaN or Inf")
    return t


def same(names_tensors: Sequence[tuple[str, torch.Tensor]], *, dtype: bool = True) -> None:
    """All tensors on the first one's device (and of its dtype)."""
    n0, t0 = names_tensors[0]
    for n, t in names_tensors[1:]:
        if t.device != t0.device:
            raise ValueError(f"{n} is on {t.device} but {n0} is on {t0.device}")
        if dtype and t.dtype != t0.dtype:
            raise ValueError(f"{n} has dtype {t.dtype} but {n0} has {t0.dtype}")


def sizes(name: str, t: torch.Tensor, dims: dict[int, int], ref: str) -> None:
    """Dims of ``t`` must equal the given sizes, taken from ``ref``."""
    for d, s in dims.items():
        if t.shape[d] != s:
            raise ValueError(f"{name} has size {t.shape[d]} in dim {d}, expected {s} to match {ref}")


def positive_int(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise ValueError(f"{name} must be a positive int, got {v!r}")
    return v
