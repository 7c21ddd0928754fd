"""Average the weights of checkpoints of one run (a cheap stand-in for a lower learning rate).

    python training/average.py OUT.pt CKPT CKPT [CKPT ...]

Checkpoints taken along one training trajectory, a few hundred steps apart while the
validation curve is flat, scatter around a minimum by the learning rate's noise; their mean
(as fairseq's checkpoint averaging and stochastic weight averaging do) often scores better
than any of them. Floating-point tensors (weights and batch-norm running statistics) are
averaged in float64 and stored in their own dtype; integer ones (``num_batches_tracked``)
are taken from the last checkpoint. Every checkpoint must have the same model config. The
output has weights and model config only (no optimizer), ``meta.averaged_from`` naming each
input with its step and sha256, and ``step`` of the last input; it is written atomically
and never over an input.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def average_weights(states: list[dict]) -> dict:
    """The mean of model state dicts of identical keys and shapes (see the module docstring)."""
    import torch

    if not states:
        raise ValueError("nothing to average")
    keys = list(states[-1])
    out = {}
    for k in keys:
        ts = [s[k] for s in states]
        if any(t.shape != ts[-1].shape for t in ts):
            raise ValueError(f"{k}: shapes differ {[tuple(t.shape) for t in ts]}")
        if ts[-1].is_floating_point():
            out[k] = (sum(t.double() for t in ts) / len(ts)).to(ts[-1].dtype)
        else:
            out[k] = ts[-1].clone()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("checkpoints", nargs="+")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from aramvs.checkpoint import file_sha256, load_checkpoint, save_checkpoint
    from aramvs.errors import CheckpointError

    if len(args.checkpoints) < 2:
        ap.error("give at least two checkpoints")
    out = Path(args.out)
    if any(out.resolve() == Path(p).resolve() for p in args.checkpoints):
        ap.error(f"{out} is one of the inputs; write the average elsewhere")
    try:
        cks = [load_checkpoint(p) for p in args.checkpoints]
    except CheckpointError as e:
        print(f"average: {e}", file=sys.stderr)
        return 2
    for p, ck in zip(args.checkpoints, cks):
        if ck["model_config"] != cks[0]["model_config"]:
            print(f"average: {p}: its model config differs from {args.checkpoints[0]}'s", file=sys.stderr)
            return 2
        if set(ck["model"]) != set(cks[0]["model"]):
            print(f"average: {p}: its weights have other names than {args.checkpoints[0]}'s", file=sys.stderr)
            return 2
    try:
        weights = average_weights([ck["model"] for ck in cks])
    except ValueError as e:
        print(f"average: {e}", file=sys.stderr)
        return 2
    meta = {"averaged_from": [{"path": str(p), "step": ck.get("step"), "sha256": file_sha256(p)}
                              for p, ck in zip(args.checkpoints, cks)]}
    save_checkpoint(out, {"model_config": cks[-1]["model_config"], "model": weights,
                          "step": cks[-1].get("step"), "meta": meta})
    print(f"wrote {out}: the mean of {len(cks)} checkpoints (steps {[ck.get('step') for ck in cks]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
