"""Where `aramvs infer`'s main thread spends its time: the whole command under cProfile.

On the GPU machines the loop's own host work between the views ("copies and checks" in the
timing line, 0.9-1.7 s over dtu_scan24's 49 views with the CUDA graph, bench/RESULTS.md) grew
with the number of reading and writing threads. cProfile profiles the thread that enables
it only, so this runs the command in-process with the profiler on the main thread and the
reading and writing threads unprofiled beside it. A torch call that waits for the
interpreter lock on its way back shows up as its own time. The top functions by own time and
by cumulative time are printed after the command's own output.

  python -m bench.profile_loop [--top 30] [--json F] -- infer SCENE --out DIR [infer options]
"""
from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import sys
from pathlib import Path

from bench._inprocess import check_infer, own_and_command


def _rows(stats: pstats.Stats, key: str, top: int) -> list[dict]:
    """The ``top`` functions by ``key`` ("tottime" or "cumulative") as dicts."""
    stats.sort_stats(key)
    out = []
    for func in stats.fcn_list[:top]:
        cc, nc, tt, ct, _ = stats.stats[func]
        out.append({"function": pstats.func_std_string(func), "calls": nc, "own_s": round(tt, 4),
                    "cumulative_s": round(ct, 4)})
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    split = own_and_command(argv, __doc__)
    if split is None:
        return 2
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--top", type=int, default=30, help="functions listed per table")
    p.add_argument("--json", default=None, help="also write both tables here")
    args = p.parse_args(split[0])
    command = split[1]
    check_infer(p, command)
    from aramvs.cli.main import main as cli

    prof = cProfile.Profile()
    prof.enable()
    try:
        rc = cli(command)
    finally:
        prof.disable()
    stats = pstats.Stats(prof, stream=io.StringIO())
    tables = {"own": _rows(stats, "tottime", args.top), "cumulative": _rows(stats, "cumulative", args.top)}
    for name, rows in tables.items():
        print(f"\nmain thread, top {args.top} by {name} time:")
        print("| function | calls | own s | cumulative s |\n|---|---|---|---|")
        for r in rows:
            print(f"| {r['function']} | {r['calls']} | {r['own_s']:.3f} | {r['cumulative_s']:.3f} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"command": command, "exit": rc, **tables}, indent=1))
    return rc


if __name__ == "__main__":
    sys.exit(main())
