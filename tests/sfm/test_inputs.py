"""SfM front end without COLMAP: photo listing, camera grouping, pair lists, settings, outputs."""
from __future__ import annotations

import builtins
import itertools

import cv2
import numpy as np
import pytest

from aramvs.errors import ConfigError, DependencyError
from aramvs.sfm import SfMConfig, camera_groups, collect_images, exhaustive_pairs, run_sfm, sequential_pairs


def _png(path, hw=(48, 64), seed=0):
    img = np.random.default_rng(seed).integers(0, 255, (*hw, 3), dtype=np.uint8)
    cv2.imwrite(str(path), img)


class TestCollectImages:
    def test_usable_images_and_what_is_left_out(self, tmp_path):
        for k in range(3):
            _png(tmp_path / f"b{k}.png", seed=k)
        (tmp_path / "notes.txt").write_text("not an image")
        _png(tmp_path / "whole.png")
        data = (tmp_path / "whole.png").read_bytes()
        (tmp_path / "broken.png").write_bytes(data[: len(data) // 2])
        (tmp_path / "whole.png").unlink()
        (tmp_path / ".hidden.png").write_bytes(b"")
        (tmp_path / "sub").mkdir()
        _png(tmp_path / "sub" / "deep.png")
        _png(tmp_path / "tiny.png", hw=(8, 8))
        imgs = collect_images(tmp_path)
        assert imgs.names == ["b0.png", "b1.png", "b2.png"]
        assert all(im.size == (48, 64) for im in imgs.images)
        skipped = dict(imgs.skipped)
        assert set(skipped) == {"broken.png", "notes.txt", "tiny.png"}
        assert "truncated" in skipped["broken.png"] and "JPEG or PNG" in skipped["notes.txt"]
        assert "too small" in skipped["tiny.png"]

    def test_too_few_images_names_the_count_and_the_left_out_files(self, tmp_path):
        _png(tmp_path / "a.png")
        _png(tmp_path / "b.png")
        (tmp_path / "c.tif").write_bytes(b"II*\x00")
        with pytest.raises(ConfigError, match=r"(?s)2 usable images .* at least 3 .*c\.tif: not a JPEG or PNG"):
            collect_images(tmp_path)

    def test_missing_folder(self, tmp_path):
        with pytest.raises(ConfigError, match="not found"):
            collect_images(tmp_path / "nope")

    def test_run_sfm_refuses_too_few_before_needing_colmap(self, tmp_path):
        (tmp_path / "photos").mkdir()
        _png(tmp_path / "photos" / "only.png")
        with pytest.raises(ConfigError, match="1 usable image"):
            run_sfm(tmp_path / "photos", tmp_path / "scene", progress=False)


class TestCameraGroups:
    @pytest.fixture
    def mixed(self, tmp_path):
        _png(tmp_path / "a.png")
        _png(tmp_path / "b.png", hw=(60, 80))
        _png(tmp_path / "c.png")
        _png(tmp_path / "d.png")
        return collect_images(tmp_path)

    def test_auto_groups_by_size_and_exif_focal(self, mixed):
        assert camera_groups(mixed, "auto", {}) == [["a.png", "c.png", "d.png"], ["b.png"]]
        exif = {"a.png": 500.0, "c.png": 500.0, "d.png": None, "b.png": None}
        assert camera_groups(mixed, "auto", exif) == [["a.png", "c.png"], ["b.png"], ["d.png"]]

    def test_single_needs_one_size(self, mixed):
        with pytest.raises(ConfigError, match=r"one image size.*64x48 \(3 images\), 80x60 \(1 image\)"):
            camera_groups(mixed, "single", {})

    def test_per_image(self, mixed):
        assert camera_groups(mixed, "per-image", {}) == [["a.png"], ["b.png"], ["c.png"], ["d.png"]]


class TestPairs:
    @pytest.mark.parametrize("n,block", [(1, 8), (2, 8), (7, 3), (16, 8), (23, 5)])
    def test_exhaustive_has_every_pair_once(self, n, block):
        names = [f"i{k:02d}" for k in range(n)]
        pairs = [p for b in exhaustive_pairs(names, block) for p in b]
        assert len(pairs) == n * (n - 1) // 2
        assert {frozenset(p) for p in pairs} == {frozenset(p) for p in itertools.combinations(names, 2)}

    def test_sequential_overlap_and_quadratic_steps(self):
        names = [f"f{k:03d}" for k in range(40)]
        plain = sequential_pairs(names, 3, quadratic=False)
        assert ("f000", "f003") in plain and ("f000", "f004") not in plain
        assert len(plain) == 37 * 3 + 2 + 1
        quad = set(sequential_pairs(names, 6))
        assert {("f000", "f016"), ("f000", "f032"), ("f010", "f018")} <= quad
        assert ("f000", "f012") not in quad and ("f039", "f040") not in quad
        assert all(names.index(a) < names.index(b) for a, b in quad)


class TestConfig:
    @pytest.mark.parametrize("kw,msg", [({"matcher": "vocab"}, "matcher"), ({"camera_model": "FISHEYE"}, "camera_model"),
                                        ({"min_images": 1}, "min_images"), ({"focal_factor": 0}, "focal_factor"),
                                        ({"max_features": 0}, "max_features"), ({"peak_threshold": -1}, "peak"),
                                        ({"retry_below": 1.5}, "retry_below"), ({"retry_min_inliers": 0}, "retry_min"),
                                        ({"retry_peak_threshold": 0}, "retry_peak"),
                                        ({"narrow_focal_factor": 0}, "narrow_focal")])
    def test_bad_settings(self, kw, msg):
        with pytest.raises(ConfigError, match=msg):
            SfMConfig(**kw)

    def test_auto_matcher(self):
        cfg = SfMConfig(exhaustive_max=50)
        assert cfg.matcher_for(50) == "exhaustive" and cfg.matcher_for(51) == "sequential"
        assert SfMConfig(matcher="sequential").matcher_for(5) == "sequential"

    def test_retry_only_below_the_share(self):
        cfg = SfMConfig()  # 0.8
        assert cfg.wants_retry(3, 16) and cfg.wants_retry(12, 16)
        assert not cfg.wants_retry(13, 16) and not cfg.wants_retry(16, 16)
        assert not SfMConfig(retry_below=0).wants_retry(0, 16)

    def test_retry_config_is_looser_and_final(self):
        cfg = SfMConfig()
        wide, narrow, none = cfg.retry_config(1.2), cfg.retry_config(5.0), cfg.retry_config(None)
        for r in (wide, narrow, none):
            assert r.peak_threshold == cfg.retry_peak_threshold < cfg.peak_threshold
            assert r.min_inliers == cfg.retry_min_inliers < cfg.min_inliers
            assert r.retry_below == 0 and not r.wants_retry(0, 16)
            assert (r.max_features, r.matcher, r.seed) == (cfg.max_features, cfg.matcher, cfg.seed)
        assert wide.refine_distortion and none.refine_distortion and not narrow.refine_distortion
        assert cfg.retry_config(2.0).refine_distortion is False  # the threshold itself is narrow
        loose = SfMConfig(peak_threshold=1e-4, min_inliers=5)  # a user's looser settings stay
        assert (loose.retry_config(1.0).peak_threshold, loose.retry_config(1.0).min_inliers) == (1e-4, 5)
        assert not SfMConfig(refine_distortion=False).retry_config(1.0).refine_distortion


class TestOutputsAndDependency:
    @pytest.fixture
    def photos(self, tmp_path):
        d = tmp_path / "photos"
        d.mkdir()
        for k in range(3):
            _png(d / f"p{k}.png", seed=k)
        return d

    def test_missing_pycolmap_says_how_to_install(self, photos, tmp_path, monkeypatch):
        real_import = builtins.__import__

        def fake(name, *a, **kw):
            if name == "pycolmap":
                raise ImportError("No module named 'pycolmap'")
            return real_import(name, *a, **kw)

        monkeypatch.setattr(builtins, "__import__", fake)
        with pytest.raises(DependencyError, match=r"aramvs\[sfm\]"):
            run_sfm(photos, tmp_path / "scene", progress=False)

    def test_non_empty_scene_is_refused(self, photos, tmp_path):
        pytest.importorskip("pycolmap", reason="pycolmap (the 'sfm' extra) is not installed")
        (tmp_path / "scene").mkdir()
        (tmp_path / "scene" / "mine.txt").write_text("user file")
        with pytest.raises(ConfigError, match="not empty"):
            run_sfm(photos, tmp_path / "scene", progress=False)
        assert (tmp_path / "scene" / "mine.txt").read_text() == "user file"

    def test_output_holding_the_photos_is_refused(self, photos, tmp_path):
        pytest.importorskip("pycolmap", reason="pycolmap (the 'sfm' extra) is not installed")
        with pytest.raises(ConfigError, match="contains the image folder"):
            run_sfm(photos, tmp_path, progress=False)
        with pytest.raises(ConfigError, match="must not contain each other"):
            run_sfm(photos, tmp_path / "s", work_dir=tmp_path / "s" / "w", progress=False)

    def test_foreign_work_folder_is_refused(self, photos, tmp_path):
        pytest.importorskip("pycolmap", reason="pycolmap (the 'sfm' extra) is not installed")
        (tmp_path / "w").mkdir()
        (tmp_path / "w" / "thesis.tex").write_text("x")
        with pytest.raises(ConfigError, match="not made by aramvs sfm"):
            run_sfm(photos, tmp_path / "s", work_dir=tmp_path / "w", progress=False)
        assert (tmp_path / "w" / "thesis.tex").exists()
