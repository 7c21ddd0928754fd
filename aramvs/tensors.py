"""Input plumbing for array arguments: numpy or torch in, torch on one device (or numpy out).

Shared by the metrics (``aramvs.eval``) and the renders (``aramvs.viz``), so it lives below
both. torch is imported where a function needs it, not with the module: the writer processes
of ``aramvs infer`` colour-map and write maps with numpy alone, without torch's import
(:mod:`aramvs.pipeline._infer_procs`).
"""
from __future__ import annotations

import sys

import numpy as np


def as_tensor(x, name: str, *, device: torch.device | None = None,
              dtype: torch.dtype | None = None) -> torch.Tensor:
    """numpy array / torch tensor / nested list -> torch tensor (no copy where possible)."""
    import torch

    if isinstance(x, torch.Tensor):
        t = x.detach()
    elif isinstance(x, np.ndarray):
        t = torch.from_numpy(np.ascontiguousarray(x))
    else:
        try:
            t = torch.as_tensor(np.asarray(x))
        except (TypeError, ValueError) as e:
            raise TypeError(f"{name}: expected a numpy array or torch tensor, got "
                            f"{type(x).__name__} ({e})") from None
    if device is not None and t.device != device:
        t = t.to(device)
    if dtype is not None and t.dtype != dtype:
        t = t.to(dtype)
    return t


def float_dtype(*ts: torch.Tensor) -> torch.dtype:
    """float64 if any input is float64, else float32 (integers and halves are promoted)."""
    import torch

    return torch.float64 if any(t.dtype == torch.float64 for t in ts) else torch.float32


def to_numpy(x, name: str) -> np.ndarray:
    """torch tensor (any device) or array-like -> numpy array (torch is not imported for it:
    without torch loaded, ``x`` is no tensor)."""
    torch = sys.modules.get("torch")
    if torch is not None and isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    return np.asarray(x)
