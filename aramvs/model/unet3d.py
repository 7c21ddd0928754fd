"""Per-stage 3D U-Net for cost volume regularisation (supplement Table 2).

Layout (base b = 8, three levels, as Table 2):

* conv_0: Conv3D 3x3x3 S1, C_in -> b;  conv_1..3: Conv3D 3x3x3 S2, b -> 2b -> 4b -> 8b
  (8 -> 16 -> 32 -> 64), halving D, H and W each time.
* deconv_4..6: TransposeConv3D 3x3x3 S2 P1 OP1, back to 4b, 2b, b (32, 16, 8). Following the
  supplement's text ("the feature map is concatenated with the feature map of the same size
  in the encoder pyramid ... Then it is fed into a transposed 3D CNN"), the input of
  deconv_5 is [deconv_4 output, conv_2 output] concatenated (8b channels), of deconv_6
  [deconv_5, conv_1] (4b).
* The output [deconv_6, conv_0] (2b channels) goes through a plain Conv3D 3x3x3 to one
  channel: the cost whose softmax over D is the probability volume.

Every conv/deconv except the last is conv + BatchNorm + ReLU.

Odd or small D: stride-2 convs with padding 1 give ceil(D / 2), so D = 8 goes 8 -> 4 -> 2 ->
1 (stage 4 of Table 2) and D = 5 goes 5 -> 3 -> 2 -> 1; the transposed convs double
(1 -> 2 -> 4 -> 8), and where the encoder rounded up we crop the deconvolution's output to
the skip connection's size at the end of the axis (index 0 stays aligned with index 0, so
deconv output 2i sits on encoder index i as in the exact case). No fake planes are padded
into the cost volume, so the probabilities of the real planes are never diluted. Any D >= 1
works; H and W are handled the same way (the network checks they are multiples of 64).
"""
from __future__ import annotations

import torch
from torch import nn

from aramvs.model import fused
from aramvs.model.layers import ConvBNReLU3d, DeconvBNReLU3d, crop_like
from aramvs.runtime import runtime


class CostRegUNet3D(nn.Module):
    """3D U-Net regularising one stage's cost volume.

    Args:
        in_channels: C of the cost volume (the stage's feature channels).
        base_channels: channels of conv_0 (8 in Table 2).
        levels: number of stride-2 levels (3 in Table 2).

    forward(cost [B, C, D, H, W]) -> [B, D, H, W] regularised cost (logits over D).
    """

    def __init__(self, in_channels: int, base_channels: int = 8, levels: int = 3):
        super().__init__()
        if levels < 1:
            raise ValueError(f"levels must be >= 1, got {levels}")
        chans = [base_channels * 2 ** i for i in range(levels + 1)]
        self.conv0 = ConvBNReLU3d(in_channels, chans[0])
        self.down = nn.ModuleList(ConvBNReLU3d(chans[i], chans[i + 1], stride=2) for i in range(levels))
        # up[0] takes the bottom (chans[-1]); up[j] (j >= 1) takes [up[j-1], encoder skip].
        ups = []
        for j in range(levels):
            out_ch = chans[levels - 1 - j]
            in_ch = chans[levels] if j == 0 else 2 * chans[levels - j]
            ups.append(DeconvBNReLU3d(in_ch, out_ch))
        self.up = nn.ModuleList(ups)
        self.prob = nn.Conv3d(2 * chans[0], 1, 3, padding=1)

    def wants_channels_last(self, device: torch.device) -> bool:
        """Whether :meth:`forward` would run channels-last on ``device`` now (the fused
        inference path on the CPU; on CUDA when the runtime setting ``cuda_channels_last``
        asks for it), so a producer can write the volume that way."""
        if device.type == "cuda":
            return runtime().cuda_channels_last
        return device.type == "cpu" and fused.active(self.conv0[1])

    def forward(self, cost: torch.Tensor) -> torch.Tensor:
        if cost.dim() != 5:
            raise ValueError(f"cost volume must be [B, C, D, H, W], got {list(cost.shape)}")
        fast = fused.active(self.conv0[1])
        if self.wants_channels_last(cost.device):
            # oneDNN's 3D convs are 1.5-2x faster on channels-last volumes here (RESULTS.md)
            cost = cost.contiguous(memory_format=torch.channels_last_3d)
        feats = [self.conv0(cost)]
        for layer in self.down:
            feats.append(layer(feats[-1]))
        x = feats[-1]
        for j, layer in enumerate(self.up):
            skip = feats[-2 - j]
            x = crop_like(layer(x), skip)
            if fast and j == len(self.up) - 1:
                return fused.conv3d_one_channel([x, skip], self.prob.weight, self.prob.bias)
            x = torch.cat([x, skip], dim=1)
        return self.prob(x).squeeze(1)
