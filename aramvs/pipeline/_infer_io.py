"""Reading and writing overlapped with the network in :func:`aramvs.pipeline.infer.infer_scene`.

While the network works on one view, background threads read (decode, resize, pad and, for
CUDA, pin) the next views' images, and a small pool of threads writes the finished
views' files (PFM, PNG previews, cams, images). OpenCV's decoding / encoding and the file
writes release the GIL, so the threads run beside the network. Both queues are bounded, so
at most ``depth`` items wait in memory at either end.

Errors keep their meaning: an error reading view k surfaces when the loop reaches view k
(as it would without the threads); an error writing a view surfaces at the next view or at
the end, names the view, and every view written before it is complete on disk. Nothing is
left running when the loop ends or fails.
"""
from __future__ import annotations

import threading
from collections import OrderedDict, deque
from concurrent.futures import BrokenExecutor, Future, ThreadPoolExecutor
from functools import partial
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np

from aramvs.errors import AramvsError


class ImageCache:
    """``read(path)`` keeping the last ``capacity`` images (least recently used out).

    The references of a scene share most of their images (a view is the source of its
    neighbours), so inference through the cache decodes each image about once instead of
    once per reference using it. Thread-safe: an image another thread is reading is waited
    for, not read twice; the arrays returned are shared and read-only. With decoder threads
    (:meth:`start_decoders`), :meth:`prefetch` decodes a reference's images side by side
    instead of one after the other in the thread that loads the reference: the first view
    waits for one decode, not for seven.
    """

    def __init__(self, read: Callable[[Path], np.ndarray], capacity: int):
        self._read = read
        self.capacity = max(1, int(capacity))
        self._lock = threading.Lock()
        self._images: OrderedDict[str, np.ndarray] = OrderedDict()
        self._reading: dict[str, Future] = {}
        self.hits = self.misses = 0
        self._pool: ThreadPoolExecutor | None = None

    def start_decoders(self, threads: int) -> None:
        """Let :meth:`prefetch` decode on ``threads`` threads of the cache's own (0: never)."""
        self.close()
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix="aramvs-decode") if threads > 0 else None

    def prefetch(self, paths: Iterable[Path]) -> None:
        """Start reading those of ``paths`` not cached or being read, in order, on the
        decoder threads (:meth:`start_decoders`; nothing without them). A later call for one
        of them waits for that read; a failed read is not reported here: the later call
        reads the file again and raises its error."""
        if self._pool is None:
            return
        for path in paths:
            key = str(path)
            with self._lock:
                if key in self._images or key in self._reading:
                    continue
            self._pool.submit(self._read_quietly, path)

    def _read_quietly(self, path: Path) -> None:
        try:
            self(path)
        except BaseException:  # noqa: BLE001 - raised again where the image is used
            pass

    def close(self) -> None:
        """Stop the decoder threads (waits for the reads in flight)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __call__(self, path: Path) -> np.ndarray:
        key = str(path)
        with self._lock:
            if key in self._images:
                self._images.move_to_end(key)
                self.hits += 1
                return self._images[key]
            pending = self._reading.get(key)
            if pending is None:
                self._reading[key] = mine = Future()
            else:
                self.hits += 1
        if pending is not None:
            return pending.result()  # read by another thread (its error too)
        try:
            img = self._read(path)  # outside the lock: other threads read other images
            img.setflags(write=False)
        except BaseException as e:
            with self._lock:
                del self._reading[key]
            mine.set_exception(e)
            raise
        with self._lock:
            self.misses += 1
            del self._reading[key]
            self._images[key] = img
            self._images.move_to_end(key)
            while len(self._images) > self.capacity:
                self._images.popitem(last=False)
        mine.set_result(img)
        return img


class Prefetcher:
    """Yields ``(index, load(index))`` for ``indices`` in order, loading up to ``depth`` ahead.

    Args:
        load: reads one item (called on background threads when ``depth > 0``).
        indices: the items wanted, in order.
        depth: items loaded ahead of the one in use (0: each loaded when it is reached, in
            the calling thread).
        workers: threads loading items at once (when ``depth > 0``; at most ``depth + 1``
            are useful). One thread decoding the new images of each reference could not
            keep up with the network on a GPU.

    All ``depth + 1`` reads start at once. Reading the first item alone first (on the 2-core
    CPU 0.18 s until it is there, against 2.29 s beside eight others), then the rest at once
    or one more per item taken, was tried and removed: the loop waited less for the first
    item, but the reads then shared the cores and the interpreter lock with the first view,
    and the whole command was no faster (bench/RESULTS.md, thirty-fourth session, calls 5 and 6).
    Again in the thirty-seventh session, with the rest started once the first item was read, or
    one item at a time until the first or the second view was launched: the first view
    started 0.5 s sooner, but it (or the captured second, or the waits for the next reads)
    took that much longer, and the command was as fast or slower (12 runs on an H200, 12 on an
    H100).
    """

    def __init__(self, load: Callable[[int], dict], indices: Iterable[int], depth: int, workers: int = 1):
        self._load = load
        self._todo = deque(indices)
        self._depth = int(depth)
        n = max(1, min(int(workers), self._depth + 1))
        self._pool = ThreadPoolExecutor(n, thread_name_prefix="aramvs-read") if self._depth > 0 else None
        self._ahead: deque[tuple[int, Future]] = deque()

    def start(self) -> None:
        """Start the first reads now, before the iteration asks for them (to overlap them
        with other work of the calling thread); nothing without background threads."""
        if self._pool is not None:
            self._fill()

    def _fill(self) -> None:
        while self._todo and len(self._ahead) < self._depth + 1:
            i = self._todo.popleft()
            self._ahead.append((i, self._pool.submit(self._load, i)))

    def __iter__(self) -> Iterator[tuple[int, dict]]:
        if self._pool is None:
            while self._todo:
                i = self._todo.popleft()
                yield i, self._load(i)
            return
        while self._todo or self._ahead:
            self._fill()
            i, fut = self._ahead.popleft()
            yield i, fut.result()  # a read error is raised here, at its own view

    def close(self) -> None:
        """Drop what was loaded ahead and stop the thread (waits for the read in flight)."""
        self._todo.clear()
        for _, fut in self._ahead:
            fut.cancel()
        self._ahead.clear()
        if self._pool is not None:
            self._pool.shutdown(wait=True)


class WriteError(AramvsError, OSError):
    """Writing a view's files failed (disk full, no permission ...); ``view`` names it, the
    cause (which names the file) is chained."""

    def __init__(self, view: int, cause: BaseException):
        self.view = view
        super().__init__(f"view {view}: writing its outputs failed: {cause}")


class Writer:
    """Runs write jobs on ``threads`` background threads, at most ``depth`` views waiting.

    ``submit(view, job, done, before=())`` queues ``job()``, after the jobs of ``before``,
    which run side by side (a view's previews, say, before the maps that mark it done: the
    last view's files are then written on several threads, not one after the other on
    one); ``job`` does not run if one of them fails. ``done()`` runs in the calling thread
    once the view's jobs have finished (in submission order), e.g. to log the view.
    ``threads = 0`` runs each view's jobs at once in the calling thread, in order.

    With ``processes`` (:class:`aramvs.pipeline._infer_procs.WriterProcesses`) the jobs run in
    those processes instead of threads (they must then be picklable); the ``arrays`` a view's
    jobs read (:meth:`arrays`) are handed back to it once they are done. The processes stay
    the caller's to close.
    """

    def __init__(self, threads: int, depth: int, processes=None):
        self._procs = processes
        if processes is not None:
            self._pool = processes.executor
        else:
            self._pool = ThreadPoolExecutor(threads, thread_name_prefix="aramvs-write") if threads > 0 else None
        self._depth = max(1, int(depth))
        self._pending: deque[tuple[int, Future, Callable[[], None]]] = deque()

    def arrays(self, shapes, small):
        """Writable arrays for a view's jobs to read (``alloc`` of
        :func:`aramvs.pipeline._infer_outputs.view_arrays`): in the processes' shared memory,
        or None (new arrays) without processes or where none is left."""
        return self._procs.arrays(shapes, small) if self._procs is not None else None

    def submit(self, view: int, job: Callable[[], None], done: Callable[[], None],
               before: tuple[Callable[[], None], ...] = (), arrays=None) -> None:
        if self._procs is not None and arrays is not None:
            done = _then(done, partial(self._procs.release, arrays))
        if self._pool is None:
            try:
                for part in before:
                    part()
                job()
            except OSError as e:
                raise WriteError(view, e) from e
            done()
            return
        self._collect(block=False)
        while len(self._pending) >= self._depth:
            self._collect_one()
        self._pending.append((view, self._chain(tuple(before), job), done))

    def _chain(self, before: tuple[Callable[[], None], ...], job: Callable[[], None]) -> Future:
        """A future of ``job`` run once every job of ``before`` (queued now, side by side) has
        succeeded; it holds the first failure instead if one failed."""
        if not before:
            return self._pool.submit(job)
        result: Future = Future()
        lock = threading.Lock()
        state = {"left": len(before), "failure": None}

        def job_done(fut: Future) -> None:  # the job's outcome is the chain's
            exc = fut.exception() if not fut.cancelled() else RuntimeError("write cancelled")
            if exc is not None:
                result.set_exception(exc)
            else:
                result.set_result(None)

        def part_done(fut: Future) -> None:
            exc = fut.exception() if not fut.cancelled() else RuntimeError("write cancelled")
            with lock:
                if exc is not None and state["failure"] is None:
                    state["failure"] = exc
                state["left"] -= 1
                if state["left"]:
                    return
            if state["failure"] is not None:
                result.set_exception(state["failure"])
                return
            try:
                # the job itself, not a wrapper of it: a process pool pickles what it runs
                self._pool.submit(job).add_done_callback(job_done)
            except RuntimeError as e:  # the pool is shutting down (cleanup after another error)
                result.set_exception(e)

        for part in before:
            self._pool.submit(part).add_done_callback(part_done)
        return result

    def _collect_one(self) -> None:
        view, fut, done = self._pending.popleft()
        try:
            fut.result()
        except (OSError, BrokenExecutor) as e:  # BrokenExecutor: a writer process died
            raise WriteError(view, e) from e
        done()

    def _collect(self, block: bool) -> None:
        while self._pending and (block or self._pending[0][1].done()):
            self._collect_one()

    def finish(self) -> None:
        """Wait for every queued write; raises the first failure."""
        self._collect(block=True)

    def close(self) -> None:
        """Wait for the writes in flight without raising (cleanup after another error): every
        queued view's jobs run to their end, those chained after its parts included."""
        for _, fut, _ in self._pending:
            try:
                fut.result()
            except BaseException:  # noqa: BLE001 - cleanup: the first error is already on its way
                pass
        self._pending.clear()
        if self._pool is not None and self._procs is None:
            self._pool.shutdown(wait=True)


def _then(first: Callable[[], None], second: Callable[[], None]) -> Callable[[], None]:
    def both():
        first()
        second()
    return both
