"""Render a synthetic scene with exact ground truth, in the MVSNet scene layout.

Deterministic for a seed: images/, cams/, pair.txt, exact depths/*.pfm, masks/, and the GT
surface gt/mesh.ply, gt/points.ply (for point-cloud evaluation) plus gt/scene.json.
Presets: dtu_ring (DTU-like object ring, mm, 640x512), indoor (a room, m), tiny (tests).

Examples:
  aramvs synth --preset dtu_ring --seed 3 --out data/synth3
  aramvs synth --preset dtu_ring --seed 0 --out data/s0 --size 320x256 --views 20
  aramvs synth --preset indoor --device cuda --out data/room
"""
from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    from aramvs.synth import PRESETS

    p.add_argument("--preset", choices=PRESETS, default="dtu_ring",
                   help="scene family: DTU-like object ring (default), indoor room, tiny test scene")
    p.add_argument("--seed", type=int, default=0, help="scene seed: same seed, same scene (default 0)")
    p.add_argument("--out", required=True, help="new scene folder")
    p.add_argument("--size", default=None, help="image size WxH (e.g. 320x256; keeps the field of view)")
    p.add_argument("--views", type=int, default=None, help="number of views")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override any SynthConfig field (a Python literal), e.g. --set num_objects=8 "
                        "--set ring_elevations_deg=[20,40]")
    p.add_argument("--device", default="cpu", help="Warp device for ray casting (cpu, cuda, cuda:N)")
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (e.g. for log files)")


def parse_size(text: str) -> tuple[int, int]:
    from aramvs.errors import ConfigError

    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--size must be WxH, e.g. 320x256, got {text!r}") from None
    return w, h


def parse_override(text: str) -> tuple[str, object]:
    """``field=value`` -> (field, value); the value read as a Python literal (or a bare word)."""
    import ast
    from dataclasses import fields

    from aramvs.errors import ConfigError
    from aramvs.synth import SynthConfig

    if "=" not in text:
        raise ConfigError(f"--set expects FIELD=VALUE, got {text!r}")
    key, raw = (t.strip() for t in text.split("=", 1))
    if key not in {f.name for f in fields(SynthConfig)}:
        raise ConfigError(f"--set: unknown field {key!r}")
    try:
        value = ast.literal_eval(raw)
    except (ValueError, SyntaxError):
        value = raw  # a bare word, e.g. family=indoor
    return key, tuple(value) if isinstance(value, list) else value


def run(args) -> int:
    from aramvs.errors import ConfigError
    from aramvs.synth import generate_scene, preset

    over = dict(parse_override(s) for s in args.set)
    if args.size:
        over["width"], over["height"] = parse_size(args.size)
    if args.views:
        over["num_views"] = args.views
    cfg = preset(args.preset, seed=args.seed, **over)
    try:
        out = generate_scene(cfg, args.out, device=args.device, progress=not args.no_progress, overwrite=args.overwrite)
    except FileExistsError as e:
        raise ConfigError(str(e)) from None
    print(f"synthetic scene ({args.preset}, seed {args.seed}, {cfg.num_views} views {cfg.width}x{cfg.height}) in {out}")
    return 0
