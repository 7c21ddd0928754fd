"""The training chain's progress on one footing: a Markdown table and a PNG curve.

    python training/plot_progress.py docs/tables/validation_progress.json --png docs/images/training_progress.png

The input lists the models of the chain (each ``--init`` from the one before), every one
scored by the same commands on the CPU (the file's "about" says which). The curve puts
the validation and test e1 over the GPU steps that led to each model: whether it still
falls is what decides whether to keep training (issue 10).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("model", "gpu_steps", "val", "test")


def load_progress(path: Path) -> list[dict]:
    """The ``models`` list of a progress file, checked: each has FIELDS, steps never fall."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise SystemExit(f"{path}: cannot read a progress file ({e})")
    models = doc.get("models") if isinstance(doc, dict) else None
    if not isinstance(models, list) or not models:
        raise SystemExit(f"{path}: expected an object with a non-empty 'models' list")
    last = -1
    for k, m in enumerate(models):
        missing = [f for f in FIELDS if f not in m]
        if missing:
            raise SystemExit(f"{path}: models[{k}] lacks {', '.join(missing)}")
        if m["gpu_steps"] < last:
            raise SystemExit(f"{path}: models[{k}] ({m['model']}) has fewer gpu_steps than the model before it")
        last = m["gpu_steps"]
    return models


def _cells(m: dict, prev: dict | None, key: str, digits: int) -> tuple[str, str]:
    """A model's score under ``key`` and its change from the model before ("-" where unknown)."""
    v = m[key]
    value = "-" if v is None else f"{v:.{digits}f}"
    if v is None or prev is None or prev[key] is None:
        return value, "-"
    return value, f"{v - prev[key]:+.{digits}f}"


def progress_table(models: list[dict]) -> str:
    """Markdown: model, GPU steps, validation and test e1, and the change from the model before."""
    lines = ["| model | GPU steps | val e1 % | change | test e1 % | change |", "|---|---|---|---|---|---|"]
    prev = None
    for m in models:
        cells = (*_cells(m, prev, "val", 2), *_cells(m, prev, "test", 1))
        lines.append(f"| {m['model']} | {m['gpu_steps']} | " + " | ".join(cells) + " |")
        prev = m
    return "\n".join(lines) + "\n"


def progress_png(models: list[dict], path: Path) -> Path:
    """The two curves over GPU steps (:func:`aramvs.viz.plot.line_plot`), written as PNG."""
    sys.path.insert(0, str(ROOT))
    from aramvs.viz.colormap import write_png
    from aramvs.viz.plot import line_plot

    nan = float("nan")
    steps = [m["gpu_steps"] for m in models]
    series = {"val e1 % (8 scenes)": (steps, [nan if m["val"] is None else m["val"] for m in models]),
              "test e1 % (9 scenes)": (steps, [nan if m["test"] is None else m["test"] for m in models])}
    img = line_plot(series, size=(360, 720), title="e1 at 640x512 along the training chain", xlabel="GPU steps (batch 4)")
    return write_png(path, img)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("progress", type=Path)
    ap.add_argument("--png", type=Path, default=None)
    a = ap.parse_args(argv)
    models = load_progress(a.progress)
    print(progress_table(models), end="")
    if a.png is not None:
        print(f"wrote {progress_png(models, a.png)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
