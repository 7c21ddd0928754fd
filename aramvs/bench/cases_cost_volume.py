"""Input cases for the cost-volume op, shared by the parity tests and the benchmarks.

Cameras are a DTU-like arc looking at the origin from ~600 units, so sources see the
reference only partly near the image borders; depths are uniform planes (stages 1-2) or
per-pixel hypotheses around a bumpy surface (stages 3-4).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from aramvs.geometry import look_at


@dataclass(frozen=True)
class CostVolumeCase:
    name: str
    B: int
    V: int
    C: int
    D: int
    H: int
    W: int
    per_pixel: bool  # per-pixel hypotheses (stages 3-4) or fronto-parallel planes


def _stages(prefix, H, W, V, planes, channels=(64, 32, 16, 8)):
    out = []
    for k, (s, D, C) in enumerate(zip((8, 4, 2, 1), planes, channels)):
        out.append(CostVolumeCase(f"{prefix}-stage{k + 1}", 1, V, C, D, H // s, W // s, per_pixel=k >= 2))
    return out


# The paper's DTU test setting (1280x960, 1 ref + 6 sources, planes [16, 64, 16, 8]) and its
# training setting (640x512, 2 sources, planes [16, 48, 16, 8]).
DTU_TEST = _stages("dtu", 960, 1280, 6, (16, 64, 16, 8))
TRAIN = _stages("train", 512, 640, 2, (16, 48, 16, 8))
CASES = {c.name: c for c in DTU_TEST + TRAIN}


def ring_cameras(B: int, V: int, H: int, W: int, *, dtype=torch.float32, device="cpu", radius=600.0,
                 arc_deg=10.0, generator: torch.Generator | None = None):
    """Reference + V source projections on an arc around the origin, at feature size H x W.

    Returns:
        ref_proj [B, 4, 4], src_projs [B, V, 4, 4].
    """
    f = 1.1 * W
    K = torch.tensor([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]], dtype=torch.float64)
    K4 = torch.eye(4, dtype=torch.float64)
    K4[:3, :3] = K
    refs, srcs = [], []
    for b in range(B):
        jitter = 0.0 if generator is None else float(torch.rand((), generator=generator, dtype=torch.float64)) * 2
        Ps = []
        for i in range(V + 1):
            a = math.radians((i - V / 2) * arc_deg + jitter)
            el = math.radians(3.0 * ((i % 3) - 1))
            c = (radius * math.sin(a) * math.cos(el), radius * math.sin(el), -radius * math.cos(a) * math.cos(el))
            E = torch.from_numpy(look_at(c, (0.0, 0.0, 0.0), up=(0.0, -1.0, 0.0)))  # world -y is up
            Ps.append(K4 @ E)
        # reference is the middle camera so sources lie on both sides
        mid = V // 2
        order = [mid] + [i for i in range(V + 1) if i != mid]
        Ps = torch.stack([Ps[i] for i in order])
        refs.append(Ps[0])
        srcs.append(Ps[1:])
    return torch.stack(refs).to(dtype).to(device), torch.stack(srcs).to(dtype).to(device)


def make_inputs(case: CostVolumeCase, *, device="cpu", dtype=torch.float32, seed=0, requires_grad=False):
    """Random features, ring cameras and hypotheses for ``case``.

    ``dtype`` bfloat16 or float16: features of that type (autocast's) with float32 cameras
    and hypotheses, the same values as the float32 case rounded once.

    Returns:
        dict(ref_feat, src_feats, ref_proj, src_projs, depth).
    """
    if dtype in (torch.bfloat16, torch.float16):
        out = make_inputs(case, device=device, dtype=torch.float32, seed=seed)
        for k in ("ref_feat", "src_feats"):
            out[k] = out[k].to(dtype)
        if requires_grad:
            for k in ("ref_feat", "src_feats", "depth"):
                out[k].requires_grad_(True)
        return out
    g = torch.Generator().manual_seed(seed)
    B, V, C, D, H, W = case.B, case.V, case.C, case.D, case.H, case.W
    ref_proj, src_projs = ring_cameras(B, V, H, W, dtype=dtype, device=device, generator=g)
    ref = torch.randn(B, C, H, W, generator=g, dtype=dtype)
    src = torch.randn(B, V, C, H, W, generator=g, dtype=dtype)
    if case.per_pixel:
        yy, xx = torch.meshgrid(torch.linspace(0, 1, H, dtype=torch.float64), torch.linspace(0, 1, W, dtype=torch.float64), indexing="ij")
        surf = 600.0 + 60.0 * torch.sin(6 * xx) * torch.cos(4 * yy)
        off = torch.linspace(-8.0, 8.0, D, dtype=torch.float64).view(1, D, 1, 1)
        jitter = 0.3 * torch.rand(B, D, H, W, generator=g, dtype=torch.float64)
        depth = (surf + off + jitter).to(dtype)
    else:
        planes = torch.linspace(425.0, 935.0, D, dtype=torch.float64)
        depth = planes.view(1, D, 1, 1).expand(B, D, H, W).to(dtype).contiguous()
        depth = depth + 0.5 * torch.rand(B, D, 1, 1, generator=g, dtype=torch.float64).to(dtype)
    out = dict(ref_feat=ref, src_feats=src, ref_proj=ref_proj, src_projs=src_projs, depth=depth)
    out = {k: v.to(device) for k, v in out.items()}
    if requires_grad:
        for k in ("ref_feat", "src_feats", "depth"):
            out[k].requires_grad_(True)
    return out
