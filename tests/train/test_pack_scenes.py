"""training/pack_scenes.py: packed scenes unpack to the scene they came from (depth within
the quantisation step), and requantizing to fewer depth bits keeps that bound."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from aramvs.data.pfm import read_pfm, write_pfm


@pytest.fixture(scope="module")
def ps(training_script):
    return training_script("pack_scenes")


def _scene(root: Path, rng: np.random.Generator) -> Path:
    scene = root / "objects_100000"
    for sub in ("images", "depths", "cams", "masks"):
        (scene / sub).mkdir(parents=True)
    yy, xx = np.mgrid[0:24, 0:32]
    for v in range(3):
        vid = f"{v:08d}"
        img = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
        cv2.imwrite(str(scene / "images" / f"{vid}.png"), img)
        depth = (2.0 + 0.02 * xx + 0.01 * yy + 0.05 * rng.random((24, 32))).astype(np.float32)
        depth[:3, :5] = 0.0  # no depth there
        write_pfm(scene / "depths" / f"{vid}.pfm", depth)
        cv2.imwrite(str(scene / "masks" / f"{vid}.png"), (depth > 0).astype(np.uint8) * 255)
        (scene / "cams" / f"{vid}_cam.txt").write_text(f"extrinsic\n{v} 0 0 0\n")
    (scene / "pair.txt").write_text("3\n0\n2 1 1.0 2 0.5\n1\n2 0 1.0 2 0.5\n2\n2 1 1.0 0 0.5\n")
    return scene


class TestPackScenes:
    def test_round_trip_and_requantize(self, ps, tmp_path):
        rng = np.random.default_rng(0)
        scene = _scene(tmp_path / "src", rng)
        pack16 = tmp_path / "p16"
        pack16.mkdir()
        ps.pack_scene(scene, pack16 / "objects_100000.npz")
        pack12 = tmp_path / "p12"
        assert ps.main(["requantize", str(pack16), str(pack12), "--depth-bits", "12"]) == 0
        assert (pack12 / "objects_100000.npz").stat().st_size < (pack16 / "objects_100000.npz").stat().st_size
        for packed, steps in ((pack16, 65534), (pack12, 4094)):
            out = ps.unpack_scene(packed / "objects_100000.npz", tmp_path / f"u_{steps}")
            assert (out / "pair.txt").read_bytes() == (scene / "pair.txt").read_bytes()
            for v in range(3):
                vid = f"{v:08d}"
                want = np.asarray(read_pfm(scene / "depths" / f"{vid}.pfm"))
                got = np.asarray(read_pfm(out / "depths" / f"{vid}.pfm"))
                valid = want > 0
                np.testing.assert_array_equal(got > 0, valid)
                span = want[valid].max() - want[valid].min()
                err = np.abs(got[valid] - want[valid]).max()
                # 16 bits: half a step; 12 bits from 16: half a 12-bit step plus half a 16-bit one
                bound = span * (0.5 / steps + (0.5 / 65534 if steps != 65534 else 0)) + 1e-6
                assert err <= bound, (steps, err, bound)
                assert err > 0 or steps == 65534
                assert (out / "cams" / f"{vid}_cam.txt").read_bytes() == (scene / "cams" / f"{vid}_cam.txt").read_bytes()
                img = cv2.imread(str(out / "images" / f"{vid}.jpg"))
                assert img.shape == (24, 32, 3)

    def test_requantize_cannot_add_bits(self, ps, tmp_path):
        scene = _scene(tmp_path / "src", np.random.default_rng(1))
        (tmp_path / "p10").mkdir()
        ps.pack_scene(scene, tmp_path / "p10" / "objects_100000.npz", depth_bits=10)
        with pytest.raises(SystemExit, match="cannot add precision"):
            ps.requantize_pack(tmp_path / "p10" / "objects_100000.npz", tmp_path / "x.npz", 12)

    def test_bad_bits(self, ps, tmp_path):
        with pytest.raises(SystemExit, match="--depth-bits 20"):
            ps.main(["requantize", str(tmp_path), str(tmp_path / "o"), "--depth-bits", "20"])

    def test_no_packs(self, ps, tmp_path):
        with pytest.raises(SystemExit, match="no packed scenes"):
            ps.main(["requantize", str(tmp_path), str(tmp_path / "o")])
