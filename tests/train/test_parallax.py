"""training/parallax.py: the image motion of a one-interval depth step matches the closed form
of a rectified stereo pair, and pixels without depth or outside every source get 0."""
from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def px(training_script):
    return training_script("parallax")


def _K(f=100.0, w=64, h=48):
    return np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])


def _E(tx=0.0):
    E = np.eye(4)
    E[0, 3] = -tx  # camera centre at x = tx
    return E


class TestParallaxPerInterval:
    def test_rectified_pair_closed_form(self, px):
        K, h, w = _K(), 48, 64
        depth = np.full((h, w), 5.0)
        b, unit = 0.2, 0.05
        par = px.parallax_per_interval(K, _E(), depth, unit, [(K, _E(b))])
        expect = 100.0 * b * (1 / 5.0 - 1 / 5.05)  # disparity f b / d before and after the step
        # the source sees the left part of the reference image shifted by f b / d = 4 px
        seen = np.arange(w) - 100.0 * b / 5.0 >= 0
        assert np.allclose(par[:, seen], expect, rtol=1e-9)
        assert (par[:, ~seen] == 0).all()

    def test_largest_over_sources_and_invalid_depth(self, px):
        K, h, w = _K(), 48, 64
        depth = np.full((h, w), 4.0)
        depth[0, 0] = np.nan
        depth[1, 1] = 0.0
        near = px.parallax_per_interval(K, _E(), depth, 0.1, [(K, _E(-0.1))])
        both = px.parallax_per_interval(K, _E(), depth, 0.1, [(K, _E(-0.1)), (K, _E(-0.3))])
        assert near[0, 0] == 0 and near[1, 1] == 0 and both[0, 0] == 0
        seen = both > 0
        assert (both[seen] >= near[seen] - 1e-12).all() and (both[10, 40] > 2.5 * near[10, 40])

    def test_no_source_motion_without_baseline(self, px):
        K, h, w = _K(), 48, 64
        par = px.parallax_per_interval(K, _E(), np.full((h, w), 3.0), 0.1, [(K, _E())])
        assert np.allclose(par, 0.0)


class TestMain:
    def test_missing_folders_named(self, px, tmp_path, capsys):
        assert px.main([str(tmp_path / "nocache"), str(tmp_path)]) == 2
        assert "scene cache" in capsys.readouterr().err
        assert px.main([str(tmp_path), str(tmp_path / "noruns")]) == 2
        assert "method runs" in capsys.readouterr().err
        assert px.main([str(tmp_path), str(tmp_path)]) == 2  # a folder without method runs
        assert "no method folder" in capsys.readouterr().err

    def test_no_matching_scene(self, px, tmp_path, capsys):
        (tmp_path / "cache").mkdir()
        (tmp_path / "runs" / "network").mkdir(parents=True)
        assert px.main([str(tmp_path / "cache"), str(tmp_path / "runs")]) == 2
        assert "no scene" in capsys.readouterr().err

    def test_table_of_a_two_view_scene(self, px, tmp_path):
        """Exact predictions score e1 0 in every bin, predictions two intervals off 100."""
        import json

        import cv2

        from aramvs.data.cams import Camera, write_cam
        from aramvs.data.pairs import write_pairs
        from aramvs.data.pfm import write_pfm

        h, w = 24, 32
        K = _K(40.0, w, h)
        scene = tmp_path / "cache" / "objects_s7_32x24_v2"
        for d in ("images", "cams", "depths"):
            (scene / d).mkdir(parents=True)
        v, u = np.mgrid[0:h, 0:w]
        depth = (3.0 + 0.05 * u + 0.02 * v).astype(np.float32)
        for vid, tx in ((0, 0.0), (1, 0.3)):
            cv2.imwrite(str(scene / "images" / f"{vid:08d}.png"), np.full((h, w, 3), 128, np.uint8))
            write_cam(scene / "cams" / f"{vid:08d}_cam.txt", Camera(K, _E(tx), 2.0, 6.0))
            write_pfm(scene / "depths" / f"{vid:08d}.pfm", depth)
        write_pairs(scene / "pair.txt", {0: [(1, 1.0)], 1: [(0, 1.0)]})
        from aramvs.eval.depth import percentile_interval

        unit = float(percentile_interval(depth)[0])
        for method, off in (("exact", 0.0), ("off", 2.0 * unit)):
            d = tmp_path / "runs" / method / "objects_s7" / "depth" / "depth_est"
            d.mkdir(parents=True)
            for vid in (0, 1):
                write_pfm(d / f"{vid:08d}.pfm", depth + off)
        out = tmp_path / "table.json"
        assert px.main([str(tmp_path / "cache"), str(tmp_path / "runs"), "--out", str(out)]) == 0
        t = json.loads(out.read_text())
        for fam in ("objects", "all"):
            assert t[fam]["pixels"] == 2 * h * w
            assert sum(t[fam]["share"]) == pytest.approx(100.0, abs=0.2)
            assert t[fam]["e1_exact_all"] == 0.0 and t[fam]["e1_off_all"] == 100.0
            assert all(x in (None, 100.0) for x in t[fam]["e1_off"])
