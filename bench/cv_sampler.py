"""The planar cost volume's two forward samplers, exact and texture, in one run (issue 12).

    python -m bench.cv_sampler [--device cuda] [--cases dtu,train] [--dtypes bfloat16,float32]
                               [--reps 30] [--json OUT.json]

For every case and feature type: the forward time of torch, of the exact Warp kernel and of
the texture-sampled one (``aramvs.bench.ops.measure``, the volume channels-last as in the
model; ``ARAMVS_CV_SAMPLER`` switched with ``aramvs.runtime.override``), their peaks (the
texture's cached memory included, ``PeakMemory``), and how far the texture volume is from
the exact one: the relative norm of the difference and its largest entry, next to the
relative norm of what bfloat16 rounding alone does to the exact float32 volume (the scale
that the 8-bit blend weights of the texture units have to be judged against). On the CPU
the texture is sampled in software, exactly, so there the difference is rounding only.
Prints a markdown table with the device; ``--json`` writes the rows.
"""
from __future__ import annotations

import argparse
import json
import sys
from datetime import date

import torch

from aramvs import runtime
from aramvs.bench import cases_cost_volume as cc
from aramvs.bench.harness import device_name
from aramvs.bench.ops import _expand_cases, measure
from aramvs.ops import homography_warp_variance


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    a, b = a.double(), b.double()
    return ((a - b).norm() / b.norm().clamp_min(1e-30)).item()


def accuracy(case_name: str, dtype: torch.dtype, device: str, seed: int = 0) -> dict:
    """Texture against exact volumes of one case, and bf16 rounding's size for scale."""
    case = cc.CASES[case_name]
    vol = {}
    for dt in (dtype, torch.float32):
        inp = cc.make_inputs(case, device=device, dtype=dt, seed=seed)
        for sampler in ("exact", "texture"):
            with runtime.override(cv_layout="planar", cv_sampler=sampler):
                vol[dt, sampler] = homography_warp_variance(**inp, backend="warp", channels_last=True).float()
    tex, exact = vol[dtype, "texture"], vol[dtype, "exact"]
    out = {"tex_vs_exact_rel": _rel(tex, exact), "tex_vs_exact_max": (tex - exact).abs().max().item(),
           "exact_max": exact.abs().max().item(),
           "tex_vs_exact_f32_rel": _rel(vol[torch.float32, "texture"], vol[torch.float32, "exact"])}
    if dtype != torch.float32:
        out["rounding_rel"] = _rel(exact, vol[torch.float32, "exact"])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--cases", default="dtu,train", help="case names or prefixes (aramvs bench's)")
    ap.add_argument("--dtypes", default="bfloat16,float32", help="feature types: bfloat16, float16, float32")
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--json", default="")
    args = ap.parse_args(argv)
    rows = []
    for dt_name in args.dtypes.split(","):
        dtype = getattr(torch, dt_name)
        for case in _expand_cases("cost_volume", args.cases):
            row = {"case": case, "dtype": dt_name}
            for who, backend, sampler in (("torch", "torch", None), ("exact", "warp", "exact"),
                                          ("texture", "warp", "texture")):
                with runtime.override(cv_layout="planar", cv_sampler=sampler):
                    r = measure("cost_volume", case, backend, args.device, dt_name, args.reps, backward=False,
                                channels_last=True)
                row[f"{who}_ms"], row[f"{who}_mib"] = r["fwd_ms"], r["fwd_peak_mb"]
            row.update(accuracy(case, dtype, args.device))
            rows.append(row)
            print(f"  {case} {dt_name}: torch {row['torch_ms']:.2f} exact {row['exact_ms']:.2f} "
                  f"texture {row['texture_ms']:.2f} ms, rel {row['tex_vs_exact_rel']:.1e}", file=sys.stderr, flush=True)
            if args.device == "cuda":
                torch.cuda.empty_cache()
    dev = torch.device(args.device)
    header = f"device: {device_name(dev)}; torch {torch.__version__}; date {date.today()}; volume channels-last"
    print(header)
    cols = ["case", "features", "torch ms", "exact ms", "texture ms", "torch/texture", "exact/texture",
            "exact MiB", "texture MiB", "texture vs exact (rel)", "max |diff| / max", "bf16 rounding (rel)"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print(f"| {r['case']} | {r['dtype']} | {r['torch_ms']:.2f} | {r['exact_ms']:.2f} | {r['texture_ms']:.2f} | "
              f"{r['torch_ms'] / r['texture_ms']:.2f}x | {r['exact_ms'] / r['texture_ms']:.2f}x | "
              f"{r['exact_mib']:.0f} | {r['texture_mib']:.0f} | {r['tex_vs_exact_rel']:.1e} | "
              f"{r['tex_vs_exact_max'] / max(r['exact_max'], 1e-30):.1e} | "
              + (f"{r['rounding_rel']:.1e}" if "rounding_rel" in r else "-") + " |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"header": header, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
