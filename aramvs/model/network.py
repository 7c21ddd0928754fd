"""ARAI-MVSNet: ASPFNet features, four coarse-to-fine stages, ADRP and ADIA (paper Sec. 3).

Stage 1 (1/8): uniform planes over the camera range ``depth_range``.
Stage 2 (1/4): uniform planes over the ADRP range (one per image), or, with
``adrp=False``, the UCS-Net-style per-pixel range around the stage-1 depth.
Stages 3, 4 (1/2, 1/1): ADIA planes (``adia_mode``) around the previous depth and sigma.
Every stage builds a variance cost volume with its own projections
(``geometry.stage_projections``), regularises it with its own 3D U-Net and regresses depth,
sigma and confidence.

Choices beyond the paper (all in :class:`ModelConfig`): the previous depth and sigma are
detached before they set the next planes (authors' code); per-pixel ranges of stages 3-4 are
not clipped to the camera range (as in the authors' code; ADIA's lower bound
L - min(L, sigma) stays >= 0), and their sigma is floored at ``sigma_floor`` previous plane
spacings; the stage-2 ADRP range is guarded to lie inside the camera range.
"""
from __future__ import annotations

import torch
from torch import nn

from aramvs.geometry import stage_projections, upsample_to
from aramvs.model.adrp import ADRP
from aramvs.model.aspfnet import ASPFNet
from aramvs.model.camera_check import check_camera_values
from aramvs.model.config import STAGE_STRIDES, ModelConfig
from aramvs.model.stage import DepthStage, refine_hypotheses
from aramvs.ops import uniform_hypotheses


class ARAIMVSNet(nn.Module):
    """The whole network.

    Args:
        config: a :class:`ModelConfig` (default: the paper's training setting).
        backend: kernel backend of every op the network calls: "auto" (Warp on CUDA; on
            the CPU the faster one measured), "warp" or "torch". A runtime choice, not part
            of the config or the state dict; :attr:`backend` can be changed later.

    Call ``model(images, intrinsics, extrinsics, depth_range, num_stages=4)``; see
    :meth:`forward`.
    """

    def __init__(self, config: ModelConfig | None = None, *, backend: str = "auto"):
        super().__init__()
        self.config = config if config is not None else ModelConfig()
        cfg = self.config
        self.features = ASPFNet(cfg)
        self.stages = nn.ModuleList(DepthStage(c, cfg) for c in cfg.feature_channels)
        self.adrp = ADRP(cfg) if cfg.adrp else None
        self.backend = backend

    @property
    def backend(self) -> str:
        """Kernel backend of the network's ops ("auto" | "warp" | "torch")."""
        return self._backend

    @backend.setter
    def backend(self, value: str) -> None:
        from aramvs.errors import ConfigError
        from aramvs.runtime import BACKENDS

        if value not in BACKENDS:
            raise ConfigError(f"backend must be one of {BACKENDS}, got {value!r}")
        self._backend = value
        for stage in self.stages:
            stage.backend = value

    def extract_features(self, images: torch.Tensor) -> list[torch.Tensor]:
        """The four stages' feature maps of ``images`` [M, 3, H, W], coarse to fine:
        [M, C_k, H/s_k, W/s_k] for s_k = 8, 4, 2, 1 (``config.feature_channels``).

        Each image's maps depend on that image alone (in eval mode), so inference over a
        scene computes them once per image and hands them to :meth:`forward` for every
        reference that uses the image (:mod:`aramvs.pipeline.infer`).
        """
        return self.features(images)

    def feature_shapes(self, height: int, width: int) -> list[tuple[int, int, int]]:
        """The (C_k, H/s_k, W/s_k) of :meth:`extract_features`'s four maps for one image of
        ``height`` x ``width`` (multiples of ``config.image_multiple``), coarse to fine:
        their size known before any is computed (inference plans its feature pool with it)."""
        return [(c, height // s, width // s) for c, s in zip(self.config.feature_channels, STAGE_STRIDES)]

    def forward(self, images: torch.Tensor, intrinsics: torch.Tensor, extrinsics: torch.Tensor,
                depth_range: torch.Tensor, *, num_stages: int = 4,
                features: list[torch.Tensor] | None = None, check_values: bool = True) -> dict:
        """Depth of the reference view (view 0) of each batch item.

        Args:
            images: [B, N, 3, H, W] RGB in [0, 1], reference first, N >= 2; H and W
                multiples of ``config.image_multiple`` (64; see :func:`pad_to_multiple`).
            intrinsics: [B, N, 3, 3] at image resolution.
            extrinsics: [B, N, 4, 4] world-to-camera.
            depth_range: [B, 2] (min, max) of the reference camera, 0 < min < max.
            num_stages: run stages 1..num_stages only (1-4; the authors' curriculum).
            features: the views' feature maps, as ``extract_features`` returns them for
                ``images.reshape(B * N, 3, H, W)`` (at least ``num_stages`` of the four):
                given, the feature network is not run (eval mode only: in training
                BatchNorm would see other batches).
            check_values: check the camera and range values (:meth:`check_camera_values`),
                which reads one flag back from the device. False: the caller has checked
                them already (e.g. on its host copies, as inference does), and the pass then
                never waits for the device (it can be queued ahead, or captured in a CUDA graph).

        Returns:
            dict with
            "stages": list of per-stage dicts (coarse to fine), each with "depth", "sigma",
                "confidence", "hyp_min", "hyp_max", "spacing" ([B, h, w] at the stage's
                resolution), "range" ([B, 2] image-level min / max of the hypotheses) and
                "stride" (int: 8, 4, 2, 1);
            "depth", "sigma", "confidence": [B, H/s, W/s] of the last stage run;
            "confidence_per_stage": [B, num_stages, H/s, W/s] every stage's confidence
                upsampled to the last stage's grid (the authors filter by stage 1's);
            "stage2_range": [B, 2] the ADRP range and "alpha_beta": [B, 2] the normalised
                SCN scalars (only when stage 2 ran with ADRP);
            "num_stages": int.

        Raises:
            ValueError: bad shapes, sizes, dtypes, devices or depth ranges (the message
                names the argument).
        """
        self._check_inputs(images, intrinsics, extrinsics, depth_range, num_stages)
        if check_values:
            self.check_camera_values(intrinsics, extrinsics, depth_range)
        cfg = self.config
        B, N, _, H, W = images.shape
        dtype = images.dtype
        depth_range = depth_range.to(dtype)
        if features is None:
            feats = self.features(images.reshape(B * N, 3, H, W))
        else:
            self._check_features(features, B * N, H, W, num_stages, images.device)
            feats = features
        projs = stage_projections(intrinsics.double(), extrinsics.double(), STAGE_STRIDES)

        out: dict = {"stages": [], "num_stages": num_stages}
        prev = None
        for k in range(num_stages):
            f = feats[k]
            h, w = f.shape[-2:]
            f = f.reshape(B, N, *f.shape[1:])
            D = cfg.num_planes[k]
            if k == 0:
                hyp = uniform_hypotheses(depth_range[:, 0], depth_range[:, 1], D, (h, w))
            elif k == 1 and self.adrp is not None:
                r = self.adrp(images[:, 0], _maybe_detach(prev["depth"], cfg),
                              _maybe_detach(prev["sigma"], cfg), depth_range)
                out["stage2_range"] = r["range"]
                out["alpha_beta"] = r["alpha_beta"]
                hyp = uniform_hypotheses(r["range"][:, 0], r["range"][:, 1], D, (h, w))
            else:
                mode = cfg.adia_mode if k >= 2 else "off"
                hyp = refine_hypotheses(prev, (h, w), D, mode=mode, config=cfg, backend=self.backend)
            P = projs[k]
            res = self.stages[k](f[:, 0], f[:, 1:], P[:, 0], P[:, 1:], hyp)
            res["range"] = torch.stack([res["hyp_min"].flatten(1).amin(1), res["hyp_max"].flatten(1).amax(1)], 1)
            res["stride"] = STAGE_STRIDES[k]
            out["stages"].append(res)
            prev = res

        last = out["stages"][-1]
        out["depth"] = last["depth"]
        out["sigma"] = last["sigma"]
        out["confidence"] = last["confidence"]
        size = tuple(last["depth"].shape[-2:])
        out["confidence_per_stage"] = torch.stack(
            [upsample_to(s["confidence"], size) for s in out["stages"]], dim=1)
        return out

    # ------------------------------------------------------------------ checks
    def _check_inputs(self, images, intrinsics, extrinsics, depth_range, num_stages) -> None:
        for name, t in (("images", images), ("intrinsics", intrinsics), ("extrinsics", extrinsics),
                        ("depth_range", depth_range)):
            if not isinstance(t, torch.Tensor):
                raise ValueError(f"{name} must be a torch.Tensor, got {type(t).__name__}")
            if not t.is_floating_point():
                raise ValueError(f"{name} must be a floating-point tensor, got {t.dtype}")
            if t.device != images.device:
                raise ValueError(f"{name} is on {t.device} but images are on {images.device}")
        if images.dim() != 5 or images.shape[2] != 3:
            raise ValueError(f"images must be [B, N, 3, H, W], got {list(images.shape)}")
        B, N, _, H, W = images.shape
        if N < 2:
            raise ValueError(f"images must hold a reference and at least one source view (N >= 2), got N={N}")
        if images.dtype not in (torch.float32, torch.float64):
            raise ValueError(f"images must be float32 or float64, got {images.dtype}")
        m = self.config.image_multiple
        if H % m or W % m:
            raise ValueError(
                f"image height and width must be multiples of {m}, got {H}x{W} (H, W); pad them "
                f"with aramvs.model.pad_to_multiple(images, {m}) (bottom/right, intrinsics "
                f"unchanged) and cut the outputs back with aramvs.model.crop_to")
        if tuple(intrinsics.shape) != (B, N, 3, 3):
            raise ValueError(f"intrinsics must be [B, N, 3, 3] = [{B}, {N}, 3, 3], got {list(intrinsics.shape)}")
        if tuple(extrinsics.shape) != (B, N, 4, 4):
            raise ValueError(f"extrinsics must be [B, N, 4, 4] = [{B}, {N}, 4, 4], got {list(extrinsics.shape)}")
        if tuple(depth_range.shape) != (B, 2):
            raise ValueError(f"depth_range must be [B, 2] = [{B}, 2], got {list(depth_range.shape)}")
        if isinstance(num_stages, bool) or not isinstance(num_stages, int) or not 1 <= num_stages <= 4:
            raise ValueError(f"num_stages must be an int in 1..4, got {num_stages!r}")
        if self.training and any(m.training for m in self.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)):
            self._check_batchnorm_sizes(B, H, W, num_stages)  # not with frozen BatchNorm (eval mode)

    def _check_features(self, features, M: int, H: int, W: int, num_stages: int, device) -> None:
        if self.training:
            raise ValueError("features: precomputed feature maps are for eval mode only (model.eval())")
        if not isinstance(features, (list, tuple)) or len(features) < num_stages:
            raise ValueError(f"features must be a list of at least {num_stages} feature maps (coarse to fine), "
                             f"got {type(features).__name__} of length {len(features) if hasattr(features, '__len__') else '-'}")
        for k in range(num_stages):
            f, s, C = features[k], STAGE_STRIDES[k], self.config.feature_channels[k]
            want = (M, C, H // s, W // s)
            if not isinstance(f, torch.Tensor) or tuple(f.shape) != want:
                got = list(f.shape) if isinstance(f, torch.Tensor) else type(f).__name__
                raise ValueError(f"features[{k}] must be [B * N, C, H/{s}, W/{s}] = {list(want)}, got {got}")
            if f.device != device:
                raise ValueError(f"features[{k}] is on {f.device} but images are on {device}")

    @staticmethod
    def check_camera_values(intrinsics: torch.Tensor, extrinsics: torch.Tensor, depth_range: torch.Tensor) -> None:
        """Check camera and range values: finite, invertible intrinsics and rotations,
        0 < min < max (:func:`aramvs.model.camera_check.check_camera_values`). On the device
        this reads one flag back (the input boundary of :meth:`forward`: the ops inside the
        network read nothing back); host tensors are checked with numpy.

        Args:
            intrinsics: [B, N, 3, 3]; extrinsics: [B, N, 4, 4]; depth_range: [B, 2].

        Raises:
            ValueError: naming the tensor, the batch item and the view.
        """
        check_camera_values(intrinsics, extrinsics, depth_range)

    def _check_batchnorm_sizes(self, B: int, H: int, W: int, num_stages: int) -> None:
        """BatchNorm in training mode needs > 1 value per channel at every U-Net level."""
        levels = self.config.unet_levels
        for k in range(num_stages):
            dims = [self.config.num_planes[k], H // STAGE_STRIDES[k], W // STAGE_STRIDES[k]]
            for _ in range(levels):
                dims = [-(-d // 2) for d in dims]
            if B * dims[0] * dims[1] * dims[2] <= 1:
                raise ValueError(
                    f"training with batch size {B} at {H}x{W} and {self.config.num_planes[k]} planes "
                    f"leaves one value per channel at the bottom of the stage-{k + 1} 3D U-Net, "
                    f"which BatchNorm cannot normalise: use larger images, more planes or a "
                    f"larger batch (or eval mode)")


def _maybe_detach(t: torch.Tensor, cfg: ModelConfig) -> torch.Tensor:
    return t.detach() if cfg.detach_between_stages else t


def count_parameters(model: nn.Module, *, trainable_only: bool = True) -> int:
    """Number of (trainable) parameters of ``model``."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)
