"""Kernel microbenchmarks: every op, forward and backward, warp vs torch, in one run.

Prints one table (median ms, torch/warp ratio, peak memory, device name) and writes the
raw numbers as JSON. On the CPU every (op, case, backend) runs in a fresh process so that
peak-RSS numbers are per measurement.

Examples (``aramvs bench ...`` takes the same arguments; from a checkout also
``python -m bench.bench_ops ...``)::

    python -m aramvs.bench.ops --device cpu --cases train-stage2,train-stage3 --threads 1,2
    python -m aramvs.bench.ops --device cuda --cases dtu --json out.json
"""
from __future__ import annotations

import argparse
import json
import sys
from datetime import date

import torch

from aramvs.bench.harness import PeakMemory, copy_bandwidth_gbs, device_name, run_isolated, time_ms
from aramvs.bench.registry import OPS


def measure(op_name: str, case_name: str, backend: str, device: str, dtype: str = "float32",
            reps: int = 10, backward: bool = True, seed: int = 0, channels_last: bool = False) -> dict:
    """Time one (op, case, backend): forward, then forward+backward peak and backward time.

    ``channels_last``: ops that can return channels-last memory (the cost volume) do, and
    their backward gets a cotangent in that layout (what the 3D convolutions give back)."""
    spec = OPS[op_name]
    case = spec.cases[case_name]
    dev = torch.device(device)
    dt = getattr(torch, dtype)
    res = {"op": op_name, "case": case_name, "backend": backend, "device": device, "dtype": dtype}
    make = spec.make_inputs
    if channels_last and spec.channels_last:
        res["channels_last"] = True

        def make(*a, _make=spec.make_inputs):
            return dict(_make(*a), channels_last=True)
    if spec.warm_case is not None:  # load Warp modules / torch kernels outside the measurement
        w = make(spec.warm_case, dev, dt, seed, bool(spec.grad_inputs))
        o = spec.run(w, backend)
        o = [t for t in (o if isinstance(o, tuple) else (o,)) if torch.is_tensor(t) and t.requires_grad]
        if spec.grad_inputs:
            torch.autograd.grad(o, [w[k] for k in spec.grad_inputs], [torch.ones_like(t) for t in o])
        del w, o
    inputs = make(case, dev, dt, seed, False)
    with torch.no_grad():
        with PeakMemory(dev) as pm:
            out = spec.run(inputs, backend)
        res["fwd_peak_mb"] = pm.mb
        del out
        res["fwd_ms"], res["fwd_min_ms"] = time_ms(lambda: spec.run(inputs, backend), dev, reps=reps,
                                                   warmup=2 if dev.type == "cpu" else 5)
    del inputs
    if backward and spec.grad_inputs:
        inputs = make(case, dev, dt, seed, True)
        wrt = [inputs[k] for k in spec.grad_inputs]
        with PeakMemory(dev) as pm:
            out = spec.run(inputs, backend)
            # every differentiable output gets a random cotangent (e.g. depth and sigma)
            outs = [o for o in (out if isinstance(out, tuple) else (out,)) if torch.is_tensor(o) and o.requires_grad]
            gs = [torch.randn_like(o) for o in outs]
            torch.autograd.grad(outs, wrt, gs, retain_graph=True)
        res["train_peak_mb"] = pm.mb
        res["bwd_ms"], res["bwd_min_ms"] = time_ms(lambda: torch.autograd.grad(outs, wrt, gs, retain_graph=True), dev,
                                                   reps=reps, warmup=1 if dev.type == "cpu" else 3)
        del out, outs, gs, wrt, inputs
    if spec.min_bytes is not None:
        res["min_bytes"] = spec.min_bytes(case, dt)
    return res


def _expand_cases(op_name: str, pattern: str) -> list[str]:
    names = list(OPS[op_name].cases)
    if pattern in ("all", ""):
        return names
    out = []
    for p in pattern.split(","):
        out += [n for n in names if n == p or n.startswith(p + "-") or (p in ("dtu", "train") and n.startswith(p))]
    return list(dict.fromkeys(out))


def _fmt(v, spec="{:.2f}"):
    return "-" if v is None or v != v else spec.format(v)


def table(rows: list[dict], header: str, bandwidth: float | None) -> str:
    """One row per (op, case, pass): torch ms, warp ms, ratio, peak MiB of each."""
    by = {}
    for r in rows:
        by.setdefault((r["op"], r["case"], r.get("threads")), {})[r["backend"]] = r
    lines = [header]
    cols = ["op", "case", "thr", "pass", "torch ms", "warp ms", "torch/warp", "torch MiB", "warp MiB"]
    if bandwidth:
        cols += ["floor ms", "warp/floor"]
    lines.append("| " + " | ".join(cols) + " |")
    lines.append("|" + "---|" * len(cols))
    for (op, case, thr), d in by.items():
        t, w = d.get("torch", {}), d.get("warp", {})
        for p, key, mem in (("fwd", "fwd_ms", "fwd_peak_mb"), ("bwd", "bwd_ms", "train_peak_mb")):
            if key not in t and key not in w:
                continue
            tm, wm = t.get(key), w.get(key)
            ratio = tm / wm if tm and wm else None
            row = [op, case, str(thr or "-"), p, _fmt(tm), _fmt(wm), _fmt(ratio, "{:.2f}x"),
                   _fmt(t.get(mem), "{:.0f}"), _fmt(w.get(mem), "{:.0f}")]
            if bandwidth:
                mb = w.get("min_bytes") or t.get("min_bytes")
                floor = mb / (bandwidth * 1e9) * 1e3 if (mb and p == "fwd") else None
                row += [_fmt(floor, "{:.3f}"), _fmt(wm / floor if (floor and wm) else None, "{:.1f}x")]
            lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The benchmark's options (``python -m aramvs.bench.ops`` and ``aramvs bench``)."""
    ap.add_argument("--ops", default="all", help="comma-separated op names or 'all' (%s)" % ", ".join(OPS))
    ap.add_argument("--cases", default="train", help="case names or prefixes: 'dtu', 'train', 'all', or names")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu",
                    help="cpu or cuda (default: cuda when available)")
    ap.add_argument("--backends", default="torch,warp", help="comma-separated backends to time (torch,warp)")
    ap.add_argument("--threads", default="", help="CPU: comma-separated thread counts to compare, e.g. 1,2")
    ap.add_argument("--dtype", default="float32",
                    help="float32 or float64; for cost_volume also bfloat16 or float16 (16-bit features, "
                         "float32 hypotheses)")
    ap.add_argument("--reps", type=int, default=0, help="repetitions (default 5 CPU, 50 GPU)")
    ap.add_argument("--no-backward", action="store_true", help="time the forward pass only")
    ap.add_argument("--channels-last", action="store_true",
                    help="the cost volume in channels_last_3d memory, its cotangent too (as in the model on CUDA)")
    ap.add_argument("--json", default="", help="write the raw rows here")
    ap.add_argument("--one", default="", help=argparse.SUPPRESS)  # op:case:backend, internal


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)
    return run(ap.parse_args(argv))


def run(args) -> int:
    """Run the benchmark with parsed :func:`add_arguments` options; prints the table."""
    reps = args.reps or (5 if args.device == "cpu" else 50)
    if args.one:
        op, case, backend = args.one.split(":")
        r = measure(op, case, backend, args.device, args.dtype, reps, not args.no_backward,
                    channels_last=args.channels_last)
        print("RESULT " + json.dumps(r))
        return 0

    ops = list(OPS) if args.ops == "all" else args.ops.split(",")
    unknown = [op for op in ops if op not in OPS]
    if unknown:
        raise SystemExit(f"--ops: unknown op(s) {', '.join(unknown)} (known: {', '.join(OPS)})")
    if args.ops == "all":
        ops = [op for op in ops if args.dtype in OPS[op].dtypes]
    wrong = [op for op in ops if args.dtype not in OPS[op].dtypes]
    if wrong:
        raise SystemExit(f"--dtype {args.dtype}: not an input type of {', '.join(wrong)} "
                         f"(they take {' or '.join(OPS[wrong[0]].dtypes)})")
    threads = [int(t) for t in args.threads.split(",") if t] or [None]
    rows = []
    for op in ops:
        for case in _expand_cases(op, args.cases):
            for thr in threads:
                for backend in args.backends.split(","):
                    if args.device == "cpu":
                        env = {} if thr is None else {"OMP_NUM_THREADS": str(thr), "ARAMVS_CPU_THREADS": str(thr)}
                        cmd = ["aramvs.bench.ops", "--one", f"{op}:{case}:{backend}", "--device", "cpu",
                               "--dtype", args.dtype, "--reps", str(reps)] + (["--no-backward"] if args.no_backward else []) \
                            + (["--channels-last"] if args.channels_last else [])
                        out = run_isolated(cmd, env)
                        r = json.loads(next(l for l in out.splitlines() if l.startswith("RESULT "))[7:])
                    else:
                        r = measure(op, case, backend, args.device, args.dtype, reps, not args.no_backward,
                                    channels_last=args.channels_last)
                    r["threads"] = thr or torch.get_num_threads()
                    rows.append(r)
                    print(f"  {op} {case} {backend} thr={r['threads']}: fwd {r['fwd_ms']:.2f} ms"
                          + (f", bwd {r['bwd_ms']:.2f} ms" if "bwd_ms" in r else ""), file=sys.stderr, flush=True)
    dev = torch.device(args.device)
    bw = copy_bandwidth_gbs(dev) if dev.type == "cuda" else None
    header = (f"device: {device_name(dev)}; torch {torch.__version__}; dtype {args.dtype}"
              + ("; channels-last" if args.channels_last else "") + f"; date {date.today()}"
              + (f"; measured copy bandwidth {bw:.0f} GB/s" if bw else ""))
    print(table(rows, header, bw))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"header": header, "bandwidth_gbs": bw, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
