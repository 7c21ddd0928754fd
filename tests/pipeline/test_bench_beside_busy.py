"""bench/beside_busy.py: `aramvs infer`'s host steps alone and beside a busy thread."""
from __future__ import annotations

import re

import pytest

from aramvs.kernels import _launch
from bench import beside_busy


def _rows(printed: str) -> dict[str, list[float]]:
    rows = {}
    for line in printed.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) >= 2 and all(re.fullmatch(r"[0-9.]+(, [0-9.]+)*|-", c) for c in cells[1:]):
            rows[cells[0]] = [float(x) for c in cells[1:] if c != "-" for x in c.split(", ")]
    return rows


class TestBesideBusy:
    def test_every_step_alone_and_beside(self, scene, capsys):
        import torch

        threads = torch.get_num_threads()
        assert beside_busy.main([str(scene), "--reps", "2", "--busy", "1"]) == 0
        # the process is left as it was (a test after it that compares runs across processes
        # needs torch's thread count unchanged)
        assert torch.get_num_threads() == threads
        printed = capsys.readouterr().out
        assert printed.startswith("device: ") and ("| step (of 2) | alone ms, median | max | beside 1 busy thread(s) ms, "
                                                   "median | max |") in printed
        rows = _rows(printed)
        assert {"camera check, torch (~50 calls)", "camera check, numpy (6 calls)", "a cached item (load_item)",
                "the scene opened (open_scene)"} <= set(rows)
        assert any(k.endswith("image and mask headers (image_sizes)") for k in rows)
        assert any(k.endswith("camera files (read_cam)") for k in rows)
        assert all(len(v) == 4 and min(v) >= 0 and v[1] >= v[0] and v[3] >= v[2] for v in rows.values())

    @pytest.mark.skipif(not _launch.available("cpu"), reason="Warp's CPU backend is not installed")
    def test_the_scene_beside_warps_import(self, scene, capsys):
        assert beside_busy.main([str(scene), "--beside-warp", "1"]) == 0
        rows = _rows(capsys.readouterr().out)
        assert len(rows["alone"]) == 1 and len(rows["beside Warp's import and init"]) == 2
