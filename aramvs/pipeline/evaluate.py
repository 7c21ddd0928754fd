"""Evaluation pipelines: written depth maps, the model's stages, and point clouds.

* :func:`eval_depth_folder` - final depth maps (``aramvs infer`` output) against a scene's
  GT ``depths/``: EPE, e1, e3, abs-rel, within-threshold shares; error-map PNGs.
* :func:`eval_model` - runs a model over a scene with GT and measures every stage, the
  paper's range analysis (AOG / AOS of the stage-2 range, Eq. 14) and P_numD.
* :func:`eval_cloud` - DTU-protocol accuracy / completeness / overall (and precision /
  recall / F-score at a threshold) of a PLY against a GT cloud (a synthetic scene's
  ``gt/points.ply`` or DTU's STL points with ObsMask / Plane files).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from aramvs.errors import ConfigError, SceneFormatError


def _gt_maps(scene, vid: int, shape):
    from aramvs.data.images import read_depth, read_mask

    v = scene.views[vid]
    if v.depth is None:
        return None, None
    gt = read_depth(v.depth)
    mask = read_mask(v.mask) if v.mask is not None else None
    if gt.shape != tuple(shape):
        raise SceneFormatError(v.depth, f"view {vid}: GT depth {gt.shape} does not match the prediction {tuple(shape)} "
                                        f"(evaluate at native resolution: infer without --max-size)")
    return gt, mask


def _interval(cam) -> float:
    """The camera's depth interval; for a min/max cam file, the range over its plane count."""
    from aramvs.data.cams import DEFAULT_NUM_PLANES

    if cam.depth_interval:
        return float(cam.depth_interval)
    return (cam.depth_max - cam.depth_min) / max((cam.num_planes or DEFAULT_NUM_PLANES) - 1, 1)


def eval_depth_folder(pred_dir: str | Path, scene_dir: str | Path, *, config=None, error_png_dir: str | Path | None = None,
                      error_vmax: float | None = None, interval: str = "camera") -> dict:
    """Metrics of ``pred_dir/depth_est/*.pfm`` against ``scene_dir/depths`` (valid GT pixels).

    ``error_unit="interval"`` metrics use, with ``interval="camera"``, each reference
    camera's depth interval (from its cam file; ``(max - min) / (planes - 1)`` when the file
    gives a range only); with ``interval="percentile"`` the evaluation table's rule
    (:func:`aramvs.eval.depth.percentile_interval` of the view's GT: the same for every
    method, whatever depth range it was given).

    Returns:
        {"views": [{view, metrics...}], "mean": view-averaged, "pooled": pixel-pooled}.
    """
    from aramvs.data.pfm import read_pfm
    from aramvs.data.scene import Scene
    from aramvs.eval.depth import DepthMetricAccumulator, DepthMetricsConfig, percentile_interval
    from aramvs.viz import colorize_error, write_png

    if interval not in ("camera", "percentile"):
        raise ConfigError(f"eval_depth_folder: interval must be 'camera' or 'percentile', got {interval!r}")

    scene = Scene.load(scene_dir)
    if not scene.has_depth:
        raise SceneFormatError(Path(scene_dir) / "depths", "scene has no ground-truth depth maps")
    acc = DepthMetricAccumulator(config or DepthMetricsConfig())
    rows = []
    from aramvs.pipeline.fuse import depth_map_files

    files = depth_map_files(Path(pred_dir) / "depth_est")
    if not files:
        raise SceneFormatError(Path(pred_dir) / "depth_est", "no predicted depth maps (*.pfm)")
    for f in files:
        if not f.stem.isdigit() or int(f.stem) not in scene.views:
            raise SceneFormatError(f, "not a view of the scene")
        vid = int(f.stem)
        pred = read_pfm(f)
        gt, mask = _gt_maps(scene, vid, pred.shape)
        if gt is None:
            continue
        if interval == "camera":
            unit = _interval(scene.views[vid].camera)
        else:
            unit = float(percentile_interval(gt, mask=mask)[0])
            if not np.isfinite(unit):
                continue  # no valid GT pixel: nothing to measure
        m = acc.update(torch.from_numpy(pred), torch.from_numpy(gt),
                       mask=None if mask is None else torch.from_numpy(mask), depth_interval=unit)[0]
        rows.append({"view": vid, "interval": unit, **m})
        if error_png_dir is not None:
            valid = (gt > 0) & np.isfinite(gt) & (mask if mask is not None else True)
            vmax = error_vmax or 4.0 * unit
            write_png(Path(error_png_dir) / f"{vid:08d}.png", colorize_error(pred - gt, valid, vmax=vmax, signed=True),
                      mapped=True)
    if not rows:
        raise SceneFormatError(Path(scene_dir) / "depths", "no predicted view has a GT depth map")
    return {"views": rows, "mean": acc.result("final", weighting="view"), "pooled": acc.result("final", weighting="pixel")}


def eval_model(model, scene_dir: str | Path, *, num_src: int = 4, device="cpu", p_num_d_threshold: float = 0.1,
               progress: bool = True, config=None) -> dict:
    """Per-stage metrics, AOG/AOS of the stage-2 range and P_numD of a model on a GT scene."""
    from aramvs.data.datasets import SceneDataset
    from aramvs.eval.depth import DepthMetricAccumulator

    ds = SceneDataset(scene_dir, num_src=num_src, allow_fewer=True, load_gt=True)
    if not ds.scenes[0].has_depth:
        raise SceneFormatError(Path(scene_dir) / "depths", "scene has no ground-truth depth maps")
    model = model.to(device).eval()
    acc = DepthMetricAccumulator(config) if config is not None else DepthMetricAccumulator()
    ranges = RangeStats(p_num_d_threshold)
    it = range(len(ds))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="eval", unit="view", dynamic_ncols=True)
    for i in it:
        item = ds[i]
        b = {k: (v.unsqueeze(0).to(device) if isinstance(v, torch.Tensor) else v) for k, v in item.items()}
        with torch.no_grad():
            out = model(b["images"], b["intrinsics"], b["extrinsics"], b["depth_range"])
        gt = b["depth"][0]
        mask = b.get("mask")
        mask = mask[0] if mask is not None else None
        cam = ds.scenes[0].views[ds.items[i][1]].camera
        interval = _interval(cam)
        acc.update_stages([s["depth"][0] for s in out["stages"]], gt, mask=mask, depth_interval=interval)
        acc.update(out["depth"][0], gt[::out["stages"][-1]["stride"], ::out["stages"][-1]["stride"]],
                   mask=None if mask is None else mask[::out["stages"][-1]["stride"], ::out["stages"][-1]["stride"]],
                   depth_interval=interval, key="final")
        ranges.add(out, gt, mask)
    return {"stages": {k: acc.result(k) for k in acc.keys}, **ranges.result()}


class RangeStats:
    """P_numD of the final depth and AOG / AOS of the stage-2 range, view by view (the
    measures of :func:`eval_model` beyond the depth metrics), for any loop that runs the
    network: :func:`eval_model`, or :func:`aramvs.pipeline.infer.infer_scene`'s ``on_view``
    (:meth:`add_view`), so a caller that infers a scene need not run the network twice.
    """

    def __init__(self, p_num_d_threshold: float = 0.1, scene_dir: str | Path | None = None):
        from aramvs.data.scene import Scene

        self.threshold = p_num_d_threshold
        self._scene = None if scene_dir is None else Scene.load(scene_dir)
        self.views = 0
        self._pnd: list[float] = []
        self._aog: list[float] = []
        self._aos: list[float] = []

    def add(self, out: dict, gt, mask=None) -> None:
        """One view: ``out`` the network's outputs of batch size 1 (``depth`` [1, H, W],
        optionally ``stage2_range`` [1, 2]), ``gt`` [H, W] (0 or non-finite = invalid),
        ``mask`` bool [H, W] or None."""
        from aramvs.eval.ranges import gt_depth_range, p_num_d, range_overlap

        gt = torch.as_tensor(gt)
        mask = None if mask is None else torch.as_tensor(mask, dtype=torch.bool)
        self.views += 1
        if int(((gt > 0) & torch.isfinite(gt)).sum()) == 0:
            return
        if "stage2_range" in out:
            r = range_overlap(out["stage2_range"][0].tolist(), gt_depth_range(gt, mask))
            self._aog.append(r.aog)
            self._aos.append(r.aos)
        self._pnd.append(p_num_d(out["depth"][0], gt, mask, threshold=self.threshold))

    def add_view(self, vid: int, out: dict, window: tuple[slice, slice]) -> None:
        """One view of the scene given at construction, from outputs of a padded input:
        ``window`` (rows, columns) is the image inside the padding."""
        if self._scene is None:
            raise ConfigError("RangeStats.add_view needs the scene_dir it was made with")
        ys, xs = window
        crop = {"depth": out["depth"][:, ys, xs]}
        if "stage2_range" in out:
            crop["stage2_range"] = out["stage2_range"]
        gt, mask = _gt_maps(self._scene, vid, tuple(crop["depth"].shape[-2:]))
        if gt is None:
            self.views += 1
            return
        self.add(crop, torch.from_numpy(gt).to(crop["depth"].device),
                 None if mask is None else torch.from_numpy(mask).to(crop["depth"].device))

    def result(self) -> dict:
        """{"p_num_d", "p_num_d_threshold"} and, where the outputs had a stage-2 range,
        "range": {"mean_aog", "mean_aos", "fscore"}."""
        from aramvs.eval.ranges import harmonic_mean

        res = {"p_num_d": float(np.mean(self._pnd)) if self._pnd else float("nan"),
               "p_num_d_threshold": self.threshold}
        if self._aog:
            aog, aos = float(np.mean(self._aog)), float(np.mean(self._aos))
            res["range"] = {"mean_aog": aog, "mean_aos": aos, "fscore": harmonic_mean(aog, aos)}
        return res


#: Scene units -> factor on the DTU protocol's millimetre settings (0.2 mm spacing, 20 mm cut).
UNIT_SCALE = {"mm": 1.0, "cm": 0.1, "m": 1e-3}


def scene_units(scene_dir: str | Path) -> str:
    """Units of a synthetic scene (``gt/scene.json``); "mm" (DTU) when not recorded."""
    p = Path(scene_dir) / "gt" / "scene.json"
    if p.is_file():
        try:
            return str(json.loads(p.read_text(encoding="utf-8")).get("units", "mm"))
        except (ValueError, OSError):
            raise SceneFormatError(p, "unreadable scene description") from None
    return "mm"


def dtu_config_for_units(units: str):
    """The DTU protocol's settings expressed in ``units`` (mm, cm or m)."""
    if units not in UNIT_SCALE:
        raise SceneFormatError(None, f"unknown scene units {units!r} (known: {', '.join(UNIT_SCALE)})")
    return dtu_config_for_scale(UNIT_SCALE[units])


def dtu_config_for_scale(mm: float):
    """The DTU protocol's settings when one DTU millimetre is ``mm`` scene units."""
    from aramvs.eval.pointcloud import DTUEvalConfig

    d = DTUEvalConfig()
    return DTUEvalConfig(downsample_dist=d.downsample_dist * mm, max_dist=d.max_dist * mm,
                         search_max_dist=d.search_max_dist * mm)


def scene_dtu_scale(scene_dir: str | Path) -> float:
    """Scene units per DTU millimetre: ``gt/scene.json``'s "dtu_mm" (synthetic world scenes of
    random scale record it: their extent / 400) or the factor of its units (mm when absent)."""
    p = Path(scene_dir) / "gt" / "scene.json"
    if p.is_file():
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
        except (ValueError, OSError):
            raise SceneFormatError(p, "unreadable scene description") from None
        if "dtu_mm" in doc:
            return float(doc["dtu_mm"])
    units = scene_units(scene_dir)
    if units not in UNIT_SCALE:
        raise SceneFormatError(p, f"unknown scene units {units!r} (known: {', '.join(UNIT_SCALE)})")
    return UNIT_SCALE[units]


def eval_cloud(pred_ply: str | Path, gt: str | Path, *, obs_mask: str | Path | None = None,
               plane: str | Path | None = None, config=None, pr_threshold: float | None = None,
               device=None, progress: bool = True) -> dict:
    """DTU-protocol accuracy / completeness / overall of ``pred_ply`` against a GT cloud.

    Args:
        gt: a PLY of GT surface points (DTU: ``Points/stl/stl024_total.ply``; a synthetic
            scene: ``gt/points.ply``) or a synthetic scene folder (then, without ``config``,
            the protocol's mm settings are scaled to the scene's units).
        obs_mask, plane: DTU's ``ObsMask/ObsMask24_10.mat`` and ``Plane24.mat`` (optional).
        pr_threshold: also precision / recall / F-score at this distance.
    """
    from aramvs.eval.pointcloud import DTUEvalConfig, ObsMask, dtu_evaluate, precision_recall, read_dtu_plane
    from aramvs.pointcloud import read_ply

    gt = Path(gt)
    if gt.is_dir():
        if config is None:
            config = dtu_config_for_scale(scene_dtu_scale(gt))
        gt = gt / "gt" / "points.ply"
    pred, _ = read_ply(pred_ply)
    gtp, _ = read_ply(gt)
    if len(pred) == 0:
        raise SceneFormatError(pred_ply, "the predicted point cloud is empty")
    om = ObsMask.from_mat(obs_mask) if obs_mask else None
    pl = read_dtu_plane(plane) if plane else None
    r = dtu_evaluate(pred, gtp, obs_mask=om, plane=pl, config=config or DTUEvalConfig(), device=device,
                     progress=progress)
    out = {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in r.__dict__.items()}
    if pr_threshold:
        pr = precision_recall(pred, gtp, pr_threshold)
        out.update({f"{k}@{pr_threshold:g}": float(v) for k, v in pr.__dict__.items() if isinstance(v, float)})
    return out


def write_json(path: str | Path, data: dict) -> None:
    from aramvs.fsutil import write_text_atomic

    write_text_atomic(path, json.dumps(data, indent=1, default=float))


def scene_view_names(scene_dir: str | Path, scene=None) -> dict[int, str]:
    """``{view id: original image name}``: from ``image_names.txt`` (written by importers),
    else the file names in ``images/``. ``scene``: the already loaded Scene of ``scene_dir``."""
    from aramvs.data.scene import Scene

    scene = scene if scene is not None else Scene.load(scene_dir)
    names = {vid: v.image.name for vid, v in scene.views.items()}
    listing = Path(scene_dir) / "image_names.txt"
    if listing.is_file():
        for n, line in enumerate(listing.read_text(encoding="utf-8").splitlines(), 1):
            parts = line.split(maxsplit=1)
            if not parts:
                continue
            if len(parts) != 2 or not parts[0].isdigit():
                raise SceneFormatError(listing, "expected 'VIEW_ID NAME'", line=n)
            if int(parts[0]) in names:
                names[int(parts[0])] = parts[1]
    return names


def eval_cameras(scene_dir: str | Path, ref_dir: str | Path, *, trim: float | None = 3.0) -> dict:
    """Pose accuracy of a scene's cameras against a reference scene of the same photos.

    Views are paired by original image name (:func:`scene_view_names`; by name without
    suffix when the full names do not match), the scene's camera centres are aligned to
    the reference's by a similarity (:func:`aramvs.eval.cameras.camera_errors`), and the
    rotation and centre errors of every paired view are measured.

    Returns:
        The summary of :meth:`CameraErrors.to_dict` plus ``matched`` (paired views),
        ``unpaired`` (names of the scene without a reference view) and ``per_view``.

    Raises:
        SceneFormatError: for a malformed scene; ConfigError: fewer than 3 paired views.
    """
    from aramvs.data.scene import Scene
    from aramvs.errors import ConfigError
    from aramvs.eval.cameras import camera_errors

    est, ref = Scene.load(scene_dir), Scene.load(ref_dir)
    n_est, n_ref = scene_view_names(scene_dir, est), scene_view_names(ref_dir, ref)
    by_name = {n: v for v, n in n_ref.items()}
    pairs = [(v, by_name[n]) for v, n in n_est.items() if n in by_name]
    if len(pairs) < 3:
        by_stem = {Path(n).stem: v for v, n in n_ref.items()}
        pairs = [(v, by_stem[Path(n).stem]) for v, n in n_est.items() if Path(n).stem in by_stem]
    if len(pairs) < 3:
        raise ConfigError(f"{scene_dir} and {ref_dir} share {len(pairs)} image names; at least 3 are needed "
                          "to align the cameras")
    E_est = np.stack([est.views[a].camera.E for a, _ in pairs])
    E_ref = np.stack([ref.views[b].camera.E for _, b in pairs])
    err = camera_errors(E_est, E_ref, trim=trim)
    paired = {a for a, _ in pairs}
    out = err.to_dict()
    out["matched"] = len(pairs)
    out["unpaired"] = [n_est[v] for v in n_est if v not in paired]
    out["per_view"] = [{"name": n_est[a], "view": a, "ref_view": b, "rotation_deg": float(r), "centre_error": float(c)}
                       for (a, b), r, c in zip(pairs, err.rotation_deg, err.centre)]
    return out
