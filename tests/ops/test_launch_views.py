"""Warp array descriptors of torch tensors (aramvs.kernels._launch.view)."""
from __future__ import annotations

import gc

import pytest
import torch

from aramvs.kernels import _launch

pytestmark = pytest.mark.skipif(not _launch.available("cpu"), reason="Warp's CPU backend is not available")


def _fields(desc):
    return desc.data, desc.grad, desc.ndim, list(desc.shape)[:desc.ndim], list(desc.strides)[:desc.ndim]


class TestView:
    @pytest.mark.parametrize("dtype", [torch.float32, torch.float64, torch.bfloat16, torch.float16])
    @pytest.mark.parametrize("shape,as_shape", [((2, 3, 4), None), ((2, 3, 4), (2, 12)), ((6,), (1, 2, 3)),
                                                 ((1, 2, 3, 5), (2, 15)), ((0, 4), (4, 0)), ((3, 4), (12,))])
    def test_same_descriptor_as_warps_own(self, dtype, shape, as_shape):
        wp = _launch.warp()
        t = torch.zeros(shape, dtype=dtype, requires_grad=dtype.is_floating_point)
        want = wp.from_torch(t.detach().reshape(as_shape or shape), requires_grad=False, return_ctype=True)
        got = _launch.view(t, as_shape)
        assert _fields(got) == _fields(want)
        assert t.grad is None  # no gradient made as a side effect

    def test_keeps_the_memory_alive_but_not_the_graph(self):
        x = torch.rand(4, requires_grad=True)
        y = x * 2
        desc = _launch.view(y, (2, 2))
        ptr = y.data_ptr()
        del y
        gc.collect()
        assert desc._ref.data_ptr() == ptr and desc._ref.grad_fn is None

    def test_wrong_shape_and_layout(self):
        with pytest.raises(ValueError, match="a view of"):
            _launch.view(torch.zeros(2, 3), (4, 2))
        with pytest.raises(ValueError, match="contiguous"):
            _launch.view(torch.zeros(2, 3).t())
        # a permuted layout for a kernel that writes it: Warp's own strided descriptor
        t = torch.zeros(2, 3).t()
        assert list(_launch.view(t, strided=True).strides)[:2] == [4, 12]
