"""Fused homography warping + variance aggregation, channel-planar layout (the GPU layout).

Same maths as :mod:`cost_volume` (the channels-last vec4 layout), organised for the memory
system of a GPU:

* Features stay in torch's own layout ([B, C, H, W] and [B * V, C, H, W]: no copy). Threads
  of a warp are neighbouring reference pixels, so for every channel their bilinear taps in a
  source view are neighbouring addresses of one channel plane: each load instruction of the
  warp touches one or two cache lines (the channels-last layout touches one line per thread).
  On the CPU the same kernels stream each channel plane in order.
* One thread per (channel chunk of ``CHUNK`` channels, b, d, y, x): every source view is
  projected once per thread (not once per channel block), the four tap addresses and weights
  are computed once, then the chunk's channels are sampled with the accumulators (sum and
  sum of squares) in registers. Nothing but the [B, C, D, H, W] output is written.
* The backward recomputes the samples; the source-feature gradient is scattered with atomics
  (neighbouring threads hit neighbouring addresses, so the atomics of a warp coalesce); the
  depth gradient of each chunk goes to its own plane of a [n_chunks * B, D, H, W] buffer
  (plain stores, summed over the chunks afterwards), so no atomics touch it.

Layouts:
    ref      [B, C, H, W]
    src      [B * V, C, H, W]
    rel      [B * V, 12]          rows 0..2 of the 4x4 map ref (u z, v z, z, 1) -> source
    depth    [B, D, H, W]
    out      [B * C, D, H, W]
    launch   (n * B, D, H, W) for chunks [chunk0, chunk0 + n): CPU launches are tiled over
             chunk ranges from several threads, with disjoint outputs.
"""
from __future__ import annotations

import os
from typing import Any

import warp as wp

from .cost_volume import _inside, _project

# The backward is hand-written (above): no adjoint code (half the build time).
wp.set_module_options({"enable_backward": False})

# Channels per thread (compile-time: the accumulators are unrolled into registers). 8 was
# the fastest measured (bench/RESULTS.md); ARAMVS_CV_CHUNK (4, 8 or 16) is for tuning runs.
CHUNK = int(os.environ.get("ARAMVS_CV_CHUNK", "8"))
if CHUNK not in (4, 8, 16):
    raise ValueError(f"ARAMVS_CV_CHUNK must be 4, 8 or 16, got {CHUNK}")


@wp.func
def _taps(sx: Any, sy: Any, H: int, W: int):
    """Clamped tap coordinates and the four bilinear weights (zero for taps outside)."""
    one = type(sx)(1.0)
    zero = type(sx)(0.0)
    fx = wp.floor(sx)
    fy = wp.floor(sy)
    x0 = int(fx)
    y0 = int(fy)
    ax = sx - fx
    ay = sy - fy
    kx0 = wp.where(x0 >= 0, one, zero)
    kx1 = wp.where(x0 + 1 < W, one, zero)
    ky0 = wp.where(y0 >= 0, one, zero)
    ky1 = wp.where(y0 + 1 < H, one, zero)
    xa = wp.max(x0, 0)
    xb = wp.min(x0 + 1, W - 1)
    ya = wp.max(y0, 0)
    yb = wp.min(y0 + 1, H - 1)
    return xa, xb, ya, yb, ax, ay, kx0, kx1, ky0, ky1


@wp.func
def _scatter_chunk(grad: wp.array4d(dtype=Any), row: int, c0: int, C: int, xx: int, yy: int, coef: Any, w: Any):
    """grad[row, c0 + i, yy, xx] += coef[i] * w for the chunk's channels (none if w == 0)."""
    if w != type(w)(0.0):
        for i in range(CHUNK):
            if c0 + i < C:
                wp.atomic_add(grad, row, c0 + i, yy, xx, coef[i] * w)


@wp.kernel
def cost_volume_fwd_planar(
    ref: wp.array4d(dtype=Any),
    src: wp.array4d(dtype=Any),
    rel: wp.array2d(dtype=Any),
    depth: wp.array4d(dtype=Any),
    V: int,
    C: int,
    n: int,
    chunk0: int,
    out: wp.array4d(dtype=Any),
):
    kb, d, y, x = wp.tid()
    b = kb % ref.shape[0]
    c0 = (chunk0 + kb // ref.shape[0]) * CHUNK
    H = ref.shape[2]
    W = ref.shape[3]
    z = depth[b, d, y, x]
    zero = type(z)(0.0)
    one = type(z)(1.0)
    u = type(z)(float(x))
    v = type(z)(float(y))
    inv_n = one / type(z)(float(V + 1))
    s = wp.vector(zero, length=CHUNK)
    q = wp.vector(zero, length=CHUNK)
    for i in range(CHUNK):
        if c0 + i < C:
            r = ref[b, c0 + i, y, x]
            s[i] = r
            q[i] = r * r
    for j in range(V):
        row = b * V + j
        sx, sy, p2, dxdz, dydz = _project(rel, row, u, v, z)
        if _inside(sx, sy, p2, W, H):
            xa, xb, ya, yb, ax, ay, kx0, kx1, ky0, ky1 = _taps(sx, sy, H, W)
            w00 = (one - ax) * (one - ay) * kx0 * ky0
            w10 = ax * (one - ay) * kx1 * ky0
            w01 = (one - ax) * ay * kx0 * ky1
            w11 = ax * ay * kx1 * ky1
            for i in range(CHUNK):
                c = c0 + i
                if c < C:
                    f = (w00 * src[row, c, ya, xa] + w10 * src[row, c, ya, xb]
                         + w01 * src[row, c, yb, xa] + w11 * src[row, c, yb, xb])
                    s[i] = s[i] + f
                    q[i] = q[i] + f * f
    for i in range(CHUNK):
        c = c0 + i
        if c < C:
            m = s[i] * inv_n
            out[b * C + c, d, y, x] = q[i] * inv_n - m * m


@wp.kernel
def cost_volume_bwd_planar(
    ref: wp.array4d(dtype=Any),
    src: wp.array4d(dtype=Any),
    rel: wp.array2d(dtype=Any),
    depth: wp.array4d(dtype=Any),
    grad_out: wp.array4d(dtype=Any),
    V: int,
    C: int,
    n: int,
    chunk0: int,
    want_ref: int,
    want_src: int,
    want_depth: int,
    grad_ref: wp.array4d(dtype=Any),
    grad_src: wp.array4d(dtype=Any),
    grad_depth: wp.array4d(dtype=Any),
):
    """Gradients of the chunk's channels; grad_depth [n_chunks * B, D, H, W] gets its plane.

    With out = mean(f^2) - mean(f)^2 over the N = V + 1 views, d out / d f_i = 2/N (f_i - m).
    grad_ref is accumulated and grad_src scattered with atomics (both must start at zero);
    grad_depth[chunk * B + b] is stored.
    """
    kb, d, y, x = wp.tid()
    B = ref.shape[0]
    b = kb % B
    chunk = chunk0 + kb // B
    c0 = chunk * CHUNK
    H = ref.shape[2]
    W = ref.shape[3]
    z = depth[b, d, y, x]
    zero = type(z)(0.0)
    one = type(z)(1.0)
    u = type(z)(float(x))
    v = type(z)(float(y))
    inv_n = one / type(z)(float(V + 1))
    two_n = type(z)(2.0) * inv_n
    r = wp.vector(zero, length=CHUNK)
    g = wp.vector(zero, length=CHUNK)
    for i in range(CHUNK):
        if c0 + i < C:
            r[i] = ref[b, c0 + i, y, x]
            g[i] = grad_out[b * C + c0 + i, d, y, x] * two_n
    s = wp.vector(zero, length=CHUNK)
    for i in range(CHUNK):
        s[i] = r[i]
    for j in range(V):
        row = b * V + j
        sx, sy, p2, dxdz, dydz = _project(rel, row, u, v, z)
        if _inside(sx, sy, p2, W, H):
            xa, xb, ya, yb, ax, ay, kx0, kx1, ky0, ky1 = _taps(sx, sy, H, W)
            w00 = (one - ax) * (one - ay) * kx0 * ky0
            w10 = ax * (one - ay) * kx1 * ky0
            w01 = (one - ax) * ay * kx0 * ky1
            w11 = ax * ay * kx1 * ky1
            for i in range(CHUNK):
                c = c0 + i
                if c < C:
                    s[i] = s[i] + (w00 * src[row, c, ya, xa] + w10 * src[row, c, ya, xb]
                                   + w01 * src[row, c, yb, xa] + w11 * src[row, c, yb, xb])
    m = s * inv_n
    if want_ref != 0:
        for i in range(CHUNK):
            if c0 + i < C:
                wp.atomic_add(grad_ref, b, c0 + i, y, x, g[i] * (r[i] - m[i]))
    gz = zero
    for j in range(V):
        row = b * V + j
        sx, sy, p2, dxdz, dydz = _project(rel, row, u, v, z)
        if _inside(sx, sy, p2, W, H):
            xa, xb, ya, yb, ax, ay, kx0, kx1, ky0, ky1 = _taps(sx, sy, H, W)
            coef = wp.vector(zero, length=CHUNK)
            for i in range(CHUNK):
                c = c0 + i
                if c < C:
                    f00 = src[row, c, ya, xa] * kx0 * ky0
                    f10 = src[row, c, ya, xb] * kx1 * ky0
                    f01 = src[row, c, yb, xa] * kx0 * ky1
                    f11 = src[row, c, yb, xb] * kx1 * ky1
                    top = f00 + (f10 - f00) * ax
                    bot = f01 + (f11 - f01) * ax
                    f = top + (bot - top) * ay
                    dfdx = (f10 - f00) * (one - ay) + (f11 - f01) * ay
                    dfdy = bot - top
                    k = g[i] * (f - m[i])
                    coef[i] = k
                    gz += k * (dfdx * dxdz + dfdy * dydz)
            if want_src != 0:
                _scatter_chunk(grad_src, row, c0, C, xa, ya, coef, (one - ax) * (one - ay) * kx0 * ky0)
                _scatter_chunk(grad_src, row, c0, C, xb, ya, coef, ax * (one - ay) * kx1 * ky0)
                _scatter_chunk(grad_src, row, c0, C, xa, yb, coef, (one - ax) * ay * kx0 * ky1)
                _scatter_chunk(grad_src, row, c0, C, xb, yb, coef, ax * ay * kx1 * ky1)
    if want_depth != 0:
        grad_depth[chunk * B + b, d, y, x] = gz


def _declare_overloads() -> None:
    for dt in (wp.float32, wp.float64):
        a4 = wp.array4d(dtype=dt)
        a2 = wp.array2d(dtype=dt)
        wp.overload(cost_volume_fwd_planar, {"ref": a4, "src": a4, "rel": a2, "depth": a4, "out": a4})
        wp.overload(
            cost_volume_bwd_planar,
            {"ref": a4, "src": a4, "rel": a2, "depth": a4, "grad_out": a4,
             "grad_ref": a4, "grad_src": a4, "grad_depth": a4},
        )


_declare_overloads()
