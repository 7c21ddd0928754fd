"""Timing and memory helpers shared by the benchmarks.

* CUDA: events around the region, warm-up first, median of many repetitions; peak memory
  from torch's allocator (Warp outputs are torch tensors, so they are counted).
* CPU: perf_counter median; peak memory as the increase of the process's peak RSS over
  the RSS after the inputs were built, measured in a fresh subprocess per measurement.
"""
from __future__ import annotations

import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from typing import Callable

import torch


def device_name(device: torch.device) -> str:
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu} ({os.cpu_count()} cores, torch threads {torch.get_num_threads()})"


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_ms(fn: Callable[[], object], device: torch.device, *, reps: int = 10, warmup: int = 2,
            min_time_s: float = 0.0) -> tuple[float, float]:
    """Median and min wall time of ``fn`` in milliseconds."""
    for _ in range(warmup):
        fn()
    sync(device)
    times = []
    t_start = time.perf_counter()
    while len(times) < reps or (time.perf_counter() - t_start) < min_time_s:
        if device.type == "cuda":
            a = torch.cuda.Event(enable_timing=True)
            b = torch.cuda.Event(enable_timing=True)
            a.record()
            fn()
            b.record()
            b.synchronize()
            times.append(a.elapsed_time(b))
        else:
            t0 = time.perf_counter()
            fn()
            times.append((time.perf_counter() - t0) * 1e3)
        if len(times) >= 10 * max(reps, 1):
            break
    return statistics.median(times), min(times)


def texture_bytes() -> int:
    """Device memory of the cost volume's cached source textures (outside torch's allocator,
    so not in its peak; :func:`aramvs.ops.cost_volume.cached_texture_bytes`)."""
    from aramvs.ops.cost_volume import cached_texture_bytes

    return cached_texture_bytes()


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class PeakMemory:
    """Peak extra memory (MiB) of a region: CUDA allocator on GPU, peak RSS on CPU.

    On CUDA the cost volume's cached source textures (:func:`texture_bytes`, outside the
    allocator) are added whole, wherever they were made: the region's calls use them.
    On the CPU the peak RSS is per process and never goes down, so a fair number needs
    one measurement per fresh process (the benchmarks do that).
    """

    def __init__(self, device: torch.device):
        self.device = device
        self.mb = float("nan")

    def __enter__(self):
        sync(self.device)
        if self.device.type == "cuda":
            torch.cuda.empty_cache()
            torch.cuda.reset_peak_memory_stats(self.device)
            self._base = torch.cuda.memory_allocated(self.device)
        else:
            self._base = rss_mb()
        return self

    def __exit__(self, *exc):
        sync(self.device)
        if self.device.type == "cuda":
            self.mb = (torch.cuda.max_memory_allocated(self.device) - self._base + texture_bytes()) / 2**20
        else:
            self.mb = max(0.0, peak_rss_mb() - self._base)
        return False


def copy_bandwidth_gbs(device: torch.device, nbytes: int = 1 << 30) -> float:
    """Measured device-to-device copy bandwidth (bytes read + written per second), GB/s."""
    n = nbytes // 4
    a = torch.empty(n, dtype=torch.float32, device=device).uniform_()
    b = torch.empty_like(a)
    ms, _ = time_ms(lambda: b.copy_(a), device, reps=20, warmup=3)
    del a, b
    return 2 * nbytes / (ms * 1e-3) / 1e9


def run_isolated(args: list[str], env: dict | None = None, timeout: float = 1800) -> str:
    """Run ``python -m MODULE args`` (``args[0]`` the module) in a fresh process; its stdout.

    The child imports the same aramvs as this process (a checkout or an installation): the
    folder holding this aramvs package goes first on its PYTHONPATH.
    """
    import aramvs

    full_env = dict(os.environ)
    if env:
        full_env.update(env)
    root = os.path.dirname(os.path.dirname(os.path.abspath(aramvs.__file__)))
    full_env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in [os.environ.get("PYTHONPATH", "")] if p])
    res = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, env=full_env, timeout=timeout)
    if res.returncode != 0:
        raise RuntimeError(f"benchmark subprocess failed ({' '.join(args)}):\n{res.stderr[-3000:]}")
    return res.stdout
