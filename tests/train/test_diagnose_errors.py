"""training/diagnose_errors.py: e1 split by visibility, texture and depth edges."""
from __future__ import annotations

import json

import numpy as np
import pytest

from aramvs.data.images import read_depth
from aramvs.data.pfm import write_pfm


@pytest.fixture(scope="module")
def tool(training_script):
    return training_script("diagnose_errors")


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from aramvs.synth import generate_scene, preset

    cfg = preset("tiny", seed=3, num_views=4, width=64, height=48)
    return generate_scene(cfg, tmp_path_factory.mktemp("s") / "tiny", progress=False)


def _job(root, scene, name, shift):
    from aramvs.data.scene import Scene

    d = root / name / "depth"
    (d / "depth_est").mkdir(parents=True)
    (d / "infer_config.json").write_text(json.dumps({"scene": str(scene)}))
    for vid, v in Scene.load(scene).views.items():
        gt = read_depth(v.depth)
        write_pfm(d / "depth_est" / f"{vid:08d}.pfm", np.where(gt > 0, gt * (1.0 + shift), 0).astype(np.float32))


def test_exact_depth_has_no_errors_and_a_wrong_one_errs_everywhere(tool, scene, tmp_path):
    _job(tmp_path / "exact", scene, "objects_s1", 0.0)
    _job(tmp_path / "wrong", scene, "objects_s1", 0.2)
    exact = tool.diagnose(tmp_path / "exact", num_src=2)
    wrong = tool.diagnose(tmp_path / "wrong", num_src=2)
    c, w = np.asarray(exact["counts"]["objects"]), np.asarray(wrong["counts"]["objects"])
    assert c.shape == (2, 4, 4, 2) and c[..., 0].sum() > 1000
    assert c[..., 1].sum() == 0 and (w[..., 1] == w[..., 0]).all()  # 20 % off: every pixel above one interval
    assert (c[..., 0] == w[..., 0]).all()  # the strata do not depend on the prediction
    assert c[:, 1:, :, 0].sum() > 0.5 * c[..., 0].sum()  # most pixels of a ring are seen by a source
    md = tool.to_markdown(exact)
    assert "### objects: e1 0.0 %" in md and "off edges, seen by >= 2" in md


def test_visibility_counts_the_sources_that_see_a_pixel(tool, scene):
    from aramvs.data.scene import Scene

    sc = Scene.load(scene)
    v0, v1 = sc.views[0], sc.views[1]
    gt0 = read_depth(v0.depth)
    # the reference itself as its own source sees every valid pixel once (inside the border
    # row and column, where a round-off may put the reprojection just outside the image)
    own = tool.visibility_count(gt0, v0.camera, [(gt0, v0.camera)], 0.01)[1:-1, 1:-1]
    assert (own[gt0[1:-1, 1:-1] > 0] == 1).all()
    # a source whose surface is everywhere in front of the points hides them all
    near = np.full_like(read_depth(v1.depth), 1e-3)
    assert tool.visibility_count(gt0, v0.camera, [(near, v1.camera)], 0.01)[gt0 > 0].sum() == 0


def test_depth_edges_mark_a_jump_and_its_neighbours(tool):
    d = np.ones((9, 9), np.float32)
    d[:, 5:] = 2.0
    e = tool.depth_edges(d, 0.05, 1)
    assert e[:, 3:7].all() and not e[:, :3].any() and not e[:, 7:].any()
    assert not tool.depth_edges(np.ones((4, 4)), 0.05, 2).any()
