"""How resolvable is one depth interval? Parallax per interval against the error of each method.

    python training/parallax.py OUT/cache OUT/runs [--num-src 4] [--out parallax.json]

The two folders are those of a run of ``aramvs scoreboard --out OUT``: its scene cache
(OUT/cache, or what ``--cache`` named: one GT scene folder per test scene,
``<family>_s<seed>_<W>x<H>_v<views>``) and its method runs
(``OUT/runs/<method>/<family>_s<seed>/depth/depth_est/*.pfm``).

For every valid GT pixel of every reference view, the "parallax per interval" is how far
(in pixels) the pixel's projection into a source view moves when its depth grows by one
evaluation interval ((d_max - d_min) / 128 by the percentile rule of the evaluation
table), taking the largest over the view's first ``--num-src`` sources of pair.txt whose
image the point lands in. A matcher that localises a match to a tenth of a pixel still
cannot place a depth within one interval where this is below about 0.1 px. Pixels are
binned by it; for each bin the table gives the share of pixels and each method's e1 %
(|error| > 1 interval) there, per family: where the errors sit tells whether they come from
geometry (too little parallax for the e1 rule) or from matching.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
BINS = (0.0, 0.1, 0.25, 0.5, 1.0, 2.0, np.inf)


def parallax_per_interval(K_ref, E_ref, depth, unit, sources) -> np.ndarray:
    """[H, W] largest image motion (px) over ``sources`` [(K, E)] of a depth step of ``unit``.

    ``depth`` [H, W] is the reference view's z-depth (K, E: intrinsics, world-to-camera).
    Pixels with no valid depth, or that land in no source image, get 0.
    """
    from aramvs.geometry import backproject, projection_matrix

    f64 = torch.float64
    d = torch.as_tensor(np.asarray(depth), dtype=f64)
    H, W = d.shape
    ok = torch.isfinite(d) & (d > 0)
    d = torch.where(ok, d, torch.ones_like(d))
    K, E = torch.as_tensor(K_ref, dtype=f64), torch.as_tensor(E_ref, dtype=f64)
    X0, X1 = backproject(d, K, E), backproject(d + unit, K, E)  # [H, W, 3] world points
    best = torch.zeros_like(d)
    for Ks, Es in sources:
        P = projection_matrix(torch.as_tensor(Ks, dtype=f64), torch.as_tensor(Es, dtype=f64))
        x0, x1 = X0 @ P[:3, :3].T + P[:3, 3], X1 @ P[:3, :3].T + P[:3, 3]  # [H, W, 3]: u z, v z, z
        z0, z1 = x0[..., 2], x1[..., 2]
        p0, p1 = x0[..., :2] / x0[..., 2:].clamp_min(1e-12), x1[..., :2] / x1[..., 2:].clamp_min(1e-12)
        inside = (z0 > 0) & (z1 > 0) & (p0[..., 0] >= 0) & (p0[..., 0] <= W - 1) & (p0[..., 1] >= 0) & (p0[..., 1] <= H - 1)
        best = torch.maximum(best, torch.where(inside, (p1 - p0).norm(dim=-1), torch.zeros_like(d)))
    return torch.where(ok, best, torch.zeros_like(d)).numpy()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cache", type=Path, help="the scoreboard's scene cache (OUT/cache)")
    ap.add_argument("runs", type=Path, help="the scoreboard's method runs (OUT/runs)")
    ap.add_argument("--num-src", type=int, default=4)
    ap.add_argument("--out", type=Path, default=None, help="write the table as JSON too")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from aramvs.data.images import read_depth, read_mask
    from aramvs.data.pfm import read_pfm
    from aramvs.data.scene import Scene
    from aramvs.eval.depth import DepthMetricsConfig, depth_error_sums, percentile_interval

    metrics = DepthMetricsConfig()
    n_col, e1_col = metrics.sum_names().index("n"), metrics.sum_names().index("gt_1")

    for what, d in (("scene cache", args.cache), ("method runs", args.runs)):
        if not d.is_dir():
            print(f"{what} {d}: not a folder (see --help)", file=sys.stderr)
            return 2
    methods = sorted(p.name for p in args.runs.iterdir() if p.is_dir())
    if not methods:
        print(f"method runs {args.runs}: no method folder (network/, planesweep/ ...)", file=sys.stderr)
        return 2
    nb = len(BINS) - 1
    stats: dict[str, dict] = {}  # family -> {"pixels": [nb], method: [nb] error counts}
    for sd in sorted(p for p in args.cache.iterdir() if (p / "pair.txt").is_file()):
        m = re.match(r"(\w+?)_s(\d+)_", sd.name)
        if not m:
            continue
        family, key = m.group(1), f"{m.group(1)}_s{m.group(2)}"
        preds = {me: args.runs / me / key / "depth" / "depth_est" for me in methods}
        if not all(p.is_dir() for p in preds.values()):
            continue
        scene = Scene.load(sd)
        fam = stats.setdefault(family, {"pixels": np.zeros(nb), **{me: np.zeros(nb) for me in methods}})
        for vid, view in scene.views.items():
            files = {me: p / f"{vid:08d}.pfm" for me, p in preds.items()}
            if view.depth is None or not all(f.is_file() for f in files.values()):
                continue
            gt = read_depth(view.depth)
            mask = read_mask(view.mask) if view.mask is not None else None
            valid = np.isfinite(gt) & (gt > 0) & (mask if mask is not None else True)
            unit = float(percentile_interval(gt, mask=mask)[0])
            if not np.isfinite(unit):
                continue
            srcs = [scene.views[s].camera for s, _ in scene.pairs.get(vid, [])[: args.num_src]]
            par = parallax_per_interval(view.camera.K, view.camera.E, np.where(valid, gt, 0.0), unit,
                                        [(c.K, c.E) for c in srcs])
            b = np.clip(np.digitize(par, BINS) - 1, 0, nb - 1)
            in_bin = torch.from_numpy(valid[None] & (b[None] == np.arange(nb)[:, None, None]))  # [nb, H, W]
            g = torch.from_numpy(gt).expand(nb, *gt.shape)
            for me, f in files.items():  # the evaluation table's e1, one bin a "view"
                sums = depth_error_sums(torch.from_numpy(read_pfm(f)).expand(nb, *gt.shape), g, mask=in_bin,
                                        depth_interval=unit, config=metrics)
                fam[me] += sums[:, e1_col].numpy()
            fam["pixels"] += sums[:, n_col].numpy()
    if not stats:
        print(f"no scene of {args.cache} has predictions of every method under {args.runs}", file=sys.stderr)
        return 2
    names = [f"{BINS[i]:g}-{BINS[i + 1]:g} px" for i in range(nb)]
    table = {}
    tot = {"pixels": np.zeros(nb), **{me: np.zeros(nb) for me in methods}}
    for family in sorted(stats) + ["all"]:
        s = tot if family == "all" else stats[family]
        if family != "all":
            for k in tot:
                tot[k] += s[k]
        px = s["pixels"]
        table[family] = {"pixels": int(px.sum()), "bins": names,
                         "share": (100 * px / max(px.sum(), 1)).round(1).tolist(),
                         **{f"e1_{me}": [round(100 * e / p, 1) if p else None for e, p in zip(s[me], px)] for me in methods},
                         **{f"e1_{me}_all": round(100 * s[me].sum() / max(px.sum(), 1), 1) for me in methods},
                         **{f"e1_{me}_share": [round(100 * e / max(px.sum(), 1), 1) for e in s[me]] for me in methods}}
    print(f"parallax per interval (largest over the first {args.num_src} sources), share of GT pixels and e1 % per bin")
    print("| family | row | " + " | ".join(names) + " | all |")
    print("|---|---|" + "---|" * (nb + 1))
    for family, t in table.items():
        print(f"| {family} | share of pixels % | " + " | ".join(f"{x:.1f}" for x in t["share"]) + " | 100 |")
        for me in methods:
            print(f"| {family} | {me} e1 % in the bin | "
                  + " | ".join("-" if x is None else f"{x:.1f}" for x in t[f"e1_{me}"]) + f" | {t[f'e1_{me}_all']:.1f} |")
            print(f"| {family} | {me} errors, % of all pixels | " + " | ".join(f"{x:.1f}" for x in t[f"e1_{me}_share"])
                  + f" | {t[f'e1_{me}_all']:.1f} |")
    if args.out:
        args.out.write_text(json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
