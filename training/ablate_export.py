"""Export one ablation run's last checkpoint as weights only and print its summary line.

    python training/ablate_export.py RUN_DIR DEST.pt NAME [ORIGIN]

Used by training/gpu_ablate.sh and training/gpu_ablate_files.sh after their trainers stop:
DEST.pt holds the model config, weights, step and training settings (no optimizer state,
~5 MiB); ORIGIN (default "from scratch") goes into its summary. The line printed gives the
step reached, the median loss and seconds a step of the last 20 logged steps, and the last
in-loop validation e1 when the run validated.
"""
from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) not in (3, 4):
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    run, dest, name = args[:3]
    origin = (args[3] if len(args) == 4 else "") or "from scratch"
    sys.path.insert(0, str(ROOT))
    from aramvs.checkpoint import load_checkpoint, save_checkpoint

    ck = load_checkpoint(Path(run) / "ckpt" / "last.pt")
    save_checkpoint(dest, dict(model_config=ck["model_config"], model=ck["model"], step=ck["step"],
                               train_config=ck["train_config"],
                               meta={"tag": "ablation-final", "summary": f"ablation {name}: step {ck['step']}, {origin}"}))
    recs = [json.loads(line) for line in open(Path(run) / "train_log.jsonl", encoding="utf-8")]
    tr = [r for r in recs if "loss" in r][-20:]
    val = [r for r in recs if "val" in r]
    loss = statistics.median(r["loss"] for r in tr) if tr else float("nan")
    sec = statistics.median(r.get("sec", 0.0) for r in tr) if tr else float("nan")
    e1 = f"{100 * val[-1]['val']['all']['e1']:.2f} %" if val else "-"
    print(f"{name}: step {ck['step']}  last-20 loss {loss:.3f}  sec/step {sec:.3f}  last val e1 {e1}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
