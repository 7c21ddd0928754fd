"""One evaluation table of several scoreboard folders (the bundle, the ablation models, ...).

    python training/merge_tables.py --out table.md [--json table.json] LABEL=DIR [LABEL=DIR ...]

Each DIR holds a ``scoreboard.json`` (``aramvs scoreboard --out DIR``). Synthetic rows are
averaged over the scenes that every row finished, so rows of runs cut short at different
points still compare like with like; DTU rows are given where measured.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from aramvs.pipeline.scoreboard_table import merge_docs, merged_markdown


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("tables", nargs="+", help="LABEL=DIR")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--title", default="Evaluation table, several models")
    a = ap.parse_args(argv)
    labelled = []
    for t in a.tables:
        label, sep, d = t.partition("=")
        path = Path(d) / "scoreboard.json"
        if not sep or not label:
            ap.error(f"{t!r}: expected LABEL=DIR")
        if not path.is_file():
            ap.error(f"{t!r}: {path} not found")
        labelled.append((label, json.loads(path.read_text(encoding="utf-8"))))
    merged = merge_docs(labelled)
    md = merged_markdown(merged, a.title)
    a.out.write_text(md, encoding="utf-8")
    if a.json:
        a.json.write_text(json.dumps(merged, indent=1, default=float) + "\n", encoding="utf-8")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
