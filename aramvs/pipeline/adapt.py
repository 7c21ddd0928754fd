"""Adapt a model to one scene without depth: self-supervised training on its own images.

The images carry the signal: a correct depth map makes every source view, warped into the
reference, look like the reference (:func:`aramvs.model.photometric_loss`). Adaptation is
an ordinary self-supervised training run (:func:`aramvs.train.train`, one loop) on the
scene's views, started from a checkpoint, with a constant learning rate. With pseudo-labels
the depths the starting model's views agree on (fused with the default thresholds) are
trained towards as well.

Layout of the output folder (nothing else is written; the scene is only read):

    OUT/adapted.pt          the adapted weights (a normal checkpoint, ``weights_only`` loadable)
    OUT/adapt_loss.png      the loss curve
    OUT/adapt_log.jsonl     one record per step (loss and its terms)
    OUT/adapt.json          what was adapted: the scene, the starting checkpoint, the settings
    OUT/tb/                 TensorBoard scalars (when tensorboard is installed)
    OUT/ckpt/last.pt        the training state, written atomically every ``ckpt_every``
                            steps and on Ctrl-C / SIGTERM: running the same adaptation again
                            continues from it with its stored settings (more steps: raise
                            ``steps``)
    OUT/pseudo/             with ``pseudo_labels``: the starting model's depth maps and the
                            labelled copy of the scene (links to its images, cams and
                            pair.txt, plus depths/), see :mod:`aramvs.pipeline.pseudo`
"""
from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

from aramvs.errors import CheckpointError, ConfigError

ADAPT_LOG = "adapt_log.jsonl"
#: StepLR "epochs" of an adaptation: never reached, the run stops at ``steps``.
_EPOCHS = 10 ** 9


@dataclass(frozen=True)
class AdaptConfig:
    """Settings of an adaptation.

    Attributes:
        steps: optimizer steps in total (>= 1); a rerun with more steps continues. 100 by
            default: on DTU scan 24 the coverage gain is reached by about 60 steps, holds to
            100 and falls by 200 (training/LOG.md, 2026-12-21).
        lr: constant learning rate of ``optimizer``.
        optimizer: "adam" (default), "rmsprop" or "sgd".
        num_src: source views per reference (best of pair.txt; default 4, as inference uses).
            A scene whose pair.txt lists fewer for every view adapts with as many as its
            best-listed view has (with a warning).
        max_size: resize images so the longer side is at most this (None: native).
        batch_size: references per step.
        freeze_bn: keep BatchNorm statistics frozen (small batches of one scene).
        smoothness_weight: weight of the edge-aware depth smoothness.
        synth_ratio: share of steps taking a supervised synthetic batch (0: none).
        synth: world families of those batches (default: all four).
        synth_size: (width, height) of the synthetic batches.
        ckpt_every: steps between saved training states.
        seed: seeds the order of the views.
        pseudo_labels: first label the scene with the starting model's consensus depths
            (:mod:`aramvs.pipeline.pseudo`: inferred, fused with the default consistency
            thresholds, written to ``OUT/pseudo``) and add a depth loss towards them.
        pseudo_weight: weight of that depth loss (in depth intervals, as the supervised loss)
            against the photometric loss.
    """

    steps: int = 100
    lr: float = 1e-4
    optimizer: str = "adam"
    num_src: int = 4
    max_size: int | None = None
    batch_size: int = 1
    freeze_bn: bool = True
    smoothness_weight: float = 1e-3
    synth_ratio: float = 0.0
    synth: tuple[str, ...] = ()
    synth_size: tuple[int, int] = (320, 256)
    ckpt_every: int = 10
    seed: int = 0
    pseudo_labels: bool = False
    pseudo_weight: float = 0.1

    def __post_init__(self):
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise ConfigError(f"adapt: --steps must be an integer >= 1, got {self.steps!r}")
        if isinstance(self.ckpt_every, bool) or not isinstance(self.ckpt_every, int) or self.ckpt_every < 1:
            raise ConfigError(f"adapt: --adapt-ckpt-every must be an integer >= 1, got {self.ckpt_every!r}")
        if not self.lr > 0:
            raise ConfigError(f"adapt: --adapt-lr must be positive, got {self.lr}")
        if isinstance(self.num_src, bool) or not isinstance(self.num_src, int) or self.num_src < 1:
            raise ConfigError(f"adapt: --adapt-num-src must be an integer >= 1, got {self.num_src!r}")
        if isinstance(self.pseudo_weight, bool) or not (isinstance(self.pseudo_weight, (int, float))
                                                        and self.pseudo_weight > 0):
            raise ConfigError(f"adapt: --pseudo-weight must be a positive number, got {self.pseudo_weight!r}")

    def train_config(self, scene_dir: Path, out_dir: Path, *, device: str):
        """The :class:`~aramvs.train.TrainConfig` of this adaptation (with ``pseudo_labels``
        it trains on the labelled copy ``OUT/pseudo/scene`` of the scene)."""
        from aramvs.synth.config import WORLD_FAMILIES
        from aramvs.train import TrainConfig

        synth = tuple(self.synth) or (tuple(WORLD_FAMILIES) if self.synth_ratio > 0 else ())
        views = TrainConfig.synth_views  # the synthetic batches' scenes (passed below: checked = used)
        if synth and self.num_src >= views:
            raise ConfigError(f"adapt: --adapt-num-src {self.num_src} with --synth-ratio {self.synth_ratio}: "
                              f"the synthetic batches' scenes have {views} views, so at most {views - 1} "
                              f"sources")
        return TrainConfig(
            data=(str(pseudo_scene(out_dir) if self.pseudo_labels else scene_dir),), out_dir=str(out_dir),
            self_supervised=True, synth_ratio=self.synth_ratio,
            pseudo_weight=self.pseudo_weight if self.pseudo_labels else 0.0,
            synth=synth, synth_size=tuple(self.synth_size), synth_views=views, smoothness_weight=self.smoothness_weight,
            freeze_bn=self.freeze_bn, num_src=self.num_src, max_size=self.max_size, batch_size=self.batch_size,
            epochs=_EPOCHS, max_steps=self.steps, optimizer=self.optimizer, lr=self.lr, lr_gamma=1.0,
            seed=self.seed, log_every=1, image_every=10 ** 9, ckpt_every=self.ckpt_every, device=device,
            progress=False, log_name=ADAPT_LOG)


def pseudo_scene(out_dir: Path) -> Path:
    """Where an adaptation with pseudo-labels keeps its labelled copy of the scene."""
    return Path(out_dir) / "pseudo" / "scene"


#: TrainConfig fields a resumed adaptation takes from the call, not from the stored state.
_PER_CALL = ("max_steps", "device", "progress", "out_dir")


def _check_paths(scene_dir: Path, out: Path):
    """Checks the scene and the output folder; returns the loaded scene."""
    from aramvs.data.scene import Scene

    scene = Scene.load(scene_dir)  # cameras, images and pairs must be readable (errors name the file)
    s, o = scene_dir.resolve(), out.resolve()
    if o == s or s in o.parents:
        raise ConfigError(f"adapt: --out {out} lies inside the scene {scene_dir}; choose a folder outside it "
                          f"(the scene is never written to)")
    if o.exists() and not o.is_dir():
        raise ConfigError(f"adapt: --out {out} exists and is not a folder")
    return scene


def _most_sources(scene) -> int:
    """The most source views any reference view of ``scene`` has (0 without pairs)."""
    return max((len(scene.sources(ref)) for ref in scene.references), default=0)


def _resume_state(out: Path, scene_dir: Path) -> dict | None:
    """The saved training state of an earlier adaptation in ``out`` of this scene, if any."""
    from aramvs.checkpoint import load_checkpoint

    last = out / "ckpt" / "last.pt"
    if not last.is_file():
        if (out / "adapted.pt").exists():
            raise ConfigError(f"adapt: {out / 'adapted.pt'} exists but no training state ({last}) to continue; "
                              f"choose another --out")
        return None
    state = load_checkpoint(last)
    tc = state.get("train_config")
    if not isinstance(tc, dict) or tc.get("log_name") != ADAPT_LOG or "optimizer" not in state:
        raise ConfigError(f"adapt: {out} holds another training run ({last}); choose another --out")
    stored = [str(Path(d).resolve()) for d in tc.get("data", [])]
    if stored == [str(pseudo_scene(out).resolve())]:  # labelled copy: the scene is the one adapt.json names
        try:
            stored = [str(Path(json.loads((out / "adapt.json").read_text(encoding="utf-8"))["scene"]).resolve())]
        except (OSError, ValueError, KeyError, TypeError):
            stored = []
    if stored != [str(scene_dir.resolve())]:
        raise ConfigError(f"adapt: {out} holds the adaptation to another scene ({tc.get('data')}); choose "
                          f"another --out")
    return state


def adapt_scene(scene_dir: str | Path, out_dir: str | Path, config: AdaptConfig = AdaptConfig(), *,
                init_checkpoint: str | Path, device: str = "auto", backend: str = "auto",
                progress: bool = True) -> dict:
    """Adapt the model of ``init_checkpoint`` to one scene; resumes an interrupted run.

    Args:
        scene_dir: a calibrated scene (images/, cams/, pair.txt); depth maps are not used.
        out_dir: the output folder (see the module docstring); not inside the scene.
        config: the adaptation settings.
        init_checkpoint: the checkpoint to start from (its model config is used).
        device: "auto", "cpu", "cuda", ...
        backend: kernel backend of the network.
        progress: a tqdm bar over the steps.

    Returns:
        {"checkpoint": OUT/adapted.pt, "steps", "first_loss", "last_loss", "resumed_from" (the
        step an earlier run had reached, or None), "seconds" (of this call's training),
        "seconds_per_step" (mean over the steps run now; None when none ran), "log", "plot"}.

    Raises:
        ConfigError, SceneFormatError, CheckpointError: bad settings, scene, checkpoint or
            an output folder holding something else.
        aramvs.train.loop.Interrupted: SIGINT/SIGTERM; the state was saved, run again to
            continue.
    """
    import time

    from aramvs.checkpoint import export_model, load_checkpoint
    from aramvs.model import ModelConfig
    from aramvs.train import train

    scene_dir, out = Path(scene_dir), Path(out_dir)
    most = _most_sources(_check_paths(scene_dir, out))
    state = _resume_state(out, scene_dir)
    if 0 < most < config.num_src:
        from dataclasses import replace

        if state is None:
            warnings.warn(f"adapt: {scene_dir / 'pair.txt'} lists at most {most} usable source view(s) per view; "
                          f"adapting with {most} instead of --adapt-num-src {config.num_src}", stacklevel=2)
        config = replace(config, num_src=most)
    start = int(state["step"]) if state is not None else 0
    cfg = config.train_config(scene_dir, out, device=device)
    if state is not None:
        from aramvs.train import TrainConfig

        asked = cfg
        stored = dict(state["train_config"], **{k: getattr(asked, k) for k in _PER_CALL})
        stored["max_steps"] = max(config.steps, start)
        cfg = TrainConfig.from_dict(stored)
        ignored = _ignored_settings(asked, cfg)
        if ignored:
            warnings.warn(f"adapt: {out} continues an adaptation with its stored settings; this run's "
                          f"{', '.join(ignored)} are not used (choose another --out to adapt with them)",
                          stacklevel=2)
        mcfg = ModelConfig.from_dict(state["model_config"])
    else:
        init = load_checkpoint(init_checkpoint)
        try:
            mcfg = ModelConfig.from_dict(dict(init["model_config"]))
        except (ConfigError, TypeError, ValueError) as e:
            raise CheckpointError(f"{init_checkpoint}: bad model_config in checkpoint: {e}") from None
        from dataclasses import asdict

        from aramvs.fsutil import write_text_atomic

        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out / "adapt.json", json.dumps({"scene": str(scene_dir), "init_checkpoint":
                                                          str(init_checkpoint), "config": asdict(config)}, indent=1))
        if config.pseudo_labels:
            _label(scene_dir, out, init, init_checkpoint, config, device=device, backend=backend, progress=progress)
    if state is not None and start < config.steps:
        _record_steps(out / "adapt.json", config.steps)
    t0 = time.perf_counter()
    ran = 0
    if start < config.steps:
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=config.steps, initial=start, desc=f"adapt {scene_dir.name}", unit="step",
                       dynamic_ncols=True)

        def tick(step: int) -> None:
            if bar is not None:
                bar.update(1)

        try:
            train(mcfg, cfg, resume=state is not None, init_weights=None if state is not None else str(init_checkpoint),
                  backend=backend, after_step=tick)
        finally:
            if bar is not None:
                bar.close()
        ran = config.steps - start
    seconds = time.perf_counter() - t0
    last = out / "ckpt" / "last.pt"
    steps = int(load_checkpoint(last)["step"])
    try:
        origin = json.loads((out / "adapt.json").read_text(encoding="utf-8"))["init_checkpoint"]
    except (OSError, ValueError, KeyError):
        origin = str(init_checkpoint)
    if ran or not (out / "adapted.pt").is_file():
        export_model(last, out / "adapted.pt", meta={"adapted_to": str(scene_dir), "adapt_steps": steps,
                                                      "adapted_from": origin})
    records = _log_records(out / ADAPT_LOG)
    plot = write_loss_plot(records, out / "adapt_loss.png", title=f"adaptation to {scene_dir.name}")
    losses = [r["loss"] for r in records]
    return {"checkpoint": str(out / "adapted.pt"), "steps": steps, "resumed_from": start if state else None,
            "first_loss": losses[0] if losses else None, "last_loss": losses[-1] if losses else None,
            "seconds": seconds,
            "seconds_per_step": seconds / ran if ran else None, "log": str(out / ADAPT_LOG), "plot": str(plot)}


def _label(scene_dir: Path, out: Path, init: dict, init_checkpoint, config: AdaptConfig, *, device: str,
           backend: str, progress: bool) -> dict:
    """Pseudo-labels of the scene by the starting model (``OUT/pseudo``; reused when there)."""
    from aramvs.checkpoint import build_model, file_sha256
    from aramvs.devices import resolve_device
    from aramvs.pipeline.pseudo import PseudoLabelConfig, pseudo_label_scene

    dev = resolve_device(device)
    model = build_model(init, backend=backend, where=init_checkpoint).to(dev).eval()
    res = pseudo_label_scene(scene_dir, pseudo_scene(out).parent, model,
                             PseudoLabelConfig(num_src=config.num_src, max_size=config.max_size),
                             model_id=file_sha256(init_checkpoint), device=dev, backend=backend, progress=progress)
    del model
    if not res["labelled"] > 0:
        raise ConfigError(f"adapt: --pseudo-labels: no pixel of {scene_dir} is consistent across its views with "
                          f"the starting model; adapt without --pseudo-labels")
    return res


def _ignored_settings(asked, stored) -> list[str]:
    """"name value (stored value)" of each setting of ``asked`` (the TrainConfig this call would
    adapt with) that differs from ``stored`` (the resumed run's)."""
    from dataclasses import fields

    return [f"{f.name} {getattr(asked, f.name)!r} (stored {getattr(stored, f.name)!r})" for f in fields(asked)
            if f.name not in _PER_CALL and getattr(asked, f.name) != getattr(stored, f.name)]


def _record_steps(path: Path, steps: int) -> None:
    """A resumed adaptation asked for more steps: ``adapt.json`` says so (its other settings are
    the stored ones the run continues with). Left alone when unreadable."""
    from aramvs.fsutil import write_text_atomic

    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        if record["config"]["steps"] >= steps:
            return
        record["config"]["steps"] = steps
    except (OSError, ValueError, KeyError, TypeError):
        return
    write_text_atomic(path, json.dumps(record, indent=1))


def _log_records(path: Path) -> list[dict]:
    out = []
    if path.is_file():
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                rec = json.loads(line)
            except ValueError:
                break
            if "loss" in rec:
                out.append(rec)
    return out


def write_loss_plot(records: list[dict], path: Path, *, title: str) -> Path:
    """The loss per step (and its running median of 10) as a PNG."""
    import statistics

    from aramvs.viz import write_png
    from aramvs.viz.plot import line_plot

    steps = [r["step"] for r in records]
    loss = [r["loss"] for r in records]
    med = [statistics.median(loss[max(0, i - 9):i + 1]) for i in range(len(loss))]
    img = line_plot({"loss": (steps, loss), "median of 10": (steps, med)}, title=title, xlabel="step",
                    ylabel="loss")
    return write_png(path, img)
