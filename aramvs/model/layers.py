"""Conv units shared by the network parts: conv + BatchNorm + ReLU, 2D and 3D.

Every convolution uses odd kernels with "same" padding ((k - 1) / 2 * dilation), so a
stride-s layer puts output pixel i on input pixel s * i: the pixel-centre convention of
:mod:`aramvs.geometry` (``scale_intrinsics``) holds for every feature map.
"""
from __future__ import annotations

import torch
from torch import nn

from aramvs.model import fused


class _ConvBNReLU(nn.Sequential):
    """conv, BatchNorm, ReLU; with gradients off and frozen BatchNorm the three run as one
    folded conv (:mod:`aramvs.model.fused`), the same function up to rounding."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if fused.active(self[1]):
            return fused.conv_bn_relu(x, self[0], self[1])
        return super().forward(x)


class ConvBNReLU2d(_ConvBNReLU):
    """Conv2d (no bias) + BatchNorm2d + ReLU; [B, C_in, H, W] -> [B, C_out, H/s, W/s]."""

    def __init__(self, in_ch: int, out_ch: int, kernel: int = 3, stride: int = 1, dilation: int = 1):
        pad = (kernel - 1) // 2 * dilation
        super().__init__(
            nn.Conv2d(in_ch, out_ch, kernel, stride=stride, padding=pad, dilation=dilation, bias=False),
            nn.BatchNorm2d(out_ch),
            nn.ReLU(inplace=True),
        )


class DeconvBNReLU2d(_ConvBNReLU):
    """ConvTranspose2d (3x3) + BatchNorm2d + ReLU.

    With stride 2 (padding 1, output padding 1) the output is exactly twice the input and
    output pixel 2i sits on input pixel i; with stride 1 it keeps the size.
    """

    def __init__(self, in_ch: int, out_ch: int, stride: int = 2):
        super().__init__(
            nn.ConvTranspose2d(in_ch, out_ch, 3, stride=stride, padding=1, output_padding=stride - 1,
                               bias=False),
            nn.BatchNorm2d(out_ch),
            nn.ReLU(inplace=True),
        )


class ConvBNReLU3d(_ConvBNReLU):
    """Conv3d 3x3x3 (no bias) + BatchNorm3d + ReLU over [B, C, D, H, W]."""

    def __init__(self, in_ch: int, out_ch: int, stride: int = 1):
        super().__init__(
            nn.Conv3d(in_ch, out_ch, 3, stride=stride, padding=1, bias=False),
            nn.BatchNorm3d(out_ch),
            nn.ReLU(inplace=True),
        )


class DeconvBNReLU3d(_ConvBNReLU):
    """ConvTranspose3d 3x3x3, stride 2, padding 1, output padding 1 + BatchNorm3d + ReLU.

    Doubles D, H and W exactly (Table 2's "TransposeConv3D, S2, P1, OP1").
    """

    def __init__(self, in_ch: int, out_ch: int):
        super().__init__(
            nn.ConvTranspose3d(in_ch, out_ch, 3, stride=2, padding=1, output_padding=1, bias=False),
            nn.BatchNorm3d(out_ch),
            nn.ReLU(inplace=True),
        )


def crop_like(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Crop the trailing spatial dims of ``x`` to those of ``ref`` (keeps index 0 aligned).

    Used after stride-2 transposed convolutions whose output (2n) exceeds the skip
    connection's size (2n - 1) when the encoder halved an odd size (ceil).
    """
    slices = [slice(None), slice(None)] + [slice(0, s) for s in ref.shape[2:]]
    return x[tuple(slices)]
