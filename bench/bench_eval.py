"""The evaluation table's heavy measures, timed with their peak memory, side by side.

- the visual-hull test of the DTU mask scores (``aramvs.eval.masks.visual_hull_inside``):
  NumPy against float64 torch on a device, the same points (the count of points inside is
  printed for both, and must agree);
- exact nearest-neighbour distances of the cloud metrics' torch path
  (``aramvs.eval._grid.nn_distances``): the look-ups for all queries at once (the code
  before 2026-12-24) against chunks of ``QUERY_CHUNK`` queries.

Needs no Warp. Prints a table naming the device; ``--json`` writes it. Peak memory: the
device allocator's peak above what was allocated before each row (``PeakMemory``; CUDA only).

    python -m bench.bench_eval [--device cuda] [--hull-points 9000000] [--numpy-points 1000000]
        [--nn-points 8000000] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import resource
import sys
import time

import numpy as np
import torch

from aramvs.bench.harness import PeakMemory, device_name, sync


def _ring(n_views: int, h: int, w: int, seed: int = 0):
    """DTU-like cameras on an arc around the origin and disc masks of the object."""
    rng = np.random.default_rng(seed)
    Ks = np.tile(np.array([[600.0, 0, w / 2], [0, 600.0, h / 2], [0, 0, 1]]), (n_views, 1, 1))
    Es = np.tile(np.eye(4), (n_views, 1, 1))
    for k in range(n_views):
        a = -0.8 + 1.6 * k / max(n_views - 1, 1)
        R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        Es[k, :3, :3] = R
        Es[k, :3, 3] = [0, 0, 3.0]
    yy, xx = np.mgrid[0:h, 0:w]
    masks = np.stack([(xx - w / 2 - rng.normal(0, 5)) ** 2 + (yy - h / 2) ** 2 < (0.3 * h) ** 2
                      for _ in range(n_views)])
    return Ks, Es, masks


def _peak(device: torch.device, mem) -> float | None:
    """Device peak (MiB above what was allocated before) on CUDA; None on the CPU, where one
    process's peak RSS never falls and so cannot compare the rows of one run."""
    return mem.mb if device.type == "cuda" else None


def bench_hull(device: torch.device, n_points: int, n_numpy: int) -> list[dict]:
    from aramvs.eval.masks import visual_hull_inside

    Ks, Es, masks = _ring(49, 512, 640)
    rng = np.random.default_rng(1)
    pts = rng.normal(scale=0.5, size=(n_points, 3))
    rows = []
    sub = pts[:n_numpy]
    t = time.perf_counter()
    ins_np, _ = visual_hull_inside(sub, Ks, Es, masks)
    rows.append({"what": f"visual hull, {len(sub):,} points x 49 views 640x512", "path": "numpy",
                 "s": time.perf_counter() - t, "peak_mib": None, "inside": int(ins_np.sum())})
    for n in (n_numpy, n_points):
        with PeakMemory(device) as mem:
            t = time.perf_counter()
            ins, _ = visual_hull_inside(pts[:n], Ks, Es, masks, device=device)
            sync(device)
            s = time.perf_counter() - t
        rows.append({"what": f"visual hull, {n:,} points x 49 views 640x512", "path": f"torch {device}",
                     "s": s, "peak_mib": _peak(device, mem), "inside": int(ins.sum())})
    return rows


def bench_nn(device: torch.device, n: int) -> list[dict]:
    from aramvs.eval import _grid

    g = torch.Generator().manual_seed(0)

    def cloud():
        p = torch.rand(n, 3, generator=g)
        p[:, 2] = 0.1 * torch.sin(6 * p[:, 0])
        return p.to(device)

    q, r = cloud(), cloud()
    rows = []
    for label, chunk in (("all queries at once (before)", 1 << 40), (f"chunks of {_grid.QUERY_CHUNK:,}", _grid.QUERY_CHUNK)):
        with PeakMemory(device) as mem:
            t = time.perf_counter()
            try:
                d = _grid.nn_distances(q, r, bound=0.05, query_chunk=chunk)
                sync(device)
                mean = float(d[torch.isfinite(d)].mean())
                err = None
            except torch.OutOfMemoryError as e:  # the point of the comparison on a small card
                mean, err = None, str(e).split(".")[0]
            s = time.perf_counter() - t
        rows.append({"what": f"nn distances, {n:,} x {n:,} points", "path": label, "s": s,
                     "peak_mib": _peak(device, mem), "mean_distance": mean, "error": err})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--hull-points", type=int, default=9_000_000)
    ap.add_argument("--numpy-points", type=int, default=1_000_000)
    ap.add_argument("--nn-points", type=int, default=8_000_000)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    dev = torch.device(a.device)
    name = device_name(dev)
    rows = bench_hull(dev, a.hull_points, a.numpy_points) + bench_nn(dev, a.nn_points)
    print(f"device: {name} ({dev}); torch {torch.__version__}; "
          f"host max RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")
    print("| what | path | s | peak MiB (device, above the inputs) | check |")
    print("|---|---|---|---|---|")
    for r in rows:
        check = r.get("inside", r.get("mean_distance"))
        if r.get("error"):
            check = r["error"]
        peak = "-" if r["peak_mib"] is None else f"{r['peak_mib']:,.0f}"
        print(f"| {r['what']} | {r['path']} | {r['s']:.2f} | {peak} | {check} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"device": name, "torch": torch.__version__, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
