"""Middlebury and COLMAP importers and the COLMAP model parsers."""
from __future__ import annotations

import struct

import numpy as np
import pytest

from _datafixtures import (colmap_bin_bytes, random_image, synthetic_colmap, write_colmap_bin, write_colmap_images,
                           write_colmap_text, write_png)
from aramvs.data.importers import import_colmap, import_middlebury
from aramvs.data.importers.colmap import pinhole_intrinsics
from aramvs.data.importers.colmap_model import (ColmapCamera, parse_cameras_bin, parse_cameras_text, parse_images_bin,
                                                parse_images_text, parse_points_bin, parse_points_text,
                                                qvec_to_rotation, read_colmap_model)
from aramvs.data.importers.middlebury import parse_middlebury_par, read_middlebury_bbox
from aramvs.data.scene import Scene
from aramvs.errors import ConfigError, SceneFormatError
from aramvs.geometry import look_at


def par_text(rng, n=6, radius=0.6):
    lines = [str(n)]
    for i in range(n):
        a = np.radians(360 / n * i)
        E = look_at([radius * np.cos(a), radius * np.sin(a), 0.1], (0.0, 0.0, 0.0), up=(0.0, 0.0, -1.0))
        K = [1500.0, 0, 300.0, 0, 1510.0, 240.0, 0, 0, 1]
        lines.append(f"img{i + 1:04d}.png " + " ".join(repr(float(v)) for v in K + E[:3, :3].ravel().tolist()
                                                        + E[:3, 3].tolist()))
    return "\n".join(lines) + "\n"


def middlebury_input(tmp_path, rng, n=6, readme=True):
    d = tmp_path / "mb"
    d.mkdir()
    (d / "x_par.txt").write_text(par_text(rng, n))
    for i in range(n):
        write_png(d / f"img{i + 1:04d}.png", random_image(rng, (48, 64)))
    if readme:
        (d / "README.txt").write_text("The (tight) bounding box for the model is\n(-0.05 -0.05 0.0)\n(0.05 0.05 0.2)\n")
    return d


class TestParseMiddleburyPar:
    def test_known_answer(self, rng):
        entries = parse_middlebury_par(par_text(rng, 3))
        assert [e.name for e in entries] == ["img0001.png", "img0002.png", "img0003.png"]
        assert entries[1].K[1, 1] == 1510.0 and entries[1].line == 3
        np.testing.assert_allclose(entries[0].E[:3, :3] @ entries[0].E[:3, :3].T, np.eye(3), atol=1e-12)

    @pytest.mark.parametrize("mutate, message, line", [
        (lambda t: "", "empty", None),
        (lambda t: "x\n" + t.split("\n", 1)[1], "number of images", 1),
        (lambda t: "4\n" + t.split("\n", 1)[1], "header says 4 images", 4),
        (lambda t: t.replace(" 300.0", " 300.0 1.0", 1), "21 numbers", 2),
        (lambda t: t.replace(" 1510.0", " nan", 1), "non-finite", 2),
        (lambda t: t.replace(" 1510.0", " 0.0", 1), "singular", 2),
        (lambda t: t.replace("img0002", "img0001"), "listed twice", 3),
    ])
    def test_errors(self, rng, mutate, message, line):
        with pytest.raises(SceneFormatError, match=message) as ei:
            parse_middlebury_par(mutate(par_text(rng, 3)), "x_par.txt")
        assert ei.value.line == line


class TestReadMiddleburyBbox:
    def test_readme(self, tmp_path):
        (tmp_path / "R.txt").write_text("blah\nThe bounding box is\n(0.1 0.2 -0.3)\n(-0.1, 0.5, 0.3)\n")
        lo, hi = read_middlebury_bbox(tmp_path / "R.txt")
        assert lo.tolist() == [-0.1, 0.2, -0.3] and hi.tolist() == [0.1, 0.5, 0.3]
        (tmp_path / "N.txt").write_text("no box here")
        assert read_middlebury_bbox(tmp_path / "N.txt") is None
        (tmp_path / "B.txt").write_text("bounding box (1 2 x) (1 2 3)")
        with pytest.raises(SceneFormatError):
            read_middlebury_bbox(tmp_path / "B.txt")


class TestImportMiddlebury:
    def test_import_and_load(self, tmp_path, rng):
        d = middlebury_input(tmp_path, rng)
        out = import_middlebury(d / "x_par.txt", tmp_path / "out", progress=False)
        sc = Scene.load(out)
        assert len(sc.views) == 6 and sc.image_size == (48, 64)
        entries = parse_middlebury_par((d / "x_par.txt").read_text())
        for i, e in enumerate(entries):
            cam = sc.views[i].camera
            np.testing.assert_array_equal(cam.K, e.K)
            np.testing.assert_array_equal(cam.E, e.E)
            z = np.array([[x, y, zz] for x in (-0.05, 0.05) for y in (-0.05, 0.05) for zz in (0, 0.2)]) @ e.E[2, :3] + e.E[2, 3]
            assert cam.depth_min == pytest.approx(z.min() * 0.95) and cam.depth_max == pytest.approx(z.max() * 1.05)
            assert cam.num_planes == 192
        assert sc.sources(0)[:2] in ([1, 5], [5, 1])  # ring neighbours first (60 degrees apart)
        assert (out / "images" / "00000003.png").read_bytes() == (d / "img0004.png").read_bytes()
        assert (out / "image_names.txt").read_text().splitlines()[3] == "00000003 img0004.png"

    def test_output_rules(self, tmp_path, rng):
        d = middlebury_input(tmp_path, rng)
        out = tmp_path / "out"
        out.mkdir()
        (out / "keep.txt").write_text("user file")
        with pytest.raises(ConfigError, match="not empty"):
            import_middlebury(d / "x_par.txt", out, progress=False)
        import_middlebury(d / "x_par.txt", out, overwrite=True, progress=False)
        assert (out / "keep.txt").read_text() == "user file"
        with pytest.raises(ConfigError, match="contains the input"):
            import_middlebury(d / "x_par.txt", d, overwrite=True, progress=False)
        with pytest.raises(ConfigError, match="contains the input"):
            import_middlebury(d / "x_par.txt", tmp_path, overwrite=True, progress=False)

    def test_box_and_range_options(self, tmp_path, rng):
        d = middlebury_input(tmp_path, rng, readme=False)
        with pytest.raises(ConfigError, match="no bounding box"):
            import_middlebury(d / "x_par.txt", tmp_path / "o1", progress=False)
        out = import_middlebury(d / "x_par.txt", tmp_path / "o2", depth_range=(0.3, 0.9), progress=False)
        assert Scene.load(out).views[2].camera.depth_max == pytest.approx(0.9)
        out = import_middlebury(d / "x_par.txt", tmp_path / "o3", bbox=([-0.1] * 3, [0.1] * 3), progress=False)
        assert len(Scene.load(out).views) == 6
        with pytest.raises(ConfigError, match="bbox"):
            import_middlebury(d / "x_par.txt", tmp_path / "o4", bbox=([0.1] * 3, [-0.1] * 3), progress=False)

    def test_unsafe_and_missing_names(self, tmp_path, rng):
        d = middlebury_input(tmp_path, rng)
        text = (d / "x_par.txt").read_text()
        (d / "x_par.txt").write_text(text.replace("img0002.png", "../img0002.png"))
        with pytest.raises(SceneFormatError, match="unsafe file name"):
            import_middlebury(d / "x_par.txt", tmp_path / "o", progress=False)
        (d / "x_par.txt").write_text(text.replace("img0002.png", "other.png"))
        with pytest.raises(SceneFormatError, match="not found"):
            import_middlebury(d / "x_par.txt", tmp_path / "o", progress=False)
        assert not (tmp_path / "o").exists()  # nothing written before the input is validated


class TestColmapText:
    def test_round_trip(self, rng, tmp_path):
        m = synthetic_colmap(rng)
        d = write_colmap_text(tmp_path / "m", m)
        cams = parse_cameras_text((d / "cameras.txt").read_text())
        imgs = parse_images_text((d / "images.txt").read_text())
        pts = parse_points_text((d / "points3D.txt").read_text())
        assert cams[1].model == "PINHOLE" and cams[1].params.tolist() == m["cameras"][1][3]
        assert sorted(imgs) == sorted(m["images"])
        for iid, (q, t, cid, name) in m["images"].items():
            np.testing.assert_allclose(imgs[iid].qvec, q, atol=1e-15)
            assert imgs[iid].name == name and imgs[iid].camera_id == cid
            np.testing.assert_allclose(qvec_to_rotation(imgs[iid].qvec), m["E"][iid][:3, :3], atol=1e-12)
        assert pts.ids.tolist() == list(m["points"])
        for k, (xyz, tr) in enumerate(m["points"].values()):
            assert pts.track_images[pts.track_ptr[k]:pts.track_ptr[k + 1]].tolist() == tr
            np.testing.assert_array_equal(pts.xyz[k], xyz)

    def test_empty_points_line_and_names_with_spaces(self):
        text = "# c\n1 1 0 0 0 0 0 0 1 my image.jpg\n\n2 1 0 0 0 0 0 0 1 b.jpg\n1.0 2.0 -1\n"
        imgs = parse_images_text(text)
        assert imgs[1].name == "my image.jpg" and imgs[2].name == "b.jpg"

    @pytest.mark.parametrize("fn, text, message", [
        (parse_cameras_text, "1 PINHOLE 10 10 1 2 3\n", "needs 4 parameters"),
        (parse_cameras_text, "1 FANCY 10 10 1\n", "unknown model"),
        (parse_cameras_text, "1 PINHOLE 0 10 1 2 3 4\n", "bad size"),
        (parse_cameras_text, "1 PINHOLE 10 10 1 2 3 4\n1 PINHOLE 10 10 1 2 3 4\n", "listed twice"),
        (parse_images_text, "1 0 0 0 0 0 0 0 1 a.jpg\n\n", "quaternion of norm 0"),
        (parse_images_text, "1 1 0 0 0 0 0 0 1\n\n", "IMAGE_ID"),
        (parse_images_text, "1 1 0 0 0 0 0 0 1 a.jpg\n1 2\n", "triples"),
        (parse_points_text, "1 0 0 0 1 2 3 0.5 1\n", "POINT3D_ID"),
        (parse_points_text, "1 0 0 inf 1 2 3 0.5\n", "non-finite"),
    ])
    def test_errors(self, fn, text, message):
        with pytest.raises(SceneFormatError, match=message):
            fn(text, "model.txt")


class TestColmapBinary:
    def test_round_trip_matches_text(self, rng, tmp_path):
        m = synthetic_colmap(rng)
        a = read_colmap_model(write_colmap_bin(tmp_path / "b", m))
        b = read_colmap_model(write_colmap_text(tmp_path / "t", m))
        assert a.images_file.name == "images.bin" and b.images_file.name == "images.txt"
        for iid in m["images"]:
            np.testing.assert_allclose(a.images[iid].qvec, b.images[iid].qvec, atol=1e-15)
            np.testing.assert_array_equal(a.images[iid].tvec, b.images[iid].tvec)
        np.testing.assert_array_equal(a.points.xyz, b.points.xyz)
        np.testing.assert_array_equal(a.points.track_ptr, b.points.track_ptr)
        np.testing.assert_array_equal(a.points.track_images, b.points.track_images)
        assert a.cameras[1].params.tolist() == b.cameras[1].params.tolist()

    def test_truncations_and_counts(self, rng):
        cams, imgs, pts = colmap_bin_bytes(synthetic_colmap(rng, n_points=5))
        for fn, data in ((parse_cameras_bin, cams), (parse_images_bin, imgs), (parse_points_bin, pts)):
            for cut in (0, 4, len(data) // 2, len(data) - 1):
                with pytest.raises(SceneFormatError):
                    fn(data[:cut])
            with pytest.raises(SceneFormatError, match="unexpected bytes"):
                fn(data + b"\0")
            with pytest.raises(SceneFormatError, match="does not fit"):
                fn(struct.pack("<Q", 1 << 60) + data[8:])
        with pytest.raises(SceneFormatError, match="unknown model id"):
            parse_cameras_bin(struct.pack("<QiiQQ", 1, 1, 99, 4, 4) + b"\0" * 64)

    def test_unknown_references(self, rng, tmp_path):
        m = synthetic_colmap(rng, n_points=5)
        m["points"][1000] = (np.zeros(3), [10, 999])
        with pytest.raises(SceneFormatError, match="unknown image 999"):
            read_colmap_model(write_colmap_bin(tmp_path / "b", m))
        m = synthetic_colmap(rng, n_points=5)
        q, t, _, name = m["images"][10]
        m["images"][10] = (q, t, 7, name)
        with pytest.raises(SceneFormatError, match="unknown camera 7"):
            read_colmap_model(write_colmap_text(tmp_path / "t", m))
        with pytest.raises(SceneFormatError, match="model file missing"):
            read_colmap_model(tmp_path / "nothing")


class TestPinholeIntrinsics:
    def test_models(self):
        def cam(model, params):
            return ColmapCamera(1, model, 10, 10, np.array(params, float))
        K = pinhole_intrinsics(cam("PINHOLE", [100, 110, 5.5, 4.5]), "c")
        assert K.tolist() == [[100, 0, 5.0], [0, 110, 4.0], [0, 0, 1]]
        assert pinhole_intrinsics(cam("SIMPLE_RADIAL", [100, 5, 4, 0]), "c", pixel_offset=0)[1, 1] == 100
        assert pinhole_intrinsics(cam("OPENCV", [1, 2, 3, 4, 0, 0, 0, 0]), "c")[0, 2] == 2.5
        with pytest.raises(SceneFormatError, match="image_undistorter"):
            pinhole_intrinsics(cam("OPENCV", [1, 2, 3, 4, 0.1, 0, 0, 0]), "c")
        with pytest.raises(SceneFormatError, match="not a pinhole"):
            pinhole_intrinsics(cam("OPENCV_FISHEYE", [1, 2, 3, 4, 0, 0, 0, 0]), "c")


class TestImportColmap:
    @pytest.mark.parametrize("fmt", ["bin", "txt"])
    def test_import(self, tmp_path, rng, fmt):
        m = synthetic_colmap(rng, n_images=5, n_points=300, model="SIMPLE_RADIAL")
        model = (write_colmap_bin if fmt == "bin" else write_colmap_text)(tmp_path / "sparse", m)
        imgs = write_colmap_images(tmp_path / "images", m, rng)
        out = import_colmap(model, imgs, tmp_path / "scene", progress=False)
        sc = Scene.load(out)
        names = [ln.split()[1] for ln in (out / "image_names.txt").read_text().splitlines()]
        assert names == sorted(n for *_, n in m["images"].values())
        by_name = {n: iid for iid, (*_, n) in m["images"].items()}
        f, cx, cy = m["cameras"][1][3][:3]
        for vid, name in enumerate(names):
            cam = sc.views[vid].camera
            np.testing.assert_allclose(cam.E, m["E"][by_name[name]], atol=1e-12)
            np.testing.assert_allclose(cam.K, [[f, 0, cx - 0.5], [0, f, cy - 0.5], [0, 0, 1]])
            seen = np.array([xyz for xyz, tr in m["points"].values() if by_name[name] in tr])
            z = seen @ cam.E[2, :3] + cam.E[2, 3]
            assert cam.depth_min == pytest.approx(np.percentile(z, 1) * 0.9)
            assert cam.depth_max == pytest.approx(np.percentile(z, 99) * 1.1)
        # cameras 10 degrees apart on an arc: the nearest ones score highest
        first = [sc.sources(v)[0] for v in range(5)]
        assert all(abs(s - v) == 1 for v, s in enumerate(first))

    def test_distortion_and_size_errors(self, tmp_path, rng):
        m = synthetic_colmap(rng, model="SIMPLE_RADIAL", params=[70.0, 32.0, 24.0, 0.01])
        model = write_colmap_text(tmp_path / "sparse", m)
        imgs = write_colmap_images(tmp_path / "images", m, rng)
        with pytest.raises(SceneFormatError, match="image_undistorter"):
            import_colmap(model, imgs, tmp_path / "o", progress=False)
        m = synthetic_colmap(rng)
        model = write_colmap_text(tmp_path / "sparse2", m)
        write_png(imgs / sorted(n for *_, n in m["images"].values())[0], random_image(rng, (30, 30)))
        with pytest.raises(SceneFormatError, match="image is 30x30 but camera 1 is 64x48"):
            import_colmap(model, imgs, tmp_path / "o", progress=False)
        assert not (tmp_path / "o").exists()

    def test_view_without_points_falls_back(self, tmp_path, rng):
        m = synthetic_colmap(rng, n_images=4, n_points=100)
        for pid, (xyz, tr) in list(m["points"].items()):
            tr = [i for i in tr if i != 10]
            if len(tr) < 2:
                del m["points"][pid]
            else:
                m["points"][pid] = (xyz, tr)
        model = write_colmap_bin(tmp_path / "sparse", m)
        imgs = write_colmap_images(tmp_path / "images", m, rng)
        out = import_colmap(model, imgs, tmp_path / "o", progress=False)
        names = [ln.split()[1] for ln in (out / "image_names.txt").read_text().splitlines()]
        vid = names.index(m["images"][10][3])
        sc = Scene.load(out)
        assert 0 < sc.views[vid].camera.depth_min < sc.views[vid].camera.depth_max
        assert sc.sources(vid) == []  # shares no points: no sources


class TestImportMixedSizes:
    def test_colmap_resize_mismatched(self, tmp_path, rng):
        m = synthetic_colmap(rng, n_images=4, n_points=150)
        m["cameras"][2] = ("PINHOLE", 128, 96, [140.0, 144.0, 64.0, 48.0])  # twice the size of camera 1
        q, t, _, name = m["images"][13]
        m["images"][13] = (q, t, 2, name)
        model = write_colmap_bin(tmp_path / "sparse", m)
        imgs = write_colmap_images(tmp_path / "images", m, rng)
        write_png(imgs / name, random_image(rng, (96, 128)))
        with pytest.raises(ConfigError, match="resize_mismatched=True"):
            import_colmap(model, imgs, tmp_path / "o", progress=False)
        out = import_colmap(model, imgs, tmp_path / "o", resize_mismatched=True, progress=False)
        sc = Scene.load(out)
        names = [ln.split()[1] for ln in (out / "image_names.txt").read_text().splitlines()]
        K = sc.views[names.index(name)].camera.K
        # 128x96 -> 64x48: f halves, and the pixel-centre convention moves c by 0.5 * 0.5 - 0.5
        np.testing.assert_allclose(K, [[70, 0, (64 - 0.5) * 0.5 - 0.25], [0, 72, (48 - 0.5) * 0.5 - 0.25], [0, 0, 1]])
        assert sc.image_size == (48, 64)

    def test_middlebury_mismatch(self, tmp_path, rng):
        d = middlebury_input(tmp_path, rng)
        write_png(d / "img0003.png", random_image(rng, (24, 32)))
        with pytest.raises(ConfigError, match="img0003.png is 32x24"):
            import_middlebury(d / "x_par.txt", tmp_path / "o", progress=False)
        out = import_middlebury(d / "x_par.txt", tmp_path / "o", resize_mismatched=True, progress=False)
        assert Scene.load(out).views[2].camera.K[0, 0] == pytest.approx(1500.0 * 2)
