"""The planar cost volume's forward with the source views sampled through a texture.

Same volume as :func:`cost_volume_planar.cost_volume_fwd_planar` (same threads, chunk of
``CHUNK`` channels a thread, same reference reads and output index), but each source
sample of four channels is one ``wp.texture_sample`` instead of sixteen loads, sixteen
selects and twelve blends: on a GPU the texture units fetch the four taps and blend them.
On the CPU Warp samples textures in software, with the exact float32 blend, which is how the
tests check this kernel's indexing against the exact one.

The texture (built by ``aramvs/ops/_cost_volume_tex.py``) is one 4-channel 2D texture (float16
texels for 16-bit features, float32 otherwise; sampled in float32), unnormalised coordinates (texel i centred at i + 0.5), zero outside ("border" addressing). It
stacks ``B * V * G`` tiles vertically, G = ceil(C / 4) channel groups a view: tile
t = (b * V + j) * G + g holds channels 4g .. 4g + 3 of source view j of batch b in rows
t * (H + 1) .. t * (H + 1) + H - 1, then one row of zeros. A sample with -1 < y < H (what
:func:`_projection._inside` lets through) blends rows of its own tile or the zero row below
or above it, never another tile's, so out-of-image taps are exactly zero as in the exact
kernels; x outside the image is the texture's own border.

On CUDA the blend weights are the hardware's 8-bit fixed-point fractions: a sample differs
from the exact one by at most 1/512 of the difference between neighbouring taps (per axis).
That is the size of bfloat16's own rounding, which is why ``aramvs.runtime``'s ``cv_sampler``
picks this kernel by default only for 16-bit features (and only in inference, see
``aramvs/ops/_cost_volume_tex.sampler``). Channels past C in the last group are
zeros in the texture and are not written. It keeps no means for a backward (the exact forward
does, ``want_mean``): after it the backward recomputes them, exactly.
"""
from __future__ import annotations

from typing import Any

import warp as wp

from . import _launch
from ._projection import _inside, _project
from .cost_volume_planar import CHUNK, _forward_coords, _ref_sums, _store

wp.set_module_options({"enable_backward": False})

# float4 groups a thread samples per view (CHUNK is 4, 8, 16 or 32)
GROUPS = CHUNK // 4


@wp.kernel
def cost_volume_fwd_tex(
    ref: wp.array(dtype=Any),
    tex: wp.Texture2D,
    rel: wp.array2d(dtype=float),
    depth: wp.array4d(dtype=float),
    V: int,
    C: int,
    chunk0: int,
    cl: int,
    n_chunks: int,
    out: wp.array(dtype=Any),
):
    B = depth.shape[0]
    D = depth.shape[1]
    H = depth.shape[2]
    W = depth.shape[3]
    HW = H * W
    b, k, d, y, x = _forward_coords(wp.tid(), B, D, H, W, n_chunks, cl)
    c0 = (chunk0 + k) * CHUNK
    G = (C + 3) // 4
    z = depth[b, d, y, x]
    u = float(x)
    v = float(y)
    inv_n = 1.0 / float(V + 1)
    pix = y * W + x
    s, q = _ref_sums(ref, b, c0, pix, C, HW, 0.0)
    for j in range(V):
        row = b * V + j
        sx, sy, p2, dxdz, dydz = _project(rel, row, u, v, z)
        if _inside(sx, sy, p2, W, H):
            for g in range(GROUPS):
                cg = c0 // 4 + g
                if cg < G:
                    ty = float((row * G + cg) * (H + 1)) + sy + 0.5
                    f = wp.texture_sample(tex, wp.vec2f(sx + 0.5, ty), dtype=wp.vec4f)
                    for k in range(4):
                        s[g * 4 + k] = s[g * 4 + k] + f[k]
                        q[g * 4 + k] = q[g * 4 + k] + f[k] * f[k]
    _store(out, s, q, inv_n, b, c0, d, pix, C, D, HW, cl)


# feature types (of ``ref`` and ``out``); the geometry and the samples are float32
TYPES = (wp.float32, wp.bfloat16, wp.float16)


def _declare_overloads() -> None:
    for ft in TYPES:
        af = wp.array(dtype=ft)
        _launch.declare(cost_volume_fwd_tex, ft, {"ref": af, "out": af})


_declare_overloads()
