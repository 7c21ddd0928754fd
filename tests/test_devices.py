"""aramvs.devices: device names and the exact-float32 block."""
from __future__ import annotations

import pytest
import torch

from aramvs.devices import MOVE_ALIGN_BYTES, _move_packed, exact_float32, move_module, resolve_device
from aramvs.errors import ConfigError


class TestResolveDevice:
    def test_cpu_and_auto(self):
        assert resolve_device("cpu") == torch.device("cpu")
        assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")

    @pytest.mark.parametrize("name", ["gpu", "mps", "cuda:x"])
    def test_bad_names_name_the_option(self, name):
        with pytest.raises(ConfigError, match="--device"):
            resolve_device(name)


class TestExactFloat32:
    @pytest.mark.parametrize("before", [True, False])
    def test_turns_tf32_off_and_restores_the_flags(self, before):
        old = torch.backends.cudnn.allow_tf32, torch.backends.cuda.matmul.allow_tf32
        try:
            torch.backends.cudnn.allow_tf32 = before
            torch.backends.cuda.matmul.allow_tf32 = before
            with exact_float32():
                assert not torch.backends.cudnn.allow_tf32
                assert not torch.backends.cuda.matmul.allow_tf32
            assert torch.backends.cudnn.allow_tf32 is before
            assert torch.backends.cuda.matmul.allow_tf32 is before
        finally:
            torch.backends.cudnn.allow_tf32, torch.backends.cuda.matmul.allow_tf32 = old

    def test_restores_after_an_error(self):
        old = torch.backends.cudnn.allow_tf32
        with pytest.raises(RuntimeError):
            with exact_float32():
                raise RuntimeError("inside")
        assert torch.backends.cudnn.allow_tf32 == old


def _small_module(seed: int = 0) -> torch.nn.Module:
    """Convs, BatchNorm (an int64 buffer among its buffers), a linear layer and a tied weight."""
    torch.manual_seed(seed)
    m = torch.nn.Sequential(torch.nn.Conv2d(3, 5, 3, padding=1), torch.nn.BatchNorm2d(5), torch.nn.ReLU(),
                            torch.nn.Conv2d(5, 7, 1, bias=False), torch.nn.Flatten(), torch.nn.Linear(7 * 4 * 4, 6),
                            torch.nn.Linear(6, 6))
    m[6].weight = torch.nn.Parameter(torch.randn(6, 6))
    m.register_module("tied", torch.nn.Linear(6, 6))
    m.tied.weight = m[6].weight
    m[1].running_mean.uniform_(-1, 1)
    m[1].running_var.uniform_(0.5, 2)
    m[1].num_batches_tracked += 3
    m[3].weight.requires_grad_(False)
    return m.eval()


class TestMoveModule:
    def test_packed_move_keeps_values_objects_and_alignment(self):
        m = _small_module()
        before = {k: v.clone() for k, v in m.state_dict().items()}
        params = {n: p for n, p in m.named_parameters(remove_duplicate=False)}
        grads = {n: p.requires_grad for n, p in params.items()}
        x = torch.randn(2, 3, 4, 4)
        with torch.no_grad():
            y = m[:6](x)
        assert _move_packed(m, torch.device("cpu")) is m
        after = m.state_dict()
        assert before.keys() == after.keys()
        for k in before:
            assert after[k].dtype == before[k].dtype and after[k].shape == before[k].shape
            assert torch.equal(after[k], before[k]), k
        # the parameter objects are kept (optimisers and caches holding them stay valid)
        assert all(p is params[n] for n, p in m.named_parameters(remove_duplicate=False))
        assert {n: p.requires_grad for n, p in m.named_parameters(remove_duplicate=False)} == grads
        assert all(p.is_leaf and p.grad_fn is None and p.grad is None for p in m.parameters())
        assert all(b.grad_fn is None and not b.requires_grad for b in m.buffers())
        assert m.tied.weight is m[6].weight
        # one block per dtype, every tensor at an aligned place in it
        floats = [t for t in list(m.parameters()) + list(m.buffers()) if t.dtype == torch.float32]
        assert len({t.untyped_storage().data_ptr() for t in floats}) == 1
        assert all(t.storage_offset() * 4 % MOVE_ALIGN_BYTES == 0 for t in floats)
        assert m[1].num_batches_tracked.dtype == torch.int64 and int(m[1].num_batches_tracked) == 3
        with torch.no_grad():
            assert torch.equal(m[:6](x), y)

    def test_falls_back_to_module_to(self):
        m = _small_module()
        m[3].weight.data = m[3].weight.data.transpose(0, 1).contiguous().transpose(0, 1)  # not contiguous
        _move_packed(m, torch.device("cpu"))
        assert len({t.untyped_storage().data_ptr() for t in m.parameters()}) > 1  # nothing packed
        m = _small_module()
        m[0].weight.grad = torch.zeros_like(m[0].weight)  # gradients held: Module.to moves them too
        _move_packed(m, torch.device("cpu"))
        assert m[0].weight.grad is not None
        assert len({t.untyped_storage().data_ptr() for t in m.parameters()}) > 1

    def test_the_cpu_is_module_to(self):
        m = _small_module()
        ptrs = [p.data_ptr() for p in m.parameters()]
        assert move_module(m, "cpu") is m and [p.data_ptr() for p in m.parameters()] == ptrs

    @pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
    def test_cuda_move_equals_module_to(self):
        a, b = _small_module(), _small_module()
        move_module(a, "cuda")
        b.to("cuda")
        for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
            assert ka == kb and va.device == vb.device and va.stride() == vb.stride() and torch.equal(va, vb)
        x = torch.randn(2, 3, 4, 4, device="cuda")
        with torch.no_grad():
            assert torch.equal(a[:6](x), b[:6](x))
