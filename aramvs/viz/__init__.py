"""Pictures: colour maps, PNG writing, point-cloud renders and the one-page report.

The renders (:mod:`aramvs.viz.render`, which needs torch) load on first use of one of their
names; the colour maps, PNG writing and the report need numpy and OpenCV only (the writer
processes of ``aramvs infer`` import them without torch).
"""
from aramvs.viz.colormap import (COLORMAPS, apply_colormap, colorize_confidence, colorize_depth,
                                 colorize_error, robust_range, to_uint8_image, write_png)
from aramvs.viz.report import (Panel, ReportLayout, compose_report, fit_image, metrics_panel, view_panels,
                               write_report)

_RENDER = ("auto_cameras", "project", "render_points", "render_views")

__all__ = [
    "COLORMAPS", "apply_colormap", "colorize_confidence", "colorize_depth", "colorize_error",
    "robust_range", "to_uint8_image", "write_png",
    *_RENDER,
    "Panel", "ReportLayout", "compose_report", "fit_image", "metrics_panel", "view_panels", "write_report",
]


def __getattr__(name: str):
    if name in _RENDER:
        from aramvs.viz import render

        return getattr(render, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
