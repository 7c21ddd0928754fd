"""What `aramvs infer` spends on the disk per view, next to the network: the time the I/O
threads (``--io-threads``) have to hide.

Per reference view of a real scene: reading its images (decode, resize, pad: the dataset
item, 1 + N views), and writing its outputs (cams, image PNG, depth / confidence PNG
previews, the two PFM maps), measured apart in the calling thread and as `infer` queues them
(the parts side by side on three writers); the loop thread's copies and the reading thread's
share (camera check, uint8 reference image; stacking the images into page-locked memory,
before and now); then the whole
`infer_scene` with the reading and writing overlapped (``io_threads`` 2) and without (0),
the network included, in the same run. Prints a table with the device.

  python -m bench.bench_infer_io ../shared/data/dtu_scan24 --num-src 6 --views 8
  python -m bench.bench_infer_io ../shared/data/dtu_scan24_640x512 --num-src 4 --views 8 --infer
  python -m bench.bench_infer_io ../shared/data/dtu_scan24 --num-src 6 --max-size 1280 --readers 1,2,4
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

import numpy as np
import torch

from aramvs.bench.harness import device_name, time_ms


def _median_ms(fn, reps: int) -> float:
    """Median wall ms of ``fn`` (host work: timed with the CPU clock, no warm-up)."""
    return time_ms(fn, torch.device("cpu"), reps=reps, warmup=0)[0]


def _read_all_ms(args, workers: int) -> float:
    """Wall ms a view of reading every item of the scene as ``infer_scene`` does (its image
    cache, fresh; ``workers`` Prefetcher threads, as far ahead), in order."""
    from aramvs.pipeline._infer_read import open_scene, reader
    from aramvs.pipeline.infer import InferConfig

    ds = open_scene(Path(args.scene), Path(tempfile.gettempdir()) / "bench_infer_io_unused",
                     InferConfig(num_src=args.num_src, max_size=args.max_size))
    t0 = time.perf_counter()
    p = reader(ds, range(len(ds)), False, workers)
    for _ in p:
        pass
    p.close()
    return 1000 * (time.perf_counter() - t0) / len(ds)


def _side_by_side_ms(out: Path, arrays: dict, cam, cfg, threads: int, reps: int = 5) -> float:
    """Median wall ms of one view's writes as `infer` queues them (:func:`view_writes`: the
    camera with the image and each preview side by side on ``threads`` writers, the maps
    after them), from the submit to the end: the last view's share of "last writes"."""
    from aramvs.pipeline._infer_io import Writer
    from aramvs.pipeline._infer_outputs import view_writes

    w = Writer(threads, depth=2)

    def once():
        first, last = view_writes(out, 0, arrays, cam, cfg)
        w.submit(0, last, lambda: None, before=first)
        w.finish()

    try:
        return _median_ms(once, reps)
    finally:
        w.close()


def main(argv=None) -> int:
    from aramvs.data.datasets import SceneDataset
    from aramvs.pipeline._infer_launch import camera_error
    from aramvs.pipeline._infer_outputs import reference_image, view_arrays, write_view
    from aramvs.pipeline.infer import InferConfig, infer_scene

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", help="an MVSNet-layout scene (images/, cams/, pair.txt)")
    ap.add_argument("--num-src", type=int, default=6)
    ap.add_argument("--max-size", type=int, default=None)
    ap.add_argument("--views", type=int, default=8, help="reference views measured (the first ones)")
    ap.add_argument("--infer", action="store_true",
                    help="also run infer_scene with the bundled model, io_threads 2 and 0 (slow on a CPU)")
    ap.add_argument("--readers", default="",
                    help="also time reading every reference through infer's image cache with "
                         "these numbers of reader threads, e.g. 1,2,4 (the Prefetcher of infer_scene)")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--backend", default="auto")
    args = ap.parse_args(argv)
    dev = torch.device(args.device)
    ds = SceneDataset(args.scene, num_src=args.num_src, allow_fewer=True, max_size=args.max_size, load_gt=False,
                      multiple=64)
    n = min(args.views, len(ds))
    rows = []
    rows.append(("read a view's images (decode, resize, pad)", _median_ms(lambda: [ds[i] for i in range(n)], 3) / n))
    item = ds[0]
    _, H, W = item["images"].shape[1:]
    g = np.random.default_rng(0)
    maps = {"depth": torch.from_numpy(g.uniform(500, 900, (H, W)).astype(np.float32)),
            "confidence": torch.from_numpy(g.uniform(0, 1, (H, W)).astype(np.float32))}
    cam = ds.scenes[0].views[ds.items[0][1]].camera
    with tempfile.TemporaryDirectory() as tmp:
        for previews in (True, False):
            cfg = InferConfig(num_src=args.num_src, previews=previews)
            out = Path(tmp) / f"w{int(previews)}"
            for sub in ("depth_est", "confidence", "cams", "images"):
                (out / sub).mkdir(parents=True)
            arrays = view_arrays(item, ds.plan(0), maps)
            what = "write a view's files" + (" (with the PNG previews)" if previews else " (no previews)")
            rows.append((what, _median_ms(lambda: write_view(out, 0, arrays, cam, cfg), 5)))
            if previews:
                rows.append(("  the same, its parts side by side on 3 writer threads (submit to done)",
                             _side_by_side_ms(out, arrays, cam, cfg, 3)))
        # the loop thread's share of a view between launches, and what the reading thread takes over
        from aramvs.model import ARAIMVSNet

        prepared = {**item, "reference_image": reference_image(item, ds.plan(0))}
        ys, xs = ds.plan(0).valid_window
        rows.append(("loop thread: the float [3, h, w] reference image copied (its share before)",
                     _median_ms(lambda: item["images"][0, :, ys, xs].numpy().copy(), 9)))
        rows.append(("loop thread: the view's arrays, the image made by the reading thread (now)",
                     _median_ms(lambda: view_arrays(prepared, ds.plan(0), maps), 9)))
        rows.append(("reading thread: the camera check and the uint8 reference image",
                     _median_ms(lambda: (camera_error(ARAIMVSNet, item), reference_image(item, ds.plan(0))), 9)))
        # the reading thread's stacking on CUDA: before, into a new zeroed array and then copied
        # into page-locked memory (a clone stands in for the copy here); now straight into a
        # page-locked buffer of torch's cache (a reused buffer stands in for it)
        from aramvs.data.images import read_image

        imgs = [read_image(path) for path in ds.image_paths(0)]
        plan = ds.plan(0)
        reused = np.empty((len(imgs), 3) + tuple(plan.out_hw), np.float32)
        rows.append(("reading thread: stack the images, then copy them to pin them (before)",
                     _median_ms(lambda: torch.from_numpy(plan.stack_chw(imgs)).clone(), 9)))
        rows.append(("reading thread: stack the images into a cached (pinned) buffer (before)",
                     _median_ms(lambda: plan.stack_chw(imgs, out=reused), 9)))
        # now the image cache holds them resized (each image resized once, on a decoder thread)
        resized = [plan.resized(im) for im in imgs]
        rows.append(("reading thread: stack the cached resized images into a cached (pinned) buffer (now)",
                     _median_ms(lambda: plan.stack_chw(resized, out=reused, resized=True), 9)))
        rows.append(("decoder thread: one image's resize (once per image now, once per use before)",
                     _median_ms(lambda: plan.resized(imgs[0]), 9)))
        for workers in [int(x) for x in args.readers.split(",") if x.strip()]:
            rows.append((f"read every reference through the image cache, {workers} reader thread(s) "
                         f"(all {len(ds)} views)", _read_all_ms(args, workers)))
        if args.infer:
            from aramvs.cli.infer import load_model

            model, ckpt = load_model("bundled", args.backend)
            views = tuple(ds.items[i][1] for i in range(n))
            for io in (2, 0):
                cfg = InferConfig(num_src=args.num_src, max_size=args.max_size, views=views, io_threads=io)
                out = Path(tmp) / f"infer{io}"
                t0 = time.perf_counter()
                recs = infer_scene(args.scene, model, out, cfg, device=dev, progress=False, model_id=ckpt["_sha256"])
                wall = 1000 * (time.perf_counter() - t0) / n
                net = statistics.median(1000 * r["seconds"] for r in recs)
                rows.append((f"infer_scene, io_threads {io}: whole call a view (network median {net:.0f})", wall))
    print(f"device: {device_name(dev)}; torch {torch.__version__}; date {date.today()}")
    print(f"scene {args.scene}: {n} reference views at {W}x{H}, 1 + {args.num_src} views each")
    print("| what | ms a view |\n|---|---|")
    for what, ms in rows:
        print(f"| {what} | {ms:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
