"""One line about an `aramvs infer` run from its infer_log.jsonl: views, size, the first
view's time (start-up: kernel loading, cuDNN autotuning), the median of the others (the
warm network time a view), the peak memory and, where the log has them, the host's time
queueing the first, the second and the median of the other views.

  python -m bench.infer_log_summary OUT/infer_log.jsonl [LABEL]
"""
from __future__ import annotations

import json
import statistics
import sys


def summary(path: str, label: str = "") -> str | None:
    """The line, or None when the log is missing or empty."""
    try:
        with open(path, encoding="utf-8") as f:
            recs = [json.loads(line) for line in f if line.strip()]
    except OSError:
        return None
    recs = [r for r in recs if "seconds" in r]
    if not recs:
        return None
    warm = [r["seconds"] for r in recs[1:]] or [r["seconds"] for r in recs]
    peak = [r["peak_mb"] for r in recs if r.get("peak_mb") is not None]
    head = f"{label}: " if label else ""
    host = [r["host_seconds"] for r in recs if "host_seconds" in r]
    queued = ""
    if len(host) >= 3:
        queued = (f"; host queueing: first {host[0]:.2f} s, second {host[1]:.2f} s, "
                  f"median of the others {1000 * statistics.median(host[2:]):.1f} ms")
    reads = [r["read_wait"] for r in recs if "read_wait" in r]
    if len(reads) >= 2:
        queued += (f"; waiting for reads: the first item {reads[0]:.2f} s, the second {reads[1]:.2f} s, "
                   f"the others {sum(reads[2:]):.2f} s in all")
    idle = [r["idle_before"] for r in recs if "idle_before" in r]
    if len(idle) >= 3:
        queued += (f"; the device idle before the second view {1000 * idle[1]:.0f} ms, before the "
                   f"others {1000 * sum(idle[2:]):.0f} ms in all")
    return (f"  {head}{len(recs)} views, size {recs[0].get('size')}, first view {recs[0]['seconds']:.2f} s, "
            f"network median {1000 * statistics.median(warm):.1f} ms a view (warm), "
            f"peak {max(peak) if peak else float('nan'):.0f} MiB{queued}")


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args:
        print(__doc__, file=sys.stderr)
        return 2
    line = summary(args[0], " ".join(args[1:]))
    if line:
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
