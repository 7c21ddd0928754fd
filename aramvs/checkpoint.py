"""Checkpoints: written atomically, loaded with ``weights_only=True``, validated.

A checkpoint is a plain dict of tensors and primitive containers (nothing that needs
unpickling of arbitrary classes):

    format        "aramvs-checkpoint"
    version       1
    model_config  ModelConfig.to_dict()
    model         state_dict (tensors)
    step, epoch, epoch_samples   training position (global samples consumed this epoch)
    optimizer, scheduler, scaler (optional) state dicts
    rng           {"torch": ByteTensor, "cuda": [ByteTensor, ...]} (optional)
    train_config  TrainConfig as a dict (optional)
    meta          free-form primitives (metrics, command line, data seed ...)

Files from users are untrusted: anything ``torch.load(weights_only=True)`` refuses, or that
does not have this layout, raises :class:`aramvs.errors.CheckpointError` naming the file.
"""
from __future__ import annotations

import pickle
import sys
import zipfile
from pathlib import Path
from typing import Any

import torch

from aramvs.errors import CheckpointError
from aramvs.fsutil import atomic_path

FORMAT = "aramvs-checkpoint"
VERSION = 1


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` (see the module docstring) atomically to ``path``."""
    path = Path(path)
    data = {"format": FORMAT, "version": VERSION, **payload}
    with atomic_path(path) as tmp:
        torch.save(data, tmp)
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load and validate a checkpoint with ``weights_only=True``.

    Raises:
        CheckpointError: missing file, not a torch file, refused by the safe unpickler, or
            not an aramvs checkpoint; the message names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(f"{path}: refused to load (only plain tensors and containers are accepted "
                              f"from checkpoint files, weights_only=True): {first}") from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, OSError, ValueError, AttributeError, TypeError) as e:
        raise CheckpointError(f"{path}: not a readable torch checkpoint ({type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else ''})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not an aramvs checkpoint (no 'format': {FORMAT!r} entry)")
    if data.get("version") != VERSION:
        raise CheckpointError(f"{path}: checkpoint version {data.get('version')!r} is not supported (expected {VERSION})")
    for key in ("model_config", "model"):
        if not isinstance(data.get(key), dict):
            raise CheckpointError(f"{path}: checkpoint has no {key!r} dict")
    return data


def file_sha256(path: str | Path) -> str:
    """The sha256 of a file (a checkpoint's identity in inference and label fingerprints)."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def build_model(ckpt: dict[str, Any], *, backend: str = "auto", where: str | Path = "<checkpoint>"):
    """The :class:`ARAIMVSNet` a checkpoint describes, with its weights loaded.

    Args:
        ckpt: a dict from :func:`load_checkpoint`. Configs of older checkpoints that still
            hold a kernel "backend" load too (the key is ignored).
        backend: kernel backend of the network ("auto", "warp", "torch"): a runtime choice,
            not stored in the checkpoint.
    """
    from aramvs.errors import ConfigError
    from aramvs.model import ARAIMVSNet, ModelConfig

    try:
        cfg = ModelConfig.from_dict(dict(ckpt["model_config"]))
    except (ConfigError, TypeError, ValueError) as e:
        raise CheckpointError(f"{where}: bad model_config in checkpoint: {e}") from None
    model = ARAIMVSNet(cfg, backend=backend)
    try:
        model.load_state_dict(ckpt["model"], strict=True)
    except RuntimeError as e:
        raise CheckpointError(f"{where}: weights do not match the model ({str(e).splitlines()[0]})") from None
    return model


def load_weights(model: torch.nn.Module, weights: dict[str, Any], where: str | Path = "<checkpoint>") -> list[str]:
    """Load ``weights`` into ``model``, leaving out those of modules the model does not have.

    For a model built with a component turned off (``--no-adrp`` has no scale network)
    from the weights of the full one. Every weight the model has must be there with its
    shape, else a CheckpointError names ``where``. Returns the names left out; a note on
    stderr lists their modules.
    """
    own = model.state_dict()
    extra = sorted(k for k in weights if k not in own)
    try:
        model.load_state_dict({k: v for k, v in weights.items() if k in own})
    except RuntimeError as e:
        detail = "; ".join(line.strip() for line in str(e).splitlines()[:2])
        raise CheckpointError(f"{where}: weights do not match the model configuration ({detail[:300]})") from None
    if extra:
        mods = sorted({".".join(k.split(".")[:2]) for k in extra})
        print(f"note: {where}: {len(extra)} weights of modules this model configuration does not have "
              f"are left out ({', '.join(mods)})", file=sys.stderr)
    return extra


def export_model(src: str | Path, dst: str | Path, meta: dict[str, Any] | None = None) -> Path:
    """Write a weights-only copy of a training checkpoint (no optimizer / RNG state).

    The result loads with :func:`load_checkpoint` / :func:`build_model`; ``meta`` (training
    command, data seeds, metrics ...) is stored with it.
    """
    ck = load_checkpoint(src)
    payload = {"model_config": ck["model_config"], "model": ck["model"], "step": ck.get("step", 0),
               "epoch": ck.get("epoch", 0), "epoch_samples": 0, "train_config": ck.get("train_config"),
               "meta": {**(ck.get("meta") or {}), **(meta or {})}}
    return save_checkpoint(dst, payload)
