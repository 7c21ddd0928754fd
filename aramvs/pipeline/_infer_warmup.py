"""The network's first pass of `aramvs infer`, run while the set-up goes on (CUDA).

A process's first forward pass pays one-time costs: cuDNN chooses and builds a plan for
every new convolution shape (0.93 s of a 1.8 s first view at the DTU setting on an H200,
bench/RESULTS.md), and kernels, handles and the allocator's first blocks are loaded or made
on first use. Nearly all of it happens inside torch's C++ ops, which release the interpreter
lock. :class:`WarmUp` runs the network once on stand-in inputs (zero images with the first
item's cameras and size, :meth:`aramvs.data.datasets.SceneDataset.stand_in`) on a thread of
its own, while the calling thread goes on with the set-up and the first reads and Warp's
modules finish loading on theirs; the first real view then finds the work done.

While it runs, Python's thread switch interval is lowered (``switch_interval``, 0.2 ms
against Python's 5 ms) so that the warm-up thread, which takes the lock back after every op,
does not wait up to 5 ms each time another thread holds it; the interval is restored by
:meth:`WarmUp.wait`. Whatever the warm-up raises is dropped: the first real view meets the
same error and reports it as it would without the warm-up.
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Callable


class WarmUp:
    """``run()`` on a background thread between :meth:`start` and :meth:`wait`.

    Args:
        run: the warm-up (its result and errors are dropped).
        switch_interval: ``sys.setswitchinterval`` while it runs (None: unchanged).
    """

    def __init__(self, run: Callable[[], object], switch_interval: float | None = 2e-4):
        self._run = run
        self._switch = switch_interval
        self._saved: float | None = None
        self._thread: threading.Thread | None = None
        self._started = False
        self.error: BaseException | None = None
        self.seconds: float | None = None

    def start(self) -> None:
        if self._started:
            raise RuntimeError("WarmUp.start: already started (a warm-up runs once)")
        self._started = True
        if self._switch is not None:
            self._saved = sys.getswitchinterval()
            sys.setswitchinterval(self._switch)
        self._thread = threading.Thread(target=self._body, name="aramvs-warmup", daemon=True)
        self._thread.start()

    def _body(self) -> None:
        t0 = time.perf_counter()
        try:
            self._run()
        except BaseException as e:  # noqa: BLE001 - the first real view reports it
            self.error = e
        finally:
            self.seconds = time.perf_counter() - t0

    def wait(self) -> float:
        """Wait for the warm-up to end; returns the seconds waited (0 if not started or
        already waited for). Restores the switch interval."""
        if self._thread is None:
            return 0.0
        t0 = time.perf_counter()
        self._thread.join()
        self._thread = None
        if self._saved is not None:
            sys.setswitchinterval(self._saved)
            self._saved = None
        return time.perf_counter() - t0
