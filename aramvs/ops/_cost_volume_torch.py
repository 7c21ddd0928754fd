"""Reference PyTorch twin of the fused Warp cost volume (same signature, same maths).

It warps one source view at a time with ``grid_sample`` (align_corners=True, zero padding)
and accumulates the sum and the sum of squares, so it keeps per-view [B, C, D, H, W]
intermediates for autograd: that is what the fused Warp kernel avoids.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from aramvs.geometry import pixel_grid
from aramvs.kernels.constants import MIN_SOURCE_DEPTH


def relative_projections(ref_proj: torch.Tensor, src_projs: torch.Tensor,
                         dtype: torch.dtype | None = None) -> torch.Tensor:
    """Maps from reference (u*z, v*z, z, 1) to source (u'*z', v'*z', z', 1).

    Computed in float64 and rounded once, to ``dtype`` (default ``src_projs.dtype``; the ops
    pass their features' dtype): [B, V, 4, 4]. ``inv_ex`` reads nothing back from the device
    (a singular reference gives non-finite maps; the cameras are checked where they enter).
    """
    inv, _ = torch.linalg.inv_ex(ref_proj.double())
    M = src_projs.double() @ inv.unsqueeze(1)
    return M.to(src_projs.dtype if dtype is None else dtype)


def source_coordinates(M: torch.Tensor, depth: torch.Tensor):
    """Source pixel coordinates of every reference pixel at every hypothesis.

    Args:
        M: [B, V, 4, 4] relative projections (in ``depth``'s dtype: a float64 ``M`` is rounded
            here); depth: [B, D, H, W].

    Returns:
        x, y: [B, V, D, H, W] source pixel coordinates; valid: same shape, bool (in front).
    """
    B, D, H, W = depth.shape
    dt = depth.dtype
    u, v = pixel_grid(H, W, dtype=dt, device=depth.device)
    M = M.to(dt)
    R = M[:, :, :3, :3]  # [B, V, 3, 3]
    t = M[:, :, :3, 3]  # [B, V, 3]
    rays = torch.stack([u, v, torch.ones_like(u)], 0).reshape(3, H * W)  # [3, HW]
    Rr = (R @ rays).reshape(B, -1, 3, 1, H, W)  # [B, V, 3, 1, H, W]
    p = Rr * depth[:, None, None] + t[..., None, None, None]  # [B, V, 3, D, H, W]
    z = p[:, :, 2]
    valid = z > MIN_SOURCE_DEPTH
    zs = torch.where(valid, z, torch.ones_like(z))
    x = torch.where(valid, p[:, :, 0] / zs, torch.full_like(z, -10.0))
    y = torch.where(valid, p[:, :, 1] / zs, torch.full_like(z, -10.0))
    return x, y, valid


def homography_warp_variance(
    ref_feat: torch.Tensor,
    src_feats: torch.Tensor,
    ref_proj: torch.Tensor,
    src_projs: torch.Tensor,
    depth: torch.Tensor,
) -> torch.Tensor:
    """Variance cost volume over the reference and V source views (torch reference).

    Args:
        ref_feat: [B, C, H, W]; src_feats: [B, V, C, H, W]; ref_proj: [B, 4, 4];
        src_projs: [B, V, 4, 4]; depth: [B, D, H, W].

    Returns:
        [B, C, D, H, W] of the features' dtype: mean of squares minus square of mean over
        the V + 1 views, clamped at zero (float rounding can take it slightly below; no
        gradient where clamped). Computed in the depth's dtype (16-bit features are
        converted first and the result rounded once to their type).
    """
    out_dtype = ref_feat.dtype
    if out_dtype != depth.dtype:
        ref_feat, src_feats = ref_feat.to(depth.dtype), src_feats.to(depth.dtype)
    B, C, H, W = ref_feat.shape
    V = src_feats.shape[1]
    D = depth.shape[1]
    M = relative_projections(ref_proj, src_projs, dtype=depth.dtype)
    x, y, valid = source_coordinates(M, depth)
    # keep coordinates finite and far outside, so zero padding applies and grads are zero
    x = x.clamp(-2.0, W + 1.0)
    y = y.clamp(-2.0, H + 1.0)
    gx = 2 * x / (W - 1) - 1  # H, W >= 2 (checked by the public op)
    gy = 2 * y / (H - 1) - 1
    ref = ref_feat.unsqueeze(2)
    s = ref.expand(B, C, D, H, W)
    s2 = (ref * ref).expand(B, C, D, H, W)
    for v in range(V):
        grid = torch.stack([gx[:, v], gy[:, v]], -1).reshape(B, D * H, W, 2)
        warped = F.grid_sample(src_feats[:, v], grid.to(src_feats.dtype), mode="bilinear",
                               padding_mode="zeros", align_corners=True)
        warped = warped.reshape(B, C, D, H, W) * valid[:, v].unsqueeze(1).to(warped.dtype)
        s = s + warped
        s2 = s2 + warped * warped
    n = float(V + 1)
    mean = s / n
    return torch.clamp_min(s2 / n - mean * mean, 0.0).to(out_dtype)
