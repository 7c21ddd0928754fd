"""ADRP: Adaptive Depth Range Prediction with the Scalar Calculation Network (paper Sec. 3.4).

Stage 2 replaces the camera's fixed range by one range per image (paper Eq. 1-3):

    d_min = L1(x_min) + alpha * sigma(x_min),   d_max = L1(x_max) + beta * sigma(x_max)

with L1 the stage-1 depth, sigma its standard deviation (``depth_regression``'s sigma, i.e.
times ``ModelConfig.sigma_scale``), x_min / x_max the pixels of the smallest / largest
stage-1 depth, and (alpha, beta) the SCN's two outputs normalised by (|alpha| + |beta| + eps)
(the notes), so each lies in [-1, 1]. There is no loss on alpha and beta: the SCN learns
only through the stage-2 depth loss (the range sets stage 2's planes, which enter the depth
regression and the cost volume differentiably).

The range is then guarded (:func:`guard_range`): kept inside the camera range
``depth_range``, at least ``adrp_min_width`` stage-1 intervals wide (so d_min < d_max), and
replaced by the camera range if it is not finite.

SCN (resolution independent, our design after the notes' layout): input = [normalised
stage-1 depth, reference RGB] (4 channels) at the image resolution / ``scn_input_stride``
or resized to ``scn_input_size``; two 3x3 conv units (4 -> 32), a stride-2 conv unit (-> 16),
two 1x1 convs with a residual connection, a stride-2 conv unit (-> 8); the features x and
the depth are adaptively max-pooled to the fixed grid ``scn_pool_size`` (32 x 40) and
combined as pool(x) * pool(L) + pool(L) (paper Eq. 3); FC(8 * 32 * 40 -> 16) + ReLU;
FC(16 -> 2). Adaptive pooling fixes the FC size for every input resolution.

Depth normalisation: the SCN sees (L1 - depth_min) / (depth_max - depth_min), the stage-1
depth mapped by the camera range to [0, 1], so its input (and its output, which is relative
to sigma) does not depend on the scene's units or scale.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from aramvs.geometry import upsample_to
from aramvs.model import fused
from aramvs.model.config import ModelConfig
from aramvs.model.layers import ConvBNReLU2d

#: Initial bias of the SCN's last layer: (alpha, beta) = (-1, 1), i.e. normalised (-0.5, 0.5),
#: so an untrained SCN widens the stage-1 extent by half a sigma at each end.
INITIAL_ALPHA_BETA = (-1.0, 1.0)


class ScalarCalculationNetwork(nn.Module):
    """SCN: (reference image, normalised stage-1 depth) -> raw (alpha, beta).

    forward(image [B, 3, H, W], depth [B, 1, H, W]) -> [B, 2] (not normalised).
    """

    def __init__(self, config: ModelConfig):
        super().__init__()
        c1, c2, c3 = config.scn_channels
        gh, gw = config.scn_pool_size
        self.stem = nn.Sequential(ConvBNReLU2d(4, c1, 3), ConvBNReLU2d(c1, c1, 3))
        self.down1 = ConvBNReLU2d(c1, c2, 3, stride=2)
        self.res = nn.Sequential(ConvBNReLU2d(c2, c2, 1), nn.Conv2d(c2, c2, 1, bias=False), nn.BatchNorm2d(c2))
        self.down2 = ConvBNReLU2d(c2, c3, 3, stride=2)
        self.pool = nn.AdaptiveMaxPool2d((gh, gw))
        self.fc = nn.Sequential(nn.Linear(c3 * gh * gw, config.scn_hidden), nn.ReLU(inplace=True),
                                nn.Linear(config.scn_hidden, 2))
        last = self.fc[-1]
        nn.init.normal_(last.weight, std=1e-2)
        with torch.no_grad():
            last.bias.copy_(torch.tensor(INITIAL_ALPHA_BETA))

    def forward(self, image: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        x = torch.cat([depth, image], dim=1)
        if fused.active(self.stem[0][1]) and x.device.type == "cpu":
            x = x.contiguous(memory_format=torch.channels_last)  # faster oneDNN convs (fused.py)
        x = self.stem(x)
        x = self.down1(x)
        x = F.relu(x + self.res(x))
        x = self.down2(x)
        pd = self.pool(depth)
        x = self.pool(x) * pd + pd
        return self.fc(x.flatten(1))


def guard_range(d_min: torch.Tensor, d_max: torch.Tensor, depth_range: torch.Tensor,
                min_width: torch.Tensor) -> torch.Tensor:
    """Make per-image ranges valid: inside ``depth_range``, at least ``min_width`` wide.

    Args:
        d_min, d_max: [B] proposed bounds (may be unordered, outside, or non-finite).
        depth_range: [B, 2] camera range (min < max).
        min_width: [B] minimum width (> 0); capped at the camera range's width.

    Returns:
        [B, 2] (d_min, d_max) with depth_range[:, 0] <= d_min < d_max <= depth_range[:, 1].
        Bounds strictly inside their clamp intervals keep their gradient; a range narrower
        than ``min_width`` is widened symmetrically about its (clamped) centre; a
        non-finite proposal falls back to the camera range.
    """
    lo, hi = depth_range[:, 0], depth_range[:, 1]
    w = torch.minimum(min_width.to(lo.dtype), hi - lo)
    bad = ~(torch.isfinite(d_min) & torch.isfinite(d_max))
    d_min = torch.where(bad, lo, d_min)
    d_max = torch.where(bad, hi, d_max)
    d_min = torch.clamp(d_min, lo, hi - w)
    d_max = torch.clamp(d_max, lo + w, hi)
    narrow = (d_max - d_min) < w
    centre = torch.clamp(0.5 * (d_min + d_max), lo + 0.5 * w, hi - 0.5 * w)
    d_min = torch.where(narrow, centre - 0.5 * w, d_min)
    d_max = torch.where(narrow, centre + 0.5 * w, d_max)
    return torch.stack([torch.maximum(d_min, lo), torch.minimum(d_max, hi)], dim=1)


class ADRP(nn.Module):
    """Stage-2 range from the stage-1 result (paper Eq. 1-3, notes), guarded.

    Args:
        config: uses the ``scn_*`` and ``adrp_*`` fields and ``num_planes[0]``.

    forward(image, depth, sigma, depth_range) with
        image: [B, 3, H, W] reference RGB in [0, 1];
        depth, sigma: [B, h, w] stage-1 depth and sigma;
        depth_range: [B, 2] camera range.
    Returns a dict: "range" [B, 2] guarded (d_min, d_max); "alpha_beta" [B, 2] normalised
    scalars; "extent" [B, 2] the stage-1 depths at x_min and x_max.
    """

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.scn = ScalarCalculationNetwork(config)
        self.eps = config.adrp_eps
        self.min_width = config.adrp_min_width
        self.stage1_planes = config.num_planes[0]
        self.input_size = config.scn_input_size
        self.input_stride = config.scn_input_stride

    def forward(self, image: torch.Tensor, depth: torch.Tensor, sigma: torch.Tensor,
                depth_range: torch.Tensor) -> dict[str, torch.Tensor]:
        B, _, H, W = image.shape
        lo, hi = depth_range[:, 0], depth_range[:, 1]
        norm = (depth - lo.view(B, 1, 1)) / (hi - lo).view(B, 1, 1)
        size = self.input_size or (max(H // self.input_stride, 1), max(W // self.input_stride, 1))
        img = image if (H, W) == tuple(size) else F.interpolate(
            image, size=size, mode="bilinear", align_corners=False, antialias=True)
        raw = self.scn(img, _resize_depth(norm.unsqueeze(1), size))
        ab = raw / (raw.abs().sum(dim=1, keepdim=True) + self.eps)

        flat_d = depth.reshape(B, -1)
        flat_s = sigma.reshape(B, -1)
        i_min = flat_d.argmin(dim=1, keepdim=True)
        i_max = flat_d.argmax(dim=1, keepdim=True)
        l_min = flat_d.gather(1, i_min).squeeze(1)
        l_max = flat_d.gather(1, i_max).squeeze(1)
        d_min = l_min + ab[:, 0] * flat_s.gather(1, i_min).squeeze(1)
        d_max = l_max + ab[:, 1] * flat_s.gather(1, i_max).squeeze(1)
        width = self.min_width * (hi - lo) / (self.stage1_planes - 1)
        rng = guard_range(d_min, d_max, depth_range, width)
        return {"range": rng, "alpha_beta": ab, "extent": torch.stack([l_min, l_max], dim=1)}


def _resize_depth(depth: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Depth [B, 1, h, w] onto the SCN's input grid: exact pixel-centre upsampling when the
    size is an integer multiple (the usual case), plain bilinear resizing otherwise."""
    h, w = depth.shape[-2:]
    Ho, Wo = size
    if (Ho, Wo) == (h, w):
        return depth
    if Ho % h == 0 and Wo % w == 0:
        return upsample_to(depth, (Ho, Wo))
    return F.interpolate(depth, size=size, mode="bilinear", align_corners=False)
