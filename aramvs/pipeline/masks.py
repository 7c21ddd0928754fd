"""Object-mask scores of a reconstruction folder (:mod:`aramvs.eval.masks` on files).

Reads the per-view kept-pixel masks that ``aramvs fuse`` writes (``<cloud>_masks/``), the
fused PLY, the cameras of the scene the reconstruction was made from, and the object masks,
which only this scorer reads (inference and fusion never see them). Object masks of another
resolution (DTU's 1600x1200 ``masks/`` for the 640x512 crop) are brought to the scene's by
:func:`aramvs.eval.masks.resize_crop_mask` with the config's scale and offset.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aramvs.errors import SceneFormatError


@dataclass(frozen=True)
class MaskScoreConfig:
    """How object masks map onto the reconstructed views, and the hull's view requirement.

    Attributes:
        scale: resize factor from the masks to the scene's images (DTU 640x512: 0.5).
        offset: (x0, y0) of the crop after resizing (DTU 640x512: (80, 44)).
        min_views: a fused point is scored by the hull when it lands in at least this many
            images (default 3).
    """

    scale: float = 0.5
    offset: tuple[int, int] = (80, 44)
    min_views: int = 3


#: The mapping of DTU's 1600x1200 masks to the MVSNet 640x512 crop (``dtu_scan24_640x512``).
DTU_640x512 = MaskScoreConfig()


def load_object_masks(masks_dir: str | Path, view_ids, size_wh: tuple[int, int],
                      config: MaskScoreConfig = DTU_640x512) -> dict[int, np.ndarray]:
    """``{view: bool [H, W]}`` object masks of ``view_ids`` at ``size_wh`` (``{id:08d}.png``)."""
    from aramvs.data.images import read_mask
    from aramvs.eval.masks import resize_crop_mask

    masks_dir = Path(masks_dir)
    out = {}
    for vid in view_ids:
        p = masks_dir / f"{vid:08d}.png"
        if not p.is_file():
            raise SceneFormatError(p, f"view {vid}: object mask missing")
        m = read_mask(p)
        if (m.shape[1], m.shape[0]) == tuple(size_wh):
            out[vid] = m
        else:
            try:
                out[vid] = resize_crop_mask(m, config.scale, config.offset, size_wh)
            except ValueError as e:
                raise SceneFormatError(p, f"view {vid}: {e}") from None
    return out


def score_mask_folder(cloud_ply: str | Path, scene_dir: str | Path, masks_dir: str | Path, *,
                      kept_dir: str | Path | None = None, config: MaskScoreConfig = DTU_640x512,
                      device=None) -> dict:
    """The three mask scores of one fused reconstruction.

    Args:
        cloud_ply: the fused cloud (``aramvs fuse`` / ``reconstruct`` output).
        scene_dir: the scene it was reconstructed from (its cameras carve the hull; all its
            views are used).
        masks_dir: object masks ``{id:08d}.png`` (any resolution mapped by ``config``).
        kept_dir: the per-view kept masks (default: ``<cloud>_masks/`` beside the PLY).
        device: where the visual-hull test runs (None: NumPy; a torch device, e.g. "cuda").

    Returns:
        {"coverage", "precision", "hull_share", "views", per-view "per_view": [...],
        counts}.
    """
    from aramvs.data.images import read_mask
    from aramvs.data.scene import Scene
    from aramvs.eval.masks import PixelMaskScores, hull_scores, pixel_mask_scores
    from aramvs.pointcloud import read_ply

    cloud_ply = Path(cloud_ply)
    kept_dir = Path(kept_dir) if kept_dir else cloud_ply.with_name(cloud_ply.stem + "_masks")
    kept_files = sorted(p for p in kept_dir.glob("*.png") if p.stem.isdigit()) if kept_dir.is_dir() else []
    if not kept_files:
        raise SceneFormatError(kept_dir, "no per-view kept masks (written by aramvs fuse beside the PLY)")
    scene = Scene.load(scene_dir)
    H, W = scene.image_size
    ids = sorted(scene.views)
    obj = load_object_masks(masks_dir, ids, (W, H), config)
    total = PixelMaskScores(0, 0, 0)
    per_view = []
    for p in kept_files:
        vid = int(p.stem)
        if vid not in obj:
            raise SceneFormatError(p, f"view {vid} is not a view of {scene_dir}")
        kept = read_mask(p)
        if kept.shape != (H, W):
            raise SceneFormatError(p, f"view {vid}: kept mask {kept.shape[1]}x{kept.shape[0]} does not match the "
                                      f"scene's {W}x{H} images (reconstruct without --max-size)")
        s = pixel_mask_scores(kept, obj[vid], where=str(p))
        per_view.append({"view": vid, "coverage": s.coverage, "precision": s.precision})
        total = total + s
    points, _ = read_ply(cloud_ply)
    Ks = np.stack([scene.views[v].camera.K for v in ids])
    Es = np.stack([scene.views[v].camera.E for v in ids])
    hull = hull_scores(points, Ks, Es, np.stack([obj[v] for v in ids]), min_views=config.min_views, device=device)
    return {**total.to_dict(), **hull.to_dict(), "views": len(kept_files), "hull_views": len(ids),
            "per_view": per_view}
