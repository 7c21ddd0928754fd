"""aramvs.devices: device names and the exact-float32 block."""
from __future__ import annotations

import pytest
import torch

from aramvs.devices import exact_float32, resolve_device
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
