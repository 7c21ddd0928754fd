"""bench/issue_targets.py: issue 12's verdicts from one round's files."""
from __future__ import annotations

import json

import pytest

from bench import issue_targets
from bench.issue_targets import Targets, collect


def _pipe_row(what, backend, ms, peak, amp="bf16", cl="on"):
    return {"what": what, "backend": backend, "amp": amp, "channels_last": cl, "ms": ms, "peak_mib": peak,
            "depth_diff_vs_off": None}


def _op_row(op, case, backend, fwd, bwd, dtype="float32"):
    return {"op": op, "case": case, "backend": backend, "device": "cuda", "dtype": dtype, "fwd_ms": fwd,
            "bwd_ms": bwd, "fwd_peak_mb": 10, "train_peak_mb": 20}


INF = "infer 1280x960 N=7 planes (16, 64, 16, 8)"
TRAIN = "train step 640x512 N=3 B=4 planes (16,48,16,8)"


def _write_round(d, *, warp_ms=44.0, torch_ms=104.0, peak=1514, train=(169.0, 117.0), tanks_peak=4435,
                 cv2=((17.8, 2.1), (35.5, 11.0)), reg_bwd=(0.40, 0.31), e2e=(74, 78, 71), fuse=(2.32, 0.99, 40.1),
                 within=0.9978):
    info = {"date": "2026-12-25", "card": "NVIDIA H100 80GB HBM3", "driver": "580", "torch": "2.11", "warp": "1.19",
            "commit": "abc1234"}
    (d / "targets_pipeline.json").write_text(json.dumps(dict(info, rows=[
        _pipe_row(INF, "torch", torch_ms, 5192), _pipe_row(INF, "warp", warp_ms, peak),
        _pipe_row(TRAIN, "torch", train[0], 12663), _pipe_row(TRAIN, "warp", train[1], 7059)])))
    (d / "targets_tanks.json").write_text(json.dumps(dict(info, rows=[
        _pipe_row("infer 1920x1024 N=11 planes (16, 128, 32, 16)", "warp", 124.3, tanks_peak)])))
    small = []
    for case in ("dtu-stage2", "train-stage2"):
        small += [_op_row("depth_regression", case, "torch", 0.2, reg_bwd[0]),
                  _op_row("depth_regression", case, "warp", 0.1, reg_bwd[1])]
    small += [_op_row("adia_hypotheses", "dtu-stage3", "torch", 0.3, 0.64),
              _op_row("adia_hypotheses", "dtu-stage3", "warp", 0.16, 0.36)]
    (d / "targets_small_ops.json").write_text(json.dumps({"header": "h", "bandwidth_gbs": 1, "rows": small}))
    (fwd_t, fwd_w), (bwd_t, bwd_w) = cv2
    (d / "targets_cv.json").write_text(json.dumps({"header": "h", "bandwidth_gbs": 1, "rows": [
        _op_row("cost_volume", "dtu-stage2", "torch", fwd_t, bwd_t, "bfloat16"),
        _op_row("cost_volume", "dtu-stage2", "warp", fwd_w, bwd_w, "bfloat16"),
        _op_row("cost_volume", "train-stage3", "torch", 3.0, 6.0, "bfloat16"),
        _op_row("cost_volume", "train-stage3", "warp", 1.0, 2.0, "bfloat16")]}))
    (d / "targets_e2e.txt").write_text("".join(
        f"run e{k}: end to end (opening the scene, reading images, network, writing files): 3.6 s, {ms} ms a view\n"
        for k, ms in enumerate(e2e, 1)))
    runs = [("1", "warp", "cuda:0", fuse[0]), ("2", "warp", "cuda:0", fuse[1]), ("cpu", "auto", "cpu", fuse[2])]
    (d / "targets_fuse.txt").write_text("".join(
        f"run {k}: backend {be}, wrote 46774034 points to /tmp/f_{k}.ply fusion of 49 views on {dev}: {s:.2f} s "
        f"(reading the maps and images 1.02 s, writing masks and PLY 3.65 s) \n" for k, be, dev, s in runs))
    agree = {"views": 49, "within_1": within, "within_3": 0.9995, "within_1_min_view": 0.9852,
             "within_1_median_view": 0.9992, "per_view": []}
    (d / "targets_agree_f32.json").write_text(json.dumps(agree))
    (d / "targets_agree_bf16.json").write_text(json.dumps(dict(agree, within_1=0.87)))


def _verdicts(record) -> dict[str, bool | None]:
    return {v["target"]: v["met"] for v in record["targets"]}


class TestIssueTargets:
    def test_all_met(self, tmp_path, capsys):
        _write_round(tmp_path)
        assert issue_targets.main([str(tmp_path), "--json", str(tmp_path / "rec.json")]) == 0
        printed = capsys.readouterr().out
        assert printed.startswith("device: NVIDIA H100 80GB HBM3; driver 580; torch 2.11; warp 1.19; commit abc1234")
        assert "11 of 11 targets met" in printed
        assert "| 87.00 % (worst view 98.52 %) | reported |" in printed
        rec = json.loads((tmp_path / "rec.json").read_text())
        v = _verdicts(rec)
        assert all(m is True for k, m in v.items() if "no target" not in k)
        assert v["Warp bf16 within one interval of torch float32 (no target)"] is None
        by = {t["target"]: t["measured"] for t in rec["targets"]}
        assert by["network against torch (same AMP, layout)"].startswith("2.36x")
        assert by["`aramvs infer` end to end, 49 views of dtu_scan24 at 1280x960"].startswith("74 ms (runs: 74, 78, 71)")
        assert by["fusion of the 1600x1216 depth maps on the GPU"] == "0.99 s (49 views); first run 2.32 s; CPU 40.10 s (backend auto)"
        assert {"what", "backend", "ms", "peak_mib"} <= set(rec["rows"][0])
        assert any(r["what"] == "cost_volume dtu-stage2 bwd (bfloat16)" and r["ms"] == 11.0 for r in rec["rows"])

    @pytest.mark.parametrize("change, target", [
        (dict(warp_ms=51.0, torch_ms=120.0), "network at the DTU setting"),
        (dict(peak=2600), "network peak memory"),
        (dict(torch_ms=80.0), "network against torch (same AMP, layout)"),
        (dict(train=(150.0, 117.0)), "training step against torch (bf16, B = 4)"),
        (dict(tanks_peak=8200), "Tanks-and-Temples setting peak"),
        (dict(cv2=((17.8, 2.3), (35.5, 11.0))), "stage-2 cost volume forward against torch (bf16, channels-last)"),
        (dict(cv2=((17.8, 2.1), (35.5, 12.0))), "stage-2 cost volume backward against torch (bf16, channels-last)"),
        (dict(reg_bwd=(0.40, 0.41)), "every op's backward against torch (every DTU and training case)"),
        (dict(e2e=(79, 81, 85)), "`aramvs infer` end to end, 49 views of dtu_scan24 at 1280x960"),
        (dict(fuse=(1.0, 2.0, 40.0)), "fusion of the 1600x1216 depth maps on the GPU"),
        (dict(within=0.9899), "Warp float32 within one interval of torch float32 (TF32 off)"),
    ])
    def test_each_miss_is_found(self, tmp_path, change, target):
        _write_round(tmp_path, **change)
        v = _verdicts(collect(tmp_path))
        assert v[target] is False
        assert [k for k, m in v.items() if m is False] == [target]

    def test_slow_backward_named(self, tmp_path):
        _write_round(tmp_path, reg_bwd=(0.40, 0.50))
        rec = collect(tmp_path)
        m = next(t["measured"] for t in rec["targets"] if t["target"].startswith("every op's backward"))
        assert "below: depth_regression dtu-stage2 0.80x, depth_regression train-stage2 0.80x" in m

    def test_missing_files_are_not_measured(self, tmp_path, capsys):
        (tmp_path / "targets_e2e.txt").write_text("run e1: end to end (...): 3.6 s, 70 ms a view\n")
        assert issue_targets.main([str(tmp_path)]) == 0
        printed = capsys.readouterr().out
        v = _verdicts(collect(tmp_path))
        assert v["`aramvs infer` end to end, 49 views of dtu_scan24 at 1280x960"] is True
        assert v["network at the DTU setting"] is None and v["fusion of the 1600x1216 depth maps on the GPU"] is None
        assert "not measured" in printed and "1 of 11 targets met" in printed

    def test_cpu_target(self, tmp_path):
        cpu = tmp_path / "cpu.json"
        cpu.write_text(json.dumps({"card": "AMD EPYC (2 cores)", "rows": [
            _pipe_row("infer 640x512 N=3 planes (16, 64, 16, 8)", "auto", 2430.0, 340, amp="off", cl="on")]}))
        v = collect(tmp_path, cpu, Targets())
        assert v["targets"][-1]["met"] is True and v["targets"][-1]["measured"].startswith("2.43 s (auto, AMD EPYC")
        assert collect(tmp_path, cpu, Targets(cpu_s_per_view=2.0))["targets"][-1]["met"] is False

    def test_bad_arguments(self, tmp_path):
        with pytest.raises(SystemExit, match="2"):
            issue_targets.main([str(tmp_path / "nope")])
        with pytest.raises(SystemExit, match="2"):
            issue_targets.main([str(tmp_path), "--cpu-pipeline", str(tmp_path / "nope.json")])
