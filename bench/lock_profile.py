"""How long `aramvs infer`'s start-up steps hold the interpreter lock: torch's CUDA start
(its initialisation, then the context) and Warp's import and initialisation.

In `aramvs infer` these steps run on threads of their own while the main thread opens the
scene and the reading threads decode the first images; whatever a step does holding the lock,
the others wait for. In a fresh process this script starts a ticker thread that sleeps 1 ms at
a time and records how late it wakes (a wake-up needs the lock), then runs the steps one after
the other in the main thread. Per step: its wall time, the ticker's longest wait and the time
it waited beyond 5 ms (Python's switch interval) in all: the lock held.

  python -m bench.lock_profile [--json F]
"""
from __future__ import annotations

import argparse
import json
import sys
import threading
import time


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    import torch

    from aramvs.kernels import _launch

    wakes: list[tuple[float, float]] = []  # (when, how late) in s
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
    steps: list[tuple[str, float, float]] = []

    def step(name, fn):
        t0 = time.perf_counter()
        out = fn()
        steps.append((name, t0, time.perf_counter()))
        return out

    cuda = torch.cuda.is_available()
    if cuda:
        step("torch.cuda.init()", torch.cuda.init)
        step("first tensor on the device, synchronised", lambda: (torch.zeros(1, device="cuda"),
                                                                 torch.cuda.synchronize()))

    def import_warp():
        import warp  # noqa: F401

    step("import warp", import_warp)
    step("Warp initialised (_launch.warp())", _launch.warp)
    time.sleep(0.02)
    stop.set()
    th.join()
    rows = []
    print(f"CUDA {cuda}; Python writes byte code: {not sys.dont_write_bytecode}")
    print("| step | s | ticker's longest wait ms | waited beyond 5 ms in all, ms |\n|---|---|---|---|")
    for name, a, b in steps:
        lates = [late for when, late in wakes if a <= when <= b + 0.005]
        longest = max(lates, default=0.0)
        beyond = sum(max(0.0, late - 0.005) for late in lates)
        rows.append({"step": name, "s": round(b - a, 4), "longest_wait_ms": round(1000 * longest, 2),
                     "beyond_5ms_ms": round(1000 * beyond, 2)})
        print(f"| {name} | {b - a:.3f} | {1000 * longest:.1f} | {1000 * beyond:.1f} |")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"cuda": cuda, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
