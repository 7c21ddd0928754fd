"""The feature budget of SfM: a true cap on the SIFT features per image (COLMAP's own limit
is not one) and guided matching only for the pairs whose feature counts keep it cheap."""
from __future__ import annotations

import argparse

import cv2
import numpy as np
import pytest

from _scenes import write_corner_photos

from aramvs.sfm import SfMConfig
from aramvs.sfm.phases import keypoint_scales, largest_scale_subset


def _keypoints(scales, angles=None):
    scales = np.asarray(scales, np.float32)
    angles = np.zeros_like(scales) if angles is None else np.asarray(angles, np.float32)
    c, s = np.cos(angles) * scales, np.sin(angles) * scales
    xy = np.arange(2 * len(scales), dtype=np.float32).reshape(-1, 2)
    return np.column_stack([xy, c, -s, s, c]).astype(np.float32)  # x, y, a11, a12, a21, a22


class TestLargestScales:
    def test_scale_of_a_rotated_disk(self):
        kp = _keypoints([1.0, 2.5, 7.0], angles=[0.0, 1.0, -2.0])
        np.testing.assert_allclose(keypoint_scales(kp), [1.0, 2.5, 7.0], rtol=1e-6)

    def test_keeps_exactly_n_largest_in_their_order(self):
        rng = np.random.default_rng(3)
        scales = rng.uniform(0.8, 12.0, 500)
        kp = _keypoints(scales, rng.uniform(-3, 3, 500))
        keep = largest_scale_subset(kp, 120)
        assert len(keep) == 120 and np.all(np.diff(keep) > 0)
        dropped = np.setdiff1d(np.arange(500), keep)
        assert scales[keep].min() >= scales[dropped].max()

    def test_ties_keep_earlier_rows_and_small_sets_are_kept_whole(self):
        kp = _keypoints([2.0, 1.0, 2.0, 2.0, 1.0])  # e.g. two orientations of one keypoint
        assert largest_scale_subset(kp, 2).tolist() == [0, 2]
        assert largest_scale_subset(kp, 5).tolist() == [0, 1, 2, 3, 4]
        assert largest_scale_subset(kp, 9).tolist() == [0, 1, 2, 3, 4]


class TestGuidedRule:
    def test_only_pairs_within_the_budget(self):
        cfg = SfMConfig()  # 4096
        assert cfg.guided_for(4096, 1500) and not cfg.guided_for(4097, 100) and not cfg.guided_for(100, 8192)
        assert SfMConfig(guided_max_features=-1).guided_for(8192, 8192)
        none = SfMConfig(guided_max_features=0)
        assert not none.guided_for(1, 1) and none.guided_for(0, 0)
        assert not SfMConfig(guided_matching=False, guided_max_features=-1).guided_for(10, 10)

    def test_retry_pass_keeps_the_budget(self):
        assert SfMConfig(guided_max_features=2000).retry_config(1.0).guided_max_features == 2000

    @pytest.mark.parametrize("value", [-2, -100])
    def test_bad_budget(self, value):
        from aramvs.errors import ConfigError

        with pytest.raises(ConfigError, match="guided_max_features"):
            SfMConfig(guided_max_features=value)

    def test_cli_flags_reach_the_config(self):
        from aramvs.cli.sfm import add_sfm_arguments, sfm_config_from_args

        p = argparse.ArgumentParser()
        add_sfm_arguments(p)
        d = sfm_config_from_args(p.parse_args([]))
        assert (d.max_image_size, d.max_features, d.guided_max_features, d.guided_matching) == (1600, 8192, 4096, True)
        c = sfm_config_from_args(p.parse_args(["--max-features", "500", "--guided-max-features", "-1",
                                               "--no-guided-matching"]))
        assert (c.max_features, c.guided_max_features, c.guided_matching) == (500, -1, False)
        assert "at most this many SIFT features" in p.format_help().replace("\n", " ").replace("  ", " ")


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    """Three corner views, the last one blurred (fewer features than the others)."""
    folder = tmp_path_factory.mktemp("feat") / "photos"
    write_corner_photos(folder, 3, prefix="c", seed=1)
    blurred = cv2.GaussianBlur(cv2.imread(str(folder / "c_002.png")), (0, 0), 2.0)
    cv2.imwrite(str(folder / "c_002.png"), blurred)
    return folder


def _read(pycolmap, db):
    with pycolmap.Database.open(db) as d:
        return {im.name: (d.read_keypoints(im.image_id), d.read_descriptors(im.image_id).data)
                for im in d.read_all_images()}


class TestWithColmap:
    def test_cap_is_exact_and_keeps_colmaps_largest_scales(self, photos, tmp_path):
        pycolmap = pytest.importorskip("pycolmap", reason="pycolmap (the 'sfm' extra) is not installed")
        from aramvs.sfm.inputs import collect_images
        from aramvs.sfm.phases import extract_features

        images = collect_images(photos)
        cap = 300
        cfg = SfMConfig(max_features=cap, num_threads=1)
        db = tmp_path / "capped.db"
        counts = extract_features(pycolmap, db, images, [images.names], cfg, False, False)
        # COLMAP's own max_num_features = 300 returns more than 300 for the sharp views
        assert counts["c_000.png"][0] > cap and counts["c_001.png"][0] > cap
        assert all(kept == min(found, cap) for found, kept in counts.values())
        raw_db = tmp_path / "raw.db"  # the same extraction without the cut
        ext = pycolmap.FeatureExtractionOptions()
        ext.max_image_size, ext.num_threads = cfg.max_image_size, 1
        ext.sift.max_num_features, ext.sift.peak_threshold = cap, cfg.peak_threshold
        pycolmap.extract_features(raw_db, photos, image_names=images.names, extraction_options=ext)
        capped, raw = _read(pycolmap, db), _read(pycolmap, raw_db)
        for name in images.names:
            kp, desc = capped[name]
            rkp, rdesc = raw[name]
            assert len(rkp) == counts[name][0]
            assert len(kp) == len(desc) == min(len(rkp), cap)
            keep = largest_scale_subset(rkp, cap)
            np.testing.assert_array_equal(kp, rkp[keep])
            np.testing.assert_array_equal(desc, rdesc[keep])

    def test_guided_only_for_the_pairs_within_the_budget(self, photos, tmp_path, monkeypatch):
        pycolmap = pytest.importorskip("pycolmap", reason="pycolmap (the 'sfm' extra) is not installed")
        from aramvs.sfm.inputs import collect_images
        from aramvs.sfm.phases import extract_features, match_pairs

        images = collect_images(photos)
        db = tmp_path / "db.db"
        counts = extract_features(pycolmap, db, images, [images.names], SfMConfig(num_threads=1), False, False)
        kept = {n: k for n, (_, k) in counts.items()}
        assert kept["c_002.png"] < min(kept["c_000.png"], kept["c_001.png"])  # the blurred view
        budget = (kept["c_002.png"] + min(kept["c_000.png"], kept["c_001.png"])) // 2
        calls = []
        real = pycolmap.match_image_pairs

        def record(database, *, matching_options, pairing_options, verification_options):
            pairs = open(pairing_options.match_list_path).read().split("\n")
            calls.append((matching_options.guided_matching, sorted(tuple(p.split()) for p in pairs if p)))
            return real(database, matching_options=matching_options, pairing_options=pairing_options,
                        verification_options=verification_options)

        monkeypatch.setattr(pycolmap, "match_image_pairs", record)
        # only the blurred view is within the budget, and no pair has two such views
        cfg = SfMConfig(num_threads=1, guided_max_features=budget)
        assert match_pairs(pycolmap, db, tmp_path, images.names, "exhaustive", cfg, False) == (3, 0)
        assert calls == [(False, [("c_000.png", "c_001.png"), ("c_000.png", "c_002.png"), ("c_001.png", "c_002.png")])]
        calls.clear()
        db2 = tmp_path / "db2.db"
        extract_features(pycolmap, db2, images, [images.names], SfMConfig(num_threads=1), False, False)
        cfg = SfMConfig(num_threads=1, guided_max_features=max(kept["c_000.png"], kept["c_001.png"]) - 1)
        n, guided = match_pairs(pycolmap, db2, tmp_path, images.names, "exhaustive", cfg, False, features=kept)
        expect = {p: cfg.guided_for(kept[p[0]], kept[p[1]]) for p in
                  [("c_000.png", "c_001.png"), ("c_000.png", "c_002.png"), ("c_001.png", "c_002.png")]}
        assert 0 < sum(expect.values()) < 3  # a mixed block: both kinds of call
        assert (n, guided) == (3, sum(expect.values()))
        assert {g for g, _ in calls} == {False, True}
        for g, pairs in calls:
            assert all(expect[p] == g for p in pairs)
        assert sorted(p for _, pairs in calls for p in pairs) == sorted(expect)
        with pycolmap.Database.open(db2) as d:
            assert d.num_matched_image_pairs() == 3
