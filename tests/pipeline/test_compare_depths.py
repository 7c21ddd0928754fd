"""bench/compare_depths.py: agreement of two inference folders in depth intervals."""
from __future__ import annotations

import json

import numpy as np
import pytest

from aramvs.data.pfm import read_pfm, write_pfm
from bench.compare_depths import compare, main
from _pipelinefixtures import exact_depth_folder


def _first_view(folder):
    """(the folder's map names, its first depth map, the map's valid pixels, its depth interval
    by the comparison's rule)."""
    names = sorted(p.name for p in (folder / "depth_est").glob("*.pfm"))
    d = read_pfm(folder / "depth_est" / names[0]).astype(np.float32)
    valid = np.isfinite(d) & (d > 0)
    lo, hi = np.percentile(d[valid], [1, 99])
    return names, d, valid, (hi * 1.05 - lo * 0.95) / 128


class TestCompareDepths:
    def test_identical_folders_agree_everywhere(self, scene, tmp_path):
        ref = exact_depth_folder(scene, tmp_path / "a")
        r = compare(ref, ref)
        assert r["views"] == 6 and r["within_1"] == 1.0 and r["within_1_min_view"] == 1.0

    def test_shifted_view_and_nan_pixels_count_as_disagreement(self, scene, tmp_path):
        ref = exact_depth_folder(scene, tmp_path / "a")
        other = exact_depth_folder(scene, tmp_path / "b")
        names, d, valid, step = _first_view(other)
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

    def test_min_confidence_counts_only_confident_reference_pixels(self, scene, tmp_path, capsys):
        ref = exact_depth_folder(scene, tmp_path / "a")
        other = exact_depth_folder(scene, tmp_path / "b")
        names, d, valid, step = _first_view(other)
        # the left half of view 0 is wrong by 2 intervals, and the reference is unsure there
        bad = np.zeros_like(valid)
        bad[:, : d.shape[1] // 2] = True
        write_pfm(other / "depth_est" / names[0], np.where(bad, d + 2 * step, d))
        write_pfm(ref / "confidence" / names[0], np.where(bad, 0.2, 0.9).astype(np.float32))
        plain, loose, strict = (compare(ref, other, c) for c in (0.0, 0.1, 0.5))
        assert plain["within_1"] < 1 and loose["within_1"] == plain["within_1"] and loose["kept"] == 1.0
        assert strict["within_1"] == 1.0 and strict["within_1_min_view"] == 1.0
        n_valid = sum(v["pixels"] for v in plain["per_view"])
        assert strict["kept"] == pytest.approx(1 - int((bad & valid).sum()) / n_valid)
        assert main([str(ref), str(other), "--min-confidence", "0,0.5", "--json", str(tmp_path / "r.json")]) == 0
        printed = capsys.readouterr().out.splitlines()
        assert len(printed) == 2 and "pixels of confidence >= 0.5" in printed[1] and "within 1 interval 100.00 %" in printed[1]
        assert [r["min_confidence"] for r in json.loads((tmp_path / "r.json").read_text())] == [0.0, 0.5]

    def test_min_confidence_bad_values_and_missing_maps(self, scene, tmp_path):
        ref = exact_depth_folder(scene, tmp_path / "a")
        for bad in ("x", "1.5", ""):
            with pytest.raises(SystemExit, match="2"):
                main([str(ref), str(ref), "--min-confidence", bad])
        first = sorted((ref / "confidence").glob("*.pfm"))[0]
        first.unlink()
        assert compare(ref, ref)["within_1"] == 1.0  # no threshold: confidence not read
        with pytest.raises(SystemExit, match=first.name):
            compare(ref, ref, 0.5)
