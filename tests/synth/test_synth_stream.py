"""The on-the-fly training stream and view scoring from depth maps."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from aramvs.errors import ConfigError
from aramvs.synth.splits import SPLITS
from aramvs.synth.stream import StreamConfig, SynthStream, default_src_pool, scene_config, scene_seed

SMALL = dict(size=(64, 64), views=4, pool=2, uses_per_scene=2, supersample=1, src_pool=3)


@pytest.fixture(scope="module")
def stream_cfg():
    return StreamConfig(families=("objects", "room"), **SMALL)


class TestStream:
    def test_batch_layout(self, stream_cfg):
        s = SynthStream(stream_cfg)
        b = s.batch(3)
        assert b["images"].shape == (3, 3, 3, 64, 64) and b["images"].dtype == torch.float32
        assert b["intrinsics"].shape == (3, 3, 3, 3) and b["extrinsics"].shape == (3, 3, 4, 4)
        assert b["depth"].shape == (3, 64, 64) and b["mask"].dtype == torch.bool
        lo, hi = b["depth_range"][:, 0], b["depth_range"][:, 1]
        assert (0 < lo).all() and (lo < hi).all()
        d, m = b["depth"], b["mask"]
        assert (d[m] >= lo[:, None, None].expand_as(d)[m]).all() and (d[m] <= hi[:, None, None].expand_as(d)[m]).all()
        assert m.float().mean() > 0.2
        assert 0.0 <= b["images"].min() and b["images"].max() <= 1.0

    def test_pool_turns_over_and_resume_is_exact(self, stream_cfg):
        s = SynthStream(stream_cfg)
        first = {sc.index for sc in s.pool}
        s.batch(4)  # 4 draws, a new scene every 2
        assert {sc.index for sc in s.pool} != first and s.next_index == 4
        state = s.state_dict()
        r = SynthStream(stream_cfg, state=state)
        a, b = s.batch(3), r.batch(3)
        for k in a:
            assert torch.equal(a[k], b[k]), k

    def test_train_seeds_stay_in_the_train_split(self, stream_cfg):
        for k in range(50):
            assert scene_seed(stream_cfg, k) in SPLITS["train"]
        val = StreamConfig(families=("objects",), split="val", **SMALL)
        assert all(scene_config(val, k).seed in SPLITS["val"] for k in range(10))

    def test_fixed_items_are_deterministic(self):
        cfg = StreamConfig(families=("objects",), split="val", **SMALL)
        a = SynthStream(cfg).fixed_items(2)
        b = SynthStream(cfg).fixed_items(2)
        assert len(a) == len(b) > 0
        assert all(torch.equal(x["images"], y["images"]) and x["scene"] == y["scene"] for x, y in zip(a, b))

    def test_bad_config(self):
        with pytest.raises(ConfigError, match="families"):
            StreamConfig(families=("dtu_ring",))
        with pytest.raises(ConfigError, match="num_src"):
            StreamConfig(views=3, num_src=3)
        with pytest.raises(ConfigError, match=r"src_pool \(5\) must be at least num_src \(6\)"):
            StreamConfig(num_src=6)

    @pytest.mark.parametrize("bad", [(1.0,), (1.0, -0.5), (0.0, 0.0), (1.0, float("nan")), (float("inf"), 1.0),
                                     (True, 1.0), [1.0, 1.0]])
    def test_bad_weights(self, bad):
        """Refused when the config is made, not deep inside the sampler."""
        with pytest.raises(ConfigError, match="weights"):
            StreamConfig(families=("objects", "room"), weights=bad)

    def test_more_sources_than_the_default_pool(self):
        """num_src above the default src_pool of 5 (e.g. `aramvs adapt --adapt-num-src 6
        --synth-ratio 0.25`) widens the pool instead of leaving no usable reference."""
        assert default_src_pool(2) == 5 and default_src_pool(6) == 6
        cfg = StreamConfig(families=("objects",), size=(64, 64), views=8, pool=1, uses_per_scene=4, supersample=1,
                           num_src=6, src_pool=default_src_pool(6))
        b = SynthStream(cfg).batch(2)
        assert b["images"].shape == (2, 7, 3, 64, 64)


class TestDepthPairScores:
    def test_overlap_and_angle(self):
        """Three cameras over a plane: the near neighbour scores, a camera looking away does not."""
        from aramvs.synth import meshes as M
        from aramvs.synth.cameras import intrinsics, look_at
        from aramvs.synth.render import Light, Renderer
        from aramvs.synth.textures import Material
        from aramvs.synth.views import depth_pair_scores

        r = Renderer(M.plane(50.0, 50.0), [Material("uniform", (0.5,) * 3, (0.5,) * 3, 1.0, 0.0)], Light())
        K = intrinsics(64, 64, 50.0)
        Es = [look_at((0.0, 0.0, 10.0), (0, 0, 0), up=(0, 1, 0)), look_at((1.0, 0.0, 10.0), (1.0, 0, 0), up=(0, 1, 0)),
              look_at((0.0, 0.0, 10.0), (0, 0, 20.0), up=(0, 1, 0))]
        depths = torch.stack([torch.from_numpy(r.render(K, E, 64, 64, supersample=1).depth) for E in Es])
        S = depth_pair_scores(depths, torch.tensor(np.stack([K] * 3)), torch.tensor(np.stack(Es)))
        assert S.shape == (3, 3) and torch.all(S.diagonal() == 0)
        assert S[0, 1] > 0 and S[1, 0] > 0
        assert S[0, 2] == 0 and S[2].sum() == 0  # view 2 sees nothing


class TestTrainingPieces:
    def test_optimizer_groups(self):
        from aramvs.model import ARAIMVSNet, ModelConfig
        from aramvs.train import TrainConfig
        from aramvs.train.optim import build_optimizer

        model = ARAIMVSNet(ModelConfig(num_planes=(8, 8, 4, 4)))
        cfg = TrainConfig(data=("x",), out_dir="o")
        opt, _ = build_optimizer(model, cfg)
        assert opt.defaults["alpha"] == 0.9
        decayed = {id(p) for g in opt.param_groups if g["weight_decay"] > 0 for p in g["params"]}
        for name, mod in model.named_modules():
            if isinstance(mod, torch.nn.BatchNorm2d) or isinstance(mod, torch.nn.BatchNorm3d):
                assert id(mod.weight) not in decayed and id(mod.bias) not in decayed, name
        convs = [m for m in model.modules() if isinstance(m, torch.nn.Conv2d)]
        assert id(convs[0].weight) in decayed
        assert sum(len(g["params"]) for g in opt.param_groups) == len(list(model.parameters()))
        paper = TrainConfig(data=("x",), out_dir="o", rmsprop_alpha=0.99, decay_norm_and_bias=True)
        opt2, _ = build_optimizer(model, paper)
        assert len(opt2.param_groups) == 1 and opt2.defaults["alpha"] == 0.99

    def test_percentile_interval(self):
        from aramvs.eval.depth import percentile_interval

        d = torch.linspace(1.0, 2.0, 10000).reshape(1, 100, 100)
        u = percentile_interval(d)
        lo, hi = 1.01, 1.99
        assert u.item() == pytest.approx((hi * 1.05 - lo * 0.95) / 128, rel=1e-3)
        assert torch.isnan(percentile_interval(torch.zeros(1, 4, 4))).all()

    def test_interval_loss_is_scale_free(self):
        from aramvs.model import ModelConfig, mvs_loss

        torch.manual_seed(0)
        gt = torch.rand(2, 16, 16) + 1.0
        pred = gt + 0.05 * torch.randn(2, 16, 16)
        cfg = ModelConfig(loss_unit="interval")
        outs = lambda p: {"stages": [{"depth": p, "stride": 1}]}  # noqa: E731
        rng = torch.tensor([[0.9, 2.2], [0.8, 2.0]])
        a, _ = mvs_loss(outs(pred), gt, None, cfg, depth_range=rng)
        b, _ = mvs_loss(outs(pred * 37.0), gt * 37.0, None, cfg, depth_range=rng * 37.0)
        assert a.item() == pytest.approx(b.item(), rel=1e-5)
        with pytest.raises(ValueError, match="depth_range"):
            mvs_loss(outs(pred), gt, None, cfg)
