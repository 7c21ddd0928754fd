"""training/parallax.py: the image motion of a one-interval depth step matches the closed form
of a rectified stereo pair, and pixels without depth or outside every source get 0."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def px():
    spec = importlib.util.spec_from_file_location("parallax", ROOT / "training" / "parallax.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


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
        par = px.parallax_per_interval(K, _E(), depth, unit, [(K, _E(b))], (h, w))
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
        near = px.parallax_per_interval(K, _E(), depth, 0.1, [(K, _E(-0.1))], (h, w))
        both = px.parallax_per_interval(K, _E(), depth, 0.1, [(K, _E(-0.1)), (K, _E(-0.3))], (h, w))
        assert near[0, 0] == 0 and near[1, 1] == 0 and both[0, 0] == 0
        seen = both > 0
        assert (both[seen] >= near[seen] - 1e-12).all() and (both[10, 40] > 2.5 * near[10, 40])

    def test_no_source_motion_without_baseline(self, px):
        K, h, w = _K(), 48, 64
        par = px.parallax_per_interval(K, _E(), np.full((h, w), 3.0), 0.1, [(K, _E())], (h, w))
        assert np.allclose(par, 0.0)


class TestMain:
    def test_missing_folders_named(self, px, tmp_path, capsys):
        assert px.main([str(tmp_path / "nocache"), str(tmp_path)]) == 2
        assert "scene cache" in capsys.readouterr().err
        assert px.main([str(tmp_path), str(tmp_path / "noruns")]) == 2
        assert "method runs" in capsys.readouterr().err

    def test_no_matching_scene(self, px, tmp_path, capsys):
        (tmp_path / "cache").mkdir()
        (tmp_path / "runs" / "network").mkdir(parents=True)
        assert px.main([str(tmp_path / "cache"), str(tmp_path / "runs")]) == 2
        assert "no scene" in capsys.readouterr().err
