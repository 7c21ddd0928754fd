"""Structure from motion: a folder of photos to a calibrated scene (pycolmap / COLMAP, CPU).

Features (SIFT), matching (exhaustive for up to --exhaustive-max images, sequential for
more, e.g. video frames), incremental mapping, undistortion, then the MVSNet scene layout
(images/, cams/ in sorted image-name order, image_names.txt, pair.txt, depth ranges from
the sparse points). When fewer than --retry-below of the images register, a second pass
with denser features and looser registration runs, and the pass that registers more is
used. Images that do not register are listed and left out; of several disconnected models
the largest is used. Work files go to --work (default SCENE_sfm).

  aramvs sfm photos/ --out scenes/mine
  aramvs reconstruct scenes/mine --out out/mine     (or: aramvs reconstruct --images photos/ --out out/mine)
"""
from __future__ import annotations

import argparse
import sys


def add_sfm_arguments(g) -> None:
    """The SfM settings (shared with ``aramvs reconstruct --images``)."""
    from aramvs.sfm.config import CAMERA_MODELS, CAMERA_MODES, MATCHERS, SfMConfig

    d = SfMConfig()
    g.add_argument("--matcher", choices=MATCHERS, default=d.matcher,
                   help=f"pairs to match: every pair, or each image with its successors in name order "
                        f"(video); auto = exhaustive up to --exhaustive-max images (default {d.matcher})")
    g.add_argument("--exhaustive-max", type=int, default=d.exhaustive_max,
                   help=f"auto matcher: exhaustive up to this many images (default {d.exhaustive_max})")
    g.add_argument("--overlap", type=int, default=d.sequential_overlap,
                   help=f"sequential matcher: successors matched per image (default {d.sequential_overlap})")
    g.add_argument("--camera-model", choices=CAMERA_MODELS, default=d.camera_model,
                   help=f"camera model of the unknown cameras (default {d.camera_model})")
    g.add_argument("--camera-mode", choices=CAMERA_MODES, default=d.camera_mode,
                   help="intrinsics shared per image size and EXIF focal (auto), by all (single), or none")
    g.add_argument("--focal-factor", type=float, default=d.focal_factor,
                   help=f"focal-length prior for images without EXIF, times the longer side (default {d.focal_factor})")
    g.add_argument("--max-image-size", type=int, default=d.max_image_size,
                   help=f"longer side the photos are downscaled to for feature extraction (default {d.max_image_size})")
    g.add_argument("--max-features", type=int, default=d.max_features,
                   help=f"at most this many SIFT features per image, the largest-scale ones (COLMAP's own limit "
                        f"returns up to ~2.7x as many; they are cut to it) (default {d.max_features})")
    g.add_argument("--guided-max-features", type=int, default=d.guided_max_features,
                   help=f"guided matching (a second matching under the verified epipolar geometry: more matches "
                        f"on wide baselines, ~5x the time of a pair) only for pairs whose images both have at most "
                        f"this many features; -1: every pair (default {d.guided_max_features})")
    g.add_argument("--no-guided-matching", action="store_true", help="no guided matching for any pair")
    g.add_argument("--peak-threshold", type=float, default=d.peak_threshold,
                   help=f"SIFT peak threshold; lower finds more features on weak texture (default {d.peak_threshold:.4g})")
    g.add_argument("--min-inliers", type=int, default=d.min_inliers,
                   help=f"least 2D-3D inliers to register an image (default {d.min_inliers})")
    g.add_argument("--fixed-distortion", action="store_true",
                   help="keep the camera model's distortion at zero (no refinement)")
    g.add_argument("--retry-below", type=float, default=d.retry_below,
                   help=f"when fewer than this share of the images registers, a second pass with denser "
                        f"features (peak threshold {d.retry_peak_threshold:g}) and min inliers "
                        f"{d.retry_min_inliers} runs (distortion fixed for long lenses); 0: none "
                        f"(default {d.retry_below:g})")
    g.add_argument("--sfm-threads", type=int, default=d.num_threads,
                   help="CPU threads of COLMAP (default: all)")
    g.add_argument("--seed", type=int, default=d.seed, help=f"random seed of COLMAP (default {d.seed})")
    g.add_argument("--undistort-max-size", type=int, default=d.undistort_max_size,
                   help="longer side of the undistorted scene images (default: keep)")
    g.add_argument("--work", default=None, help="folder for COLMAP's database and models")
    g.add_argument("--colmap-log", action="store_true", help="show COLMAP's own log")


def sfm_config_from_args(args):
    from aramvs.sfm.config import SfMConfig

    return SfMConfig(camera_model=args.camera_model, camera_mode=args.camera_mode, focal_factor=args.focal_factor,
                     max_image_size=args.max_image_size, max_features=args.max_features,
                     peak_threshold=args.peak_threshold, matcher=args.matcher, exhaustive_max=args.exhaustive_max,
                     sequential_overlap=args.overlap, min_inliers=args.min_inliers,
                     guided_matching=not args.no_guided_matching, guided_max_features=args.guided_max_features,
                     refine_distortion=not args.fixed_distortion, retry_below=args.retry_below,
                     num_threads=args.sfm_threads, seed=args.seed,
                     undistort_max_size=args.undistort_max_size)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("images", help="folder of photos (JPEG/PNG) of one scene")
    p.add_argument("--out", required=True, help="new scene folder")
    p.add_argument("--overwrite", action="store_true", help="allow a non-empty --out and redo an earlier run")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (e.g. for log files)")
    add_sfm_arguments(p.add_argument_group("structure from motion"))


def note(msg: str) -> None:
    """Print a note for the user on stderr (between progress bars)."""
    from tqdm import tqdm

    tqdm.write(f"note: {msg}", file=sys.stderr)


def print_sfm_summary(res, *, timings: bool = True) -> None:
    n, r = len(res.images), len(res.registered)
    print(f"registered {r} of {n} images ({100 * res.registered_fraction:.0f} %), {res.points} sparse points, "
          f"mean reprojection error {res.reprojection_error:.2f} px, matcher {res.matcher} ({res.pairs} pairs, "
          f"{res.verified_pairs} verified, {res.guided_pairs} with guided matching)")
    f = res.features
    if f:
        capped = (f", {f['capped']} images cut to --max-features {res.config.get('max_features')} "
                  f"(COLMAP found up to {f['found_max']})" if f["capped"] else "")
        print(f"SIFT features per image: {f['min']}-{f['max']} (median {f['median']}){capped}")
    for cam in res.cameras:
        print(f"camera {cam['id']}: {cam['model']} {cam['width']}x{cam['height']} "
              f"params {', '.join(f'{x:.4g}' for x in cam['params'])}")
    for name, why in res.unregistered:
        print(f"not registered: {name}: {why}")
    if res.reused:
        print(f"(the result of an earlier run, reused from {res.work_dir}; --overwrite / --redo-sfm redoes it)")
    if timings:
        print("| phase | seconds |\n|---|---|")
        for k, v in res.seconds.items():
            print(f"| sfm {k} | {v:.1f} |")


def run(args) -> int:
    from aramvs.sfm import run_sfm

    res = run_sfm(args.images, args.out, sfm_config_from_args(args), work_dir=args.work, overwrite=args.overwrite,
                  progress=not args.no_progress, notify=note, verbose=args.colmap_log)
    print_sfm_summary(res)
    print(f"scene written to {res.scene_dir} (work files: {res.work_dir})")
    return 0
