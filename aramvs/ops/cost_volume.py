"""Homography warping with variance aggregation: the public op, its checks and dispatch.

The Warp path (``_cost_volume_warp.py``: layouts, tiled launches, the ``aramvs::cost_volume``
custom ops) and the torch twin (``_cost_volume_torch.py``, same signature) sit beside it.
The op reads nothing back from the device: shapes, dtypes and devices are checked here,
camera values (finite, non-singular) at the input boundary (``ARAIMVSNet.forward``).
"""
from __future__ import annotations

import torch

from aramvs.ops import _checks
from aramvs.ops import _cost_volume_torch as _ref
from aramvs.ops import _cost_volume_warp as _warp
from aramvs.ops._backend import resolve


def homography_warp_variance(
    ref_feat: torch.Tensor,
    src_feats: torch.Tensor,
    ref_proj: torch.Tensor,
    src_projs: torch.Tensor,
    depth: torch.Tensor,
    *,
    backend: str = "auto",
    channels_last: bool = False,
) -> torch.Tensor:
    """Variance cost volume of the reference and V source views over per-pixel depths.

    Each reference pixel (u, v) at hypothesis depth z is lifted with ``ref_proj`` and
    projected by every ``src_projs[:, k]``; source features are sampled bilinearly with pixel
    centres on integer coordinates and zero outside the image; points at or behind a source
    camera (depth <= 1e-6) sample zero. The result is mean(f^2) - mean(f)^2 over the V + 1
    views (the reference included), i.e. MVSNet's variance cost, clamped at zero (rounding
    can take it slightly below; the gradient is zero where it is clamped).

    The cameras are not checked for finite or singular values here (that would read values
    back from the device on every call); :class:`aramvs.model.ARAIMVSNet` checks them where
    they enter. The relative projections are computed in float64 and rounded once, to the
    depth's dtype, in which all arithmetic is done. Features of a 16-bit type (what autocast
    makes of them; the depth is then float32) give a volume of that type: the float32
    volume rounded once, as autocast would round it before the next convolution (the
    planar Warp kernels read and write 16-bit values directly).

    Args:
        ref_feat: [B, C, H, W] reference features, H and W >= 2; float32 or float64 (the
            depth's dtype), or bfloat16 or float16 (with a float32 depth).
        src_feats: [B, V, C, H, W] source features (same resolution as the reference).
        ref_proj: [B, 4, 4] world-to-pixel projection ``[[K, 0], [0, 1]] @ E`` of the
            reference at the features' resolution.
        src_projs: [B, V, 4, 4] the same for the sources.
        depth: [B, D, H, W] depth hypotheses per pixel.
        backend: "auto" (Warp on CUDA; on the CPU the faster one measured), "warp" or "torch".
        channels_last: return the volume in ``torch.channels_last_3d`` memory (same values;
            the planar Warp kernel, and the vec4 one for B == 1, write it so directly,
            saving a copy before the 3D convs).

    Returns:
        [B, C, D, H, W] cost volume of the features' dtype, differentiable w.r.t.
        ``ref_feat``, ``src_feats`` and ``depth`` (not the cameras).

    Raises:
        ValueError: wrong shapes (H or W below 2 included), dtypes or devices.
    """
    _validate(ref_feat, src_feats, ref_proj, src_projs, depth)
    which = resolve(backend, ref_feat.device, "cost_volume")
    if which == "torch":
        out = _ref.homography_warp_variance(ref_feat, src_feats, ref_proj, src_projs, depth)
        return out.contiguous(memory_format=torch.channels_last_3d) if channels_last else out
    rel = _ref.relative_projections(ref_proj, src_projs, dtype=depth.dtype)
    rel = rel[:, :, :3, :].reshape(-1, 12).contiguous()
    return _warp.cost_volume(ref_feat, src_feats, rel, depth.contiguous(), bool(channels_last))


def _validate(ref_feat, src_feats, ref_proj, src_projs, depth) -> None:
    _checks.tensor("ref_feat", ref_feat, ("B", "C", "H", "W"), half=True)
    B, C, H, W = ref_feat.shape
    if H < 2 or W < 2:
        raise ValueError(f"ref_feat must be at least 2x2 pixels (H, W >= 2: bilinear sampling with pixel "
                         f"centres on integers needs two of them per axis), got H={H}, W={W}")
    _checks.tensor("src_feats", src_feats, (B, None, C, H, W), half=True)
    V = src_feats.shape[1]
    if V < 1:
        raise ValueError("src_feats must hold at least one source view (V >= 1)")
    _checks.tensor("ref_proj", ref_proj, (B, 4, 4))
    _checks.tensor("src_projs", src_projs, (B, V, 4, 4))
    _checks.tensor("depth", depth, (B, None, H, W))
    if depth.shape[1] < 1:
        raise ValueError("depth must hold at least one hypothesis (D >= 1)")
    _checks.same([("ref_feat", ref_feat), ("src_feats", src_feats)])
    if ref_feat.dtype in _checks.HALF_DTYPES:
        if depth.dtype != torch.float32:
            raise ValueError(f"depth must be float32 with {ref_feat.dtype} features, got {depth.dtype}")
        _checks.same([("ref_feat", ref_feat), ("depth", depth)], dtype=False)
    else:
        _checks.same([("ref_feat", ref_feat), ("depth", depth)])
    _checks.same([("ref_feat", ref_feat), ("ref_proj", ref_proj), ("src_projs", src_projs)], dtype=False)


def cached_texture_bytes() -> int:
    """Device bytes held by the cost volume's cached source textures (CUDA, the texture
    sampler of the planar layout): memory outside torch's caching allocator, which memory
    reports add to its peak. 0 when none was made."""
    from aramvs.ops import _cost_volume_tex

    return _cost_volume_tex.texture_bytes()
