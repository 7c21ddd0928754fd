"""Tables of one ``bench/gpu_cv_sweep.sh`` call: the planar cost volume per chunk size and
feature type against torch (same call), and the small ops' backward passes.

    python bench/cv_sweep_table.py OUT_DIR

Reads OUT_DIR/cv_<dtype>_torch.json, cv_<dtype>_c<chunk>.json and small_ops.json (the
``aramvs bench --json`` records). Prints markdown tables and a last line
``best chunk: N`` (the chunk size with the least dtu-stage2 forward + backward time summed
over the feature types measured).
"""
from __future__ import annotations

import json
import re
import sys
from pathlib import Path


def _rows(path: Path) -> list[dict]:
    return json.loads(path.read_text())["rows"]


def _index(rows: list[dict]) -> dict:
    return {(r["case"], r["backend"]): r for r in rows}


def cost_volume_tables(out: Path) -> tuple[list[str], int | None]:
    lines: list[str] = []
    totals: dict[int, float] = {}
    for tpath in sorted(out.glob("cv_*_torch.json")):
        dt = tpath.name[len("cv_"):-len("_torch.json")]
        torch_rows = _index(_rows(tpath))
        chunks = sorted(int(m.group(1)) for p in out.glob(f"cv_{dt}_c*.json")
                        if (m := re.fullmatch(rf"cv_{dt}_c(\d+)\.json", p.name)))
        warp = {c: _index(_rows(out / f"cv_{dt}_c{c}.json")) for c in chunks}
        lines += [f"### cost_volume, {dt} features: torch ms, then Warp ms (torch/Warp) per chunk size", "",
                  "| case | pass | torch ms | " + " | ".join(f"chunk {c}" for c in chunks) + " | torch MiB | "
                  + " | ".join(f"MiB c{c}" for c in chunks) + " |",
                  "|" + "---|" * (3 + 2 * len(chunks) + 1)]
        cases = list(dict.fromkeys(case for case, _ in torch_rows))
        for case in cases:
            t = torch_rows[(case, "torch")]
            for p, key, mem in (("fwd", "fwd_ms", "fwd_peak_mb"), ("bwd", "bwd_ms", "train_peak_mb")):
                if key not in t:
                    continue
                cells, mems = [], []
                for c in chunks:
                    w = warp[c].get((case, "warp"))
                    if w is None or key not in w:
                        cells.append("-")
                        mems.append("-")
                        continue
                    cells.append(f"{w[key]:.2f} ({t[key] / w[key]:.2f}x)")
                    mems.append(f"{w.get(mem, float('nan')):.0f}")
                    if case == "dtu-stage2":
                        totals[c] = totals.get(c, 0.0) + w[key]
                lines.append(f"| {case} | {p} | {t[key]:.2f} | " + " | ".join(cells)
                             + f" | {t.get(mem, float('nan')):.0f} | " + " | ".join(mems) + " |")
        lines.append("")
    best = min(totals, key=totals.get) if totals else None
    return lines, best


def small_ops_table(out: Path) -> list[str]:
    path = out / "small_ops.json"
    if not path.exists():
        return []
    rows = _rows(path)
    by = {}
    for r in rows:
        by.setdefault((r["op"], r["case"]), {})[r["backend"]] = r
    lines = ["### ADIA and depth regression: torch ms, Warp ms, torch/Warp", "",
             "| op | case | pass | torch ms | warp ms | torch/warp |", "|---|---|---|---|---|---|"]
    for (op, case), d in by.items():
        t, w = d.get("torch", {}), d.get("warp", {})
        for p, key in (("fwd", "fwd_ms"), ("bwd", "bwd_ms")):
            if key in t and key in w:
                lines.append(f"| {op} | {case} | {p} | {t[key]:.3f} | {w[key]:.3f} | {t[key] / w[key]:.2f}x |")
    return lines + [""]


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    out = Path(argv[0])
    if not out.is_dir():
        print(f"cv_sweep_table: {out} is not a folder", file=sys.stderr)
        return 2
    lines, best = cost_volume_tables(out)
    lines += small_ops_table(out)
    print("\n".join(lines))
    print(f"best chunk: {best}" if best is not None else "best chunk: none measured")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
