"""Object-mask scores: resize/crop of masks, pixel coverage/precision, the visual hull."""
from __future__ import annotations

import numpy as np
import pytest

from aramvs.errors import ConfigError
from aramvs.eval.masks import hull_scores, pixel_mask_scores, resize_crop_mask, visual_hull_inside


def test_resize_crop_mask_follows_scale_then_crop():
    m = np.zeros((20, 24), bool)
    m[4:12, 6:14] = True  # at x0.5: rows 2..5, cols 3..6
    out = resize_crop_mask(m, 0.5, (1, 1), (8, 6))
    assert out.shape == (6, 8)
    expect = np.zeros((6, 8), bool)
    expect[1:5, 2:6] = True
    np.testing.assert_array_equal(out, expect)
    with pytest.raises(ConfigError, match="does not fit"):
        resize_crop_mask(m, 0.5, (8, 1), (8, 6))


def test_pixel_scores_count_coverage_and_precision():
    obj = np.zeros((4, 5), bool)
    obj[:, :2] = True  # 8 object pixels
    kept = np.zeros((4, 5), bool)
    kept[:2, :3] = True  # 6 kept, 4 of them object
    s = pixel_mask_scores(kept, obj)
    assert (s.object_pixels, s.kept_pixels, s.kept_in_object) == (8, 6, 4)
    assert s.coverage == pytest.approx(0.5) and s.precision == pytest.approx(4 / 6)
    t = s + pixel_mask_scores(obj, obj)
    assert t.coverage == pytest.approx(12 / 16) and t.precision == pytest.approx(12 / 14)
    assert np.isnan(pixel_mask_scores(np.zeros((2, 2), bool), np.zeros((2, 2), bool)).coverage)
    with pytest.raises(ConfigError, match="same"):
        pixel_mask_scores(kept, obj[:3])


def _ring(n=4, radius=1.0, dist=5.0, size=64, f=50.0):
    """n cameras on the equator looking at a sphere at the origin; masks = its silhouettes."""
    from aramvs.geometry import look_at

    K = np.array([[f, 0, size / 2 - 0.5], [0, f, size / 2 - 0.5], [0, 0, 1.0]])
    Ks, Es, masks = [], [], []
    v, u = np.mgrid[0:size, 0:size].astype(np.float64)
    for k in range(n):
        a = 2 * np.pi * k / n
        E = look_at(np.array([dist * np.cos(a), dist * np.sin(a), 0.0]), np.zeros(3))
        rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T
        rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
        # distance of the camera centre's ray to the origin: |c x r| with c in camera coordinates
        c = E[:3, 3]  # origin in camera coordinates
        d = np.linalg.norm(np.cross(rays, c), axis=-1)
        Ks.append(K)
        Es.append(E)
        masks.append(d < radius)
    return np.stack(Ks), np.stack(Es), np.stack(masks)


def test_visual_hull_keeps_the_sphere_and_carves_away_the_rest():
    Ks, Es, masks = _ring()
    rng = np.random.default_rng(0)
    d = rng.normal(size=(200, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    on_sphere = 0.95 * d
    outside = np.array([[0, 0, 1.5], [1.5, 0, 0], [0, -1.5, 0], [1.2, 1.2, 0]])
    far = np.array([[100.0, 0, 0], [0, 0, 80.0]])  # in no image, or in front of too few cameras
    inside, views = visual_hull_inside(np.concatenate([on_sphere, outside, far]), Ks, Es, masks, min_views=3)
    assert inside[:200].all() and (views[:200] == 4).all()
    assert not inside[200:204].any() and (views[200:204] >= 3).all()
    assert not inside[204:].any() and (views[204:] < 3).all()
    s = hull_scores(np.concatenate([on_sphere, outside, far]), Ks, Es, masks)
    assert (s.points, s.determined, s.inside) == (206, 204, 200)
    assert s.share == pytest.approx(200 / 204)
    with pytest.raises(ConfigError, match="min_views"):
        visual_hull_inside(on_sphere, Ks, Es, masks, min_views=0)
    with pytest.raises(ConfigError, match="masks"):
        visual_hull_inside(on_sphere, Ks[:2], Es, masks)


def test_visual_hull_torch_path_picks_the_same_pixels_as_numpy():
    Ks, Es, masks = _ring()
    rng = np.random.default_rng(3)
    pts = np.concatenate([rng.normal(scale=1.2, size=(3000, 3)), [[0, 0, 0], [100.0, 0, 0]]])
    # points whose projection lands half-way between two pixels: both paths round half to even
    K, E = Ks[0], Es[0]
    uv = np.array([[10.5, 7.0], [11.5, 8.5], [3.0, 4.5]])
    cam = np.linalg.inv(K) @ np.concatenate([uv * 2.0, 2.0 * np.ones((3, 1))], 1).T
    Einv = np.linalg.inv(E)
    pts = np.concatenate([pts, (Einv[:3, :3] @ cam + Einv[:3, 3:4]).T])
    ref = visual_hull_inside(pts, Ks, Es, masks, min_views=2, chunk=1000)
    got = visual_hull_inside(pts, Ks, Es, masks, min_views=2, chunk=777, device="cpu")
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])
    assert ref[0].any() and not ref[0].all() and got[1].dtype == np.int32
    s = hull_scores(pts, Ks, Es, masks, device="cpu")
    assert s == hull_scores(pts, Ks, Es, masks)


def test_real_dtu_masks_align_across_views(shared_data):
    """The 1600x1200 masks map onto the 640x512 crop, and the 49 views carve a hull that holds
    part, not all, of a ray through view 0's object (a smoke test of masks and cameras
    together: the scan's masks are large, so small offsets are not detected here)."""
    from aramvs.data.scene import Scene
    from aramvs.pipeline.masks import load_object_masks

    root = shared_data / "dtu_scan24_640x512"
    if not (shared_data / "dtu_scan24" / "masks").is_dir() or not root.is_dir():
        pytest.skip(f"dtu_scan24 masks or dtu_scan24_640x512 not in {shared_data}")
    scene = Scene.load(root)
    ids = sorted(scene.views)
    masks = load_object_masks(shared_data / "dtu_scan24" / "masks", ids, (640, 512))
    assert all(m.shape == (512, 640) for m in masks.values())
    m0 = masks[ids[0]]
    assert 0.05 < m0.mean() < 0.95
    ys, xs = np.nonzero(m0)
    cam = scene.views[ids[0]].camera
    z = np.linspace(cam.depth_min, cam.depth_max, 400)
    ray = np.linalg.inv(cam.K) @ np.array([xs.mean(), ys.mean(), 1.0])
    pts_cam = z[:, None] * ray[None]
    Einv = np.linalg.inv(cam.E)
    pts = pts_cam @ Einv[:3, :3].T + Einv[:3, 3]
    Ks = np.stack([scene.views[v].camera.K for v in ids])
    Es = np.stack([scene.views[v].camera.E for v in ids])
    inside, views = visual_hull_inside(pts, Ks, Es, np.stack([masks[v] for v in ids]))
    assert inside.any(), "no point of the object's ray is inside the hull: the masks do not align"
    assert not inside.all()
    assert (views >= 3).mean() > 0.5
