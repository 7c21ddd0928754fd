"""Fused conv units for inference: BatchNorm folded into the conv, oneDNN picked directly.

Used only where nothing can tell the difference but the clock: gradients off
(``torch.no_grad`` / ``torch.inference_mode``) and the BatchNorm in eval mode (running
statistics). Training, and eval with gradients (adaptation with frozen BatchNorm), run
the plain ``nn.Sequential`` of conv + BatchNorm + ReLU exactly as before.

What it does differently (all measured on the 2-core CPU, bench/RESULTS.md "CPU inference
profile, 2026-12-17"):

* BatchNorm is folded into the conv's weight and bias (one pass over the activations less);
  the folded weights are cached on the conv and recomputed as soon as a parameter or
  statistic is replaced or written in place (``load_state_dict``, an optimizer step), see
  :func:`_folded`.
* Convs on float32 CPU tensors call oneDNN directly, with the ReLU fused into the conv
  (``torch.ops.mkldnn._convolution_pointwise`` / ``_convolution_transpose_pointwise``, the
  ops torch.compile's CPU backend emits): torch's backend heuristic sends batch-1 volumes
  with B * C * D * H <= 20480 to its slow ``slow_conv3d`` / ``slow_conv_transpose3d`` (4-5x
  slower here) and has no fused ReLU. Where those ops are missing (another torch build) or
  for other dtypes and devices the folded conv runs through ``torch.nn.functional``.
* The U-Net's last conv (one output channel) runs as 2D convs over the depth slices
  (:func:`conv3d_one_channel`), which also spares the concatenation before it.

:func:`disabled` turns all of it off for a while (A/B runs, tests).
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator, Sequence

import torch
import torch.nn.functional as F
from torch import nn

_ENABLED = [True]


def _mkldnn_op(name: str):
    try:
        return getattr(torch.ops.mkldnn, name)
    except (AttributeError, RuntimeError):
        return None


_CONV = _mkldnn_op("_convolution_pointwise")
_DECONV = _mkldnn_op("_convolution_transpose_pointwise")


@contextmanager
def disabled() -> Iterator[None]:
    """Run the plain (unfused) modules inside the block, whatever the grad mode."""
    old = _ENABLED[0]
    _ENABLED[0] = False
    try:
        yield
    finally:
        _ENABLED[0] = old


def active(bn: nn.Module) -> bool:
    """Whether the fused path may replace conv + ``bn`` (+ ReLU) now.

    True when fusion is enabled, gradients are off and ``bn`` normalises with its running
    statistics (eval mode, statistics tracked).
    """
    return (_ENABLED[0] and not torch.is_grad_enabled() and not bn.training
            and bn.running_mean is not None and bn.running_var is not None)


def fold_bn(weight: torch.Tensor, bn: nn.Module, *, transposed: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Conv weight and bias with an eval-mode BatchNorm folded in.

    bn(conv(x, weight)) == conv(x, w) + b (up to rounding) for a conv without bias.

    Args:
        weight: conv weight, [C_out, C_in, *k] (or [C_in, C_out, *k] when ``transposed``).
        bn: the BatchNorm after the conv (C_out features; affine or not).
        transposed: weight of a transposed conv (output channels on dim 1).

    Returns:
        (w, b): w of ``weight``'s shape, b [C_out].
    """
    scale = torch.rsqrt(bn.running_var + bn.eps)
    if bn.weight is not None:
        scale = scale * bn.weight
    shift = -bn.running_mean * scale
    if bn.bias is not None:
        shift = shift + bn.bias
    shape = [1] * weight.dim()
    shape[1 if transposed else 0] = -1
    return weight * scale.to(weight.dtype).view(shape), shift.to(weight.dtype)


def _folded(conv: nn.Module, bn: nn.Module, transposed: bool, memory_format: torch.memory_format):
    """:func:`fold_bn` of ``conv`` and ``bn``, cached on ``conv`` until one of the five
    tensors (conv weight, BatchNorm weight, bias and running statistics) is replaced or
    changed in place (storage pointer and version counter; a write through ``.data``
    bypasses the counter, which nothing in aramvs does; tensors made under inference_mode
    have no counter and are folded afresh at every call). The weight comes in the memory
    format the oneDNN op would otherwise convert it to on every call."""
    tensors = [t for t in (conv.weight, bn.weight, bn.bias, bn.running_mean, bn.running_var) if t is not None]
    if any(t.is_inference() for t in tensors):  # no version counter (made under inference_mode)
        w, b = fold_bn(conv.weight, bn, transposed=transposed)
        return w.contiguous(memory_format=memory_format), b
    key = tuple((t.data_ptr(), t._version) for t in tensors) + (memory_format,)
    hit = getattr(conv, "_aramvs_folded", None)
    if hit is not None and hit[0] == key:
        return hit[1], hit[2]
    w, b = fold_bn(conv.weight, bn, transposed=transposed)
    w = w.contiguous(memory_format=memory_format)
    conv._aramvs_folded = (key, w, b)
    return w, b


def _onednn(x: torch.Tensor) -> bool:
    return (_CONV is not None and _DECONV is not None and x.device.type == "cpu" and x.dtype == torch.float32
            and torch.backends.mkldnn.is_available() and torch.backends.mkldnn.enabled)


def conv_bn_relu(x: torch.Tensor, conv: nn.Module, bn: nn.Module, relu: bool = True) -> torch.Tensor:
    """relu(bn(conv(x))) with the BatchNorm folded; conv is an ``nn.Conv{2,3}d`` or
    ``nn.ConvTranspose{2,3}d`` (no bias), bn in eval mode.

    Shapes as the conv: [B, C_in, *S] -> [B, C_out, *S'] (on the oneDNN path the output
    keeps the memory format of ``x``: channels-last in, channels-last out).
    """
    transposed = isinstance(conv, (nn.ConvTranspose2d, nn.ConvTranspose3d))
    fmt = torch.contiguous_format
    if x.dim() == 4 and x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous():
        fmt = torch.channels_last
    elif x.dim() == 5 and x.is_contiguous(memory_format=torch.channels_last_3d) and not x.is_contiguous():
        fmt = torch.channels_last_3d
    w, b = _folded(conv, bn, transposed, fmt)
    if _onednn(x) and isinstance(conv.padding, tuple):
        attr = "relu" if relu else "none"
        if transposed:
            return _DECONV(x, w, b, list(conv.padding), list(conv.output_padding), list(conv.stride),
                           list(conv.dilation), conv.groups, attr, [], "")
        return _CONV(x, w, b, list(conv.padding), list(conv.stride), list(conv.dilation), conv.groups,
                     attr, [], "")
    if transposed:
        fn = F.conv_transpose3d if x.dim() == 5 else F.conv_transpose2d
        y = fn(x, w, b, conv.stride, conv.padding, conv.output_padding, conv.groups, conv.dilation)
    else:
        y = conv._conv_forward(x, w, b)
    return F.relu_(y) if relu else y


def conv3d_one_channel(parts: Sequence[torch.Tensor], weight: torch.Tensor,
                       bias: torch.Tensor | None) -> torch.Tensor:
    """The 3x3x3 conv (stride 1, padding 1) of ``torch.cat(parts, 1)`` to one channel.

    Computed as one 2D conv per part over the depth slices (the three depth taps become
    three output channels, summed with a shift of one slice): oneDNN's 3D conv with a
    single output channel is slow, and no concatenated copy is made. With channels-last-3d
    parts the per-slice view is free.

    Args:
        parts: tensors [B, C_i, D, H, W] (concatenated along channels, in this order).
        weight: [1, sum C_i, 3, 3, 3]; bias: [1] or None.

    Returns:
        [B, D, H, W].
    """
    B, _, D, H, W = parts[0].shape
    y = None
    c0 = 0
    for p in parts:
        C = p.shape[1]
        w2 = weight[0, c0:c0 + C].transpose(0, 1)  # [3 (depth tap), C, 3, 3]
        c0 += C
        slices = p.transpose(1, 2).reshape(B * D, C, H, W)
        if _onednn(slices):
            out = _CONV(slices, w2, None, [1, 1], [1, 1], [1, 1], 1, "none", [], "")
        else:
            out = F.conv2d(slices, w2, None, 1, 1)
        y = out if y is None else y.add_(out)
    y = y.reshape(B, D, 3, H, W)
    res = y[:, :, 1].clone()
    if bias is not None:
        res += bias
    res[:, 1:] += y[:, :-1, 0]   # tap 0 looks at slice d - 1
    res[:, :-1] += y[:, 1:, 2]   # tap 2 looks at slice d + 1
    return res
