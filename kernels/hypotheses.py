"""ADIA depth hypotheses and the fused depth regression (forward and hand-written backward).

Both ops are per pixel: one thread owns one pixel (b, p), p = y * W + x, and loops over the
D planes, so nothing but the outputs is written and no atomics are needed. The one exception
is the regression's GPU backward, one thread per (b, plane, pixel) on ``dim = (B, D, n)``:
the forward leaves it the two per-pixel sums it needs (``aux``), so it has no loop (its CPU
twin ``regression_bwd_pixel`` keeps a thread per pixel). Layouts (Warp
arrays have at most 4 dims, and these kernels only need 3):

    per-pixel maps   [B, H * W]       (depth, sigma, confidence and their gradients)
    per-plane maps   [B, D, H * W]    (hypotheses, probabilities and their gradients)
    regression aux   [B, 2, H * W]    (var and r of each pixel, see ``regression_fwd``)

Every kernel takes a pixel offset ``p0`` and is launched on ``dim = (B, n)`` (the regression's
backward: ``(B, D, n)``), so CPU launches can be tiled over disjoint pixel ranges
[p0, p0 + n) from several threads.

ADIA's softmax costs one ``exp`` per pixel, not per plane: z is affine in the plane index i
(paper form) or in |i - (D-1)/2| (authors' form), so every weight exp(z_i - max z) is an
integer power q^k of q = exp(-|slope|), produced by repeated multiplication (see
``_adia_pair``). The maximum is known in closed form, so no max pass is needed either; the
results equal torch.softmax's up to rounding (relative error ~ D * eps).

Why the backward kernels are hand-written rather than Warp's automatic adjoint: both
forward passes run dynamic loops over D (D is a runtime argument) whose carried variables
(the softmax maximum and normaliser, the running sums of the regression) are mutated in the
loop; Warp's adjoint does not replay such loop-carried mutations (it would need D unrolled
as a compile-time constant, i.e. one build per D). The analytic gradients are short, need
no tape, and give exact control of the subgradients at the kinks, which must agree with the
torch twins (``aramvs/ops/_hypotheses_torch.py``). The kernels are therefore compiled with
``enable_backward=False`` (half the build time).

Subgradient conventions (the same in the twins):
    * ``s = sigma if sigma >= sigma_floor else sigma_floor``: at the tie the gradient flows
      to sigma (like ``torch.clamp_min``).
    * ``m = depth if depth < s else s`` (the lower clip ``min(L, s)``): at the tie
      ``depth == s`` the gradient goes to ``s``.
    * ``var`` floored like sigma: at the tie the gradient flows; below the floor sigma has a
      zero gradient.
    * The authors' form uses ``|i - (D-1)/2| * step``, a constant times ``step``, so ``|.|``
      has no kink to differentiate.
"""
from __future__ import annotations

from typing import Any

import warp as wp

from . import _launch


@wp.func
def _adia_setup(L: Any, sig: Any, sigma_floor: Any, D: int):
    """Floored sigma s, lower clip m = min(L, s), lower bound and step of the range."""
    s = sig
    if sig < sigma_floor:
        s = sigma_floor
    m = s
    if L < s:
        m = L
    step = (m + s) / type(L)(float(D - 1))
    return s, m, L - m, step


@wp.func
def _adia_slope(step: Any, s: Any, zscore: int):
    """The slope a of z in the plane index: z_i = a * i - m / s (paper), a * |i - c| (authors)."""
    a = step
    if zscore != 0:
        a = step / s
    return a


@wp.func
def _adia_levels(D: int, authors: int):
    """How many distinct softmax weights there are (each held by one or two planes)."""
    n = D
    if authors != 0:
        n = (D - 1) // 2 + 1
    return n


@wp.func
def _adia_pair(k: int, D: int, a: Any, authors: int):
    """The planes (i1, i2) whose weight is q^k, q = exp(-|a|) (i1 == i2 for a single plane).

    z_i - max_j z_j = -|a| * k_i with an integer k_i: paper form D-1-i (a > 0) or i (a <= 0);
    authors' form min(i, D-1-i) (a >= 0, maximum at the ends) or floor(|i - c|) (a < 0,
    maximum in the middle). So one exp per pixel gives every softmax weight.
    """
    i1 = k
    i2 = k
    if authors == 0:
        if a > type(a)(0.0):
            i1 = D - 1 - k
            i2 = i1
    else:
        if a >= type(a)(0.0):
            i2 = D - 1 - k
        else:
            i1 = (D - 1) // 2 - k
            i2 = D // 2 + k
    return i1, i2


@wp.func
def _adia_next(e: Any, q: Any):
    """e * q, flushed to 0 below 1e-30 (negligible next to the largest weight, 1, in either
    precision) so that long tails never crawl through slow subnormal arithmetic."""
    e = e * q
    if e < type(e)(1.0e-30):
        e = type(e)(0.0)
    return e


@wp.func
def _adia_softmax_norm(D: int, a: Any, authors: int):
    """q = exp(-|a|) and 1 / sum_i exp(z_i - max z) (the weights are q^k by _adia_pair)."""
    q = wp.exp(-wp.abs(a))
    total = a * type(a)(0.0)
    e = type(a)(1.0)
    for k in range(_adia_levels(D, authors)):
        i1, i2 = _adia_pair(k, D, a, authors)
        total += e
        if i2 != i1:
            total += e
        e = _adia_next(e, q)
    return q, type(a)(1.0) / total


@wp.kernel(enable_backward=False)
def adia_fwd(
    depth: wp.array2d(dtype=Any),
    sigma: wp.array2d(dtype=Any),
    sigma_floor: Any,
    D: int,
    zscore: int,
    authors: int,
    p0: int,
    out: wp.array3d(dtype=Any),
):
    """out[b, i, p] = h_i + step * softmax_i(z) for i in [0, D)."""
    b, t = wp.tid()
    p = p0 + t
    L = depth[b, p]
    s, m, low, step = _adia_setup(L, sigma[b, p], sigma_floor, D)
    a = _adia_slope(step, s, zscore)
    q, inv = _adia_softmax_norm(D, a, authors)
    e = inv
    for k in range(_adia_levels(D, authors)):
        i1, i2 = _adia_pair(k, D, a, authors)
        out[b, i1, p] = low + type(L)(float(i1)) * step + step * e
        if i2 != i1:
            out[b, i2, p] = low + type(L)(float(i2)) * step + step * e
        e = _adia_next(e, q)


@wp.func
def _adia_coef(i: int, D: int, authors: int, like: Any):
    """z_i's coefficient of ``step``: i (paper form) or |i - (D-1)/2| (authors' form)."""
    fi = type(like)(float(i))
    if authors != 0:
        fi = wp.abs(fi - type(like)(0.5) * type(like)(float(D - 1)))
    return fi


@wp.kernel(enable_backward=False)
def adia_bwd(
    depth: wp.array2d(dtype=Any),
    sigma: wp.array2d(dtype=Any),
    grad_out: wp.array3d(dtype=Any),
    sigma_floor: Any,
    D: int,
    zscore: int,
    authors: int,
    p0: int,
    grad_depth: wp.array2d(dtype=Any),
    grad_sigma: wp.array2d(dtype=Any),
):
    """Gradients of sum(grad_out * out) w.r.t. depth and sigma (written, not accumulated).

    With d_i = low + i step + step o_i and o = softmax(z):
        d/d low = sum g_i, d/d step = sum g_i (i + o_i) + sum gz_i d z_i/d step,
        gz_i = step o_i (g_i - sum_j o_j g_j)   (the softmax backward),
    then step = (m + s) / (D - 1), low = L - m, m = min(L, s), s = max(sigma, floor).
    """
    b, t = wp.tid()
    p = p0 + t
    L = depth[b, p]
    sig = sigma[b, p]
    zero = L * type(L)(0.0)
    s, m, low, step = _adia_setup(L, sig, sigma_floor, D)
    a = _adia_slope(step, s, zscore)
    q, inv = _adia_softmax_norm(D, a, authors)
    levels = _adia_levels(D, authors)
    g_low = zero
    g_step = zero
    gbar = zero
    o = inv
    for k in range(levels):
        i1, i2 = _adia_pair(k, D, a, authors)
        g = grad_out[b, i1, p]
        g_low += g
        g_step += g * (type(L)(float(i1)) + o)
        gbar += o * g
        if i2 != i1:
            g = grad_out[b, i2, p]
            g_low += g
            g_step += g * (type(L)(float(i2)) + o)
            gbar += o * g
        o = _adia_next(o, q)
    # softmax backward gz_i = step o_i (g_i - gbar); z_i = (c_i step - [m]) * zs with c_i from
    # _adia_coef, [m] only in the paper form and zs = 1 / s (zscore) or 1, so the planes only
    # need W0 = sum o_i (g_i - gbar) and W1 = sum c_i o_i (g_i - gbar)
    w0 = zero
    w1 = zero
    o = inv
    for k in range(levels):
        i1, i2 = _adia_pair(k, D, a, authors)
        w = o * (grad_out[b, i1, p] - gbar)
        if i2 != i1:  # i1, i2 lie symmetric about the centre: the same c in both forms
            w += o * (grad_out[b, i2, p] - gbar)
        w0 += w
        w1 += _adia_coef(i1, D, authors, L) * w
        o = _adia_next(o, q)
    zs = type(L)(1.0)
    if zscore != 0:
        zs = type(L)(1.0) / s
    s0 = step * w0 * zs  # sum_i d loss / d diff_i
    s1 = step * w1 * zs  # sum_i c_i d loss / d diff_i
    g_step += s1
    g_m = zero
    g_s = zero
    if authors == 0:
        g_m = -s0
    if zscore != 0:  # through z = diff / s: -sum_i (d loss / d diff_i) diff_i / s
        if authors == 0:
            g_s = -(step * s1 - m * s0) * zs
        else:
            g_s = -step * s1 * zs
    inv_n = type(L)(1.0) / type(L)(float(D - 1))
    g_m += g_step * inv_n
    g_s += g_step * inv_n
    g_L = g_low
    g_m -= g_low
    if L < s:
        g_L += g_m
    else:
        g_s += g_m
    if sig < sigma_floor:
        g_s = zero
    grad_depth[b, p] = g_L
    grad_sigma[b, p] = g_s


@wp.kernel(enable_backward=False)
def regression_fwd(
    prob: wp.array3d(dtype=Any),
    hyp: wp.array3d(dtype=Any),
    sigma_scale: Any,
    var_floor: Any,
    p0: int,
    want_aux: int,
    depth: wp.array2d(dtype=Any),
    sigma: wp.array2d(dtype=Any),
    conf: wp.array2d(dtype=Any),
    aux: wp.array3d(dtype=Any),
):
    """Soft-argmin depth, scaled standard deviation and 4-plane confidence of one pixel.

    With ``want_aux`` (training) also what the backward needs of the pixel, so that it need
    not loop over the planes: aux[b, 0, p] = var = sum P e^2 (before the floor) and
    aux[b, 1, p] = r = sum P e, e_j = d_j - mu.
    """
    b, t = wp.tid()
    p = p0 + t
    D = prob.shape[1]
    zero = sigma_scale * type(sigma_scale)(0.0)
    # two interleaved partial sums (even and odd planes) halve the add-latency chains on the CPU
    mu0 = zero
    mu1 = zero
    k0 = zero
    k1 = zero
    j = int(0)
    while j + 1 < D:
        P0 = prob[b, j, p]
        P1 = prob[b, j + 1, p]
        mu0 += P0 * hyp[b, j, p]
        mu1 += P1 * hyp[b, j + 1, p]
        k0 += P0 * type(zero)(float(j))
        k1 += P1 * type(zero)(float(j + 1))
        j += 2
    if j < D:
        P0 = prob[b, j, p]
        mu0 += P0 * hyp[b, j, p]
        k0 += P0 * type(zero)(float(j))
    mu = mu0 + mu1
    eidx = k0 + k1
    v0 = zero
    v1 = zero
    r0 = zero
    r1 = zero
    j = int(0)
    while j + 1 < D:
        pe0 = prob[b, j, p] * (hyp[b, j, p] - mu)
        pe1 = prob[b, j + 1, p] * (hyp[b, j + 1, p] - mu)
        v0 += pe0 * (hyp[b, j, p] - mu)
        v1 += pe1 * (hyp[b, j + 1, p] - mu)
        r0 += pe0
        r1 += pe1
        j += 2
    if j < D:
        pe0 = prob[b, j, p] * (hyp[b, j, p] - mu)
        v0 += pe0 * (hyp[b, j, p] - mu)
        r0 += pe0
    var = v0 + v1
    if want_aux != 0:
        aux[b, 0, p] = var
        aux[b, 1, p] = r0 + r1
    if var < var_floor:
        var = var_floor
    depth[b, p] = mu
    sigma[b, p] = sigma_scale * wp.sqrt(var)
    k = 0
    if eidx > zero:  # false for NaN too
        k = int(wp.min(wp.floor(eidx), type(mu)(float(D - 1))))
    c = zero
    for j in range(wp.max(k - 1, 0), wp.min(k + 3, D)):
        c += prob[b, j, p]
    conf[b, p] = c


@wp.func
def _regression_coefs(depth: wp.array2d(dtype=Any), aux: wp.array3d(dtype=Any), grad_depth: wp.array2d(dtype=Any),
                      grad_sigma: wp.array2d(dtype=Any), sigma_scale: Any, var_floor: Any, b: int, p: int):
    """(mu, g_mu, g_var) of pixel (b, p), from the forward's mu and aux (var, r)."""
    mu = depth[b, p]
    var = aux[b, 0, p]
    two = type(mu)(2.0)
    g_var = mu * type(mu)(0.0)
    if not (var < var_floor):
        g_var = grad_sigma[b, p] * sigma_scale / (two * wp.sqrt(var))
    return mu, grad_depth[b, p] - two * g_var * aux[b, 1, p], g_var


@wp.func
def _regression_plane(prob: wp.array3d(dtype=Any), hyp: wp.array3d(dtype=Any), b: int, j: int, p: int,
                      mu: Any, g_mu: Any, g_var: Any, want_prob: int, want_hyp: int,
                      grad_prob: wp.array3d(dtype=Any), grad_hyp: wp.array3d(dtype=Any)):
    """Writes plane j's gradients of pixel (b, p)."""
    d = hyp[b, j, p]
    e = d - mu
    if want_prob != 0:
        grad_prob[b, j, p] = g_mu * d + g_var * e * e
    if want_hyp != 0:
        grad_hyp[b, j, p] = (g_mu + type(mu)(2.0) * g_var * e) * prob[b, j, p]


@wp.kernel(enable_backward=False)
def regression_bwd(
    prob: wp.array3d(dtype=Any),
    hyp: wp.array3d(dtype=Any),
    depth: wp.array2d(dtype=Any),
    aux: wp.array3d(dtype=Any),
    grad_depth: wp.array2d(dtype=Any),
    grad_sigma: wp.array2d(dtype=Any),
    sigma_scale: Any,
    var_floor: Any,
    p0: int,
    want_prob: int,
    want_hyp: int,
    grad_prob: wp.array3d(dtype=Any),
    grad_hyp: wp.array3d(dtype=Any),
):
    """Gradients w.r.t. prob and hypotheses (written, not accumulated) of both outputs.

    One thread per (b, plane j, pixel), launched on ``dim = (B, D, n)`` (the GPU kernel: a
    thread per pixel looping over the planes left a GPU mostly idle at the training sizes,
    20 k pixels). ``depth`` is the forward's mu = sum P d and ``aux`` its var = sum P e^2 and
    r = sum P e (e_j = d_j - mu; r is zero only if P sums to one, so it is kept):
        g_var = g_sigma * sigma_scale / (2 sqrt(var))   (zero below the floor)
        g_mu  = g_depth - 2 g_var r
        d/dP_j = g_mu d_j + g_var e_j^2,   d/dd_j = g_mu P_j + 2 g_var P_j e_j.
    """
    b, j, t = wp.tid()
    p = p0 + t
    mu, g_mu, g_var = _regression_coefs(depth, aux, grad_depth, grad_sigma, sigma_scale, var_floor, b, p)
    _regression_plane(prob, hyp, b, j, p, mu, g_mu, g_var, want_prob, want_hyp, grad_prob, grad_hyp)


@wp.kernel(enable_backward=False)
def regression_bwd_pixel(
    prob: wp.array3d(dtype=Any),
    hyp: wp.array3d(dtype=Any),
    depth: wp.array2d(dtype=Any),
    aux: wp.array3d(dtype=Any),
    grad_depth: wp.array2d(dtype=Any),
    grad_sigma: wp.array2d(dtype=Any),
    sigma_scale: Any,
    var_floor: Any,
    p0: int,
    want_prob: int,
    want_hyp: int,
    grad_prob: wp.array3d(dtype=Any),
    grad_hyp: wp.array3d(dtype=Any),
):
    """:func:`regression_bwd` with one thread per pixel looping over the planes, on
    ``dim = (B, n)``: the CPU kernel (a thread per plane and pixel cost 4x more there, the
    per-thread overhead of Warp's CPU launches; bench/RESULTS.md)."""
    b, t = wp.tid()
    p = p0 + t
    mu, g_mu, g_var = _regression_coefs(depth, aux, grad_depth, grad_sigma, sigma_scale, var_floor, b, p)
    two_g_var = type(mu)(2.0) * g_var
    for j in range(prob.shape[1]):
        d = hyp[b, j, p]
        e = d - mu
        if want_prob != 0:
            grad_prob[b, j, p] = g_mu * d + g_var * e * e
        if want_hyp != 0:
            grad_hyp[b, j, p] = (g_mu + two_g_var * e) * prob[b, j, p]


def _declare_overloads() -> None:
    for dt in (wp.float32, wp.float64):
        a2 = wp.array2d(dtype=dt)
        a3 = wp.array3d(dtype=dt)
        _launch.declare(adia_fwd, dt, {"depth": a2, "sigma": a2, "sigma_floor": dt, "out": a3})
        _launch.declare(adia_bwd, dt, {"depth": a2, "sigma": a2, "grad_out": a3, "sigma_floor": dt,
                                       "grad_depth": a2, "grad_sigma": a2})
        _launch.declare(regression_fwd, dt, {"prob": a3, "hyp": a3, "sigma_scale": dt, "var_floor": dt,
                                             "depth": a2, "sigma": a2, "conf": a2, "aux": a3})
        for kernel in (regression_bwd, regression_bwd_pixel):
            _launch.declare(kernel, dt, {"prob": a3, "hyp": a3, "depth": a2, "aux": a3, "grad_depth": a2,
                                         "grad_sigma": a2, "sigma_scale": dt, "var_floor": dt,
                                         "grad_prob": a3, "grad_hyp": a3})


_declare_overloads()
