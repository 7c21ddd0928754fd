"""Runtime settings of the process: one frozen configuration, read from the environment once.

These are choices about how to run, not properties of a model or a data set, so they live in
no config that is saved with a checkpoint. :func:`runtime` reads them from the environment on
its first call and returns the same :class:`RuntimeConfig` ever after; library code asks it
instead of reading ``os.environ``. Tests and in-process A/B runs swap it for a while with
:func:`override`.

Variables (field of :class:`RuntimeConfig`: meaning, default):

* ``ARAMVS_BACKEND`` (``backend``): what ``backend="auto"`` of every op resolves to: ``auto``
  (Warp on CUDA, on the CPU the backend measured faster per op), ``warp`` or ``torch``.
  Default ``auto``.
* ``ARAMVS_CV_LAYOUT`` (``cv_layout``): cost-volume kernel layout, ``vec4`` or ``planar``.
  Unset: ``vec4`` on the CPU, ``planar`` on CUDA.
* ``ARAMVS_CV_CHUNK`` (``cv_chunk``): channels per thread of the planar cost-volume kernel,
  4, 8, 16 or 32, fixed when the kernels load. Default 8.
* ``ARAMVS_CV_SAMPLER`` (``cv_sampler``): how the planar cost volume's forward samples the
  source views: ``exact`` (four loads and a bilinear blend in the kernel) or ``texture`` (the
  GPU's texture units blend the four taps; their bilinear weights have 8 fractional bits, so
  the samples differ from exact ones by up to 1/512 of a neighbour difference). Unset:
  ``texture`` for 16-bit (autocast) features on CUDA, whose own rounding is of that size,
  where enough source samples pay for the texture's refill and no backward follows
  (``aramvs.ops._cost_volume_tex.sampler``), ``exact`` otherwise. The backward is always
  exact.
* ``ARAMVS_CV_SAVE_MEAN`` (``cv_save_mean``): where gradients are wanted, the planar cost
  volume's forward also keeps the means of its samples (one more volume in the depth's type,
  float32 under autocast), so that the backward makes one pass over the source views instead
  of two (``1``/``on``, the default), or recomputes them (``0``/``off``: less memory).
* ``ARAMVS_CPU_THREADS`` (``cpu_threads``): threads of the tiled Warp CPU launches. Unset:
  torch's intra-op thread count at each call.
* ``ARAMVS_DIST_TIMEOUT_MIN`` (``dist_timeout_min``): timeout of torchrun collectives, in
  minutes. Default 120.
* ``ARAMVS_CUDA_CHANNELS_LAST`` (``cuda_channels_last``): on CUDA, run the feature network's
  2D and the 3D U-Nets' convolutions on channels-last memory (``1``/``on``) or not
  (``0``/``off``). Default on: measured on an H200 (bench/RESULTS.md, 2026-12-23) it takes
  the Warp bf16 network at the DTU setting from 59.3 to 50.4 ms and a bf16 training step at
  640x512, batch 4, from 342 to 127 ms (torch backend 369 to 156 ms). On the CPU the fused
  inference path always does (oneDNN), whatever this says.

This module is the bottom of the house: it imports nothing of aramvs but the error types, so
every layer, the Warp kernels included, may ask it.
"""
from __future__ import annotations

import dataclasses
import math
import os
import sys
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator, Mapping

from aramvs.errors import ConfigError

#: Values of every op's ``backend`` argument (and of ``ARAMVS_BACKEND``).
BACKENDS = ("auto", "warp", "torch")
#: Memory layouts of the cost-volume kernel.
CV_LAYOUTS = ("planar", "vec4")
#: Channel chunks the planar cost-volume kernel can be built with.
CV_CHUNKS = (4, 8, 16, 32)
#: Samplers of the planar cost volume's forward.
CV_SAMPLERS = ("exact", "texture")

ENV = {
    "backend": "ARAMVS_BACKEND",
    "cv_layout": "ARAMVS_CV_LAYOUT",
    "cv_chunk": "ARAMVS_CV_CHUNK",
    "cv_sampler": "ARAMVS_CV_SAMPLER",
    "cv_save_mean": "ARAMVS_CV_SAVE_MEAN",
    "cpu_threads": "ARAMVS_CPU_THREADS",
    "dist_timeout_min": "ARAMVS_DIST_TIMEOUT_MIN",
    "cuda_channels_last": "ARAMVS_CUDA_CHANNELS_LAST",
}

_TRUE, _FALSE = ("1", "on", "true", "yes"), ("0", "off", "false", "no")


@dataclass(frozen=True)
class RuntimeConfig:
    """How this process runs the kernels (see the module docstring for the variables).

    Attributes:
        backend: what ``backend="auto"`` means: "auto", "warp" or "torch".
        cv_layout: "vec4" or "planar" for every device, or None (per device type: vec4 on
            the CPU, planar on CUDA; see ``aramvs.ops.cost_volume.DEFAULT_LAYOUT``).
        cv_chunk: channels per thread of the planar cost-volume kernel (4, 8, 16 or 32). A
            compile-time constant of the kernel: it takes effect when the kernels load.
        cv_sampler: "exact" or "texture" for the planar cost volume's forward, or None
            (texture for 16-bit features on CUDA in inference with enough samples, else
            exact).
        cv_save_mean: the planar cost volume's forward keeps its samples' means (one more
            volume in the depth's type, for training) so that its backward makes one pass
            over the sources instead of two.
        cpu_threads: threads for tiled Warp CPU launches; None follows
            ``torch.get_num_threads()`` at each call.
        dist_timeout_min: timeout of torchrun collectives in minutes (> 0).
        cuda_channels_last: on CUDA, the 2D and 3D convolutions on channels-last memory.
    """

    backend: str = "auto"
    cv_layout: str | None = None
    cv_chunk: int = 8
    cv_sampler: str | None = None
    cv_save_mean: bool = True
    cpu_threads: int | None = None
    dist_timeout_min: float = 120.0
    cuda_channels_last: bool = True

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(f"{_name('backend')} must be one of {BACKENDS}, got {self.backend!r}")
        if self.cv_layout is not None and self.cv_layout not in CV_LAYOUTS:
            raise ConfigError(f"{_name('cv_layout')} must be one of {CV_LAYOUTS}, got {self.cv_layout!r}")
        if isinstance(self.cv_chunk, bool) or self.cv_chunk not in CV_CHUNKS:
            raise ConfigError(f"{_name('cv_chunk')} must be one of {CV_CHUNKS}, got {self.cv_chunk!r}")
        if self.cv_sampler is not None and self.cv_sampler not in CV_SAMPLERS:
            raise ConfigError(f"{_name('cv_sampler')} must be one of {CV_SAMPLERS}, got {self.cv_sampler!r}")
        t = self.cpu_threads
        if t is not None and (isinstance(t, bool) or not isinstance(t, int) or t < 1):
            raise ConfigError(f"{_name('cpu_threads')} must be an int >= 1, got {t!r}")
        m = self.dist_timeout_min
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not math.isfinite(m) or m <= 0:
            raise ConfigError(f"{_name('dist_timeout_min')} must be a number of minutes > 0, got {m!r}")
        if not isinstance(self.cv_save_mean, bool):
            raise ConfigError(f"{_name('cv_save_mean')} must be a bool, got {self.cv_save_mean!r}")
        if not isinstance(self.cuda_channels_last, bool):
            raise ConfigError(f"{_name('cuda_channels_last')} must be a bool, got {self.cuda_channels_last!r}")

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None) -> "RuntimeConfig":
        """The configuration the variables in ``environ`` (default ``os.environ``) describe.

        Unset or empty variables keep the defaults.

        Raises:
            ConfigError: a value that does not parse or is out of range (naming the variable).
        """
        env = os.environ if environ is None else environ
        kw: dict = {}
        for field, var in ENV.items():
            raw = env.get(var, "").strip()
            if not raw:
                continue
            if field in ("cv_chunk", "cpu_threads"):
                kw[field] = _parse(var, raw, int)
            elif field == "dist_timeout_min":
                kw[field] = _parse(var, raw, float)
            elif field in ("cuda_channels_last", "cv_save_mean"):
                kw[field] = _parse_bool(var, raw)
            else:
                kw[field] = raw
        return cls(**kw)


def _name(field: str) -> str:
    return f"{ENV[field]} (RuntimeConfig.{field})"


def _parse(var: str, raw: str, kind):
    try:
        return kind(raw)
    except ValueError:
        raise ConfigError(f"{var} must be {'an integer' if kind is int else 'a number'}, got {raw!r}") from None


def _parse_bool(var: str, raw: str) -> bool:
    low = raw.lower()
    if low in _TRUE or low in _FALSE:
        return low in _TRUE
    raise ConfigError(f"{var} must be one of {_TRUE + _FALSE}, got {raw!r}")


_lock = threading.Lock()
_current: RuntimeConfig | None = None


def runtime() -> RuntimeConfig:
    """The process's runtime configuration (read from the environment on the first call).

    Raises:
        ConfigError: a variable is malformed (on the first call, naming it).
    """
    global _current
    cfg = _current
    if cfg is None:
        with _lock:
            if _current is None:
                _current = RuntimeConfig.from_env()
            cfg = _current
    return cfg


@contextmanager
def override(**changes) -> Iterator[RuntimeConfig]:
    """Run a block with some fields changed (tests, A/B runs in one process); restored after.

    ``cv_chunk`` cannot change once the planar cost-volume kernels are loaded: it is a
    compile-time constant of theirs (set ``ARAMVS_CV_CHUNK`` for the whole process instead).

    Raises:
        ConfigError: an unknown field or a bad value, or a ``cv_chunk`` change too late.
    """
    global _current
    base = runtime()
    unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(RuntimeConfig)})
    if unknown:
        raise ConfigError(f"unknown runtime settings {unknown}; known: {sorted(ENV)}")
    new = dataclasses.replace(base, **changes)
    if new.cv_chunk != base.cv_chunk and "aramvs.kernels.cost_volume_planar" in sys.modules:
        raise ConfigError("cv_chunk is fixed once the planar cost-volume kernels are loaded; "
                          "set ARAMVS_CV_CHUNK before the process starts")
    with _lock:
        _current = new
    try:
        yield new
    finally:
        with _lock:
            _current = base
