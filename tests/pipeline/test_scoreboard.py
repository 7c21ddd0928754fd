"""aramvs infer --method planesweep, mask scores of a fused folder, and aramvs scoreboard end to end."""
from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from aramvs.cli.main import main as cli
from aramvs.data.pfm import read_pfm

from _pipelinefixtures import exact_depth_folder


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from aramvs.synth import generate_scene, preset

    cfg = preset("tiny", seed=12, num_views=5, width=96, height=64)
    return generate_scene(cfg, tmp_path_factory.mktemp("s") / "tiny", progress=False)


def test_infer_planesweep_writes_the_network_layout(scene, tmp_path, capsys):
    out = tmp_path / "ps"
    assert cli(["infer", str(scene), "--method", "planesweep", "--planes", "24", "--window", "5", "--out", str(out),
                "--num-src", "2", "--device", "cpu", "--no-progress"]) == 0
    for sub, name in (("depth_est", "00000000.pfm"), ("confidence", "00000000.pfm"), ("depth_est", "00000000.png"),
                      ("confidence", "00000000.png"), ("cams", "00000000_cam.txt"), ("images", "00000000.png")):
        assert (out / sub / name).is_file(), f"{sub}/{name}"
    d = read_pfm(out / "depth_est" / "00000004.pfm")
    c = read_pfm(out / "confidence" / "00000004.pfm")
    assert d.shape == c.shape == (64, 96)  # no padding, native size
    assert np.isfinite(d).all() and ((c >= 0) & (c <= 1)).all()
    assert json.loads((out / "infer_config.json").read_text())["model_config"]["method"] == "planesweep"
    # fusion is the same code for every method
    assert cli(["fuse", "--depth", str(out), "--out", str(tmp_path / "ps.ply"), "--no-progress", "--min-views", "1"]) == 0
    assert (tmp_path / "ps_masks" / "00000000.png").is_file()
    # another window into the same folder is refused, not mixed
    capsys.readouterr()
    assert cli(["infer", str(scene), "--method", "planesweep", "--planes", "24", "--window", "7", "--out", str(out),
                "--num-src", "2", "--device", "cpu", "--no-progress"]) == 2
    assert "another inference" in capsys.readouterr().err
    assert cli(["infer", str(scene), "--method", "planesweep", "--planes", "24,8", "--out", str(tmp_path / "x"),
                "--device", "cpu"]) == 2
    assert "--planes" in capsys.readouterr().err


def test_mask_scores_of_an_exact_reconstruction(scene, tmp_path):
    """GT depth fused, scored against the scene's own masks given at twice the size: every kept
    pixel has a true depth (precision 1) and the fused surface lies in the hull."""
    from aramvs.pipeline.fuse import fuse_folder
    from aramvs.pipeline.masks import MaskScoreConfig, score_mask_folder

    dep = exact_depth_folder(scene, tmp_path / "gt")
    fuse_folder(dep, tmp_path / "cloud.ply", scene_dir=scene, progress=False)
    big = tmp_path / "masks2x"
    big.mkdir()
    for p in sorted((scene / "masks").glob("*.png")):
        m = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(big / p.name), cv2.resize(m, (m.shape[1] * 2, m.shape[0] * 2), interpolation=cv2.INTER_NEAREST))
    s = score_mask_folder(tmp_path / "cloud.ply", scene, big, config=MaskScoreConfig(scale=0.5, offset=(0, 0)))
    assert s["views"] == 5 and s["hull_views"] == 5 and len(s["per_view"]) == 5
    assert s["precision"] > 0.99
    assert 0.3 < s["coverage"] <= 1.0
    assert s["hull_share"] > 0.95 and s["determined"] > 0.5 * s["points"]
    # an empty object mask in one view carves the hull away where that view sees the points
    empty = tmp_path / "masks_empty"
    empty.mkdir()
    for p in sorted(big.glob("*.png")):
        m = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(empty / p.name), m * 0 if p.stem.endswith("2") else m)
    e = score_mask_folder(tmp_path / "cloud.ply", scene, empty, config=MaskScoreConfig(scale=0.5, offset=(0, 0)))
    assert e["hull_share"] < s["hull_share"] - 0.2
    from aramvs.errors import SceneFormatError

    with pytest.raises(SceneFormatError, match="kept masks"):
        score_mask_folder(tmp_path / "none.ply", scene, big)


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


@pytest.mark.slow
def test_scoreboard_runs_both_methods_and_resumes(tmp_path, capsys):
    out = tmp_path / "table"
    args = ["scoreboard", "--out", str(out), "--scenes", "1", "--size", "64x64", "--views", "3", "--num-src", "2",
            "--planes", "12", "--network-planes", "8,8,4,4", "--min-views", "1", "--dtu", "none", "--device", "cpu", "--no-progress"]
    assert cli(args) == 0
    doc = json.loads((out / "scoreboard.json").read_text())
    rows = {(r["method"], r["split"]): r for r in doc["rows"]}
    for method in ("network", "planesweep"):
        for split in ("objects", "room", "weak", "all"):
            r = rows[(method, split)]
            assert all(_finite(r[k]) for k in ("epe", "e1", "e3", "abs_rel", "delta_1")), r
    assert _finite(rows[("network", "all")]["p_num_d"]) and _finite(rows[("network", "all")]["aog"])
    ps = rows[("planesweep", "all")]
    assert ps["points"] > 0 and _finite(ps["accuracy"]) and _finite(ps["completeness"])
    assert doc["test_seeds"] == {"objects": [1000], "room": [1300], "weak": [1600]}
    md = (out / "scoreboard.md").read_text()
    assert "| network | objects | 1 |" in md and "| planesweep | all | 3 |" in md
    assert "0.292 | 0.334 | 0.313" in md and "not comparable one to one" in md
    # every job records where its time went, phase by phase, and the page tabulates it
    res = sorted((out / "runs").rglob("result.json"))
    assert len(res) == 6
    for p in res:
        sec = json.loads(p.read_text())["seconds"]
        phases = {"render", "infer", "fuse", "depth_eval", "cloud_eval"} | (
            {"model_eval"} if p.parent.parent.name == "network" else set())
        assert set(sec) == phases and all(v >= 0 for v in sec.values()), (p, sec)
        assert sec["infer"] > 0
    assert doc["seconds"]["planesweep"]["objects_s1000"]["fuse"] >= 0
    assert "## Time per job" in md and "| network | synthetic | 3 |" in md
    # a rerun skips every finished job: the results stay untouched
    stamps = [p.stat().st_mtime_ns for p in res]
    capsys.readouterr()
    assert cli(args) == 0
    assert [p.stat().st_mtime_ns for p in res] == stamps
    # other settings into the same folder are refused with a message naming the file
    assert cli([a if a != "12" else "16" for a in args]) == 2
    assert "result.json" in capsys.readouterr().err


def test_job_order_takes_one_scene_of_each_family_in_turn():
    from aramvs.pipeline.scoreboard import job_order

    scenes = [("objects", 0), ("objects", 1), ("objects", 2), ("room", 0), ("weak", 0), ("weak", 1)]
    assert job_order(scenes) == [("objects", 0), ("room", 0), ("weak", 0), ("objects", 1), ("weak", 1),
                                 ("objects", 2)]
    assert job_order([]) == []


def test_a_run_cut_short_leaves_the_table_of_the_jobs_it_finished(tmp_path, monkeypatch):
    import aramvs.pipeline.scoreboard as sb

    calls = []

    def fake_job(method, model, scene_dir, run_dir, config, *, clock=None, **kw):
        calls.append(run_dir.name)
        if len(calls) == 3:
            raise RuntimeError("machine taken back")
        clock.lap("infer")
        return {"e1": 0.1 * len(calls), "epe": 1.0, "e3": 0.05, "abs_rel": 0.01, "delta_1": 0.99}

    monkeypatch.setattr(sb, "_synthetic_job", fake_job)
    monkeypatch.setattr(sb, "cached_scene", lambda sc, cache, device: tmp_path / "scene")
    cfg = sb.ScoreboardConfig(scenes=2, size=(64, 64), num_views=3, num_src=2, methods=("planesweep",))
    out = tmp_path / "table"
    with pytest.raises(RuntimeError, match="taken back"):
        sb.run_scoreboard(out, cfg, progress=False)
    # the first family's first scene, then the second family's: not two object scenes
    assert calls == ["objects_s1000", "room_s1300", "weak_s1600"]
    doc = json.loads((out / "scoreboard.json").read_text())
    assert doc["jobs"] == {"done": 2, "total": 6}
    rows = {r["split"]: r for r in doc["rows"]}
    assert set(rows) == {"objects", "room", "all"} and rows["room"]["e1"] == pytest.approx(0.2)
    assert "Partial: 2 of 6" in (out / "scoreboard.md").read_text()
    # the rerun does the rest and says nothing of a partial table
    monkeypatch.setattr(sb, "_synthetic_job", lambda *a, clock=None, **k: (clock.lap("infer"), {
        "e1": 0.5, "epe": 1.0, "e3": 0.05, "abs_rel": 0.01, "delta_1": 0.99})[1])
    doc = sb.run_scoreboard(out, cfg, progress=False)
    assert doc["jobs"] == {"done": 6, "total": 6} and len(doc["scenes"]["planesweep"]) == 6
    assert "Partial" not in (out / "scoreboard.md").read_text()


def test_scoreboard_settings_are_checked():
    from aramvs.errors import ConfigError
    from aramvs.pipeline.scoreboard import ScoreboardConfig

    with pytest.raises(ConfigError, match="families"):
        ScoreboardConfig(families=("street",))
    with pytest.raises(ConfigError, match="methods"):
        ScoreboardConfig(methods=("colmap",))
    with pytest.raises(ConfigError, match="scenes"):
        ScoreboardConfig(scenes=-1)
    with pytest.raises(ConfigError, match="nothing to measure"):
        ScoreboardConfig(scenes=0)
    from aramvs.pipeline.scoreboard import scene_configs

    assert scene_configs(ScoreboardConfig(scenes=0, dtu_scene="d", dtu_masks="m")) == []  # the DTU rows only
    with pytest.raises(ConfigError, match="DTU"):
        ScoreboardConfig(dtu_scene="x")


def test_summary_rows_average_scenes_per_family():
    from aramvs.pipeline.scoreboard_table import summary_rows

    res = {"planesweep": {"a": {"family": "objects", "e1": 0.2, "epe": 1.0},
                          "b": {"family": "objects", "e1": 0.4, "epe": float("nan")},
                          "c": {"family": "room", "e1": 0.9, "epe": 3.0}}}
    rows = {r["split"]: r for r in summary_rows(res, ("objects", "room"))}
    assert rows["objects"]["e1"] == pytest.approx(0.3) and rows["objects"]["epe"] == pytest.approx(1.0)
    assert rows["all"]["scenes"] == 3 and rows["all"]["e1"] == pytest.approx(1.5 / 3)
    assert "p_num_d" not in rows["room"]


def test_timing_rows_average_phases_and_leave_untimed_jobs_out():
    from aramvs.pipeline.scoreboard_table import timing_rows

    sec = {"network": {"a": {"render": 2.0, "infer": 1.0, "fuse": 0.5},
                       "b": {"render": 0.0, "infer": 3.0, "fuse": 1.5},
                       "c": None,
                       "dtu_scan24": {"infer": 10.0, "fuse": 2.0, "mask_eval": 1.0}}}
    rows = {r["split"]: r for r in timing_rows(sec)}
    syn, dtu = rows["synthetic"], rows["dtu"]
    assert syn["jobs"] == 2 and syn["infer"] == pytest.approx(2.0) and syn["render"] == pytest.approx(1.0)
    assert syn["total"] == pytest.approx(4.0) and "mask_eval" not in syn
    assert dtu["jobs"] == 1 and dtu["total"] == pytest.approx(13.0) and "render" not in dtu
    assert timing_rows({"planesweep": {"a": None}}) == []


@pytest.mark.slow
@pytest.mark.realdata
def test_dtu_mask_job_on_real_scan24(shared_data, tmp_path):
    """The DTU row's path on the real scan: plane sweep (few planes) on view 0 and its two best
    sources, default fusion thresholds but one consistent view, the masks' three scores."""
    from aramvs.eval.baselines import PlaneSweepConfig, PlaneSweepMVS
    from aramvs.ops.fusion import FusionConfig
    from aramvs.pipeline.scoreboard import ScoreboardConfig, _PhaseClock, dtu_mask_job

    scene, masks = shared_data / "dtu_scan24_640x512", shared_data / "dtu_scan24" / "masks"
    if not scene.is_dir() or not masks.is_dir():
        pytest.skip(f"dtu_scan24_640x512 or dtu_scan24/masks not in {shared_data}")
    ps = PlaneSweepConfig(planes=12)
    cfg = ScoreboardConfig(methods=("planesweep",), plane_sweep=ps, fusion=FusionConfig(min_views=1),
                           dtu_scene=str(scene), dtu_masks=str(masks), dtu_views=(0, 1, 10))
    clock = _PhaseClock("cpu")
    s = dtu_mask_job(PlaneSweepMVS(ps), tmp_path / "dtu", cfg, model_id="planesweep", clock=clock)
    assert s["views"] == 3 and s["points"] > 1000
    assert set(clock.seconds) == {"infer", "fuse", "mask_eval"} and clock.seconds["infer"] > 0
    for k in ("coverage", "precision", "hull_share"):
        assert 0.0 < s[k] <= 1.0, (k, s)
    assert s["determined"] > 0.5 * s["points"]


def test_range_measures_from_the_inference_pass_equal_eval_models(tmp_path):
    """The scoreboard takes P_numD and AOG / AOS from infer_scene's one network pass
    (RangeStats through on_view); they are eval_model's, which runs the network again."""
    import torch

    from aramvs.model import ARAIMVSNet, ModelConfig
    from aramvs.pipeline.evaluate import RangeStats, eval_model
    from aramvs.pipeline.infer import InferConfig, infer_scene
    from aramvs.synth import generate_scene, preset

    scene = generate_scene(preset("tiny", seed=5, num_views=4, width=128, height=64), tmp_path / "s",
                           progress=False)
    torch.manual_seed(0)
    model = ARAIMVSNet(ModelConfig(num_planes=(8, 8, 4, 4), feature_channels=(16, 8, 8, 4),
                                   unet_base_channels=4)).eval()
    stats = RangeStats(0.5, scene)
    seen = []

    def on_view(vid, out, window):
        seen.append(vid)
        stats.add_view(vid, out, window)

    records = infer_scene(scene, model, tmp_path / "depth", InferConfig(num_src=2, previews=False),
                          progress=False, on_view=on_view)
    assert sorted(seen) == [0, 1, 2, 3] and stats.views == len(records) == 4
    got = stats.result()
    ref = eval_model(model, scene, num_src=2, progress=False, p_num_d_threshold=0.5)
    assert got["p_num_d"] == pytest.approx(ref["p_num_d"], abs=1e-6)
    assert 0 < got["p_num_d"] < 1
    for k in ("mean_aog", "mean_aos", "fscore"):
        assert got["range"][k] == pytest.approx(ref["range"][k], abs=1e-6)
    # a rerun skips the finished views: the hook sees none of them, so the scoreboard knows
    # to measure again rather than report a mean over no views
    again = RangeStats(0.5, scene)
    infer_scene(scene, model, tmp_path / "depth", InferConfig(num_src=2, previews=False), progress=False,
                on_view=again.add_view)
    assert again.views == 0 and math.isnan(again.result()["p_num_d"])


def test_range_stats_add_view_needs_its_scene():
    from aramvs.errors import ConfigError
    from aramvs.pipeline.evaluate import RangeStats

    with pytest.raises(ConfigError, match="scene_dir"):
        RangeStats().add_view(0, {"depth": None}, (slice(None), slice(None)))


def test_render_only_fills_the_cache_and_runs_no_method(tmp_path, capsys):
    cache = tmp_path / "cache"
    args = ["scoreboard", "--out", str(tmp_path / "table"), "--cache", str(cache), "--scenes", "1", "--families", "room",
            "--size", "64x64", "--views", "3", "--dtu", "none", "--device", "cpu", "--no-progress", "--render-only"]
    assert cli(args) == 0
    assert "1 scene(s) rendered" in capsys.readouterr().out
    (scene_dir,) = sorted(p for p in cache.iterdir() if not p.name.startswith("."))
    assert scene_dir.name == "room_s1300_64x64_v3"
    assert len(list((scene_dir / "depths").glob("*.pfm"))) == 3
    assert not (tmp_path / "table" / "scoreboard.json").exists() and not (tmp_path / "table" / "runs").exists()
    # a second call finds the scene and leaves it as it is
    stamp = (scene_dir / "gt" / "scene.json").stat().st_mtime_ns
    assert cli(args) == 0
    assert (scene_dir / "gt" / "scene.json").stat().st_mtime_ns == stamp


def test_merged_tables_compare_models_on_the_scenes_all_of_them_finished(tmp_path):
    import subprocess
    import sys

    from aramvs.pipeline.scoreboard_table import merge_docs, merged_markdown

    dtu = {"coverage": 0.7, "precision": 0.9, "hull_share": 0.8, "views": 49, "points": 10}
    a = {"scenes": {"network": {"o1": {"family": "objects", "e1": 0.1}, "r1": {"family": "room", "e1": 0.5}},
                    "planesweep": {"o1": {"family": "objects", "e1": 0.6}, "r1": {"family": "room", "e1": 0.8}}},
         "dtu": {"network": dtu}}
    b = {"scenes": {"network": {"o1": {"family": "objects", "e1": 0.3}}}, "dtu": {}}
    m = merge_docs([("shipped", a), ("ablation", b)], ("objects", "room"))
    assert m["common"] == ["o1"] and m["done"] == {"shipped": 2, "planesweep": 2, "ablation": 1}
    rows = {(r["method"], r["split"]): r for r in m["rows"]}
    assert rows[("shipped", "all")]["e1"] == pytest.approx(0.1)  # r1 is left out: "ablation" lacks it
    assert rows[("ablation", "objects")]["e1"] == pytest.approx(0.3) and ("shipped", "room") not in rows
    assert list(m["dtu"]) == ["shipped"]
    # a DTU-only run under the same label fills that label's DTU row and adds no scene
    c = {"scenes": {"network": {}}, "dtu": {"network": {**dtu, "coverage": 0.5}}}
    m2 = merge_docs([("shipped", a), ("ablation", b), ("ablation", c), ("dtu only", c)], ("objects", "room"))
    assert m2["rows"] == m["rows"] and m2["dtu"]["ablation"]["coverage"] == 0.5
    assert m2["dtu"]["shipped"]["coverage"] == 0.7 and m2["done"]["dtu only"] == 0
    md = merged_markdown(m, "T")
    assert "| ablation | all | 1 |" in md and "| shipped | 49 | 10 | 70.0 | 90.0 | 80.0 |" in md
    # the script reads scoreboard folders by LABEL=DIR and names a missing one
    for name, doc in (("a", a), ("b", b)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "scoreboard.json").write_text(json.dumps(doc))
    from pathlib import Path

    tool = Path(__file__).resolve().parents[2] / "training" / "merge_tables.py"
    script = [sys.executable, str(tool), "--out", str(tmp_path / "m.md")]
    r = subprocess.run(script + [f"shipped={tmp_path / 'a'}", f"ablation={tmp_path / 'b'}"], capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "m.md").read_text() == md.replace("# T", "# Evaluation table, several models")
    r = subprocess.run(script + [f"x={tmp_path / 'nope'}"], capture_output=True, text=True)
    assert r.returncode == 2 and "nope" in r.stderr and "scoreboard.json" in r.stderr
