"""``aramvs bench`` (aramvs.bench.ops): dtype and op checks, a 16-bit cost-volume run."""
from __future__ import annotations

import dataclasses
import json

import pytest
import torch

from aramvs.bench import ops
from aramvs.bench.cases_cost_volume import CostVolumeCase, make_inputs
from aramvs.kernels import _launch


class TestBenchOps:
    def test_unknown_op_is_named(self):
        with pytest.raises(SystemExit, match="unknown op.*cost_volumes"):
            ops.main(["--device", "cpu", "--ops", "cost_volumes"])

    def test_16_bit_dtype_only_for_the_cost_volume(self):
        with pytest.raises(SystemExit, match="--dtype bfloat16: not an input type of depth_regression"):
            ops.main(["--device", "cpu", "--ops", "depth_regression", "--dtype", "bfloat16"])

    def test_16_bit_cases_are_the_float32_ones_rounded(self):
        case = CostVolumeCase("c", 1, 2, 5, 3, 6, 7, per_pixel=True)
        full = make_inputs(case, seed=3)
        half = make_inputs(case, dtype=torch.bfloat16, seed=3, requires_grad=True)
        assert half["ref_feat"].dtype == half["src_feats"].dtype == torch.bfloat16
        assert half["depth"].dtype == half["ref_proj"].dtype == torch.float32
        assert torch.equal(half["src_feats"], full["src_feats"].bfloat16())
        assert torch.equal(half["depth"], full["depth"])
        assert all(half[k].requires_grad for k in ("ref_feat", "src_feats", "depth"))

    @pytest.mark.skipif(not _launch.available("cpu"), reason="Warp cannot run on the CPU here")
    def test_bfloat16_cost_volume_row(self, tmp_path):
        r = ops.measure("cost_volume", "train-stage4", "warp", "cpu", "bfloat16", reps=1)
        assert r["dtype"] == "bfloat16" and r["fwd_ms"] > 0 and r["bwd_ms"] > 0
        # features and volume at 2 bytes, the float32 hypotheses at 4
        case = ops.OPS["cost_volume"].cases["train-stage4"]
        n = case.H * case.W
        assert r["min_bytes"] == 2 * (n * case.C * case.D + n * case.C * (case.V + 1)) + 4 * n * case.D
        json.dumps(r)

    @pytest.mark.skipif(not _launch.available("cpu"), reason="Warp cannot run on the CPU here")
    def test_channels_last_rows(self, monkeypatch):
        seen = []
        real = ops.OPS["cost_volume"].run

        def spy(inputs, backend):
            out = real(inputs, backend)
            seen.append((inputs.get("channels_last"), out.is_contiguous(memory_format=torch.channels_last_3d)))
            return out

        monkeypatch.setitem(ops.OPS, "cost_volume", dataclasses.replace(ops.OPS["cost_volume"], run=spy))
        r = ops.measure("cost_volume", "train-stage4", "warp", "cpu", "bfloat16", reps=1, channels_last=True)
        assert r["channels_last"] is True and r["bwd_ms"] > 0
        assert seen and all(s == (True, True) for s in seen)


@pytest.mark.skipif(not _launch.available("cpu"), reason="needs Warp's CPU backend")
class TestCvSamplerBench:
    def test_one_case_table_and_rows(self, tmp_path, capsys):
        """bench/cv_sampler.py times torch, the exact and the texture forward in one run and
        measures the texture's difference; on the CPU (software sampling) it is rounding."""
        from bench import cv_sampler

        out = tmp_path / "s.json"
        assert cv_sampler.main(["--device", "cpu", "--cases", "train-stage1", "--dtypes", "bfloat16",
                                "--reps", "1", "--json", str(out)]) == 0
        printed = capsys.readouterr().out
        assert "| train-stage1 | bfloat16 |" in printed and "device:" in printed
        (row,) = json.loads(out.read_text())["rows"]
        assert all(row[k] > 0 for k in ("torch_ms", "exact_ms", "texture_ms"))
        assert row["tex_vs_exact_rel"] < row["rounding_rel"] < 1e-2
        assert row["tex_vs_exact_f32_rel"] < 1e-4
