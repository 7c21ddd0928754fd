"""The Warp functions the cost-volume layouts share: a reference pixel at a depth projected
into a source view, whether the sample lies inside it, the variance's clamp at zero.

They live apart from the kernels (:mod:`cost_volume`, :mod:`cost_volume_planar`,
:mod:`cost_volume_tex`) so that importing one layout's kernels does not import (and declare
the overloads of) another's: inference on the GPU needs the planar and texture modules only.
Warp compiles each function into the module of every kernel that calls it.
"""
from __future__ import annotations

from typing import Any

import warp as wp

from . import constants

MIN_SOURCE_DEPTH = wp.constant(constants.MIN_SOURCE_DEPTH)


@wp.func
def _project(rel: wp.array2d(dtype=Any), row: int, u: Any, v: Any, z: Any):
    """Source pixel (x, y), the source depth, and the derivatives dx/dz, dy/dz."""
    r0 = rel[row, 0] * u + rel[row, 1] * v + rel[row, 2]
    r1 = rel[row, 4] * u + rel[row, 5] * v + rel[row, 6]
    r2 = rel[row, 8] * u + rel[row, 9] * v + rel[row, 10]
    p0 = r0 * z + rel[row, 3]
    p1 = r1 * z + rel[row, 7]
    p2 = r2 * z + rel[row, 11]
    x = p0
    y = p1
    dxdz = p0 * type(z)(0.0)
    dydz = p0 * type(z)(0.0)
    if p2 > type(z)(MIN_SOURCE_DEPTH):
        x = p0 / p2
        y = p1 / p2
        dxdz = (r0 - x * r2) / p2
        dydz = (r1 - y * r2) / p2
    return x, y, p2, dxdz, dydz


@wp.func
def _inside(x: Any, y: Any, p2: Any, W: int, H: int):
    """Whether the sample has any in-image tap (and lies in front of the camera)."""
    ok = p2 > type(x)(MIN_SOURCE_DEPTH)
    ok = ok and x > type(x)(-1.0) and y > type(x)(-1.0)
    ok = ok and x < type(x)(float(W)) and y < type(x)(float(H))
    return ok


@wp.func
def _clamp0(var: Any):
    """max(var, 0) that keeps NaN (as ``torch.clamp_min``); its gradient mask is var >= 0."""
    return wp.where(var < type(var)(0.0), type(var)(0.0), var)
