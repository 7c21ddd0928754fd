"""Issue 12's targets against the files of one measurement (`PART=18 bash bench/gpu_round.sh`).

Reads what the two calls of that round leave in one folder and prints every target: what the
issue requires, what was measured, and whether it is met. A file that is missing leaves its
targets "not measured" (never met). The record (``--json``) has the card, driver, torch and
warp versions, the commit, the rows measured (what / backend / ms / peak_mib) and the verdicts.

  python -m bench.issue_targets OUT_DIR [--cpu-pipeline cpu.json] [--json record.json]

Files read from OUT_DIR (each optional):
  targets_pipeline.json    bench/bench_pipeline.py --amp bf16 --train-batch 4 (both backends)
  targets_tanks.json       bench/bench_pipeline.py at 1920x1024, 1 + 10, planes (16, 128, 32, 16)
  targets_small_ops.json   aramvs.bench.ops, ADIA and depth regression, dtu and train cases
  targets_cv.json          aramvs.bench.ops, the cost volume, bf16 channels-last, dtu and train cases
  targets_e2e.txt          "run NAME: end to end (...): T s, N ms a view", one line a run
  targets_agree_f32.json   bench/compare_depths.py, Warp float32 against torch float32 (TF32 off)
  targets_agree_bf16.json  the same for Warp bf16 (reported, no target)
  targets_fuse.txt         "run K: wrote N points ... fusion of V views on DEV: T s (...)", K = 1, 2, cpu
``--cpu-pipeline``: bench/bench_pipeline.py --device cpu --infer 640x512:3 --infer-planes 16,64,16,8
--train '' (the CPU target).
"""
from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from dataclasses import asdict, dataclass
from pathlib import Path


@dataclass(frozen=True)
class Targets:
    """The issue's numbers."""

    network_ms: float = 50.0
    network_peak_mib: float = 2560.0
    network_vs_torch: float = 2.0
    agreement_within_1: float = 0.99
    e2e_ms_per_view: float = 80.0
    tanks_peak_mib: float = 8192.0
    train_vs_torch: float = 1.3
    cv_stage2_fwd_vs_torch: float = 8.0
    cv_stage2_bwd_vs_torch: float = 3.0
    backward_vs_torch: float = 1.0
    fusion_gpu_s: float = 2.0
    cpu_s_per_view: float = 3.1


@dataclass
class Verdict:
    target: str
    required: str
    measured: str
    met: bool | None  # None: not measured

    def cell(self) -> str:
        if self.required == "-":  # a figure reported beside a target, with none of its own
            return "reported" if self.measured else "not measured"
        return {True: "met", False: "missed", None: "not measured"}[self.met]


def _load(path: Path):
    return json.loads(path.read_text()) if path.is_file() else None


def _pairs(rows: list[dict], key) -> dict:
    """{key(row): {backend: row}} for rows of both backends."""
    out: dict = {}
    for r in rows:
        out.setdefault(key(r), {})[r["backend"]] = r
    return out


def _fastest_pair(pairs: dict) -> dict | None:
    """Of the ``{backend: row}`` groups holding both backends, the one where Warp is fastest."""
    both = [v for v in pairs.values() if "warp" in v and "torch" in v]
    return min(both, key=lambda v: v["warp"]["ms"]) if both else None


def network_verdicts(pipe: dict | None, t: Targets) -> list[Verdict]:
    """The DTU-setting network (warm, synchronised, features included) and the training step."""
    names = ("network at the DTU setting", "network peak memory", "network against torch (same AMP, layout)",
             "training step against torch (bf16, B = 4)")
    reqs = (f"<= {t.network_ms:g} ms", f"<= {t.network_peak_mib:g} MiB", f">= {t.network_vs_torch:g}x",
            f">= {t.train_vs_torch:g}x")
    if pipe is None:
        return [Verdict(n, r, "", None) for n, r in zip(names, reqs)]
    rows = pipe["rows"]
    v = _fastest_pair(_pairs([r for r in rows if r["what"].startswith("infer 1280x960")],
                             lambda r: (r["what"], r["amp"], r["channels_last"])))
    if v is not None:
        w, tr = v["warp"], v["torch"]
        setting = f"{w['amp']}, channels-last {w['channels_last']}"
        out = [Verdict(names[0], reqs[0], f"{w['ms']:.1f} ms ({setting})", w["ms"] <= t.network_ms),
               Verdict(names[1], reqs[1], f"{w['peak_mib']} MiB", w["peak_mib"] <= t.network_peak_mib),
               Verdict(names[2], reqs[2], f"{tr['ms'] / w['ms']:.2f}x ({tr['ms']:.1f} ms torch)",
                       tr["ms"] / w["ms"] >= t.network_vs_torch)]
    else:
        out = [Verdict(n, r, "no inference row of both backends", None) for n, r in zip(names[:3], reqs)]
    v = _fastest_pair(_pairs([r for r in rows if r["what"].startswith("train step") and r["amp"] == "bf16"],
                             lambda r: (r["what"], r["channels_last"])))
    if v is not None:
        ratio = v["torch"]["ms"] / v["warp"]["ms"]
        out.append(Verdict(names[3], reqs[3], f"{ratio:.2f}x ({v['torch']['ms']:.1f} / {v['warp']['ms']:.1f} ms)",
                           ratio >= t.train_vs_torch))
    else:
        out.append(Verdict(names[3], reqs[3], "no bf16 training rows of both backends", None))
    return out


def tanks_verdict(tanks: dict | None, t: Targets) -> Verdict:
    name, req = "Tanks-and-Temples setting peak", f"<= {t.tanks_peak_mib:g} MiB"
    rows = [r for r in (tanks or {}).get("rows", []) if r["what"].startswith("infer 1920x1024") and r["backend"] == "warp"]
    if not rows:
        return Verdict(name, req, "", None)
    r = rows[0]
    return Verdict(name, req, f"{r['peak_mib']} MiB, {r['ms']:.1f} ms", r["peak_mib"] <= t.tanks_peak_mib)


def op_verdicts(small: dict | None, cv: dict | None, t: Targets) -> list[Verdict]:
    """The stage-2 cost volume's forward and backward ratios, and every op's backward against torch."""
    out = []
    cvp = _pairs((cv or {}).get("rows", []), lambda r: r["case"])
    s2 = cvp.get("dtu-stage2", {})
    for what, key, need in (("forward", "fwd_ms", t.cv_stage2_fwd_vs_torch), ("backward", "bwd_ms", t.cv_stage2_bwd_vs_torch)):
        name = f"stage-2 cost volume {what} against torch (bf16, channels-last)"
        if "warp" in s2 and "torch" in s2 and key in s2["warp"]:
            ratio = s2["torch"][key] / s2["warp"][key]
            out.append(Verdict(name, f">= {need:g}x",
                               f"{ratio:.2f}x ({s2['torch'][key]:.2f} / {s2['warp'][key]:.2f} ms)", ratio >= need))
        else:
            out.append(Verdict(name, f">= {need:g}x", "", None))
    pairs = []
    for src in (small, cv):
        for (op, case), v in _pairs((src or {}).get("rows", []), lambda r: (r["op"], r["case"])).items():
            if "warp" in v and "torch" in v and "bwd_ms" in v["warp"]:
                pairs.append((v["torch"]["bwd_ms"] / v["warp"]["bwd_ms"], op, case))
    name = "every op's backward against torch (every DTU and training case)"
    if small is None or cv is None or not pairs:
        out.append(Verdict(name, f">= {t.backward_vs_torch:g}x", "", None))
    else:
        worst = min(pairs)
        below = [f"{op} {case} {r:.2f}x" for r, op, case in sorted(pairs) if r < t.backward_vs_torch]
        measured = f"worst {worst[1]} {worst[2]} {worst[0]:.2f}x over {len(pairs)} cases"
        if below:
            measured += "; below: " + ", ".join(below)
        out.append(Verdict(name, f">= {t.backward_vs_torch:g}x", measured, not below))
    return out


_E2E = re.compile(r"^run (\S+): .*?([0-9.]+) ms a view")
_FUSE = re.compile(r"^run (\S+): (?:backend (\S+), )?.*fusion of (\d+) views on (\S+): ([0-9.]+) s")


def _matches(path: Path, rx: re.Pattern) -> list[re.Match]:
    """The lines of ``path`` that ``rx`` matches (none where the file is missing)."""
    if not path.is_file():
        return []
    return [m for m in map(rx.match, path.read_text().splitlines()) if m]


def e2e_verdict(path: Path, t: Targets) -> tuple[Verdict, list[dict]]:
    name, req = "`aramvs infer` end to end, 49 views of dtu_scan24 at 1280x960", f"<= {t.e2e_ms_per_view:g} ms a view"
    runs = [{"run": m.group(1), "ms_per_view": float(m.group(2))} for m in _matches(path, _E2E)]
    if not runs:
        return Verdict(name, req, "", None), runs
    ms = [r["ms_per_view"] for r in runs]
    med = statistics.median(ms)
    return Verdict(name, req + " (median of the runs)",
                   f"{med:g} ms (runs: {', '.join(f'{x:g}' for x in ms)})", med <= t.e2e_ms_per_view), runs


def fusion_verdict(path: Path, t: Targets) -> tuple[Verdict, list[dict]]:
    name, req = "fusion of the 1600x1216 depth maps on the GPU", f"< {t.fusion_gpu_s:g} s (kernels compiled)"
    runs = [{"run": m.group(1), "backend": m.group(2) or "warp", "views": int(m.group(3)), "device": m.group(4),
             "s": float(m.group(5))} for m in _matches(path, _FUSE)]
    gpu = [r for r in runs if r["device"].startswith("cuda")]
    if not gpu:
        return Verdict(name, req, "", None), runs
    warm = gpu[-1]  # the last GPU run: its kernels were compiled by the first
    parts = [f"{warm['s']:.2f} s ({warm['views']} views)"]
    if len(gpu) > 1:
        parts.append(f"first run {gpu[0]['s']:.2f} s")
    parts += [f"CPU {r['s']:.2f} s (backend {r['backend']})" for r in runs if r["device"] == "cpu"]
    return Verdict(name, req, "; ".join(parts), warm["s"] < t.fusion_gpu_s), runs


def agreement_verdicts(f32: dict | None, bf16: dict | None, t: Targets) -> list[Verdict]:
    out = []
    name = "Warp float32 within one interval of torch float32 (TF32 off)"
    if f32 is None:
        out.append(Verdict(name, f">= {100 * t.agreement_within_1:g} %", "", None))
    else:
        out.append(Verdict(name, f">= {100 * t.agreement_within_1:g} %",
                           f"{100 * f32['within_1']:.2f} % (worst view {100 * f32['within_1_min_view']:.2f} %)",
                           f32["within_1"] >= t.agreement_within_1))
    if bf16 is not None:  # reported beside it: the issue sets no number for bf16
        out.append(Verdict("Warp bf16 within one interval of torch float32 (no target)", "-",
                           f"{100 * bf16['within_1']:.2f} % (worst view {100 * bf16['within_1_min_view']:.2f} %)",
                           None))
    return out


def cpu_verdict(cpu: dict | None, t: Targets) -> Verdict:
    name, req = "CPU inference, 640x512, 1 + 2, planes (16, 64, 16, 8)", f"<= {t.cpu_s_per_view:g} s a view"
    rows = [r for r in (cpu or {}).get("rows", []) if r["what"].startswith("infer 640x512")]
    if not rows:
        return Verdict(name, req, "", None)
    r = min(rows, key=lambda r: r["ms"])
    return Verdict(name, req, f"{r['ms'] / 1000:.2f} s ({r['backend']}, {cpu.get('card', '?')})",
                   r["ms"] / 1000 <= t.cpu_s_per_view)


def collect(out_dir: Path, cpu_pipeline: Path | None = None, t: Targets = Targets()) -> dict:
    """Every verdict and the rows behind them, from the files in ``out_dir``."""
    pipe = _load(out_dir / "targets_pipeline.json")
    tanks = _load(out_dir / "targets_tanks.json")
    small = _load(out_dir / "targets_small_ops.json")
    cv = _load(out_dir / "targets_cv.json")
    e2e, e2e_runs = e2e_verdict(out_dir / "targets_e2e.txt", t)
    fuse, fuse_runs = fusion_verdict(out_dir / "targets_fuse.txt", t)
    cpu = _load(cpu_pipeline) if cpu_pipeline else None
    verdicts = (network_verdicts(pipe, t) + [tanks_verdict(tanks, t)] + op_verdicts(small, cv, t) + [e2e, fuse]
                + agreement_verdicts(_load(out_dir / "targets_agree_f32.json"),
                                     _load(out_dir / "targets_agree_bf16.json"), t))
    if cpu_pipeline is not None:
        verdicts.append(cpu_verdict(cpu, t))
    info = {k: (pipe or {}).get(k) for k in ("date", "card", "driver", "torch", "warp", "commit")}
    rows = [{"what": r["what"] + f" ({r['amp']}, channels-last {r['channels_last']})", "backend": r["backend"],
             "ms": r["ms"], "peak_mib": r["peak_mib"]} for src in (pipe, tanks) for r in (src or {}).get("rows", [])]
    for src in (small, cv):
        for r in (src or {}).get("rows", []):
            for key, peak, what in (("fwd_ms", "fwd_peak_mb", "fwd"), ("bwd_ms", "train_peak_mb", "bwd")):
                if key in r:
                    rows.append({"what": f"{r['op']} {r['case']} {what} ({r['dtype']})", "backend": r["backend"],
                                 "ms": r[key], "peak_mib": r.get(peak)})
    rows += [{"what": f"aramvs infer end to end, run {r['run']}", "backend": "warp", "ms": r["ms_per_view"],
              "peak_mib": None} for r in e2e_runs]
    rows += [{"what": f"fusion, run {r['run']} on {r['device']}", "backend": r["backend"], "ms": 1000 * r["s"],
              "peak_mib": None} for r in fuse_runs]
    return dict(info, targets=[asdict(v) for v in verdicts], thresholds=asdict(t), rows=rows)


def table(record: dict) -> str:
    lines = [f"device: {record.get('card') or '?'}; driver {record.get('driver') or '?'}; torch {record.get('torch') or '?'}; "
             f"warp {record.get('warp') or '?'}; commit {record.get('commit') or '?'}",
             "| target | required | measured | |", "|---|---|---|---|"]
    for v in record["targets"]:
        lines.append(f"| {v['target']} | {v['required']} | {v['measured'] or '-'} | {Verdict(**v).cell()} |")
    n_met = sum(v["met"] is True for v in record["targets"])
    n_set = sum(v["required"] not in ("", "-") for v in record["targets"])
    lines.append(f"{n_met} of {n_set} targets met")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out_dir", type=Path, help="the folder of PART=18's files")
    ap.add_argument("--cpu-pipeline", type=Path, default=None, help="bench_pipeline --device cpu JSON (the CPU target)")
    ap.add_argument("--json", type=Path, default=None, help="write the record here")
    args = ap.parse_args(argv)
    if not args.out_dir.is_dir():
        ap.error(f"{args.out_dir}: not a folder")
    if args.cpu_pipeline is not None and not args.cpu_pipeline.is_file():
        ap.error(f"--cpu-pipeline {args.cpu_pipeline}: no such file")
    record = collect(args.out_dir, args.cpu_pipeline)
    print(table(record))
    if args.json:
        from aramvs.fsutil import write_text_atomic

        write_text_atomic(args.json, json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
