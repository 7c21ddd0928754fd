"""The fused inference path (aramvs.model.fused): BatchNorm folding, oneDNN convs, the
one-channel conv over depth slices, and when the path is (not) taken."""
from __future__ import annotations

import pytest
import torch
from torch import nn

from aramvs.model import ARAIMVSNet, ASPFNet, CostRegUNet3D, ModelConfig, fused
from aramvs.runtime import override
from aramvs.model.layers import ConvBNReLU2d, ConvBNReLU3d, DeconvBNReLU2d, DeconvBNReLU3d
from _model_scenes import TINY, plane_scene


def _randomise_bn(module: nn.Module, seed: int = 0) -> nn.Module:
    """Non-trivial running statistics and affine parameters in every BatchNorm."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in module.modules():
            if isinstance(m, nn.modules.batchnorm._BatchNorm):
                n = m.num_features
                m.running_mean.copy_(torch.rand(n, generator=g) - 0.5)
                m.running_var.copy_(torch.rand(n, generator=g) + 0.5)
                m.weight.copy_(torch.rand(n, generator=g) + 0.5)
                m.bias.copy_(torch.rand(n, generator=g) - 0.5)
    return module


UNITS = [
    (lambda: ConvBNReLU2d(3, 5, 3, stride=2), (2, 3, 12, 16)),
    (lambda: ConvBNReLU2d(4, 6, 3, dilation=2), (1, 4, 10, 9)),
    (lambda: DeconvBNReLU2d(6, 4), (2, 6, 5, 7)),
    (lambda: ConvBNReLU3d(4, 8, stride=2), (1, 4, 5, 8, 9)),
    (lambda: DeconvBNReLU3d(8, 4), (1, 8, 3, 4, 5)),
]


@pytest.mark.parametrize("make, shape", UNITS, ids=["conv2d", "conv2d-dilated", "deconv2d", "conv3d", "deconv3d"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("channels_last", [False, True])
def test_folded_unit_equals_conv_bn_relu(make, shape, dtype, channels_last):
    torch.manual_seed(0)
    unit = _randomise_bn(make()).to(dtype).eval()
    x = torch.randn(shape, dtype=dtype)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last if x.dim() == 4 else torch.channels_last_3d)
    with torch.no_grad():
        with fused.disabled():
            want = unit(x)
        assert fused.active(unit[1])
        got = unit(x)
    tol = dict(rtol=1e-5, atol=1e-5) if dtype == torch.float32 else dict(rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(got, want, **tol)


def test_fold_bn_matches_batchnorm_of_conv():
    torch.manual_seed(1)
    conv, bn = nn.Conv3d(3, 4, 3, padding=1, bias=False), _randomise_bn(nn.BatchNorm3d(4)).eval()
    x = torch.randn(2, 3, 4, 5, 6, dtype=torch.float64)
    conv, bn = conv.double(), bn.double()
    w, b = fused.fold_bn(conv.weight, bn)
    torch.testing.assert_close(nn.functional.conv3d(x, w, b, padding=1), bn(conv(x)), rtol=1e-12, atol=1e-12)
    tconv = nn.ConvTranspose2d(3, 4, 3, stride=2, padding=1, output_padding=1, bias=False).double()
    bn2 = _randomise_bn(nn.BatchNorm2d(4)).double().eval()
    w, b = fused.fold_bn(tconv.weight, bn2, transposed=True)
    x = torch.randn(1, 3, 4, 5, dtype=torch.float64)
    torch.testing.assert_close(nn.functional.conv_transpose2d(x, w, b, 2, 1, 1), bn2(tconv(x)),
                               rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("sizes", [(4,), (3, 5)])
def test_conv3d_one_channel_equals_conv_of_concatenation(sizes):
    g = torch.Generator().manual_seed(2)
    parts = [torch.randn(2, c, 4, 6, 7, generator=g).contiguous(memory_format=torch.channels_last_3d) for c in sizes]
    w = torch.randn(1, sum(sizes), 3, 3, 3, generator=g)
    b = torch.randn(1, generator=g)
    want = nn.functional.conv3d(torch.cat(parts, 1), w, b, padding=1).squeeze(1)
    got = fused.conv3d_one_channel(parts, w, b)
    assert got.shape == (2, 4, 6, 7)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


def test_path_taken_only_without_gradients_and_frozen_statistics():
    bn = nn.BatchNorm2d(3)
    with torch.no_grad():
        assert not fused.active(bn)  # training mode: batch statistics
        bn.eval()
        assert fused.active(bn)
        with fused.disabled():
            assert not fused.active(bn)
        assert fused.active(bn)
    assert not fused.active(bn)  # gradients on (e.g. adaptation with frozen BatchNorm)
    with torch.inference_mode():
        assert fused.active(bn)
    assert not fused.active(nn.BatchNorm2d(3, track_running_stats=False).eval())


def test_training_mode_is_untouched():
    """Train mode runs the plain modules: outputs and gradients equal fused.disabled() exactly."""
    torch.manual_seed(3)
    unit = ConvBNReLU3d(2, 3)
    x = torch.randn(2, 2, 3, 4, 5)
    out = unit(x)
    out.sum().backward()
    g = unit[0].weight.grad.clone()
    unit.zero_grad()
    torch.manual_seed(3)
    ref = ConvBNReLU3d(2, 3)
    with fused.disabled():
        want = ref(x)
        want.sum().backward()
    assert torch.equal(out, want) and torch.equal(g, ref[0].weight.grad)
    assert torch.equal(unit[1].running_mean, ref[1].running_mean)


def test_cached_fold_follows_parameter_changes():
    torch.manual_seed(4)
    unit = _randomise_bn(ConvBNReLU2d(3, 4)).eval()
    x = torch.randn(1, 3, 6, 6)
    with torch.no_grad():
        first = unit(x)
        unit[1].running_var.mul_(4.0)  # in place: the version counter moves
        with fused.disabled():
            want = unit(x)
        got = unit(x)
        assert not torch.allclose(got, first)
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
        other = _randomise_bn(ConvBNReLU2d(3, 4), seed=9).eval()
        unit.load_state_dict(other.state_dict())
        torch.testing.assert_close(unit(x), other(x), rtol=1e-5, atol=1e-5)


def test_modules_made_under_inference_mode():
    with torch.inference_mode():
        unit = _randomise_bn(ConvBNReLU3d(2, 3)).eval()
        x = torch.randn(1, 2, 3, 4, 5)
        got = unit(x)
        with fused.disabled():
            want = unit(x)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


def test_unet_fused_equals_plain():
    torch.manual_seed(5)
    net = _randomise_bn(CostRegUNet3D(4, 4, 2)).eval()
    cost = torch.rand(1, 4, 5, 8, 12)
    with torch.no_grad():
        assert net.wants_channels_last(cost.device)
        got = net(cost)
        with fused.disabled():
            assert not net.wants_channels_last(cost.device)
            want = net(cost)
    assert got.shape == want.shape == (1, 5, 8, 12)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


def test_network_fused_equals_plain():
    torch.manual_seed(6)
    b = plane_scene(64, 64, 3)
    model = _randomise_bn(ARAIMVSNet(ModelConfig(**TINY))).eval()
    args = (b["images"], b["intrinsics"], b["extrinsics"], b["depth_range"])
    with torch.no_grad():
        got = model(*args)
        with fused.disabled():
            want = model(*args)
    for s_got, s_want in zip(got["stages"], want["stages"]):
        torch.testing.assert_close(s_got["depth"], s_want["depth"], rtol=1e-4, atol=0)


@pytest.mark.parametrize("make", [lambda: CostRegUNet3D(4, 4, 2), lambda: ASPFNet(ModelConfig(**TINY))])
def test_cuda_channels_last_follows_the_runtime_setting(make):
    """On CUDA the memory format is the runtime's choice (an A/B of bench_pipeline), in
    training and inference alike; on the CPU it stays with the fused inference path."""
    net = make()
    cuda = torch.device("cuda")
    for mode in (net.train, net.eval):
        mode()
        assert net.wants_channels_last(cuda)  # the default
        with override(cuda_channels_last=False):
            assert not net.wants_channels_last(cuda)
        with override(cuda_channels_last=True):
            assert net.wants_channels_last(cuda)
            with torch.no_grad():
                assert net.wants_channels_last(torch.device("cpu")) == (not net.training)


@pytest.mark.parametrize("backend", ["warp", "torch"])
def test_training_on_channels_last_memory_equals_plain(backend, monkeypatch):
    """What CUDA training runs by default (``cuda_channels_last``), forced here on the CPU:
    the feature network and the U-Nets on channels-last memory in training mode give the
    same depths and the same parameter gradients as contiguous memory, with either kernel
    backend (the cost volume is then written channels-last). In float64: in float32 the two
    memory formats' different summation orders move the gradients by ~3e-4 of their size."""
    torch.manual_seed(7)
    b = plane_scene(64, 64, 3)
    model = _randomise_bn(ARAIMVSNet(ModelConfig(**TINY), backend=backend)).train().double()
    args = tuple(b[k].double() for k in ("images", "intrinsics", "extrinsics", "depth_range"))
    params = [p for p in model.parameters() if p.requires_grad]

    def run():
        state = {k: v.clone() for k, v in model.state_dict().items()}  # BN running stats move
        out = model(*args)
        loss = sum(s["depth"].mean() for s in out["stages"])
        grads = torch.autograd.grad(loss, params, allow_unused=True)
        model.load_state_dict(state)
        return [s["depth"].detach() for s in out["stages"]], grads

    want_depths, want_grads = run()
    seen = []
    for cls in (ASPFNet, CostRegUNet3D):
        monkeypatch.setattr(cls, "wants_channels_last", lambda self, device: seen.append(1) or True)
    got_depths, got_grads = run()
    assert seen, "the channels-last switch was never asked"
    for g, w in zip(got_depths, want_depths):
        torch.testing.assert_close(g, w, rtol=1e-10, atol=1e-10)
    for g, w in zip(got_grads, want_grads):
        if w is None:
            assert g is None
        else:
            torch.testing.assert_close(g, w, rtol=1e-7, atol=1e-10)
