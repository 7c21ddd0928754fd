"""bench/compare_depths.py: agreement of two inference folders in depth intervals."""
from __future__ import annotations

import json

import numpy as np
import pytest

from aramvs.data.pfm import read_pfm, write_pfm
from bench.compare_depths import compare, main
from _pipelinefixtures import exact_depth_folder


class TestCompareDepths:
    def test_identical_folders_agree_everywhere(self, scene, tmp_path):
        ref = exact_depth_folder(scene, tmp_path / "a")
        r = compare(ref, ref)
        assert r["views"] == 6 and r["within_1"] == 1.0 and r["within_1_min_view"] == 1.0

    def test_shifted_view_and_nan_pixels_count_as_disagreement(self, scene, tmp_path):
        ref = exact_depth_folder(scene, tmp_path / "a")
        other = exact_depth_folder(scene, tmp_path / "b")
        names = sorted(p.name for p in (ref / "depth_est").glob("*.pfm"))
        d = read_pfm(other / "depth_est" / names[0]).astype(np.float32)
        valid = np.isfinite(d) & (d > 0)
        lo, hi = np.percentile(d[valid], [1, 99])
        step = (hi * 1.05 - lo * 0.95) / 128
        write_pfm(other / "depth_est" / names[0], d + 2 * step)  # 2 intervals off: outside 1, inside 3
        d1 = read_pfm(other / "depth_est" / names[1]).astype(np.float32)
        rows = np.argwhere(np.isfinite(d1) & (d1 > 0))[:100]
        d1[rows[:, 0], rows[:, 1]] = np.nan
        write_pfm(other / "depth_est" / names[1], d1)
        r = compare(ref, other)
        v = {x["view"]: x for x in r["per_view"]}
        assert v[names[0][:-4]]["within_1"] == pytest.approx(0.0, abs=0.01)
        assert v[names[0][:-4]]["within_3"] == pytest.approx(1.0, abs=0.01)
        n1 = v[names[1][:-4]]["pixels"]
        assert v[names[1][:-4]]["within_1"] == pytest.approx(1 - 100 / n1)
        assert r["within_1_min_view"] < 0.02 and 0.5 < r["within_1"] < 0.9

    def test_cli_writes_json_and_names_a_missing_view(self, scene, tmp_path, capsys):
        ref = exact_depth_folder(scene, tmp_path / "a")
        other = exact_depth_folder(scene, tmp_path / "b")
        assert main([str(ref), str(other), "--json", str(tmp_path / "r.json")]) == 0
        assert "within 1 interval 100.00 %" in capsys.readouterr().out
        assert json.loads((tmp_path / "r.json").read_text())["views"] == 6
        first = sorted((other / "depth_est").glob("*.pfm"))[0]
        first.unlink()
        with pytest.raises(SystemExit, match=first.name):
            compare(ref, other)
