"""Depth inference over a scene: every view as reference with its best sources.

Output folder (a scene layout of its own, so fusion needs nothing else):

    OUT/depth_est/00000000.pfm   depth at the network's resolution (padding cut off)
    OUT/confidence/00000000.pfm  photometric confidence in [0, 1]
    OUT/depth_est/00000000.png, OUT/confidence/00000000.png   colour-mapped previews
    OUT/cams/00000000_cam.txt    cameras matching the depth maps (after any resize)
    OUT/images/00000000.png      the image the depth map belongs to (for colours)
    OUT/pair.txt                 the scene's pairs
    OUT/infer_log.jsonl          per-view time and peak memory

Every file is written atomically; a view whose depth and confidence maps exist is skipped,
so an interrupted run resumed with the same command finishes the job and gives the same
files as an uninterrupted one. Under torchrun the views are sharded across ranks. Reading
and writing overlap the network (``InferConfig.io_threads``), on CUDA one view's network is
queued while the host finishes the view before (:mod:`aramvs.pipeline._infer_launch`), and on
the CPU each image's feature maps are computed once for all the references that use it
(``InferConfig.feature_cache_mib``).
"""
from __future__ import annotations

import json
import os
import time
import warnings
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import torch

from aramvs.data.datasets import item_views
from aramvs.devices import move_module
from aramvs.errors import ConfigError, ResourceError
from aramvs.ops.startup import load_kernels_async, prime_libraries_async
from aramvs.pipeline._infer_features import FeatureCache
from aramvs.pipeline._infer_launch import launch_view
from aramvs.pipeline._infer_io import Writer
from aramvs.pipeline._infer_memory import MemoryGuard
from aramvs.pipeline._infer_outputs import log_record, view_arrays, view_writes
from aramvs.pipeline._infer_read import load_item, open_scene, reader as start_reader


# reading threads at most, whatever the writers, and image decoders at most: with the feature
# pool a view needs one or two new images. On a 16-core H200 machine four of each ran 61-81
# against 74-81 ms a view with eight, the loop's thread queueing a replay in 5-7 ms instead of
# 10-16 (each reading thread is one more for the interpreter lock); on a slower host four kept
# the loop waiting about a second for reads in all, and six were no faster (bench/RESULTS.md,
# thirty-seventh session)
MAX_READERS = 4
MAX_DECODERS = 4


@dataclass(frozen=True)
class InferConfig:
    """Settings of :func:`infer_scene`.

    Attributes:
        num_src: source views per reference (the best of pair.txt; fewer are used where a
            view has fewer). DTU test setting: 6 (7 views).
        max_size: resize so the longer image side is at most this (None: native size).
        confidence: which confidence to write: "final" (the last stage's) or "stage1"
            (the coarse stage's, upsampled; the authors' DTU filter uses it).
        previews: write colour-mapped PNG previews.
        amp: "off" or "bf16" (CUDA only) autocast for the network.
        memory_fraction: refuse a view whose estimated peak memory exceeds this share of
            the free device memory (the message names the settings to lower).
        views: only these reference views (None: all).
        io_threads: threads that write finished views in the background, and as many (at
            most :data:`MAX_READERS`) that read the next views ahead (see
            :mod:`aramvs.pipeline._infer_io`); 0 reads and
            writes in the calling thread, one view after the other. None (default):
            :func:`default_io_threads` (on CUDA all cores but two, 2 to 14; 0 on the
            CPU, where the network already keeps every core busy and the threads slowed it,
            bench/RESULTS.md). The files are the same either way.
        image_cache_mib: decoded images, resized to the inference size, kept for the next
            references (each image of a scene is then read and resized about once, not once
            per reference that uses it); at least two references' images are kept whatever
            the size.
        feature_cache_mib: the network's feature maps of views that later references use,
            kept on the device up to this size (:mod:`aramvs.pipeline._infer_features`):
            each image's features are then computed about once per scene instead of once
            per reference using it, one image at a time. 0: every reference runs the whole
            network on its views (one batch), nothing reused across references. Dropped
            when the device runs short of memory for a view. None (default):
            :func:`default_feature_cache_mib` (1024). With CUDA
            graphs the budget is the graph runner's feature pool instead
            (:mod:`aramvs.pipeline._infer_pool`: the feature network's graph replayed for the
            views the pool lacks, then the rest's graph on the pool's slots). Not part of
            the output folder's fingerprint: the maps are the same on the CPU; on CUDA
            16-bit convolutions of one image and of seven round differently.
        write_processes: processes that write the finished views instead of the writer
            threads (:mod:`aramvs.pipeline._infer_procs`: the files' encoding then runs off
            the loop's interpreter lock, the arrays handed over in shared memory); 0
            (default): the threads. No processes where ``io_threads`` is 0. The files are the
            same either way. On 16-core H100 machines twelve processes made the loop's host time a
            replay 2-6 ms instead of 10-26 ms, but the whole command was no faster (their start
            and the readers share the cores: bench/RESULTS.md, thirty-fourth session), so they
            are not the default.
        cuda_graphs: on CUDA, replay the network's pass from a CUDA graph captured at the
            second view (:mod:`aramvs.pipeline._infer_graph`): the host then queues one
            launch a view instead of hundreds of kernels. Used for the network without
            ``on_view``; the maps are the same numbers as the eager pass's.
    """

    num_src: int = 4
    max_size: int | None = None
    confidence: str = "final"
    previews: bool = True
    amp: str = "off"
    memory_fraction: float = 0.9
    views: tuple[int, ...] | None = None
    io_threads: int | None = None
    image_cache_mib: int = 1024
    feature_cache_mib: int | None = None
    write_processes: int = 0
    cuda_graphs: bool = True

    def __post_init__(self):
        if self.num_src < 1:
            raise ConfigError(f"infer: num_src must be >= 1, got {self.num_src}")
        if self.confidence not in ("final", "stage1"):
            raise ConfigError(f"infer: confidence must be 'final' or 'stage1', got {self.confidence!r}")
        if self.amp not in ("off", "bf16"):
            raise ConfigError(f"infer: amp must be 'off' or 'bf16', got {self.amp!r}")
        if self.io_threads is not None and (isinstance(self.io_threads, bool) or not isinstance(self.io_threads, int)
                                            or self.io_threads < 0):
            raise ConfigError(f"infer: io_threads must be an integer >= 0, got {self.io_threads!r}")
        if isinstance(self.image_cache_mib, bool) or not isinstance(self.image_cache_mib, int) \
                or self.image_cache_mib < 0:
            raise ConfigError(f"infer: image_cache_mib must be an integer >= 0, got {self.image_cache_mib!r}")
        if self.feature_cache_mib is not None and (
                isinstance(self.feature_cache_mib, bool) or not isinstance(self.feature_cache_mib, int)
                or self.feature_cache_mib < 0):
            raise ConfigError(f"infer: feature_cache_mib must be an integer >= 0, got {self.feature_cache_mib!r}")
        if isinstance(self.write_processes, bool) or not isinstance(self.write_processes, int) \
                or self.write_processes < 0:
            raise ConfigError(f"infer: write_processes must be an integer >= 0, got {self.write_processes!r}")
        if not isinstance(self.cuda_graphs, bool):
            raise ConfigError(f"infer: cuda_graphs must be True or False, got {self.cuda_graphs!r}")
        if not 0 < self.memory_fraction <= 1:
            raise ConfigError(f"infer: memory_fraction must be in (0, 1], got {self.memory_fraction}")


def _outputs_exist(out: Path, vid: int) -> bool:
    return (out / "depth_est" / f"{vid:08d}.pfm").is_file() and (out / "confidence" / f"{vid:08d}.pfm").is_file()


def _check_fingerprint(out: Path, fingerprint: dict, rank: int) -> None:
    """Refuse to resume into a folder made with other settings (``OUT/infer_config.json``)."""
    from aramvs.fsutil import write_text_atomic

    path = out / "infer_config.json"
    fp = json.loads(json.dumps(fingerprint))
    if path.is_file():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except ValueError:
            old = None
        if old != fp:
            diff = sorted(k for k in set(fp) | set(old or {}) if (old or {}).get(k) != fp.get(k))
            raise ConfigError(f"{out} holds results of another inference (different {', '.join(diff)}; see {path}); "
                              f"choose a new --out to keep both, or delete the folder")
    elif rank == 0:
        write_text_atomic(path, json.dumps(fp, indent=1))


def infer_scene(scene_dir: str | Path, model, out_dir: str | Path, config: InferConfig = InferConfig(), *,
                device: torch.device | str = "cpu", rank: int = 0, world_size: int = 1, progress: bool = True,
                model_id: str | None = None, timings: dict | None = None, on_view=None) -> list[dict]:
    """Run the model on every view of a scene and write the outputs (see module docstring).

    Steps: open the scene (:func:`~aramvs.pipeline._infer_read.open_scene`), prepare the output folder and refuse one
    made with other settings (:func:`_prepare_output`), pick this rank's views
    (:func:`_shard_views`) and drop those done, then per view: check the memory it needs
    (:class:`~aramvs.pipeline._infer_memory.MemoryGuard`, once per shape), launch the network
    (:func:`~aramvs.pipeline._infer_launch.launch_view`; on CUDA the next view is launched
    before this one's maps are waited for, so the device does not idle between views) and
    write its files (:func:`~aramvs.pipeline._infer_outputs.view_writes`: the previews side
    by side, the two maps last). With ``config.io_threads`` the next views are read ahead
    and the finished ones written behind on background threads, so the device does not wait
    on the disk.

    Args:
        scene_dir: an MVSNet-layout scene.
        model: an :class:`aramvs.model.ARAIMVSNet` (its config decides the planes, its
            ``backend`` attribute the kernels), or the classical baseline
            :class:`aramvs.eval.baselines.PlaneSweepMVS` (same outputs; images unpadded;
            only the "final" confidence).
        out_dir: output folder (created; existing results are kept and skipped).
        rank, world_size: shard of the views to process (torchrun).
        model_id: identifies the weights (e.g. the checkpoint's sha256). With the model and
            inference settings it is recorded in ``OUT/infer_config.json``; resuming into a
            folder made with other settings is refused instead of mixing results.
        timings: if given, filled with where the wall time went, in seconds: ``setup``
            (opening the scene, the output folder, moving the model; of it ``setup_scene``,
            the scene and the folder, and ``setup_model``, the model moved to the device,
            which on CUDA starts the device's context), ``read_wait`` (the
            loop waiting for the next item; the reading itself without I/O threads),
            ``network`` (the host's time in the network: queueing the views' passes and
            waiting for their maps, of it ``device_wait`` the waiting), ``device_idle`` (on
            CUDA the device's time between one view's last map copy and the next view's start:
            where the host was late in queueing it; 0 on the CPU), ``network_device``
            (the sum of the views' network seconds; on CUDA the device's time, which
            overlaps the host's other work), ``write_wait`` (blocked on the writers'
            full queue; the writing itself without I/O threads), ``drain`` (the writes left
            after the last view) and ``total``; the rest of ``total`` is the host's checks
            and bookkeeping between. With the feature cache also the counts
            ``features_computed`` and ``features_reused`` (views).
        on_view: if given, called as ``on_view(view, outputs, window)`` for every view
            inferred now (not those skipped as done), with the network's output dict (batch
            size 1, on the device) and the (rows, columns) slices of the image inside the
            padding: for measures beyond the written maps, taken from the one network pass
            (the scoreboard's P_numD and stage-2 range, :class:`aramvs.pipeline.evaluate.RangeStats`).

    Returns:
        One record per view of this shard: view, status ("done" | "skipped"), seconds (the
        network's: on CUDA the device's time between events around it), host_seconds (the
        host's time queueing it: on CUDA the first view's eager pass, the second's capture),
        peak_mb, size; on CUDA idle_before (the device's idle time before the view), with
        I/O threads read_wait (the loop's wait for the view's item).
    """
    t_start = time.perf_counter()
    device = torch.device(device)
    threads = config.io_threads if config.io_threads is not None else default_io_threads(device)
    # started first, so that the processes' start overlaps the set-up
    procs = _writer_processes(config, device, threads)
    try:
        return _run_scene(scene_dir, model, out_dir, config, device, rank, world_size, progress, model_id, timings,
                          on_view, threads, procs, t_start)
    finally:
        if procs is not None:
            procs.close()


def _run_scene(scene_dir, model, out_dir, config: InferConfig, device: torch.device, rank: int, world_size: int,
               progress: bool, model_id, timings, on_view, threads: int, procs, t_start: float) -> list[dict]:
    """:func:`infer_scene`'s work from ``t_start``, its I/O threads and writer processes (or
    None) chosen and started."""
    clock = {"read_wait": 0.0, "network": 0.0, "network_device": 0.0, "device_wait": 0.0, "device_idle": 0.0,
             "write_wait": 0.0, "drain": 0.0, "setup_writers": time.perf_counter() - t_start}
    out, scene_dir = Path(out_dir), Path(scene_dir)
    _check_method(model, config)
    # Warp's import and kernel loading overlap with opening the scene and the first reads.
    # Its Python and the loading of its library hold the interpreter lock for most of a second
    # on the GPU machines, which the main thread then waits for wherever it is: started after
    # the scene was opened, the wait moved to the model's move (bench/RESULTS.md, thirty-second session)
    # what the first view would load on first use (cuDNN, cuBLAS, torch's kernel modules) loads
    # meanwhile too, on a thread of its own, started first: its loading lets go of the lock
    if hasattr(model, "extract_features"):  # the network (the plane sweep uses no cuDNN)
        prime_libraries_async(device, config.amp)
    load_kernels_async(getattr(model, "backend", "torch"), device)
    ds = open_scene(scene_dir, out, config, multiple=getattr(model, "size_multiple", 64))
    scene = ds.scenes[0]
    _prepare_output(out, scene_dir, scene, model.config, config, model_id, rank)
    indices = _shard_views(ds, config.views, scene_dir, rank, world_size)
    records: dict[int, dict] = {}
    todo = []
    for i in indices:
        vid = ds.items[i][1]
        if _outputs_exist(out, vid):
            records[i] = {"view": vid, "status": "skipped"}
        else:
            todo.append(i)
    pin = device.type == "cuda"
    ds.pin_images = pin  # stacked straight into page-locked memory by the reading threads
    readers = min(threads, MAX_READERS)
    ds.image_reader.start_decoders(min(threads, MAX_DECODERS))
    # the first reads start before the model goes to the device (on CUDA with the context's
    # start), so the two overlap; the reading threads' camera check uses no parameter
    # the graph runner's feature pool (made at the first view): once it is, the reading threads
    # stack only the images its pass reads (an item's reference and its views new to the pool)
    pool = _feature_pool(model, ds, todo, config, device, on_view)
    reader = start_reader(ds, todo, pin, readers, model, needed=pool.images_needed if pool is not None else None)
    reader.start()
    t_model = time.perf_counter()
    clock["setup_scene"] = t_model - t_start
    try:
        # in one copy per dtype (each of Module.to's 408 copies waited for the interpreter
        # lock); on CUDA the first use of the device: its context starts here
        model = move_module(model, device).eval()
    except BaseException:
        reader.close()
        ds.image_reader.close()
        raise
    clock["setup_model"] = time.perf_counter() - t_model
    bar = _progress_bar(progress and rank == 0, len(indices), scene.name)
    if bar is not None and len(todo) < len(indices):
        bar.update(len(indices) - len(todo))
    log = open(out / ("infer_log.jsonl" if world_size == 1 else f"infer_log.rank{rank}.jsonl"), "a", encoding="utf-8")
    writer = Writer(threads, depth=_write_depth(threads, procs.processes if procs is not None else 0),
                    processes=procs)
    graphed = _graphed(model, config, device, on_view, pool)
    features = _feature_cache(model, ds, todo, config, device) if graphed is None else None
    guard = MemoryGuard(model, device, config.memory_fraction)
    clock["setup"] = time.perf_counter() - t_start
    lag = _views_in_flight(device)
    pending: list[tuple] = []  # the views launched and not yet finished (at most ``lag``)
    finished = None  # the view finished last (its device events: the device's idle time)

    def finish(i: int, item: dict, launched, computed, read_wait: float) -> None:
        """Wait for a launched view's maps, then hand its files to the writers."""
        nonlocal finished
        _, vid, srcs = ds.items[i]
        t_dev = time.perf_counter()
        secs = launched.wait()
        waited = time.perf_counter() - t_dev if device.type == "cuda" else 0.0  # the CPU's pass is done
        clock["device_wait"] += waited
        idle = launched.idle_since(finished)
        clock["device_idle"] += idle
        finished = launched
        clock["network"] += launched.host_seconds + waited
        clock["network_device"] += secs
        arrays = view_arrays(item, ds.plan(i), launched.maps, alloc=writer.arrays)
        if on_view is not None:
            on_view(vid, launched.outputs, ds.plan(i).valid_window)
        H, W = launched.maps["depth"].shape
        # the page-locked maps back to torch's cache now (kept: the events, for the next view)
        launched.outputs = launched.maps = None
        rec = {"view": vid, "status": "done", "seconds": secs, "host_seconds": round(launched.host_seconds, 5),
               "peak_mb": launched.peak_mb, "size": [W, H], "sources": list(srcs), "device": str(device)}
        if device.type == "cuda":
            rec["idle_before"] = round(idle, 5)
        if threads:
            rec["read_wait"] = round(read_wait, 5)
        if computed is not None:
            rec["features_computed"] = computed
        records[i] = rec
        t_submit = time.perf_counter()
        first, last = view_writes(out, vid, arrays, scene.views[vid].camera, config)
        writer.submit(vid, last, partial(log_record, log, rec), before=first, arrays=arrays)
        clock["write_wait"] += time.perf_counter() - t_submit
        if bar is not None:
            bar.update(1)
            bar.set_postfix(view=vid, s=f"{secs:.2f}")

    try:
        try:
            t_wait = time.perf_counter()
            for step, (i, item) in enumerate(reader):
                read_wait = time.perf_counter() - t_wait
                clock["read_wait"] += read_wait
                vid = ds.items[i][1]
                n, H, W = item_views(item), *item["images"].shape[-2:]
                if pool is not None and not pool.reads_enough(step, (n, *item["images"].shape[1:]),
                                                              item.get("images_read")):
                    # read ahead by the pool's plan before the first view made it otherwise
                    # (FeaturePool.replanned): read again, whole
                    item = load_item(ds, i, pin, model)
                try:
                    # once per shape; every view while the feature cache may have grown
                    guard.check(vid, H, W, n, again=features is not None)
                except ResourceError:
                    if features is None or not features.nbytes:
                        raise
                    features.clear()  # the held feature maps give way; the view itself must fit
                    features.capacity_bytes = 0
                    guard.check(vid, H, W, n, again=True)
                computed = features.computed if features is not None else None
                launched = launch_view(model, item, device, config.amp, vid, confidence=config.confidence,
                                       features=features, step=step, keep_outputs=on_view is not None,
                                       graphed=graphed)
                if features is not None:
                    computed = features.computed - computed
                pending.append((i, item, launched, computed, read_wait))
                while len(pending) > lag:
                    finish(*pending.pop(0))
                t_wait = time.perf_counter()
        finally:
            # the views still in flight, also when the next view's read, memory check or launch
            # failed: on CUDA they were queued ahead of the failure, and their files are written
            # before the error surfaces
            while pending:
                finish(*pending.pop(0))
        t_drain = time.perf_counter()
        writer.finish()
        clock["drain"] = time.perf_counter() - t_drain
        clock["total"] = time.perf_counter() - t_start
        if features is not None:
            clock["features_computed"], clock["features_reused"] = features.computed, features.reused
        if graphed is not None:
            clock["graph_replays"] = graphed.replays
            slots = graphed.pool.slots if graphed.pool is not None else None
            if slots is not None:
                clock["features_computed"], clock["features_reused"] = slots.computed, slots.reused
            if graphed.pool is not None and graphed.pool.disabled is not None:
                warnings.warn(f"infer: feature maps not reused across views: {graphed.pool.disabled}; raise "
                              f"--feature-cache-mib", RuntimeWarning, stacklevel=2)
            if graphed.failure is not None:
                warnings.warn(f"infer: the network's CUDA graph could not be captured ({graphed.failure}); "
                              f"the views ran without it", RuntimeWarning, stacklevel=2)
        if timings is not None:
            timings.update(clock)
    finally:
        if graphed is not None:
            graphed.close()
        reader.close()
        ds.image_reader.close()
        writer.close()
        log.close()
        if bar is not None:
            bar.close()
    return [records[i] for i in indices]


def _uses_graphs(model, config: InferConfig, device: torch.device, on_view) -> bool:
    """Whether the run's network goes through the CUDA-graph runner: on, CUDA, the network
    (not the plane sweep), and no ``on_view`` (it needs the eager pass)."""
    return bool(config.cuda_graphs and device.type == "cuda" and hasattr(model, "check_camera_values")
                and on_view is None)


def _feature_pool(model, ds, todo: list[int], config: InferConfig, device: torch.device, on_view):
    """The graph runner's feature pool for this run's items (:mod:`aramvs.pipeline._infer_pool`:
    the feature cache's budget), or None (no graph runner, or no budget)."""
    if not _uses_graphs(model, config, device, on_view):
        return None
    from aramvs.pipeline._infer_pool import FeaturePool

    budget = _feature_budget(model, config, device)
    if not budget:
        return None
    schedule = [ds.view_ids(i) for i in todo]
    pool = FeaturePool(model.extract_features, schedule, budget)
    if todo and hasattr(model, "feature_shapes"):
        # planned now from the maps' predicted size, so that the first view's reads ahead
        # stack only what their passes read (the pool, made at the first view, checks it)
        H, W = ds.plan(todo[0]).out_hw
        elem = 2 if config.amp == "bf16" else next(model.parameters()).element_size()
        per_image = sum(c * h * w for c, h, w in model.feature_shapes(H, W)) * elem
        pool.plan((3, H, W), per_image, max(len(v) for v in schedule))
    return pool


def _graphed(model, config: InferConfig, device: torch.device, on_view, pool):
    """The CUDA-graph runner of the network for this run (with ``pool``, :func:`_feature_pool`),
    or None (off, not CUDA, the plane sweep, or ``on_view`` in use)."""
    if not _uses_graphs(model, config, device, on_view):
        return None
    from aramvs.pipeline._infer_graph import GraphedNetwork

    return GraphedNetwork(model, config.amp, device, pool)


def _writer_processes(config: InferConfig, device: torch.device, threads: int):
    """The run's writer processes, started (:class:`aramvs.pipeline._infer_procs.WriterProcesses`),
    or None: off, or no I/O threads (everything in the calling thread)."""
    n = config.write_processes
    if not n or not threads:
        return None
    from aramvs.pipeline._infer_procs import WriterProcesses

    return WriterProcesses(n, views=_write_depth(threads, n))


def _write_depth(threads: int, processes: int) -> int:
    """Views the writers may have queued: twice the threads, or with writer processes as many
    as there are processes (each view's arrays wait in a shared-memory block meanwhile)."""
    return max(2, processes) if processes else 2 * threads


def _views_in_flight(device: torch.device) -> int:
    """Views launched ahead of the one whose maps the loop waits for: 1 on CUDA (the next
    view is queued before this one's maps are waited for, :mod:`aramvs.pipeline._infer_launch`),
    0 on the CPU (the network has finished when its call returns). Two on CUDA, so that a
    whole view stays queued while the loop's thread is late, measured no faster end to end
    (16 alternating pairs on an H200 and two H100s; the device still idled 0.11-0.37 s between
    views: bench/RESULTS.md, thirty-sixth session)."""
    return 1 if device.type == "cuda" else 0


def _feature_cache(model, ds, todo: list[int], config: InferConfig, device: torch.device) -> FeatureCache | None:
    """The feature cache of this run's items (None: off, or a method without features)."""
    budget = _feature_budget(model, config, device)
    return FeatureCache(model.extract_features, [ds.view_ids(i) for i in todo], budget) if budget else None


def _feature_budget(model, config: InferConfig, device: torch.device) -> int:
    """Bytes the feature cache (or the graph runner's feature pool) may hold: 0 when it is off
    or the method has no feature network (the plane sweep)."""
    mib = config.feature_cache_mib if config.feature_cache_mib is not None else default_feature_cache_mib(device)
    return mib << 20 if mib and hasattr(model, "extract_features") else 0


def default_feature_cache_mib(device: torch.device) -> int:
    """The feature cache of :func:`infer_scene` when ``InferConfig.feature_cache_mib`` is None:
    1024 MiB.

    CPU: the feature network is a real share of a view (14 %) and the maps come out the same
    numbers either way; 1 + 2 views at 640x512 ran 5 % faster a view, 1 + 4 13 % (bench/RESULTS.md).
    CUDA: with CUDA graphs the budget is the graph runner's feature pool
    (:mod:`aramvs.pipeline._infer_pool`). At the DTU setting (1280x960, 1 + 6) it computed 49
    images' maps for the 49 views instead of 343 and cut the device's time a warm view by a
    quarter (H100 41 to 31-38 ms, H200 37.4 to 29 ms; 58.5 to 39-44 ms at 1600x1216, where the
    whole command ran 110 against 120 ms a view); the peak grew from 1544 to 2536 MiB
    (bench/RESULTS.md, thirty-third session). Without graphs the budget is the eager cache,
    which an H100 ran as fast as the graphs without the pool (96 against 93-103 ms a view).
    The 16-bit convolutions of one image and of seven can round differently (a tenth of the
    pixels moved by more than one depth interval at 1280, none at 1600), as TF32 against
    float32 does; both agree with float32 equally (77.7 % within one interval).
    """
    return 1024


def _check_method(model, config: InferConfig) -> None:
    from aramvs.eval.baselines import PlaneSweepMVS

    if isinstance(model, PlaneSweepMVS) and config.confidence != "final":
        raise ConfigError(f"infer: the plane sweep has one confidence only; confidence must be 'final', "
                          f"got {config.confidence!r}")
    if isinstance(model, PlaneSweepMVS) and config.amp != "off":
        raise ConfigError("infer: --amp applies to the network only, not to the plane sweep")


def _prepare_output(out: Path, scene_dir: Path, scene, mcfg, config: InferConfig, model_id, rank: int) -> None:
    """Folders, the settings fingerprint (refusing another run's folder) and pair.txt."""
    from aramvs.data.pairs import write_pairs

    out.mkdir(parents=True, exist_ok=True)
    _check_fingerprint(out, {
        "scene": str(scene_dir.resolve()), "model_id": model_id,
        "model_config": mcfg.to_dict(),
        "infer": {"num_src": config.num_src, "max_size": config.max_size, "confidence": config.confidence,
                  "amp": config.amp},
    }, rank)
    for sub in ("depth_est", "confidence", "cams", "images"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    if rank == 0 and not (out / "pair.txt").is_file():
        write_pairs(out / "pair.txt", scene.pairs)


def _shard_views(ds, views, scene_dir: Path, rank: int, world_size: int) -> list[int]:
    """Dataset indices of the wanted reference views that fall to this rank."""
    wanted = range(len(ds))
    if views is not None:
        known = {vid: i for i, (_, vid, _) in enumerate(ds.items)}
        missing = [v for v in views if v not in known]
        if missing:
            raise ConfigError(f"infer: views {missing} are not references of {scene_dir} (known: 0..{max(known)})")
        wanted = [known[v] for v in views]
    return [i for k, i in enumerate(wanted) if k % world_size == rank]


def _progress_bar(show: bool, total: int, name: str):
    if not show:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=f"infer {name}", unit="view", dynamic_ncols=True)


def default_io_threads(device: torch.device, cpu_count: int | None = None) -> int:
    """Writer threads of :func:`infer_scene` when ``InferConfig.io_threads`` is None.

    CUDA: all the machine's cores but two, at least 2 and at most 14 (the readers stay at
    most :data:`MAX_READERS`). Writing a 1280x960 view (two PFMs, three PNGs, the camera)
    takes ~300 ms of one core on the GPU machines (bench/RESULTS.md), and with the network
    replayed from a CUDA graph (35 ms a view on an H200) the writers set the pace: on a
    16-core H200 machine eight writers left the loop waiting 0.8-1.7 s for them over
    dtu_scan24's 49 views, fourteen 0.05-0.08 s (134-190 against 159-215 ms a view, four
    alternating pairs on two machines). Earlier, without the graph, four left it waiting
    1.9-2.1 s where eight waited 0.01-0.02 s. CPU: 0 (the network uses every core).
    """
    if device.type != "cuda":
        return 0
    n = cpu_count if cpu_count is not None else (os.cpu_count() or 2)
    return max(2, min(14, n - 2))


def summary_table(records: list[dict]) -> str:
    """A small text table: per-view seconds and peak memory, and the totals."""
    done = [r for r in records if r["status"] == "done"]
    lines = ["| view | size | sources | seconds | peak MiB |", "|---|---|---|---|---|"]
    for r in done:
        pk = "-" if r.get("peak_mb") is None else f"{r['peak_mb']:.0f}"
        lines.append(f"| {r['view']} | {r['size'][0]}x{r['size'][1]} | {len(r['sources'])} | {r['seconds']:.2f} | {pk} |")
    skipped = sum(r["status"] == "skipped" for r in records)
    if done:
        t = np.array([r["seconds"] for r in done])
        lines.append(f"| all {len(done)} | | | mean {t.mean():.2f}, total {t.sum():.1f} | |")
    if skipped:
        lines.append(f"({skipped} views already done, skipped)")
    return "\n".join(lines)
