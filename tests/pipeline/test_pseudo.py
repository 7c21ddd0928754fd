"""Pseudo-labels (aramvs.pipeline.pseudo) and adaptation with them (aramvs adapt --pseudo-labels)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from aramvs.cli.main import main as cli
from aramvs.errors import ConfigError
from _pipelinefixtures import scene_pair


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    """(a rendered 96x64 object scene with GT depth, the same scene without depth maps)."""
    from aramvs.synth import preset

    return scene_pair(tmp_path_factory.mktemp("pseudo"), preset("objects", seed=7, width=96, height=64))


def _random_cameras(N: int, H: int, W: int, gen: torch.Generator):
    K = torch.tensor([[0.9 * W, 0.0, W / 2], [0.0, 0.9 * W, H / 2], [0.0, 0.0, 1.0]], dtype=torch.float64)
    Es = []
    for _ in range(N):
        a = torch.randn(3, generator=gen, dtype=torch.float64) * 0.3
        S = torch.tensor([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]], dtype=torch.float64)
        E = torch.eye(4, dtype=torch.float64)
        E[:3, :3] = torch.linalg.matrix_exp(S)
        E[:3, 3] = torch.randn(3, generator=gen, dtype=torch.float64)
        Es.append(E)
    return K, torch.stack(Es)


class TestLabelDepths:
    def test_depths_of_back_projected_points(self):
        from aramvs.pipeline.pseudo import label_depths

        gen = torch.Generator().manual_seed(3)
        N, H, W = 3, 12, 16
        K, E = _random_cameras(N, H, W, gen)
        depth = 1.0 + 4.0 * torch.rand(N, H, W, generator=gen, dtype=torch.float64)
        masks = torch.rand(N, H, W, generator=gen) > 0.4
        pts = []
        for n in range(N):
            v, u = masks[n].nonzero(as_tuple=True)  # row-major, as the fusion orders its points
            d = depth[n, v, u]
            cam = torch.linalg.solve(K, torch.stack([u.double() * d, v.double() * d, d]))
            R, t = E[n, :3, :3], E[n, :3, 3]
            pts.append((R.T @ (cam - t[:, None])).T)
        out = label_depths(torch.cat(pts).float(), masks, E)
        assert out.shape == (N, H, W) and out.dtype == torch.float32
        assert torch.allclose(out[masks].double(), depth[masks], rtol=1e-5)
        assert (out[~masks] == 0).all()

    def test_no_kept_pixels(self):
        from aramvs.pipeline.pseudo import label_depths

        out = label_depths(torch.zeros(0, 3), torch.zeros(2, 4, 5, dtype=torch.bool), torch.eye(4).repeat(2, 1, 1))
        assert out.shape == (2, 4, 5) and (out == 0).all()

    def test_errors(self):
        from aramvs.pipeline.pseudo import label_depths

        masks = torch.ones(2, 3, 3, dtype=torch.bool)
        with pytest.raises(ValueError, match="18 kept pixels"):
            label_depths(torch.zeros(17, 3), masks, torch.eye(4).repeat(2, 1, 1))
        with pytest.raises(ValueError, match="extrinsics"):
            label_depths(torch.zeros(18, 3), masks, torch.eye(4).repeat(3, 1, 1))
        with pytest.raises(ValueError, match=r"points \[P, 3\]"):
            label_depths(torch.zeros(18, 2), masks, torch.eye(4).repeat(2, 1, 1))


class TestPseudoLabelConfig:
    def test_defaults_are_the_default_fusion_thresholds_on_the_rays(self):
        from aramvs.ops.fusion import FusionConfig
        from aramvs.pipeline.pseudo import PseudoLabelConfig

        f = PseudoLabelConfig().fusion
        assert f.point_average == "depth"
        assert (f.min_views, f.reproj_error_px, f.rel_depth_error, f.conf_threshold) == (
            FusionConfig().min_views, FusionConfig().reproj_error_px, FusionConfig().rel_depth_error,
            FusionConfig().conf_threshold)

    def test_errors(self):
        from aramvs.ops.fusion import FusionConfig
        from aramvs.pipeline.pseudo import PseudoLabelConfig

        with pytest.raises(ConfigError, match="point_average must be 'depth'"):
            PseudoLabelConfig(fusion=FusionConfig())
        with pytest.raises(ConfigError, match="num_src"):
            PseudoLabelConfig(num_src=0)


class TestPseudoLabelScene:
    def test_plane_sweep_labels_agree_with_ground_truth(self, scenes, tmp_path, one_torch_thread):
        """Labelled by the classical plane sweep (no learning): the labelled pixels' depths lie
        near the true ones, the scene is untouched, a rerun reuses the labels and labels of
        another model in the folder are refused."""
        from aramvs.data.pfm import read_pfm
        from aramvs.data.scene import Scene
        from aramvs.eval.baselines import PlaneSweepMVS
        from aramvs.pipeline.pseudo import PseudoLabelConfig, pseudo_label_scene

        gt, nd = scenes
        cfg = PseudoLabelConfig(num_src=4)
        res = pseudo_label_scene(nd, tmp_path / "p", PlaneSweepMVS(), cfg, model_id="ps", progress=False)
        assert res["reused"] is False and 0.05 < res["labelled"] <= 1.0
        labelled = Scene.load(res["scene"])
        assert sorted(labelled.views) == sorted(Scene.load(gt).views)
        rel, raw = [], []
        for vid, view in labelled.views.items():
            lab, true = read_pfm(view.depth), read_pfm(gt / "depths" / f"{vid:08d}.pfm")
            swept = read_pfm(tmp_path / "p" / "depth" / "depth_est" / f"{vid:08d}.pfm")
            assert lab.shape == true.shape == swept.shape
            ok = (lab > 0) & (true > 0)
            rel.append(np.abs(lab[ok] - true[ok]) / true[ok])
            raw.append(np.abs(swept[true > 0] - true[true > 0]) / true[true > 0])
        rel, raw = np.median(np.concatenate(rel)), np.median(np.concatenate(raw))
        # the consistency check keeps the good depths: the labels' error is well below the
        # plane sweep's over all pixels
        assert rel < 0.02 and rel < 0.6 * raw, (rel, raw)
        assert sorted(p.name for p in nd.iterdir()) == ["cams", "images", "pair.txt"]
        again = pseudo_label_scene(nd, tmp_path / "p", PlaneSweepMVS(), cfg, model_id="ps", progress=False)
        assert again["reused"] is True and again["labelled"] == res["labelled"]
        with pytest.raises(ConfigError, match="other settings or another model"):
            pseudo_label_scene(nd, tmp_path / "p", PlaneSweepMVS(), cfg, model_id="other", progress=False)


class TestAdaptWithPseudoLabels:
    def test_cli_adapts_towards_the_labels_and_resumes(self, scenes, tmp_path, one_torch_thread):
        """From the shipped model, 2 steps then 3 (resumed): every step carries the depth term
        on labelled pixels; the labelled copy of the scene is in OUT/pseudo and the scene is
        untouched."""
        from aramvs.checkpoint import load_checkpoint

        _, nd = scenes
        out = tmp_path / "ad"
        args = ["adapt", str(nd), "--out", str(out), "--checkpoint", "bundled", "--device", "cpu",
                "--no-progress", "--pseudo-labels", "--pseudo-weight", "0.2", "--adapt-num-src", "2"]
        assert cli(args + ["--steps", "2"]) == 0
        recs = [json.loads(x) for x in (out / "adapt_log.jsonl").read_text().splitlines()]
        assert [r["step"] for r in recs] == [1, 2]
        assert all(r["pseudo"] > 0 and 0 < r["pseudo_fraction"] < 1 for r in recs), recs
        labels = json.loads((out / "pseudo" / "labels.json").read_text())
        assert labels["result"]["labelled"] > 0
        assert load_checkpoint(out / "ckpt" / "last.pt")["train_config"]["pseudo_weight"] == 0.2
        assert cli(args + ["--steps", "3"]) == 0
        assert torch.load(out / "adapted.pt", weights_only=True)["step"] == 3
        assert sorted(p.name for p in nd.iterdir()) == ["cams", "images", "pair.txt"]

    def test_a_scene_without_consistent_pixels_is_refused(self, scenes, tmp_path, capsys, monkeypatch,
                                                         one_torch_thread):
        import aramvs.pipeline.pseudo as pseudo

        def nothing_agrees(scene_dir, out_dir, model, config, **kw):
            return {"scene": str(Path(out_dir) / "scene"), "labelled": 0.0, "views": [], "reused": False}

        monkeypatch.setattr(pseudo, "pseudo_label_scene", nothing_agrees)
        _, nd = scenes
        rc = cli(["adapt", str(nd), "--out", str(tmp_path / "z"), "--steps", "1", "--checkpoint", "bundled",
                  "--device", "cpu", "--no-progress", "--pseudo-labels", "--adapt-num-src", "2"])
        assert rc != 0
        err = capsys.readouterr().err
        assert "no pixel of" in err and "adapt without --pseudo-labels" in err
        assert not (tmp_path / "z" / "adapted.pt").exists()


class TestConfigs:
    def test_pseudo_weight(self, tmp_path):
        from aramvs.pipeline.adapt import AdaptConfig
        from aramvs.train import TrainConfig

        with pytest.raises(ConfigError, match="--pseudo-weight"):
            AdaptConfig(pseudo_weight=0.0)
        with pytest.raises(ConfigError, match="needs --self-supervised"):
            TrainConfig(data=(str(tmp_path),), out_dir=str(tmp_path), pseudo_weight=0.1)
        with pytest.raises(ConfigError, match="pseudo_weight must be"):
            TrainConfig(data=(str(tmp_path),), out_dir=str(tmp_path), self_supervised=True, pseudo_weight=-1.0)
        tc = AdaptConfig(pseudo_labels=True, pseudo_weight=0.3).train_config(tmp_path / "s", tmp_path / "o",
                                                                              device="cpu")
        assert tc.data == (str(tmp_path / "o" / "pseudo" / "scene"),) and tc.pseudo_weight == 0.3
        assert AdaptConfig().train_config(tmp_path / "s", tmp_path / "o", device="cpu").pseudo_weight == 0.0
