"""Colour maps, PNG writing, the point renderer and the report composer."""
import cv2
import numpy as np
import pytest
import torch

from aramvs.errors import ConfigError
from aramvs.viz.colormap import (apply_colormap, colorize_confidence, colorize_depth, colorize_error,
                                 robust_range, to_uint8_image, write_png)
from aramvs.viz.render import auto_cameras, project, render_points, render_views
from aramvs.viz.report import Panel, ReportLayout, compose_report, fit_image, metrics_panel, write_report

RNG = np.random.default_rng(5)


class TestApplyColormap:
    def test_ends_and_invalid(self):
        v = np.array([[0.0, 1.0, 2.0, np.nan]])
        out = apply_colormap(v, np.array([[True, True, True, False]]), "gray")
        assert out.dtype == np.uint8 and out.shape == (1, 4, 3)
        assert out[0, :, 0].tolist() == [0, 255, 255, 0]
        turbo = apply_colormap(np.array([[0.0, 1.0]]), np.ones((1, 2), bool), "turbo")
        assert turbo[0, 0, 2] > turbo[0, 0, 0] and turbo[0, 1, 0] > turbo[0, 1, 2]  # blue -> red
        with pytest.raises(ConfigError, match="unknown colormap"):
            apply_colormap(v, np.ones((1, 4), bool), "rainbow9")


class TestRobustRange:
    def test_percentiles_ignore_invalid(self):
        d = np.concatenate([np.arange(1, 101, dtype=float), [0.0, np.inf]])
        lo, hi = robust_range(d, percentiles=(0, 100))
        assert (lo, hi) == (1.0, 100.0)
        assert robust_range(np.zeros(3)) == (0.0, 1.0)


class TestColorizeDepth:
    def test_shape_invalid_black_and_order(self):
        d = RNG.uniform(1, 2, (12, 16))
        d[0] = 0
        d[1, 0] = np.nan
        mask = np.ones_like(d, bool)
        mask[2, 0] = False
        out = colorize_depth(torch.from_numpy(d), mask)
        assert out.shape == (12, 16, 3) and out.dtype == np.uint8
        assert not out[0].any() and not out[1, 0].any() and not out[2, 0].any()
        assert out[3:].reshape(-1, 3).any(axis=1).all()
        ramp = colorize_depth(np.array([[1.0, 2.0]]), value_range=(1.0, 2.0))
        assert ramp[0, 0, 0] > ramp[0, 0, 2] and ramp[0, 1, 2] > ramp[0, 1, 0]  # near red, far blue
        with pytest.raises(ConfigError, match=r"\[H, W\]"):
            colorize_depth(np.ones((2, 2, 2)))


class TestColorizeConfidence:
    def test_fixed_scale(self):
        out = colorize_confidence(np.array([[0.0, 1.0, np.nan]]))
        ref = cv2.applyColorMap(np.array([[0, 255]], np.uint8), cv2.COLORMAP_VIRIDIS)[..., ::-1]
        assert np.array_equal(out[:, :2], ref) and not out[0, 2].any()


class TestColorizeError:
    def test_signed_and_unsigned(self):
        e = np.array([[-2.0, 0.0, 2.0, 5.0]])
        s = colorize_error(e, vmax=2.0, signed=True)
        assert s[0, 0, 2] > s[0, 0, 0]  # negative -> blue
        assert s[0, 2, 0] > s[0, 2, 2]  # positive -> red
        assert s[0, 1].min() > 240  # zero -> white
        assert np.array_equal(s[0, 2], s[0, 3])  # saturates at vmax
        u = colorize_error(np.abs(e), np.array([[True, True, True, False]]), vmax=2.0)
        assert u.shape == (1, 4, 3) and not u[0, 3].any()
        with pytest.raises(ConfigError):
            colorize_error(e, vmax=0)


class TestToUint8Image:
    def test_float32_gives_the_float64_rounding(self):
        """The float32 path rounds every value as the float64 formula does, halfway points
        (k + 0.5) / 255 and their float32 neighbours included."""
        k = np.arange(256, dtype=np.float64)
        v = np.concatenate([k / 255, (k + 0.5) / 255, RNG.uniform(-0.5, 1.5, 30000)]).astype(np.float32)
        up, down = np.nextafter(v, np.float32(2)), np.nextafter(v, np.float32(-2))
        v = np.concatenate([v, up, down, np.nextafter(up, np.float32(2)), np.nextafter(down, np.float32(-2)),
                            np.array([np.nan, np.inf, -np.inf, 0.0, 1.0, -0.0], np.float32)])
        a = v[:v.size // 3 * 3].reshape(-1, 1, 3)
        want = np.round(np.clip(np.nan_to_num(a.astype(np.float64)), 0.0, 1.0) * 255).astype(np.uint8)
        assert np.array_equal(to_uint8_image(a), want)

    def test_layouts(self):
        chw = torch.rand(3, 5, 7)
        out = to_uint8_image(chw)
        assert out.shape == (5, 7, 3) and out.dtype == np.uint8
        assert to_uint8_image(np.zeros((5, 7))).shape == (5, 7, 3)
        with pytest.raises(ConfigError):
            to_uint8_image(np.zeros((5, 7, 4)))


class TestWritePng:
    def test_round_trip_rgb(self, tmp_path):
        img = RNG.integers(0, 256, (9, 11, 3), dtype=np.uint8)
        path = write_png(tmp_path / "sub" / "a.png", img)
        back = cv2.imread(str(path), cv2.IMREAD_COLOR)[..., ::-1]
        assert np.array_equal(back, img)
        assert [p.name for p in (tmp_path / "sub").iterdir()] == ["a.png"]  # no temp file left

    def test_mapped_keeps_the_pixels_and_is_smaller_for_a_map(self, tmp_path):
        yy, xx = np.mgrid[0:240, 0:320]
        depth = (500 + 80 * np.sin(xx / 40.0) + 40 * np.cos(yy / 30.0)).astype(np.float32)
        depth[100:140, 50:90] = 0  # invalid: black
        rgb = colorize_depth(depth)
        a = write_png(tmp_path / "a.png", rgb)
        b = write_png(tmp_path / "b.png", rgb, mapped=True)
        for p in (a, b):
            assert np.array_equal(cv2.imread(str(p), cv2.IMREAD_COLOR)[..., ::-1], rgb)
        assert b.stat().st_size < a.stat().st_size  # no row filters: a map's rows repeat their colours


def _camera(f=100.0, w=64, h=48):
    k = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    return k, np.eye(4)


class TestProject:
    def test_pinhole(self):
        k, e = _camera()
        e[:3, 3] = [1.0, 0, 0]
        uv, z = project(np.array([[0.0, 0.5, 2.0]]), k, e)
        assert z.tolist() == [2.0]
        assert uv[0].tolist() == pytest.approx([31.5 + 100 * 1 / 2, 23.5 + 100 * 0.5 / 2])


class TestRenderPoints:
    def test_point_lands_where_projected_and_zbuffer(self):
        k, e = _camera()
        pts = np.array([[0.2, -0.1, 2.0], [0.4, -0.2, 4.0], [0.0, 0.0, -1.0]])  # 2nd hidden, 3rd behind
        cols = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], np.uint8)
        img, depth = render_points(pts, cols, k, e, (48, 64))
        u, v = round(31.5 + 100 * 0.1), round(23.5 - 100 * 0.05)
        assert img[v, u].tolist() == [255, 0, 0] and depth[v, u] == pytest.approx(2.0)
        assert (img.reshape(-1, 3).any(1)).sum() == 1  # the hidden and the behind point draw nothing
        img2, _ = render_points(pts[1:2], cols[1:2], k, e, (48, 64), radius=1, background=(9, 9, 9))
        u2, v2 = u, v
        assert (img2[v2 - 1:v2 + 2, u2 - 1:u2 + 2] == [0, 255, 0]).all()
        assert img2[0, 0].tolist() == [9, 9, 9]

    def test_errors(self):
        k, e = _camera()
        with pytest.raises(ConfigError):
            render_points(np.zeros((2, 2)), None, k, e, (4, 4))
        with pytest.raises(ConfigError):
            render_points(np.zeros((2, 3)), np.zeros((3, 3)), k, e, (4, 4))


class TestAutoCameras:
    def test_frames_the_cloud_from_the_hinted_side(self):
        pts = np.column_stack([RNG.uniform(-10, 10, 4000), RNG.uniform(-5, 5, 4000), RNG.normal(0, 0.1, 4000)])
        pts += [100.0, 50.0, 0.0]
        cams = auto_cameras(pts, (60, 80), n_views=2, toward=[100.0, 50.0, 500.0])
        assert len(cams) == 2
        k, e = cams[0]
        centre = -e[:3, :3].T @ e[:3, 3]
        assert centre[2] > 0  # on the side of the hint, looking along the thin axis
        uv, z = project(pts, k, e)
        assert (z > 0).all()
        assert ((uv[:, 0] >= 0) & (uv[:, 0] <= 79) & (uv[:, 1] >= 0) & (uv[:, 1] <= 59)).float().mean() > 0.98
        for _, ei in cams:
            np.testing.assert_allclose(ei[:3, :3] @ ei[:3, :3].T, np.eye(3), atol=1e-9)
        with pytest.raises(ConfigError):
            auto_cameras(pts, (60, 80), n_views=0)


class TestRenderViews:
    def test_two_nonempty_views(self):
        pts = RNG.normal(size=(3000, 3)) * [3, 2, 1]
        views = render_views(pts, RNG.uniform(0, 1, (3000, 3)), (40, 50))
        assert len(views) == 2 and all(v.shape == (40, 50, 3) and v.any() for v in views)
        assert not np.array_equal(views[0], views[1])


class TestFitImage:
    def test_letterbox(self):
        out = fit_image(np.zeros((10, 40, 3), np.uint8), (20, 20), background=(255, 255, 255))
        assert out.shape == (20, 20, 3)
        assert (out[:7] == 255).all() and (out[8:12] == 0).all()


class TestMetricsPanel:
    def test_draws_text_and_overflow(self):
        m = {f"metric_{i}": i * 0.123456 for i in range(40)}
        out = metrics_panel(m, (120, 200))
        assert out.shape == (120, 200, 3) and (out < 128).any()
        assert (metrics_panel({}, (40, 40)) == 255).all()


class TestComposeReport:
    def test_expected_size_and_content(self):
        layout = ReportLayout(columns=3, panel_size=(60, 80), pad=4, caption_height=20, title_height=30)
        panels = [Panel("ref", RNG.uniform(0, 1, (3, 30, 40))), ("depth", colorize_depth(RNG.uniform(1, 2, (30, 40))))]
        page = compose_report(panels + [("conf", np.zeros((30, 40)))], title="scan24",
                              metrics={"epe": 0.5}, layout=layout)
        assert page.shape == (30 + 2 * (20 + 60 + 4) + 4, 3 * (80 + 4) + 4, 3)
        assert page.shape[:2] == layout.page_size(4)
        top = 30 + 20
        assert page[top:top + 60, 4 + 84:4 + 84 + 80].std() > 10  # the depth panel is drawn
        with pytest.raises(ConfigError):
            compose_report([], layout=layout)


class TestWriteReport:
    def test_writes_png(self, tmp_path):
        path = write_report(tmp_path / "report.png", [("a", np.ones((10, 10, 3)))], title="t")
        img = cv2.imread(str(path))
        assert img.shape[:2] == ReportLayout().page_size(1)


class TestViewPanels:
    def test_panels_for_what_is_given(self):
        from aramvs.viz.report import view_panels
        gt = RNG.uniform(1, 2, (24, 32))
        gt[:4] = 0
        depth = gt + RNG.normal(0, 0.01, gt.shape)
        pts = RNG.normal(size=(500, 3))
        panels = view_panels(image=RNG.uniform(0, 1, (24, 32, 3)), depth=depth, confidence=RNG.uniform(0, 1, (24, 32)),
                             gt=gt, error_vmax=0.05, points=pts, render_size=(30, 40))
        titles = [p.title for p in panels]
        assert titles == ["reference image", "depth", "GT depth", "error (+-0.05)", "confidence",
                          "point cloud, view 1", "point cloud, view 2"]
        err = panels[3].image
        assert err.shape == (24, 32, 3) and not err[:4].any() and err[4:].any()
        assert [p.title for p in view_panels(depth=depth)] == ["depth"]
        with pytest.raises(ConfigError, match="differ"):
            view_panels(depth=depth[:10], gt=gt)
