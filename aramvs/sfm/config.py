"""Settings of the structure-from-motion front end (one frozen dataclass)."""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace

from aramvs.errors import ConfigError

#: camera models the feature extractor may start from; undistortion makes them all pinhole
CAMERA_MODELS = ("SIMPLE_RADIAL", "RADIAL", "OPENCV", "SIMPLE_PINHOLE", "PINHOLE")
CAMERA_MODES = ("auto", "single", "per-image")
MATCHERS = ("auto", "exhaustive", "sequential")


@dataclass(frozen=True)
class SfMConfig:
    """Structure from motion with pycolmap (COLMAP): features, matching, incremental
    mapping, undistortion.

    Attributes:
        camera_model: COLMAP camera model of the unknown cameras (``SIMPLE_RADIAL``: one
            focal length, principal point at the centre, one radial distortion term).
        camera_mode: ``"auto"``: one camera shared by the images of each size and EXIF
            focal length; ``"single"``: one camera for all (one size only);
            ``"per-image"``: every image its own intrinsics.
        focal_factor: images without an EXIF focal length start from
            ``focal_factor * max(width, height)`` (COLMAP's prior, 1.2: a ~45 degree field
            of view); bundle adjustment refines it.
        max_image_size: images are downscaled to this longer side for feature extraction
            (1600: the cameras are far more precise than the depth maps need at the model's
            ~640 px; a 12 MP photo at COLMAP's default of 3200 has 4x the pixels).
        max_features: at most this many SIFT features per image: where COLMAP returns more
            (its own limit keeps whole scale levels, and up to 2 orientations per
            keypoint: 10 600-21 800 for 8192 on 1600x1200 DTU photos), the largest-scale
            ones are kept, as COLMAP does (:func:`~aramvs.sfm.phases.cap_features`).
        peak_threshold: SIFT detection threshold (lower = more features on weak texture).
        matcher: ``"exhaustive"`` (every pair), ``"sequential"`` (each image with its
            ``sequential_overlap`` successors in name order, plus quadratic steps: video
            frames), ``"auto"``: exhaustive up to ``exhaustive_max`` images, else sequential.
        exhaustive_max: see ``matcher``.
        sequential_overlap: see ``matcher``.
        guided_matching: re-match verified pairs under their epipolar geometry (more
            matches on wide baselines, e.g. sparse rings of views: the dino ring registers
            9 of 16 views without it); only for the pairs of ``guided_max_features``.
        guided_max_features: guided matching only for pairs whose two images both have
            at most this many features (-1: every pair). Its cost grows with the product
            of the two counts (one core: ~0.8 s a pair at 4096 x 4096, ~3.4 s at 8192 x
            8192, against ~0.2 and ~0.6 s without), so the default keeps it where it pays,
            on sparse or weakly textured images, and a pair of guided images costs at most
            about what a pair at ``max_features`` costs without it.
        min_inliers: least 2D-3D inliers to register an image (COLMAP's default is 30;
            15 lets images of sparse, weakly textured sets join).
        refine_distortion: bundle adjustment and pose estimation refine the camera model's
            distortion terms; False keeps them at zero.
        retry_below: when the first pass registers fewer than this share of the usable
            images, a second pass runs with the more permissive settings of
            :meth:`retry_config`, and the pass that registers more images is used
            (0: no second pass).
        retry_peak_threshold: the second pass's SIFT threshold (denser features on weak
            texture; matching takes longer).
        retry_min_inliers: the second pass's least 2D-3D inliers to register an image.
        narrow_focal_factor: the second pass also fixes distortion at zero when the first
            pass's focal length is at least this times the longer image side (2: a field of
            view under ~28 degrees, where radial distortion and focal length cannot be told
            apart and the distortion term runs off).
        min_images: fewer input images, or registered images, is an error.
        seed: random seed of COLMAP's RANSAC and mapper (reproducible models).
        num_threads: CPU threads (-1: all).
        undistort_max_size: longest side of the undistorted images (-1: keep the size).
        num_planes: the plane count written in the scene's cam files.
    """

    camera_model: str = "SIMPLE_RADIAL"
    camera_mode: str = "auto"
    focal_factor: float = 1.2
    max_image_size: int = 1600
    max_features: int = 8192
    peak_threshold: float = 0.02 / 3
    matcher: str = "auto"
    exhaustive_max: int = 100
    sequential_overlap: int = 10
    guided_matching: bool = True
    guided_max_features: int = 4096
    min_inliers: int = 15
    refine_distortion: bool = True
    retry_below: float = 0.8
    retry_peak_threshold: float = 0.001
    retry_min_inliers: int = 10
    narrow_focal_factor: float = 2.0
    min_images: int = 3
    seed: int = 0
    num_threads: int = -1
    undistort_max_size: int = -1
    num_planes: int = 192

    def __post_init__(self):
        if self.camera_model not in CAMERA_MODELS:
            raise ConfigError(f"camera_model must be one of {', '.join(CAMERA_MODELS)}, got {self.camera_model!r}")
        if self.camera_mode not in CAMERA_MODES:
            raise ConfigError(f"camera_mode must be one of {', '.join(CAMERA_MODES)}, got {self.camera_mode!r}")
        if self.matcher not in MATCHERS:
            raise ConfigError(f"matcher must be one of {', '.join(MATCHERS)}, got {self.matcher!r}")
        if not self.focal_factor > 0:
            raise ConfigError(f"focal_factor must be > 0, got {self.focal_factor}")
        if not 0 <= self.retry_below <= 1:
            raise ConfigError(f"retry_below must be in [0, 1] (a share of the images; 0: no retry), got {self.retry_below}")
        if not self.retry_peak_threshold > 0:
            raise ConfigError(f"retry_peak_threshold must be > 0, got {self.retry_peak_threshold}")
        if not self.narrow_focal_factor > 0:
            raise ConfigError(f"narrow_focal_factor must be > 0, got {self.narrow_focal_factor}")
        for name in ("max_image_size", "max_features", "exhaustive_max", "sequential_overlap", "min_inliers",
                     "retry_min_inliers"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.guided_max_features != -1 and self.guided_max_features < 0:
            raise ConfigError(f"guided_max_features must be -1 (every pair) or >= 0, got {self.guided_max_features}")
        if self.min_images < 2:
            raise ConfigError(f"min_images must be >= 2 (multi-view stereo needs two views), got {self.min_images}")
        if not self.peak_threshold > 0:
            raise ConfigError(f"peak_threshold must be > 0, got {self.peak_threshold}")
        if self.undistort_max_size != -1 and self.undistort_max_size < 16:
            raise ConfigError(f"undistort_max_size must be -1 (keep) or >= 16, got {self.undistort_max_size}")
        if self.num_planes < 2:
            raise ConfigError(f"num_planes must be >= 2, got {self.num_planes}")

    def to_dict(self) -> dict:
        return asdict(self)

    def matcher_for(self, num_images: int) -> str:
        """The matcher used for ``num_images`` images (resolves ``"auto"``)."""
        if self.matcher != "auto":
            return self.matcher
        return "exhaustive" if num_images <= self.exhaustive_max else "sequential"

    def guided_for(self, features_a: int, features_b: int) -> bool:
        """Whether a pair of images with these feature counts gets guided matching."""
        if not self.guided_matching:
            return False
        return self.guided_max_features == -1 or max(features_a, features_b) <= self.guided_max_features

    def wants_retry(self, registered: int, usable: int) -> bool:
        """Whether a first pass that registered ``registered`` of ``usable`` images gets a
        second, more permissive one."""
        return self.retry_below > 0 and registered < self.retry_below * usable

    def retry_config(self, focal_factor: float | None = None) -> "SfMConfig":
        """The second pass's settings: denser features (``retry_peak_threshold``), fewer
        inliers to register an image (``retry_min_inliers``), never looser than this
        config; distortion fixed at zero when the first pass's focal length was
        ``focal_factor`` >= ``narrow_focal_factor`` times the longer image side (None: no
        model, distortion as configured). The result does not retry again."""
        narrow = focal_factor is not None and focal_factor >= self.narrow_focal_factor
        return replace(self, peak_threshold=min(self.peak_threshold, self.retry_peak_threshold),
                       min_inliers=min(self.min_inliers, self.retry_min_inliers),
                       refine_distortion=self.refine_distortion and not narrow, retry_below=0.0)


__all__ = ["SfMConfig", "CAMERA_MODELS", "CAMERA_MODES", "MATCHERS"]
