"""The cluttered synthetic world: shapes, families, photographic textures, highlights, effects."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from aramvs.synth import meshes as M
from aramvs.synth import preset
from aramvs.synth.effects import CameraEffects, apply_effects, draw_params
from aramvs.synth.photos import EXCLUDED, PHOTOS, load_photo_textures, photos_available
from aramvs.synth.render import Light, Renderer
from aramvs.synth.scenes import build_scene
from aramvs.synth.shapes import SHAPES, random_shape
from aramvs.synth.textures import Material
from aramvs.synth.world import WORLD_FAMILIES

needs_photos = pytest.mark.skipif(not photos_available(), reason="scikit-image (the synth extra) is not installed")


def top_camera(size=64, height=10.0, fov=40.0):
    from aramvs.synth.cameras import intrinsics, look_at

    return intrinsics(size, size, fov), look_at((0.0, 0.0, height), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))


class TestShapes:
    @pytest.mark.parametrize("kind", SHAPES)
    def test_every_kind_stands_on_the_floor(self, kind):
        m = random_shape(kind, 1.0, 24, np.random.default_rng(3))
        assert m.num_faces > 0 and np.isfinite(m.vertices).all() and np.isfinite(m.normals).all()
        lo, hi = m.bounds()
        assert -0.05 < lo[2] <= 0.0 and hi[2] > 0.05
        assert np.allclose(np.linalg.norm(m.normals, axis=1), 1.0, atol=1e-6)

    def test_unknown_kind(self):
        with pytest.raises(ValueError, match="unknown shape kind"):
            random_shape("teapot", 1.0, 24, np.random.default_rng(0))

    def test_bowl_is_concave(self):
        """A ray straight down into a bowl hits its inside above the bottom of the outer shell."""
        from aramvs.synth.shapes import bowl

        m = bowl(1.0, 0.6, 0.05, 32)
        r = Renderer(m, [Material("uniform", (0.5,) * 3, (0.5,) * 3, 1.0, 0.0)], Light(shading=False))
        t, face = r.cast(np.array([[0.0, 0.0, 5.0]]), np.array([[0.0, 0.0, -1.0]]))
        assert face[0] >= 0 and 5.0 - t[0] == pytest.approx(0.05, abs=0.01)  # the inner bottom, one wall up


class TestPhotos:
    @needs_photos
    def test_layers(self):
        p = load_photo_textures(64, 2)
        assert p.layers.shape[1:] == (64, 64, 3) and p.layers.dtype == np.float32
        assert p.count == len(p.names) == len(p.rgb) and p.count >= len(PHOTOS)
        assert 0.0 <= p.layers.min() and p.layers.max() <= 1.0
        assert not any(n.split("#")[0] in EXCLUDED for n in p.names)
        assert any(p.rgb) and not all(p.rgb)  # colour photos and grey ones (brick, grass, ...)
        assert p.layers.std(axis=(1, 2, 3)).min() > 0.01  # none is blank

    def test_bad_arguments(self):
        from aramvs.errors import ConfigError

        with pytest.raises(ConfigError):
            load_photo_textures(4, 1)

    def test_texture_maps_onto_a_plane(self):
        """Known answer: an unshaded plane z = 0 seen from above shows texel(x f, y f) at each hit."""
        rng = np.random.default_rng(1)
        tex = rng.random((2, 16, 16, 3)).astype(np.float32)
        f = 0.37
        mat = Material("uniform", (0.2, 0.2, 0.2), (1 / 1.15,) * 3, 1.0, 0.5, tex_id=1, tex_freq=f, tex_rgb=True,
                       tex_amount=1.0)
        r = Renderer(M.plane(40.0, 40.0), [mat], Light(shading=False), textures=tex)
        K, E = top_camera()
        res = r.render(K, E, 64, 64, supersample=1)
        ys, xs = np.mgrid[0:64, 0:64]
        ray = np.linalg.inv(K) @ np.stack([xs.ravel(), ys.ravel(), np.ones(64 * 64)])
        R, t = E[:3, :3], E[:3, 3]
        c = -R.T @ t
        d = R.T @ ray
        s = -c[2] / d[2]
        p = c[:, None] + d * s
        want = _bilinear_mirror(tex[1], p[0] * f, p[1] * f).reshape(64, 64, 3)
        np.testing.assert_allclose(res.image, np.clip(want, 0, 1), atol=2e-3)


def _bilinear_mirror(t, s, u):
    n = t.shape[0]

    def coord(x):
        m = x - 2.0 * np.floor(x / 2.0)
        m = np.where(m > 1.0, 2.0 - m, m)
        return m * (n - 1)

    x, y = coord(s), coord(u)
    x0 = np.clip(np.floor(x).astype(int), 0, n - 2)
    y0 = np.clip(np.floor(y).astype(int), 0, n - 2)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    return ((t[y0, x0] * (1 - fx) + t[y0, x0 + 1] * fx) * (1 - fy) + (t[y0 + 1, x0] * (1 - fx) + t[y0 + 1, x0 + 1] * fx) * fy)


class TestHighlights:
    def test_specular_depends_on_the_view_and_only_in_images(self):
        sphere = M.sphere(1.0, 48)
        light = Light(direction=(0.0, 0.0, 1.0), ambient=0.2)
        glossy = Material("uniform", (0.4,) * 3, (0.4,) * 3, 1.0, 0.0, specular=0.8, shininess=20.0)
        matte = Material("uniform", (0.4,) * 3, (0.4,) * 3, 1.0, 0.0)
        from aramvs.synth.cameras import intrinsics, look_at

        K = intrinsics(48, 48, 40.0)
        views = [look_at((0.0, 0.0, 6.0), (0, 0, 0), up=(0, 1, 0)), look_at((6.0, 0.0, 0.5), (0, 0, 0))]
        top = np.array([[0.0, 0.0, 1.0]])
        for mat, differs in ((glossy, True), (matte, False)):
            r = Renderer(sphere, [mat], light)
            centre = [r.render(K, E, 48, 48, supersample=1).image[23:25, 23:25].mean() for E in views[:1]]
            diffuse = r.shade_points(top, top, np.zeros(1, np.int32))[0].mean()
            assert (abs(centre[0] - diffuse) > 0.1) == differs, (centre, diffuse)


class TestFamilies:
    @pytest.mark.parametrize("family", WORLD_FAMILIES)
    def test_builds_and_is_seeded(self, family):
        cfg = preset(family, seed=123, width=96, height=64, num_views=6, photo_fraction=0.0)
        a, b = build_scene(cfg), build_scene(cfg)
        assert len(a.cameras) == 6 and len(a.objects) >= 4 and a.extent > 0
        assert np.array_equal(a.mesh.vertices, b.mesh.vertices) and a.materials == b.materials
        c = build_scene(preset(family, seed=124, width=96, height=64, num_views=6, photo_fraction=0.0))
        assert c.mesh.vertices.shape != a.mesh.vertices.shape or not np.array_equal(c.mesh.vertices, a.mesh.vertices)

    @pytest.mark.parametrize("family", ["objects", "room"])
    def test_cameras_see_the_scene(self, family):
        cfg = preset(family, seed=7, width=64, height=48, num_views=4, photo_fraction=0.0)
        spec = build_scene(cfg)
        r = Renderer(spec.mesh, spec.materials, spec.light)
        for K, E in spec.cameras:
            d = r.render(K, E, 48, 64, supersample=1).depth
            assert (d > 0).mean() > 0.5

    @pytest.mark.parametrize("family", WORLD_FAMILIES)
    def test_neighbouring_views_overlap(self, family):
        # Matching is only learnable where the sources see what the reference sees: each
        # view's best neighbour must see (same surface, depth within 1 %) most of its pixels.
        # The first world (wide rings, fast-turning walks) gave 0.44-0.49 in rooms and
        # outdoors; DTU-like spacing gives about 0.65-0.8.
        shares = []
        for seed in (31, 32, 33):
            spec = build_scene(preset(family, seed=seed, width=80, height=64, num_views=8, photo_fraction=0.0))
            r = Renderer(spec.mesh, spec.materials, spec.light)
            depths = [r.render(K, E, 64, 80, supersample=1).depth for K, E in spec.cameras]
            for i, (K, E) in enumerate(spec.cameras):
                shares.append(max(_covisible_share(depths[i], K, E, depths[j], *spec.cameras[j])
                                  for j in range(len(depths)) if j != i))
        assert np.median(shares) > 0.6, np.round(shares, 2)

    def test_scale_follows_scale_range(self):
        small = build_scene(preset("objects", seed=5, num_views=3, scale_range=(0.5, 0.5), photo_fraction=0.0))
        big = build_scene(preset("objects", seed=5, num_views=3, scale_range=(40.0, 40.0), photo_fraction=0.0))
        assert small.extent == pytest.approx(0.5) and big.extent == pytest.approx(40.0)
        np.testing.assert_allclose(big.mesh.vertices, small.mesh.vertices * 80.0, rtol=1e-9, atol=1e-9)

    @needs_photos
    def test_photo_materials_are_used(self):
        spec = build_scene(preset("objects", seed=11, num_views=3, photo_fraction=1.0))
        assert spec.textures is not None and any(m.tex_id >= 0 for m in spec.materials)


class TestEffects:
    def test_deterministic_shapes_and_range(self):
        img = torch.rand(3, 3, 32, 40)
        p = draw_params(3, np.random.default_rng(4))
        a, b = apply_effects(img, p), apply_effects(img, p)
        assert a.shape == img.shape and torch.equal(a, b)
        assert a.min() >= 0 and a.max() <= 1
        assert torch.allclose(a * 255, (a * 255).round(), atol=1e-4)  # 8-bit levels
        assert not torch.equal(a[0], a[1])  # views differ

    def test_auto_exposure_brings_dark_views_up(self):
        dark = torch.full((2, 3, 32, 32), 0.05) + 0.01 * torch.rand(2, 3, 32, 32)
        fx = CameraEffects(target=(0.45, 0.45), exposure=(0.0, 0.0), vignetting=(0.0, 0.0), blur_prob=0.0,
                           gamma=(1.0, 1.0), shot_noise=(0.0, 0.0), read_noise=(0.0, 0.0), jpeg_prob=0.0,
                           white_balance=0.0)
        out = apply_effects(dark, draw_params(2, np.random.default_rng(0), fx))
        assert out.mean().item() == pytest.approx(0.45, abs=0.01)

    def test_jpeg_changes_images(self):
        img = torch.rand(1, 3, 32, 32)
        fx = CameraEffects(jpeg_prob=1.0, jpeg_quality=(30, 30), blur_prob=0.0)
        nojpeg = CameraEffects(jpeg_prob=0.0, blur_prob=0.0)
        a = apply_effects(img, draw_params(1, np.random.default_rng(2), fx))
        b = apply_effects(img, draw_params(1, np.random.default_rng(2), nojpeg))
        assert (a - b).abs().mean() > 0.01

    def test_bad_input(self):
        from aramvs.errors import ConfigError

        with pytest.raises(ConfigError):
            apply_effects(torch.rand(3, 32, 32), draw_params(1, np.random.default_rng(0)))
        with pytest.raises(ConfigError):
            CameraEffects(jpeg_prob=2.0)


def test_world_scene_is_written_with_relative_gt_spacing(tmp_path):
    import json

    from aramvs.synth import generate_scene

    cfg = preset("objects", seed=3, width=64, height=64, num_views=4, photo_fraction=0.0, gt_point_spacing=0.02,
                 pair_samples=500, scale_range=(2.0, 2.0))
    out = generate_scene(cfg, tmp_path / "s", progress=False)
    doc = json.loads((out / "gt" / "scene.json").read_text())
    assert doc["extent"] == pytest.approx(2.0) and doc["points"]["spacing"] == pytest.approx(0.04)
    assert doc["dtu_mm"] == pytest.approx(2.0 / 400.0)
    from aramvs.data.cams import read_cam

    cam = read_cam(out / "cams" / "00000000_cam.txt")
    assert 0 < cam.depth_min < cam.depth_max and math.isfinite(cam.depth_max)


def _covisible_share(depth, K, E, depth_s, K_s, E_s) -> float:
    """Share of a view's valid pixels that another view sees: inside it, at the same depth (1 %)."""
    H, W = depth.shape
    v, u = np.nonzero(depth > 0)
    if len(u) == 0:
        return 0.0
    z = depth[v, u].astype(np.float64)
    cam = np.linalg.inv(K) @ np.stack([u * z, v * z, z])
    world = np.linalg.inv(E) @ np.vstack([cam, np.ones(len(z))])
    c = (E_s @ world)[:3]
    p = K_s @ c
    with np.errstate(divide="ignore", invalid="ignore"):
        us, vs = np.round(p[0] / p[2]), np.round(p[1] / p[2])
    ok = (c[2] > 0) & (us >= 0) & (us < W) & (vs >= 0) & (vs < H)
    hit = np.abs(depth_s[vs[ok].astype(int), us[ok].astype(int)] - c[2][ok]) < 0.01 * c[2][ok]
    return float(hit.sum()) / len(z)
