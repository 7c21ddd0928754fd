"""Rows and the markdown page of the evaluation table (:mod:`aramvs.pipeline.scoreboard`)."""
from __future__ import annotations

import math

import numpy as np

#: The paper's DTU numbers (ARAI-MVSNet.tex, Table 1: DTU evaluation set, mean over its
#: scans; 1280x960 inputs, 7 views, planes 16,64,16,8; millimetres). Real DTU with the
#: official protocol, not the synthetic test split: not comparable one to one.
PAPER_DTU = {"method": "ARAI-MVSNet (paper, Table 1)", "accuracy": 0.292, "completeness": 0.334, "overall": 0.313,
             "setting": "real DTU evaluation set, 1280x960, 7 views, official protocol (mm)"}

#: (key, header, factor, digits) of the synthetic table's columns.
COLUMNS = (
    ("epe", "EPE", 1.0, 2), ("e1", "e1 %", 100.0, 1), ("e3", "e3 %", 100.0, 1), ("abs_rel", "abs-rel", 1.0, 3),
    ("delta_1", "δ<1.25 %", 100.0, 1), ("p_num_d", "P_numD %", 100.0, 1), ("aog", "AOG %", 100.0, 1),
    ("aos", "AOS %", 100.0, 1), ("accuracy", "acc", 1.0, 3), ("completeness", "comp", 1.0, 3),
    ("overall", "overall", 1.0, 3), ("points", "points", 1.0, 0),
)


def nanmean(values) -> float:
    """Mean of the finite values (NaN when there is none)."""
    v = np.asarray([x for x in values if x is not None], dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else float("nan")


def summary_rows(results: dict, families) -> list[dict]:
    """One row per method x family (scene means) and per method over all scenes ("all")."""
    rows = []
    for method, scenes in results.items():
        for fam in list(families) + ["all"]:
            sel = [m for m in scenes.values() if fam == "all" or m["family"] == fam]
            if not sel:
                continue
            row = {"method": method, "split": fam, "scenes": len(sel)}
            for key, *_ in COLUMNS:
                if any(key in m for m in sel):
                    row[key] = nanmean(m.get(key) for m in sel)
            rows.append(row)
    return rows


#: Phases of a job in the order they run (:func:`aramvs.pipeline.scoreboard._synthetic_job`, ``dtu_mask_job``).
PHASES = ("render", "infer", "fuse", "depth_eval", "cloud_eval", "model_eval", "mask_eval")


def timing_rows(seconds: dict) -> list[dict]:
    """Mean wall seconds per phase of the synthetic jobs (per method) and of the DTU job.

    Args:
        seconds: method -> scene -> phase -> seconds (a scene's value None when its result
            was written without timings; it is left out).
    """
    rows = []
    for method, scenes in seconds.items():
        for split in ("synthetic", "dtu"):
            sel = [v for name, v in scenes.items() if v and ((name == "dtu_scan24") == (split == "dtu"))]
            if not sel:
                continue
            row = {"method": method, "split": split, "jobs": len(sel)}
            for ph in PHASES:
                if any(ph in v for v in sel):
                    row[ph] = nanmean(v.get(ph) for v in sel)
            row["total"] = nanmean(sum(v.values()) for v in sel)
            rows.append(row)
    return rows


def _fmt(v, factor: float = 1.0, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v * factor:.{digits}f}"


def _synthetic_lines(rows) -> list[str]:
    """The synthetic table's body: a line per method x split row."""
    return [f"| {r['method']} | {r['split']} | {r['scenes']} | " + " | ".join(_fmt(r.get(k), f, d) for k, _, f, d in COLUMNS)
            + " |" for r in rows]


def _dtu_lines(dtu: dict) -> list[str]:
    """The DTU mask-score table: header and a line per method."""
    return ["| method | views | points | coverage % | precision % | hull % |", "|---|---|---|---|---|---|"] + [
        f"| {m} | {s['views']} | {s['points']} | {_fmt(s['coverage'], 100, 1)} | "
        f"{_fmt(s['precision'], 100, 1)} | {_fmt(s['hull_share'], 100, 1)} |" for m, s in dtu.items()]


def markdown_table(doc: dict) -> str:
    """The page: synthetic test split, DTU mask scores, and the paper's DTU numbers beside."""
    cfg = doc["config"]
    w, h = cfg["size"]
    lines = [
        "# aramvs evaluation table", "",
        f"Synthetic test split, {cfg['scenes']} scene(s) per family at {w}x{h}, {cfg['num_views']} views, "
        f"{cfg['num_src']} sources; device {doc['device']}, backend {doc['backend']}; {doc['created']}.",
        f"Network weights: {doc.get('model_id') or '-'}; plane sweep: window {cfg['plane_sweep']['window']}, "
        f"{cfg['plane_sweep']['planes']} planes, mean of the best {cfg['plane_sweep']['top_k'] or 'all'} sources.",
        "EPE / e1 / e3 in intervals of (d_max - d_min) / 128 of each view's true depth (1st / 99th percentile "
        "widened 5 %), the same for every method; acc / comp / overall: DTU protocol after fusion, in "
        "DTU-equivalent mm (scene distance / (scene extent / 400)); P_numD: share within "
        f"{cfg['p_num_d_threshold']:g} depth units; AOG / AOS: the network's stage-2 range (paper Eq. 14).", "",
        "| method | split | scenes | " + " | ".join(c[1] for c in COLUMNS) + " |",
        "|---|---|---|" + "---|" * len(COLUMNS),
    ]
    jobs = doc.get("jobs")
    if jobs and jobs["done"] < jobs["total"]:
        lines[-2:-2] = [f"**Partial: {jobs['done']} of {jobs['total']} scene x method jobs done** "
                        "(a rerun with the same --out resumes).", ""]
    lines += _synthetic_lines(doc["rows"])
    lines += ["", "## Real DTU scan 24 (640x512, object-mask scores)", ""]
    if doc["dtu"]:
        lines += ["Coverage: object-mask pixels that keep a depth after fusion; precision: kept pixels inside "
                  "the masks; hull: fused points inside the masks' visual hull (of those landing in >= 3 views). "
                  "The masks are read by the scorer only. "
                  + (f"Reference views: {', '.join(map(str, cfg['dtu_views']))} only (of the scan's 49)."
                     if cfg.get("dtu_views") else "All 49 views."), "",
                  *_dtu_lines(doc["dtu"])]
    else:
        lines.append("Not measured (no DTU scene / masks folder given).")
    trows = timing_rows(doc.get("seconds") or {})
    if trows:
        lines += ["", "## Time per job (wall seconds, mean)", "",
                  f"Device {doc['device']}. render: the scene (0 when cached); *_eval: the metrics of each kind.", "",
                  "| method | split | jobs | " + " | ".join(PHASES) + " | total |",
                  "|---|---|---|" + "---|" * (len(PHASES) + 1)]
        for r in trows:
            lines.append(f"| {r['method']} | {r['split']} | {r['jobs']} | "
                         + " | ".join(_fmt(r.get(ph), 1, 1) for ph in PHASES) + f" | {_fmt(r['total'], 1, 1)} |")
    p = PAPER_DTU
    lines += ["", "## The paper's numbers (real DTU, for reference; not comparable one to one)", "",
              f"{p['setting']}: not the synthetic split above, and not the mask scores.", "",
              "| method | acc (mm) | comp (mm) | overall (mm) |", "|---|---|---|---|",
              f"| {p['method']} | {p['accuracy']:.3f} | {p['completeness']:.3f} | {p['overall']:.3f} |", ""]
    return "\n".join(lines)


def merge_docs(labelled, families=("objects", "room", "weak")) -> dict:
    """One table of several scoreboards (e.g. one per checkpoint), on the scenes all of them did.

    Args:
        labelled: ``[(label, scoreboard doc), ...]``; a doc's "network" rows are named by
            its label, other methods (the plane sweep) by the method. A name given by
            several docs (one label for a synthetic run and a DTU-only run) gets the union of
            their scenes; where two docs have the same scene or DTU row, the first one's.
        families: the synthetic families, in table order.

    Returns:
        {"rows": summary rows over the common scenes, "dtu": {name: mask scores},
        "common": sorted common scene names, "done": {name: scenes each one finished}}.
    """
    results: dict = {}
    dtu: dict = {}
    for label, doc in labelled:
        for method, scenes in doc["scenes"].items():
            name = label if method == "network" else method
            mine = results.setdefault(name, {})
            for k, v in scenes.items():
                mine.setdefault(k, v)
        for method, scores in doc.get("dtu", {}).items():
            dtu.setdefault(label if method == "network" else method, scores)
    with_scenes = [set(s) for s in results.values() if s]
    common = sorted(set.intersection(*with_scenes)) if with_scenes else []
    rows = summary_rows({n: {k: s[k] for k in common} for n, s in results.items() if s}, families)
    return {"rows": rows, "dtu": dtu, "common": common, "done": {n: len(s) for n, s in results.items()}}


def merged_markdown(merged: dict, title: str = "Evaluation table, several models") -> str:
    """The page of :func:`merge_docs`: synthetic rows on the common scenes, then DTU."""
    lines = [f"# {title}", "",
             f"Synthetic rows: the {len(merged['common'])} scene(s) every row finished "
             f"(scenes done per row: {', '.join(f'{n} {k}' for n, k in merged['done'].items())}).", "",
             "| method | split | scenes | " + " | ".join(c[1] for c in COLUMNS) + " |",
             "|---|---|---|" + "---|" * len(COLUMNS), *_synthetic_lines(merged["rows"])]
    lines += ["", "## Real DTU scan 24 (640x512, object-mask scores)", ""]
    if merged["dtu"]:
        lines += _dtu_lines(merged["dtu"])
    else:
        lines.append("Not measured by any of the merged scoreboards.")
    return "\n".join(lines) + "\n"
