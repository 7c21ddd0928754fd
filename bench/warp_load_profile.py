"""How long Warp's import and initialisation hold the interpreter lock, with and without its
native libraries loaded first through a plain ``dlopen`` (aramvs.kernels._launch._preload_native).

In `aramvs infer` Warp loads on a thread while the main thread opens the scene and the reading
threads start; whatever Warp does holding the lock, they wait for. This script, in a fresh
process, imports torch, starts the CUDA context (on CUDA), then starts a ticker thread that
sleeps 1 ms at a time and records how late it wakes (a wake-up needs the lock), and loads Warp
(``_launch.warp()``) in the main thread, in phases: the native preload (``--preload on``), the
import, the initialisation. Per phase: its wall time, the ticker's longest wait and the time it
waited beyond 5 ms in all (the lock held past Python's switch interval).

  python -m bench.warp_load_profile --preload on|off [--json F]
"""
from __future__ import annotations

import argparse
import json
import sys
import threading
import time


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preload", choices=("on", "off"), default="on")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    import torch

    if torch.cuda.is_available():
        torch.zeros(1, device="cuda")
        torch.cuda.synchronize()
    from aramvs.kernels import _launch

    wakes: list[tuple[float, float]] = []  # (when, how late, s)
    stop = threading.Event()

    def ticker():
        while not stop.is_set():
            t0 = time.perf_counter()
            time.sleep(0.001)
            now = time.perf_counter()
            wakes.append((now, now - t0 - 0.001))

    th = threading.Thread(target=ticker, daemon=True)
    th.start()
    time.sleep(0.05)
    phases: list[tuple[str, float, float]] = []

    def phase(name, fn):
        t0 = time.perf_counter()
        out = fn()
        phases.append((name, t0, time.perf_counter()))
        return out

    if args.preload == "on":
        loaded = phase("native libraries preloaded (dlopen, lock released)", _launch._preload_native)
    else:
        loaded = []
        _launch._preload_native = lambda: []  # Warp's own ctypes.CDLL loads them

    def import_warp():
        import warp  # noqa: F401

    phase("import warp", import_warp)
    phase("initialise (_launch.warp(): config, wp.init)", _launch.warp)
    time.sleep(0.02)
    stop.set()
    th.join()
    rows = []
    print(f"preload {args.preload}; loaded ahead: {loaded}")
    print("| phase | s | ticker's longest wait ms | waited beyond 5 ms in all, ms |\n|---|---|---|---|")
    for name, a, b in phases:
        lates = [late for when, late in wakes if a <= when <= b + 0.005]
        longest = max(lates, default=0.0)
        beyond = sum(max(0.0, late - 0.005) for late in lates)
        rows.append({"phase": name, "s": round(b - a, 4), "longest_wait_ms": round(1000 * longest, 2),
                     "beyond_5ms_ms": round(1000 * beyond, 2)})
        print(f"| {name} | {b - a:.3f} | {1000 * longest:.1f} | {1000 * beyond:.1f} |")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"preload": args.preload, "loaded": loaded, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
