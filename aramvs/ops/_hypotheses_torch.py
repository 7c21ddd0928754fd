"""Reference PyTorch twins of the ADIA hypothesis kernel and the fused depth regression.

These are the plain-torch definitions the Warp kernels (``kernels/hypotheses.py``) are
tested against, written so that autograd takes the same subgradients as the hand-written
Warp backward at every kink (see the conventions in ``kernels/hypotheses.py``):

* ``sigma`` below ``SIGMA_FLOOR`` (and ``var`` below ``VAR_FLOOR``) is replaced by the floor
  and has a zero gradient there; at the tie the gradient flows (as with ``clamp_min``).
* The lower clip ``min(depth, s)`` sends its gradient to ``s`` at the tie ``depth == s``.
* The authors' ``|h_i - h_mid|`` is written as the constant ``|i - (D - 1) / 2|`` times the
  step, which is equal in exact arithmetic and has no kink.
"""
from __future__ import annotations

import torch

# Floors that keep the maths finite; documented in aramvs.ops.hypotheses.
SIGMA_FLOOR = 1e-6
VAR_FLOOR = 1e-12


def adia_range(depth: torch.Tensor, sigma: torch.Tensor, num_planes: int):
    """Floored sigma ``s``, lower clip ``m = min(depth, s)``, lower bound and step, each [B, H, W].

    The range is [depth - m, depth + s] cut into ``num_planes - 1`` equal steps.
    """
    s = torch.where(sigma < SIGMA_FLOOR, SIGMA_FLOOR, sigma)
    m = torch.where(depth < s, depth, s)
    return s, m, depth - m, (m + s) / (num_planes - 1)


def adia_hypotheses(depth: torch.Tensor, sigma: torch.Tensor, num_planes: int, mode: str = "zscore",
                    form: str = "paper") -> torch.Tensor:
    """ADIA per-pixel hypotheses (torch reference); see aramvs.ops.adia_hypotheses."""
    D = num_planes
    s, m, low, step = adia_range(depth, sigma, D)
    i = torch.arange(D, dtype=depth.dtype, device=depth.device).view(1, D, 1, 1)
    step = step.unsqueeze(1)
    if form == "paper":  # h_i - L
        diff = i * step - m.unsqueeze(1)
    else:  # "authors": |h_i - h_mid|, the distance to the centre of the range
        diff = (i - 0.5 * (D - 1)).abs() * step
    z = diff / s.unsqueeze(1) if mode == "zscore" else diff
    offset = torch.softmax(z, dim=1)
    return low.unsqueeze(1) + i * step + step * offset


def uniform_hypotheses(depth_min: torch.Tensor, depth_max: torch.Tensor, num_planes: int,
                       size: tuple[int, int]) -> torch.Tensor:
    """Uniform planes [B, D, H, W] from per-image ranges [B] ((D - 1) intervals)."""
    D = num_planes
    t = torch.linspace(0, 1, D, dtype=depth_min.dtype, device=depth_min.device)
    planes = depth_min[:, None] + (depth_max - depth_min)[:, None] * t[None]
    return planes[:, :, None, None].expand(-1, -1, *size).contiguous()


def depth_regression(prob: torch.Tensor, hypotheses: torch.Tensor, sigma_scale: float = 1.5):
    """Soft-argmin depth, uncertainty sigma and photometric confidence (torch reference).

    Returns:
        depth [B, H, W], sigma [B, H, W], confidence [B, H, W] (no gradient).
    """
    depth = (prob * hypotheses).sum(1)
    var = (prob * (hypotheses - depth.unsqueeze(1)) ** 2).sum(1)
    sigma = sigma_scale * torch.sqrt(torch.where(var < VAR_FLOOR, VAR_FLOOR, var))
    with torch.no_grad():
        conf = regression_confidence(prob)
    return depth, sigma, conf


def regression_confidence(prob: torch.Tensor) -> torch.Tensor:
    """CasMVSNet's photometric confidence [B, H, W] of ``prob`` [B, D, H, W].

    The probability mass of planes [k - 1, k + 2] (clipped to [0, D - 1]) where
    k = floor(sum_j P_j * j), clamped to [0, D - 1], is the expected plane index.
    """
    D = prob.shape[1]
    idx = torch.arange(D, device=prob.device).view(1, D, 1, 1)
    k = (prob * idx.to(prob.dtype)).sum(1).floor()
    k = torch.where(k > 0, k, 0).clamp_max(D - 1).long().unsqueeze(1)  # NaN -> 0
    window = (idx >= k - 1) & (idx <= k + 2)
    return (prob * window).sum(1)
