"""ASPFNet: the Atrous Spatial Pyramid Feature extraction Network (paper Sec. 3.3, supp. A.1).

Encoder: four Encoder Downsample Blocks (EDB). Each is a downsampling conv unit (3x3 stride 1
for EDB 1, 5x5 stride 2 for EDB 2-4), then two branches - 3x3 atrous conv (dilation 2) +
3x3 conv, and 3x3 atrous conv (dilation 3) + 3x3 conv (the notes) - concatenated and fused
by a 1x1 conv (paper) or a 3x3 conv (authors' code; ``ModelConfig.aspf_fusion``).

Decoder: four Decoder UpSample Blocks (DUB), each a deconvolution followed by a convolution
(supp. Fig. 1b). Our reading of Table 1 (whose DUB rows list inconsistent input sizes):

* DUB 1 works on EDB 4's output at 1/8 (64 -> 64 channels, Table 1's "64 x H/8 -> 64 x H/8"):
  a stride-1 deconvolution and a conv. Its output is the stage-1 feature map.
* DUB k (k = 2, 3, 4) takes the previous DUB's output, upsamples it by a stride-2
  deconvolution to the next finer resolution with that level's channel count (32, 16, 8),
  concatenates the encoder's feature map of that resolution (the skip connection, EDB 5-k)
  and fuses both with a 3x3 conv: 32 x H/4, 16 x H/2, 8 x H x W. (Table 1's "input" column
  for DUB 2 lists the skip connection's size, 32 x H/4.)

So the outputs are 64, 32, 16, 8 channels at 1/8, 1/4, 1/2, 1/1 - the four stages' features.
All conv units are conv + BatchNorm + ReLU. Pixel i of a stride-s map is centred on image
pixel s * i (see :mod:`aramvs.model.layers`), matching ``geometry.scale_intrinsics``.
"""
from __future__ import annotations

import torch
from torch import nn

from aramvs.model import fused
from aramvs.model.config import ModelConfig
from aramvs.model.layers import ConvBNReLU2d, DeconvBNReLU2d
from aramvs.runtime import runtime


class EncoderDownsampleBlock(nn.Module):
    """EDB: downsampling conv, two atrous branches (dilation 2 and 3), fusion conv.

    Args:
        in_ch, out_ch: channels.
        first: EDB 1 (3x3 stride 1) or a later block (5x5 stride 2).
        fusion_kernel: 1 (paper) or 3 (authors' code).

    Shapes:
        [B, in_ch, H, W] -> [B, out_ch, H, W] (first) or [B, out_ch, H/2, W/2].
    """

    def __init__(self, in_ch: int, out_ch: int, *, first: bool, fusion_kernel: int):
        super().__init__()
        self.down = ConvBNReLU2d(in_ch, out_ch, 3, 1) if first else ConvBNReLU2d(in_ch, out_ch, 5, 2)
        self.branch_d2 = nn.Sequential(ConvBNReLU2d(out_ch, out_ch, 3, dilation=2), ConvBNReLU2d(out_ch, out_ch, 3))
        self.branch_d3 = nn.Sequential(ConvBNReLU2d(out_ch, out_ch, 3, dilation=3), ConvBNReLU2d(out_ch, out_ch, 3))
        self.fuse = ConvBNReLU2d(2 * out_ch, out_ch, fusion_kernel)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.down(x)
        return self.fuse(torch.cat([self.branch_d2(x), self.branch_d3(x)], dim=1))


class DecoderUpsampleBlock(nn.Module):
    """DUB: deconvolution (stride 2, or 1 for DUB 1), optional skip concat, 3x3 conv.

    Args:
        in_ch: channels of the coarser input; out_ch: channels of the output (and of the
            skip connection, when there is one).
        stride: 2 (upsample x2) or 1 (DUB 1, same resolution).
        skip: whether a skip connection of ``out_ch`` channels is concatenated.
    """

    def __init__(self, in_ch: int, out_ch: int, *, stride: int, skip: bool):
        super().__init__()
        self.up = DeconvBNReLU2d(in_ch, out_ch, stride=stride)
        self.skip = skip
        self.conv = ConvBNReLU2d(2 * out_ch if skip else out_ch, out_ch, 3)

    def forward(self, x: torch.Tensor, skip: torch.Tensor | None = None) -> torch.Tensor:
        x = self.up(x)
        if self.skip:
            x = torch.cat([x, skip], dim=1)
        return self.conv(x)


class ASPFNet(nn.Module):
    """Multi-scale feature extractor of ARAI-MVSNet.

    Args:
        config: uses ``feature_channels`` (coarse to fine, (64, 32, 16, 8)) and
            ``aspf_fusion``.

    forward(images [B, 3, H, W]) -> list of 4 maps, coarse to fine:
    [B, 64, H/8, W/8], [B, 32, H/4, W/4], [B, 16, H/2, W/2], [B, 8, H, W].
    H and W must be multiples of 8.
    """

    def __init__(self, config: ModelConfig):
        super().__init__()
        c8, c4, c2, c1 = config.feature_channels
        k = 1 if config.aspf_fusion == "paper" else 3
        self.edb1 = EncoderDownsampleBlock(3, c1, first=True, fusion_kernel=k)
        self.edb2 = EncoderDownsampleBlock(c1, c2, first=False, fusion_kernel=k)
        self.edb3 = EncoderDownsampleBlock(c2, c4, first=False, fusion_kernel=k)
        self.edb4 = EncoderDownsampleBlock(c4, c8, first=False, fusion_kernel=k)
        self.dub1 = DecoderUpsampleBlock(c8, c8, stride=1, skip=False)
        self.dub2 = DecoderUpsampleBlock(c8, c4, stride=2, skip=True)
        self.dub3 = DecoderUpsampleBlock(c4, c2, stride=2, skip=True)
        self.dub4 = DecoderUpsampleBlock(c2, c1, stride=2, skip=True)

    def wants_channels_last(self, device: torch.device) -> bool:
        """Whether :meth:`forward` runs its convolutions on channels-last maps on ``device``:
        the fused inference path on the CPU, and on CUDA when the runtime setting
        ``cuda_channels_last`` asks for it."""
        if device.type == "cuda":
            return runtime().cuda_channels_last
        return device.type == "cpu" and fused.active(self.edb1.down[1])

    def forward(self, images: torch.Tensor) -> list[torch.Tensor]:
        if images.dim() != 4 or images.shape[1] != 3:
            raise ValueError(f"ASPFNet expects images [B, 3, H, W], got {list(images.shape)}")
        H, W = images.shape[-2:]
        if H % 8 or W % 8:
            raise ValueError(f"ASPFNet needs H and W divisible by 8, got {H}x{W}")
        if self.wants_channels_last(images.device):
            # oneDNN's 2D convs are ~2x faster on channels-last maps here (the outputs stay
            # channels-last: same values, other strides)
            images = images.contiguous(memory_format=torch.channels_last)
        e1 = self.edb1(images)
        e2 = self.edb2(e1)
        e3 = self.edb3(e2)
        e4 = self.edb4(e3)
        f8 = self.dub1(e4)
        f4 = self.dub2(f8, e3)
        f2 = self.dub3(f4, e2)
        f1 = self.dub4(f2, e1)
        return [f8, f4, f2, f1]
