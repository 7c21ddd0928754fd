"""Fused homography warping + variance aggregation (forward and hand-written backward).

One thread per (b, d, y, x) reference sample. Features travel channels-last in blocks of 4
(``vec4`` loads: one 16-byte (float32) or 32-byte (float64) load per bilinear tap serves 4
channels). For each block the thread projects the reference pixel at depth
``depth[b, d, y, x]`` into every source view, samples bilinearly (pixel centres on
integers, zero outside the image, zero for points at or behind the source camera) and
accumulates the sum and the sum of squares in registers, so no per-view volume is ever
written: the only large write is the [B, C, D, H, W] output. The variance
mean(f^2) - mean(f)^2 is clamped at zero (float rounding can take it slightly below); the
backward gives no gradient where the clamp is active (as ``torch.clamp_min`` in the twin).

The backward recomputes the samples (only the inputs are saved) and scatters the
source-feature gradient with atomics; Warp's automatic adjoint cannot be used for it as is
(see the toolchain notes: atomics and their indices have no useful adjoint), so it is
hand-written.

Layouts (Warp arrays have at most 4 dims; Cb = ceil(C / 4) channel blocks):
    ref      [B, H, W, Cb]        vec4, channels-last, zero-padded to 4 * Cb channels
    src      [B * V, H, W, Cb]    vec4
    rel      [B * V, 12]          rows 0..2 of the 4x4 map ref (u z, v z, z, 1) -> source
    depth    [B, D, H, W]
    out      [B * C, D, H, W]     channel-first output, only the C real channels written
Kernels take a channel-block range [k0, k1) so CPU launches can be tiled over channel blocks
from several threads with disjoint outputs.
"""
from __future__ import annotations

from typing import Any

import warp as wp

from . import _launch
from ._projection import _clamp0, _inside, _project

# The backward is hand-written (above): no adjoint code (half the build time).
wp.set_module_options({"enable_backward": False})


@wp.func
def _tap(src: wp.array4d(dtype=Any), n: int, yy: int, xx: int, k: int, H: int, W: int):
    """src[n, yy, xx, k] (4 channels), zero outside the image."""
    val = src.dtype()
    if xx >= 0 and xx < W and yy >= 0 and yy < H:
        val = src[n, yy, xx, k]
    return val


@wp.func
def _bilinear(src: wp.array4d(dtype=Any), n: int, k: int, x0: int, y0: int, ax: Any, ay: Any, H: int, W: int):
    """Bilinear sample of 4 channels and its derivatives along x and y."""
    one = type(ax)(1.0)
    f00 = _tap(src, n, y0, x0, k, H, W)
    f10 = _tap(src, n, y0, x0 + 1, k, H, W)
    f01 = _tap(src, n, y0 + 1, x0, k, H, W)
    f11 = _tap(src, n, y0 + 1, x0 + 1, k, H, W)
    top = f00 + (f10 - f00) * ax
    bot = f01 + (f11 - f01) * ax
    val = top + (bot - top) * ay
    dfdx = (f10 - f00) * (one - ay) + (f11 - f01) * ay
    dfdy = bot - top
    return val, dfdx, dfdy


@wp.func
def _scatter(grad: wp.array4d(dtype=Any), n: int, k: int, x0: int, y0: int, ax: Any, ay: Any, g: Any, H: int, W: int):
    one = type(ax)(1.0)
    if y0 >= 0 and y0 < H:
        if x0 >= 0 and x0 < W:
            wp.atomic_add(grad, n, y0, x0, k, g * ((one - ax) * (one - ay)))
        if x0 + 1 < W:
            wp.atomic_add(grad, n, y0, x0 + 1, k, g * (ax * (one - ay)))
    if y0 + 1 < H:
        if x0 >= 0 and x0 < W:
            wp.atomic_add(grad, n, y0 + 1, x0, k, g * ((one - ax) * ay))
        if x0 + 1 < W:
            wp.atomic_add(grad, n, y0 + 1, x0 + 1, k, g * (ax * ay))


@wp.kernel
def cost_volume_fwd(
    ref: wp.array4d(dtype=Any),
    src: wp.array4d(dtype=Any),
    rel: wp.array2d(dtype=Any),
    depth: wp.array4d(dtype=Any),
    V: int,
    C: int,
    k0: int,
    k1: int,
    out: wp.array4d(dtype=Any),
):
    b, d, y, x = wp.tid()
    H = ref.shape[1]
    W = ref.shape[2]
    z = depth[b, d, y, x]
    u = type(z)(float(x))
    v = type(z)(float(y))
    inv_n = type(z)(1.0) / type(z)(float(V + 1))
    for k in range(k0, k1):
        r = ref[b, y, x, k]
        s = r
        q = wp.cw_mul(r, r)
        for j in range(V):
            row = b * V + j
            sx, sy, p2, dxdz, dydz = _project(rel, row, u, v, z)
            if _inside(sx, sy, p2, W, H):
                fx = wp.floor(sx)
                fy = wp.floor(sy)
                f, gx, gy = _bilinear(src, row, k, int(fx), int(fy), sx - fx, sy - fy, H, W)
                s += f
                q += wp.cw_mul(f, f)
        m = s * inv_n
        var = q * inv_n - wp.cw_mul(m, m)
        c = 4 * k
        out[b * C + c, d, y, x] = _clamp0(var[0])
        if c + 1 < C:
            out[b * C + c + 1, d, y, x] = _clamp0(var[1])
        if c + 2 < C:
            out[b * C + c + 2, d, y, x] = _clamp0(var[2])
        if c + 3 < C:
            out[b * C + c + 3, d, y, x] = _clamp0(var[3])


@wp.kernel
def cost_volume_bwd(
    ref: wp.array4d(dtype=Any),
    src: wp.array4d(dtype=Any),
    rel: wp.array2d(dtype=Any),
    depth: wp.array4d(dtype=Any),
    grad_out: wp.array4d(dtype=Any),
    V: int,
    C: int,
    k0: int,
    k1: int,
    want_ref: int,
    want_src: int,
    want_depth: int,
    grad_ref: wp.array4d(dtype=Any),
    grad_src: wp.array4d(dtype=Any),
    grad_depth: wp.array4d(dtype=Any),
):
    """Gradients for channel blocks [k0, k1); grad_depth [B, D, H, W] gets this range's share.

    With out = mean(f^2) - mean(f)^2 over the N = V + 1 views, d out / d f_i = 2/N (f_i - m),
    and zero where the forward clamped a negative variance to zero. Each view is projected
    twice per block (once for the means, once for the gradients).
    grad_ref and grad_depth are accumulated (+=) and grad_src scattered with atomics, so all
    three must start at zero. grad_ref / grad_src are channels-last vec4 like ref / src.
    """
    b, d, y, x = wp.tid()
    H = ref.shape[1]
    W = ref.shape[2]
    z = depth[b, d, y, x]
    u = type(z)(float(x))
    v = type(z)(float(y))
    zero = type(z)(0.0)
    inv_n = type(z)(1.0) / type(z)(float(V + 1))
    two_n = type(z)(2.0) * inv_n
    gz = zero
    for k in range(k0, k1):
        c = 4 * k
        r = ref[b, y, x, k]
        g = r * zero
        g[0] = grad_out[b * C + c, d, y, x] * two_n
        if c + 1 < C:
            g[1] = grad_out[b * C + c + 1, d, y, x] * two_n
        if c + 2 < C:
            g[2] = grad_out[b * C + c + 2, d, y, x] * two_n
        if c + 3 < C:
            g[3] = grad_out[b * C + c + 3, d, y, x] * two_n
        s = r
        q = wp.cw_mul(r, r)
        for j in range(V):
            row = b * V + j
            sx, sy, p2, dxdz, dydz = _project(rel, row, u, v, z)
            if _inside(sx, sy, p2, W, H):
                fx = wp.floor(sx)
                fy = wp.floor(sy)
                f, gx, gy = _bilinear(src, row, k, int(fx), int(fy), sx - fx, sy - fy, H, W)
                s += f
                q += wp.cw_mul(f, f)
        m = s * inv_n
        var = q * inv_n - wp.cw_mul(m, m)  # as in the forward: clamped components get no gradient
        for i in range(4):
            if not (var[i] >= zero):
                g[i] = zero
        if want_ref != 0:
            wp.atomic_add(grad_ref, b, y, x, k, wp.cw_mul(g, r - m))
        for j in range(V):
            row = b * V + j
            sx, sy, p2, dxdz, dydz = _project(rel, row, u, v, z)
            if _inside(sx, sy, p2, W, H):
                fx = wp.floor(sx)
                fy = wp.floor(sy)
                x0 = int(fx)
                y0 = int(fy)
                ax = sx - fx
                ay = sy - fy
                f, dfdx, dfdy = _bilinear(src, row, k, x0, y0, ax, ay, H, W)
                coef = wp.cw_mul(g, f - m)
                if want_src != 0:
                    _scatter(grad_src, row, k, x0, y0, ax, ay, coef, H, W)
                gz += wp.dot(coef, dfdx * dxdz + dfdy * dydz)
    if want_depth != 0:
        grad_depth[b, d, y, x] = grad_depth[b, d, y, x] + gz


def _declare_overloads() -> None:
    for dt in (wp.float32, wp.float64):
        v4 = wp.array4d(dtype=wp.types.vector(4, dt))
        a4 = wp.array4d(dtype=dt)
        a2 = wp.array2d(dtype=dt)
        _launch.declare(cost_volume_fwd, dt, {"ref": v4, "src": v4, "rel": a2, "depth": a4, "out": a4})
        _launch.declare(
            cost_volume_bwd, dt,
            {"ref": v4, "src": v4, "rel": a2, "depth": a4, "grad_out": a4,
             "grad_ref": v4, "grad_src": v4, "grad_depth": a4},
        )


_declare_overloads()
