"""Convert Middlebury or COLMAP data to the MVSNet scene layout (a new folder; inputs untouched).

  aramvs import middlebury path/templeSR_par.txt --out scenes/temple
  aramvs import colmap path/sparse/0 --images path/images --out scenes/mine

COLMAP: PINHOLE / SIMPLE_PINHOLE models (others only with zero distortion; run
'colmap image_undistorter' first). Views are selected as in MVSNet (shared sparse points
and triangulation angle) and the depth range comes from the points.
"""
from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("kind", choices=("middlebury", "colmap"), help="source format: a Middlebury MVS folder or a COLMAP sparse model")
    p.add_argument("source", help="middlebury: the *_par.txt; colmap: the sparse model folder (.bin or .txt)")
    p.add_argument("--images", default=None, help="image folder (colmap: required; middlebury: default beside the par file)")
    p.add_argument("--out", required=True, help="new scene folder")
    p.add_argument("--depth-range", default=None, help="override the depth range: min,max")
    p.add_argument("--overwrite", action="store_true", help="allow a non-empty --out")


def run(args) -> int:
    from aramvs.errors import ConfigError

    dr = None
    if args.depth_range:
        try:
            dr = tuple(float(x) for x in args.depth_range.split(","))
        except ValueError:
            dr = ()
        if len(dr) != 2:
            raise ConfigError(f"--depth-range must be min,max, got {args.depth_range!r}")
    if args.kind == "middlebury":
        from aramvs.data.importers.middlebury import import_middlebury

        out = import_middlebury(args.source, args.out, images_dir=args.images, depth_range=dr,
                                bbox="auto" if dr is None else None, overwrite=args.overwrite)
    else:
        if not args.images:
            raise ConfigError("import colmap: --images is required")
        from aramvs.data.importers.colmap import import_colmap

        out = import_colmap(args.source, args.images, args.out, depth_range=dr, overwrite=args.overwrite)
    print(f"scene written to {out}")
    return 0
