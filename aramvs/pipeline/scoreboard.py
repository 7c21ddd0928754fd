"""The evaluation table in one call: every method over the synthetic test split and real DTU.

For each method ("network": ARAI-MVSNet with given weights; "planesweep": the classical
baseline of :mod:`aramvs.eval.baselines`) and each scene of the synthetic test split
(families ``objects`` = object ring, ``room`` = indoor trajectory, ``weak`` = weak texture;
the first ``scenes`` seeds of each family's block of :data:`aramvs.synth.splits.SPLITS`
["test"], rendered deterministically into a cache folder):

* depth: EPE, e1, e3 in intervals of the percentile rule
  (:func:`aramvs.eval.depth.percentile_interval`: (d_max - d_min) / 128 of the view's true
  depth, 1st / 99th percentile widened 5 %; the same for every method), abs-rel and
  delta < 1.25, view means per scene;
* the network also: P_numD (share of pixels within ``p_num_d_threshold`` depth units of the
  truth) and AOG / AOS of its stage-2 range (:class:`aramvs.pipeline.evaluate.RangeStats`,
  the measures of :func:`~aramvs.pipeline.evaluate.eval_model`, taken from the inference
  pass itself, so the network runs once per view);
* the cloud after fusion (the same :class:`~aramvs.ops.fusion.FusionConfig` for every
  method) against the scene's ``gt/points.ply`` by the DTU protocol scaled to the scene
  (:func:`~aramvs.pipeline.evaluate.eval_cloud`); accuracy and completeness are reported in
  DTU-equivalent millimetres (scene distance / the scene's ``dtu_mm``) so scenes of
  different scale average sensibly;

and on real DTU scan 24 (640x512, no GT depth): the three object-mask scores of
:mod:`aramvs.pipeline.masks`.

Layout of ``OUT``::

    OUT/cache/<family>_s<seed>_<W>x<H>_v<views>/   rendered scenes (reused by every run)
    OUT/runs/<method>/<scene>/depth/ cloud.ply cloud_masks/ result.json
    OUT/scoreboard.json, OUT/scoreboard.md            (:mod:`aramvs.pipeline.scoreboard_table`)

Every ``result.json`` holds its settings' fingerprint; a rerun skips finished scene x method
jobs and refuses a folder made with other settings. Jobs run one scene of each family in turn
(:func:`job_order`), and the table is rewritten after every job ("jobs": done / total), so a
run cut short leaves the table of what it finished.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from aramvs.errors import ConfigError
from aramvs.eval.baselines import PlaneSweepConfig, PlaneSweepMVS
from aramvs.ops.fusion import FusionConfig

#: Table families -> kinds of :mod:`aramvs.synth.splits`.
FAMILY_KINDS = {"objects": "object_ring", "room": "indoor", "weak": "weak_texture"}
METHODS = ("network", "planesweep")
DEPTH_KEYS = ("epe", "e1", "e3", "abs_rel", "delta_1")


@dataclass(frozen=True)
class ScoreboardConfig:
    """What the table measures.

    Attributes:
        scenes: scenes per family (the first seeds of the family's test block; <= 300;
            0: no synthetic scene, the DTU rows only).
        size: (width, height) of the rendered scenes.
        num_views: views per synthetic scene.
        num_src: source views per reference (synthetic scenes and DTU).
        families: table families (keys of :data:`FAMILY_KINDS`).
        methods: "network" and / or "planesweep".
        plane_sweep: the baseline's settings.
        fusion: fusion settings, the same for every method.
        p_num_d_threshold: P_numD's depth threshold (paper: 0.1, depth units).
        dtu_scene: the ``dtu_scan24_640x512`` scene folder (None: no DTU rows).
        dtu_masks: its object masks (``dtu_scan24/masks``, 1600x1200; mapped to 640x512).
        dtu_views: only these DTU reference views (None: all 49).
    """

    scenes: int = 10
    size: tuple[int, int] = (640, 512)
    num_views: int = 20
    num_src: int = 4
    families: tuple[str, ...] = tuple(FAMILY_KINDS)
    methods: tuple[str, ...] = METHODS
    plane_sweep: PlaneSweepConfig = field(default_factory=PlaneSweepConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    p_num_d_threshold: float = 0.1
    dtu_scene: str | None = None
    dtu_masks: str | None = None
    dtu_views: tuple[int, ...] | None = None

    def __post_init__(self):
        if not 0 <= self.scenes <= 300:
            raise ConfigError(f"scoreboard: scenes per family must be in 0..300, got {self.scenes}")
        if self.scenes == 0 and self.dtu_scene is None:
            raise ConfigError("scoreboard: 0 synthetic scenes and no DTU scene: nothing to measure")
        bad = [f for f in self.families if f not in FAMILY_KINDS]
        if bad or not self.families:
            raise ConfigError(f"scoreboard: unknown families {bad} (known: {', '.join(FAMILY_KINDS)})")
        bad = [m for m in self.methods if m not in METHODS]
        if bad or not self.methods:
            raise ConfigError(f"scoreboard: unknown methods {bad} (known: {', '.join(METHODS)})")
        if len(self.size) != 2 or min(self.size) < 16:
            raise ConfigError(f"scoreboard: size must be (width, height) >= 16, got {self.size}")
        if self.num_views < 3:
            raise ConfigError(f"scoreboard: num_views must be >= 3, got {self.num_views}")
        if (self.dtu_scene is None) != (self.dtu_masks is None):
            raise ConfigError("scoreboard: give both the DTU scene and its masks folder, or neither")


def scene_configs(config: ScoreboardConfig) -> list[tuple[str, object]]:
    """(family, SynthConfig) of every synthetic scene of the table, in table order."""
    from aramvs.synth.splits import split_configs

    if config.scenes == 0:
        return []
    return [(fam, c) for fam in config.families
            for c in split_configs("test", FAMILY_KINDS[fam], config.scenes, size=tuple(config.size),
                                   num_views=config.num_views)]


def job_order(scenes: list[tuple[str, object]]) -> list[tuple[str, object]]:
    """The scenes of :func:`scene_configs` taken one per family in turn (objects 0, room 0,
    weak 0, objects 1, ...), so a run cut short has measured every family about equally."""
    by_fam: dict[str, list] = {}
    for fam, sc in scenes:
        by_fam.setdefault(fam, []).append((fam, sc))
    order = []
    for i in range(max((len(v) for v in by_fam.values()), default=0)):
        order += [v[i] for v in by_fam.values() if i < len(v)]
    return order


def cached_scene(synth_cfg, cache_dir: Path, device: str) -> Path:
    """The rendered scene of ``synth_cfg`` under ``cache_dir`` (rendered when missing)."""
    from aramvs.synth import SYNTH_VERSION, generate_scene
    from aramvs.synth.splits import scene_name

    d = cache_dir / f"{scene_name(synth_cfg)}_{synth_cfg.width}x{synth_cfg.height}_v{synth_cfg.num_views}"
    # generate_scene renames a complete folder into place; a scene an older synth version
    # rendered (other cameras or geometry for the same seed) is rendered again
    if _cached_version(d / "gt" / "scene.json") != SYNTH_VERSION:
        generate_scene(synth_cfg, d, device=device, progress=False, overwrite=d.exists())
    return d


def render_scenes(config: ScoreboardConfig, cache_dir: str | Path, *, synth_device: str = "cpu",
                  progress: bool = True) -> list[Path]:
    """Render every synthetic scene of the table into ``cache_dir`` (those missing), nothing else.

    Lets several scoreboards (one per checkpoint) share one cache without two of them
    rendering the same scene at once: render first (one process per family in parallel),
    then score.
    """
    scenes = scene_configs(config)
    it = scenes
    if progress:
        from tqdm import tqdm

        it = tqdm(scenes, desc="render", unit="scene", dynamic_ncols=True)
    return [cached_scene(sc, Path(cache_dir), synth_device) for _, sc in it]


def _cached_version(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8")).get("version")
    except (OSError, ValueError, AttributeError):
        return None


def _method_settings(method: str, config: ScoreboardConfig, model_id: str | None) -> dict:
    if method == "network":
        return {"method": "network", "model_id": model_id}
    return config.plane_sweep.to_dict()


def _load_done(path: Path, fingerprint: dict) -> tuple[dict, dict | None] | None:
    """(metrics, seconds per phase) of a finished job (seconds None in a result written before
    timings were recorded); None when the job is still to do."""
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except ValueError:
        return None  # a damaged result is redone
    if doc.get("fingerprint") != json.loads(json.dumps(fingerprint)):
        raise ConfigError(f"{path} holds a result made with other settings; choose a new output folder "
                          f"or delete {path.parent}")
    return doc["metrics"], doc.get("seconds")


def _finite(x) -> float:
    return float(x) if x is not None and math.isfinite(float(x)) else float("nan")


class _PhaseClock:
    """Wall seconds per phase of one job, synchronised with the device (CUDA work is async)."""

    def __init__(self, device: torch.device):
        import time

        self._now, self._device = time.perf_counter, torch.device(device)
        self.seconds: dict[str, float] = {}
        self._t = self._now()

    def lap(self, phase: str) -> None:
        if self._device.type == "cuda":
            torch.cuda.synchronize(self._device)
        t = self._now()
        self.seconds[phase] = round(self.seconds.get(phase, 0.0) + t - self._t, 3)
        self._t = t


def _synthetic_job(method: str, model, scene_dir: Path, run_dir: Path, config: ScoreboardConfig, *, device,
                   backend: str, model_id: str | None, clock: _PhaseClock | None = None) -> dict:
    """Infer, fuse and measure one scene with one method (see the module docstring).

    Everything runs on ``device``, the cloud metrics included. ``clock`` (optional) gets a lap
    per phase: infer, fuse, depth_eval, cloud_eval and (network) model_eval (0 unless views
    inferred by an earlier, interrupted run make a second pass necessary)."""
    from aramvs.pipeline.evaluate import RangeStats, eval_cloud, eval_depth_folder, eval_model, scene_dtu_scale
    from aramvs.pipeline.fuse import fuse_folder
    from aramvs.pipeline.infer import InferConfig, infer_scene

    lap = (clock or _PhaseClock(device)).lap
    # the network's P_numD and stage-2 range come from the inference pass itself
    ranges = RangeStats(config.p_num_d_threshold, scene_dir) if method == "network" else None
    records = infer_scene(scene_dir, model, run_dir / "depth", InferConfig(num_src=config.num_src, previews=False),
                          device=device, progress=False, model_id=model_id,
                          on_view=None if ranges is None else ranges.add_view)
    lap("infer")
    cloud = fuse_folder(run_dir / "depth", run_dir / "cloud.ply", config.fusion, scene_dir=scene_dir, device=device,
                        backend=backend, progress=False, overwrite=True)
    lap("fuse")
    dm = eval_depth_folder(run_dir / "depth", scene_dir, interval="percentile")["mean"]
    m = {k: _finite(dm[k]) for k in DEPTH_KEYS}
    m["points"] = int(len(cloud.points))
    lap("depth_eval")
    mm = scene_dtu_scale(scene_dir)
    if len(cloud.points):
        cm = eval_cloud(run_dir / "cloud.ply", scene_dir, device=device, progress=False)
        m.update({k: _finite(cm[k]) / mm for k in ("accuracy", "completeness", "overall")})
    else:
        m.update({k: float("nan") for k in ("accuracy", "completeness", "overall")})
    lap("cloud_eval")
    if method == "network":
        if ranges.views == len(records):
            em = ranges.result()
        else:  # views inferred by an earlier, interrupted run: measure them all again
            em = eval_model(model, scene_dir, num_src=config.num_src, device=device, progress=False,
                            p_num_d_threshold=config.p_num_d_threshold)
        m["p_num_d"] = _finite(em["p_num_d"])
        rng = em.get("range", {})
        m["aog"], m["aos"] = _finite(rng.get("mean_aog")), _finite(rng.get("mean_aos"))
        lap("model_eval")
    return m


def dtu_mask_job(model, run_dir: Path, config: ScoreboardConfig, *, device="cpu", backend: str = "auto",
                 model_id: str | None = None, clock: _PhaseClock | None = None) -> dict:
    """Infer DTU scan 24 (``config.dtu_scene``) with ``model``, fuse with ``config.fusion`` and
    score the cloud against the object masks (``config.dtu_masks``) into ``run_dir``.
    ``clock`` (optional) gets the laps infer, fuse and mask_eval."""
    from aramvs.pipeline.fuse import fuse_folder
    from aramvs.pipeline.infer import InferConfig, infer_scene
    from aramvs.pipeline.masks import DTU_640x512, score_mask_folder

    infer_scene(config.dtu_scene, model, run_dir / "depth",
                InferConfig(num_src=config.num_src, previews=False, views=config.dtu_views),
                device=device, progress=False, model_id=model_id)
    lap = (clock or _PhaseClock(device)).lap
    lap("infer")
    fuse_folder(run_dir / "depth", run_dir / "cloud.ply", config.fusion, scene_dir=config.dtu_scene, device=device,
                backend=backend, progress=False, overwrite=True)
    lap("fuse")
    # the hull test in torch on a GPU (seconds for the scan's millions of points); NumPy on the
    # CPU, where it is the faster of the two (measured: 4.4 s against 5.3 s, 2 M points x 49 views)
    hull_device = device if torch.device(device).type == "cuda" else None
    s = score_mask_folder(run_dir / "cloud.ply", config.dtu_scene, config.dtu_masks, config=DTU_640x512,
                          device=hull_device)
    lap("mask_eval")
    return {k: s[k] for k in ("coverage", "precision", "hull_share", "views", "points", "determined")}


def _write_result(path: Path, fingerprint: dict, metrics: dict, seconds: dict | None = None) -> None:
    from aramvs.fsutil import write_text_atomic

    doc = {"fingerprint": fingerprint, "metrics": metrics}
    if seconds is not None:
        doc["seconds"] = seconds
    write_text_atomic(path, json.dumps(doc, indent=1, default=float))



def run_scoreboard(out_dir: str | Path, config: ScoreboardConfig = ScoreboardConfig(), *, model=None,
                   model_id: str | None = None, device: str | torch.device = "cpu", backend: str = "auto",
                   synth_device: str = "cpu", cache_dir: str | Path | None = None, progress: bool = True) -> dict:
    """Run (or resume) every scene x method job and write ``scoreboard.json`` / ``.md``.

    Args:
        out_dir: output folder (layout: module docstring).
        model: the network (:class:`aramvs.model.ARAIMVSNet`), required with "network".
        model_id: identifies its weights (e.g. the checkpoint's sha256), in every fingerprint.
        device, backend: where inference, fusion and evaluation run; the kernels.
        synth_device: Warp device that renders the scenes (CPU and CUDA may differ in the
            last bits, so the cache records scenes per renderer only by being reused).
        cache_dir: rendered scenes (default ``OUT/cache``).

    Returns:
        The scoreboard document written to ``OUT/scoreboard.json``.
    """
    from aramvs.pipeline.evaluate import write_json
    from aramvs.pipeline.scoreboard_table import markdown_table, summary_rows
    from aramvs.fsutil import write_text_atomic
    from aramvs.synth import SYNTH_VERSION
    from aramvs.synth.splits import scene_name

    if "network" in config.methods and model is None:
        raise ConfigError("scoreboard: the 'network' method needs a model (a checkpoint)")
    out = Path(out_dir)
    cache = Path(cache_dir) if cache_dir else out / "cache"
    out.mkdir(parents=True, exist_ok=True)
    device = torch.device(device)
    scenes = scene_configs(config)
    jobs = [(m, fam, sc) for fam, sc in job_order(scenes) for m in config.methods]
    if config.dtu_scene is not None:
        jobs += [(m, "dtu", None) for m in config.methods]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc="scoreboard", unit="job", dynamic_ncols=True)
    methods = {"network": model, "planesweep": PlaneSweepMVS(config.plane_sweep)}
    results: dict = {m: {} for m in config.methods}
    dtu: dict = {}
    seconds: dict = {}  # method -> scene -> phase -> wall seconds (None: a result written before timings)
    common = {"num_src": config.num_src, "fusion": asdict(config.fusion)}

    def write_table(done_jobs: int) -> dict:
        # rewritten after every job, so a run cut short leaves the table of what it finished
        doc = {
            "created": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "device": str(device), "backend": backend, "model_id": model_id,
            "config": json.loads(json.dumps(asdict(config), default=list)),
            "test_seeds": {fam: [sc.seed for f, sc in scenes if f == fam] for fam in config.families},
            "jobs": {"done": done_jobs, "total": len(jobs)},
            "rows": summary_rows(results, config.families), "scenes": results, "dtu": dtu, "seconds": seconds,
        }
        write_json(out / "scoreboard.json", doc)
        write_text_atomic(out / "scoreboard.md", markdown_table(doc))
        return doc

    n_done = 0
    try:
        for method, fam, sc in jobs:
            name = "dtu_scan24" if sc is None else scene_name(sc)
            if bar is not None:
                bar.set_postfix_str(f"{method} {name}")
            run_dir = out / "runs" / method / name
            fp = {**common, **_method_settings(method, config, model_id)}
            if sc is None:
                fp.update(scene=str(Path(config.dtu_scene).resolve()), views=config.dtu_views)
            else:
                fp.update(scene=asdict(sc), synth_version=SYNTH_VERSION, p_num_d_threshold=config.p_num_d_threshold)
            done = _load_done(run_dir / "result.json", fp)
            if done is not None:
                metrics, job_seconds = done
            else:
                clock = _PhaseClock(device)
                kw = dict(device=device, backend=backend, model_id=model_id if method == "network" else method,
                          clock=clock)
                if sc is None:
                    metrics = dtu_mask_job(methods[method], run_dir, config, **kw)
                else:
                    scene_dir = cached_scene(sc, cache, synth_device)
                    clock.lap("render")
                    metrics = _synthetic_job(method, methods[method], scene_dir, run_dir, config, **kw)
                job_seconds = clock.seconds
                _write_result(run_dir / "result.json", fp, metrics, job_seconds)
            seconds.setdefault(method, {})[name] = job_seconds
            if sc is None:
                dtu[method] = metrics
            else:
                results[method][name] = {"family": fam, **metrics}
            n_done += 1
            if done is None:
                write_table(n_done)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return write_table(n_done)

