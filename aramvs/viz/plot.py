"""Line plots drawn with OpenCV (no plotting library needed): loss and validation curves."""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import cv2
import numpy as np

#: Line colours (RGB), in series order.
PALETTE = ((31, 119, 180), (214, 39, 40), (44, 160, 44), (255, 127, 14), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (127, 127, 127))


def _ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    if not hi > lo:
        return [lo]
    raw = (hi - lo) / n
    mag = 10 ** math.floor(math.log10(raw))
    step = min((m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw), default=10 * mag)
    start = math.ceil(lo / step) * step
    return [start + k * step for k in range(int((hi - start) / step) + 1)]


def _fmt(v: float) -> str:
    if v == 0:
        return "0"
    a = abs(v)
    if float(v).is_integer() and a < 1e6:  # whole numbers (steps, counts) as they are, not 5e+03
        return str(int(v))
    if a >= 1e4 or a < 1e-2:
        return f"{v:.1e}"
    return f"{v:.3g}"


def line_plot(series: Mapping[str, tuple[Sequence[float], Sequence[float]]], *, size: tuple[int, int] = (360, 640),
              title: str = "", xlabel: str = "", ylabel: str = "", log_y: bool = False) -> np.ndarray:
    """An RGB uint8 [H, W, 3] line plot of named (x, y) series, with axes, ticks and a legend.

    Args:
        series: name -> (x values, y values); non-finite points are skipped.
        size: (height, width) in pixels.
        log_y: logarithmic y axis (non-positive values are skipped).
    """
    H, W = size
    img = np.full((H, W, 3), 255, np.uint8)
    left, right, top, bottom = 70, 20, 34 if title else 14, 42
    pts = {}
    for name, (xs, ys) in series.items():
        x, y = np.asarray(xs, float), np.asarray(ys, float)
        ok = np.isfinite(x) & np.isfinite(y) & ((y > 0) if log_y else True)
        if ok.any():
            pts[name] = (x[ok], np.log10(y[ok]) if log_y else y[ok])
    font = cv2.FONT_HERSHEY_SIMPLEX
    if title:
        cv2.putText(img, title, (left, 22), font, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    x0, x1, y0, y1 = left, W - right, H - bottom, top
    cv2.rectangle(img, (x0, y1), (x1, y0), (0, 0, 0), 1)
    if not pts:
        cv2.putText(img, "no data", (x0 + 10, (y0 + y1) // 2), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        return img
    allx = np.concatenate([p[0] for p in pts.values()])
    ally = np.concatenate([p[1] for p in pts.values()])
    xl, xh = float(allx.min()), float(allx.max())
    yl, yh = float(ally.min()), float(ally.max())
    if xh <= xl:
        xh = xl + 1.0
    if yh <= yl:
        yl, yh = yl - 0.5, yh + 0.5
    pad = 0.05 * (yh - yl)
    yl, yh = yl - pad, yh + pad

    def px(x, y):
        return (x0 + (x - xl) / (xh - xl) * (x1 - x0), y0 - (y - yl) / (yh - yl) * (y0 - y1))

    for t in _ticks(xl, xh):
        u, _ = px(t, yl)
        cv2.line(img, (int(u), y0), (int(u), y0 + 4), (0, 0, 0), 1)
        cv2.putText(img, _fmt(t), (int(u) - 14, y0 + 18), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    for t in _ticks(yl, yh):
        _, v = px(xl, t)
        cv2.line(img, (x0 - 4, int(v)), (x1, int(v)), (225, 225, 225), 1)
        label = _fmt(10 ** t) if log_y else _fmt(t)
        cv2.putText(img, label, (4, int(v) + 4), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    if xlabel:
        cv2.putText(img, xlabel, ((x0 + x1) // 2 - 20, H - 8), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    if ylabel:
        cv2.putText(img, ylabel, (4, y1 - 4 if not title else 30), font, 0.4, (80, 80, 80), 1, cv2.LINE_AA)
    for k, (name, (x, y)) in enumerate(pts.items()):
        c = PALETTE[k % len(PALETTE)]
        poly = np.array([px(a, b) for a, b in zip(x, y)], np.float64)
        if len(poly) == 1:
            cv2.circle(img, tuple(int(v) for v in poly[0]), 3, c, -1, cv2.LINE_AA)
        else:
            cv2.polylines(img, [np.round(poly).astype(np.int32)], False, c, 2, cv2.LINE_AA)
        ly = y1 + 16 + 16 * k
        cv2.line(img, (x1 - 150, ly - 4), (x1 - 128, ly - 4), c, 2)
        cv2.putText(img, name[:22], (x1 - 122, ly), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def training_curves(train: Sequence[Mapping], val: Sequence[Mapping], *, title: str = "") -> np.ndarray:
    """Training loss (median over 25 steps) and validation e1 / e3 curves side by side.

    Args:
        train: records with "step" and "loss" (a ``train_log.jsonl``'s step lines).
        val: records with "step" and "val" -> "all" -> "e1", "e3" (its validation lines).

    Returns:
        RGB uint8 [360, 1280, 3].
    """
    import statistics

    steps = [r["step"] for r in train]
    loss = [r["loss"] for r in train]
    sm = [statistics.median(loss[max(0, i - 24):i + 1]) for i in range(len(loss))]
    left = line_plot({"loss (median of 25)": (steps, sm)}, title=f"{title} training loss".strip(), xlabel="step",
                     log_y=True)
    vs = [r["step"] for r in val]
    series = {"val e1 %": (vs, [100 * r["val"]["all"]["e1"] for r in val]),
              "val e3 %": (vs, [100 * r["val"]["all"]["e3"] for r in val])}
    right = line_plot(series, title=f"{title} validation (synthetic val split)".strip(), xlabel="step")
    return np.concatenate([left, right], axis=1)
