"""Pseudo-labels of a scene: the depths its views agree on, as depth maps to train on.

The starting model infers every view of the scene; the depth maps are fused with the
geometric consistency check (:func:`aramvs.ops.fusion.fuse_depth_maps`, the default DTU
thresholds); where a reference pixel is kept, its label is the mean of its own depth and
the consistent sources' reprojected depths (``point_average="depth"``: the fused point stays
on the reference ray). Every other pixel is unlabelled (0). These are the depths that the
fusion accepts, averaged over the views that agree on them: training towards them teaches
the network the scene's consensus, while the photometric loss keeps its signal on the
pixels the views do not yet agree on (the self-training step of pseudo-label MVS work).

Layout (under the folder given, e.g. ``OUT/pseudo`` of an adaptation; the scene is only
read):

    depth/            the starting model's outputs (``aramvs infer`` layout, resumable)
    scene/images      link to the scene's images/
    scene/cams        link to the scene's cams/
    scene/pair.txt    link to the scene's pair.txt
    scene/depths/     {id:08d}.pfm pseudo-label depth maps at the images' size (0 = none)
    labels.json       settings (model, fusion thresholds) and the labelled share per view;
                      written last: a folder holding it is complete and is reused
"""
from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from aramvs.errors import ConfigError
from aramvs.ops.fusion import FusionConfig

LABELS = "labels.json"


def _default_fusion() -> FusionConfig:
    return FusionConfig(point_average="depth")


@dataclass(frozen=True)
class PseudoLabelConfig:
    """Settings of :func:`pseudo_label_scene`.

    Attributes:
        num_src: source views per reference when inferring (as inference uses: 4).
        max_size: resize images so the longer side is at most this (None: native), as the
            adaptation trains at.
        fusion: the consistency thresholds deciding which pixels get a label; its
            ``point_average`` must be "depth" (labels on the reference rays). Default: the
            default fusion settings (1 px, 1 %, 3 consistent views).
    """

    num_src: int = 4
    max_size: int | None = None
    fusion: FusionConfig = field(default_factory=_default_fusion)

    def __post_init__(self):
        if isinstance(self.num_src, bool) or not isinstance(self.num_src, int) or self.num_src < 1:
            raise ConfigError(f"pseudo-labels: num_src must be an integer >= 1, got {self.num_src!r}")
        if self.fusion.point_average != "depth":
            raise ConfigError(f"pseudo-labels: fusion.point_average must be 'depth' (labels on the reference "
                              f"rays), got {self.fusion.point_average!r}")


def label_depths(points: torch.Tensor, masks: torch.Tensor, extrinsics: torch.Tensor) -> torch.Tensor:
    """Per-view depth maps of fused points: each kept pixel's point, in its own camera.

    Args:
        points: [P, 3] world points ordered by view, then row-major pixel (a
            :class:`~aramvs.ops.fusion.FusionResult`'s ``points``).
        masks: [N, H, W] bool kept pixels (its ``masks``; ``P == masks.sum()``).
        extrinsics: [N, 4, 4] world-to-camera.

    Returns:
        [N, H, W] float32: the points' camera-z at the kept pixels, 0 elsewhere.
    """
    if masks.dim() != 3 or points.dim() != 2 or points.shape[1] != 3:
        raise ValueError(f"label_depths: points [P, 3] and masks [N, H, W], got {list(points.shape)} and "
                         f"{list(masks.shape)}")
    N = masks.shape[0]
    if tuple(extrinsics.shape) != (N, 4, 4):
        raise ValueError(f"label_depths: extrinsics must be [{N}, 4, 4], got {list(extrinsics.shape)}")
    counts = masks.flatten(1).sum(1)
    if int(counts.sum()) != points.shape[0]:
        raise ValueError(f"label_depths: {points.shape[0]} points for {int(counts.sum())} kept pixels")
    out = torch.zeros(masks.shape, dtype=torch.float32, device=masks.device)
    view = torch.repeat_interleave(torch.arange(N, device=masks.device), counts)
    E = extrinsics.to(points.device, torch.float64)[view]
    z = (E[:, 2, :3] * points.double()).sum(1) + E[:, 2, 3]
    out[masks] = z.float()
    return out


def _fingerprint(config: PseudoLabelConfig, model_id: str | None, scene_dir: Path) -> dict:
    fp = {"scene": str(scene_dir.resolve()), "model_id": model_id, "num_src": config.num_src,
          "max_size": config.max_size, "fusion": asdict(config.fusion)}
    return json.loads(json.dumps(fp))  # as labels.json stores it (tuples become lists)


def _link(target: Path, link: Path) -> None:
    if link.is_symlink() or link.exists():
        if link.is_symlink() and Path(os.readlink(link)) == target:
            return
        raise ConfigError(f"pseudo-labels: {link} exists and is not a link to {target}; choose another --out")
    link.symlink_to(target, target_is_directory=target.is_dir())


def pseudo_label_scene(scene_dir: str | Path, out_dir: str | Path, model,
                       config: PseudoLabelConfig = PseudoLabelConfig(), *, model_id: str | None = None, device: str | torch.device = "cpu", backend: str = "auto",
                       progress: bool = True) -> dict:
    """Infer, fuse and write a scene's pseudo-labels into ``out_dir`` (see the module docstring).

    A folder already holding the labels of the same scene, model and settings is reused; one
    holding other labels is refused. An interrupted call resumes (inference skips finished
    views; the labels are written before ``labels.json``).

    Args:
        scene_dir: an MVSNet-layout scene (its own ``depths/``, if any, are never read).
        out_dir: the folder to write.
        model: the :class:`aramvs.model.ARAIMVSNet` to label with.
        config: the settings.
        model_id: identifies the weights (recorded; a different one is refused on reuse).

    Returns:
        {"scene": the labelled scene folder (``out_dir/scene``), "labelled": the share of
        pixels with a label, "views": per view {"view", "labelled"}, "reused": bool}.
    """
    from aramvs.data.pfm import write_pfm
    from aramvs.data.scene import Scene
    from aramvs.fsutil import write_text_atomic
    from aramvs.pipeline.fuse import fuse_depth_folder
    from aramvs.pipeline.infer import InferConfig, infer_scene

    scene_dir, out = Path(scene_dir), Path(out_dir)
    fp = _fingerprint(config, model_id, scene_dir)
    done = out / LABELS
    if done.is_file():
        rec = json.loads(done.read_text(encoding="utf-8"))
        if rec.get("fingerprint") != fp:
            raise ConfigError(f"pseudo-labels: {done} holds labels made with other settings or another model; "
                              f"choose another --out")
        return {**rec["result"], "reused": True}
    scene = Scene.load(scene_dir)
    out.mkdir(parents=True, exist_ok=True)
    infer_scene(scene_dir, model, out / "depth", InferConfig(num_src=config.num_src, max_size=config.max_size,
                                                             previews=False),
                device=device, progress=progress, model_id=model_id)
    ids, Es, res = fuse_depth_folder(out / "depth", config.fusion, scene_dir=scene_dir, device=device,
                                     backend=backend, progress=progress)
    labels = label_depths(res.points, res.masks, torch.from_numpy(Es)).cpu().numpy()
    labelled = out / "scene"
    (labelled / "depths").mkdir(parents=True, exist_ok=True)
    for name in ("images", "cams", "pair.txt"):
        _link((scene_dir / name).resolve(), labelled / name)
    H, W = scene.image_size
    import cv2

    views = []
    for vid, lab in zip(ids, labels):
        if lab.shape != (H, W):  # inferred at --max-size: back to the images' size (nearest keeps 0 = none)
            lab = cv2.resize(lab, (W, H), interpolation=cv2.INTER_NEAREST)
        write_pfm(labelled / "depths" / f"{vid:08d}.pfm", lab)
        views.append({"view": vid, "labelled": float((lab > 0).mean())})
    result = {"scene": str(labelled), "labelled": float(np.mean([v["labelled"] for v in views])), "views": views}
    write_text_atomic(done, json.dumps({"fingerprint": fp, "result": result}, indent=1))
    return {**result, "reused": False}
