"""Writer processes for :func:`aramvs.pipeline.infer.infer_scene`: a view's files written off
the loop's interpreter lock.

A view's files (two colour maps, three PNGs, two PFMs, its camera) cost about 237 ms of one
core at 1280x960. On CUDA fourteen writer threads kept up with the device, but the loop's
thread shares the interpreter lock with them: every torch call it makes to queue a view waits
for the lock on its way back. With four I/O threads instead of fourteen a replay's host
queueing fell from 12-23 to 2 ms and the device ran a view every 27.5 ms, but the writes fell
behind (bench/RESULTS.md, thirty-third session, call 5). Processes of their own do the same
jobs (:func:`aramvs.pipeline._infer_outputs.view_writes`) with locks of their own.

Opt-in (``InferConfig.write_processes``, ``aramvs infer --write-processes N``). Measured on three
16-core H100 machines (bench/RESULTS.md, thirty-fourth session): with twelve processes a
replay's host queueing was 2-6 ms against 10-26 ms with the threads and the loop ran at the
device's pace, but the whole command was no faster (74-75 against 76-80 ms a view on a fast
host, 98-109 against 98-104 and 131-138 against 121-141 on slower ones): the processes' start
and the reading threads then share the cores, and the reads became the wait.

A view's arrays travel in shared memory: the loop copies them (cut to the valid window) into
one block (:class:`SharedBlocks`), and each job gets the block's name and layout
(:class:`SharedArrays` pickles as those), not the bytes, which a pipe would hand over in small
pieces, each one a wait for the lock. A block is used again once its view's files are
written. Where shared memory runs short, the view's arrays go pickled instead.

The processes are not forked from the loop's process (it holds a CUDA context and threads, which
``fork`` does not copy safely). Where the platform has it, a fork server (one fresh interpreter
that imports numpy, OpenCV and the writing modules once, :data:`PRELOAD`) forks them; else each
is spawned and imports those itself. Twelve spawned processes importing them at the top of the
run slowed its set-up by 0.3-0.5 s on a 16-core H100 machine (bench/RESULTS.md, thirty-fourth
session). They start from a thread of their own, so the set-up does not wait for them. They
ignore SIGINT: on Ctrl-C the loop's process stops them after the views in flight are written,
as it does its threads.
"""
from __future__ import annotations

import math
import multiprocessing
import os
import signal
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from multiprocessing.shared_memory import SharedMemory
from typing import Iterator, Mapping

import numpy as np

# each array of a block starts on this boundary
ALIGN = 64
# free space shared memory keeps beyond the blocks (its file system, /dev/shm on Linux, is
# often small in containers)
SHM_RESERVE = 64 << 20
SHM_DIR = "/dev/shm"
# what the fork server imports once for every writer process it forks
PRELOAD = ("numpy", "cv2", "aramvs.data.cams", "aramvs.data.pfm", "aramvs.viz.colormap",
           "aramvs.pipeline._infer_outputs", "aramvs.pipeline._infer_procs")


class SharedArrays(Mapping):
    """Named numpy arrays in one shared-memory block (``small`` ones held as they are).

    Pickled, it is the block's name and the arrays' layout: unpickled in a writer process it
    maps the block (once per process and block, :func:`_attach`) and gives the same arrays.
    """

    def __init__(self, block: SharedMemory, layout: dict[str, tuple[int, tuple, str]], small: dict):
        self._block, self._layout, self._small = block, layout, dict(small)

    @property
    def block(self) -> SharedMemory:
        return self._block

    def __getitem__(self, key: str) -> np.ndarray:
        if key in self._small:
            return self._small[key]
        offset, shape, dtype = self._layout[key]
        return np.ndarray(shape, dtype=np.dtype(dtype), buffer=self._block.buf, offset=offset)

    def __iter__(self) -> Iterator[str]:
        yield from self._small
        yield from self._layout

    def __len__(self) -> int:
        return len(self._small) + len(self._layout)

    def __reduce__(self):
        return _attach, (self._block.name, self._layout, self._small)


# blocks this process has mapped, by name (a writer process keeps them while it lives: the loop
# reuses its blocks, so these are a few)
_ATTACHED: dict[str, SharedMemory] = {}


def _attach(name: str, layout: dict, small: dict) -> SharedArrays:
    block = _ATTACHED.get(name)
    if block is None:
        block = _ATTACHED[name] = SharedMemory(name=name)
    return SharedArrays(block, layout, small)


def _layout(shapes: Mapping[str, tuple[tuple, np.dtype]]) -> tuple[dict[str, tuple[int, tuple, str]], int]:
    """Offsets of ``shapes``' arrays in one block, each on :data:`ALIGN`; and the bytes it needs."""
    layout, offset = {}, 0
    for key, (shape, dtype) in shapes.items():
        dt = np.dtype(dtype)
        layout[key] = (offset, tuple(int(n) for n in shape), dt.str)
        offset += -(-math.prod(shape) * dt.itemsize // ALIGN) * ALIGN
    return layout, max(offset, ALIGN)


def shared_memory_free(path: str = SHM_DIR) -> int | None:
    """Free bytes of the shared-memory file system (None where it cannot be told)."""
    try:
        st = os.statvfs(path)
    except (AttributeError, OSError):
        return None
    return st.f_bavail * st.f_frsize


class SharedBlocks:
    """The loop's shared-memory blocks, made on demand and used again once released.

    Args:
        limit_bytes: the most the blocks may hold together (also bounded by the free space of
            the shared-memory file system, less :data:`SHM_RESERVE`).
    """

    def __init__(self, limit_bytes: int):
        self.limit_bytes = int(limit_bytes)
        self._free: list[SharedMemory] = []
        self._all: list[SharedMemory] = []
        self.fallbacks = 0  # views whose arrays could not get a block (they went pickled)

    @property
    def nbytes(self) -> int:
        return sum(b.size for b in self._all)

    def arrays(self, shapes: Mapping[str, tuple[tuple, np.dtype]], small: Mapping) -> SharedArrays | None:
        """Writable arrays of ``shapes`` in a free block (or a new one) with ``small`` beside
        them; None where no block can be had (the limit, or shared memory full)."""
        layout, need = _layout(shapes)
        for k, block in enumerate(self._free):
            if block.size >= need:
                return SharedArrays(self._free.pop(k), layout, small)
        free = shared_memory_free()
        if self.nbytes + need > self.limit_bytes or (free is not None and free - need < SHM_RESERVE):
            self.fallbacks += 1
            return None
        try:
            block = SharedMemory(create=True, size=need)
        except OSError:
            self.fallbacks += 1
            return None
        self._all.append(block)
        return SharedArrays(block, layout, small)

    def release(self, arrays) -> None:
        """``arrays``' block is free again (its view's files are written); others are ignored."""
        if isinstance(arrays, SharedArrays) and any(arrays.block is b for b in self._all) \
                and not any(arrays.block is b for b in self._free):
            self._free.append(arrays.block)

    def close(self) -> None:
        """Remove every block (after the processes reading them have stopped)."""
        for block in self._all:
            try:
                block.close()
            except BufferError:  # an array of it is still referenced: the mapping goes with it
                pass
            try:
                block.unlink()
            except FileNotFoundError:
                pass
        self._all.clear()
        self._free.clear()


def _init_worker() -> None:
    """A writer process's start: SIGINT ignored (the loop's process decides), OpenCV on one
    thread (the processes are the parallelism), the writing modules imported."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import cv2

    cv2.setNumThreads(1)
    from aramvs.data import cams, pfm  # noqa: F401 - imported once, before the first job
    from aramvs.viz import colormap  # noqa: F401


def _ready() -> int:
    return os.getpid()


def start_context():
    """The processes' start method: the fork server where the platform has one (its modules
    preloaded, :data:`PRELOAD`; a fork server already running is used as it is), else spawn."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(list(PRELOAD))
        return ctx
    return multiprocessing.get_context("spawn")


class WriterProcesses:
    """``processes`` writer processes (started now, from a thread of their own) and the
    shared-memory blocks of the views they write.

    Args:
        processes: how many (>= 1).
        views: views whose arrays may wait in blocks at once (the writers' queue depth and
            one more); the blocks are sized at the first view (:class:`SharedBlocks`).
        context: the multiprocessing context (default :func:`start_context`).
    """

    def __init__(self, processes: int, views: int, context=None):
        if processes < 1:
            raise ValueError(f"processes must be >= 1, got {processes}")
        self.processes = int(processes)
        self.views = max(1, int(views))
        self.executor = ProcessPoolExecutor(self.processes, mp_context=context or start_context(),
                                            initializer=_init_worker)
        self.blocks: SharedBlocks | None = None
        self._closed = False
        # a task each, so that every process starts now (the pool starts them on demand, each
        # submit waiting for its process's start)
        self.started: list[Future] = []
        self._starter = threading.Thread(target=self._start_all, name="aramvs-writer-start", daemon=True)
        self._starter.start()

    def _start_all(self) -> None:
        try:
            for _ in range(self.processes):
                self.started.append(self.executor.submit(_ready))
        except RuntimeError:  # closed meanwhile
            pass

    def ready(self, timeout: float | None = None) -> list[int]:
        """Wait until every process has started; their pids."""
        self._starter.join(timeout)
        return [f.result(timeout) for f in self.started]

    def arrays(self, shapes: Mapping[str, tuple[tuple, np.dtype]], small: Mapping) -> SharedArrays | None:
        """A view's arrays in shared memory (:meth:`SharedBlocks.arrays`); the blocks' limit is
        set from the first view's size."""
        if self.blocks is None:
            _, need = _layout(shapes)
            self.blocks = SharedBlocks(need * (self.views + 1))
        return self.blocks.arrays(shapes, small)

    def release(self, arrays) -> None:
        if self.blocks is not None:
            self.blocks.release(arrays)

    def close(self, wait: bool = False) -> None:
        """Stop the processes, then remove the blocks. The jobs queued still run; the writers'
        owner has waited for them (:meth:`aramvs.pipeline._infer_io.Writer.finish` or
        ``close``), so the processes are idle and only their exit is left, which is not
        waited for unless ``wait`` (on the 2-core CPU twelve took 0.8 s to exit)."""
        if self._closed:
            return
        self._closed = True
        self._starter.join()
        self.executor.shutdown(wait=wait)
        if self.blocks is not None:
            self.blocks.close()
