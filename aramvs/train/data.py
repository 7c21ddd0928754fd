"""Training data: dataset specs -> one dataset, and a resumable distributed sampler."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import torch
from torch.utils.data import ConcatDataset, Dataset, DistributedSampler

from aramvs.errors import ConfigError, SceneFormatError


def _scene_dirs(path: Path) -> list[Path]:
    """A scene folder itself, or the scene folders directly inside ``path``."""
    if (path / "cams").is_dir() and (path / "images").is_dir():
        return [path]
    subs = sorted(p for p in path.iterdir() if p.is_dir() and (p / "cams").is_dir() and (p / "images").is_dir())
    if not subs:
        raise SceneFormatError(path, "no MVSNet-layout scene here (expected cams/ and images/, or folders with them)")
    return subs


def build_dataset(specs: Sequence[str], *, num_src: int, max_size: int | None, seed: int,
                  require_gt: bool = True, src_pool: int = 0) -> Dataset:
    """One dataset from specs "scenes:DIR", "dtu:ROOT", "blendedmvs:ROOT" (bare path = scenes).

    ``src_pool`` > ``num_src`` draws each sample's sources from the best ``src_pool``,
    anew every epoch; otherwise the best ``num_src`` are taken."""
    pick = dict(src_sampling="random", src_pool=src_pool) if src_pool > num_src else {}
    from aramvs.data.datasets import BlendedMVSDataset, DTUTrainDataset, SceneDataset

    parts: list[Dataset] = []
    for spec in specs:
        kind, _, rest = spec.partition(":")
        if not rest or Path(spec).exists():  # a bare path (which may itself contain ':')
            kind, rest = "scenes", spec
        path = Path(rest)
        if not path.exists():
            raise ConfigError(f"train data {spec!r}: {path} does not exist")
        if not path.is_dir():
            raise ConfigError(f"train data {spec!r}: {path} is not a folder")
        if kind == "scenes":
            # a reference with fewer than num_src usable sources (a rendered view that sees
            # little of the rest) is left out, not an error: every item needs num_src sources
            ds = SceneDataset(_scene_dirs(path), num_src=num_src, max_size=max_size, load_gt=True, skip_fewer=True,
                              seed=seed, **pick)
            missing = [s.name for s in ds.scenes if not any(v.depth is not None for v in s.views.values())]
            if require_gt and missing:
                raise ConfigError(f"train data {spec!r}: scenes without ground-truth depth maps (depths/*.pfm): "
                                  f"{missing[:5]}")
        elif kind == "dtu":
            ds = DTUTrainDataset(path, split="train", num_src=num_src, seed=seed, max_size=max_size, **pick)
        elif kind == "blendedmvs":
            ds = BlendedMVSDataset(path, split="train", num_src=num_src, seed=seed, max_size=max_size, **pick)
        else:
            raise ConfigError(f"train data {spec!r}: unknown kind {kind!r} (use scenes:, dtu: or blendedmvs:)")
        parts.append(ds)
    return parts[0] if len(parts) == 1 else ConcatDataset(parts)


def item_sizes(dataset: Dataset) -> set[tuple[int, int]]:
    """The network input sizes (H, W) the parts of ``dataset`` produce, where known."""
    parts = dataset.datasets if isinstance(dataset, ConcatDataset) else [dataset]
    out = set()
    for p in parts:
        for plan in getattr(p, "plans", []):
            out.add(tuple(plan.out_hw))
    return out


def set_epoch(dataset: Dataset, epoch: int) -> None:
    """Tell every part of ``dataset`` that has per-epoch randomness which epoch it is."""
    parts = dataset.datasets if isinstance(dataset, ConcatDataset) else [dataset]
    for p in parts:
        if hasattr(p, "set_epoch"):
            p.set_epoch(epoch)


class ResumableDistributedSampler(DistributedSampler):
    """torch's DistributedSampler that can start part-way into an epoch.

    The epoch's order is a permutation of the whole dataset seeded by (seed + epoch), the
    same for every rank and independent of the world size. ``set_start(n)`` skips the first
    ``n`` samples of that global order (``n`` = samples consumed by all ranks so far), then
    the rest is dealt out round-robin (rank r takes every world-th sample), dropping the
    tail that would leave ranks unequal. So a run resumed with another world size continues
    the same global order exactly where it stopped.
    """

    def __init__(self, dataset: Dataset, *, num_replicas: int, rank: int, seed: int, shuffle: bool = True):
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=shuffle, seed=seed, drop_last=True)
        self.start = 0

    def set_start(self, n: int) -> None:
        self.start = max(0, int(n))

    def _order(self) -> list[int]:
        n = len(self.dataset)
        if self.shuffle:
            g = torch.Generator()
            g.manual_seed(self.seed + self.epoch)
            return torch.randperm(n, generator=g).tolist()
        return list(range(n))

    def __iter__(self):
        rest = self._order()[self.start:]
        usable = len(rest) - len(rest) % self.num_replicas
        return iter(rest[self.rank:usable:self.num_replicas])

    def __len__(self) -> int:
        rest = max(0, len(self.dataset) - self.start)
        return rest // self.num_replicas
