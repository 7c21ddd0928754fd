"""Validation curves during training: fixed scenes of the synthetic validation split.

The validation items (scenes from :data:`aramvs.synth.splits.SPLITS` "val", evenly spaced
references, their best sources, a fixed depth-range margin) are rendered once on the
training device and evaluated every ``val_every`` steps with the evaluation table's depth
interval (:func:`aramvs.eval.depth.percentile_interval`): EPE, e1, e3, abs-rel of the final
stage, pooled over pixels, overall and per family. The scores are taken in float32 without
TF32 (:func:`aramvs.devices.exact_float32`) and, unless ``amp`` is asked for, without
autocast, so a GPU run's curve reads the same as ``training/validate.py`` on the CPU.
"""
from __future__ import annotations

from contextlib import nullcontext

import torch

from aramvs.devices import exact_float32
from aramvs.eval.depth import DepthMetricsConfig, depth_error_sums, metrics_from_sums, percentile_interval
from aramvs.train.config import TrainConfig


class Validator:
    """Evaluates a model on the run's fixed validation items."""

    def __init__(self, cfg: TrainConfig, device: torch.device, *, amp: bool = False):
        from aramvs.synth.stream import validation_stream
        from aramvs.train.sources import stream_config

        stream = validation_stream(stream_config(cfg), cfg.val_scenes, device)
        self.items = stream.fixed_items(cfg.val_refs)
        stream.close()
        self.amp = amp
        self.device = device
        self.config = DepthMetricsConfig()

    @torch.no_grad()
    def run(self, model: torch.nn.Module, num_stages: int = 4) -> dict:
        """{"all": metrics, "<family>": metrics, ...} of the final stage (e1/e3/EPE in intervals)."""
        was_training = model.training
        model.eval()
        sums: dict[str, torch.Tensor] = {}
        try:
            for it in self.items:
                ctx = torch.autocast("cuda", dtype=torch.bfloat16) if self.amp else nullcontext()
                with exact_float32(), ctx:
                    out = model(it["images"][None], it["intrinsics"][None], it["extrinsics"][None],
                                it["depth_range"][None], num_stages=num_stages)
                pred = out["depth"].float()
                s = out["stages"][-1]["stride"]
                gt = it["depth"][None, ::s, ::s]
                mask = it["mask"][None, ::s, ::s]
                unit = percentile_interval(it["depth"])
                row = depth_error_sums(pred, gt, mask=mask, depth_interval=unit, config=self.config)[0]
                fam = it["scene"].rsplit("_s", 1)[0]
                for key in ("all", fam):
                    sums[key] = sums.get(key, 0) + row
        finally:
            model.train(was_training)
        return {k: metrics_from_sums(v, self.config) for k, v in sums.items()}
