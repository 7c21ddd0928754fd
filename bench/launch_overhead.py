"""Host cost of a Warp launch and of the small ops' calls, at sizes where the work is nil.

    python -m bench.launch_overhead [--device cpu|cuda] [--reps 500]

1. One launch of ``regression_bwd`` (eight arrays, 8 planes x 64 pixels) three ways: the generic kernel
   with ``wp.array`` views (what kernels/_launch.py did before 2026-12-24), the declared
   overload with ``wp.array`` views, and the declared overload with array descriptors
   (``return_ctype=True``, what it does now). Each row includes building the views.
2. Forward and backward of ADIA and depth regression on 8 x 8 pixels, Warp against torch:
   per-call host cost (on CUDA synchronised once per call, so GPU work is included, and it
   is a few microseconds at this size).
Prints a table with the device name.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch

from aramvs.bench.harness import device_name


def _per_call_us(fn, reps: int, device: torch.device) -> float:
    for _ in range(20):
        fn()
    times = []
    for _ in range(5):
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        t0 = time.perf_counter()
        for _ in range(reps // 5):
            fn()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        times.append((time.perf_counter() - t0) / (reps // 5) * 1e6)
    return statistics.median(times)


def launch_rows(device: torch.device, reps: int) -> list[tuple[str, float]]:
    from aramvs.kernels import _launch
    from aramvs.kernels import hypotheses as k

    wp = _launch.warp()
    B, D, n = 1, 8, 64
    f = dict(dtype=torch.float32, device=device)
    prob, hyp = torch.rand(B, D, n, **f), torch.rand(B, D, n, **f)
    dep, gd, gs = torch.rand(B, n, **f), torch.rand(B, n, **f), torch.rand(B, n, **f)
    aux = torch.rand(B, 2, n, **f)
    gp, gh = torch.empty_like(prob), torch.empty_like(hyp)
    dev = _launch.wp_device(prob)
    _launch.preload(k.regression_bwd, dev)
    stream = _launch.stream(prob)
    ovl = _launch.overload(k.regression_bwd, torch.float32)
    scalars = [wp.float32(1.5), wp.float32(1e-8), 0, 1, 1]

    def run(kernel, ctype):
        a = [wp.from_torch(t, requires_grad=False, return_ctype=ctype) for t in (prob, hyp, dep, aux, gd, gs)]
        o = [wp.from_torch(t, requires_grad=False, return_ctype=ctype) for t in (gp, gh)]
        wp.launch(kernel, dim=(B, D, n), inputs=a + scalars, outputs=o, device=dev, stream=stream)

    return [
        ("launch: generic kernel, wp.array views (before)", _per_call_us(lambda: run(k.regression_bwd, False), reps,
                                                                         device)),
        ("launch: declared overload, wp.array views", _per_call_us(lambda: run(ovl, False), reps, device)),
        ("launch: declared overload, descriptors (now)", _per_call_us(lambda: run(ovl, True), reps, device)),
    ]


def op_rows(device: torch.device, reps: int) -> list[tuple[str, float]]:
    from aramvs.bench import cases_hypotheses as hy
    from aramvs.ops import adia_hypotheses, depth_regression

    rows = []
    for op in ("adia", "regression"):
        for backend in ("torch", "warp"):
            inp = hy.make_inputs(op, 1, 8, 8, 8, device=device, dtype=torch.float32, seed=0, requires_grad=True)
            if op == "adia":
                def fwd(inp=inp, backend=backend):
                    return (adia_hypotheses(inp["depth"], inp["sigma"], inp["num_planes"], backend=backend),)
                wrt = [inp["depth"], inp["sigma"]]
            else:
                def fwd(inp=inp, backend=backend):
                    return depth_regression(inp["prob"], inp["hypotheses"], backend=backend)[:2]
                wrt = [inp["prob"], inp["hypotheses"]]
            outs = fwd()
            cot = [torch.randn_like(o) for o in outs]
            rows.append((f"{op} forward, {backend}", _per_call_us(fwd, reps, device)))
            rows.append((f"{op} backward, {backend}",
                         _per_call_us(lambda outs=outs, wrt=wrt, cot=cot: torch.autograd.grad(
                             outs, wrt, cot, retain_graph=True), reps, device)))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--reps", type=int, default=500)
    args = ap.parse_args(argv)
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: no CUDA device here")
    rows = launch_rows(device, args.reps) + op_rows(device, args.reps)
    print(f"device: {device_name(device)}; torch {torch.__version__}")
    print("| what | us a call |\n|---|---|")
    for what, us in rows:
        print(f"| {what} | {us:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
