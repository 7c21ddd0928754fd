"""One stage of ARAI-MVSNet and the per-pixel hypotheses of the refining stages.

A stage turns features and per-pixel depth hypotheses into a depth map:
variance cost volume (``homography_warp_variance``) -> its own 3D U-Net -> softmax over D ->
``depth_regression`` (depth, sigma, confidence).

Hypotheses:

* stage 1: uniform over the camera range (``uniform_hypotheses``);
* stage 2: uniform over the ADRP range ([B, 2]), or, without ADRP, uniform in the per-pixel
  range of :func:`pixelwise_hypotheses` ("off");
* stages 3, 4: :func:`pixelwise_hypotheses` with the configured ADIA mode on the previous
  stage's depth and sigma, (detached and) upsampled with ``geometry.upsample_to``.
"""
from __future__ import annotations

import torch
from torch import nn

from aramvs.geometry import upsample_to
from aramvs.model.config import ModelConfig
from aramvs.model.unet3d import CostRegUNet3D
from aramvs.ops import adia_hypotheses, depth_regression, homography_warp_variance


def plane_spacing(hypotheses: torch.Tensor) -> torch.Tensor:
    """Mean plane spacing per pixel, (h_max - h_min) / (D - 1): [B, D, H, W] -> [B, H, W]."""
    D = hypotheses.shape[1]
    return (hypotheses[:, -1] - hypotheses[:, 0]) / max(D - 1, 1)


def pixelwise_hypotheses(depth: torch.Tensor, sigma: torch.Tensor, num_planes: int, *, mode: str,
                         form: str = "paper", backend: str = "auto") -> torch.Tensor:
    """Per-pixel planes in [L - min(L, sigma), L + sigma] (notes' ADIA range).

    Args:
        depth: [B, H, W] previous depth L at this stage's resolution.
        sigma: [B, H, W] its (floored) sigma.
        num_planes: D >= 2.
        mode: "zscore" / "linear" (``adia_hypotheses``) or "off" (uniform, (D - 1) steps).

    Returns:
        [B, D, H, W] increasing hypotheses.
    """
    if mode == "off":
        low = depth - torch.minimum(depth, sigma)
        high = depth + sigma
        t = torch.linspace(0, 1, num_planes, dtype=depth.dtype, device=depth.device).view(1, -1, 1, 1)
        return low.unsqueeze(1) + (high - low).unsqueeze(1) * t
    return adia_hypotheses(depth, sigma, num_planes, mode=mode, form=form, backend=backend)


def refine_hypotheses(prev: dict[str, torch.Tensor], size: tuple[int, int], num_planes: int, *,
                      mode: str, config: ModelConfig, backend: str = "auto") -> torch.Tensor:
    """Hypotheses of a refining stage from the previous stage's output.

    The previous depth, sigma and plane spacing are detached (``detach_between_stages``)
    and upsampled to ``size``; sigma is floored at ``sigma_floor`` previous plane spacings.

    Args:
        prev: previous stage's output dict ("depth", "sigma", "spacing", each [B, h, w]).
        size: (H, W) of this stage.
        mode: "zscore" | "linear" | "off".
        backend: kernel backend of the ADIA op ("auto" | "warp" | "torch").

    Returns:
        [B, num_planes, H, W].
    """
    depth, sigma, spacing = prev["depth"], prev["sigma"], prev["spacing"]
    if config.detach_between_stages:
        depth, sigma, spacing = depth.detach(), sigma.detach(), spacing.detach()
    stacked = upsample_to(torch.stack([depth, sigma, spacing], dim=1), size)
    depth, sigma, spacing = stacked.unbind(1)
    sigma = torch.maximum(sigma, config.sigma_floor * spacing)
    return pixelwise_hypotheses(depth, sigma, num_planes, mode=mode, form=config.adia_form,
                                backend=backend)


class DepthStage(nn.Module):
    """Cost volume, 3D U-Net, softmax and regression of one stage.

    Args:
        in_channels: feature channels of this stage.
        config: uses ``unet_base_channels``, ``unet_levels``, ``sigma_scale``.
        backend: kernel backend of the stage's ops ("auto" | "warp" | "torch"); the
            ``backend`` attribute may be changed later (it is not part of the state dict).

    forward(ref_feat [B, C, H, W], src_feats [B, V, C, H, W], ref_proj [B, 4, 4],
    src_projs [B, V, 4, 4], hypotheses [B, D, H, W]) -> dict with
        "depth", "sigma", "confidence": [B, H, W];
        "hyp_min", "hyp_max": [B, H, W] first and last hypothesis (range summary);
        "spacing": [B, H, W] mean plane spacing (sets the next stage's sigma floor).
    """

    def __init__(self, in_channels: int, config: ModelConfig, *, backend: str = "auto"):
        super().__init__()
        self.regularise = CostRegUNet3D(in_channels, config.unet_base_channels, config.unet_levels)
        self.sigma_scale = config.sigma_scale
        self.backend = backend

    def forward(self, ref_feat, src_feats, ref_proj, src_projs, hypotheses) -> dict[str, torch.Tensor]:
        # Under autocast the features arrive in bf16/fp16: the cost volume reads them as they
        # are, computes in the hypotheses' float32 and hands the U-Net a volume of their type
        # (what autocast would have cast a float32 volume to). Other features go to the
        # hypotheses' dtype.
        if ref_feat.dtype not in (torch.bfloat16, torch.float16) or hypotheses.dtype != torch.float32:
            ref_feat = ref_feat.to(hypotheses.dtype)
            src_feats = src_feats.to(hypotheses.dtype)
        # the fused U-Net runs channels-last on the CPU: have the kernel write it so
        cl = isinstance(self.regularise, CostRegUNet3D) and self.regularise.wants_channels_last(ref_feat.device)
        cost = homography_warp_variance(ref_feat, src_feats, ref_proj, src_projs, hypotheses,
                                        backend=self.backend, channels_last=cl)
        prob = torch.softmax(self.regularise(cost).to(hypotheses.dtype), dim=1)
        depth, sigma, conf = depth_regression(prob, hypotheses, sigma_scale=self.sigma_scale,
                                              backend=self.backend)
        return {
            "depth": depth,
            "sigma": sigma,
            "confidence": conf,
            "hyp_min": hypotheses[:, 0],
            "hyp_max": hypotheses[:, -1],
            "spacing": plane_spacing(hypotheses),
        }
