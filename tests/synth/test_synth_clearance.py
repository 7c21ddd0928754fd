"""Camera clearance: views inside or pressed against the geometry are found and redrawn."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aramvs.errors import ConfigError
from aramvs.synth import meshes as M
from aramvs.synth import preset
from aramvs.synth.cameras import intrinsics, look_at
from aramvs.synth.clearance import ClearanceConfig, blocked_views, probe_views
from aramvs.synth.scenes import build_scene


def _camera(eye, target, size=64, fov=60.0):
    return intrinsics(size, size, fov), look_at(eye, target)


@pytest.fixture(scope="module")
def box():
    return M.with_object_id(M.box((2.0, 2.0, 2.0)), 0)  # centred on the origin, outward normals


class TestProbeViews:
    def test_outside_sees_front_faces_at_the_right_depth(self, box):
        (p,) = probe_views(box, [_camera((0.0, -5.0, 0.0), (0.0, 0.0, 0.0))], grid=(8, 8))
        assert p.depth.shape == p.back.shape == p.object_id.shape == (64,)
        hit = p.depth > 0
        assert hit[27] and hit[36]  # the centre rays hit the face at y = -1, 4 units away
        assert np.allclose(p.depth[hit], 4.0, atol=1e-3)
        assert not p.back.any() and (p.object_id[hit] == 0).all() and (p.object_id[~hit] == -1).all()

    def test_inside_sees_only_back_faces(self, box):
        (p,) = probe_views(box, [_camera((0.0, 0.0, 0.0), (0.0, 1.0, 0.0))], grid=(8, 8))
        assert (p.depth > 0).all() and p.back.all()

    def test_one_probe_per_camera(self, box):
        cams = [_camera((0.0, -5.0, 0.0), (0.0, 0.0, 0.0)), _camera((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
                _camera((0.0, -1.05, 0.0), (0.0, 0.0, 0.0))]
        probes = probe_views(box, cams, grid=(6, 4))
        assert len(probes) == 3 and all(p.depth.shape == (24,) for p in probes)


class TestBlockedViews:
    def test_inside_near_and_clear(self, box):
        cams = [_camera((0.0, -5.0, 0.0), (0.0, 0.0, 0.0)),   # clear
                _camera((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),    # inside the box
                _camera((0.0, -1.05, 0.0), (0.0, 0.0, 0.0))]  # 5 cm in front of a face
        blocked = blocked_views(probe_views(box, cams, grid=(8, 8)), near=0.5)
        assert blocked.tolist() == [False, True, True]

    def test_the_clearance_distance_decides(self, box):
        probes = probe_views(box, [_camera((0.0, -5.0, 0.0), (0.0, 0.0, 0.0))], grid=(8, 8))
        assert not blocked_views(probes, near=3.0).any()
        assert blocked_views(probes, near=4.5).all()  # every hit is 4 away
        assert not blocked_views(probes, near=4.5, config=ClearanceConfig(max_near=1.0)).any()


class TestWorldCameras:
    # room seed 110000 (train split): its first 12-view walk puts every camera inside furniture
    def _probe(self, cfg):
        spec = build_scene(cfg)
        probes = probe_views(spec.mesh, spec.cameras)
        return spec, np.array([p.back.mean() for p in probes])

    def test_blocked_walk_is_redrawn(self):
        cfg = preset("room", seed=110000, width=160, height=128, num_views=12)
        _, back_first = self._probe(dataclasses.replace(cfg, clearance_retries=0))
        _, back = self._probe(cfg)
        assert (back_first > 0.5).sum() >= 6
        assert (back <= cfg.clearance_max_back).all()

    def test_clear_scenes_keep_their_first_draw(self):
        cfg = preset("room", seed=110001, width=160, height=128, num_views=12)
        a = build_scene(dataclasses.replace(cfg, clearance_retries=0))
        b = build_scene(cfg)
        assert all(np.array_equal(x[1], y[1]) and np.array_equal(x[0], y[0]) for x, y in zip(a.cameras, b.cameras))

    def test_same_seed_same_cameras(self):
        cfg = preset("room", seed=110000, width=160, height=128, num_views=12)
        a, b = build_scene(cfg), build_scene(cfg)
        assert all(np.array_equal(x[1], y[1]) for x, y in zip(a.cameras, b.cameras))

    @pytest.mark.parametrize("field,value", [("clearance_retries", -1), ("clearance_retries", 1.5),
                                             ("clearance_max_back", 1.5), ("clearance_max_near", -0.1)])
    def test_bad_config_names_the_field(self, field, value):
        with pytest.raises(ConfigError, match=field):
            preset("room", seed=1, **{field: value})
