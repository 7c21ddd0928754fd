"""Training data rendered on the fly: a pool of synthetic scenes on the training device.

No data set has to exist on disk or travel to the GPU machine: scenes of the world families
(:mod:`aramvs.synth.world`) are built (numpy geometry, optionally in worker processes) and
ray-cast by Warp on the training device (CUDA or CPU), camera effects are applied in
torch there, and training samples (a reference, its sources, the exact depth, a depth
range) are drawn from a pool of rendered scenes. A scene leaves the pool after about
``uses_per_scene`` samples and a new one takes its place, so a long run sees thousands of
scenes. Seeds come from the train split only (:data:`aramvs.synth.splits.SPLITS`); the
validation split builds the same way, deterministically (:meth:`SynthStream.fixed_items`).

The stream's position (scene counter, pool contents, sampler state) is a small dict
(:meth:`SynthStream.state_dict`), so a resumed run rebuilds the same pool and continues.
"""
from __future__ import annotations

import math
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, replace

import numpy as np
import torch

from aramvs.errors import ConfigError
from aramvs.synth.config import WORLD_FAMILIES, SynthConfig, preset, share_valid, weights_valid
from aramvs.synth.splits import SPLITS


@dataclass(frozen=True)
class StreamConfig:
    """How the stream builds scenes and draws samples.

    Attributes:
        families: world families to draw scenes from (see :data:`WORLD_FAMILIES`).
        weights: relative frequency of each family (None: equal).
        size: (width, height) of the images (multiples of 64 for the network).
        views: views rendered per scene.
        pool: scenes held at once.
        uses_per_scene: samples drawn per new scene (the pool turns over at this rate).
        num_src: source views per sample.
        src_pool: sources are drawn among the best ``src_pool`` of the reference.
        supersample: colour rays per pixel side.
        margin: (min, max) relative widening of the reference's depth range beyond the
            ``percentiles`` of its true depth, drawn per sample; pixels outside the range
            are not supervised.
        wide_prob: share of samples whose range is widened up to ``wide_margin`` instead
            (wide ranges like DTU's fixed 425-935 mm).
        wide_margin: max widening of those samples.
        percentiles: (low, high) percentiles of the reference's true depth.
        min_valid: references with a smaller share of supervised pixels are not drawn.
        effects: per-view camera effects (:mod:`aramvs.synth.effects`).
        seed: seeds the scene sequence and the sampler.
        split: "train" (or "val": the validation scenes, for curves).
        workers: processes building scene geometry ahead (0: in this process).
        half_size_prob: share of :meth:`SynthStream.batch` batches returned at half the size
            (2x2 block means, exact depth labels; :mod:`aramvs.synth.downsample`), so a run
            at one rendered size also sees the next smaller one. Needs even sizes.
        half_max_spread: a half-size block is supervised only if its depths spread by at
            most this share of their mean (edges are left out).
    """

    families: tuple[str, ...] = ("objects", "room", "outdoor", "weak")
    weights: tuple[float, ...] | None = None
    size: tuple[int, int] = (640, 512)
    views: int = 12
    pool: int = 32
    uses_per_scene: int = 24
    num_src: int = 2
    src_pool: int = 5
    supersample: int = 2
    margin: tuple[float, float] = (0.02, 0.25)
    wide_prob: float = 0.2
    wide_margin: float = 0.6
    percentiles: tuple[float, float] = (1.0, 99.0)
    min_valid: float = 0.25
    effects: bool = True
    seed: int = 0
    split: str = "train"
    workers: int = 0
    half_size_prob: float = 0.0
    half_max_spread: float = 0.02

    def __post_init__(self):
        if not self.families or any(f not in WORLD_FAMILIES for f in self.families):
            raise ConfigError(f"stream families must be some of {WORLD_FAMILIES}, got {self.families}")
        if self.weights is not None and not weights_valid(self.weights, self.families):
            raise ConfigError(f"stream weights must be one non-negative number per family, got {self.weights}")
        w, h = self.size
        if w < 64 or h < 64:
            raise ConfigError(f"stream size must be at least 64x64, got {w}x{h}")
        for name, lo in (("views", 2), ("pool", 1), ("uses_per_scene", 1), ("num_src", 1), ("src_pool", 1),
                         ("supersample", 1), ("workers", 0)):
            v = getattr(self, name)
            if not isinstance(v, int) or v < lo:
                raise ConfigError(f"stream {name} must be an integer >= {lo}, got {v!r}")
        if self.num_src >= self.views:
            raise ConfigError(f"stream num_src ({self.num_src}) must be below views ({self.views})")
        if self.src_pool < self.num_src:
            raise ConfigError(f"stream src_pool ({self.src_pool}) must be at least num_src ({self.num_src}): "
                              f"the sources are drawn from the best src_pool")
        if not 0 <= self.margin[0] <= self.margin[1] or not 0 <= self.wide_prob <= 1 or self.wide_margin < 0:
            raise ConfigError("stream margin must be (min, max) >= 0, wide_prob in [0, 1], wide_margin >= 0")
        p = self.half_size_prob
        if not share_valid(p):
            raise ConfigError(f"stream half_size_prob must be a share in [0, 1], got {p!r}")
        if p > 0 and (w % 2 or h % 2):
            raise ConfigError(f"stream half_size_prob > 0 needs even image sizes, got {w}x{h}")
        if not self.half_max_spread > 0:
            raise ConfigError(f"stream half_max_spread must be > 0, got {self.half_max_spread!r}")
        if self.split not in ("train", "val"):
            raise ConfigError(f"stream split must be 'train' or 'val', got {self.split!r}")


def default_src_pool(num_src: int) -> int:
    """The ``src_pool`` of a stream with ``num_src`` sources: the default 5, or ``num_src``
    itself when more sources are asked (a sample needs that many candidates)."""
    return max(StreamConfig.src_pool, num_src)


def scene_seed(cfg: StreamConfig, k: int) -> int:
    """Seed of the stream's k-th scene: inside the split's range, a fixed sequence per stream seed."""
    r = SPLITS[cfg.split]
    if cfg.split == "val":
        return r.start + (k % len(r))
    h = (int(cfg.seed) * 0x9E3779B1 + int(k) * 0x85EBCA77 + 0x165667B1) % (2 ** 61 - 1)
    return r.start + h % len(r)


def scene_config(cfg: StreamConfig, k: int) -> SynthConfig:
    """The SynthConfig of the stream's k-th scene."""
    rng = np.random.default_rng([int(cfg.seed), int(k), 7])
    p = None if cfg.weights is None else np.asarray(cfg.weights, float) / sum(cfg.weights)
    family = cfg.families[int(rng.choice(len(cfg.families), p=p))] if cfg.split == "train" \
        else cfg.families[k % len(cfg.families)]
    w, h = cfg.size
    return replace(preset(family, seed=scene_seed(cfg, k)), width=w, height=h, num_views=cfg.views,
                   supersample=cfg.supersample, camera_effects=cfg.effects)


def _build(config: SynthConfig):
    from aramvs.synth.scenes import build_scene

    return build_scene(config)


@dataclass
class RenderedScene:
    """One scene of the pool, on the stream's device.

    Attributes:
        index: position in the stream's scene sequence.
        seed: the scene's seed; family: its family.
        images: uint8 [V, 3, H, W]; depths: float32 [V, H, W] (0 = nothing);
        K: float32 [V, 3, 3]; E: float32 [V, 4, 4];
        sources: int64 [V, src_pool] best sources per view (-1: none);
        usable: bool [V] views that can be references.
    """

    index: int
    seed: int
    family: str
    images: torch.Tensor
    depths: torch.Tensor
    K: torch.Tensor
    E: torch.Tensor
    sources: torch.Tensor
    usable: torch.Tensor


class SynthStream:
    """Batches of synthetic training samples rendered on ``device``.

    Args:
        config: the :class:`StreamConfig`.
        device: "cpu" or "cuda[:N]" (rendering, effects and the returned tensors).
        state: a :meth:`state_dict` to continue from (rebuilds the same pool).
    """

    def __init__(self, config: StreamConfig, device="cpu", state: dict | None = None):
        self.config = config
        self.device = torch.device(device)
        if self.device.type == "cuda" and self.device.index is None:
            self.device = torch.device("cuda", torch.cuda.current_device())
        self._executor = None
        self._futures: dict[int, Future] = {}
        self.pool: list[RenderedScene] = []
        self.next_index = 0
        self.draws = 0
        self.rng = np.random.default_rng([int(config.seed), 11])
        if state is not None:
            self._restore(state)
        else:
            self._fill()

    # ------------------------------------------------------------------ scenes
    def _prefetch(self, ids) -> None:
        """Start building the geometry of scenes ``ids`` in the worker processes."""
        if self.config.workers <= 0:
            return
        if self._executor is None:
            import multiprocessing as mp

            self._executor = ProcessPoolExecutor(self.config.workers, mp_context=mp.get_context("spawn"))
        for j in ids:
            if j not in self._futures:
                self._futures[j] = self._executor.submit(_build, scene_config(self.config, j))

    def _spec(self, k: int):
        cfg = scene_config(self.config, k)
        if self.config.workers > 0:
            self._prefetch([k] + list(range(self.next_index, self.next_index + 2 * self.config.workers)))
            return cfg, self._futures.pop(k).result()
        return cfg, _build(cfg)

    def _render(self, k: int) -> RenderedScene:
        from aramvs.synth.effects import apply_effects, draw_params
        from aramvs.synth.render import Renderer
        from aramvs.synth.scenes import streams
        from aramvs.synth.views import depth_pair_scores

        cfg, spec = self._spec(k)
        dev = self.device
        renderer = Renderer(spec.mesh, spec.materials, spec.light, device=str(dev) if dev.type == "cuda" else "cpu",
                            textures=spec.textures)
        imgs, depths = [], []
        for K, E in spec.cameras:
            img, depth, _ = renderer.render_torch(K, E, cfg.height, cfg.width, supersample=cfg.supersample)
            imgs.append(img.permute(2, 0, 1).clone())
            depths.append(depth.clone())
        images = torch.stack(imgs).to(dev)
        depths = torch.stack(depths).to(dev)
        if self.config.effects:
            images = apply_effects(images, draw_params(len(imgs), streams(cfg.seed)["noise"]))
        images = (images.clamp(0, 1) * 255.0).round().to(torch.uint8)
        Ks = torch.tensor(np.stack([K for K, _ in spec.cameras]), dtype=torch.float32, device=dev)
        Es = torch.tensor(np.stack([E for _, E in spec.cameras]), dtype=torch.float32, device=dev)
        S = depth_pair_scores(depths, Ks, Es, stride=max(4, cfg.width // 40))
        top = torch.topk(S, min(self.config.src_pool, len(imgs) - 1), dim=1)
        sources = torch.where(top.values > 0, top.indices, torch.full_like(top.indices, -1))
        valid_share = (depths > 0).float().mean(dim=(1, 2))
        usable = (valid_share >= self.config.min_valid) & ((sources >= 0).sum(1) >= self.config.num_src)
        return RenderedScene(index=k, seed=cfg.seed, family=cfg.family, images=images, depths=depths, K=Ks, E=Es,
                             sources=sources, usable=usable)

    def _fill(self) -> None:
        self._prefetch(range(self.next_index, self.next_index + self.config.pool - len(self.pool)))
        while len(self.pool) < self.config.pool:
            self.pool.append(self._render(self.next_index))
            self.next_index += 1

    def _restore(self, state: dict) -> None:
        try:
            ids = [int(i) for i in state["pool"]]
            self.next_index, self.draws = int(state["next_index"]), int(state["draws"])
            self.rng.bit_generator.state = state["rng"]
        except (KeyError, TypeError, ValueError) as e:
            raise ConfigError(f"stream state is incomplete or malformed ({e})") from None
        self._prefetch(ids)
        self.pool = [self._render(k) for k in ids]

    def state_dict(self) -> dict:
        """The stream's position: rebuilding from it continues exactly here."""
        return {"pool": [s.index for s in self.pool], "next_index": self.next_index, "draws": self.draws,
                "rng": self.rng.bit_generator.state, "config": {k: v for k, v in self.config.__dict__.items()}}

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None

    # ------------------------------------------------------------------ samples
    def _range(self, depth: torch.Tensor, margin: float) -> tuple[float, float]:
        v = depth[depth > 0]
        if v.numel() > 200_000:
            v = v[::v.numel() // 100_000]
        q = torch.quantile(v.float(), torch.tensor([p / 100 for p in self.config.percentiles], device=v.device))
        lo, hi = float(q[0]), float(q[1])
        lo, hi = lo * (1.0 - min(margin, 0.9)), hi * (1.0 + margin)
        if not hi > lo > 0:
            lo, hi = max(lo, 1e-6), max(hi, lo * 1.01 + 1e-6)
        return lo, hi

    def _item(self, scene: RenderedScene, ref: int, srcs: list[int], margin: float) -> dict:
        views = [ref] + srcs
        depth = scene.depths[ref]
        lo, hi = self._range(depth, margin)
        mask = (depth > 0) & (depth >= lo) & (depth <= hi)
        return {"images": scene.images[views].float() / 255.0, "intrinsics": scene.K[views],
                "extrinsics": scene.E[views], "depth_range": torch.tensor([lo, hi], dtype=torch.float32, device=self.device),
                "depth": depth, "mask": mask}

    def _margin(self, rng: np.random.Generator) -> float:
        if rng.random() < self.config.wide_prob:
            return float(rng.uniform(self.config.margin[1], self.config.wide_margin))
        return float(rng.uniform(*self.config.margin))

    def sample(self) -> dict:
        """One training item (tensors on the device), as the data sets make them."""
        n = self.config.num_src
        for _ in range(1000):
            scene = self.pool[int(self.rng.integers(len(self.pool)))]
            refs = torch.nonzero(scene.usable).flatten().tolist()
            if not refs:
                continue
            ref = refs[int(self.rng.integers(len(refs)))]
            cand = [int(s) for s in scene.sources[ref].tolist() if s >= 0]
            pick = sorted(self.rng.choice(len(cand), size=n, replace=False).tolist())
            item = self._item(scene, ref, [cand[i] for i in pick], self._margin(self.rng))
            self.draws += 1
            if self.draws % self.config.uses_per_scene == 0:
                oldest = min(range(len(self.pool)), key=lambda i: self.pool[i].index)
                self.pool[oldest] = self._render(self.next_index)
                self.next_index += 1
            return item
        raise ConfigError("synthetic stream: no scene in the pool has a usable reference view "
                          "(raise the pool or lower min_valid)")

    def batch(self, size: int) -> dict:
        """``size`` items stacked as a DataLoader would (tensors on the device); with
        probability ``half_size_prob`` the whole batch at half size."""
        items = [self.sample() for _ in range(size)]
        out = {k: torch.stack([it[k] for it in items]) for k in items[0]}
        if self.config.half_size_prob > 0 and self.rng.random() < self.config.half_size_prob:
            from aramvs.synth.downsample import half_size_batch

            out = half_size_batch(out, self.config.half_max_spread)
        return out

    def fixed_items(self, refs_per_scene: int) -> list[dict]:
        """Deterministic items of the pool's scenes: evenly spaced references, their best
        sources, a fixed margin (the mean of ``margin``); for validation curves."""
        out = []
        margin = 0.5 * (self.config.margin[0] + self.config.margin[1])
        for scene in self.pool:
            refs = torch.nonzero(scene.usable).flatten().tolist()
            step = max(1, len(refs) // max(refs_per_scene, 1))
            for ref in refs[::step][:refs_per_scene]:
                srcs = [int(s) for s in scene.sources[ref].tolist() if s >= 0][:self.config.num_src]
                item = self._item(scene, ref, srcs, margin)
                item["scene"] = f"{scene.family}_s{scene.seed}"
                out.append(item)
        return out


def validation_stream(train: StreamConfig, scenes: int, device) -> SynthStream:
    """The validation scenes matching a training stream's settings (fixed, deterministic)."""
    cfg = replace(train, split="val", pool=scenes, workers=0, seed=0)
    return SynthStream(cfg, device)


def steps_per_epoch(samples: int, batch: int) -> int:
    """Optimizer steps in an epoch of ``samples`` samples."""
    return max(1, math.floor(samples / batch))
