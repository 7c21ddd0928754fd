"""Reproduce the evaluation table: every method over the synthetic test split and real DTU.

Renders the first --scenes scenes of each test family (objects ring, room, weak texture) into
OUT/cache, runs each method (the network with --checkpoint, and the plane-sweep baseline),
fuses with the same settings, and measures EPE / e1 / e3 (percentile-rule intervals),
abs-rel, delta<1.25, P_numD and AOG/AOS (network), cloud accuracy / completeness; on real DTU
scan 24 (640x512) the object-mask scores. Writes OUT/scoreboard.json and OUT/scoreboard.md.
Rerunning resumes: finished scene x method jobs are skipped.

Examples:
  aramvs scoreboard --out out/table                          # GPU: 10 scenes per family at 640x512
  aramvs scoreboard --out out/small --scenes 2 --size 160x128 --views 8 --dtu none --device cpu
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

from aramvs.cli._common import add_backend


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="output folder (results, cache, scoreboard.json / .md)")
    p.add_argument("--checkpoint", default="bundled", help="network weights (.pt); 'bundled' = the shipped model")
    p.add_argument("--methods", default="network,planesweep", help="comma-separated: network, planesweep")
    p.add_argument("--scenes", type=int, default=10, help="scenes per family (default 10; 0: the DTU rows only)")
    p.add_argument("--families", default="objects,room,weak", help="comma-separated: objects, room, weak")
    p.add_argument("--size", default="640x512", help="synthetic image size WxH (default 640x512)")
    p.add_argument("--views", type=int, default=20, help="views per synthetic scene (default 20)")
    p.add_argument("--num-src", type=int, default=4, help="source views per reference (default 4)")
    p.add_argument("--window", type=int, default=7, help="plane sweep: NCC window (default 7)")
    p.add_argument("--planes", type=int, default=192, help="plane sweep: depth planes (default 192)")
    p.add_argument("--network-planes", default=None, help="network: override hypotheses per stage (4 ints or preset)")
    p.add_argument("--min-views", type=int, default=3,
                   help="fusion: least number of consistent source views (default 3, the DTU setting; every method)")
    p.add_argument("--dtu", default="auto",
                   help="folder holding dtu_scan24_640x512 and dtu_scan24/masks; 'auto': $ARAMVS_SHARED_DATA or "
                        "../shared/data when present; 'none': no DTU rows")
    p.add_argument("--dtu-views", default=None, help="only these DTU reference views, e.g. 0-9 (default: all 49)")
    p.add_argument("--cache", default=None, help="rendered scenes (default OUT/cache)")
    p.add_argument("--synth-device", default="cpu", help="Warp device that renders the scenes (default cpu)")
    p.add_argument("--render-only", action="store_true",
                   help="only render the synthetic scenes into the cache (no method runs; e.g. one process per "
                        "family before several scoreboards share the cache)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_backend(p)


def _size(text: str) -> tuple[int, int]:
    from aramvs.errors import ConfigError

    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--size must be WxH, e.g. 640x512, got {text!r}") from None
    return w, h


def _dtu_folders(arg: str):
    """(scene, masks) folders of DTU scan 24, or (None, None)."""
    from aramvs.errors import ConfigError

    if arg == "none":
        return None, None
    if arg == "auto":
        root = Path(os.environ.get("ARAMVS_SHARED_DATA") or Path("..") / "shared" / "data")
        if not (root / "dtu_scan24_640x512").is_dir() or not (root / "dtu_scan24" / "masks").is_dir():
            return None, None
    else:
        root = Path(arg)
    scene, masks = root / "dtu_scan24_640x512", root / "dtu_scan24" / "masks"
    for d in (scene, masks):
        if not d.is_dir():
            raise ConfigError(f"--dtu {arg}: {d} not found (need dtu_scan24_640x512/ and dtu_scan24/masks/)")
    return str(scene), str(masks)


def run(args) -> int:
    from aramvs.cli.infer import load_model, parse_views, resolve_device
    from aramvs.eval.baselines import PlaneSweepConfig
    from aramvs.ops.fusion import FusionConfig
    from aramvs.pipeline.scoreboard import ScoreboardConfig, render_scenes, run_scoreboard

    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    scene, masks = _dtu_folders(args.dtu)
    cfg = ScoreboardConfig(scenes=args.scenes, size=_size(args.size), num_views=args.views, num_src=args.num_src,
                           families=tuple(f.strip() for f in args.families.split(",") if f.strip()),
                           methods=methods, plane_sweep=PlaneSweepConfig(window=args.window, planes=args.planes),
                           fusion=FusionConfig(min_views=args.min_views),
                           dtu_scene=scene, dtu_masks=masks, dtu_views=parse_views(args.dtu_views))
    if args.render_only:
        cache = Path(args.cache) if args.cache else Path(args.out) / "cache"
        dirs = render_scenes(cfg, cache, synth_device=args.synth_device, progress=not args.no_progress)
        print(f"{len(dirs)} scene(s) rendered or already in {cache}")
        return 0
    info = resolve_device(args.device)
    model = model_id = None
    if "network" in methods:
        model, ckpt = load_model(args.checkpoint, args.backend, args.network_planes)
        model_id = ckpt["_sha256"]
    doc = run_scoreboard(args.out, cfg, model=model, model_id=model_id, device=info.device, backend=args.backend,
                         synth_device=args.synth_device, cache_dir=args.cache, progress=not args.no_progress)
    print((Path(args.out) / "scoreboard.md").read_text(encoding="utf-8"))
    if not doc["dtu"]:
        print("(no DTU rows: pass --dtu DIR with dtu_scan24_640x512 and dtu_scan24/masks)")
    return 0
