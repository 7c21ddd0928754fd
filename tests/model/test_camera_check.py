"""The camera-value check: its numpy path (host tensors) against its torch path (the device's)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from _model_scenes import random_cameras
from aramvs.model.camera_check import camera_problems_numpy, camera_problems_torch, check_camera_values


def _spoiled(seed: int):
    """Random cameras for B = 3, N = 4 with a few values spoiled at random: NaN, Inf, a
    zeroed row (singular), a zeroed rotation, a bad depth range."""
    rng = np.random.default_rng(seed)
    K, E, r = random_cameras(3, 4, 64, 80, seed=seed, dtype=torch.float64)
    K, E, r = K.clone(), E.clone(), r.clone()
    for _ in range(rng.integers(0, 4)):
        b, v = int(rng.integers(3)), int(rng.integers(4))
        kind = int(rng.integers(6))
        if kind == 0:
            K[b, v, int(rng.integers(3)), int(rng.integers(3))] = float("nan")
        elif kind == 1:
            E[b, v, int(rng.integers(4)), int(rng.integers(4))] = float("inf")
        elif kind == 2:
            K[b, v, int(rng.integers(3))] = 0.0
        elif kind == 3:
            E[b, v, :3, :3] = 0.0
        elif kind == 4:
            r[b] = torch.tensor([2.0, 1.0], dtype=r.dtype)
        else:
            r[b, int(rng.integers(2))] = float("nan")
    return K, E, r


class TestCameraProblems:
    @pytest.mark.parametrize("seed", range(12))
    def test_numpy_gives_torchs_verdicts(self, seed):
        K, E, r = _spoiled(seed)
        for dtype in (torch.float32, torch.float64):
            bad_t, range_t = camera_problems_torch(K.to(dtype), E.to(dtype), r.to(dtype))
            bad_n, range_n = camera_problems_numpy(K.to(dtype).numpy(), E.to(dtype).numpy(), r.to(dtype).numpy())
            np.testing.assert_array_equal(bad_n, bad_t.numpy())
            np.testing.assert_array_equal(range_n, range_t.numpy())
            assert bad_n.shape == (4, 3, 4) and range_n.shape == (3,)

    def test_good_cameras_have_no_problem(self):
        K, E, r = random_cameras(2, 5, 64, 64, seed=1)
        bad, bad_range = camera_problems_numpy(K.numpy(), E.numpy(), r.numpy())
        assert not bad.any() and not bad_range.any()


class TestCheckCameraValues:
    def test_the_messages_name_tensor_item_and_view(self):
        K, E, r = random_cameras(2, 3, 64, 64, seed=2)
        cases = []
        k = K.clone()
        k[1, 2, 0, 1] = float("nan")
        cases.append(((k, E, r), "intrinsics of batch item 1, view 2 contains NaN or Inf"))
        e = E.clone()
        e[0, 1, 3, 3] = float("-inf")
        cases.append(((K, e, r), "extrinsics of batch item 0, view 1 contains NaN or Inf"))
        k = K.clone()
        k[0, 2, 1] = 0.0
        cases.append(((k, E, r), "intrinsics of batch item 0, view 2 is singular"))
        e = E.clone()
        e[1, 0, :3, :3] = 0.0
        cases.append(((K, e, r), "extrinsics of batch item 1, view 0 has a singular rotation"))
        rr = r.clone()
        rr[1] = torch.tensor([3.0, 3.0])
        cases.append(((K, E, rr), r"depth_range of batch item 1 must be finite with 0 < min < max, got \[3.0, 3.0\]"))
        for args, want in cases:
            with pytest.raises(ValueError, match=want):
                check_camera_values(*args)
        check_camera_values(K, E, r)  # good values pass

    @pytest.mark.parametrize("seed", range(12))
    def test_host_and_torch_paths_find_the_same(self, seed):
        """The dispatch's two paths (numpy for host tensors, torch for the device's; here the
        torch path on host tensors) report the same problems."""
        from aramvs.model.camera_check import _problems

        K, E, r = _spoiled(seed)
        a, b = _problems(K, E, r, host=True), _problems(K, E, r, host=False)
        assert (a is None) == (b is None)
        if a is not None:
            for x, y in zip(a, b):
                np.testing.assert_array_equal(x, y)

    @pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
    def test_device_tensors_take_the_torch_path(self):
        K, E, r = random_cameras(1, 3, 64, 64, seed=4)
        k = K.clone()
        k[0, 2, 1] = 0.0
        with pytest.raises(ValueError, match="view 2 is singular"):
            check_camera_values(k.cuda(), E.cuda(), r.cuda())
        check_camera_values(K.cuda(), E.cuda(), r.cuda())

    def test_float32_and_float64(self):
        K, E, r = random_cameras(1, 3, 64, 64, seed=3)
        check_camera_values(K.double(), E.double(), r.double())
        check_camera_values(K.bfloat16(), E.half(), r.bfloat16())  # dtypes numpy lacks or keeps small
        bad = E.clone()
        bad[0, 2, :3, :3] = 0.0
        with pytest.raises(ValueError, match="view 2 has a singular rotation"):
            check_camera_values(K.bfloat16(), bad.bfloat16(), r.bfloat16())
        k = K.clone()
        k[0, 1] = float("nan")
        with pytest.raises(ValueError, match="view 1 contains NaN"):
            check_camera_values(k, E, r)
