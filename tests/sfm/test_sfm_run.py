"""Structure from motion end to end on synthetic photos with exact cameras (pycolmap, CPU).

One SfM run over a folder that has what real photo folders have: 7 views of a textured
room corner (one of another size), 3 views of an unrelated scene (a second, disconnected
model), a noise image that matches nothing, a text file and a truncated JPEG; no EXIF.
"""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from _scenes import corner_cameras, render_corner, write_corner_photos

pytest.importorskip("pycolmap", reason="pycolmap (the 'sfm' extra, installed by bootstrap.sh) is not installed")

from aramvs.cli.main import main  # noqa: E402
from aramvs.data.scene import Scene  # noqa: E402
from aramvs.pipeline.evaluate import eval_cameras  # noqa: E402
from aramvs.sfm import SfMConfig, run_sfm  # noqa: E402

pytestmark = pytest.mark.slow
FOCAL = 300.0
ODD = 6  # the view written at another size


@pytest.fixture(scope="module")
def sfm_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("sfm")
    photos = root / "photos"
    write_corner_photos(photos, 7, focal=FOCAL, prefix="a", seed=0, scene_dir=root / "ref")
    E_odd = corner_cameras(7)[ODD]
    K_odd = np.array([[FOCAL * 1.25, 0, 199.5], [0, FOCAL * 1.25, 149.5], [0, 0, 1.0]])
    cv2.imwrite(str(photos / f"a_{ODD:03d}.png"), render_corner(K_odd, E_odd, (300, 400), seed=0)[..., ::-1])
    write_corner_photos(photos, 3, focal=FOCAL, prefix="b", seed=7)
    noise = np.random.default_rng(5).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    cv2.imwrite(str(photos / "noise.png"), cv2.GaussianBlur(noise, (3, 3), 0))
    (photos / "notes.txt").write_text("shot on a sunny day")
    ok, jpg = cv2.imencode(".jpg", noise)
    (photos / "broken.jpg").write_bytes(jpg.tobytes()[:2000])
    out = root / "out"
    notes = []
    res = run_sfm(photos, out / "scene", SfMConfig(), work_dir=out / "sfm", progress=False, notify=notes.append)
    return {"root": root, "photos": photos, "out": out, "res": res, "notes": notes}


def test_registered_and_left_out(sfm_run):
    res = sfm_run["res"]
    assert res.registered == [f"a_{k:03d}.png" for k in range(7)]
    assert res.models[:2] == [7, 3]
    why = dict(res.unregistered)
    assert set(why) == {"b_000.png", "b_001.png", "b_002.png", "noise.png"}
    assert all("disconnected" in why[f"b_00{k}.png"] for k in range(3))
    assert "no verified match" in why["noise.png"]
    skipped = dict(res.skipped)
    assert set(skipped) == {"notes.txt", "broken.jpg"} and "truncated" in skipped["broken.jpg"]
    assert res.matcher == "exhaustive" and res.pairs == 11 * 10 // 2
    # small images, few features: every pair within the guided-matching budget
    assert res.guided_pairs == res.pairs and 0 < res.features["max"] <= SfMConfig().guided_max_features
    assert res.features["capped"] == 0 and res.features["min"] <= res.features["median"] <= res.features["max"]
    assert len(res.no_exif) == 11
    assert res.registered_fraction == pytest.approx(7 / 11)
    # 7 of 11 (< 80 %, by design here): a second pass ran, found no more and the first is kept
    assert res.retried and res.config["retry_below"] == 0.8
    assert set(res.seconds) == {"features", "matching", "mapping", "undistortion", "scene",
                                "retry features", "retry matching", "retry mapping"}


def test_notes_tell_the_user(sfm_run):
    text = "\n".join(sfm_run["notes"])
    assert sfm_run["notes"] == sfm_run["res"].notes
    for needle in ("notes.txt", "no EXIF focal length", "2 sizes", "2 disconnected models", "using the largest (7",
                   "4 of 11 images did not register", "noise.png", "1 is resized to the most common",
                   "the first pass registered 7 of 11 images (models of 7, 3); a second pass with peak threshold "
                   "0.001, min inliers 10 registered 7; the first pass is kept"):
        assert needle in text, needle


def test_cameras_match_the_truth(sfm_run):
    err = eval_cameras(sfm_run["out"] / "scene", sfm_run["root"] / "ref")
    assert err["matched"] == 7 and not err["unpaired"]
    assert err["median_rotation_deg"] < 0.6
    assert err["median_centre_error_rel"] < 0.003
    assert err["max_rotation_deg"] < 1.0  # the odd-size view too
    focals = sorted(c["params"][0] * 320 / c["width"] for c in sfm_run["res"].cameras)
    np.testing.assert_allclose(focals, [FOCAL, FOCAL * 1.25 * 320 / 400], rtol=0.03)


def test_scene_layout(sfm_run):
    scene_dir = sfm_run["out"] / "scene"
    scene = Scene.load(scene_dir)
    assert sorted(scene.views) == list(range(7))
    assert abs(scene.image_size[0] - 240) <= 4 and abs(scene.image_size[1] - 320) <= 4  # undistortion trims
    lines = (scene_dir / "image_names.txt").read_text().splitlines()
    assert lines == [f"{k:08d} a_{k:03d}.png" for k in range(7)]
    err = eval_cameras(scene_dir, sfm_run["root"] / "ref")
    s = err["scale"]  # SfM units -> true units
    target = np.array([0.7, 0.7, 0.5])
    for vid, view in scene.views.items():
        true_depth = np.linalg.norm(corner_cameras(7)[vid][:3, :3] @ target + corner_cameras(7)[vid][:3, 3])
        assert s * view.camera.depth_min < true_depth < s * view.camera.depth_max
        assert len(scene.sources(vid)) >= 3


def test_rerun_reuses_the_result(sfm_run):
    out = sfm_run["out"]
    again = run_sfm(sfm_run["photos"], out / "scene", SfMConfig(), work_dir=out / "sfm", progress=False)
    assert again.reused and again.registered == sfm_run["res"].registered
    with pytest.raises(Exception, match="not empty"):  # other settings: not silently mixed
        run_sfm(sfm_run["photos"], out / "scene", SfMConfig(max_features=1000), work_dir=out / "sfm", progress=False)


def test_cli_sfm_and_eval_cameras(sfm_run, capsys):
    out = sfm_run["out"]
    assert main(["sfm", str(sfm_run["photos"]), "--out", str(out / "scene"), "--work", str(out / "sfm"),
                 "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "registered 7 of 11 images (64 %)" in text and "earlier run" in text
    assert "not registered: noise.png" in text and "| sfm mapping |" in text
    assert "55 pairs, " in text and "55 with guided matching" in text and "SIFT features per image: " in text
    assert main(["eval", "cameras", str(out / "scene"), "--ref", str(sfm_run["root"] / "ref")]) == 0
    text = capsys.readouterr().out
    assert "| median_rotation_deg |" in text and "a_006.png: rotation" in text


def test_reconstruct_from_images(sfm_run, capsys):
    out = sfm_run["out"]
    rc = main(["reconstruct", "--images", str(sfm_run["photos"]), "--out", str(out), "--max-size", "160",
               "--num-src", "3", "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "| registered views | 7/11 |" in text and "| sfm features |" in text and "| inference |" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sfm"]["registered"] == sfm_run["res"].registered
    assert {"sfm features", "sfm matching", "sfm mapping", "inference", "fusion", "report"} <= set(summary["seconds"])
    assert summary["report_metrics"]["points"] > 1000
    assert (out / "cloud.ply").is_file() and (out / "report.png").is_file()


def test_reconstruct_needs_scene_or_images(tmp_path, capsys):
    assert main(["reconstruct", "--out", str(tmp_path / "o")]) == 2
    assert "one of the two" in capsys.readouterr().err
