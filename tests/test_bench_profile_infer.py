"""bench/profile_infer.py: the per-part breakdown of whole-model inference.

Run in a subprocess: the profiler wraps the model modules' functions in place.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bench.profile_infer", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


class TestProfileInfer:
    def test_every_part_and_the_total_on_the_cpu(self):
        r = _run("--size", "192x128:3", "--reps", "1")
        assert r.returncode == 0, r.stderr
        out = r.stdout
        assert "192x128 N=3 planes (16, 64, 16, 8)" in out and "amp off" in out
        for part in ("features (ASPFNet)", "ADRP (SCN)", "stage 1 cost volume (D=16)", "stage 2 cost volume (D=64)",
                     "stage 4 3D U-Net", "stage 4 regression", "other (checks, ranges, upsampling)"):
            assert f"| {part} |" in out, part
        total = [ln for ln in out.splitlines() if ln.startswith("| **total**")]
        assert len(total) == 1 and float(total[0].split("|")[2]) > 0

    @pytest.mark.skipif(torch.cuda.is_available(), reason="the error is for machines without a GPU")
    def test_cuda_without_a_gpu_is_a_clear_error(self):
        r = _run("--device", "cuda", "--size", "192x128:3")
        assert r.returncode == 2
        assert "--device cuda: torch sees no CUDA device" in r.stderr
        assert "Traceback" not in r.stderr
