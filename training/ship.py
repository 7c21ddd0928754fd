"""Ship a trained checkpoint as the bundled model, and record its regression floor.

    python training/ship.py CHECKPOINT --summary "one line for the demo" [--size 320x256 --views 8]

1. Writes ``aramvs/weights/aramvs_synth.pt``: the checkpoint's weights and model config only
   (no optimizer state), with ``meta.summary`` and ``meta.source`` (the checkpoint's sha256,
   step, and training settings), atomically.
2. Runs the README's main command, ``aramvs demo``, with the regression settings on the
   shipped weights and reads its e1 against the exact ground truth.
3. Writes ``aramvs/weights/regression.json``: the settings, the measured e1, the ceiling
   (measured + 2 points) and a point-count floor, which tests/test_shipped_model.py checks.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", help="a training checkpoint (ckpt/last.pt or best.pt)")
    ap.add_argument("--summary", required=True, help="one line describing the model (printed by the demo)")
    ap.add_argument("--size", default="320x256", help="regression scene size WxH (default 320x256)")
    ap.add_argument("--views", type=int, default=8, help="regression scene views (default 8)")
    ap.add_argument("--seed", type=int, default=1000, help="regression scene seed (test split; default 1000)")
    ap.add_argument("--family", default="objects", help="regression scene family (default objects)")
    ap.add_argument("--num-src", type=int, default=4, help="sources per view (default 4)")
    args = ap.parse_args(argv)

    sys.path.insert(0, str(ROOT))
    from aramvs.checkpoint import load_checkpoint, save_checkpoint
    from aramvs.cli.main import main as cli
    from aramvs.fsutil import write_text_atomic
    from aramvs.weights import BUNDLED_NAME, HERE

    src = Path(args.checkpoint)
    ck = load_checkpoint(src)
    digest = hashlib.sha256(src.read_bytes()).hexdigest()
    meta = {"tag": "bundled", "summary": args.summary,
            "source": {"file": src.name, "sha256": digest, "step": ck.get("step"),
                       "train_config": ck.get("train_config"), "best": ck.get("best")}}
    averaged = (ck.get("meta") or {}).get("averaged_from")
    if averaged:  # a mean of kept checkpoints (training/average.py): name what it is the mean of
        meta["source"]["averaged_from"] = averaged
    save_checkpoint(HERE / BUNDLED_NAME, {"model_config": ck["model_config"], "model": ck["model"], "meta": meta})
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "demo"
        rc = cli(["demo", "--out", str(out), "--size", args.size, "--views", str(args.views), "--seed", str(args.seed),
                  "--family", args.family, "--num-src", str(args.num_src), "--no-progress"])
        if rc != 0:
            print(f"ship: the demo failed (exit {rc})", file=sys.stderr)
            return rc
        summary = json.loads((out / "result" / "summary.json").read_text())
    e1 = float(summary["depth_metrics"]["mean"]["e1"])
    points = int(summary["report_metrics"]["points"])
    spec = {"size": args.size, "views": args.views, "seed": args.seed, "family": args.family,
            "num_src": args.num_src, "e1_measured": e1, "e1_ceiling": e1 + 0.02,
            "points_measured": points, "min_points": int(points * 0.5),
            "metrics": summary["report_metrics"], "checkpoint_sha256": digest}
    write_text_atomic(HERE / "regression.json", json.dumps(spec, indent=1) + "\n")
    print(json.dumps(spec, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
