"""training/ablate_export.py: an ablation run's last checkpoint as weights only, and its summary line."""
from __future__ import annotations

import json

import pytest
import torch

from aramvs.checkpoint import load_checkpoint, save_checkpoint


@pytest.fixture(scope="module")
def export(training_script):
    return training_script("ablate_export")


def _run(tmp_path, val: bool):
    run = tmp_path / "ablate_full"
    (run / "ckpt").mkdir(parents=True)
    save_checkpoint(run / "ckpt" / "last.pt", {
        "model_config": {"planes": [16, 8]}, "model": {"w": torch.ones(2)}, "step": 40,
        "train_config": {"lr": 3e-4}, "optimizer": {"state": {0: torch.zeros(2)}}})
    with open(run / "train_log.jsonl", "w", encoding="utf-8") as f:
        for s in range(1, 41):
            f.write(json.dumps({"step": s, "loss": float(s), "sec": 0.25}) + "\n")
        if val:
            f.write(json.dumps({"step": 40, "val": {"all": {"e1": 0.4761}}}) + "\n")
    return run


def test_weights_only_with_step_and_origin(export, tmp_path, capsys):
    run = _run(tmp_path, val=True)
    assert export.main([str(run), str(tmp_path / "w.pt"), "full", ""]) == 0
    ck = load_checkpoint(tmp_path / "w.pt")
    assert "optimizer" not in ck and ck["step"] == 40 and torch.equal(ck["model"]["w"], torch.ones(2))
    assert ck["meta"]["summary"] == "ablation full: step 40, from scratch"
    line = capsys.readouterr().out
    # the median of the last 20 logged losses (21..40) and the last validation
    assert "step 40" in line and "loss 30.500" in line and "sec/step 0.250" in line and "47.61 %" in line


def test_origin_and_a_run_without_validation(export, tmp_path, capsys):
    run = _run(tmp_path, val=False)
    assert export.main([str(run), str(tmp_path / "w.pt"), "full", "from bundled"]) == 0
    assert load_checkpoint(tmp_path / "w.pt")["meta"]["summary"].endswith("from bundled")
    assert "last val e1 -" in capsys.readouterr().out


def test_usage(export, capsys):
    assert export.main(["only-one"]) == 2
    assert "RUN_DIR DEST.pt NAME" in capsys.readouterr().err
