"""training/plot_progress.py: the training chain's e1 as a table and a curve."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tool(training_script):
    return training_script("plot_progress")


def _write(tmp_path, models):
    p = tmp_path / "progress.json"
    p.write_text(json.dumps({"about": "test", "models": models}), encoding="utf-8")
    return p


class TestProgress:
    def test_table_changes(self, tool, tmp_path):
        p = _write(tmp_path, [{"model": "a", "gpu_steps": 0, "val": 40.0, "test": 50.0},
                              {"model": "b", "gpu_steps": 100, "val": 35.5, "test": None}])
        table = tool.progress_table(tool.load_progress(p))
        rows = table.strip().splitlines()
        assert rows[2] == "| a | 0 | 40.00 | - | 50.0 | - |"
        assert rows[3] == "| b | 100 | 35.50 | -4.50 | - | - |"

    def test_png(self, tool, tmp_path):
        import cv2

        p = _write(tmp_path, [{"model": "a", "gpu_steps": 0, "val": 40.0, "test": 50.0},
                              {"model": "b", "gpu_steps": 100, "val": 35.5, "test": 45.0}])
        out = tool.progress_png(tool.load_progress(p), tmp_path / "p.png")
        img = cv2.imread(str(out))
        assert img.shape == (360, 720, 3)
        assert (img < 250).any(axis=2).mean() > 0.01  # lines and text were drawn

    def test_committed_file(self, tool):
        models = tool.load_progress(ROOT / "docs" / "tables" / "validation_progress.json")
        assert models[0]["gpu_steps"] == 0

    @pytest.mark.parametrize("doc, message", [
        ({"models": []}, "non-empty 'models'"),
        ({"models": [{"model": "a", "gpu_steps": 0, "val": 1.0}]}, "models[0] lacks test"),
        ({"models": [{"model": "a", "gpu_steps": 5, "val": 1.0, "test": 1.0},
                     {"model": "b", "gpu_steps": 4, "val": 1.0, "test": 1.0}]}, "fewer gpu_steps"),
    ])
    def test_errors(self, tool, tmp_path, doc, message):
        p = tmp_path / "bad.json"
        p.write_text(json.dumps(doc), encoding="utf-8")
        with pytest.raises(SystemExit, match=re.escape(message)):
            tool.load_progress(p)

    def test_unreadable(self, tool, tmp_path):
        p = tmp_path / "x.json"
        p.write_text("{", encoding="utf-8")
        with pytest.raises(SystemExit, match="x.json: cannot read"):
            tool.load_progress(p)
