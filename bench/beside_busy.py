"""`aramvs infer`'s host steps alone and beside a thread that holds the interpreter lock.

Each torch call, file operation or large numpy operation gives up the interpreter lock and
waits to get it back. Beside a thread that runs Python without pause, that wait is up to a
switch interval (5 ms) each time. On the GPU machines such threads are Warp's import, the
scene's opening and the first view's pass. This script times each step in the main thread,
alone and then beside ``--busy`` threads that spin in Python (median and worst of ``--reps``:
whether a wait happens depends on where the operating system runs the threads, so a median can
be that of calls that did not wait). The
steps are: the camera check with torch and with numpy, a cached item's read (``load_item``),
the scene's opening (``open_scene``), its image headers and its camera files.
``--beside-warp`` instead times the scene's opening once while Warp is imported and
initialised on another thread, in fresh processes. Prints a table with the device.

  python -m bench.beside_busy runs/dtu24_full [--busy 1] [--reps 20] [--beside-warp 3]
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import threading
import time
from datetime import date
from pathlib import Path


def _steps(scene: Path) -> dict:
    """The steps, each a function of no arguments (prepared once: the item's images cached)."""
    import torch

    from aramvs.data.cams import read_cam
    from aramvs.data.imagefile import image_sizes
    from aramvs.model import ARAIMVSNet
    from aramvs.model.camera_check import camera_problems_torch, check_camera_values
    from aramvs.pipeline._infer_read import load_item, open_scene
    from aramvs.pipeline.infer import InferConfig

    model = ARAIMVSNet()
    out = Path("/tmp/beside_busy_unused")
    cfg = InferConfig(num_src=6, max_size=1280)
    ds = open_scene(scene, out, cfg)
    item = load_item(ds, 0, False, model)  # its images now in the image cache
    K, E, r = item["intrinsics"][None], item["extrinsics"][None], item["depth_range"][None]
    views = ds.scenes[0].views.values()
    images = [v.image for v in views] + [v.mask for v in views if v.mask is not None]
    cams = sorted((scene / "cams").glob("*_cam.txt"))

    def torch_check():
        bad, bad_range = camera_problems_torch(K, E, r)
        bool(bad.any() | bad_range.any())

    return {
        "camera check, torch (~50 calls)": torch_check,
        "camera check, numpy (6 calls)": lambda: check_camera_values(K, E, r),
        "a cached item (load_item)": lambda: load_item(ds, 0, False, model),
        "the scene opened (open_scene)": lambda: open_scene(scene, out, cfg),
        f"its {len(images)} image and mask headers (image_sizes)": lambda: image_sizes(images),
        f"its {len(cams)} camera files (read_cam)": lambda: [read_cam(p) for p in cams],
    }


def _median_max_ms(fn, reps: int) -> tuple[float, float]:
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1000 * statistics.median(ts), 1000 * max(ts)


def _beside(fn, reps: int, busy: int) -> tuple[float, float]:
    stop = threading.Event()

    def spin():
        x = 0
        while not stop.is_set():
            x += 1

    threads = [threading.Thread(target=spin, daemon=True) for _ in range(busy)]
    for t in threads:
        t.start()
    try:
        return _median_max_ms(fn, reps)
    finally:
        stop.set()
        for t in threads:
            t.join()


def _one_beside_warp(scene: str, mode: str) -> None:
    """In this fresh process: the scene's opening alone, or beside Warp's import ("warp");
    prints its seconds and those until Warp was ready."""
    from aramvs.pipeline._infer_read import open_scene
    from aramvs.pipeline.infer import InferConfig

    def warp():
        import warp as wp

        wp.config.quiet = True
        wp.init()

    th = threading.Thread(target=warp, daemon=True)
    beside = mode == "warp"
    t0 = time.perf_counter()
    if beside:
        th.start()
    t = time.perf_counter()
    open_scene(Path(scene), Path("/tmp/beside_busy_unused"), InferConfig(num_src=6, max_size=1280))
    scene_s = time.perf_counter() - t
    if beside:
        th.join()
    print(f"{scene_s:.4f} {time.perf_counter() - t0:.4f}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scene")
    p.add_argument("--busy", type=int, default=1, help="threads spinning in Python beside the step")
    p.add_argument("--reps", type=int, default=20)
    p.add_argument("--beside-warp", type=int, default=0, metavar="N",
                   help="instead: the scene's opening alone and beside Warp's import, N fresh processes each")
    p.add_argument("--_one", default=None, choices=["alone", "warp"], help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args._one is not None:
        _one_beside_warp(args.scene, args._one)
        return 0
    import torch

    from aramvs.bench.harness import device_name

    print(f"device: {device_name(torch.device('cpu'))}; torch {torch.__version__}; date {date.today()}")
    if args.beside_warp:
        rows = {"alone": [], "warp": []}
        for _ in range(args.beside_warp):
            for mode in rows:
                res = subprocess.run([sys.executable, "-m", "bench.beside_busy", args.scene, "--_one", mode],
                                     capture_output=True, text=True, check=True)
                rows[mode].append([float(x) for x in res.stdout.split()[-2:]])
        print("| the scene opened (open_scene), fresh processes | scene s | until Warp was ready s |")
        print("|---|---|---|")
        for mode, vals in rows.items():
            what = "alone" if mode == "alone" else "beside Warp's import and init"
            scene_s = ", ".join(f"{v[0]:.3f}" for v in vals)
            whole = ", ".join(f"{v[1]:.3f}" for v in vals) if mode == "warp" else "-"
            print(f"| {what} | {scene_s} | {whole} |")
        return 0
    steps = _steps(Path(args.scene))
    print(f"| step (of {args.reps}) | alone ms, median | max | beside {args.busy} busy thread(s) ms, median | max |")
    print("|---|---|---|---|---|")
    for name, fn in steps.items():
        fn()
        alone = _median_max_ms(fn, args.reps)
        beside = _beside(fn, args.reps, args.busy)
        print(f"| {name} | {alone[0]:.2f} | {alone[1]:.2f} | {beside[0]:.2f} | {beside[1]:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
