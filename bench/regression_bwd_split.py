"""Where the depth regression's backward time goes: the autograd engine, the glue, the kernel.

Issue 12 asks every op's backward to be at least as fast as torch's. At the training cases the
Warp regression's backward took 0.7-0.8 ms on the GPU machines whatever the size, against
0.4 ms for torch's twin (bench/RESULTS.md). This splits it, in one process and one run:

* ``torch``: the twin's backward through autograd (``torch.autograd.grad``);
* ``warp``: the Warp op's backward through autograd (as training runs it);
* ``warp direct``: the same backward function called directly, no autograd engine;
* ``python node``: autograd through an identity ``torch.autograd.Function`` (its backward
  returns the cotangent): the engine's cost for a node written in Python on this device;
* ``c++ node``: autograd through one torch multiplication: the engine's cost for a node of
  torch's own.

Usage: ``python -m bench.regression_bwd_split [--device cuda] [--cases train-stage2,...] [--json F]``.
Prints a table (median ms of ``--reps``) naming the device.
"""
from __future__ import annotations

import argparse
import json

import torch


class _Identity(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x):
        return x.view_as(x)

    @staticmethod
    def backward(ctx, g):
        return g


def split(case_name: str, device: torch.device, reps: int) -> dict:
    """The five timings (ms, median of ``reps``) of one regression case."""
    from aramvs.bench.harness import time_ms
    from aramvs.bench.registry import OPS
    from aramvs.ops import _hypotheses_warp as hw

    spec = OPS["depth_regression"]
    case = spec.cases[case_name]
    row = {"case": case_name, "device": str(device)}
    warm = spec.make_inputs(spec.warm_case, device, torch.float32, 0, True)
    for backend in ("torch", "warp"):
        out = spec.run(warm, backend)
        torch.autograd.grad(out[:2], [warm["prob"], warm["hypotheses"]], [torch.ones_like(o) for o in out[:2]])
    for backend in ("torch", "warp"):
        inputs = spec.make_inputs(case, device, torch.float32, 0, True)
        wrt = [inputs["prob"], inputs["hypotheses"]]
        out = spec.run(inputs, backend)
        outs = list(out[:2])
        gs = [torch.randn_like(o) for o in outs]
        row[backend] = time_ms(lambda: torch.autograd.grad(outs, wrt, gs, retain_graph=True), device, reps=reps,
                               warmup=3)[0]
    prob, hyp = inputs["prob"].detach(), inputs["hypotheses"].detach()
    depth, sigma, conf, aux = hw._regression_forward(prob, hyp, 1.5, True)
    gd, gsig = torch.randn_like(depth), torch.randn_like(depth)
    row["warp direct"] = time_ms(lambda: hw._regression_backward(gd, gsig, prob, hyp, depth, aux, 1.5, True, True),
                                 device, reps=reps, warmup=3)[0]
    x = torch.randn_like(prob).requires_grad_(True)
    y = _Identity.apply(x)
    g = torch.randn_like(y)
    row["python node"] = time_ms(lambda: torch.autograd.grad([y], [x], [g], retain_graph=True), device, reps=reps,
                                 warmup=3)[0]
    z = x * 2.0
    row["c++ node"] = time_ms(lambda: torch.autograd.grad([z], [x], [g], retain_graph=True), device, reps=reps,
                              warmup=3)[0]
    return row


COLUMNS = ("torch", "warp", "warp direct", "python node", "c++ node")


def table(rows: list[dict], device_name: str) -> str:
    lines = [f"depth regression backward, split ({device_name}; median ms)",
             "| case | " + " | ".join(COLUMNS) + " | torch/warp |", "|---|" + "---|" * (len(COLUMNS) + 1)]
    for r in rows:
        lines.append(f"| {r['case']} | " + " | ".join(f"{r[c]:.3f}" for c in COLUMNS)
                     + f" | {r['torch'] / r['warp']:.2f}x |")
    return "\n".join(lines)


def main(argv=None) -> int:
    from aramvs.bench.harness import device_name

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--cases", default="train-stage2,train-stage3,dtu-stage4")
    ap.add_argument("--reps", type=int, default=50)
    ap.add_argument("--json", default=None, help="write the rows here too")
    args = ap.parse_args(argv)
    device = torch.device(args.device)
    from aramvs.bench.registry import OPS

    cases = [c for c in args.cases.split(",") if c]
    known = OPS["depth_regression"].cases
    unknown = [c for c in cases if c not in known]
    if unknown:
        ap.error(f"unknown case(s) {', '.join(unknown)}; choose from {', '.join(known)}")
    rows = [split(c, device, args.reps) for c in cases]
    name = device_name(device)
    print(table(rows, name))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"device": name, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
