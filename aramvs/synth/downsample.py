"""Training batches at half size: the same views seen at half the resolution.

A model trained only at one size learns that size's parallax per depth interval. Batches
downsampled by two give it the smaller sizes' geometry from the same rendered scenes, with
labels that stay exact:

* images: the mean of each 2x2 block (a box filter: a rendered image at half size with four
  times the samples per pixel);
* intrinsics: in the code base's pixel-centre convention (``x = 0`` is the centre of the
  first pixel) the block (i, j) is centred on full-size pixel (2i + 0.5, 2j + 0.5), so
  ``f' = f / 2`` and ``c' = (c + 0.5) / 2 - 0.5``;
* depth: the harmonic mean of the block's four depths, which is the depth at the block's
  centre exactly on any plane (inverse depth is affine in the image over a plane). Blocks
  with an invalid or unsupervised pixel, or whose depths spread by more than
  ``max_spread`` of their mean (an edge: no single depth is right there), are left
  unsupervised.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from aramvs.errors import ConfigError

#: The keys of a training batch that :func:`half_size_batch` knows how to halve or keep.
BATCH_KEYS = ("images", "intrinsics", "extrinsics", "depth_range", "depth", "mask")


def half_intrinsics(K: torch.Tensor) -> torch.Tensor:
    """Intrinsics [..., 3, 3] of the images downsampled by two with 2x2 block means."""
    out = K.clone()
    out[..., 0, 0] = K[..., 0, 0] / 2
    out[..., 0, 1] = K[..., 0, 1] / 2
    out[..., 1, 1] = K[..., 1, 1] / 2
    out[..., 0, 2] = (K[..., 0, 2] + 0.5) / 2 - 0.5
    out[..., 1, 2] = (K[..., 1, 2] + 0.5) / 2 - 0.5
    return out


def half_depth(depth: torch.Tensor, mask: torch.Tensor, max_spread: float = 0.02) -> tuple[torch.Tensor, torch.Tensor]:
    """Depth [B, H, W] and its supervision mask at half size (see the module docstring).

    Returns:
        (depth [B, H/2, W/2] with 0 where unsupervised, mask [B, H/2, W/2] bool).
    """
    B, H, W = depth.shape
    blocks = depth.reshape(B, H // 2, 2, W // 2, 2)
    ok = mask.reshape(B, H // 2, 2, W // 2, 2).all(dim=4).all(dim=2) & (blocks > 0).all(dim=4).all(dim=2)
    d = 1.0 / (1.0 / blocks).mean(dim=(2, 4))  # a block with a 0 gives 1 / inf = 0; it is not ok anyway
    ok &= blocks.amax(dim=(2, 4)) - blocks.amin(dim=(2, 4)) <= max_spread * d
    return torch.where(ok, d, torch.zeros_like(d)), ok


def half_size_batch(batch: dict, max_spread: float = 0.02) -> dict:
    """A training batch (``images [B, V, 3, H, W]``, ``intrinsics [B, V, 3, 3]``, ``depth`` and
    ``mask [B, H, W]``, ``extrinsics``, ``depth_range``) at half its size.

    Raises:
        ConfigError: odd image sizes, or keys this function does not know.
    """
    unknown = sorted(set(batch) - set(BATCH_KEYS))
    if unknown:
        raise ConfigError(f"half-size batch: unknown keys {unknown} (known: {list(BATCH_KEYS)})")
    B, V, C, H, W = batch["images"].shape
    if H % 2 or W % 2:
        raise ConfigError(f"half-size batch: the images must have even sizes, got {W}x{H}")
    images = F.avg_pool2d(batch["images"].reshape(B * V, C, H, W), 2).reshape(B, V, C, H // 2, W // 2)
    depth, mask = half_depth(batch["depth"], batch["mask"], max_spread)
    return {"images": images, "intrinsics": half_intrinsics(batch["intrinsics"]), "extrinsics": batch["extrinsics"],
            "depth_range": batch["depth_range"], "depth": depth, "mask": mask}
