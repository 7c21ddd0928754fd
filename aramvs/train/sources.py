"""Where training batches come from: files (DataLoader) or the synthetic stream.

All sources give the loop the same thing: per epoch, an iterator of batches on the
training device, starting ``start`` samples into the epoch (``start`` counts the samples
of all processes, so a resumed run continues the same order), and the number of
micro-batches an epoch has.
"""
from __future__ import annotations

from typing import Iterator

import numpy as np
import torch
from torch.utils.data import DataLoader

from aramvs.errors import ConfigError
from aramvs.train.config import TrainConfig
from aramvs.train.data import ResumableDistributedSampler, build_dataset, item_sizes, set_epoch


def _to(batch: dict, device: torch.device) -> dict:
    return {k: (v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}


def _worker_leaves_sigterm_to_the_loop(_worker_id: int) -> None:
    """DataLoader workers ignore SIGTERM: ``timeout``, Slurm and ``kill -- -PGID`` signal the
    whole process group, and the training loop must finish its step and write its checkpoint
    rather than die of a lost worker (workers exit with their parent anyway)."""
    import signal

    signal.signal(signal.SIGTERM, signal.SIG_IGN)


class FileSource:
    """MVSNet-layout scenes, DTU or BlendedMVS through a DataLoader with a resumable sampler."""

    def __init__(self, cfg: TrainConfig, info):
        self.cfg, self.info = cfg, info
        self.dataset = build_dataset(cfg.data, num_src=cfg.num_src, max_size=cfg.max_size, seed=cfg.seed,
                                     require_gt=not cfg.self_supervised, src_pool=cfg.src_pool)
        if len(self.dataset) < cfg.batch_size * cfg.accumulate * info.world_size:
            raise ConfigError(f"train: {len(self.dataset)} samples cannot fill one optimizer step of --batch-size "
                              f"{cfg.batch_size} x --accumulate {cfg.accumulate} x {info.world_size} processes")
        if cfg.batch_size > 1:
            sizes = item_sizes(self.dataset)
            if len(sizes) > 1:
                raise ConfigError(f"train: the data mixes image sizes {sorted(sizes)}; use --batch-size 1 (with "
                                  f"--accumulate for a larger effective batch) or --max-size to bring them to "
                                  f"one size")
        self.sampler = ResumableDistributedSampler(self.dataset, num_replicas=info.world_size, rank=info.rank,
                                                   seed=cfg.seed)

    def micro_batches(self, epoch: int, start: int) -> int:
        self.sampler.set_epoch(epoch)
        self.sampler.set_start(start)
        return len(self.sampler) // self.cfg.batch_size

    def epoch(self, epoch: int, start: int) -> Iterator[dict]:
        set_epoch(self.dataset, epoch)
        self.sampler.set_epoch(epoch)
        self.sampler.set_start(start)
        loader = DataLoader(self.dataset, batch_size=self.cfg.batch_size, sampler=self.sampler,
                            num_workers=self.cfg.num_workers, drop_last=True,
                            pin_memory=self.info.device.type == "cuda", persistent_workers=False,
                            worker_init_fn=_worker_leaves_sigterm_to_the_loop if self.cfg.num_workers else None)
        for batch in loader:
            yield _to(batch, self.info.device)

    def state_dict(self) -> dict:
        return {}

    def close(self) -> None:
        pass


def stream_config(cfg: TrainConfig, *, seed: int = 0):
    """The :class:`aramvs.synth.stream.StreamConfig` of a run's synthetic settings.

    The one place a :class:`TrainConfig` becomes a stream config, for the training stream
    (:class:`StreamSource`) and the validation items (:class:`aramvs.train.validate.Validator`)
    alike, so the two cannot drift apart.

    Args:
        cfg: the run's settings (``synth``, ``synth_weights``, ``synth_size``, ``synth_half_size``,
            ``synth_views``, ``synth_pool``, ``synth_uses``, ``num_src``, ``synth_workers``).
        seed: the stream's seed (the training stream: run seed and rank).
    """
    from aramvs.synth.stream import StreamConfig, default_src_pool

    weights = None if cfg.synth_weights is None else tuple(float(x) for x in cfg.synth_weights)
    return StreamConfig(families=tuple(cfg.synth), weights=weights, size=tuple(cfg.synth_size), views=cfg.synth_views,
                        pool=cfg.synth_pool, uses_per_scene=cfg.synth_uses, num_src=cfg.num_src,
                        src_pool=default_src_pool(cfg.num_src), seed=seed, workers=cfg.synth_workers,
                        half_size_prob=float(cfg.synth_half_size))


class StreamSource:
    """Synthetic scenes rendered on the training device (:class:`aramvs.synth.stream.SynthStream`).

    An epoch is ``samples_per_epoch`` samples (all processes together). Each process has its
    own stream (seeded by the run seed and its rank).
    """

    def __init__(self, cfg: TrainConfig, info, state: dict | None = None):
        from aramvs.synth.stream import SynthStream

        self.cfg, self.info = cfg, info
        self.stream_config = stream_config(cfg, seed=cfg.seed * 1009 + info.rank)
        self.stream = SynthStream(self.stream_config, info.device, state=state)

    def micro_batches(self, epoch: int, start: int) -> int:
        per = self.cfg.batch_size * self.info.world_size
        return max(0, self.cfg.samples_per_epoch - start) // per

    def epoch(self, epoch: int, start: int) -> Iterator[dict]:
        for _ in range(self.micro_batches(epoch, start)):
            yield self.stream.batch(self.cfg.batch_size)

    def state_dict(self) -> dict:
        return self.stream.state_dict()

    def close(self) -> None:
        self.stream.close()


class MixedSource:
    """Self-supervised file batches with a share ``synth_ratio`` of supervised synthetic ones.

    An epoch is the file source's epoch with synthetic micro-batches put between its
    batches: slot j of epoch e is synthetic with probability ``synth_ratio``, drawn from a
    generator seeded by (seed, e), the same on every process, until all file batches are
    placed. Synthetic batches carry ``"supervised": True``. The position in the epoch counts
    slots of both kinds, so a resumed run replays the draws and continues the same order.
    """

    def __init__(self, cfg: TrainConfig, info, state: dict | None = None):
        self.cfg, self.info = cfg, info
        self.files = FileSource(cfg, info)
        self.stream = StreamSource(cfg, info, state=state)
        self._plans: dict[int, list[bool]] = {}

    def _plan(self, epoch: int) -> list[bool]:
        if epoch not in self._plans:
            n_files = self.files.micro_batches(epoch, 0)
            rng = np.random.default_rng([self.cfg.seed, epoch, 1109])
            plan, placed = [], 0
            while placed < n_files:
                synth = bool(rng.random() < self.cfg.synth_ratio)
                plan.append(synth)
                placed += not synth
            self._plans = {epoch: plan}
        return self._plans[epoch]

    def micro_batches(self, epoch: int, start: int) -> int:
        return max(0, len(self._plan(epoch)) - start // (self.cfg.batch_size * self.info.world_size))

    def epoch(self, epoch: int, start: int) -> Iterator[dict]:
        per = self.cfg.batch_size * self.info.world_size
        plan = self._plan(epoch)
        done = start // per
        files = self.files.epoch(epoch, per * sum(1 for synth in plan[:done] if not synth))
        for synth in plan[done:]:
            if synth:
                yield {**self.stream.stream.batch(self.cfg.batch_size), "supervised": True}
            else:
                yield next(files)

    def state_dict(self) -> dict:
        return self.stream.state_dict()

    def close(self) -> None:
        self.stream.close()


def build_source(cfg: TrainConfig, info, state: dict | None = None):
    """The run's batch source (``state``: a stream's saved position, on resume)."""
    if cfg.self_supervised and cfg.synth_ratio > 0:
        return MixedSource(cfg, info, state=state or None)
    if cfg.synth:
        return StreamSource(cfg, info, state=state or None)
    return FileSource(cfg, info)
