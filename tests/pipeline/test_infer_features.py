"""Each image's features computed once per scene (aramvs.pipeline._infer_features) in `aramvs infer`."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from aramvs.cli.main import main as cli
from aramvs.errors import ConfigError, ResourceError
from aramvs.pipeline._infer_features import FeatureCache


class _Extract:
    """A stand-in feature network: two maps per image, derived from its pixels; counts calls."""

    def __init__(self):
        self.calls = []

    def __call__(self, images):
        assert images.shape[0] == 1
        self.calls.append(float(images[0, 0, 0, 0]))
        return [images * 2, images[..., ::2, ::2] + 1]


def _images(views):
    """One 1x4x4 'image' per view id, its value the id."""
    return torch.stack([torch.full((1, 4, 4), float(v)) for v in views])


def _serve(cache, schedule):
    outs = []
    for step, views in enumerate(schedule):
        outs.append(cache.features(step, _images(views)))
    return outs


class TestFeatureCache:
    def test_each_view_computed_once_while_it_fits(self):
        schedule = [[0, 1, 2], [1, 0, 2], [2, 1, 3], [3, 2, 0]]
        ex = _Extract()
        cache = FeatureCache(ex, schedule, capacity_bytes=1 << 20)
        outs = _serve(cache, schedule)
        assert sorted(ex.calls) == [0.0, 1.0, 2.0, 3.0]
        assert cache.computed == 4 and cache.reused == 8
        for views, out in zip(schedule, outs):
            torch.testing.assert_close(out[0], _images(views) * 2)
            torch.testing.assert_close(out[1], _images(views)[..., ::2, ::2] + 1)
        assert cache.nbytes == 0  # nothing is used after the last item

    def test_no_capacity_computes_every_item_itself(self):
        schedule = [[0, 1, 2], [1, 0, 2], [2, 1, 3]]
        ex = _Extract()
        cache = FeatureCache(ex, schedule, capacity_bytes=0)
        _serve(cache, schedule)
        assert cache.computed == 9 and cache.reused == 0

    def test_a_view_repeated_within_an_item_is_computed_once(self):
        ex = _Extract()
        cache = FeatureCache(ex, [[5, 5, 6]], capacity_bytes=0)
        out = cache.features(0, _images([5, 5, 6]))
        assert ex.calls == [5.0, 6.0] and out[0].shape == (3, 1, 4, 4)

    def test_evicts_the_view_needed_again_last(self):
        """Room for two views between items: after item 0 (views 0, 1, 2) view 2, needed
        only at item 3, gives way to 0 and 1, needed at items 1 and 2."""
        per_view = 4 * (16 + 4)  # float32 maps of 1x4x4 and 1x2x2
        schedule = [[0, 1, 2], [0, 3], [1, 4], [2, 5]]
        ex = _Extract()
        cache = FeatureCache(ex, schedule, capacity_bytes=2 * per_view)
        cache.features(0, _images(schedule[0]))
        assert cache.nbytes == 2 * per_view
        ex.calls.clear()
        cache.features(1, _images(schedule[1]))
        assert ex.calls == [3.0]  # view 0 was held
        cache.features(2, _images(schedule[2]))
        assert ex.calls == [3.0, 4.0]  # view 1 was held
        cache.features(3, _images(schedule[3]))
        assert ex.calls == [3.0, 4.0, 2.0, 5.0]  # view 2 had been evicted

    def test_an_item_may_be_skipped_not_revisited(self):
        schedule = [[0, 1], [1, 2], [2, 3]]
        cache = FeatureCache(_Extract(), schedule, capacity_bytes=1 << 20)
        cache.features(0, _images(schedule[0]))
        cache.features(2, _images(schedule[2]))
        with pytest.raises(ValueError, match="item 1 asked for after item 2"):
            cache.features(1, _images(schedule[1]))
        with pytest.raises(ValueError, match="items are served in order"):
            cache.features(3, _images([0]))

    def test_errors(self):
        with pytest.raises(ValueError, match="capacity_bytes must be >= 0"):
            FeatureCache(_Extract(), [[0]], capacity_bytes=-1)
        cache = FeatureCache(_Extract(), [[0, 1]], capacity_bytes=0)
        with pytest.raises(ValueError, match="item 0 has 2 views but 3 images"):
            cache.features(0, _images([0, 1, 2]))

    def test_clear(self):
        schedule = [[0, 1], [0, 1]]
        ex = _Extract()
        cache = FeatureCache(ex, schedule, capacity_bytes=1 << 20)
        cache.features(0, _images(schedule[0]))
        assert cache.nbytes > 0
        cache.clear()
        assert cache.nbytes == 0
        cache.features(1, _images(schedule[1]))
        assert cache.computed == 4


def _maps(out: Path) -> dict[str, np.ndarray]:
    from aramvs.data.pfm import read_pfm

    return {str(p.relative_to(out)): read_pfm(p) for p in sorted(out.rglob("*.pfm"))}


ARGS = ["--num-src", "2", "--no-progress", "--device", "cpu", "--no-previews"]


class TestInferFeatureCache:
    def test_same_maps_with_and_without_the_cache(self, scene, ckpt, tmp_path, capsys):
        outs = {}
        for mib in (0, 64):
            outs[mib] = tmp_path / f"fc{mib}"
            assert cli(["infer", str(scene), "--checkpoint", str(ckpt), "--out", str(outs[mib]),
                        "--feature-cache-mib", str(mib), *ARGS]) == 0
            printed = capsys.readouterr().out
            assert ("features computed for" in printed) == (mib > 0)
        a, b = _maps(outs[0]), _maps(outs[64])
        assert len(a) == 12 and a.keys() == b.keys()
        for k in a:
            np.testing.assert_allclose(b[k], a[k], rtol=1e-5, atol=1e-4, err_msg=k)
        import json

        recs = [json.loads(line) for line in (outs[64] / "infer_log.jsonl").read_text().splitlines() if line]
        # six views, each used by about three items: computed about once each
        assert sum(r["features_computed"] for r in recs) == 6
        assert recs[0]["features_computed"] == 3
        assert "features_computed" not in json.loads((outs[0] / "infer_log.jsonl").read_text().splitlines()[0])

    def test_timings_count_the_views(self, scene, ckpt, tmp_path):
        from aramvs.checkpoint import build_model, load_checkpoint
        from aramvs.pipeline.infer import InferConfig, infer_scene

        model = build_model(load_checkpoint(ckpt), backend="torch").eval()
        t: dict = {}
        infer_scene(scene, model, tmp_path / "o", InferConfig(num_src=2, previews=False), progress=False, timings=t)
        assert t["features_computed"] == 6 and t["features_computed"] + t["features_reused"] == 6 * 3

    def test_the_cache_gives_way_when_memory_is_short(self, scene, ckpt, tmp_path, monkeypatch):
        """A view refused by the memory check while feature maps are held gets the room
        they took; the run finishes, recomputing the features it then needs."""
        import aramvs.pipeline._infer_memory as memory_mod
        import aramvs.pipeline.infer as infer_mod
        from aramvs.checkpoint import build_model, load_checkpoint

        calls = []
        real = memory_mod.check_memory

        def short_once(vid, *a, **k):
            calls.append(vid)
            if len(calls) == 3:
                raise ResourceError(f"view {vid}: not enough memory (test)")
            return real(vid, *a, **k)

        monkeypatch.setattr(memory_mod, "check_memory", short_once)
        model = build_model(load_checkpoint(ckpt), backend="torch").eval()
        t: dict = {}
        recs = infer_mod.infer_scene(scene, model, tmp_path / "o", infer_mod.InferConfig(num_src=2, previews=False),
                                     progress=False, timings=t)
        assert all(r["status"] == "done" for r in recs) and len(calls) == 7
        assert t["features_computed"] > 6  # held maps were dropped, and nothing held after

    def test_default_capacity(self):
        from aramvs.pipeline.infer import default_feature_cache_mib

        assert default_feature_cache_mib(torch.device("cpu")) == 1024
        assert default_feature_cache_mib(torch.device("cuda")) == 1024

    def test_bad_capacity(self):
        from aramvs.pipeline.infer import InferConfig

        for bad in (-1, 1.5, True):
            with pytest.raises(ConfigError, match="feature_cache_mib"):
                InferConfig(feature_cache_mib=bad)
