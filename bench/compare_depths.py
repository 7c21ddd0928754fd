"""Agreement of two `aramvs infer` outputs of the same scene, view by view.

Issue 12 asks that a fast path (Warp kernels, bf16) keep at least 99 % of pixels within
one depth interval of the float32 torch path. The interval of a view is the evaluation
table's rule (`aramvs.eval.depth.percentile_interval`) applied to the reference output's
depth map: (d_max - d_min) / 128 with d_min, d_max its 1st / 99th percentile widened by
5 %. Pixels count where the reference depth is finite and positive; a pixel the other
output leaves non-finite counts as a disagreement.

  python -m bench.compare_depths REF_DIR OTHER_DIR [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch


def compare(ref_dir: Path, other_dir: Path) -> dict:
    """Per-view and pooled shares of pixels within 1 and 3 intervals of ``ref_dir``."""
    from aramvs.data.pfm import read_pfm
    from aramvs.eval.depth import percentile_interval

    names = sorted(p.name for p in (ref_dir / "depth_est").glob("*.pfm"))
    if not names:
        raise SystemExit(f"{ref_dir / 'depth_est'}: no .pfm depth maps (is it an 'aramvs infer' output?)")
    views, n_all, in1_all, in3_all = [], 0, 0, 0
    for name in names:
        other = other_dir / "depth_est" / name
        if not other.is_file():
            raise SystemExit(f"{other}: missing (the reference has {name})")
        a = np.asarray(read_pfm(ref_dir / "depth_est" / name), dtype=np.float64).squeeze()
        b = np.asarray(read_pfm(other), dtype=np.float64).squeeze()
        if a.shape != b.shape:
            raise SystemExit(f"{name}: shapes differ, {a.shape} in {ref_dir} and {b.shape} in {other_dir}")
        valid = np.isfinite(a) & (a > 0)
        step = float(percentile_interval(torch.from_numpy(a))[0])
        err = np.abs(np.where(np.isfinite(b), b, np.inf) - a)[valid]
        n, in1, in3 = int(valid.sum()), int((err <= step).sum()), int((err <= 3 * step).sum())
        views.append({"view": name[:-4], "pixels": n, "interval": step, "within_1": in1 / max(n, 1),
                      "within_3": in3 / max(n, 1)})
        n_all, in1_all, in3_all = n_all + n, in1_all + in1, in3_all + in3
    w1 = [v["within_1"] for v in views]
    return {"ref": str(ref_dir), "other": str(other_dir), "views": len(views),
            "within_1": in1_all / max(n_all, 1), "within_3": in3_all / max(n_all, 1),
            "within_1_min_view": min(w1), "within_1_median_view": float(np.median(w1)), "per_view": views}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("ref", type=Path, help="reference 'aramvs infer' output (e.g. float32, torch backend)")
    ap.add_argument("other", type=Path, help="the output to check against it")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    r = compare(args.ref, args.other)
    print(f"{args.other} vs {args.ref}: {r['views']} views, within 1 interval {100 * r['within_1']:.2f} % "
          f"(worst view {100 * r['within_1_min_view']:.2f} %, median {100 * r['within_1_median_view']:.2f} %), "
          f"within 3 {100 * r['within_3']:.2f} %")
    if args.json:
        args.json.write_text(json.dumps(r, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
