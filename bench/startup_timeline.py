"""Who does what, and when, in `aramvs infer`'s start-up: every thread's steps on one clock.

Before the first view starts, `aramvs infer` runs several things side by side: the priming of
the device's libraries and Warp's import and kernel loading on threads of their own, the
scene's opening and the model's move on the main thread, the first items' reads on the
reading and decoding threads (bench/RESULTS.md, thirty-second to thirty-sixth sessions).
They share the interpreter lock, so whichever one the first view waits for, its own time
says little. This script runs the command in-process with timers around those steps, on
whatever thread they run, all measured from the moment ``infer_scene`` is called, and with
a ticker thread that sleeps 1 ms at a time: how late it wakes says how long other threads
held the lock (a wake-up needs it). Printed, up to the launch of view ``--views-shown``:
every step (start, end, thread), then per 50 ms how late the ticker woke.

  python -m bench.startup_timeline [--views-shown 3] [--json F] -- infer SCENE --out DIR [infer options]
"""
from __future__ import annotations

import argparse
import functools
import json
import sys
import threading
import time
from pathlib import Path

from bench._inprocess import Patches, check_infer, own_and_command

BIN_S = 0.05  # the ticker's table: one row per this many seconds
TICK_S = 0.001

_state: dict = {"t0": None, "launches": 0, "stop_after": 3, "cut": None}
_events: list[tuple[str, str, float, float]] = []  # (thread, step, start, end), perf_counter seconds
_ticks: list[tuple[float, float]] = []  # (when the ticker slept, how late it woke), seconds
_patches = Patches()
_lock = threading.Lock()


def _recording(now: float) -> bool:
    cut = _state["cut"]
    return _state["t0"] is not None and (cut is None or now <= cut)


def _wrap(owner, attr: str, step, *, keep=None, min_ms: float = 0.0, origin: bool = False,
          launch: bool = False) -> None:
    """Replace ``owner.attr`` by a timer that records each call (any thread) as a step named
    ``step`` (or ``step(args, kwargs)``); ``keep(args, kwargs)`` False skips a call, and so
    does one shorter than ``min_ms`` (the lookups once a thing is loaded);
    ``origin``: the first call sets the clock's 0;
    ``launch``: the call is a view's launch (the recording ends with the ``--views-shown``-th)."""

    def make(raw):
        @functools.wraps(raw)
        def timed(*a, **k):
            t0 = time.perf_counter()
            if origin and _state["t0"] is None:
                _state["t0"] = t0
            try:
                return raw(*a, **k)
            finally:
                t1 = time.perf_counter()
                if _recording(t0) and t1 - t0 >= min_ms / 1000 and (keep is None or keep(a, k)):
                    with _lock:
                        name = step(a, k) if callable(step) else step
                        _events.append((threading.current_thread().name, name, t0, t1))
                if launch and _state["t0"] is not None:
                    _state["launches"] += 1
                    if _state["launches"] >= _state["stop_after"] and _state["cut"] is None:
                        _state["cut"] = t1

        return timed

    _patches.replace(owner, attr, make)


def install() -> None:
    """Timers on the start-up's steps (the modules imported here)."""
    import torch

    from aramvs.data import datasets, images
    from aramvs.kernels import _launch
    from aramvs.ops import startup
    from aramvs.pipeline import _infer_graph, _infer_io, _infer_launch, _infer_memory, _infer_read, infer

    _wrap(infer, "infer_scene", "infer_scene", origin=True)
    _wrap(infer, "launch_view", "launch_view (queue a view)", launch=True)
    for attr in ("open_scene", "_prepare_output", "_shard_views", "_feature_pool", "start_reader", "_graphed",
                 "_writer_processes"):
        _wrap(infer, attr, attr)
    _wrap(startup, "prime_libraries", "prime_libraries (the device's libraries)")
    _wrap(startup, "_load", "Warp: import, kernels, modules (the loading thread)")
    _wrap(_launch, "available", "Warp: import and init (_launch.available)", min_ms=0.2)
    _wrap(_launch, "preload", lambda a, k: f"Warp: module {a[0].module.name} loaded (_launch.preload)", min_ms=0.2)
    _wrap(_launch, "declare", lambda a, k: f"Warp: overload of {a[0].key} declared ({a[1].__name__})")
    _wrap(_infer_read, "load_item", "read: an item (load_item)")
    _wrap(_infer_read, "camera_error", "read: camera check")
    _wrap(_infer_read, "reference_image", "read: uint8 reference image")
    _wrap(_infer_read, "pack_inputs", "read: small inputs packed")
    _wrap(images, "read_resized", "decode: one image read and resized")
    _wrap(datasets.SceneDataset, "__getitem__", "read: the item's images stacked (dataset)")
    _wrap(datasets.SceneDataset, "item", "read: the item's images stacked (dataset, only some)")
    _wrap(_infer_io.ImageCache, "start_decoders", "ImageCache.start_decoders")
    _wrap(_infer_io.Prefetcher, "start", "Prefetcher.start")
    _wrap(_infer_io.Writer, "__init__", "Writer.__init__")
    _wrap(_infer_memory.MemoryGuard, "__init__", "MemoryGuard.__init__")
    _wrap(_infer_memory.MemoryGuard, "check", "MemoryGuard.check")
    _wrap(_infer_graph.GraphedNetwork, "__init__", "GraphedNetwork.__init__")
    _wrap(_infer_launch.LaunchedView, "wait", "a view's maps waited for (LaunchedView.wait)")
    _wrap(infer, "move_module", "the model's move (move_module)")
    _wrap(torch, "empty", "torch.empty(pin_memory=True)", keep=lambda a, k: bool(k.get("pin_memory")))
    _wrap(torch.Tensor, "pin_memory", "Tensor.pin_memory")


def uninstall() -> None:
    """Put back what :func:`install` replaced and forget what was recorded."""
    _patches.restore()
    _events.clear()
    _ticks.clear()
    _state.update(t0=None, launches=0, cut=None)


def _ticker(stop: threading.Event) -> None:
    while not stop.is_set():
        t = time.perf_counter()
        time.sleep(TICK_S)
        late = time.perf_counter() - t - TICK_S
        if _state["t0"] is not None:
            _ticks.append((t, max(late, 0.0)))


def report() -> dict:
    """The recorded steps and the ticker's lateness, printed as tables; returned as a dict."""
    t0 = _state["t0"]
    if t0 is None:
        print("\nstart-up timeline: infer_scene was not called")
        return {"steps": [], "ticker": []}
    cut = _state["cut"] if _state["cut"] is not None else max((e[3] for e in _events), default=t0)
    steps = [{"start_ms": round(1000 * (s - t0), 1), "end_ms": round(1000 * (e - t0), 1),
              "ms": round(1000 * (e - s), 2), "thread": th, "step": what}
             for th, what, s, e in sorted(_events, key=lambda ev: ev[2]) if s <= cut]
    print(f"\nstart-up timeline, ms from infer_scene's call, up to the launch of view {_state['stop_after'] - 1} "
          f"({1000 * (cut - t0):.0f} ms)")
    print("| start ms | end ms | ms | thread | step |\n|---|---|---|---|---|")
    for r in steps:
        print(f"| {r['start_ms']:.1f} | {r['end_ms']:.1f} | {r['ms']:.2f} | {r['thread']} | {r['step']} |")
    rows = []
    n_bins = int((cut - t0) / BIN_S) + 1
    for b in range(n_bins):
        lo, hi = t0 + b * BIN_S, t0 + (b + 1) * BIN_S
        late = [x for t, x in _ticks if lo <= t < hi]
        if not late:
            continue
        rows.append({"from_ms": round(1000 * b * BIN_S), "ticks": len(late),
                     "late_mean_ms": round(1000 * sum(late) / len(late), 2), "late_max_ms": round(1000 * max(late), 2),
                     "late_beyond_1ms_ms": round(1000 * sum(max(x - 0.001, 0.0) for x in late), 1)})
    print(f"\nthe ticker (sleeps {1000 * TICK_S:.0f} ms; late = the lock held by others), per {1000 * BIN_S:.0f} ms")
    print("| from ms | wake-ups | late, mean ms | late, max ms | late beyond 1 ms, in all ms |\n|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['from_ms']} | {r['ticks']} | {r['late_mean_ms']:.2f} | {r['late_max_ms']:.2f} | "
              f"{r['late_beyond_1ms_ms']:.1f} |")
    return {"until_ms": round(1000 * (cut - t0), 1), "steps": steps, "ticker": rows}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    split = own_and_command(argv, __doc__)
    if split is None:
        return 2
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--views-shown", type=int, default=3,
                   help="record until this many views have been launched (default 3: the first, the captured "
                        "second and one replay)")
    p.add_argument("--json", default=None, help="also write the tables here")
    args = p.parse_args(split[0])
    command = split[1]
    check_infer(p, command)
    if args.views_shown < 1:
        p.error("--views-shown must be >= 1")
    install()
    _state["stop_after"] = args.views_shown
    stop = threading.Event()
    ticker = threading.Thread(target=_ticker, args=(stop,), name="ticker", daemon=True)
    ticker.start()
    try:
        from aramvs.cli.main import main as cli

        rc = cli(command)
        stop.set()
        ticker.join()
        tables = report()
    finally:
        stop.set()
        uninstall()
    if args.json:
        Path(args.json).write_text(json.dumps({"command": command, "exit": rc, **tables}, indent=1))
    return rc


if __name__ == "__main__":
    sys.exit(main())
