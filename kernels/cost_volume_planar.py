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
* A tap outside the image reads a clamped (in-image) address, and its value is then
  replaced by zero (``wp.where``), never multiplied by a zero weight: a non-finite feature
  there cannot leak in as 0 * inf = NaN. The variance is clamped at zero as in the vec4
  layout (no gradient where the clamp is active).
* Features may be float32, float64, bfloat16 or float16 (the type of ``ref``, ``src`` and
  ``out``). Cameras, depths and all arithmetic are in the depth's type (float32 for the
  16-bit features): a bf16 volume under autocast is then the float32 volume rounded once,
  what autocast's cast before the first 3D convolution made of it, at half the bytes read
  and written and without that cast.
* The volume is written, and its gradient read, contiguous or channels-last-3d (``cl``), as
  the consumer wants it: no copy after the launch.
* The forward can also write the samples' means (``want_mean``, for training), which the
  backward then reads instead of recomputing them in a first pass over the sources (given
  the forward's output too, for the clamp). Either way the backward re-samples the sources
  once for the gradients; the source-feature gradient is scattered with atomics
  (neighbouring threads hit neighbouring addresses, so the atomics of a warp coalesce); the
  depth gradient of each chunk goes to its own plane of a [n_chunks * B, D, H, W] buffer
  (plain stores, summed over the chunks afterwards), so no atomics touch it.

Layouts (feature and output arrays are flat 1-d views of contiguous tensors, so that each
load costs one add on a per-tap base offset instead of a 4-index address computation):
    ref      [B, C, H, W]         flat
    src      [B * V, C, H, W]     flat
    rel      [B * V, 12]          rows 0..2 of the 4x4 map ref (u z, v z, z, 1) -> source
    depth    [B, D, H, W]
    out      [B, C, D, H, W]      flat, contiguous or channels-last-3d ([B, D, H, W, C] in memory)
    launch   forward: n * B * D * H * W threads (1-d, ``_forward_coords``), backward:
             (n * B, D, H, W), for chunks [chunk0, chunk0 + n): CPU launches are tiled over
             chunk ranges from several threads, with disjoint outputs.
Flat indices are 32-bit: the glue refuses tensors of 2**31 elements or more.
"""
from __future__ import annotations

from typing import Any

import warp as wp

from aramvs.runtime import runtime

from . import _launch
from ._projection import _clamp0, _inside, _project

# The backward is hand-written (above): no adjoint code (half the build time).
wp.set_module_options({"enable_backward": False})

# Channels per thread (compile-time: the accumulators are unrolled into registers). 8 was
# the fastest of 8, 16 and 32 at every DTU case on an H200, forward and backward, float32
# and bf16 (bench/RESULTS.md, twenty-sixth session): the runtime configuration's cv_chunk
# (ARAMVS_CV_CHUNK: 4, 8, 16 or 32) selects another when this module loads, for tuning runs
# (bench/gpu_cv_sweep.sh).
CHUNK = runtime().cv_chunk


@wp.func
def _taps(sx: Any, sy: Any, H: int, W: int):
    """Flat in-plane offsets of the four taps (clamped) and their bilinear factors.

    Returns o00, o10, o01, o11 (offsets y * W + x of the taps, clamped into the image),
    ax, ay (fractions) and kx0, kx1, ky0, ky1 (1 where the tap column / row is inside, else
    0): a tap outside the image reads a clamped pixel whose value :func:`_in` then drops.
    """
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
    ya = wp.max(y0, 0) * W
    yb = wp.min(y0 + 1, H - 1) * W
    return ya + xa, ya + xb, yb + xa, yb + xb, ax, ay, kx0, kx1, ky0, ky1


@wp.func
def _in(value: Any, kx: Any, ky: Any):
    """``value`` where the tap is inside the image (kx * ky == 1), else exactly zero."""
    return wp.where(kx * ky > type(value)(0.0), value, type(value)(0.0))


@wp.func
def _tap4(src: wp.array(dtype=Any), o: int, o00: int, o10: int, o01: int, o11: int,
          kx0: Any, kx1: Any, ky0: Any, ky1: Any):
    """The four taps of one channel plane at base ``o``, in the accumulation type (that of
    kx0); taps outside the image are exactly zero.

    The selects stay even where all four taps are inside. Kernels that skipped them there
    behind a branch ran stage 2 1.25x slower forward and 1.6x backward on an H200
    (bench/RESULTS.md, twenty-sixth session; the branch the likely cause, not isolated).
    """
    f00 = _in(type(kx0)(src[o + o00]), kx0, ky0)
    f10 = _in(type(kx0)(src[o + o10]), kx1, ky0)
    f01 = _in(type(kx0)(src[o + o01]), kx0, ky1)
    f11 = _in(type(kx0)(src[o + o11]), kx1, ky1)
    return f00, f10, f01, f11


@wp.func
def _volume_index(b: int, c0: int, d: int, pix: int, C: int, D: int, HW: int, cl: int):
    """Flat index of volume entry (b, c0, d, pix) and the step between channels: [B, C, D, H, W]
    contiguous, or channels-last-3d (``cl``: [B, D, H, W, C] in memory)."""
    if cl != 0:
        return ((b * D + d) * HW + pix) * C + c0, 1
    return ((b * C + c0) * D + d) * HW + pix, D * HW


@wp.func
def _forward_coords(tid: int, B: int, D: int, H: int, W: int, n_chunks: int, cl: int):
    """(b, local chunk, d, y, x) of forward thread ``tid`` of a 1-d launch of
    ``n_chunks * B * D * H * W`` threads.

    For a contiguous volume, x varies fastest: a warp is 32 neighbouring pixels of one channel
    chunk, so each of its stores writes 32 neighbouring entries of one channel plane. For a
    channels-last volume the chunk varies fastest, then x: the chunks of a pixel are
    neighbouring lanes, so a store instruction writes every chunk's channel i of 32 / n_chunks
    pixels, entries CHUNK apart inside a few pixels' channel rows, instead of one entry in
    each of 32 pixels' rows (C entries apart): half the 32-byte sectors a store touches at
    C = 32, fewer still at C = 64. Source reads stay neighbouring pixels of a channel plane.
    """
    if cl != 0:
        k = tid % n_chunks
        r = tid / n_chunks
        x = r % W
        r = r / W
        y = r % H
        r = r / H
        return r / D, k, r % D, y, x
    x = tid % W
    r = tid / W
    y = r % H
    r = r / H
    d = r % D
    r = r / D
    return r % B, r / B, d, y, x


@wp.func
def _ref_sums(ref: wp.array(dtype=Any), b: int, c0: int, pix: int, C: int, HW: int, zero: Any):
    """(s, q): the chunk's reference features at pixel ``pix`` and their squares, in the
    accumulation type (that of ``zero``), as the sums the source samples are added to."""
    s = wp.vector(zero, length=CHUNK)
    q = wp.vector(zero, length=CHUNK)
    rbase = (b * C + c0) * HW + pix
    for i in range(CHUNK):
        if c0 + i < C:
            r = type(zero)(ref[rbase + i * HW])
            s[i] = r
            q[i] = r * r
    return s, q


@wp.func
def _store(out: wp.array(dtype=Any), s: Any, q: Any, inv_n: Any, b: int, c0: int, d: int, pix: int, C: int,
           D: int, HW: int, cl: int):
    """The chunk's variances from the sums s and q of its N = 1 / inv_n samples, into ``out``
    (in its type)."""
    obase, ostep = _volume_index(b, c0, d, pix, C, D, HW, cl)
    for i in range(CHUNK):
        if c0 + i < C:
            m = s[i] * inv_n
            out[obase + i * ostep] = out.dtype(_clamp0(q[i] * inv_n - m * m))


@wp.func
def _store_mean(mean: wp.array(dtype=Any), s: Any, inv_n: Any, b: int, c0: int, d: int, pix: int, C: int,
                D: int, HW: int, cl: int):
    """The chunk's means (in the accumulation type, in the volume's layout): what the
    backward then need not recompute."""
    obase, ostep = _volume_index(b, c0, d, pix, C, D, HW, cl)
    for i in range(CHUNK):
        if c0 + i < C:
            mean[obase + i * ostep] = s[i] * inv_n


@wp.func
def _scatter_chunk(grad: wp.array(dtype=Any), base: int, HW: int, c0: int, C: int, coef: Any, w: Any):
    """grad[base + i * HW] += coef[i] * w for the chunk's channels (nothing if w == 0)."""
    if w != type(w)(0.0):
        for i in range(CHUNK):
            if c0 + i < C:
                wp.atomic_add(grad, base + i * HW, coef[i] * w)


@wp.func
def _sum_views(src: wp.array(dtype=Any), rel: wp.array2d(dtype=Any), b: int, V: int, C: int, c0: int,
               u: Any, v: Any, z: Any, H: int, W: int, s: Any, q: Any):
    """s += the chunk's bilinear samples in the V source views, q += their squares."""
    one = type(z)(1.0)
    HW = H * W
    for j in range(V):
        row = b * V + j
        sx, sy, p2, dxdz, dydz = _project(rel, row, u, v, z)
        if _inside(sx, sy, p2, W, H):
            o00, o10, o01, o11, ax, ay, kx0, kx1, ky0, ky1 = _taps(sx, sy, H, W)
            w00 = (one - ax) * (one - ay)
            w10 = ax * (one - ay)
            w01 = (one - ax) * ay
            w11 = ax * ay
            base = (row * C + c0) * HW
            for i in range(CHUNK):
                if c0 + i < C:
                    f00, f10, f01, f11 = _tap4(src, base + i * HW, o00, o10, o01, o11, kx0, kx1, ky0, ky1)
                    f = w00 * f00 + w10 * f10 + w01 * f01 + w11 * f11
                    s[i] = s[i] + f
                    q[i] = q[i] + f * f
    return s, q


@wp.kernel
def cost_volume_fwd_planar(
    ref: wp.array(dtype=Any),
    src: wp.array(dtype=Any),
    rel: wp.array2d(dtype=Any),
    depth: wp.array4d(dtype=Any),
    V: int,
    C: int,
    chunk0: int,
    cl: int,
    n_chunks: int,
    want_mean: int,
    out: wp.array(dtype=Any),
    mean: wp.array(dtype=Any),
):
    B = depth.shape[0]
    D = depth.shape[1]
    H = depth.shape[2]
    W = depth.shape[3]
    HW = H * W
    b, k, d, y, x = _forward_coords(wp.tid(), B, D, H, W, n_chunks, cl)
    c0 = (chunk0 + k) * CHUNK
    z = depth[b, d, y, x]
    zero = type(z)(0.0)
    one = type(z)(1.0)
    u = type(z)(float(x))
    v = type(z)(float(y))
    inv_n = one / type(z)(float(V + 1))
    pix = y * W + x
    s, q = _ref_sums(ref, b, c0, pix, C, HW, zero)
    s, q = _sum_views(src, rel, b, V, C, c0, u, v, z, H, W, s, q)
    _store(out, s, q, inv_n, b, c0, d, pix, C, D, HW, cl)
    if want_mean != 0:
        _store_mean(mean, s, inv_n, b, c0, d, pix, C, D, HW, cl)


@wp.func
def _grad_pass(src: wp.array(dtype=Any), rel: wp.array2d(dtype=Any), b: int, V: int, C: int, c0: int, u: Any,
               v: Any, z: Any, H: int, W: int, g: Any, m: Any, want_src: int, grad_src: wp.array(dtype=Any)):
    """The backward's pass over the V source views: scatters the chunk's source gradients
    (``want_src``) and returns the depth gradient, from g = 2/N dL/dout (zero where clamped)
    and the samples' means m."""
    one = type(z)(1.0)
    HW = H * W
    gz = type(z)(0.0)
    for j in range(V):
        row = b * V + j
        sx, sy, p2, dxdz, dydz = _project(rel, row, u, v, z)
        if _inside(sx, sy, p2, W, H):
            o00, o10, o01, o11, ax, ay, kx0, kx1, ky0, ky1 = _taps(sx, sy, H, W)
            base = (row * C + c0) * HW
            coef = wp.vector(type(z)(0.0), length=CHUNK)
            for i in range(CHUNK):
                if c0 + i < C:
                    f00, f10, f01, f11 = _tap4(src, base + i * HW, o00, o10, o01, o11, kx0, kx1, ky0, ky1)
                    top = f00 + (f10 - f00) * ax
                    bot = f01 + (f11 - f01) * ax
                    f = top + (bot - top) * ay
                    dfdx = (f10 - f00) * (one - ay) + (f11 - f01) * ay
                    dfdy = bot - top
                    k = g[i] * (f - m[i])
                    coef[i] = k
                    gz += k * (dfdx * dxdz + dfdy * dydz)
            if want_src != 0:
                _scatter_chunk(grad_src, base + o00, HW, c0, C, coef, (one - ax) * (one - ay) * kx0 * ky0)
                _scatter_chunk(grad_src, base + o10, HW, c0, C, coef, ax * (one - ay) * kx1 * ky0)
                _scatter_chunk(grad_src, base + o01, HW, c0, C, coef, (one - ax) * ay * kx0 * ky1)
                _scatter_chunk(grad_src, base + o11, HW, c0, C, coef, ax * ay * kx1 * ky1)
    return gz


@wp.kernel
def cost_volume_bwd_planar(
    ref: wp.array(dtype=Any),
    src: wp.array(dtype=Any),
    rel: wp.array2d(dtype=Any),
    depth: wp.array4d(dtype=Any),
    grad_out: wp.array(dtype=Any),
    V: int,
    C: int,
    chunk0: int,
    cl: int,
    want_ref: int,
    want_src: int,
    want_depth: int,
    grad_ref: wp.array(dtype=Any),
    grad_src: wp.array(dtype=Any),
    grad_depth: wp.array4d(dtype=Any),
):
    """Gradients of the chunk's channels; grad_depth [n_chunks * B, D, H, W] gets its plane.

    With out = mean(f^2) - mean(f)^2 over the N = V + 1 views, d out / d f_i = 2/N (f_i - m),
    and zero where the forward clamped a negative variance to zero. ``grad_out`` is laid out
    as the forward's output (``cl``); grad_ref and grad_src are in the accumulation type (the
    depth's) whatever the features' type: grad_ref is accumulated and grad_src scattered with
    atomics (both must start at zero); grad_depth[chunk * B + b] is stored. The samples'
    sums are recomputed in a first pass over the sources (:func:`cost_volume_bwd_planar_saved`
    takes the forward's means instead).
    """
    kb, d, y, x = wp.tid()
    B = depth.shape[0]
    D = depth.shape[1]
    H = depth.shape[2]
    W = depth.shape[3]
    HW = H * W
    b = kb % B
    chunk = chunk0 + kb // B
    c0 = chunk * CHUNK
    z = depth[b, d, y, x]
    zero = type(z)(0.0)
    u = type(z)(float(x))
    v = type(z)(float(y))
    inv_n = type(z)(1.0) / type(z)(float(V + 1))
    two_n = type(z)(2.0) * inv_n
    pix = y * W + x
    rbase = (b * C + c0) * HW + pix
    gbase, gstep = _volume_index(b, c0, d, pix, C, D, HW, cl)
    s, q = _ref_sums(ref, b, c0, pix, C, HW, zero)
    g = wp.vector(zero, length=CHUNK)
    for i in range(CHUNK):
        if c0 + i < C:
            g[i] = type(z)(grad_out[gbase + i * gstep]) * two_n
    s, q = _sum_views(src, rel, b, V, C, c0, u, v, z, H, W, s, q)
    m = s * inv_n
    for i in range(CHUNK):  # as in the forward: clamped channels get no gradient
        if not (q[i] * inv_n - m[i] * m[i] >= zero):
            g[i] = zero
    if want_ref != 0:
        for i in range(CHUNK):
            if c0 + i < C:
                wp.atomic_add(grad_ref, rbase + i * HW, g[i] * (type(z)(ref[rbase + i * HW]) - m[i]))
    gz = _grad_pass(src, rel, b, V, C, c0, u, v, z, H, W, g, m, want_src, grad_src)
    if want_depth != 0:
        grad_depth[chunk * B + b, d, y, x] = gz


@wp.kernel
def cost_volume_bwd_planar_saved(
    ref: wp.array(dtype=Any),
    src: wp.array(dtype=Any),
    rel: wp.array2d(dtype=Any),
    depth: wp.array4d(dtype=Any),
    grad_out: wp.array(dtype=Any),
    out: wp.array(dtype=Any),
    mean: wp.array(dtype=Any),
    V: int,
    C: int,
    chunk0: int,
    cl: int,
    fwd_cl: int,
    want_ref: int,
    want_src: int,
    want_depth: int,
    grad_ref: wp.array(dtype=Any),
    grad_src: wp.array(dtype=Any),
    grad_depth: wp.array4d(dtype=Any),
):
    """:func:`cost_volume_bwd_planar` from the forward's ``out`` and ``mean`` (its
    ``want_mean``, laid out as ``fwd_cl``): one pass over the sources, and no sums held in
    registers (a GPU then keeps more threads in flight). No gradient where ``out`` is not > 0
    (clamped, or NaN); an exact zero variance counts as clamped here (its samples are then
    all equal, up to rounding, so their gradient is zero or nearly).
    """
    kb, d, y, x = wp.tid()
    B = depth.shape[0]
    D = depth.shape[1]
    H = depth.shape[2]
    W = depth.shape[3]
    HW = H * W
    b = kb % B
    chunk = chunk0 + kb // B
    c0 = chunk * CHUNK
    z = depth[b, d, y, x]
    zero = type(z)(0.0)
    two_n = type(z)(2.0) / type(z)(float(V + 1))
    pix = y * W + x
    rbase = (b * C + c0) * HW + pix
    gbase, gstep = _volume_index(b, c0, d, pix, C, D, HW, cl)
    mbase, mstep = _volume_index(b, c0, d, pix, C, D, HW, fwd_cl)
    g = wp.vector(zero, length=CHUNK)
    m = wp.vector(zero, length=CHUNK)
    for i in range(CHUNK):
        if c0 + i < C:
            m[i] = mean[mbase + i * mstep]
            if type(z)(out[mbase + i * mstep]) > zero:
                g[i] = type(z)(grad_out[gbase + i * gstep]) * two_n
            if want_ref != 0:
                wp.atomic_add(grad_ref, rbase + i * HW, g[i] * (type(z)(ref[rbase + i * HW]) - m[i]))
    gz = _grad_pass(src, rel, b, V, C, c0, type(z)(float(x)), type(z)(float(y)), z, H, W, g, m, want_src, grad_src)
    if want_depth != 0:
        grad_depth[chunk * B + b, d, y, x] = gz


# (features, geometry and accumulation) types: low-precision features are read and the
# volume written in their type, everything else is float32
TYPES = ((wp.float32, wp.float32), (wp.float64, wp.float64), (wp.bfloat16, wp.float32), (wp.float16, wp.float32))


def _declare_overloads() -> None:
    for ft, dt in TYPES:
        af = wp.array(dtype=ft)
        ag = wp.array(dtype=dt)
        a4 = wp.array4d(dtype=dt)
        a2 = wp.array2d(dtype=dt)
        _launch.declare(cost_volume_fwd_planar, ft,
                        {"ref": af, "src": af, "rel": a2, "depth": a4, "out": af, "mean": ag})
        _launch.declare(
            cost_volume_bwd_planar, ft,
            {"ref": af, "src": af, "rel": a2, "depth": a4, "grad_out": af,
             "grad_ref": ag, "grad_src": ag, "grad_depth": a4},
        )
        _launch.declare(
            cost_volume_bwd_planar_saved, ft,
            {"ref": af, "src": af, "rel": a2, "depth": a4, "grad_out": af, "out": af, "mean": ag,
             "grad_ref": ag, "grad_src": ag, "grad_depth": a4},
        )


_declare_overloads()
