"""Depth and confidence maps for every view of a scene.

For every view with its best sources from pair.txt writes OUT/depth_est/00000000.pfm,
OUT/confidence/00000000.pfm, colour-mapped PNG previews, the matching cams/ and images/,
and prints a table of per-view time and peak memory. Views already done are skipped
(resume); files are written atomically. Under torchrun the views are split across ranks.

Examples:
  aramvs infer data/scan24 --checkpoint model.pt --out out/scan24
  aramvs infer data/scan24 --checkpoint model.pt --out out/scan24 --num-src 6 --planes dtu_test
  aramvs infer data/scan24 --method planesweep --window 7 --planes 192 --out out/scan24_ps
  torchrun --nproc_per_node=4 -m aramvs.cli.main infer data/scan24 --checkpoint model.pt --out out/scan24
"""
from __future__ import annotations

import argparse
import time

from aramvs.cli._common import add_backend


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", help="scene folder (images/, cams/, pair.txt)")
    p.add_argument("--method", choices=("network", "planesweep"), default="network",
                   help="network: ARAI-MVSNet (default); planesweep: the classical baseline (winner-take-all "
                        "plane sweep with windowed NCC, no learning; same outputs)")
    p.add_argument("--window", type=int, default=7, help="planesweep: NCC window side in pixels (odd, >= 3)")
    p.add_argument("--checkpoint", default="bundled",
                   help="model checkpoint (.pt); 'bundled' = the checkpoint shipped with aramvs (see its model card)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--num-src", type=int, default=4, help="source views per reference (DTU test setting: 6)")
    p.add_argument("--max-size", type=int, default=None, help="resize images so the longer side is at most this")
    p.add_argument("--planes", default=None, help="network: override hypotheses per stage: 4 ints or a preset "
                                                  "(dtu_test, ...); planesweep: the number of depth planes (192)")
    p.add_argument("--confidence", choices=("final", "stage1"), default="final",
                   help="confidence map to write: the final stage's, or stage 1's (the authors' DTU filter)")
    p.add_argument("--views", default=None, help="only these reference views, e.g. 0,1,5 or 0-9 (default: all)")
    p.add_argument("--amp", choices=("off", "bf16"), default="off", help="bf16 autocast on CUDA")
    p.add_argument("--no-previews", action="store_true", help="skip the colour PNG previews")
    p.add_argument("--io-threads", type=int, default=None,
                   help="threads writing finished views while the next runs, and as many (at most 4) reading ahead; "
                        "0: read, compute and write one after the other (default: all cores but two, 2 to 14, "
                        "on CUDA; 0 on the CPU)")
    p.add_argument("--write-processes", type=int, default=0,
                   help="processes writing the finished views instead of the writer threads (their encoding off the "
                        "loop's interpreter lock; the arrays in shared memory); 0 (default): the threads")
    p.add_argument("--feature-cache-mib", type=int, default=None,
                   help="network: keep the feature maps of views later references use, up to this many MiB on the "
                        "device, so each image's features are computed about once; 0: every reference computes its "
                        "views' features itself (default: 1024; on CUDA with graphs it is the graph runner's feature pool)")
    p.add_argument("--no-cuda-graphs", action="store_true",
                   help="network on CUDA: queue every view's kernels one by one instead of replaying the pass "
                        "from a CUDA graph captured at the second view (the default; same depth maps)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (e.g. for log files)")
    add_backend(p)


def load_model(checkpoint: str, backend: str, planes: str | None = None):
    """Model from a checkpoint path or 'bundled', with optional plane override."""
    from aramvs.checkpoint import build_model, file_sha256, load_checkpoint
    from aramvs.cli._common import model_config_from_args
    from aramvs.weights import bundled_checkpoint

    path = bundled_checkpoint() if checkpoint == "bundled" else checkpoint
    ckpt = load_checkpoint(path)
    ckpt["_sha256"] = file_sha256(path)
    model = build_model(ckpt, backend=backend, where=path)
    if planes:
        ns = argparse.Namespace(planes=planes)
        cfg = model_config_from_args(ns, base=model.config)
        from aramvs.model import ARAIMVSNet

        m2 = ARAIMVSNet(cfg, backend=backend)
        m2.load_state_dict(model.state_dict())
        model = m2
    return model, ckpt


def parse_views(text: str | None):
    """'0,1,5' or '0-9' or a mix -> tuple of ints (None for None)."""
    from aramvs.errors import ConfigError

    if not text:
        return None
    out = []
    try:
        for part in text.split(","):
            if "-" in part:
                a, b = (int(x) for x in part.split("-"))
                if b < a:
                    raise ValueError
                out += list(range(a, b + 1))
            else:
                out.append(int(part))
    except ValueError:
        raise ConfigError(f"--views must be ids like 0,1,5 or 0-9, got {text!r}") from None
    return tuple(out)


def plane_sweep_method(window: int, planes: str | None):
    """The plane-sweep baseline from --window and --planes (an integer, default 192)."""
    from aramvs.errors import ConfigError
    from aramvs.eval.baselines import PlaneSweepConfig, PlaneSweepMVS

    try:
        n = 192 if planes is None else int(planes)
    except ValueError:
        raise ConfigError(f"--planes with --method planesweep must be one integer (e.g. 192), got {planes!r}") from None
    return PlaneSweepMVS(PlaneSweepConfig(window=window, planes=n))


def resolve_device(name: str):
    from aramvs.distributed import setup

    return setup(name)


def timing_line(t: dict) -> str:
    """Where this rank's wall time went (:func:`aramvs.pipeline.infer.infer_scene`'s timings).

    "network" is the host's time in the network (queueing it, then waiting for the device);
    on CUDA the device's own time of the views (``network_device``) overlaps the rest and is
    printed beside it."""
    other = t["total"] - t["setup"] - t["read_wait"] - t["network"] - t["write_wait"] - t["drain"]
    split = ""
    if "setup_scene" in t and "setup_model" in t:
        writers = f"writer processes started {t['setup_writers']:.2f} s, " if t.get("setup_writers", 0) >= 0.005 else ""
        split = (f" ({writers}scene and folder {t['setup_scene'] - t.get('setup_writers', 0.0):.2f} s, "
                 f"model to the device {t['setup_model']:.2f} s)")
    feats = ""
    if "features_computed" in t:
        n = t["features_computed"] + t["features_reused"]
        feats = f"; features computed for {t['features_computed']} of {n} views used"
    if "graph_replays" in t:
        feats += f"; {t['graph_replays']} views replayed from a CUDA graph"
    dev = ""
    if t.get("device_wait", 0) > 0 or "graph_replays" in t:  # CUDA
        idle = f", idle between views {t['device_idle']:.2f} s" if "device_idle" in t else ""
        dev = (f" (waiting for the device {t['device_wait']:.2f} s; the device's time {t['network_device']:.2f} s"
               f"{idle})")
    return (f"  of which: setup {t['setup']:.2f} s{split}, waiting for reads {t['read_wait']:.2f} s, network "
            f"{t['network']:.2f} s{dev}, waiting for writes {t['write_wait']:.2f} s, last writes {t['drain']:.2f} s, "
            f"copies and checks {max(other, 0.0):.2f} s{feats}")


def run(args) -> int:
    from aramvs.pipeline.infer import InferConfig, infer_scene, summary_table
    from aramvs import distributed

    info = resolve_device(args.device)
    if args.method == "planesweep":
        model, model_id = plane_sweep_method(args.window, args.planes), "planesweep"
    else:
        model, ckpt = load_model(args.checkpoint, args.backend, args.planes)
        model_id = ckpt["_sha256"]
    cfg = InferConfig(num_src=args.num_src, max_size=args.max_size, confidence=args.confidence,
                      previews=not args.no_previews, amp=args.amp, views=parse_views(args.views),
                      io_threads=args.io_threads, feature_cache_mib=args.feature_cache_mib,
                      write_processes=args.write_processes,
                      cuda_graphs=not args.no_cuda_graphs)
    t0 = time.perf_counter()
    timings: dict = {}
    records = infer_scene(args.scene, model, args.out, cfg, device=info.device, rank=info.rank,
                          world_size=info.world_size, progress=not args.no_progress, model_id=model_id,
                          timings=timings)
    wall = time.perf_counter() - t0
    records = distributed.gather_records(records, info)
    if info.is_main:
        print(summary_table(records))
        done = sum(r["status"] == "done" for r in records)
        if done:
            ranks = f" ({info.world_size} ranks together)" if info.world_size > 1 else ""
            print(f"end to end (opening the scene, reading images, network, writing files): {wall:.1f} s, "
                  f"{1000 * wall / done:.0f} ms a view{ranks}")
            if timings:
                print(timing_line(timings))
        print(f"depth maps in {args.out}/depth_est, confidence in {args.out}/confidence")
    distributed.teardown(info)
    return 0
