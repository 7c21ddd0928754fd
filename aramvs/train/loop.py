"""The training loop: one loop for both kernel backends, CPU or GPU, one process or torchrun.

Checkpoints (``OUT/ckpt/last.pt``) are written atomically every ``ckpt_every`` steps, at
every epoch end, at the end, and when SIGINT/SIGTERM arrives (the loop finishes the step
in flight first). ``resume=True`` continues from ``last.pt`` exactly: model, optimizer,
scheduler, RNG, the position in the epoch's sample order and, for streamed synthetic data,
the stream's position, so an interrupted and resumed run ends with the same weights as an
uninterrupted one (on the CPU, bit for bit; nothing in the model draws random numbers
during training). With validation on, ``ckpt/best.pt`` holds the best weights by e1.

The steps, in order: :func:`_open_run` (device, folders, resume state), :func:`_build_model`,
:func:`~aramvs.train.optim.build_optimizer`, :func:`~aramvs.train.sources.build_source`,
then :class:`_Run` runs epochs of optimizer steps (:meth:`_Run.step`) and writes
checkpoints (:meth:`_Run.checkpoint`).
"""
from __future__ import annotations

import signal
import time
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch

from aramvs import distributed
from aramvs.checkpoint import load_checkpoint, load_weights, save_checkpoint
from aramvs.errors import CheckpointError, ConfigError, ResourceError
from aramvs.train.config import TrainConfig
from aramvs.train.logging import TrainLogger
from aramvs.train.optim import build_optimizer
from aramvs.train.sources import build_source


class Interrupted(Exception):
    """Training stopped on SIGINT/SIGTERM after writing a checkpoint; run again with resume."""


class _Signals:
    """Turn SIGINT/SIGTERM into a flag checked between steps (restored on exit)."""

    def __init__(self):
        self.hit = None
        self._old = {}

    def __enter__(self):
        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[s] = signal.signal(s, self._handle)
            except ValueError:  # not the main thread
                pass
        return self

    def _handle(self, signum, frame):
        self.hit = signal.Signals(signum).name

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        return False


def _rng_state(device: torch.device) -> dict:
    """CPU RNG state and, on CUDA, this process's device's (touching no other GPU)."""
    st = {"torch": torch.get_rng_state()}
    if device.type == "cuda":
        st["cuda"] = torch.cuda.get_rng_state(device)
    return st


def _set_rng_state(st: dict, device: torch.device) -> None:
    if "torch" in st:
        torch.set_rng_state(st["torch"])
    if device.type == "cuda" and isinstance(st.get("cuda"), torch.Tensor):
        torch.cuda.set_rng_state(st["cuda"], device)


def _open_run(model_config, cfg: TrainConfig, resume: bool):
    """(process info, checkpoint path, resume state or None, model config)."""
    from aramvs.model import ModelConfig

    info = distributed.setup(cfg.device)
    last = Path(cfg.out_dir) / "ckpt" / "last.pt"
    state = None
    if resume:
        if not last.is_file():
            raise CheckpointError(f"{last}: nothing to resume (no checkpoint yet); run without --resume")
        state = load_checkpoint(last)
        model_config = ModelConfig.from_dict(state["model_config"])  # same run
    elif last.is_file():
        raise ConfigError(f"{cfg.out_dir} already holds a training run ({last}); pass --resume to continue it "
                          f"or choose another --out")
    return info, last, state, model_config


def _build_model(model_config, cfg: TrainConfig, info, init_weights: str | None, state: dict | None,
                 backend: str = "auto"):
    """(the model, the module the loop calls: the model or its DDP wrapper)."""
    from aramvs.model import ARAIMVSNet

    torch.manual_seed(cfg.seed)
    model = ARAIMVSNet(model_config, backend=backend).to(info.device)
    if init_weights and state is None:
        init = load_checkpoint(init_weights)
        load_weights(model, init["model"], f"--init {init_weights}")
    if cfg.sync_bn and info.enabled:
        if info.device.type != "cuda":
            raise ConfigError("train: --sync-bn needs CUDA devices (torch's SyncBatchNorm has no CPU version)")
        model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
    net = model
    if info.enabled:
        find_unused = bool(cfg.curriculum) or not model_config.adrp
        net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[info.device.index] if info.device.type == "cuda" else None,
            find_unused_parameters=find_unused)
    return model, net


def _use_amp(cfg: TrainConfig, device: torch.device) -> bool:
    if cfg.amp == "bf16" and device.type != "cuda":
        raise ConfigError("train: --amp bf16 needs a CUDA device (use --amp off or auto on the CPU)")
    return cfg.amp == "bf16" or (cfg.amp == "auto" and device.type == "cuda")


@dataclass
class _Position:
    step: int = 0
    epoch: int = 0
    epoch_samples: int = 0


class _Run:
    """One training run's state and its steps."""

    def __init__(self, model_config, cfg: TrainConfig, info, last: Path, model, net, opt, sched, source,
                 validator, logger: TrainLogger, amp: bool, after_step: Callable[[int], None] | None):
        self.model_config, self.cfg, self.info, self.last = model_config, cfg, info, last
        self.model, self.net, self.opt, self.sched, self.source = model, net, opt, sched, source
        self.validator, self.logger, self.amp, self.after_step = validator, logger, amp, after_step
        self.pos = _Position()
        self.summary: dict = {"steps": 0, "loss": None, "checkpoint": str(last)}
        self.best: dict | None = None

    # ------------------------------------------------------------------ checkpoints
    def checkpoint(self, tag: str) -> None:
        cfg, info, p = self.cfg, self.info, self.pos
        if info.is_main:
            payload = dict(model_config=self.model_config.to_dict(), model=self.model.state_dict(),
                           optimizer=self.opt.state_dict(), scheduler=self.sched.state_dict(), step=p.step,
                           epoch=p.epoch, epoch_samples=p.epoch_samples, rng=_rng_state(info.device),
                           train_config=cfg.to_dict(), source=self.source.state_dict(), best=self.best,
                           meta={"tag": tag, "world_size": info.world_size, "time": time.time(),
                                 "ranks_in_sync": self.summary.get("ranks_in_sync")})
            save_checkpoint(self.last, payload)
            if cfg.keep_every and p.step % cfg.keep_every == 0 and tag != "signal":
                save_checkpoint(self.last.parent / f"step_{p.step:08d}.pt", payload)
        distributed.barrier(self.info)

    def restore(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.opt.load_state_dict(state["optimizer"])
        self.sched.load_state_dict(state["scheduler"])
        self.pos = _Position(int(state["step"]), int(state["epoch"]), int(state["epoch_samples"]))
        self.best = state.get("best")
        _set_rng_state(state.get("rng", {}), self.info.device)

    # ------------------------------------------------------------------ validation
    def validate(self, num_stages: int) -> None:
        if self.validator is None or not self.info.is_main:
            return
        res = self.validator.run(self.model, num_stages)
        self.train_mode()
        self.logger.validation(self.pos.step, res)
        e1 = res["all"]["e1"]
        if num_stages == 4 and (self.best is None or e1 < self.best["e1"]):
            self.best = {"step": self.pos.step, "e1": e1, "epe": res["all"]["epe"]}
            save_checkpoint(self.last.parent / "best.pt",
                            dict(model_config=self.model_config.to_dict(), model=self.model.state_dict(),
                                 step=self.pos.step, val=res, meta={"tag": "best", "time": time.time()}))

    # ------------------------------------------------------------------ steps
    def forward_loss(self, batch: dict, num_stages: int):
        """(outputs, loss, terms): the depth loss, or the photometric one for self-supervised
        batches (all batches of a ``self_supervised`` run but the streamed synthetic ones), plus
        ``pseudo_weight`` times the depth loss where such a batch carries depth maps."""
        from aramvs.model import PhotometricConfig, mvs_loss, photometric_loss

        with torch.autocast("cuda", dtype=torch.bfloat16) if self.amp else nullcontext():
            outputs = self.net(batch["images"], batch["intrinsics"], batch["extrinsics"], batch["depth_range"],
                               num_stages=num_stages)
        if self.cfg.self_supervised and not batch.get("supervised", False):
            pcfg = PhotometricConfig(smoothness_weight=self.cfg.smoothness_weight,
                                     stage_weights=self.model_config.loss_weights)
            loss, terms = photometric_loss(outputs, batch["images"], batch["intrinsics"], batch["extrinsics"],
                                           valid=batch.get("image_valid"), config=pcfg)
            terms["self_supervised"] = 1.0
            if self.cfg.pseudo_weight > 0 and "depth" in batch:
                pseudo, pterms = mvs_loss(outputs, batch["depth"].float(), batch.get("mask"), self.model_config,
                                          depth_range=batch["depth_range"])
                loss = loss + self.cfg.pseudo_weight * pseudo
                terms["pseudo"], terms["pseudo_fraction"] = pseudo, pterms["valid_fraction"]
        else:
            loss, terms = mvs_loss(outputs, batch["depth"].float(), batch.get("mask"), self.model_config,
                                   depth_range=batch["depth_range"])
            if self.cfg.self_supervised:
                terms["self_supervised"] = 0.0
        return outputs, loss, terms

    def train_mode(self) -> None:
        """Training mode; with ``freeze_bn`` the BatchNorm layers stay in eval mode."""
        self.net.train()
        if self.cfg.freeze_bn:
            for m in self.model.modules():
                if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                    m.eval()

    def step(self, micro: list[dict], num_stages: int, bar) -> None:
        """One optimizer step over the micro-batches ``micro`` (gradient accumulation)."""
        cfg, info = self.cfg, self.info
        acc_loss, acc_terms, outputs = 0.0, {}, None
        for k, batch in enumerate(micro):
            last_micro = k == len(micro) - 1
            sync = self.net.no_sync() if (info.enabled and not last_micro) else nullcontext()
            with sync:
                outputs, loss, terms = self.forward_loss(batch, num_stages)
                (loss / len(micro)).backward()
            self.pos.epoch_samples += cfg.batch_size * info.world_size
            acc_loss = acc_loss + loss.detach() / len(micro)
            for name, v in terms.items():
                acc_terms[name] = acc_terms.get(name, 0.0) + float(v.detach() if torch.is_tensor(v) else v) / len(micro)
        gnorm = torch.nn.utils.clip_grad_norm_(self.model.parameters(),
                                               cfg.grad_clip if cfg.grad_clip > 0 else float("inf"))
        self.opt.step()
        self.opt.zero_grad(set_to_none=True)
        self.pos.step += 1
        loss_avg = float(distributed.all_reduce_mean(acc_loss, info))
        self.summary["loss"] = loss_avg
        self.logger.step(self.pos.step, loss_avg, acc_terms, lr=self.opt.param_groups[0]["lr"],
                         grad_norm=float(gnorm), bar=bar, scalars=self.pos.step % cfg.log_every == 0,
                         images=(outputs, micro[-1]) if self.pos.step % cfg.image_every == 0 else None)

    def epoch(self, sig: _Signals) -> bool:
        """Run the rest of the current epoch; True when it ended (False: stopped by max_steps)."""
        cfg, info, p = self.cfg, self.info, self.pos
        num_stages = cfg.stages_for_epoch(p.epoch)
        bar = self.logger.bar(self.source.micro_batches(p.epoch, p.epoch_samples) // cfg.accumulate,
                              desc=f"epoch {p.epoch + 1}/{cfg.epochs}")
        self.train_mode()
        micro: list[dict] = []
        try:
            for batch in self.source.epoch(p.epoch, p.epoch_samples):
                micro.append(batch)
                if len(micro) < cfg.accumulate:
                    continue
                self.step(micro, num_stages, bar)
                micro = []
                if p.step % cfg.ckpt_every == 0:
                    self.checkpoint("periodic")
                if cfg.val_every and p.step % cfg.val_every == 0:
                    self.validate(num_stages)
                if self.after_step is not None:
                    self.after_step(p.step)
                if distributed.broadcast_flag(sig.hit is not None, info):
                    self.checkpoint("signal")
                    raise Interrupted(f"training interrupted by {sig.hit or 'a signal on another rank'} at "
                                      f"step {p.step}; checkpoint {self.last} written, run again with --resume")
                if cfg.max_steps is not None and p.step >= cfg.max_steps:
                    return self.source.micro_batches(p.epoch, p.epoch_samples) < cfg.accumulate
        finally:
            self.opt.zero_grad(set_to_none=True)  # an incomplete accumulation at the epoch end is dropped
            self.logger.close_bar(bar)
        return True

    def run(self) -> dict:
        cfg, p = self.cfg, self.pos
        with _Signals() as sig:
            while p.epoch < cfg.epochs and (cfg.max_steps is None or p.step < cfg.max_steps):
                if not self.epoch(sig):
                    break  # stopped mid-epoch by max_steps: keep the epoch position
                p.epoch += 1
                p.epoch_samples = 0
                self.sched.step()
                self.checkpoint("epoch")
            self.summary["ranks_in_sync"] = distributed.params_in_sync(self.model, self.info)
            self.summary["world_size"] = self.info.world_size
            if self.best is not None:
                self.summary["best"] = self.best
            self.checkpoint("final")
        return self.summary


def train(model_config, cfg: TrainConfig, *, resume: bool = False, init_weights: str | None = None,
          backend: str = "auto", after_step: Callable[[int], None] | None = None) -> dict:
    """Train ARAI-MVSNet; returns a summary dict (steps, final loss, checkpoint path, best validation).

    Args:
        model_config: an :class:`aramvs.model.ModelConfig` (ignored on resume: the
            checkpoint's config is used, so a resumed run is the same run).
        cfg: the :class:`TrainConfig`.
        resume: continue from ``cfg.out_dir/ckpt/last.pt``.
        init_weights: start from this checkpoint's weights (fine-tuning), a fresh run.
        backend: kernel backend of the network ("auto" | "warp" | "torch"); may differ
            between a run and its resumption.
        after_step: called with the step number after every optimizer step and its
            checkpoint (for callers that watch a run; an exception it raises stops the run
            like a crash would).

    Raises:
        Interrupted: SIGINT/SIGTERM arrived; a checkpoint was written first.
        CheckpointError, ConfigError: bad resume state or settings.
    """
    info, last, state, model_config = _open_run(model_config, cfg, resume)
    if info.device.type == "cuda":
        torch.backends.cudnn.benchmark = True  # fixed training sizes: let cuDNN pick its kernels
    source = logger = None
    try:
        model, net = _build_model(model_config, cfg, info, init_weights, state, backend)
        opt, sched = build_optimizer(model, cfg)
        amp = _use_amp(cfg, info.device)
        source = build_source(cfg, info, state=(state or {}).get("source"))
        validator = None
        if cfg.val_every and info.is_main:
            from aramvs.train.validate import Validator

            # float32 without TF32 whatever the training runs in: the curve must read as the CPU's
            validator = Validator(cfg, info.device)
        logger = TrainLogger(Path(cfg.out_dir), enabled=info.is_main, progress=cfg.progress,
                             resume_step=int(state["step"]) if state else 0, log_name=cfg.log_name)
        run = _Run(model_config, cfg, info, last, model, net, opt, sched, source, validator, logger, amp, after_step)
        if state is not None:
            run.restore(state)
        try:
            return run.run()
        except torch.cuda.OutOfMemoryError:
            raise ResourceError(
                f"out of GPU memory at step {run.pos.step + 1} ({torch.cuda.get_device_name(info.device)}): lower "
                f"--batch-size (use --accumulate for the same effective batch), --max-size, --num-src or --planes; "
                f"the last checkpoint is {last}") from None
        finally:
            run.summary["steps"] = run.pos.step
    finally:
        if logger is not None:
            logger.close()
        if source is not None:
            source.close()
        distributed.teardown(info)
