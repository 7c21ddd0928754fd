"""Warp glue of fusion: the tiled launch and the ``aramvs::fusion_consistency`` custom op.

The op is registered with ``torch.library.custom_op`` and a fake registration, so it traces;
it has no autograd (fusion is not differentiable). Its signature is that of the torch twin
``_fusion_torch.fusion_consistency``; inputs arrive checked and contiguous from
:func:`aramvs.ops.fuse_depth_maps`.
"""
from __future__ import annotations

import torch

from aramvs.ops._backend import direct_call

# Fewer image rows than this per CPU tile are not worth a thread of their own.
MIN_TILE_ROWS = 16


def fusion_consistency(depth, conf, K, Kinv, rel, rel_inv, cam_to_world, sources, n0: int, n1: int, **params):
    """Per-pixel flags [M, H, W] and points [M, H, W, 3] of references [n0, n1) (Warp)."""
    if direct_call():  # no gradients flow through fusion; only torch.compile needs the op
        return _launch_consistency(depth, conf, K, Kinv, rel, rel_inv, cam_to_world, sources, n0, n1, **params)
    return torch.ops.aramvs.fusion_consistency(depth, conf, K, Kinv, rel, rel_inv, cam_to_world, sources, n0, n1,
                                               **params)


def _launch_consistency(depth, conf, K, Kinv, rel, rel_inv, cam_to_world, sources, n0, n1, **p):
    from aramvs.kernels import _launch
    from aramvs.kernels import fusion as k

    N, H, W = depth.shape
    M = n1 - n0
    dt = depth.dtype
    flags = torch.empty(M, H, W, dtype=torch.uint8, device=depth.device)
    points = torch.empty(M, H, W, 3, dtype=dt, device=depth.device)
    arrays = [_launch.view(t) for t in (depth, conf, K, Kinv, rel, rel_inv, cam_to_world, sources)]
    outs = [_launch.view(flags), _launch.view(points)]
    sc = [_launch.scalar(p[name], dt) for name in ("conf_threshold", "reproj_error_px", "rel_depth_error")]
    dyn = [_launch.scalar(p[name], dt) for name in ("dist_base", "rel_diff_base")]

    def tile(_i, lo, hi):
        _launch.launch(
            k.fusion_consistency, (hi - lo, W),
            arrays + [n0, lo, p["mode"], p["min_views"], *sc, p["level_lo"], p["level_hi"], *dyn, p["average"]],
            like=depth, outputs=outs,
        )

    _launch.run_tiles(tile, M * H, like=depth, min_tile=MIN_TILE_ROWS)
    return flags, points


@torch.library.custom_op("aramvs::fusion_consistency", mutates_args=())
def _fusion_consistency_op(
    depth: torch.Tensor, conf: torch.Tensor, K: torch.Tensor, Kinv: torch.Tensor, rel: torch.Tensor,
    rel_inv: torch.Tensor, cam_to_world: torch.Tensor, sources: torch.Tensor, n0: int, n1: int,
    mode: int, min_views: int, conf_threshold: float, reproj_error_px: float, rel_depth_error: float,
    level_lo: int, level_hi: int, dist_base: float, rel_diff_base: float, average: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    return _launch_consistency(
        depth, conf, K, Kinv, rel, rel_inv, cam_to_world, sources, n0, n1, mode=mode, min_views=min_views,
        conf_threshold=conf_threshold, reproj_error_px=reproj_error_px, rel_depth_error=rel_depth_error,
        level_lo=level_lo, level_hi=level_hi, dist_base=dist_base, rel_diff_base=rel_diff_base, average=average,
    )


@_fusion_consistency_op.register_fake
def _(depth, conf, K, Kinv, rel, rel_inv, cam_to_world, sources, n0, n1, *args, **kwargs):
    _, H, W = depth.shape
    M = n1 - n0
    return depth.new_empty(M, H, W, dtype=torch.uint8), depth.new_empty(M, H, W, 3)
