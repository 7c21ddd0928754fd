"""Where `aramvs infer`'s one-time costs go: start-up and the first views, step by step.

The whole command on dtu_scan24 pays, besides the warm views, a setup of about a second and
a first view of one to two seconds on the GPU machines (bench/RESULTS.md). This script does
what the command does, one step after the other in the main thread (no loading thread, so
no step hides another), and times each: importing torch, starting the CUDA context, Warp's
import and initialisation, importing the kernel modules (their overload declarations),
loading each Warp module the inference uses, opening the scene, loading the bundled model
and moving it to the device, then the first views of the scene one by one (their network
time, synchronised) with the feature cache as `aramvs infer` uses it. With ``--profile`` the
first view runs under cProfile and the functions taking most of its time are printed
(torch's convolutions, Warp's module loads and texture creation show up by name). With
``--prime main|thread`` the device's libraries are loaded ahead (:func:`aramvs.ops.startup.prime_libraries`):
the first view's network time against ``--prime off`` is what that takes off it.

  python -m bench.startup_profile SCENE --device cuda --amp bf16 --max-size 1280 [--json F]
"""
from __future__ import annotations

import time

T0 = time.perf_counter()

import argparse  # noqa: E402
import cProfile  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import pstats  # noqa: E402
import sys  # noqa: E402
from contextlib import nullcontext  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scene")
    p.add_argument("--device", default="cuda")
    p.add_argument("--amp", choices=("off", "bf16"), default="bf16")
    p.add_argument("--max-size", type=int, default=1280)
    p.add_argument("--num-src", type=int, default=6)
    p.add_argument("--planes", default="dtu_test")
    p.add_argument("--backend", default="auto")
    p.add_argument("--views", type=int, default=4, help="views run after the set-up (the first one timed apart)")
    p.add_argument("--switch-interval", type=float, default=None,
                   help="sys.setswitchinterval for the run (seconds; Python's default 0.005)")
    p.add_argument("--feature-cache-mib", type=int, default=1024, help="as `aramvs infer --feature-cache-mib` (0: off)")
    p.add_argument("--profile", action="store_true", help="cProfile of the first view: its top functions")
    p.add_argument("--torch-profile", action="store_true",
                   help="torch.profiler over the first view (CPU and, on CUDA, the runtime calls and kernels): the "
                        "operators and runtime calls by their own host time (cudaMalloc, module loads inside "
                        "cudaLaunchKernel, cuDNN's plans inside the convolutions), the profiler started before the view")
    p.add_argument("--sync-debug", action="store_true",
                   help="CUDA: run the last view once more with torch's sync debug mode and list the "
                        "operations that made the host wait for the device (there should be none)")
    p.add_argument("--prime", choices=("off", "main", "thread"), default="off",
                   help="CUDA: the device's libraries loaded ahead (aramvs.ops.startup.prime_libraries): 'main' "
                        "right after the context, one row per call; 'thread' on a thread from the top, as "
                        "`aramvs infer` does (its rows: when it finished, and how long the first view waited for it)")
    p.add_argument("--first-on-thread", action="store_true",
                   help="run the first view's pass once on a thread of its own before the views (its own feature "
                        "cache, so the main thread's first view computes as many features): whatever the main "
                        "thread's first view still pays then is per thread (cuDNN keeps its execution plans per "
                        "thread), the rest is loaded once for the process")
    p.add_argument("--json", default=None, help="write the rows here")
    args = p.parse_args(argv)
    if args.switch_interval is not None:
        sys.setswitchinterval(args.switch_interval)
    rows: list[tuple[str, float]] = []
    t = [time.perf_counter()]

    def step(what: str) -> None:
        now = time.perf_counter()
        rows.append((what, now - t[0]))
        t[0] = now

    import torch

    step("import torch")
    dev = torch.device(args.device)
    cuda = dev.type == "cuda"
    primer, primed = None, {}
    if cuda and args.prime == "thread":
        import threading

        from aramvs.ops.startup import prime_libraries

        def prime():
            prime_libraries(dev, args.amp, primed)
            primed["finished, s since the script started"] = time.perf_counter() - T0

        primer = threading.Thread(target=prime, daemon=True)
        primer.start()
    if cuda:
        torch.cuda.init()
        torch.zeros(1, device=dev)
        torch.cuda.synchronize(dev)
        step("CUDA context (torch)")
    if cuda and args.prime == "main":
        from aramvs.ops.startup import prime_libraries

        prime_libraries(dev, args.amp, primed)
        for what, secs in primed.items():
            rows.append((f"prime: {what}", secs))
        step("prime: the rest")
    from aramvs.kernels import _launch

    if args.backend != "torch":
        wp = _launch.warp()
        step("Warp import + init")
        from aramvs.kernels import cost_volume, cost_volume_planar, hypotheses  # noqa: F401

        kernels = [hypotheses.adia_fwd, cost_volume_planar.cost_volume_fwd_planar]
        if cuda:
            from aramvs.kernels import cost_volume_tex

            kernels.append(cost_volume_tex.cost_volume_fwd_tex)
        step("kernel modules imported (overloads declared)")
        name = _launch.wp_device_name(dev)
        for k in kernels:
            _launch.preload(k, name)
            step(f"Warp module {k.module.name} loaded")
        del wp
    from aramvs.cli.infer import load_model
    from aramvs.pipeline._infer_launch import launch_view
    from aramvs.pipeline._infer_read import load_item, open_scene
    from aramvs.pipeline.infer import InferConfig, _feature_cache
    from pathlib import Path

    step("aramvs imports")
    cfg = InferConfig(num_src=args.num_src, max_size=args.max_size, amp=args.amp,
                      feature_cache_mib=args.feature_cache_mib)
    ds = open_scene(Path(args.scene), Path("/nonexistent-out"), cfg)
    ds.pin_images = cuda  # as infer_scene reads: stacked straight into page-locked memory
    step("scene opened")
    model, _ = load_model("bundled", args.backend, args.planes)
    step("bundled model loaded")
    from aramvs.devices import move_module

    model = move_module(model, dev).eval()  # as infer_scene moves it
    if cuda:
        torch.cuda.synchronize(dev)
    step("model to the device")
    todo = list(range(min(args.views, len(ds))))
    features = _feature_cache(model, ds, todo, cfg, dev)
    if primer is not None:
        primer.join()
        step("waiting for the priming thread")
        for what, secs in primed.items():
            rows.append((f"prime thread: {what}", secs))
    if args.first_on_thread and todo:
        import threading

        i0 = todo[0]
        item0 = load_item(ds, i0, pin=cuda)
        own = _feature_cache(model, ds, todo, cfg, dev)
        done = {}

        def first():
            t1 = time.perf_counter()
            try:
                launched = launch_view(model, item0, dev, args.amp, ds.items[i0][1], features=own, step=0)
                launched.wait()
            except BaseException as e:  # noqa: BLE001 - raised again in the main thread
                done["error"] = e
                return
            done["s"] = time.perf_counter() - t1

        th = threading.Thread(target=first)
        th.start()
        th.join()
        if "error" in done:
            raise done["error"]
        rows.append((f"view {ds.items[i0][1]} on a thread of its own first: network", done["s"]))
        t[0] = time.perf_counter()
        del own, item0
    prof_text = torch_text = None
    split = []  # per view: the host's time queueing the pass, the device's time of it (ms)
    for step_i, i in enumerate(todo):
        item = load_item(ds, i, pin=cuda)
        step(f"view {ds.items[i][1]}: read")
        prof = cProfile.Profile() if (args.profile and step_i == 0) else None
        tprof = _torch_profiler(cuda) if (args.torch_profile and step_i == 0) else None
        if tprof is not None:
            tprof.start()  # its own start-up (CUPTI's) before the view's clock
            t[0] = time.perf_counter()
        with (prof if prof is not None else nullcontext()):
            launched = launch_view(model, item, dev, args.amp, ds.items[i][1], features=features, step=step_i)
            secs = launched.wait()
        if tprof is not None:
            tprof.stop()
            torch_text = tprof.key_averages().table(sort_by="self_cpu_time_total", row_limit=40, max_name_column_width=70)
        split.append((ds.items[i][1], 1000 * launched.host_seconds, 1000 * secs))
        if prof is not None:
            s = io.StringIO()
            pstats.Stats(prof, stream=s).sort_stats("tottime").print_stats(25)
            prof_text = s.getvalue()
        step(f"view {ds.items[i][1]}: network ({features.computed if features else '-'} features so far)")
    syncs = _sync_points(model, item, dev, args.amp, ds.items[i][1]) if args.sync_debug and cuda else None
    total = time.perf_counter() - T0
    from aramvs.bench.harness import device_name

    print(f"device: {device_name(dev)}; backend {args.backend}, amp {args.amp}, {args.max_size}, 1 + {args.num_src}, "
          f"feature cache {args.feature_cache_mib} MiB")
    print("| step | s |\n|---|---|")
    for what, s in rows:
        print(f"| {what} | {s:.3f} |")
    print(f"| total since the script started | {total:.3f} |")
    print("| view | host queueing the pass ms | the device's time ms |\n|---|---|---|")
    for vid, host_ms, dev_ms in split:
        print(f"| {vid} | {host_ms:.1f} | {dev_ms:.1f} |")
    if syncs is not None:
        print(f"sync debug: {sum(syncs.values())} synchronising operations in one warm view")
        for where, n in sorted(syncs.items(), key=lambda kv: -kv[1])[:20]:
            print(f"  {n} x {where}")
    if prof_text:
        print("\ncProfile of the first view (tottime):\n" + prof_text)
    if torch_text:
        print("\ntorch.profiler over the first view (by own host time):\n" + torch_text)
    if args.json:
        Path(args.json).write_text(json.dumps({"device": device_name(dev), "rows": [
            {"what": w, "s": round(s, 4)} for w, s in rows], "views": [
            {"view": v, "host_queue_ms": round(h, 2), "device_ms": round(d, 2)} for v, h, d in split],
            "sync_points": syncs, "torch_profile": torch_text}, indent=1))
    return 0


def _torch_profiler(cuda: bool):
    """A torch.profiler recording the host's operators and, on CUDA, the runtime calls and kernels."""
    from torch.profiler import ProfilerActivity, profile

    acts = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if cuda else [])
    return profile(activities=acts)


def _sync_points(model, item, dev, amp: str, vid: int) -> dict[str, int]:
    """Where one view's pass (:func:`aramvs.pipeline._infer_launch.launch_view`) made the host
    wait for the device: torch's sync debug warnings, counted per calling line."""
    import warnings

    import torch

    from aramvs.pipeline._infer_launch import launch_view

    torch.cuda.synchronize(dev)
    found: dict[str, int] = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        torch.cuda.set_sync_debug_mode("warn")
        try:
            launched = launch_view(model, item, dev, amp, vid)
        finally:
            torch.cuda.set_sync_debug_mode("default")
    launched.wait()
    for w in caught:
        if "synchroniz" in str(w.message):
            key = f"{w.filename}:{w.lineno}: {str(w.message).splitlines()[0][:100]}"
            found[key] = found.get(key, 0) + 1
    return found


if __name__ == "__main__":
    sys.exit(main())
