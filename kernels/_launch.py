"""Device, stream and dtype plumbing shared by every Warp launch.

* Warp is initialised once, quietly, on first use.
* Tensors cross as zero-copy views (``wp.from_torch`` on a detached, contiguous tensor: a
  view of a tensor that requires grad would otherwise create ``.grad`` as a side effect), as
  Warp's low-level array descriptors (``return_ctype=True``), not ``wp.array`` objects.
* Every kernel launched here has its concrete overloads declared per tensor dtype
  (:func:`declare`) when its module is imported; :func:`launch` picks the one of ``like``'s
  dtype. Warp then neither infers a generic kernel's signature from the arguments nor builds
  ``wp.array`` objects at each call: one launch of a small kernel with seven arrays cost
  414 us with a generic kernel and ``wp.array`` views on the 2-core CPU, 66 us this way (on
  an H200 machine's host 156 against 54 us; bench/launch_overhead.py, bench/RESULTS.md),
  and the small ops' backward passes are mostly such host time.
  Warp's descriptor keeps a reference to its (detached) tensor, so the memory stays
  alive while the descriptor is held.
* CUDA launches go on torch's current stream so that torch and Warp work never race.
* Warp's CPU backend runs a launch on one thread; :func:`run_tiles` runs independent tiles
  of one job from a small thread pool (ctypes releases the GIL during a launch), so both
  cores of a 2-core machine work. :func:`plan_tiles` is the one place that decides how a job
  is cut; callers that keep per-tile buffers size them from its answer.
* A kernel's module is loaded (compiled, or read from the kernel cache) once per device,
  under a lock, before its first launch (:func:`preload`): tiles launched from several
  threads never load a module concurrently.
"""
from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Sequence

import torch

_lock = threading.Lock()
_load_lock = threading.Lock()
_loaded: set[tuple[int, str]] = set()
_wp = None
_overloads: dict[tuple[int, torch.dtype], object] = {}
_streams: dict[tuple[int, int], object] = {}
_pool: ThreadPoolExecutor | None = None
_pool_size = 0


def warp():
    """The initialised ``warp`` module (imported and initialised on first call)."""
    global _wp
    if _wp is None:
        with _lock:
            if _wp is None:
                import warp as wp

                wp.config.log_level = wp.LOG_WARNING
                if hasattr(wp.config, "quiet"):
                    wp.config.quiet = True
                if torch.cuda.is_available():
                    wp.init()
                else:
                    # without a GPU, Warp's native init prints a "could not load the CUDA
                    # driver" warning to the process's stderr: expected on CPU machines,
                    # so it is muted (Python-level errors still raise)
                    _init_muting_native_stderr(wp)
                _wp = wp
    return _wp


def _init_muting_native_stderr(wp) -> None:
    import sys

    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):
        wp.init()
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        wp.init()
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


def available(device: torch.device | str = "cpu") -> bool:
    """Whether Warp can run on ``device`` here (installed, and the device known to Warp)."""
    try:
        wp = warp()
    except Exception:
        return False
    dev = torch.device(device)
    try:
        if dev.type == "cuda":
            return wp.is_cuda_available()
        return dev.type == "cpu" and wp.is_cpu_available()
    except Exception:
        return False


def wp_device(t: torch.Tensor) -> str:
    """Warp device name for a tensor's device ("cpu" or "cuda:N")."""
    return wp_device_name(t.device)


def wp_device_name(device: torch.device) -> str:
    """Warp device name of a torch device ("cpu" or "cuda:N"; "cuda" is the calling thread's
    current device)."""
    if device.type == "cuda":
        idx = device.index if device.index is not None else torch.cuda.current_device()
        return f"cuda:{idx}"
    return "cpu"


def _float_pairs():
    wp = warp()
    return ((torch.float32, wp.float32), (torch.float64, wp.float64), (torch.bfloat16, wp.bfloat16),
            (torch.float16, wp.float16))


def wp_dtype(dtype: torch.dtype):
    """The Warp scalar type of a torch float dtype."""
    return dict(_float_pairs())[dtype]


def torch_dtype(dtype) -> torch.dtype:
    """The torch dtype of a Warp scalar type (float16, bfloat16, float32, float64)."""
    return {w: t for t, w in _float_pairs()}[dtype]


def declare(kernel, dtype, arg_types: dict):
    """Declare ``kernel``'s concrete overload with ``arg_types`` (``wp.overload``) as the one
    :func:`launch` uses when its ``like`` tensor has the Warp scalar type ``dtype``."""
    ovl = warp().overload(kernel, arg_types)
    _overloads[(id(kernel), torch_dtype(dtype))] = ovl
    return ovl


def overload(kernel, dtype: torch.dtype):
    """The overload of ``kernel`` declared for tensors of ``dtype`` (:func:`declare`)."""
    ovl = _overloads.get((id(kernel), dtype))
    if ovl is None:
        raise TypeError(f"kernel {kernel.key} has no overload for {dtype} tensors")
    return ovl


def scalar(value: float, dtype: torch.dtype):
    """A Warp scalar of the float type matching ``dtype``."""
    return wp_dtype(dtype)(value)


def view(t: torch.Tensor | None, shape: Sequence[int] | None = None, dtype=None, strided: bool = False):
    """Zero-copy Warp array descriptor of a contiguous tensor (optionally reshaped, <= 4
    dims; ``dtype``: a Warp element type such as a vector, else the tensor's own;
    ``strided``: any strides allowed, for a kernel that writes a permuted layout), for
    :func:`launch`; it holds a reference to ``t``'s storage."""
    if t is None:
        return None
    wp = warp()
    t = t.detach()
    contiguous = t.is_contiguous()
    if not (strided or contiguous):
        raise ValueError("internal: Warp views need contiguous tensors")
    if dtype is None and contiguous:
        return _contiguous_descriptor(t, tuple(t.shape) if shape is None else tuple(shape))
    if shape is not None:
        t = t.reshape(*shape)
    return wp.from_torch(t, dtype=dtype, requires_grad=False, return_ctype=True)


def _contiguous_descriptor(t: torch.Tensor, shape: tuple):
    """The descriptor ``wp.from_torch(t.reshape(shape), return_ctype=True)`` gives, built
    directly, in about half its host time (2.1 against 3.9 us on the 2-core CPU; the small
    ops' backward passes make eight a call)."""
    numel = 1
    for n in shape:
        numel *= n
    if numel != t.numel():
        raise ValueError(f"internal: a view of {tuple(t.shape)} as {shape}")
    strides = [t.element_size()] * len(shape)
    for i in range(len(shape) - 2, -1, -1):
        strides[i] = strides[i + 1] * max(shape[i + 1], 1)  # torch's contiguous strides
    desc = _array_t()(t.data_ptr(), 0, len(shape), shape, strides)
    desc._ref = t  # keeps the memory alive (a detached tensor: no autograd graph held)
    return desc


def _array_t():
    """Warp's array descriptor type."""
    global _ARRAY_T
    if _ARRAY_T is None:
        import warp._src.types as wpt

        _ARRAY_T = wpt.array_t
    return _ARRAY_T


_ARRAY_T = None


def stream(t: torch.Tensor):
    """Warp stream wrapping torch's current stream on ``t``'s CUDA device (None on CPU);
    one Warp object per torch stream, made on first use."""
    if t.device.type != "cuda":
        return None
    ts = torch.cuda.current_stream(t.device)
    key = (ts.device_index, ts.cuda_stream)
    ws = _streams.get(key)
    if ws is None:
        ws = _streams.setdefault(key, warp().stream_from_torch(ts))
    return ws


def preload(kernel, device: str) -> None:
    """Load ``kernel``'s module (all its kernels and overloads) on ``device`` once, under a lock.

    Module loading is serialised here whatever Warp's own locking; later calls cost one set
    lookup.
    """
    key = (id(kernel.module), device)
    if key in _loaded:
        return
    wp = warp()
    with _load_lock:
        if key not in _loaded:
            wp.load_module(kernel.module, device=device)
            _loaded.add(key)


def launch(kernel, dim, inputs, like: torch.Tensor, outputs=()):
    """Launch ``kernel``'s overload for ``like``'s dtype (:func:`declare`) on ``like``'s
    device, on torch's current stream there (its module loaded first by :func:`preload`).
    Arrays are :func:`view` descriptors."""
    wp = warp()
    device = wp_device(like)
    preload(kernel, device)
    wp.launch(overload(kernel, like.dtype), dim=dim, inputs=list(inputs), outputs=list(outputs), device=device,
              stream=stream(like))


def cpu_threads() -> int:
    """Worker threads for CPU tiles: the runtime configuration's ``cpu_threads``
    (``ARAMVS_CPU_THREADS``), else torch's intra-op thread count."""
    from aramvs.runtime import runtime

    n = runtime().cpu_threads
    return max(1, n if n is not None else torch.get_num_threads())


def plan_tiles(total: int, like: torch.Tensor, min_tile: int = 1) -> list[tuple[int, int]]:
    """Contiguous tiles ``[(start, stop), ...]`` that cover ``[0, total)``, in order.

    One tile on CUDA or with one CPU thread; on the CPU up to :func:`cpu_threads` tiles of at
    least ``min_tile`` items each (at most ``total`` tiles, none empty when ``total`` > 0).
    """
    n = 1 if like.device.type != "cpu" else min(cpu_threads(), max(1, total // max(1, min_tile)))
    n = max(1, min(n, total))
    bounds = [round(i * total / n) for i in range(n + 1)]
    return [(bounds[i], bounds[i + 1]) for i in range(n)]


def run_planned(fn: Callable[[int, int, int], None], tiles: Sequence[tuple[int, int]]) -> None:
    """Run ``fn(tile_index, start, stop)`` for each of ``tiles`` (from :func:`plan_tiles`).

    One tile is a plain call; several run from the thread pool and must write disjoint
    outputs (or per-tile partial buffers sized from the same ``tiles``). The first error is
    raised after all finished.
    """
    if len(tiles) == 1:
        fn(0, *tiles[0])
        return
    pool = _get_pool(len(tiles))
    futures = [pool.submit(fn, i, lo, hi) for i, (lo, hi) in enumerate(tiles)]
    for f in futures:
        f.result()


def run_tiles(fn: Callable[[int, int, int], None], total: int, like: torch.Tensor, min_tile: int = 1) -> int:
    """:func:`run_planned` over ``plan_tiles(total, like, min_tile)``; returns the tile count.

    For jobs without per-tile buffers. A job that sizes buffers per tile plans once with
    :func:`plan_tiles` and runs exactly that plan with :func:`run_planned`.
    """
    tiles = plan_tiles(total, like, min_tile)
    run_planned(fn, tiles)
    return len(tiles)


def _get_pool(n: int) -> ThreadPoolExecutor:
    """A pool with at least ``n`` workers. Pools are only ever added, never shut down while a
    caller may still submit to them (a larger request makes a new, larger pool)."""
    global _pool, _pool_size
    with _lock:
        if _pool is None or _pool_size < n:
            _pool = ThreadPoolExecutor(max_workers=n, thread_name_prefix="aramvs-warp")
            _pool_size = n
        return _pool


def _reset_pool_in_child() -> None:
    """A forked child (e.g. a DataLoader worker) has none of the parent's pool threads (and
    its locks may have been copied while held)."""
    global _pool, _pool_size, _lock, _load_lock
    _pool, _pool_size, _lock, _load_lock = None, 0, threading.Lock(), threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_reset_pool_in_child)
