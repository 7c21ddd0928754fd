"""Fuse depth maps into one coloured point cloud (PLY).

Per-view photometric (confidence) and geometric (multi-view reprojection) consistency
filtering on the Warp fusion kernel, then the kept pixels, averaged over their consistent
views, become one coloured cloud. Writes the PLY (binary; open3d and MeshLab read it),
per-view mask PNGs and prints per-view counts.

Examples:
  aramvs fuse data/scan24 --depth out/scan24 --out out/scan24.ply
  aramvs fuse data/tnt/Family --depth out/Family --out Family.ply --mode dynamic --conf 0.3
"""
from __future__ import annotations

import argparse

from aramvs.cli._common import add_backend


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", nargs="?", default=None,
                   help="scene folder (pair.txt, cams/, images/); optional when --depth is an 'aramvs infer' output")
    p.add_argument("--depth", required=True, help="folder with depth_est/ and confidence/ (aramvs infer --out)")
    p.add_argument("--out", required=True, help="point cloud to write (.ply)")
    p.add_argument("--masks", default=None, help="folder for per-view kept-pixel masks (default: <out>_masks/)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out / mask files")
    add_fusion_arguments(p.add_argument_group("consistency thresholds"))
    p.add_argument("--no-progress", action="store_true", help="no progress bars (e.g. for log files)")
    add_backend(p)


def add_fusion_arguments(g) -> None:
    """The fusion thresholds (shared by 'aramvs fuse' and 'aramvs reconstruct')."""
    from aramvs.ops.fusion import FusionConfig

    d = FusionConfig()
    g.add_argument("--mode", choices=("standard", "dynamic"), default=d.mode,
                   help="standard (MVSNet-style fixed thresholds) or dynamic (D2HC-RMVSNet, used for Tanks and Temples)")
    g.add_argument("--conf", type=float, default=d.conf_threshold, help=f"photometric confidence threshold ({d.conf_threshold})")
    g.add_argument("--min-views", type=int, default=d.min_views, help=f"standard: consistent source views needed ({d.min_views})")
    g.add_argument("--reproj", type=float, default=d.reproj_error_px, help=f"standard: max reprojection error, px ({d.reproj_error_px})")
    g.add_argument("--rel-depth", type=float, default=d.rel_depth_error, help=f"standard: max relative depth error ({d.rel_depth_error})")
    g.add_argument("--dyn-levels", default=f"{d.dynamic_levels[0]},{d.dynamic_levels[1]}",
                   help="dynamic: levels lo,hi (level n: n views within n/dist_base px and n/rel_base)")
    g.add_argument("--dist-base", type=float, default=d.dist_base, help=f"dynamic ({d.dist_base})")
    g.add_argument("--rel-base", type=float, default=d.rel_diff_base, help=f"dynamic ({d.rel_diff_base})")
    g.add_argument("--max-sources", type=int, default=d.max_sources, help=f"source views checked per reference ({d.max_sources})")
    g.add_argument("--average", choices=("points", "depth"), default=d.point_average,
                   help="fused point: mean of consistent 3D points, or the reference ray at the mean depth (MVSNet)")


def fusion_config_from_args(args):
    from aramvs.errors import ConfigError
    from aramvs.ops.fusion import FusionConfig

    try:
        lo, hi = (int(x) for x in args.dyn_levels.split(","))
    except ValueError:
        raise ConfigError(f"--dyn-levels must be two integers lo,hi, got {args.dyn_levels!r}") from None
    return FusionConfig(mode=args.mode, conf_threshold=args.conf, min_views=args.min_views,
                        reproj_error_px=args.reproj, rel_depth_error=args.rel_depth, dynamic_levels=(lo, hi),
                        dist_base=args.dist_base, rel_diff_base=args.rel_base, max_sources=args.max_sources,
                        point_average=args.average)


def run(args) -> int:
    from aramvs.pipeline.fuse import counts_table, fuse_folder

    from aramvs.devices import resolve_device

    dev = resolve_device(args.device)
    cloud = fuse_folder(args.depth, args.out, fusion_config_from_args(args), scene_dir=args.scene,
                        mask_dir=args.masks, device=dev, backend=args.backend, progress=not args.no_progress,
                        overwrite=args.overwrite)
    print(counts_table(cloud))
    print(f"wrote {len(cloud.points)} points to {args.out}")
    t = cloud.seconds
    if t:
        print(f"fusion of {len(cloud.view_ids)} views on {dev}: {t['fuse']:.2f} s "
              f"(reading the maps and images {t['read']:.2f} s, writing masks and PLY {t['write']:.2f} s)")
    return 0
