"""Train ARAI-MVSNet.

One loop for both kernel backends (--backend warp|torch), on CPU or GPU (bf16 autocast on
GPU), seeded, with gradient clipping, TensorBoard scalars and depth images (OUT/tb),
tqdm progress, atomic checkpoints (OUT/ckpt/last.pt every --ckpt-every steps, at every
epoch end and on Ctrl-C / SIGTERM) and --resume. Defaults are the paper's: RMSprop,
lr 6e-4, weight decay 1e-3, StepLR(2 epochs, 0.9), 16 epochs, 3 views, planes (16,48,16,8).

Multi-GPU: torchrun --nproc_per_node=4 -m aramvs.cli.main train ... (DDP; NCCL on GPUs,
gloo on CPUs; --sync-bn; checkpoints from rank 0; resume works with another world size).

Synthetic data rendered on the fly on the training device (no files): --synth with world
families (objects, room, outdoor, weak), validated every --val-every steps on the
validation split (best weights in OUT/ckpt/best.pt).

Self-supervised (calibrated scenes without depth, e.g. from 'aramvs import colmap'):
--self-supervised trains with a photometric reprojection loss (SSIM + L1 on images and
gradients, per-pixel minimum over the sources, edge-aware smoothness); --synth-ratio R
makes a share R of the steps supervised synthetic batches from the --synth stream.

Examples:
  aramvs train --synth objects,room,outdoor,weak --out runs/w --batch-size 4 --num-src 3 --val-every 250
  aramvs synth --preset dtu_ring --seed 1 --out data/synth1
  aramvs train --data data/synth1 --out runs/a --max-steps 2000
  aramvs train --data dtu:/data/dtu_training --out runs/dtu --curriculum authors
  aramvs train --data my_scene --self-supervised --init bundled --freeze-bn --synth-ratio 0.25 --out runs/s
  aramvs train --out runs/a --resume
"""
from __future__ import annotations

import argparse
import json

from aramvs.cli._common import add_backend, add_model, model_config_from_args


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", action="append", default=[],
                   help="training data (repeatable): DIR or scenes:DIR (scene layout, e.g. from 'aramvs synth'), "
                        "dtu:ROOT (MVSNet DTU training set), blendedmvs:ROOT")
    p.add_argument("--out", required=True, help="run folder (checkpoints, TensorBoard logs, train_log.jsonl)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from ckpt/last.pt with its stored settings; only --epochs, "
                        "--max-steps, --device, --workers, --synth-workers, --backend and --no-progress can change")
    p.add_argument("--init", default=None,
                   help="start from this checkpoint's weights (fine-tuning); 'bundled' = the shipped model")
    add_backend(p)
    g = p.add_argument_group("self-supervised training (scenes without depth)")
    g.add_argument("--self-supervised", action="store_true",
                   help="train the --data scenes with the photometric reprojection loss instead of depth ground truth")
    g.add_argument("--synth-ratio", type=float, default=0.0,
                   help="share of steps, in [0, 1), that take a supervised batch from the --synth stream "
                        "(default families: all four)")
    g.add_argument("--smoothness-weight", type=float, default=1e-3,
                   help="weight of the edge-aware depth smoothness term (default 1e-3)")
    g.add_argument("--freeze-bn", action="store_true",
                   help="keep BatchNorm statistics frozen (eval mode) while training: for small-batch adaptation")
    g = p.add_argument_group("synthetic data rendered on the fly (instead of --data)")
    g.add_argument("--synth", default=None,
                   help="comma-separated world families to stream: objects, room, outdoor, weak (e.g. all four)")
    g.add_argument("--synth-weights", default=None,
                   help="relative frequency of each --synth family in training, comma-separated in the same "
                        "order, e.g. 1,1,1,2 (default: equal; validation takes the families in turn)")
    g.add_argument("--synth-size", default="640x512", help="streamed image size WxH, multiples of 64 (default 640x512)")
    g.add_argument("--synth-half-size", type=float, default=0.0,
                   help="share of training batches seen at half --synth-size (2x2 block means, exact depth "
                        "labels; --synth-size in multiples of 128), e.g. 0.3 (default 0; validation stays full size)")
    g.add_argument("--synth-views", type=int, default=12, help="views rendered per streamed scene (default 12)")
    g.add_argument("--synth-pool", type=int, default=32, help="streamed scenes held at once (default 32)")
    g.add_argument("--synth-uses", type=int, default=24, help="samples drawn per new streamed scene (default 24)")
    g.add_argument("--synth-workers", type=int, default=0,
                   help="processes building streamed scene geometry ahead (default 0: in the training process)")
    g.add_argument("--samples-per-epoch", type=int, default=4000,
                   help="streamed samples per epoch; StepLR counts these epochs (default 4000)")
    g.add_argument("--val-every", type=int, default=0,
                   help="validate on streamed validation-split scenes every N steps (0: never); best -> ckpt/best.pt")
    g.add_argument("--val-scenes", type=int, default=6, help="validation scenes (default 6)")
    g.add_argument("--val-refs", type=int, default=3, help="reference views per validation scene (default 3)")
    g = p.add_argument_group("data")
    g.add_argument("--num-src", type=int, default=2, help="source views per sample (2 = the paper's 3 views)")
    g.add_argument("--src-pool", type=int, default=0,
                   help="draw the sources of each sample from the best N of pair.txt, anew every epoch "
                        "(augmentation; default 0: the best --num-src)")
    g.add_argument("--max-size", type=int, default=None, help="resize images to this longer side (default: native)")
    g.add_argument("--batch-size", type=int, default=1, help="samples per micro-batch and process")
    g.add_argument("--accumulate", type=int, default=1,
                   help="micro-batches per optimizer step (gradient accumulation; effective batch = "
                        "batch-size x accumulate x processes)")
    g.add_argument("--workers", type=int, default=0, help="DataLoader workers")
    g = p.add_argument_group("optimisation (paper defaults)")
    g.add_argument("--epochs", type=int, default=None, help="epochs (default 16); on --resume, raise it to train longer")
    g.add_argument("--max-steps", type=int, default=None, help="stop after this many steps in total")
    g.add_argument("--optimizer", choices=("rmsprop", "adam", "sgd"), default="rmsprop", help="paper: rmsprop")
    g.add_argument("--rmsprop-alpha", type=float, default=0.9,
                   help="RMSprop smoothing constant (default 0.9 as the authors' solver; torch's default is 0.99)")
    g.add_argument("--decay-norm-and-bias", action="store_true",
                   help="also apply weight decay to normalisation weights and biases (default: not, as the authors)")
    g.add_argument("--lr", type=float, default=6e-4, help="learning rate (default 6e-4, the paper's)")
    g.add_argument("--weight-decay", type=float, default=1e-3, help="weight decay (default 1e-3)")
    g.add_argument("--lr-step-epochs", type=int, default=2, help="StepLR period in epochs (default 2)")
    g.add_argument("--lr-gamma", type=float, default=0.9, help="StepLR factor (default 0.9)")
    g.add_argument("--grad-clip", type=float, default=10.0, help="max gradient norm (0 = off)")
    g.add_argument("--amp", choices=("auto", "bf16", "off"), default="auto", help="auto = bf16 on CUDA only")
    g.add_argument("--curriculum", default="none",
                   help="'authors' (stages 1 -> 2 -> 4 over the first epochs), 'none', or stage counts per epoch, e.g. 1,2,4")
    g.add_argument("--sync-bn", action="store_true", help="SyncBatchNorm under torchrun (CUDA only)")
    g = p.add_argument_group("bookkeeping")
    g.add_argument("--seed", type=int, default=0, help="seed of weights, sampling order and augmentation (default 0)")
    g.add_argument("--log-every", type=int, default=10, help="steps between train_log.jsonl / TensorBoard scalars (default 10)")
    g.add_argument("--image-every", type=int, default=200, help="steps between TensorBoard depth images (default 200)")
    g.add_argument("--ckpt-every", type=int, default=500, help="steps between ckpt/last.pt saves (default 500)")
    g.add_argument("--keep-every", type=int, default=0, help="also keep ckpt/step_N.pt every N steps")
    g.add_argument("--no-progress", action="store_true", help="no progress bars (e.g. for log files)")
    add_model(p)


def _curriculum(text: str) -> tuple[int, ...]:
    from aramvs.errors import ConfigError
    from aramvs.train.config import AUTHORS_CURRICULUM

    if text in ("", "none"):
        return ()
    if text == "authors":
        return AUTHORS_CURRICULUM
    try:
        return tuple(int(x) for x in text.split(","))
    except ValueError:
        raise ConfigError(f"--curriculum must be 'authors', 'none' or comma-separated stage counts, got {text!r}") from None


def parse_weights(text: str | None) -> tuple[float, ...] | None:
    """--synth-weights "1,1,1,2" -> (1.0, 1.0, 1.0, 2.0); None stays None."""
    if text is None:
        return None
    from aramvs.errors import ConfigError

    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise ConfigError(f"--synth-weights must be numbers separated by commas, e.g. 1,1,1,2, got {text!r}") from None


def run(args) -> int:
    from pathlib import Path

    from aramvs.checkpoint import load_checkpoint
    from aramvs.train import TrainConfig, train
    from aramvs.train.loop import Interrupted

    if args.resume:
        from dataclasses import fields

        from aramvs.errors import CheckpointError

        path = Path(args.out) / "ckpt" / "last.pt"
        state = load_checkpoint(path)
        stored = state.get("train_config")
        names = {f.name for f in fields(TrainConfig)}
        if not isinstance(stored, dict) or "data" not in stored or "optimizer" not in state:
            raise CheckpointError(f"{path}: not a training checkpoint (no stored training settings or optimizer "
                                  f"state); start a new run, e.g. with --init {path}")
        # runs from before the synthetic stream and the authors' optimizer settings
        stored = {"synth": [], "synth_size": [640, 512], "rmsprop_alpha": 0.99, "decay_norm_and_bias": True, **stored}
        unknown = sorted(set(stored) - names)
        if unknown:
            raise CheckpointError(f"{path}: stored training settings this version does not know: {unknown} "
                                  f"(written by another aramvs version); resuming could change the run, so it "
                                  f"is refused. To keep the weights, start a new run with --init {path}")
        stored = dict(stored, out_dir=args.out, device=args.device, progress=not args.no_progress,
                      num_workers=args.workers, synth_workers=args.synth_workers)
        if args.max_steps is not None:
            stored["max_steps"] = args.max_steps
        if args.epochs is not None:
            stored["epochs"] = args.epochs
        cfg = TrainConfig.from_dict(stored)
        from aramvs.model import ModelConfig

        mcfg = ModelConfig.from_dict(state["model_config"])
    else:
        from aramvs.cli.synth import parse_size

        synth = tuple(f.strip() for f in args.synth.split(",") if f.strip()) if args.synth else ()
        if args.synth_ratio > 0 and not synth:
            from aramvs.synth.config import WORLD_FAMILIES

            synth = tuple(WORLD_FAMILIES)
        cfg = TrainConfig(
            data=tuple(args.data), out_dir=args.out, synth=synth, synth_weights=parse_weights(args.synth_weights),
            synth_size=parse_size(args.synth_size), synth_half_size=args.synth_half_size,
            synth_views=args.synth_views, synth_pool=args.synth_pool, synth_uses=args.synth_uses,
            synth_workers=args.synth_workers, samples_per_epoch=args.samples_per_epoch, val_every=args.val_every,
            val_scenes=args.val_scenes, val_refs=args.val_refs, rmsprop_alpha=args.rmsprop_alpha,
            decay_norm_and_bias=args.decay_norm_and_bias, num_src=args.num_src, src_pool=args.src_pool, max_size=args.max_size,
            batch_size=args.batch_size, accumulate=args.accumulate, num_workers=args.workers,
            epochs=16 if args.epochs is None else args.epochs, max_steps=args.max_steps,
            optimizer=args.optimizer, lr=args.lr, weight_decay=args.weight_decay, lr_step_epochs=args.lr_step_epochs, lr_gamma=args.lr_gamma,
            grad_clip=args.grad_clip, amp=args.amp, curriculum=_curriculum(args.curriculum), seed=args.seed,
            log_every=args.log_every, image_every=args.image_every, ckpt_every=args.ckpt_every,
            keep_every=args.keep_every, sync_bn=args.sync_bn, device=args.device, progress=not args.no_progress,
            self_supervised=args.self_supervised, synth_ratio=args.synth_ratio,
            smoothness_weight=args.smoothness_weight, freeze_bn=args.freeze_bn)
        mcfg = model_config_from_args(args)
    try:
        init = args.init
        if init == "bundled":
            from aramvs.weights import bundled_checkpoint

            init = str(bundled_checkpoint())
        if init is not None and not args.resume:
            mcfg = _init_model_config(init, mcfg, args)
        summary = train(mcfg, cfg, resume=args.resume, init_weights=init, backend=args.backend)
    except Interrupted as e:
        print(f"aramvs train: {e}")
        return 130
    print(json.dumps(summary))
    return 0


def _init_model_config(path: str, mcfg, args):
    """With --init, the model is the checkpoint's (its config), with the model flags given applied."""
    from aramvs.checkpoint import load_checkpoint
    from aramvs.errors import ConfigError
    from aramvs.model import ModelConfig

    try:
        base = ModelConfig.from_dict(dict(load_checkpoint(path)["model_config"]))
    except (ConfigError, TypeError, ValueError):
        return mcfg  # the loop reports a mismatch of the weights, naming the file
    return model_config_from_args(args, base=base)
