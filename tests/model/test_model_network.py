"""Tests of the whole network (ARAIMVSNet), its stages and the refining hypotheses."""
from __future__ import annotations

import dataclasses

import pytest
import torch

from aramvs.model import ARAIMVSNet, ModelConfig, count_parameters, mvs_loss
from _model_scenes import TINY, plane_scene, random_cameras


def _inputs(B, N, H, W, seed=0, dtype=torch.float32):
    g = torch.Generator().manual_seed(seed)
    K, E, dr = random_cameras(B, N, H, W, seed=seed, dtype=dtype)
    return torch.rand(B, N, 3, H, W, generator=g, dtype=dtype), K, E, dr


def _tiny(**kw) -> ModelConfig:
    return ModelConfig(**{**TINY, **kw})


class TestARAIMVSNet:
    @pytest.mark.parametrize("B, N, H, W", [(1, 2, 64, 64), (2, 3, 64, 128), (1, 4, 128, 64)])
    def test_output_shapes(self, B, N, H, W):
        torch.manual_seed(0)
        cfg = _tiny()
        model = ARAIMVSNet(cfg)
        out = model(*_inputs(B, N, H, W))
        assert out["num_stages"] == 4 and len(out["stages"]) == 4
        for stage, s, D in zip(out["stages"], (8, 4, 2, 1), cfg.num_planes):
            assert stage["stride"] == s
            for key in ("depth", "sigma", "confidence", "hyp_min", "hyp_max", "spacing"):
                assert stage[key].shape == (B, H // s, W // s), key
            assert stage["range"].shape == (B, 2)
        assert out["depth"].shape == out["confidence"].shape == out["sigma"].shape == (B, H, W)
        assert out["confidence_per_stage"].shape == (B, 4, H, W)
        assert out["stage2_range"].shape == out["alpha_beta"].shape == (B, 2)

    def test_stage_invariants(self):
        torch.manual_seed(1)
        images, K, E, dr = _inputs(2, 3, 64, 64, seed=1)
        out = ARAIMVSNet(_tiny())(images, K, E, dr)
        s1, s2 = out["stages"][0], out["stages"][1]
        torch.testing.assert_close(s1["range"], dr)
        torch.testing.assert_close(s2["range"], out["stage2_range"])
        assert (out["stage2_range"][:, 0] >= dr[:, 0]).all() and (out["stage2_range"][:, 1] <= dr[:, 1]).all()
        for st in out["stages"]:
            tol = 1e-4 * st["hyp_max"].abs().max()
            assert (st["depth"] >= st["hyp_min"] - tol).all() and (st["depth"] <= st["hyp_max"] + tol).all()
            assert (st["confidence"] >= 0).all() and (st["confidence"] <= 1 + 1e-5).all()
            assert (st["sigma"] > 0).all() and (st["spacing"] > 0).all()

    @pytest.mark.parametrize("num_stages", [1, 2, 3])
    def test_curriculum(self, num_stages):
        torch.manual_seed(2)
        model = ARAIMVSNet(_tiny())
        H = W = 64
        out = model(*_inputs(1, 3, H, W, seed=2), num_stages=num_stages)
        s = (8, 4, 2, 1)[num_stages - 1]
        assert len(out["stages"]) == num_stages and out["depth"].shape == (1, H // s, W // s)
        assert out["confidence_per_stage"].shape == (1, num_stages, H // s, W // s)
        assert ("stage2_range" in out) == (num_stages >= 2)

    @pytest.mark.parametrize("kw", [
        dict(adia_mode="off"), dict(adia_mode="linear"), dict(adia_form="authors"), dict(adrp=False),
        dict(aspf_fusion="authors"), dict(detach_between_stages=False), dict(loss_kind="smooth_l1"),
        dict(sigma_floor=0.0), dict(sigma_scale=1.0), dict(scn_input_size=(32, 40)), dict(unet_levels=2),
    ])
    def test_ablations_run_and_train(self, kw):
        torch.manual_seed(3)
        cfg = _tiny(**kw)
        model = ARAIMVSNet(cfg)
        batch = plane_scene(64, 64, 3)
        out = model(batch["images"], batch["intrinsics"], batch["extrinsics"], batch["depth_range"])
        loss, terms = mvs_loss(out, batch["depth"], None, cfg)
        assert torch.isfinite(loss)
        loss.backward()
        grads = [p.grad for p in model.stages[3].parameters()]
        assert all(g is not None for g in grads) and sum(g.abs().sum() for g in grads) > 0
        assert ("stage2_range" in out) == cfg.adrp

    def test_warp_and_torch_backends_agree(self):
        from aramvs.kernels import _launch

        if not _launch.available("cpu"):
            pytest.skip("Warp is not available on the CPU here")
        torch.manual_seed(4)
        images, K, E, dr = _inputs(1, 3, 64, 64, seed=4, dtype=torch.float64)
        gt = dr[:, :1, None] * 1.6 + torch.rand(1, 64, 64, dtype=torch.float64)
        results = {}
        base = ARAIMVSNet(_tiny()).double()
        for backend in ("warp", "torch"):
            model = ARAIMVSNet(_tiny(), backend=backend).double()
            model.load_state_dict(base.state_dict())
            out = model(images, K, E, dr)
            loss, _ = mvs_loss(out, gt, None, model.config)
            loss.backward()
            params = [model.features.edb1.down[0].weight, model.stages[1].regularise.prob.weight,
                      model.adrp.scn.fc[0].weight]
            results[backend] = (out, [p.grad.clone() for p in params], loss.detach())
        (ow, gw, lw), (ot, gt_, lt) = results["warp"], results["torch"]
        torch.testing.assert_close(lw, lt, rtol=1e-7, atol=1e-9)
        for k in range(4):
            for key in ("depth", "sigma", "hyp_min", "hyp_max"):
                torch.testing.assert_close(ow["stages"][k][key], ot["stages"][k][key], rtol=1e-7, atol=1e-9)
        torch.testing.assert_close(ow["stage2_range"], ot["stage2_range"], rtol=1e-9, atol=1e-9)
        for a, b in zip(gw, gt_):
            assert a.abs().sum() > 0
            torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-9)

    @pytest.mark.parametrize("backend, layout", [("warp", "vec4"), ("warp", "planar"), ("torch", None)])
    def test_bf16_autocast_gives_the_unets_a_bf16_volume(self, backend, layout):
        """Under autocast the stages pass the bf16 features to the cost volume as they are:
        each 3D U-Net gets a bf16 volume (float32 arithmetic rounded once), the loss trains."""
        from aramvs import runtime
        from aramvs.kernels import _launch

        if backend == "warp" and not _launch.available("cpu"):
            pytest.skip("Warp is not available on the CPU here")
        with runtime.override(cv_layout=layout):
            self._bf16_autocast_run(backend)

    def _bf16_autocast_run(self, backend):
        torch.manual_seed(5)
        images, K, E, dr = _inputs(1, 3, 64, 64, seed=5)
        gt = dr[:, :1, None] * 1.6 + torch.rand(1, 64, 64)
        model = ARAIMVSNet(_tiny(), backend=backend)
        seen = []
        for stage in model.stages:
            stage.regularise.register_forward_pre_hook(lambda _m, args: seen.append(args[0].dtype))
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = model(images, K, E, dr)
            loss, _ = mvs_loss(out, gt, None, model.config)
        assert seen == [torch.bfloat16] * 4
        loss.backward()
        assert torch.isfinite(loss)
        grad = model.features.edb1.down[0].weight.grad
        assert grad is not None and bool(torch.isfinite(grad).all()) and grad.abs().sum() > 0
        assert out["depth"].dtype == torch.float32

    def test_scn_learns_from_the_stage2_loss_only(self):
        torch.manual_seed(5)
        cfg = _tiny()
        model = ARAIMVSNet(cfg)
        batch = plane_scene(64, 64, 3)
        args = (batch["images"], batch["intrinsics"], batch["extrinsics"], batch["depth_range"])
        _, terms = mvs_loss(model(*args, num_stages=2), batch["depth"], None, cfg)
        terms["stage2"].backward()
        scn = model.adrp.scn
        for p in (scn.fc[-1].weight, scn.fc[0].weight, scn.stem[0][0].weight):
            assert p.grad is not None and p.grad.abs().sum() > 0
        # the stage-1 loss does not reach the SCN (it only shapes stage 2's planes)
        model.zero_grad(set_to_none=True)
        _, terms = mvs_loss(model(*args, num_stages=2), batch["depth"], None, cfg)
        terms["stage1"].backward()
        assert all(p.grad is None or p.grad.abs().sum() == 0 for p in scn.parameters())
        assert model.stages[0].regularise.prob.weight.grad.abs().sum() > 0

    def test_eval_no_grad_and_determinism(self):
        torch.manual_seed(6)
        model = ARAIMVSNet(_tiny()).eval()
        inputs = _inputs(1, 2, 64, 64, seed=6)
        with torch.no_grad():
            a = model(*inputs)["depth"]
            b = model(*inputs)["depth"]
        assert not a.requires_grad
        torch.testing.assert_close(a, b)

    def test_precomputed_features_give_the_same_result(self):
        """Eval mode: each image's features alone (as inference over a scene reuses them),
        handed to forward, give what the feature network inside forward gives."""
        torch.manual_seed(8)
        model = ARAIMVSNet(_tiny()).eval()
        images, K, E, dr = _inputs(2, 3, 64, 64, seed=8)
        with torch.no_grad():
            want = model(images, K, E, dr)
            per_image = [model.extract_features(images.reshape(6, 3, 64, 64)[i:i + 1]) for i in range(6)]
            feats = [torch.cat([f[k] for f in per_image]) for k in range(4)]
            got = model(images, K, E, dr, features=feats)
            two = model(images, K, E, dr, num_stages=2, features=feats[:2])
        for key in ("depth", "sigma", "confidence", "confidence_per_stage"):
            torch.testing.assert_close(got[key], want[key], rtol=1e-5, atol=1e-4)
        assert two["depth"].shape == (2, 16, 16)

    def test_precomputed_feature_errors(self):
        model = ARAIMVSNet(_tiny()).eval()
        images, K, E, dr = _inputs(1, 3, 64, 64)
        with torch.no_grad():
            feats = model.extract_features(images[0])
            with pytest.raises(ValueError, match="at least 4 feature maps"):
                model(images, K, E, dr, features=feats[:3])
            with pytest.raises(ValueError, match=r"features\[2\] must be \[B \* N, C, H/2, W/2\] = \[3, 8, 32, 32\]"):
                model(images, K, E, dr, features=feats[:2] + [feats[2][:2]] + feats[3:])
            with pytest.raises(ValueError, match=r"features\[0\] must be"):
                model(images, K, E, dr, features=[None] + feats[1:])
        with pytest.raises(ValueError, match="eval mode only"):
            model.train()(images, K, E, dr, features=feats)

    def test_parameter_count(self):
        model = ARAIMVSNet(ModelConfig())
        n = count_parameters(model)
        parts = sum(count_parameters(m) for m in (model.features, model.stages, model.adrp))
        assert n == parts
        assert count_parameters(model.adrp.scn.fc) == 10240 * 16 + 16 + 16 * 2 + 2
        print(f"\nARAIMVSNet default parameters: {n:,} (ASPFNet {count_parameters(model.features):,}, "
              f"U-Nets {count_parameters(model.stages):,}, SCN {count_parameters(model.adrp):,})")
        assert count_parameters(ARAIMVSNet(ModelConfig(adrp=False))) == n - count_parameters(model.adrp)

    def test_input_errors(self):
        model = ARAIMVSNet(_tiny())
        images, K, E, dr = _inputs(1, 3, 64, 64)
        with pytest.raises(ValueError, match="N >= 2"):
            model(images[:, :1], K[:, :1], E[:, :1], dr)
        with pytest.raises(ValueError, match=r"multiples of 64, got 64x96.*pad_to_multiple"):
            model(torch.rand(1, 3, 3, 64, 96), K, E, dr)
        with pytest.raises(ValueError, match=r"images must be \[B, N, 3, H, W\]"):
            model(images[0], K, E, dr)
        with pytest.raises(ValueError, match="intrinsics"):
            model(images, K[:, :2], E, dr)
        with pytest.raises(ValueError, match="extrinsics"):
            model(images, K, E[..., :3, :], dr)
        bad = E.clone()
        bad[0, 2, 0, 0] = float("nan")
        with pytest.raises(ValueError, match="extrinsics of batch item 0, view 2 contains NaN"):
            model(images, K, bad, dr)
        bad = K.clone()
        bad[0, 1, 1, 2] = float("inf")
        with pytest.raises(ValueError, match="intrinsics of batch item 0, view 1 contains NaN or Inf"):
            model(images, bad, E, dr)
        # singular cameras are caught here, where they enter (the ops read nothing back)
        bad = K.clone()
        bad[0, 2, 1] = 0.0
        with pytest.raises(ValueError, match="intrinsics of batch item 0, view 2 is singular"):
            model(images, bad, E, dr)
        bad = E.clone()
        bad[0, 0, :3, :3] = 0.0
        with pytest.raises(ValueError, match="extrinsics of batch item 0, view 0 has a singular rotation"):
            model(images, K, bad, dr)
        for r in ([[2.0, 1.0]], [[0.0, 1.0]], [[1.0, float("inf")]]):
            with pytest.raises(ValueError, match="depth_range of batch item 0"):
                model(images, K, E, torch.tensor(r))
        with pytest.raises(ValueError, match=r"depth_range must be \[B, 2\]"):
            model(images, K, E, dr[0])
        for ns in (0, 5, 2.0, True):
            with pytest.raises(ValueError, match="num_stages"):
                model(images, K, E, dr, num_stages=ns)
        with pytest.raises(ValueError, match="torch.Tensor"):
            model(images.numpy(), K, E, dr)
        with pytest.raises(ValueError, match="floating-point"):
            model(images, K.long(), E, dr)

    def test_check_values_off_leaves_the_values_to_the_caller(self):
        """``check_values=False`` skips the one read-back (the caller checked its host copies
        with ``check_camera_values``, which raises the same errors)."""
        model = ARAIMVSNet(_tiny()).eval()
        images, K, E, dr = _inputs(1, 3, 64, 64)
        bad = K.clone()
        bad[0, 2, 1] = 0.0
        with pytest.raises(ValueError, match="intrinsics of batch item 0, view 2 is singular"):
            ARAIMVSNet.check_camera_values(bad, E, dr)
        with torch.no_grad():
            model(images, bad, E, dr, check_values=False)  # no error: not checked
            with pytest.raises(ValueError, match="is singular"):
                model(images, bad, E, dr)
        ARAIMVSNet.check_camera_values(K, E, dr)  # good values pass

    def test_batchnorm_size_error_in_training(self):
        model = ARAIMVSNet(_tiny(num_planes=(8, 8, 4, 4)))
        with pytest.raises(ValueError, match="stage-1 3D U-Net"):
            model(*_inputs(1, 2, 64, 64))
        with torch.no_grad():
            assert model.eval()(*_inputs(1, 2, 64, 64))["depth"].shape == (1, 64, 64)


def test_configs_differ_only_where_asked():
    # guard against a silently ignored option: the ablations change the network or its output
    torch.manual_seed(9)
    inputs = _inputs(1, 2, 64, 64, seed=9)
    base = ARAIMVSNet(_tiny()).eval()
    with torch.no_grad():
        ref = base(*inputs)
        for kw in (dict(adia_mode="off"), dict(adia_mode="linear"), dict(adia_form="authors")):
            m = ARAIMVSNet(dataclasses.replace(base.config, **kw)).eval()
            m.load_state_dict(base.state_dict())
            out = m(*inputs)
            torch.testing.assert_close(out["stages"][1]["depth"], ref["stages"][1]["depth"])
            assert not torch.allclose(out["stages"][2]["hyp_max"], ref["stages"][2]["hyp_max"])
