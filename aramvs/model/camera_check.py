"""The network's check of its camera and range values, on the device or on the host.

:func:`check_camera_values` raises the same errors whichever tensors it gets. Device tensors
are checked with torch (one flag read back: the input boundary of the network's forward).
Host tensors are checked with numpy on their arrays. Each torch call lets go of the
interpreter lock and waits to get it back. numpy keeps the lock for arrays this small. So the
host check takes six calls into torch (a detach and a numpy view of each tensor) instead of
about fifty. Inference's reading threads check every view so. Beside a thread that holds the lock, each torch call can wait up to a switch
interval (5 ms). On the 2-core CPU the torch check took 0.11 ms alone. Beside one busy thread
its median was 347-378 ms in 4 of 9 processes, and 0.1-0.3 ms in the others, whose worst
calls took up to 440 ms. The numpy check took 0.03-0.05 ms in every process, its worst under
6 ms (bench/RESULTS.md, thirty-eighth session).
"""
from __future__ import annotations

import numpy as np
import torch

#: |det K| at most this times max|K|^3, or |det R| at most this: singular
SINGULAR_TOL = 1e-12

_PROBLEMS = (("intrinsics", "contains NaN or Inf"), ("extrinsics", "contains NaN or Inf"),
             ("intrinsics", "is singular"), ("extrinsics", "has a singular rotation"))


def check_camera_values(intrinsics: torch.Tensor, extrinsics: torch.Tensor, depth_range: torch.Tensor) -> None:
    """Check camera and range values: finite, invertible intrinsics and rotations,
    0 < min < max.

    Args:
        intrinsics: [B, N, 3, 3]; extrinsics: [B, N, 4, 4]; depth_range: [B, 2]; on any one
            device (host tensors are checked by :func:`camera_problems_numpy`, others by
            :func:`camera_problems_torch`: the same verdicts).

    Raises:
        ValueError: naming the tensor, the batch item and the view.
    """
    host = intrinsics.device.type == extrinsics.device.type == depth_range.device.type == "cpu"
    found = _problems(intrinsics, extrinsics, depth_range, host)
    if found is None:
        return
    bad, bad_range = found
    for k, (name, what) in enumerate(_PROBLEMS):
        if bad[k].any():
            b, v = (int(i) for i in np.argwhere(bad[k])[0])
            raise ValueError(f"{name} of batch item {b}, view {v} {what}")
    b = int(np.flatnonzero(bad_range)[0])
    raise ValueError(f"depth_range of batch item {b} must be finite with 0 < min < max, "
                     f"got {depth_range[b].tolist()}")


def _problems(intrinsics, extrinsics, depth_range, host: bool) -> tuple[np.ndarray, np.ndarray] | None:
    """The problems as host arrays (:func:`camera_problems_torch`), or None where there are
    none: with numpy on the host tensors' arrays (``host``), else with torch on their device."""
    if host:
        bad, bad_range = camera_problems_numpy(_array(intrinsics), _array(extrinsics), _array(depth_range))
        return (bad, bad_range) if bad.any() or bad_range.any() else None
    bad_t, bad_range_t = camera_problems_torch(intrinsics, extrinsics, depth_range)
    if not bool(bad_t.any() | bad_range_t.any()):  # the one read-back of a good batch
        return None
    return bad_t.cpu().numpy(), bad_range_t.cpu().numpy()


def _array(t: torch.Tensor) -> np.ndarray:
    """A host tensor's values as a numpy array (bfloat16, which numpy lacks, through float64)."""
    t = t.detach()
    return (t.double() if t.dtype == torch.bfloat16 else t).numpy()


def camera_problems_torch(intrinsics: torch.Tensor, extrinsics: torch.Tensor,
                          depth_range: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The problems of :func:`check_camera_values` on the tensors' device: bool [4, B, N]
    (intrinsics not finite, extrinsics not finite, intrinsics singular, rotation singular)
    and bool [B] (a bad depth range)."""
    K, E = intrinsics.double(), extrinsics.double()
    finite_k = torch.isfinite(K).flatten(2).all(2)
    finite_e = torch.isfinite(E).flatten(2).all(2)
    zero = torch.zeros((), dtype=K.dtype, device=K.device)
    Kz = torch.where(torch.isfinite(K), K, zero)
    det_k = torch.linalg.det(Kz)
    det_r = torch.linalg.det(torch.where(torch.isfinite(E), E, zero)[..., :3, :3])
    scale = Kz.abs().amax((-1, -2)) ** 3
    bad = torch.stack([~finite_k, ~finite_e, finite_k & ~(det_k.abs() > SINGULAR_TOL * scale),
                       finite_e & ~(det_r.abs() > SINGULAR_TOL)])
    r = depth_range.double()
    bad_range = ~(torch.isfinite(r).all(1) & (r[:, 0] > 0) & (r[:, 1] > r[:, 0]))
    return bad, bad_range


def camera_problems_numpy(intrinsics: np.ndarray, extrinsics: np.ndarray,
                          depth_range: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`camera_problems_torch` of host arrays, with numpy (its twin: the same verdicts)."""
    K, E = np.asarray(intrinsics, np.float64), np.asarray(extrinsics, np.float64)
    fin_k, fin_e = np.isfinite(K), np.isfinite(E)
    finite_k = fin_k.reshape(K.shape[:2] + (-1,)).all(2)
    finite_e = fin_e.reshape(E.shape[:2] + (-1,)).all(2)
    Kz = np.where(fin_k, K, 0.0)
    det_k = np.linalg.det(Kz)
    det_r = np.linalg.det(np.where(fin_e, E, 0.0)[..., :3, :3])
    scale = np.abs(Kz).max((-1, -2)) ** 3
    bad = np.stack([~finite_k, ~finite_e, finite_k & ~(np.abs(det_k) > SINGULAR_TOL * scale),
                    finite_e & ~(np.abs(det_r) > SINGULAR_TOL)])
    r = np.asarray(depth_range, np.float64)
    with np.errstate(invalid="ignore"):  # NaN compares False, as in torch
        bad_range = ~(np.isfinite(r).all(1) & (r[:, 0] > 0) & (r[:, 1] > r[:, 0]))
    return bad, bad_range
