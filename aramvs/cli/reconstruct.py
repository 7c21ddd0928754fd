"""infer + fuse (+ eval when ground truth exists) with a one-page PNG report.

Writes OUT/depth (depth and confidence maps), OUT/cloud.ply, OUT/report.png (reference
images, depth, confidence, error maps, point-cloud renders from two viewpoints, metrics)
and OUT/summary.json. Re-running resumes (finished views are skipped).

With --adapt STEPS the model is first adapted to the scene (self-supervised, as
'aramvs adapt', into OUT/adapt/) and the adapted weights infer the depth maps.

From photos alone, --images DIR runs structure from motion first (as 'aramvs sfm'):
the scene goes to OUT/scene, COLMAP's files to OUT/sfm, and the summary gets the SfM
result and the time of every phase.

Examples:
  aramvs reconstruct data/synth3 --out out/synth3
  aramvs reconstruct ../shared/data/dtu_scan24_640x512 --out out/scan24 --num-src 4
  aramvs reconstruct --images my_photos/ --out out/mine --max-size 640
  aramvs reconstruct my_scene --out out/mine_adapted --adapt 100
"""
from __future__ import annotations

import argparse

from aramvs.cli import fuse as fuse_cli
from aramvs.cli._common import add_backend


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", nargs="?", default=None,
                   help="scene folder (images/, cams/, pair.txt; optional depths/, gt/); omit with --images")
    p.add_argument("--images", default=None, help="a folder of photos: structure from motion makes the scene first")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--checkpoint", default="bundled", help="model checkpoint ('bundled' = the shipped model)")
    p.add_argument("--num-src", type=int, default=4, help="source views per reference")
    p.add_argument("--max-size", type=int, default=None, help="resize so the longer side is at most this")
    p.add_argument("--planes", default=None, help="hypotheses per stage override (4 ints or a preset)")
    p.add_argument("--confidence", choices=("final", "stage1"), default="final",
                   help="confidence map used by fusion: final stage (default) or stage 1")
    p.add_argument("--fscore-at", type=float, default=None, help="also precision/recall/F at this distance")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (e.g. for log files)")
    add_backend(p)
    from aramvs.cli.fuse import add_fusion_arguments

    add_fusion_arguments(p.add_argument_group("fusion"))
    from aramvs.cli.sfm import add_sfm_arguments

    from aramvs.cli.adapt import add_adapt_arguments

    g = p.add_argument_group("adaptation to the scene first (with --adapt)")
    g.add_argument("--adapt", type=int, default=None, metavar="STEPS",
                   help="adapt the model (--checkpoint) to the scene for STEPS self-supervised steps into OUT/adapt, "
                        "then reconstruct with the adapted weights")
    add_adapt_arguments(g)
    g = p.add_argument_group("structure from motion (with --images)")
    add_sfm_arguments(g)
    g.add_argument("--redo-sfm", action="store_true", help="redo structure from motion even if OUT/scene is done")


def run(args) -> int:
    from aramvs.cli.infer import load_model, resolve_device
    from aramvs.errors import ConfigError
    from aramvs.pipeline.infer import InferConfig
    from aramvs.pipeline.reconstruct import ReconstructConfig, reconstruct, reconstruct_images

    if (args.scene is None) == (args.images is None):
        raise ConfigError("reconstruct: give a scene folder or --images DIR (one of the two)")
    sfm_cfg = None
    if args.images is not None:
        from aramvs.cli.sfm import sfm_config_from_args

        sfm_cfg = sfm_config_from_args(args)  # checked before the model is loaded
    info = resolve_device(args.device)
    checkpoint, adapted = args.checkpoint, None
    if args.adapt is not None:
        from pathlib import Path

        from aramvs.cli.adapt import run_adapt

        if args.images is not None or info.world_size > 1:
            raise ConfigError("reconstruct --adapt works on a scene folder in one process (for photos, run "
                              "'aramvs sfm' first)")
        adapted = run_adapt(args.scene, str(Path(args.out) / "adapt"), args, args.adapt)
        if adapted is None:
            return 130
        checkpoint = adapted["checkpoint"]
    model, ckpt = load_model(checkpoint, args.backend, args.planes)
    cfg = ReconstructConfig(infer=InferConfig(num_src=args.num_src, max_size=args.max_size, confidence=args.confidence),
                            fusion=fuse_cli.fusion_config_from_args(args), cloud_pr_threshold=args.fscore_at)
    if args.images is not None:
        if info.world_size > 1:
            raise ConfigError("reconstruct --images runs structure from motion on one process: run 'aramvs sfm' "
                              "first, then torchrun ... reconstruct SCENE")
        from aramvs.cli.sfm import note, print_sfm_summary

        summary = reconstruct_images(args.images, model, args.out, cfg, sfm_cfg, device=info.device,
                                     backend=args.backend, progress=not args.no_progress, model_id=ckpt["_sha256"],
                                     notify=note, verbose_sfm=args.colmap_log, overwrite_scene=args.redo_sfm)
        from aramvs.sfm import SfMResult

        print_sfm_summary(SfMResult.from_dict(summary["sfm"]), timings=False)
    else:
        summary = reconstruct(args.scene, model, args.out, cfg, device=info.device, backend=args.backend,
                              progress=not args.no_progress, rank=info.rank, world_size=info.world_size,
                              model_id=ckpt["_sha256"], adapt=adapted)
    if info.is_main:
        print_summary(summary, args.out)
    from aramvs import distributed

    distributed.teardown(info)
    return 0


def print_summary(summary: dict, out: str) -> None:
    from aramvs.pipeline.infer import summary_table

    print(summary_table(summary["records"]))
    print("| metric | value |\n|---|---|")
    for k, v in summary["report_metrics"].items():
        print(f"| {k} | {v:.4f} |" if isinstance(v, float) else f"| {k} | {v} |")
    if "seconds" in summary:
        print("| phase | seconds |\n|---|---|")
        for k, v in summary["seconds"].items():
            print(f"| {k} | {v:.1f} |")
    print(f"point cloud: {out}/cloud.ply   report: {out}/report.png")
