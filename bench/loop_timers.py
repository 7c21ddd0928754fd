"""Where `aramvs infer`'s main thread waits, call by call: timers around the calls it makes.

The timing line splits the whole command into setup, reads, network, writes and "copies and
checks", and ``infer_log.jsonl`` has each view's host queueing (``host_seconds``). On the H200
machines a replayed view still took 25-36 ms to queue (bench/RESULTS.md, thirty-second
session), where a graph launch and four copies should take one or two: something in the call
waits. A sampling profiler stops every thread at every sample and changes what it measures;
cProfile in Python 3.12 records every thread. This script instead wraps the calls the main
thread makes in the set-up and around each view (the pipeline's own steps and the torch
calls on the replay path: the copies, events, streams, pinned allocations, the graph's
launch) in timers that count only the main thread, runs the command in-process, and prints,
per phase (the set-up, the first view, the captured second view, the warm views after), each
call's count and time. A wrapped call's time includes waiting for the interpreter lock on its
way back from C. The garbage collector's passes are timed too, whichever thread ran them (a
pass holds the lock: every thread waits).

  python -m bench.loop_timers [--json F] [--switch-interval S] -- infer SCENE --out DIR [infer options]
  python -m bench.loop_timers --which    (the pipeline files this interpreter imports)
"""
from __future__ import annotations

import argparse
import functools
import gc
import json
import statistics
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

from bench._inprocess import Patches, check_infer, own_and_command

MAIN = threading.get_ident()
# phase of the main thread: the launches started so far decide it
_state = {"launches": 0}
_times: dict[tuple[str, str], list[float]] = defaultdict(list)
_patches = Patches()


def _phase() -> str:
    n = _state["launches"]
    return "setup" if n == 0 else "view 0" if n == 1 else "view 1" if n == 2 else "warm"


def _wrap(owner, attr: str, name: str, *, counts_launch: bool = False) -> None:
    """Replace ``owner.attr`` by a timer around it that records calls from the main thread."""

    def make(raw):
        @functools.wraps(raw)
        def timed(*a, **k):
            if threading.get_ident() != MAIN:
                return raw(*a, **k)
            if counts_launch:
                _state["launches"] += 1
            phase = _phase()
            t0 = time.perf_counter()
            try:
                return raw(*a, **k)
            finally:
                _times[(phase, name)].append(time.perf_counter() - t0)

        return timed

    _patches.replace(owner, attr, make)


def install() -> None:
    """Timers on the calls of interest (imported here: torch and the pipeline)."""
    import torch

    from aramvs.pipeline import _infer_graph, _infer_io, _infer_launch, _infer_memory, infer

    _wrap(infer, "launch_view", "launch_view", counts_launch=True)
    for attr in ("load_kernels_async", "open_scene", "_prepare_output", "_shard_views", "start_reader",
                 "_feature_cache", "_graphed", "view_arrays", "view_writes", "_progress_bar", "move_module"):
        if hasattr(infer, attr):
            _wrap(infer, attr, attr)
    _wrap(_infer_io.Prefetcher, "start", "Prefetcher.start")
    _wrap(_infer_io.ImageCache, "start_decoders", "ImageCache.start_decoders")
    _wrap(_infer_io.Writer, "submit", "Writer.submit")
    _wrap(_infer_io.Writer, "__init__", "Writer.__init__")
    _wrap(_infer_io.Writer, "finish", "Writer.finish")
    _wrap(_infer_memory.MemoryGuard, "check", "MemoryGuard.check")
    _wrap(_infer_memory.MemoryGuard, "__init__", "MemoryGuard.__init__")
    _wrap(_infer_launch.LaunchedView, "wait", "LaunchedView.wait")
    _wrap(_infer_launch, "cached_texture_bytes", "cached_texture_bytes")
    _wrap(_infer_graph.GraphedNetwork, "__call__", "GraphedNetwork.__call__")
    _wrap(_infer_graph.GraphedNetwork, "_replay", "GraphedNetwork._replay")
    _wrap(_infer_graph.GraphedNetwork, "__init__", "GraphedNetwork.__init__")
    _wrap(torch.nn.Module, "to", "Module.to")
    _wrap(torch.cuda, "current_device", "torch.cuda.current_device")
    _wrap(torch.cuda.CUDAGraph, "replay", "CUDAGraph.replay")
    _wrap(torch.cuda.Stream, "wait_stream", "Stream.wait_stream")
    _wrap(torch.cuda.Event, "record", "Event.record")
    _wrap(torch.cuda.Event, "__new__", "Event.__new__")
    _wrap(torch.cuda, "stream", "torch.cuda.stream")
    for attr in ("copy_", "float", "unsqueeze", "record_stream", "numpy", "is_pinned"):
        _wrap(torch.Tensor, attr, f"Tensor.{attr}")
    _wrap(torch, "empty", "torch.empty")
    gc.callbacks.append(_on_gc)


_gc_start: dict[int, float] = {}


def _on_gc(what: str, info: dict) -> None:
    """gc.callbacks hook: each collection's time by generation, whatever thread ran it (a
    collection holds the interpreter lock: every thread waits)."""
    if what == "start":
        _gc_start[info["generation"]] = time.perf_counter()
    elif info["generation"] in _gc_start:
        t0 = _gc_start.pop(info["generation"])
        _times[(_phase(), f"gc collection, generation {info['generation']}")].append(time.perf_counter() - t0)


def uninstall() -> None:
    """Put back what :func:`install` replaced (in reverse order) and forget the times."""
    if _on_gc in gc.callbacks:
        gc.callbacks.remove(_on_gc)
    _patches.restore()
    _times.clear()
    _state["launches"] = 0


def report(total_s: float | None) -> list[dict]:
    """The recorded calls per phase, printed as a table; returned as rows."""
    launches = max(_state["launches"] - 2, 0)
    rows = []
    for (phase, name), ts in _times.items():
        warm = phase == "warm" and launches > 0
        rows.append({"phase": phase, "call": name, "calls": len(ts), "total_ms": round(1000 * sum(ts), 3),
                     "median_ms": round(1000 * statistics.median(ts), 4), "max_ms": round(1000 * max(ts), 3),
                     "ms_per_warm_view": round(1000 * sum(ts) / launches, 3) if warm else None})
    order = {"setup": 0, "view 0": 1, "view 1": 2, "warm": 3}
    rows.sort(key=lambda r: (order[r["phase"]], -r["total_ms"]))
    print(f"\nmain thread, wrapped calls ({launches} warm views; whole command {total_s:.2f} s)" if total_s
          else "\nmain thread, wrapped calls")
    print("| phase | call | calls | total ms | median ms | max ms | ms a warm view |\n|---|---|---|---|---|---|---|")
    for r in rows:
        pv = f"{r['ms_per_warm_view']:.3f}" if r["ms_per_warm_view"] is not None else ""
        print(f"| {r['phase']} | {r['call']} | {r['calls']} | {r['total_ms']:.2f} | {r['median_ms']:.3f} | "
              f"{r['max_ms']:.2f} | {pv} |")
    return rows


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv == ["--which"]:  # the files this interpreter imports (an A/B's trees, bench/gpu_round.sh)
        from aramvs.pipeline import _infer_graph, infer

        print(f"imports {infer.__file__} and {_infer_graph.__file__}")
        return 0
    split = own_and_command(argv, __doc__)
    if split is None:
        return 2
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", default=None, help="also write the rows here")
    p.add_argument("--switch-interval", type=float, default=None,
                   help="sys.setswitchinterval for the run (seconds; Python's default 0.005)")
    args = p.parse_args(split[0])
    command = split[1]
    check_infer(p, command)
    if args.switch_interval is not None:
        sys.setswitchinterval(args.switch_interval)
    install()
    try:
        from aramvs.cli.main import main as cli

        t0 = time.perf_counter()
        rc = cli(command)
        total = time.perf_counter() - t0
        rows = report(total)
    finally:
        uninstall()
    if args.json:
        Path(args.json).write_text(json.dumps({"command": command, "exit": rc, "switch_interval": args.switch_interval,
                                               "whole_s": round(total, 3), "rows": rows}, indent=1))
    return rc


if __name__ == "__main__":
    sys.exit(main())
