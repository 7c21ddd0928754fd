"""stream_config: the one TrainConfig -> StreamConfig mapping, shared by the training stream
and the validation items (Validator)."""
from __future__ import annotations

import math

import pytest
import torch

from aramvs.errors import ConfigError
from aramvs.synth.splits import SPLITS
from aramvs.train.config import TrainConfig
from aramvs.train.sources import stream_config
from aramvs.train.validate import Validator

SYNTH = dict(data=(), out_dir="o", synth=("objects", "weak"), synth_size=(64, 64), synth_views=5, synth_pool=2,
             synth_uses=3, synth_workers=0, val_scenes=1, val_refs=1, device="cpu")


class TestStreamConfig:
    def test_fields_come_from_the_run(self):
        cfg = TrainConfig(num_src=2, seed=4, **SYNTH)
        s = stream_config(cfg, seed=17)
        assert s.families == ("objects", "weak") and s.size == (64, 64) and s.views == 5
        assert s.pool == 2 and s.uses_per_scene == 3 and s.num_src == 2 and s.seed == 17 and s.workers == 0
        assert s.split == "train" and s.src_pool == 5

    def test_pool_widens_with_many_sources(self):
        cfg = TrainConfig(num_src=6, **{**SYNTH, "synth_views": 8})
        assert stream_config(cfg).src_pool == 6

    def test_bad_size_is_refused_before_a_stream_config_is_built(self):
        """TrainConfig itself refuses a stream size that is no multiple of 64, in the flag's name."""
        with pytest.raises(ConfigError, match="synth-size"):
            stream_config(TrainConfig(**{**SYNTH, "synth_size": (60, 64)}))

    @pytest.mark.parametrize("num_src", [5, 6])
    def test_too_many_sources_are_refused_in_the_flags_names(self, num_src):
        """num_src >= synth_views: refused by TrainConfig, naming --num-src and --synth-views."""
        with pytest.raises(ConfigError, match=r"--num-src \(%d\) must be below --synth-views \(5\)" % num_src):
            TrainConfig(num_src=num_src, **SYNTH)

    def test_sources_need_no_stream_without_synth(self):
        """Without --synth the stream's view count does not limit the sources."""
        TrainConfig(num_src=12, **{**SYNTH, "synth": (), "data": ("scenes:d",)})


class TestValidator:
    def test_items_follow_the_run_settings(self):
        cfg = TrainConfig(num_src=2, **SYNTH)
        v = Validator(cfg, torch.device("cpu"), amp=False)
        assert len(v.items) >= 1
        for it in v.items:
            assert it["images"].shape == (3, 3, 64, 64)  # 1 reference + num_src sources
            family, seed = it["scene"].rsplit("_s", 1)
            assert family in cfg.synth and int(seed) in SPLITS["val"]

    def test_same_items_whatever_the_training_seed(self):
        a = Validator(TrainConfig(seed=1, **SYNTH), torch.device("cpu"), amp=False).items
        b = Validator(TrainConfig(seed=9, **{**SYNTH, "synth_uses": 7}), torch.device("cpu"), amp=False).items
        assert [x["scene"] for x in a] == [y["scene"] for y in b]
        assert all(torch.equal(x["images"], y["images"]) for x, y in zip(a, b))

    def test_run_reports_metrics_per_family(self):
        from aramvs.model import ARAIMVSNet, ModelConfig

        torch.manual_seed(0)
        cfg = TrainConfig(num_src=2, **SYNTH)
        v = Validator(cfg, torch.device("cpu"), amp=False)
        model = ARAIMVSNet(ModelConfig(num_planes=(16, 8, 4, 4), feature_channels=(16, 8, 8, 4),
                                       unet_base_channels=4, scn_channels=(8, 4, 4), scn_pool_size=(4, 5),
                                       scn_hidden=8))
        model.train()
        seen = []

        def forward_hook(module, args, output):
            seen.append((torch.backends.cudnn.allow_tf32, torch.backends.cuda.matmul.allow_tf32,
                         torch.is_autocast_enabled("cuda")))

        handle = model.register_forward_hook(forward_hook)
        tf32 = torch.backends.cudnn.allow_tf32
        out = v.run(model)
        handle.remove()
        assert model.training  # restored after evaluation
        # every item scored in float32 without TF32 (what the CPU computes), flags restored after
        assert seen and all(s == (False, False, False) for s in seen)
        assert torch.backends.cudnn.allow_tf32 == tf32
        assert "all" in out and set(out) - {"all"} <= set(cfg.synth)
        for key in ("e1", "e3", "epe"):
            assert math.isfinite(out["all"][key]) and out["all"][key] >= 0
        assert out["all"]["e3"] <= out["all"]["e1"]


class TestSynthWeights:
    def test_weights_reach_the_training_stream(self):
        from aramvs.synth.stream import scene_config

        cfg = TrainConfig(synth_weights=(0.0, 1.0), **SYNTH)
        s = stream_config(cfg, seed=3)
        assert s.weights == (0.0, 1.0)
        # a family of weight 0 is never drawn; with equal weights both are
        assert {scene_config(s, k).family for k in range(40)} == {"weak"}
        equal = stream_config(TrainConfig(**SYNTH), seed=3)
        assert equal.weights is None
        assert {scene_config(equal, k).family for k in range(40)} == {"objects", "weak"}

    def test_mix_follows_the_weights(self):
        from aramvs.synth.stream import scene_config

        s = stream_config(TrainConfig(synth_weights=(1, 3), **SYNTH), seed=5)
        weak = sum(scene_config(s, k).family == "weak" for k in range(2000))
        assert 0.70 < weak / 2000 < 0.80  # 3 of 4

    def test_validation_items_do_not_follow_the_weights(self):
        """The curves of runs with other mixes stay comparable: the same validation scenes."""
        a = Validator(TrainConfig(**SYNTH), torch.device("cpu"), amp=False).items
        b = Validator(TrainConfig(synth_weights=(0.0, 1.0), **{**SYNTH, "val_scenes": 2}),
                      torch.device("cpu"), amp=False).items
        assert {x["scene"].rsplit("_s", 1)[0] for x in b} == {"objects", "weak"}
        assert [x["scene"] for x in a] == [y["scene"] for y in b[:len(a)]]
        assert all(torch.equal(x["images"], y["images"]) for x, y in zip(a, b))

    @pytest.mark.parametrize("bad", [(1.0,), (1.0, -1.0), (0.0, 0.0), (1.0, float("nan")), (True, 1.0),
                                     (1.0, "2")])
    def test_bad_weights_name_the_flag(self, bad):
        with pytest.raises(ConfigError, match="--synth-weights"):
            TrainConfig(synth_weights=bad, **SYNTH)

    def test_weights_need_synth(self):
        with pytest.raises(ConfigError, match="--synth-weights"):
            TrainConfig(synth_weights=(1.0,), **{**SYNTH, "synth": (), "data": ("scenes:d",)})

    def test_round_trip_through_the_stored_settings(self):
        cfg = TrainConfig(synth_weights=(1.0, 2.5), **SYNTH)
        d = cfg.to_dict()
        assert d["synth_weights"] == [1.0, 2.5]
        assert TrainConfig.from_dict(d) == cfg
        assert TrainConfig.from_dict(TrainConfig(**SYNTH).to_dict()).synth_weights is None

    def test_cli_flag(self):
        from aramvs.cli.train import parse_weights

        assert parse_weights("1,1,2") == (1.0, 1.0, 2.0)
        assert parse_weights(None) is None
        with pytest.raises(ConfigError, match="--synth-weights"):
            parse_weights("1,x")



class TestSynthHalfSize:
    SIZED = {**SYNTH, "synth_size": (128, 128)}

    def test_share_reaches_the_training_stream_not_the_validation(self):
        cfg = TrainConfig(synth_half_size=0.3, **self.SIZED)
        assert stream_config(cfg, seed=1).half_size_prob == 0.3
        assert stream_config(TrainConfig(**self.SIZED)).half_size_prob == 0.0
        items = Validator(TrainConfig(synth_half_size=1.0, **{**self.SIZED, "synth_views": 3}),
                          torch.device("cpu"), amp=False).items
        assert items and all(x["images"].shape[-2:] == (128, 128) for x in items)

    @pytest.mark.parametrize("kw,match", [
        (dict(synth_half_size=1.5), r"--synth-half-size must be a share"),
        (dict(synth_half_size=-0.5), r"--synth-half-size must be a share"),
        (dict(synth_half_size=float("nan")), r"--synth-half-size must be a share"),
        (dict(synth_half_size="0.3"), r"--synth-half-size must be a share"),
        (dict(synth_half_size=0.5, synth_size=(192, 128)), r"multiples of 128.*192x128"),
        (dict(synth_half_size=0.5, synth=(), data=("scenes:d",)), r"needs --synth"),
    ])
    def test_errors_name_the_flag(self, kw, match):
        with pytest.raises(ConfigError, match=match):
            TrainConfig(**{**self.SIZED, **kw})

    def test_round_trip_and_old_runs(self):
        cfg = TrainConfig(synth_half_size=0.25, **self.SIZED)
        assert TrainConfig.from_dict(cfg.to_dict()) == cfg
        old = {k: v for k, v in TrainConfig(**self.SIZED).to_dict().items() if k != "synth_half_size"}
        assert TrainConfig.from_dict(old).synth_half_size == 0.0  # runs from before resume unchanged

    def test_training_run_on_half_size_batches(self, tmp_path, one_torch_thread):
        """Two steps through the one loop on half-size batches (128x128 rendered, 64x64
        trained); the share is stored with the run and comes back on resume."""
        import json

        from aramvs.checkpoint import load_checkpoint
        from aramvs.cli.main import main as cli

        run = tmp_path / "run"
        args = ["train", "--out", str(run), "--synth", "objects", "--synth-size", "128x128", "--synth-half-size",
                "1", "--synth-views", "4", "--synth-pool", "1", "--synth-uses", "4", "--num-src", "2",
                "--planes", "16,8,4,4", "--batch-size", "1", "--no-progress", "--log-every", "1",
                "--image-every", "1000", "--seed", "3", "--device", "cpu", "--max-steps", "2"]
        assert cli(args) == 0
        ck = load_checkpoint(run / "ckpt" / "last.pt")
        assert ck["train_config"]["synth_half_size"] == 1.0 and ck["step"] == 2
        losses = [json.loads(line)["loss"] for line in (run / "train_log.jsonl").read_text().splitlines()
                  if "loss" in json.loads(line)]
        assert len(losses) == 2 and all(math.isfinite(x) and x > 0 for x in losses)
        assert cli(["train", "--out", str(run), "--resume", "--max-steps", "3", "--no-progress", "--device", "cpu"]) == 0
        assert load_checkpoint(run / "ckpt" / "last.pt")["train_config"]["synth_half_size"] == 1.0
