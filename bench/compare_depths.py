"""Agreement of two `aramvs infer` outputs of the same scene, view by view.

Issue 12 asks that a fast path (Warp kernels, bf16) keep at least 99 % of pixels within
one depth interval of the float32 torch path. The interval of a view is the evaluation
table's rule (`aramvs.eval.depth.percentile_interval`) applied to the reference output's
depth map: (d_max - d_min) / 128 with d_min, d_max its 1st / 99th percentile widened by
5 %. Pixels count where the reference depth is finite and positive; a pixel the other
output leaves non-finite counts as a disagreement. ``--min-confidence C`` counts only the
pixels whose reference confidence (``confidence/``) is at least C: the pixels a fusion
threshold of C would keep (a comma list gives each threshold's figures in one pass).

  python -m bench.compare_depths REF_DIR OTHER_DIR [--min-confidence 0.1,0.5] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch


def compare(ref_dir: Path, other_dir: Path, min_confidence: float = 0.0) -> dict:
    """Per-view and pooled shares of pixels within 1 and 3 intervals of ``ref_dir``; with
    ``min_confidence`` > 0 only pixels whose reference confidence is at least that count
    (``kept``: their share of the valid pixels)."""
    return compare_thresholds(ref_dir, other_dir, (min_confidence,))[0]


def compare_thresholds(ref_dir: Path, other_dir: Path, thresholds) -> list[dict]:
    """:func:`compare` at each confidence threshold, every map read once."""
    from aramvs.data.pfm import read_pfm
    from aramvs.eval.depth import percentile_interval

    names = sorted(p.name for p in (ref_dir / "depth_est").glob("*.pfm"))
    if not names:
        raise SystemExit(f"{ref_dir / 'depth_est'}: no .pfm depth maps (is it an 'aramvs infer' output?)")
    thresholds = [float(c) for c in thresholds]
    acc = [{"views": [], "n": 0, "in1": 0, "in3": 0, "valid": 0} for _ in thresholds]
    for name in names:
        other = other_dir / "depth_est" / name
        if not other.is_file():
            raise SystemExit(f"{other}: missing (the reference has {name})")
        a = np.asarray(read_pfm(ref_dir / "depth_est" / name), dtype=np.float64).squeeze()
        b = np.asarray(read_pfm(other), dtype=np.float64).squeeze()
        if a.shape != b.shape:
            raise SystemExit(f"{name}: shapes differ, {a.shape} in {ref_dir} and {b.shape} in {other_dir}")
        valid = np.isfinite(a) & (a > 0)
        conf = None
        if any(c > 0 for c in thresholds):
            cpath = ref_dir / "confidence" / name
            if not cpath.is_file():
                raise SystemExit(f"{cpath}: missing (--min-confidence reads the reference's confidence maps)")
            conf = np.asarray(read_pfm(cpath), dtype=np.float64).squeeze()
            if conf.shape != a.shape:
                raise SystemExit(f"{cpath}: shape {conf.shape}, its depth map {a.shape}")
        step = float(percentile_interval(torch.from_numpy(a))[0])
        err = np.abs(np.where(np.isfinite(b), b, np.inf) - a)
        for c, s in zip(thresholds, acc):
            keep = valid & (conf >= c) if c > 0 else valid
            e = err[keep]
            n, in1, in3 = int(keep.sum()), int((e <= step).sum()), int((e <= 3 * step).sum())
            s["views"].append({"view": name[:-4], "pixels": n, "interval": step, "within_1": in1 / max(n, 1),
                               "within_3": in3 / max(n, 1)})
            s["n"], s["in1"], s["in3"], s["valid"] = s["n"] + n, s["in1"] + in1, s["in3"] + in3, s["valid"] + int(valid.sum())
    out = []
    for c, s in zip(thresholds, acc):
        w1 = [v["within_1"] for v in s["views"]]
        out.append({"ref": str(ref_dir), "other": str(other_dir), "views": len(s["views"]), "min_confidence": c,
                    "kept": s["n"] / max(s["valid"], 1),
                    "within_1": s["in1"] / max(s["n"], 1), "within_3": s["in3"] / max(s["n"], 1),
                    "within_1_min_view": min(w1), "within_1_median_view": float(np.median(w1)),
                    "per_view": s["views"]})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("ref", type=Path, help="reference 'aramvs infer' output (e.g. float32, torch backend)")
    ap.add_argument("other", type=Path, help="the output to check against it")
    ap.add_argument("--min-confidence", default="0",
                    help="count only pixels whose reference confidence is at least this (a comma list: each)")
    ap.add_argument("--json", type=Path, default=None,
                    help="write the figures (a list of them where --min-confidence names several)")
    args = ap.parse_args(argv)
    try:
        thresholds = [float(c) for c in args.min_confidence.split(",") if c.strip()]
    except ValueError:
        ap.error(f"--min-confidence: expected numbers separated by commas, got {args.min_confidence!r}")
    if not thresholds or any(not 0 <= c <= 1 for c in thresholds):
        ap.error(f"--min-confidence: expected values in [0, 1], got {args.min_confidence!r}")
    results = compare_thresholds(args.ref, args.other, thresholds)
    for r in results:
        kept = (f", pixels of confidence >= {r['min_confidence']:g} ({100 * r['kept']:.1f} % of them)"
                if r["min_confidence"] > 0 else "")
        print(f"{args.other} vs {args.ref}: {r['views']} views{kept}, within 1 interval {100 * r['within_1']:.2f} % "
              f"(worst view {100 * r['within_1_min_view']:.2f} %, median {100 * r['within_1_median_view']:.2f} %), "
              f"within 3 {100 * r['within_3']:.2f} %")
    if args.json:
        from aramvs.fsutil import write_text_atomic

        write_text_atomic(args.json, json.dumps(results[0] if len(results) == 1 else results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
