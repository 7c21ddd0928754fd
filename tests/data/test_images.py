"""Image reading, structural checks and the resize/crop/pad plan."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from aramvs.data.imagefile import image_size, image_size_from_bytes, image_sizes
from aramvs.data.images import ImagePlan, plan_image, read_depth, read_image, read_mask, read_resized
from aramvs.data.pfm import write_pfm
from aramvs.errors import ConfigError, SceneFormatError


def encode(img, ext=".png") -> bytes:
    ok, buf = cv2.imencode(ext, img)
    assert ok
    return buf.tobytes()


class TestImageSize:
    @pytest.mark.parametrize("ext", [".png", ".jpg"])
    def test_matches_decoder(self, tmp_path, rng, ext):
        img = rng.integers(0, 255, (37, 53, 3), dtype=np.uint8)
        p = tmp_path / f"a{ext}"
        p.write_bytes(encode(img, ext))
        assert image_size(p) == (37, 53)

    def test_large_exif_before_frame(self, tmp_path, rng):
        data = encode(rng.integers(0, 255, (20, 30, 3), dtype=np.uint8), ".jpg")
        app = b"\xff\xe1" + (65535).to_bytes(2, "big") + b"\0" * 65533  # a full-size APP1 segment
        p = tmp_path / "big.jpg"
        p.write_bytes(data[:2] + app + app + data[2:])
        assert image_size(p) == (20, 30)  # header found past the first 64 KiB
        assert cv2.imdecode(np.frombuffer(p.read_bytes(), np.uint8), cv2.IMREAD_COLOR).shape == (20, 30, 3)

    @pytest.mark.parametrize("ext, cut, message", [
        (".png", 20, "truncated PNG header"), (".png", -12, "no IEND"),
        (".jpg", 10, "truncated JPEG header"), (".jpg", -2, "no end-of-image"),
    ])
    def test_truncated(self, tmp_path, rng, ext, cut, message):
        data = encode(rng.integers(0, 255, (16, 16, 3), dtype=np.uint8), ext)
        p = tmp_path / f"t{ext}"
        p.write_bytes(data[:cut])
        with pytest.raises(SceneFormatError, match=message):
            image_size(p)

    def test_not_an_image_and_missing(self, tmp_path):
        (tmp_path / "x.png").write_text("hello")
        with pytest.raises(SceneFormatError, match="not a PNG or JPEG"):
            image_size(tmp_path / "x.png")
        with pytest.raises(SceneFormatError, match="cannot read image"):
            image_size(tmp_path / "nope.png")


class TestImageSizes:
    def _files(self, tmp_path, rng, n=11):
        paths, shapes = [], []
        for i in range(n):
            hw = (10 + i, 30 - i)
            ext = ".png" if i % 2 else ".jpg"
            p = tmp_path / f"{i:03d}{ext}"
            p.write_bytes(encode(rng.integers(0, 255, (*hw, 3), dtype=np.uint8), ext))
            paths.append(p)
            shapes.append(hw)
        return paths, shapes

    @pytest.mark.parametrize("threads", [1, 3, 8])
    def test_order_and_sizes(self, tmp_path, rng, threads):
        paths, shapes = self._files(tmp_path, rng)
        assert image_sizes(paths, threads=threads) == shapes
        assert image_sizes(reversed(paths), threads=threads) == shapes[::-1]
        assert image_sizes([], threads=threads) == []

    @pytest.mark.parametrize("threads", [1, 4])
    def test_first_failure_in_order(self, tmp_path, rng, threads):
        paths, _ = self._files(tmp_path, rng)
        paths[7].write_bytes(paths[7].read_bytes()[:10])
        paths[3].write_text("hello")
        with pytest.raises(SceneFormatError, match="not a PNG or JPEG") as e:
            image_sizes(paths, threads=threads)
        assert paths[3].name in str(e.value)


class TestImageSizeFromBytes:
    def test_corrupt_segments(self):
        with pytest.raises(SceneFormatError, match="segment length"):
            image_size_from_bytes(b"\xff\xd8\xff\xe0\x00\x01" + b"\0" * 10)
        with pytest.raises(SceneFormatError, match="no marker"):
            image_size_from_bytes(b"\xff\xd8\x12\x34")
        with pytest.raises(SceneFormatError, match="scan before the frame"):
            image_size_from_bytes(b"\xff\xd8\xff\xda\x00\x02\xff\xd9")
        png = b"\x89PNG\r\n\x1a\n" + (13).to_bytes(4, "big") + b"IHDR" + b"\0" * 17 + b"IEND"
        with pytest.raises(SceneFormatError, match="size 0x0"):
            image_size_from_bytes(png)


class TestReadImage:
    def test_rgb_float(self, tmp_path, rng):
        bgr = rng.integers(0, 256, (9, 11, 3), dtype=np.uint8)
        cv2.imwrite(str(tmp_path / "a.png"), bgr)
        img = read_image(tmp_path / "a.png")
        assert img.dtype == np.float32 and img.shape == (9, 11, 3)
        np.testing.assert_allclose(img, bgr[..., ::-1] / 255.0, atol=1e-7)

    def test_16bit_and_grey(self, tmp_path, rng):
        a16 = rng.integers(0, 65536, (5, 6, 3), dtype=np.uint16)
        cv2.imwrite(str(tmp_path / "b.png"), a16)
        np.testing.assert_allclose(read_image(tmp_path / "b.png"), a16[..., ::-1] / 65535.0, atol=1e-6)
        g = rng.integers(0, 256, (5, 6), dtype=np.uint8)
        cv2.imwrite(str(tmp_path / "g.png"), g)
        img = read_image(tmp_path / "g.png")
        assert img.shape == (5, 6, 3)
        np.testing.assert_allclose(img[..., 1], g / 255.0, atol=1e-7)

    @pytest.mark.parametrize("dtype, scale", [(np.uint8, 255.0), (np.uint16, 65535.0)])
    def test_values_exactly_the_float32_quotient(self, tmp_path, rng, dtype, scale):
        """The same float32 values as ``astype(float32) / scale`` of the RGB image (what
        the data sets produced before the conversion moved after BGR -> RGB)."""
        bgr = rng.integers(0, np.iinfo(dtype).max + 1, (31, 17, 3), dtype=dtype)
        cv2.imwrite(str(tmp_path / "a.png"), bgr)
        img = read_image(tmp_path / "a.png")
        assert img.flags.c_contiguous and img.dtype == np.float32
        assert np.array_equal(img, np.ascontiguousarray(bgr.astype(np.float32)[..., ::-1] / scale))

    def test_corrupt(self, tmp_path, rng):
        data = bytearray(encode(rng.integers(0, 256, (32, 32, 3), dtype=np.uint8)))
        data[40:60] = b"\0" * 20  # break the pixel data, keep header and IEND
        (tmp_path / "c.png").write_bytes(bytes(data))
        with pytest.raises(SceneFormatError, match="cannot decode"):
            read_image(tmp_path / "c.png")
        (tmp_path / "e.jpg").write_bytes(b"")
        with pytest.raises(SceneFormatError):
            read_image(tmp_path / "e.jpg")


class TestReadMask:
    def test_threshold_and_channels(self, tmp_path):
        m = np.array([[0, 10, 11, 255]], np.uint8)
        cv2.imwrite(str(tmp_path / "m.png"), m)
        assert read_mask(tmp_path / "m.png", 10).tolist() == [[False, False, True, True]]
        assert read_mask(tmp_path / "m.png").tolist() == [[False, False, False, True]]
        c = np.zeros((1, 2, 3), np.uint8)
        c[0, 1, 0] = 200
        cv2.imwrite(str(tmp_path / "c.png"), c)
        assert read_mask(tmp_path / "c.png").tolist() == [[False, True]]


class TestReadDepth:
    def test_invalid_values_become_zero(self, tmp_path):
        write_pfm(tmp_path / "d.pfm", np.array([[1.5, np.nan], [-2.0, np.inf]], np.float32))
        assert read_depth(tmp_path / "d.pfm").tolist() == [[1.5, 0.0], [0.0, 0.0]]
        write_pfm(tmp_path / "c.pfm", np.zeros((2, 2, 3)))
        with pytest.raises(SceneFormatError, match="one channel"):
            read_depth(tmp_path / "c.pfm")


def project(K, X):
    x = K @ X
    return x[:2] / x[2]


class TestPlanImage:
    @pytest.mark.parametrize("fit, anchor, out, offset", [
        ("pad", "topleft", (128, 192), (0, 0)), ("pad", "centre", (128, 192), (-13, -8)),
        ("crop", "topleft", (64, 128), (0, 0)), ("crop", "centre", (64, 128), (19, 24)),
    ])
    def test_sizes_offsets(self, fit, anchor, out, offset):
        p = plan_image((102, 176), fit=fit, anchor=anchor)
        assert p.out_hw == out and (p.y0, p.x0) == offset and p.resized_hw == (102, 176)

    def test_identity_and_resize(self):
        assert plan_image((512, 640)).is_identity
        p = plan_image((1200, 1600), max_size=800)
        assert p.resized_hw == (600, 800) and p.out_hw == (640, 832)
        assert plan_image((100, 100), max_size=800).resized_hw == (100, 100)  # never enlarges

    @pytest.mark.parametrize("kw", [dict(fit="squash"), dict(anchor="middle"), dict(multiple=0),
                                    dict(max_size=0), dict(fit="crop", multiple=256)])
    def test_bad_arguments(self, kw):
        with pytest.raises(ConfigError):
            plan_image((100, 120), **kw)


class TestImagePlan:
    @pytest.mark.parametrize("kw", [dict(fit="pad", anchor="topleft"), dict(fit="pad", anchor="centre"),
                                    dict(fit="crop", anchor="centre"), dict(fit="crop", anchor="topleft")])
    def test_point_lands_where_intrinsics_say(self, rng, kw):
        """A marked pixel at a 3D point's projection moves exactly as the new K predicts."""
        H, W = 90, 150
        K = np.array([[100.0, 0, 71.0], [0, 100.0, 42.0], [0, 0, 1]])
        plan = plan_image((H, W), multiple=32, **kw)
        for _ in range(5):
            X = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), 1.0])
            u, v = np.round(project(K, X)).astype(int)
            X = np.linalg.inv(K) @ np.array([u, v, 1.0])  # exactly on a pixel centre
            img = np.zeros((H, W, 3), np.float32)
            img[v, u] = 1
            out = plan.image(img)
            u2, v2 = project(plan.intrinsics(K), X)
            if 0 <= round(v2) < out.shape[0] and 0 <= round(u2) < out.shape[1]:
                assert out[round(v2), round(u2), 0] == 1
                assert out.sum() == 3
            else:
                assert out.sum() == 0  # cropped away

    def test_resize_follows_intrinsics(self):
        """After a 2x downscale a 2x2 white block's centre lands where K predicts."""
        H, W = 64, 96
        K = np.array([[80.0, 0, 40.0], [0, 80.0, 30.0], [0, 0, 1]])
        img = np.zeros((H, W, 3), np.float32)
        img[20:22, 50:52] = 1  # centre at (50.5, 20.5)
        plan = plan_image((H, W), max_size=48, multiple=1)
        out = plan.image(img)
        X = np.linalg.inv(K) @ np.array([50.5, 20.5, 1.0])
        u2, v2 = project(plan.intrinsics(K), X)
        vy, vx = np.unravel_index(np.argmax(out[..., 0]), out.shape[:2])
        assert (vx, vy) == (round(u2), round(v2)) and out[vy, vx, 0] == pytest.approx(1.0)

    def test_nearest_keeps_values_and_pads_invalid(self, rng):
        d = rng.uniform(1, 2, (50, 70)).astype(np.float32)
        plan = plan_image((50, 70), max_size=35, multiple=16, anchor="centre")
        out = plan.nearest(d)
        assert out.shape == plan.out_hw == (32, 48)
        ys, xs = plan.valid_window
        assert np.isin(out[ys, xs], d).all() and (out[ys, xs] > 0).all()
        assert out.sum() == pytest.approx(out[ys, xs].sum())
        m = plan.nearest(d > 1.5)
        assert m.dtype == bool and not m[:ys.start].any()
        with pytest.raises(ValueError, match="plan is for"):
            plan.nearest(np.zeros((3, 3)))

    @pytest.mark.parametrize("kw", [dict(multiple=16), dict(multiple=1), dict(max_size=40, multiple=16),
                                    dict(max_size=40, multiple=16, fit="crop", anchor="centre"),
                                    dict(max_size=90, multiple=32, anchor="centre"),
                                    dict(multiple=32, fit="crop")])
    @pytest.mark.parametrize("channels", [3, 0])
    def test_stack_chw_is_stacking_image(self, rng, kw, channels):
        shape = (45, 70, 3) if channels else (45, 70)
        imgs = [rng.uniform(0, 1, shape).astype(np.float32) for _ in range(3)]
        plan = plan_image((45, 70), **kw)
        want = np.stack([plan.image(im) for im in imgs])
        want = want.transpose(0, 3, 1, 2) if channels else want[:, None]
        got = plan.stack_chw(imgs)
        assert got.shape == want.shape and got.flags.c_contiguous and np.array_equal(got, want)
        with pytest.raises(ValueError, match="plan is for"):
            plan.stack_chw([np.zeros((3, 3, 3), np.float32)])
        into = np.full(want.shape, np.nan, np.float32)  # the padding must be zeroed, not left
        assert plan.stack_chw(imgs, out=into) is into and np.array_equal(into, want)
        # the images resized first (once, cached), the same stack
        pre = [plan.resized(im) for im in imgs]
        assert all(p.shape[:2] == plan.resized_hw for p in pre)
        assert np.array_equal(plan.stack_chw(pre, resized=True), want)
        into[:] = np.nan
        assert plan.stack_chw(pre, out=into, resized=True) is into and np.array_equal(into, want)
        if plan.resized_hw != plan.in_hw:
            with pytest.raises(ValueError, match="resizes to"):
                plan.stack_chw(imgs, resized=True)

    def test_stack_chw_refuses_an_unfit_out(self, rng):
        imgs = [rng.uniform(0, 1, (45, 70, 3)).astype(np.float32) for _ in range(2)]
        plan = plan_image((45, 70), multiple=16)
        H, W = plan.out_hw
        for bad in (np.zeros((2, 3, H, W + 1), np.float32), np.zeros((2, 3, H, W), np.float64),
                    np.zeros((2, 3, W, H), np.float32).transpose(0, 1, 3, 2)):
            with pytest.raises(ValueError, match="out must be a C-contiguous"):
                plan.stack_chw(imgs, out=bad)

    def test_direct_construction(self):
        p = ImagePlan(in_hw=(4, 4), resized_hw=(4, 4), y0=-1, x0=1, out_hw=(4, 4))
        a = np.arange(16, dtype=np.float32).reshape(4, 4)
        assert p.nearest(a).tolist() == [[0, 0, 0, 0], [1, 2, 3, 0], [5, 6, 7, 0], [9, 10, 11, 0]]
        np.testing.assert_allclose(p.intrinsics(np.eye(3))[:2, 2], [-1, 1])


class TestReadResized:
    def test_the_plans_resize_of_the_image(self, tmp_path, rng):
        img = (rng.uniform(0, 255, (48, 80, 3))).astype(np.uint8)
        path = tmp_path / "a.png"
        cv2.imwrite(str(path), img)
        plan = plan_image((48, 80), max_size=40, multiple=8)
        got = read_resized(plan, path)
        assert got.shape[:2] == plan.resized_hw and np.array_equal(got, plan.resized(read_image(path)))

    def test_another_size_is_named(self, tmp_path, rng):
        path = tmp_path / "odd.png"
        cv2.imwrite(str(path), np.zeros((30, 40, 3), np.uint8))
        with pytest.raises(SceneFormatError, match=r"odd\.png.*40x30.*80x48"):
            read_resized(plan_image((48, 80), max_size=40, multiple=8), path)


def _item_views(root, rng, n: int):
    """``n`` random 80x48 PNGs under ``root``, the plan that halves them (padded to 16), and
    their cameras: (paths, plan, Ks, Es) for :func:`build_item`."""
    paths = []
    for k in range(n):
        paths.append(root / f"{k}.png")
        cv2.imwrite(str(paths[-1]), (rng.uniform(0, 255, (48, 80, 3))).astype(np.uint8))
    plan = plan_image((48, 80), max_size=40, multiple=16)
    return paths, plan, [np.diag([50.0, 50.0, 1.0])] * n, [np.eye(4)] * n


class TestBuildItemReads:
    """build_item from pre-resized images (resized=) and from some of its images (only=)."""

    def test_the_same_item_from_resized_images(self, tmp_path, rng):
        from functools import partial

        import torch

        from aramvs.data._items import build_item

        paths, plan, Ks, Es = _item_views(tmp_path, rng, 3)
        kw = dict(view_id=0, scene="s", plan_kw={}, plan=plan)
        a = build_item(paths, Ks, Es, (1.0, 2.0), **kw)
        b = build_item(paths, Ks, Es, (1.0, 2.0), read=partial(read_resized, plan), resized=True, **kw)
        assert a.keys() == b.keys()
        for k in a:
            assert torch.equal(a[k], b[k]) if isinstance(a[k], torch.Tensor) else a[k] == b[k]
        with pytest.raises(ValueError, match="need their plan"):
            build_item(paths, Ks, Es, (1.0, 2.0), view_id=0, scene="s", plan_kw={}, resized=True)
        with pytest.raises(SceneFormatError, match=r"0\.png.*resized image is 80x48"):
            build_item(paths, Ks, Es, (1.0, 2.0), resized=True, **kw)  # read_image: not resized

    @pytest.mark.parametrize("pin", [False, True])
    def test_only_some_images(self, tmp_path, rng, pin):
        import torch

        from aramvs.data._items import build_item

        if pin and not torch.cuda.is_available():
            pytest.skip("page-locked memory needs CUDA")
        paths, plan, Ks, Es = _item_views(tmp_path, rng, 4)
        kw = dict(view_id=0, scene="s", plan_kw={}, plan=plan, pin_images=pin)
        full = build_item(paths, Ks, Es, (1.0, 2.0), **kw)
        read = []
        part = build_item(paths, Ks, Es, (1.0, 2.0), read=lambda p: read.append(p.name) or read_image(p), only=(2, 0),
                          **kw)
        assert read == ["0.png", "2.png"] and part["images_read"] == (0, 2) and "images_read" not in full
        assert part["images"].shape == (2,) + full["images"].shape[1:]  # the two read, in order
        assert part["images"].is_pinned() == pin
        for j, k in enumerate((0, 2)):
            assert torch.equal(part["images"][j], full["images"][k])
        for key in ("intrinsics", "extrinsics", "depth_range", "image_valid"):
            assert torch.equal(part[key], full[key])
        for bad in ((), (4,), (-1, 0)):
            with pytest.raises(ValueError, match="positions in 0..3"):
                build_item(paths, Ks, Es, (1.0, 2.0), only=bad, **kw)
