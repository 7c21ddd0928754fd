"""Depth-map fusion: per-pixel photometric + geometric consistency and the fused point.

One thread per reference pixel (m, y, x) of a chunk of references [n0, n0 + M). For every
source view of the reference it does MVSNet's forward-backward check:

1. lift the reference pixel with its depth d into the reference camera,
2. move it into the source camera and project it (pixel centres on integers),
3. sample the source depth map bilinearly there (all four taps inside the image and
   valid, i.e. finite and > 0; otherwise the view is not consistent),
4. lift that source point and move it back into the reference camera,
5. reprojection error = pixel distance of its projection to (x, y); relative depth error
   = |z_back - d| / d.

``mode`` 0 ("standard"): a view is consistent when both errors are below the fixed
thresholds, and the pixel is geometrically consistent with at least ``min_views`` views.
``mode`` 1 ("dynamic", D2HC-RMVSNet): view k passes level l (``level_lo <= l <= level_hi``)
when err < l / dist_base and rel < l / rel_base; its level is the smallest level it passes
(thresholds grow with l, so it passes every level above). The pixel is consistent when
some level l has at least l views passing it. Views that pass ``level_hi`` count as
consistent for the fused point.

The fused point averages the reference point and the consistent views' back-projected
points (``average`` 0), or the depths along the reference ray (``average`` 1, MVSNet's
python fusion), and is written in world coordinates for every valid pixel.

Outputs per pixel: ``flags`` (bits of ``constants``: FLAG_PHOTOMETRIC, valid depth and
conf > threshold; FLAG_GEOMETRIC, geometric pass; FLAG_VALID, valid depth) and ``points``
(zero for invalid pixels).

Layouts (Warp arrays have at most 4 dims):
    depth, conf  [N, H, W]       all views (sources are sampled from ``depth``)
    K, Kinv      [N, 3, 3]
    rel          [N * S, 3, 4]   reference camera -> source camera, row n * S + k
    rel_inv      [N * S, 3, 4]   source camera -> reference camera
    cam_to_world [N, 3, 4]
    sources      [N, S] int32    -1 = no source in that slot
    flags        [M, H, W] uint8, points [M, H, W, 3]   the chunk's references only
A launch covers the rows [row0, row0 + rows) of the chunk's M * H rows, so CPU launches can
be tiled over rows with disjoint outputs.
"""
from __future__ import annotations

from typing import Any

import warp as wp

from . import _launch, constants

# Fusion is not differentiable: no adjoint code (smaller, faster-compiling module).
wp.set_module_options({"enable_backward": False})

# Most dynamic-consistency levels one launch supports (length of the per-pixel histogram).
MAX_LEVELS = constants.MAX_DYNAMIC_LEVELS
FLAG_PHOTOMETRIC = wp.constant(constants.FLAG_PHOTOMETRIC)
FLAG_GEOMETRIC = wp.constant(constants.FLAG_GEOMETRIC)
FLAG_VALID = wp.constant(constants.FLAG_VALID)

_level_hist = wp.types.vector(length=MAX_LEVELS, dtype=wp.int32)


@wp.func
def _valid_depth(d: Any):
    return wp.isfinite(d) and d > type(d)(0.0)


@wp.func
def _bilinear_depth(depth: wp.array3d(dtype=Any), s: int, us: Any, vs: Any, H: int, W: int):
    """Bilinear source depth at (us, vs) (inside [0, W-1] x [0, H-1]); 0 if a tap is invalid."""
    one = type(us)(1.0)
    x0 = wp.min(int(wp.floor(us)), W - 2)
    y0 = wp.min(int(wp.floor(vs)), H - 2)
    ax = us - type(us)(float(x0))
    ay = vs - type(us)(float(y0))
    d00 = depth[s, y0, x0]
    d10 = depth[s, y0, x0 + 1]
    d01 = depth[s, y0 + 1, x0]
    d11 = depth[s, y0 + 1, x0 + 1]
    ok = _valid_depth(d00) and _valid_depth(d10) and _valid_depth(d01) and _valid_depth(d11)
    val = type(us)(0.0)
    if ok:
        val = (one - ay) * ((one - ax) * d00 + ax * d10) + ay * ((one - ax) * d01 + ax * d11)
    return val


@wp.func
def _affine(M: wp.array3d(dtype=Any), i: int, x: Any, y: Any, z: Any):
    """Rows 0..2 of the 4x4 (or 3x4) matrix M[i] applied to (x, y, z, 1)."""
    return (M[i, 0, 0] * x + M[i, 0, 1] * y + M[i, 0, 2] * z + M[i, 0, 3],
            M[i, 1, 0] * x + M[i, 1, 1] * y + M[i, 1, 2] * z + M[i, 1, 3],
            M[i, 2, 0] * x + M[i, 2, 1] * y + M[i, 2, 2] * z + M[i, 2, 3])


@wp.func
def _linear(M: wp.array3d(dtype=Any), i: int, x: Any, y: Any, z: Any):
    """The 3x3 matrix M[i] applied to (x, y, z)."""
    return (M[i, 0, 0] * x + M[i, 0, 1] * y + M[i, 0, 2] * z,
            M[i, 1, 0] * x + M[i, 1, 1] * y + M[i, 1, 2] * z,
            M[i, 2, 0] * x + M[i, 2, 1] * y + M[i, 2, 2] * z)


@wp.func
def _back_project(Kinv: wp.array3d(dtype=Any), i: int, u: Any, v: Any, d: Any):
    """Camera-frame point of pixel (u, v) at depth d: (Kinv[i] @ (u, v, 1)) * d."""
    return ((Kinv[i, 0, 0] * u + Kinv[i, 0, 1] * v + Kinv[i, 0, 2]) * d,
            (Kinv[i, 1, 0] * u + Kinv[i, 1, 1] * v + Kinv[i, 1, 2]) * d,
            (Kinv[i, 2, 0] * u + Kinv[i, 2, 1] * v + Kinv[i, 2, 2]) * d)


@wp.kernel
def fusion_consistency(
    depth: wp.array3d(dtype=Any),
    conf: wp.array3d(dtype=Any),
    K: wp.array3d(dtype=Any),
    Kinv: wp.array3d(dtype=Any),
    rel: wp.array3d(dtype=Any),
    rel_inv: wp.array3d(dtype=Any),
    cam_to_world: wp.array3d(dtype=Any),
    sources: wp.array2d(dtype=wp.int32),
    n0: int,
    row0: int,
    mode: int,
    min_views: int,
    conf_thr: Any,
    reproj_thr: Any,
    rel_thr: Any,
    level_lo: int,
    level_hi: int,
    dist_base: Any,
    rel_base: Any,
    average: int,
    flags: wp.array3d(dtype=wp.uint8),
    points: wp.array4d(dtype=Any),
):
    i, x = wp.tid()
    H = depth.shape[1]
    W = depth.shape[2]
    S = sources.shape[1]
    r = row0 + i
    m = r // H
    y = r - m * H
    n = n0 + m
    d = depth[n, y, x]
    zero = type(conf_thr)(0.0)
    one = type(conf_thr)(1.0)
    points[m, y, x, 0] = zero
    points[m, y, x, 1] = zero
    points[m, y, x, 2] = zero
    if not _valid_depth(d):
        flags[m, y, x] = wp.uint8(0)
        return
    u = type(d)(float(x))
    v = type(d)(float(y))
    Wm1 = type(d)(float(W - 1))
    Hm1 = type(d)(float(H - 1))
    # the reference point in the reference camera
    xr, yr, zr = _back_project(Kinv, n, u, v, d)
    sx = xr
    sy = yr
    sz = zr
    sd = d
    count = int(0)
    hist = _level_hist()
    for k in range(S):
        s = sources[n, k]
        if s < 0:
            continue
        row = n * S + k
        xs, ys, zs = _affine(rel, row, xr, yr, zr)
        if not (zs > zero):
            continue
        pu, pv, pz = _linear(K, s, xs, ys, zs)
        if not (pz > zero):
            continue
        us = pu / pz
        vs = pv / pz
        if not (us >= zero and us <= Wm1 and vs >= zero and vs <= Hm1):
            continue
        ds = _bilinear_depth(depth, s, us, vs, H, W)
        if not (ds > zero):
            continue
        # the source point, back in the reference camera
        xs2, ys2, zs2 = _back_project(Kinv, s, us, vs, ds)
        xb, yb, zb = _affine(rel_inv, row, xs2, ys2, zs2)
        if not (zb > zero):
            continue
        qu, qv, qz = _linear(K, n, xb, yb, zb)
        if not (qz > zero):
            continue
        du = qu / qz - u
        dv = qv / qz - v
        err = wp.sqrt(du * du + dv * dv)
        rerr = wp.abs(zb - d) / d
        consistent = bool(False)
        if mode == 0:
            consistent = err < reproj_thr and rerr < rel_thr
        else:
            level = int(-1)
            for l in range(level_lo, level_hi + 1):
                if level < 0:
                    fl = type(d)(float(l))
                    if err < fl / dist_base and rerr < fl / rel_base:
                        level = l
            if level >= 0:
                hist[level - level_lo] = hist[level - level_lo] + 1
                consistent = True
        if consistent:
            count += 1
            sx += xb
            sy += yb
            sz += zb
            sd += zb
    geo = bool(False)
    if mode == 0:
        geo = count >= min_views
    else:
        acc = int(0)
        for l in range(level_lo, level_hi + 1):
            acc += hist[l - level_lo]
            if acc >= l:
                geo = True
    inv = one / type(d)(float(count + 1))
    px = sx * inv
    py = sy * inv
    pz3 = sz * inv
    if average == 1:
        dm = sd * inv
        px, py, pz3 = _back_project(Kinv, n, u, v, dm)
    wx, wy, wz = _affine(cam_to_world, n, px, py, pz3)
    points[m, y, x, 0] = wx
    points[m, y, x, 1] = wy
    points[m, y, x, 2] = wz
    f = int(FLAG_VALID)
    if conf[n, y, x] > conf_thr:
        f = f + FLAG_PHOTOMETRIC
    if geo:
        f = f + FLAG_GEOMETRIC
    flags[m, y, x] = wp.uint8(f)


def _declare_overloads() -> None:
    for dt in (wp.float32, wp.float64):
        a3 = wp.array3d(dtype=dt)
        _launch.declare(
            fusion_consistency, dt,
            {"depth": a3, "conf": a3, "K": a3, "Kinv": a3, "rel": a3, "rel_inv": a3,
             "cam_to_world": a3, "conf_thr": dt, "reproj_thr": dt, "rel_thr": dt,
             "dist_base": dt, "rel_base": dt, "points": wp.array4d(dtype=dt)},
        )


_declare_overloads()
