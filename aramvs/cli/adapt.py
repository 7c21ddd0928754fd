"""Adapt the model to your own scene: self-supervised training on its images (no depth needed).

A correct depth map makes every source view, warped into the reference, look like the
reference; adaptation trains on that photometric error (SSIM + L1 on images and on their
gradients, the per-pixel minimum over the sources, edge-aware smoothness), starting from
the shipped model (or --checkpoint). Writes OUT/adapted.pt (use it with
'aramvs infer --checkpoint OUT/adapted.pt'), OUT/adapt_loss.png, OUT/adapt_log.jsonl and
OUT/adapt.json. Interrupted (Ctrl-C)? Run the same command again: it continues from
OUT/ckpt/last.pt with the stored settings; a larger --steps trains on.

Examples:
  aramvs adapt ../shared/data/dtu_scan24_640x512 --out out/adapt24 --steps 100
  aramvs adapt my_scene --out out/mine --steps 500 --max-size 640 --synth-ratio 0.25
  aramvs adapt my_scene --out out/mine_pl --steps 100 --pseudo-labels
  aramvs infer my_scene --checkpoint out/mine/adapted.pt --out out/mine_depth
"""
from __future__ import annotations

import argparse
import json

from aramvs.cli._common import add_backend


def add_adapt_arguments(g, *, steps_flag: str = "--steps") -> None:
    """Adaptation settings shared with 'aramvs reconstruct --adapt'."""
    g.add_argument("--adapt-lr", type=float, default=1e-4, help="learning rate (constant, Adam; default 1e-4)")
    g.add_argument("--adapt-num-src", type=int, default=4,
                   help="source views per reference while adapting (default 4, as inference; fewer where the "
                        "scene's pair.txt lists fewer)")
    g.add_argument("--smoothness-weight", type=float, default=1e-3,
                   help="weight of the edge-aware depth smoothness (default 1e-3)")
    g.add_argument("--synth-ratio", type=float, default=0.0,
                   help="share of steps, in [0, 1), taking a supervised synthetic batch (default 0)")
    g.add_argument("--train-bn", action="store_true",
                   help="update BatchNorm statistics too (default: frozen, as batches of one scene are small)")
    g.add_argument("--adapt-ckpt-every", type=int, default=10, help="steps between saved states for resuming (default 10)")
    g.add_argument("--adapt-seed", type=int, default=0, help="seed of the order of the views while adapting (default 0)")
    g.add_argument("--pseudo-labels", action="store_true",
                   help="first label the scene with the starting model's depths that the fusion keeps (consistent "
                        "across views; written to OUT/pseudo) and add a depth loss towards them")
    g.add_argument("--pseudo-weight", type=float, default=0.1,
                   help="weight of that depth loss against the photometric one (default 0.1)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", help="calibrated scene folder (images/, cams/, pair.txt), e.g. from 'aramvs import colmap'")
    p.add_argument("--out", required=True, help="output folder (adapted.pt, adapt_loss.png, adapt_log.jsonl)")
    p.add_argument("--steps", type=int, required=True, help="optimizer steps in total (a rerun with more continues)")
    p.add_argument("--checkpoint", default="bundled", help="model to start from ('bundled' = the shipped model)")
    p.add_argument("--max-size", type=int, default=None, help="resize images so the longer side is at most this")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (e.g. for log files)")
    add_backend(p)
    add_adapt_arguments(p.add_argument_group("adaptation"))


def adapt_config_from_args(args, steps: int):
    from aramvs.pipeline.adapt import AdaptConfig

    return AdaptConfig(steps=steps, lr=args.adapt_lr, num_src=args.adapt_num_src, max_size=args.max_size,
                       freeze_bn=not args.train_bn, smoothness_weight=args.smoothness_weight,
                       synth_ratio=args.synth_ratio, ckpt_every=args.adapt_ckpt_every, seed=args.adapt_seed,
                       pseudo_labels=args.pseudo_labels, pseudo_weight=args.pseudo_weight)


def checkpoint_path(name: str) -> str:
    if name == "bundled":
        from aramvs.weights import bundled_checkpoint

        return str(bundled_checkpoint())
    return name


def run_adapt(scene: str, out: str, args, steps: int) -> dict | None:
    """Adapt (the CLI part shared with reconstruct); None when interrupted."""
    from aramvs.pipeline.adapt import adapt_scene
    from aramvs.train.loop import Interrupted

    cfg = adapt_config_from_args(args, steps)
    try:
        return adapt_scene(scene, out, cfg, init_checkpoint=checkpoint_path(args.checkpoint), device=args.device,
                           backend=args.backend, progress=not args.no_progress)
    except Interrupted as e:
        print(f"aramvs {args.command}: {str(e).split(', run again')[0]}; run the same command again to continue")
        return None


def run(args) -> int:
    summary = run_adapt(args.scene, args.out, args, args.steps)
    if summary is None:
        return 130
    print(json.dumps(summary))
    print(f"adapted model: {summary['checkpoint']}   loss curve: {summary['plot']}")
    return 0
