"""Photos alone, real data: six neighbouring views of the Middlebury temple ring, copied
without their cameras, through SfM, compared with the calibrated cameras, then
reconstructed with the bundled model (small size, CPU)."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

pytest.importorskip("pycolmap", reason="pycolmap (the 'sfm' extra, installed by bootstrap.sh) is not installed")

from aramvs.data.scene import Scene  # noqa: E402
from aramvs.pipeline.evaluate import eval_cameras  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.realdata,
              pytest.mark.filterwarnings("ignore:.*zero baseline:UserWarning")]  # the ring's twin views 0 and 10
SUBSET = (0, 1, 6, 7, 8, 9)  # neighbours on the ring (the file order is not the ring order)


@pytest.fixture(scope="module")
def temple(shared_data, tmp_path_factory):
    ref = shared_data / "middlebury_templeSparseRing"
    if not ref.is_dir():
        pytest.skip(f"{ref} not found")
    root = tmp_path_factory.mktemp("temple")
    (root / "photos").mkdir()
    for k in SUBSET:
        shutil.copy(ref / "images" / f"{k:08d}.jpg", root / "photos" / f"{k:08d}.jpg")
    return ref, root


def test_temple_subset_from_photos_alone(temple):
    from aramvs.cli.infer import load_model
    from aramvs.pipeline.infer import InferConfig
    from aramvs.pipeline.reconstruct import ReconstructConfig, reconstruct_images

    ref, root = temple
    model, ckpt = load_model("bundled", "auto")
    cfg = ReconstructConfig(infer=InferConfig(num_src=3, max_size=320))
    summary = reconstruct_images(root / "photos", model, root / "out", cfg, progress=False, model_id=ckpt["_sha256"])
    sfm = summary["sfm"]
    assert sfm["registered"] == [f"{k:08d}.jpg" for k in SUBSET] and not sfm["unregistered"]
    err = eval_cameras(root / "out" / "scene", ref)
    ring = Scene.load(ref)
    centres = np.array([v.camera.centre for v in ring.views.values()])
    diameter = max(np.linalg.norm(a - b) for a in centres for b in centres)
    assert err["matched"] == len(SUBSET)
    assert err["median_rotation_deg"] < 1.0
    assert err["median_centre_error"] < 0.01 * diameter
    assert summary["report_metrics"]["points"] > 1000


def test_dino_ring_registers_through_the_second_pass(shared_data, tmp_path):
    """The texture-poor dino ring (long lens, 22.5 degrees between views): the first pass
    registers a few views only; the second (denser features, looser registration,
    distortion fixed for the long lens) registers the whole ring, within the targets."""
    from aramvs.sfm import run_sfm

    ref = shared_data / "middlebury_dinoSparseRing"
    if not ref.is_dir():
        pytest.skip(f"{ref} not found")
    shutil.copytree(ref / "images", tmp_path / "photos")
    notes = []
    res = run_sfm(tmp_path / "photos", tmp_path / "scene", progress=False, notify=notes.append)
    assert res.retried and not res.config["refine_distortion"] and "distortion fixed at zero" in "\n".join(notes)
    assert len(res.registered) == 16 and not res.unregistered
    assert res.guided_pairs == res.pairs == 120  # ~1800 features a view: guided matching, which the ring needs
    assert [c["params"][-1] for c in res.cameras] == [0.0]  # SIMPLE_RADIAL's k stayed at zero
    err = eval_cameras(tmp_path / "scene", ref)
    assert err["matched"] == 16
    assert err["median_rotation_deg"] < 1.0
    assert err["median_centre_error_rel"] < 0.01  # of the ring's diameter
