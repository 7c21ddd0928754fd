"""Where a model's depth errors are: e1 split by what a reference pixel offers to match.

Every valid pixel of every reference view is put in a stratum by

- **visibility**: how many of the sources the inference used (pair.txt's first
  ``--num-src``) see the pixel's true surface point: it projects inside the source image,
  in front of the camera and not more than ``--vis-tol`` (relative) behind the source's true
  surface there (:func:`aramvs.synth.views.visible_in`, the synthetic world's own test);
- **texture**: the standard deviation of the grey reference image in a ``--window`` box
  around the pixel (images in [0, 1]);
- **depth edge**: within ``--edge-px`` pixels of a true depth discontinuity (neighbours
  differing by more than ``--edge-rel`` of the depth), where the box's texture is the
  silhouette's contrast and an error of a pixel's width is a wrong surface.

For each stratum the table gives its share of the pixels, its e1 (error above one
interval of the evaluation table's rule, :func:`aramvs.eval.depth.percentile_interval`)
and its share of all e1 errors, per scene family. A model limited by what the data allow
has its errors where no source sees the point or the image has no texture; a model limited
by itself errs on visible, textured pixels too.

    python training/diagnose_errors.py RUNS_DIR [--out table.md] [--json out.json]

RUNS_DIR holds scoreboard job folders (``<family>_s<seed>/depth`` with depth_est/ and
infer_config.json naming the scene) such as ``runs/sb30_X/runs/network``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

VIS_BINS = ("0", "1", "2", "3+")
TEX_EDGES = (0.0, 0.01, 0.03, 0.08, np.inf)
TEX_NAMES = ("<0.01", "0.01-0.03", "0.03-0.08", ">=0.08")


def _box_std(grey: np.ndarray, window: int) -> np.ndarray:
    import cv2

    m = cv2.blur(grey, (window, window), borderType=cv2.BORDER_REFLECT)
    m2 = cv2.blur(grey * grey, (window, window), borderType=cv2.BORDER_REFLECT)
    return np.sqrt(np.maximum(m2 - m * m, 0.0))


def visibility_count(gt_ref: np.ndarray, cam_ref, srcs: list[tuple[np.ndarray, object]], tol: float) -> np.ndarray:
    """[H, W] number of sources that see each reference pixel's true point.

    The point is the pixel's true depth back-projected (:func:`aramvs.geometry.backproject`);
    a source sees it by the synthetic world's own test (:func:`aramvs.synth.views.visible_in`:
    inside the image, in front of the camera, not behind the source's true surface).
    """
    import torch

    from aramvs.geometry import backproject
    from aramvs.synth.views import visible_in

    h, w = gt_ref.shape
    d = np.where(np.isfinite(gt_ref) & (gt_ref > 0), gt_ref, 1.0).astype(np.float64)  # invalid: masked by the caller
    pts = backproject(torch.from_numpy(d), torch.from_numpy(cam_ref.K), torch.from_numpy(cam_ref.E))
    pts = pts.reshape(-1, 3).numpy()
    count = np.zeros(h * w, np.int32)
    for gt_src, cam in srcs:
        count += visible_in(pts, cam.K, cam.E, gt_src, tolerance=tol)
    return count.reshape(h, w)


def depth_edges(gt: np.ndarray, rel: float, radius: int) -> np.ndarray:
    """[H, W] bool: within ``radius`` px of a jump of more than ``rel`` (relative) in ``gt``."""
    import cv2

    d = np.where(np.isfinite(gt) & (gt > 0), gt, 0.0).astype(np.float64)
    jump = np.zeros(d.shape, bool)
    for a, b in ((d[:, 1:], d[:, :-1]), (d[1:, :], d[:-1, :])):
        j = np.abs(a - b) > rel * np.minimum(a, b).clip(min=1e-12)
        j |= (a == 0) != (b == 0)
        if a.shape[1] != d.shape[1]:
            jump[:, 1:] |= j
            jump[:, :-1] |= j
        else:
            jump[1:, :] |= j
            jump[:-1, :] |= j
    if radius <= 0:
        return jump
    k = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    return cv2.dilate(jump.astype(np.uint8), k) > 0


def _view_strata(scene, depths: dict, vid: int, pred: np.ndarray, num_src: int, tol: float, window: int,
                 edge_rel: float, edge_px: int):
    from aramvs.data.images import read_image
    from aramvs.eval.depth import percentile_interval

    v = scene.views[vid]
    gt = depths[vid]
    valid = gt > 0  # read_depth: invalid pixels are 0
    unit = float(percentile_interval(gt, mask=valid)[0])
    if not np.isfinite(unit):
        return None
    srcs = [(depths[s], scene.views[s].camera) for s in scene.sources(vid, num_src, allow_fewer=True)]
    vis = visibility_count(gt, v.camera, srcs, tol)
    img = read_image(v.image).astype(np.float32)
    grey = img.mean(-1) if img.ndim == 3 else img
    tex = _box_std(grey, window)
    err = np.abs(pred.astype(np.float64) - gt) / unit
    bad = ~(np.isfinite(pred) & (pred > 0)) | ~(err <= 1.0)
    vis_bin = np.minimum(vis, 3)
    tex_bin = np.digitize(tex, TEX_EDGES[1:-1])
    return valid, bad, vis_bin, tex_bin, depth_edges(gt, edge_rel, edge_px)


def diagnose(runs_dir: Path, *, num_src: int = 4, tol: float = 0.01, window: int = 7, edge_rel: float = 0.05,
             edge_px: int = 2) -> dict:
    from aramvs.data.images import read_depth
    from aramvs.data.pfm import read_pfm
    from aramvs.data.scene import Scene

    jobs = sorted(p for p in runs_dir.iterdir() if (p / "depth" / "infer_config.json").is_file())
    if not jobs:
        raise SystemExit(f"{runs_dir}: no job folders with depth/infer_config.json")
    # counts[family][edge][vis][tex] = [pixels, bad]
    counts: dict[str, np.ndarray] = {}
    for job in jobs:
        family = job.name.split("_s")[0]
        cfg = json.loads((job / "depth" / "infer_config.json").read_text())
        scene = Scene.load(cfg["scene"])
        # each view's true depth, read once: a view is the reference once and a source of several
        depths = {vid: read_depth(v.depth) for vid, v in scene.views.items() if v.depth is not None}
        c = counts.setdefault(family, np.zeros((2, len(VIS_BINS), len(TEX_NAMES), 2), np.int64))
        for f in sorted((job / "depth" / "depth_est").glob("*.pfm")):
            vid = int(f.stem)
            if scene.views[vid].depth is None:
                continue
            out = _view_strata(scene, depths, vid, read_pfm(f), num_src, tol, window, edge_rel, edge_px)
            if out is None:
                continue
            valid, bad, vis_bin, tex_bin, edge = out
            cell = (edge.astype(np.int64) * len(VIS_BINS) + vis_bin) * len(TEX_NAMES) + tex_bin
            n = c.shape[0] * c.shape[1] * c.shape[2]
            c[..., 0] += np.bincount(cell[valid], minlength=n).reshape(c.shape[:3])
            c[..., 1] += np.bincount(cell[valid & bad], minlength=n).reshape(c.shape[:3])
        print(f"{job.name}: done", file=sys.stderr)
    counts["all"] = sum(counts.values())
    return {"runs_dir": str(runs_dir), "num_src": num_src, "vis_tol": tol, "window": window,
            "edge_rel": edge_rel, "edge_px": edge_px, "count_axes": ["depth_edge", "visibility", "texture", "pixels|e1"],
            "vis_bins": list(VIS_BINS), "tex_bins": list(TEX_NAMES),
            "counts": {k: v.tolist() for k, v in counts.items()}}


def _row(name: str, px: int, bad: int, total_px: int, total_bad: int) -> str:
    share = 100.0 * px / max(total_px, 1)
    e1 = 100.0 * bad / px if px else float("nan")
    of_err = 100.0 * bad / max(total_bad, 1)
    return f"| {name} | {share:.1f} | {e1:.1f} | {of_err:.1f} |"


def to_markdown(res: dict) -> str:
    lines = [f"Error strata of `{res['runs_dir']}` ({res['num_src']} sources, occlusion tolerance "
             f"{res['vis_tol']:.0%} of depth, texture: grey std in a {res['window']}x{res['window']} box, depth "
             f"edges: within {res['edge_px']} px of a jump over {res['edge_rel']:.0%}).", ""]
    for fam, c in res["counts"].items():
        c = np.asarray(c)
        tp, tb = int(c[..., 0].sum()), int(c[..., 1].sum())
        lines += [f"### {fam}: e1 {100.0 * tb / max(tp, 1):.1f} % over {tp:,} pixels", "",
                  "| stratum | % of pixels | e1 % | % of all e1 errors |", "|---|---|---|---|"]
        for vb, name in enumerate(res["vis_bins"]):
            lines.append(_row(f"seen by {name} sources", int(c[:, vb, :, 0].sum()), int(c[:, vb, :, 1].sum()), tp, tb))
        for tb_i, name in enumerate(res["tex_bins"]):
            lines.append(_row(f"texture {name}", int(c[:, :, tb_i, 0].sum()), int(c[:, :, tb_i, 1].sum()), tp, tb))
        lines.append(_row("depth edge", int(c[1, ..., 0].sum()), int(c[1, ..., 1].sum()), tp, tb))
        good = c[0, 2:, 2:]  # not at a depth edge, seen by >= 2 sources, texture >= 0.03
        lines.append(_row("**off edges, seen by >= 2, texture >= 0.03**", int(good[..., 0].sum()),
                          int(good[..., 1].sum()), tp, tb))
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs_dir", type=Path)
    ap.add_argument("--num-src", type=int, default=4)
    ap.add_argument("--vis-tol", type=float, default=0.01)
    ap.add_argument("--window", type=int, default=7)
    ap.add_argument("--edge-rel", type=float, default=0.05)
    ap.add_argument("--edge-px", type=int, default=2)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    if not a.runs_dir.is_dir():
        ap.error(f"runs_dir {a.runs_dir} is not a folder")
    res = diagnose(a.runs_dir, num_src=a.num_src, tol=a.vis_tol, window=a.window, edge_rel=a.edge_rel,
                   edge_px=a.edge_px)
    md = to_markdown(res)
    print(md)
    if a.out:
        a.out.write_text(md + "\n")
    if a.json:
        a.json.write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
