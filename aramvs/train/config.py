"""Training configuration (a frozen dataclass; the CLI builds it, library code takes it)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from aramvs.errors import ConfigError

#: The authors' stage curriculum: stages enabled per epoch (1 -> 2 -> 4), then all four.
AUTHORS_CURRICULUM: tuple[int, ...] = (1, 2, 4)


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs besides the model config.

    Data:
        data: dataset specs, each "scenes:DIR" (an MVSNet-layout scene, or a folder of
            them, e.g. made by ``aramvs synth``), "dtu:ROOT" (MVSNet's DTU training set) or
            "blendedmvs:ROOT". A bare path means "scenes:PATH". May be empty when
            ``synth`` is set.
        synth: world families rendered on the fly on the training device
            (:mod:`aramvs.synth.stream`), e.g. ("objects", "room", "outdoor", "weak");
            () = none. Cannot be combined with ``data``.
        synth_weights: relative frequency of each ``synth`` family in the training stream
            (one non-negative number per family; None: equal). The validation items take
            the families in turn whatever the weights, so runs with other mixes keep
            comparable curves.
        synth_size: (width, height) of the streamed images.
        synth_half_size: share of training batches seen at half ``synth_size`` (2x2 block
            means with exact depth labels, :mod:`aramvs.synth.downsample`); 0 = none. Needs
            ``synth_size`` in multiples of 128 (the half size in multiples of 64). The
            validation items stay at ``synth_size``.
        synth_views: views rendered per streamed scene.
        synth_pool: streamed scenes held at once.
        synth_uses: samples drawn per new streamed scene.
        synth_workers: processes building streamed scene geometry ahead.
        samples_per_epoch: streamed samples per epoch (the StepLR period counts epochs).
        num_src: source views per sample (paper: 2, i.e. N = 3 views).
        src_pool: draw the ``num_src`` sources of each sample at random from the best
            ``src_pool`` of pair.txt, afresh every epoch (an augmentation for small data
            sets); 0 (default) takes the best ``num_src``.
        max_size: resize images so the longer side is at most this (None: native size,
            padded to a multiple of 64).
        batch_size: samples per micro-batch and process.
        accumulate: micro-batches whose gradients are summed per optimizer step (the
            effective batch is batch_size * accumulate * processes).
        num_workers: DataLoader workers.

    Optimisation (paper defaults): RMSprop, lr 6e-4, weight decay 1e-3 ("decay weight
    0.001"), StepLR every ``lr_step_epochs`` epochs by ``lr_gamma`` (2, 0.9), 16 epochs.
        optimizer: "rmsprop" (paper), "adam" or "sgd" (plain, no momentum; e.g. for
            checking gradients across process counts).
        rmsprop_alpha: RMSprop smoothing constant: 0.9 as the authors' solver has it
            (torch's default, 0.99, is the other common choice).
        decay_norm_and_bias: also decay the normalisation layers' weights and the biases
            (False, the authors' solver: they get no weight decay).
        grad_clip: max global grad norm (0 disables); not in the paper, guards early spikes.
        amp: "auto" (bf16 autocast on CUDA, off on CPU), "bf16" or "off".
        max_steps: stop after this many optimizer steps in total (None: all epochs).
        curriculum: stages to run in epochs 0, 1, ... (then 4); () = always 4 stages;
            :data:`AUTHORS_CURRICULUM` is the authors' (1, 2, 4).

    Self-supervised training (scenes without depth, e.g. a user's own photos):
        self_supervised: train the ``data`` scenes with the photometric loss of
            :func:`aramvs.model.photometric_loss` instead of depth ground truth.
        synth_ratio: share of micro-batches, in [0, 1), that are supervised batches from
            the ``synth`` stream instead (needs ``synth`` families; the other micro-batches
            are the self-supervised ``data`` batches, whose epoch sets the epoch length).
        smoothness_weight: weight of the edge-aware depth smoothness term.
        freeze_bn: keep BatchNorm layers in eval mode (running statistics frozen) while
            training: for adaptation with batches of one or two samples.
        pseudo_weight: weight of the depth loss on self-supervised ``data`` batches that carry
            depth maps (pseudo-labels, :mod:`aramvs.pipeline.pseudo`), added to their
            photometric loss; 0 (default): depth maps of self-supervised data are not used.

    Validation (streamed synthetic scenes of the validation split):
        val_every: evaluate every N optimizer steps (0: never); writes "val" records to
            ``train_log.jsonl`` and keeps the best checkpoint by e1 as ``ckpt/best.pt``.
        val_scenes: validation scenes (taken in turn from the ``synth`` families).
        val_refs: reference views per validation scene.

    Bookkeeping:
        out_dir: checkpoints (``ckpt/``), TensorBoard logs (``tb/``), ``train_log.jsonl``.
        log_name: file name of the JSONL log in ``out_dir`` (default ``train_log.jsonl``).
        seed: seeds torch, the data order and the samplers (with the epoch).
        log_every, image_every: TensorBoard scalars / depth images every N steps.
        ckpt_every: write ``ckpt/last.pt`` every N steps (and at every epoch end).
        keep_every: also keep ``ckpt/step_{k:08d}.pt`` every N steps (0: only last.pt).
        sync_bn: SyncBatchNorm under torchrun.
        device: "auto" (CUDA if available, the local rank's GPU under torchrun) or a name.
    """

    data: tuple[str, ...]
    out_dir: str
    synth: tuple[str, ...] = ()
    synth_weights: tuple[float, ...] | None = None
    synth_size: tuple[int, int] = (640, 512)
    synth_half_size: float = 0.0
    synth_views: int = 12
    synth_pool: int = 32
    synth_uses: int = 24
    synth_workers: int = 0
    samples_per_epoch: int = 4000
    num_src: int = 2
    src_pool: int = 0
    max_size: int | None = None
    batch_size: int = 1
    accumulate: int = 1
    num_workers: int = 0
    epochs: int = 16
    max_steps: int | None = None
    optimizer: str = "rmsprop"
    rmsprop_alpha: float = 0.9
    decay_norm_and_bias: bool = False
    lr: float = 6e-4
    weight_decay: float = 1e-3
    lr_step_epochs: int = 2
    lr_gamma: float = 0.9
    grad_clip: float = 10.0
    amp: str = "auto"
    curriculum: tuple[int, ...] = ()
    self_supervised: bool = False
    synth_ratio: float = 0.0
    smoothness_weight: float = 1e-3
    freeze_bn: bool = False
    pseudo_weight: float = 0.0
    val_every: int = 0
    val_scenes: int = 6
    val_refs: int = 3
    seed: int = 0
    log_every: int = 10
    image_every: int = 200
    ckpt_every: int = 500
    keep_every: int = 0
    sync_bn: bool = False
    device: str = "auto"
    progress: bool = True
    log_name: str = "train_log.jsonl"

    def __post_init__(self):
        if not self.data and not self.synth:
            raise ConfigError("train: at least one --data source or --synth families are needed")
        if self.self_supervised and not self.data:
            raise ConfigError("train: --self-supervised trains on --data scenes (calibrated images, no depth needed)")
        if not (isinstance(self.synth_ratio, (int, float)) and 0.0 <= self.synth_ratio < 1.0):
            raise ConfigError(f"train: --synth-ratio must be in [0, 1), got {self.synth_ratio!r}")
        if self.synth_ratio > 0 and not (self.self_supervised and self.synth):
            raise ConfigError("train: --synth-ratio mixes supervised --synth batches into --self-supervised training "
                              "and needs both")
        if self.data and self.synth and not self.synth_ratio > 0:
            raise ConfigError("train: --data and --synth cannot be combined in one run (train on one, then "
                              "fine-tune on the other with --init; or mix them with --self-supervised "
                              "--synth-ratio R)")
        if not self.smoothness_weight >= 0:
            raise ConfigError(f"train: smoothness_weight must be >= 0, got {self.smoothness_weight}")
        if isinstance(self.pseudo_weight, bool) or not (isinstance(self.pseudo_weight, (int, float))
                                                        and self.pseudo_weight >= 0):
            raise ConfigError(f"train: pseudo_weight must be a number >= 0, got {self.pseudo_weight!r}")
        if self.pseudo_weight > 0 and not self.self_supervised:
            raise ConfigError("train: pseudo_weight adds a depth loss to --self-supervised batches and needs "
                              "--self-supervised (supervised runs train on the depth maps anyway)")
        if not self.log_name or "/" in self.log_name or "\\" in self.log_name or self.log_name.startswith("."):
            raise ConfigError(f"train: log_name must be a plain file name, got {self.log_name!r}")
        from aramvs.synth.config import share_valid

        if not share_valid(self.synth_half_size):
            raise ConfigError(f"train: --synth-half-size must be a share in [0, 1], got {self.synth_half_size!r}")
        if self.synth_half_size > 0 and not self.synth:
            raise ConfigError("train: --synth-half-size halves batches of the --synth stream and needs --synth")
        if self.synth:
            from aramvs.synth.config import WORLD_FAMILIES, weights_valid

            bad = [f for f in self.synth if f not in WORLD_FAMILIES]
            if bad:
                raise ConfigError(f"train: --synth families must be some of {WORLD_FAMILIES}, got {bad}")
            if self.synth_weights is not None and not weights_valid(self.synth_weights, self.synth):
                raise ConfigError(f"train: --synth-weights must be one number >= 0 per --synth family "
                                  f"({len(self.synth)}: {','.join(self.synth)}), not all 0, "
                                  f"got {self.synth_weights!r}")
            w, h = self.synth_size
            if w % 64 or h % 64 or w < 64 or h < 64:
                raise ConfigError(f"train: --synth-size must be multiples of 64, got {w}x{h}")
            if self.synth_half_size > 0 and (w % 128 or h % 128):
                raise ConfigError(f"train: --synth-half-size needs --synth-size in multiples of 128 (its half "
                                  f"in multiples of 64), got {w}x{h}")
            if self.num_src >= self.synth_views:
                raise ConfigError(f"train: --num-src ({self.num_src}) must be below --synth-views "
                                  f"({self.synth_views}): a streamed scene needs a reference view and "
                                  f"num_src sources")
        if self.synth_weights is not None and not self.synth:
            raise ConfigError("train: --synth-weights weights the --synth families and needs --synth")
        if self.val_every and not self.synth:
            raise ConfigError("train: --val-every validates on streamed synthetic scenes and needs --synth")
        if not 0.0 < self.rmsprop_alpha < 1.0:
            raise ConfigError(f"train: rmsprop_alpha must be in (0, 1), got {self.rmsprop_alpha}")
        ints = dict(num_src=1, batch_size=1, accumulate=1, num_workers=0, epochs=1, lr_step_epochs=1, log_every=1,
                    image_every=1, ckpt_every=1, keep_every=0, synth_views=2, synth_pool=1, synth_uses=1,
                    synth_workers=0, samples_per_epoch=1, src_pool=0, val_every=0, val_scenes=1, val_refs=1)
        for name, lo in ints.items():
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < lo:
                raise ConfigError(f"train: {name} must be an integer >= {lo}, got {v!r}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ConfigError(f"train: max_steps must be >= 1, got {self.max_steps}")
        for name in ("lr", "lr_gamma"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"train: {name} must be positive, got {getattr(self, name)}")
        if self.weight_decay < 0 or self.grad_clip < 0:
            raise ConfigError("train: weight_decay and grad_clip must be >= 0")
        if self.optimizer not in ("rmsprop", "adam", "sgd"):
            raise ConfigError(f"train: optimizer must be 'rmsprop', 'adam' or 'sgd', got {self.optimizer!r}")
        if self.amp not in ("auto", "bf16", "off"):
            raise ConfigError(f"train: amp must be 'auto', 'bf16' or 'off', got {self.amp!r}")
        if any(s not in (1, 2, 3, 4) for s in self.curriculum):
            raise ConfigError(f"train: curriculum entries must be stage counts 1..4, got {self.curriculum}")

    def stages_for_epoch(self, epoch: int) -> int:
        return self.curriculum[epoch] if epoch < len(self.curriculum) else 4

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for k in ("data", "curriculum", "synth", "synth_size", "synth_weights"):
            if d[k] is not None:
                d[k] = list(d[k])
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        """Inverse of :meth:`to_dict` (lists become tuples); unknown keys raise ConfigError."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"train: unknown settings {unknown}")
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})
