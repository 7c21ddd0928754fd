"""Warp glue of the cost volume: layouts, tiled launches and the torch.library registration.

The Warp path is registered with torch as the custom ops ``aramvs::cost_volume`` and
``aramvs::cost_volume_backward`` (``torch.library.custom_op`` with fake and autograd
registrations, so it traces under torch.compile). Two kernel layouts compute the same
volume: channels-last ``vec4`` (``kernels/cost_volume.py``) and channel-planar
(``kernels/cost_volume_planar.py``); :func:`layout` picks one per device. The planar
forward may sample the sources through a texture instead (``_cost_volume_tex.py``, by
default in inference with 16-bit features on CUDA); where gradients are wanted the exact
planar forward also keeps the samples' means (``cv_save_mean``), so its backward makes one
pass over the sources. The backward is always exact.

Inputs arrive checked from :func:`aramvs.ops.homography_warp_variance` (contiguous for the
planar layout; the vec4 layout repacks the features channels-last itself, so channels-last
features need no copy); ``rel`` is [B * V, 12], rows 0..2 of the reference-to-source maps in
the depth's dtype. 16-bit features (bfloat16, float16) give a volume of their type: the
planar kernels read and write it directly, the vec4 glue converts around its float32 kernels.
With ``channels_last`` the volume comes back in ``torch.channels_last_3d`` memory (what
oneDNN's and cuDNN's 3D convs want): the planar kernel writes it so (and reads a gradient in
that layout), the vec4 kernel when B == 1 (its [B * C, D, H, W] output index has no single
stride otherwise); the vec4 layout's other cases convert after the launch.
"""
from __future__ import annotations

import torch

from aramvs.kernels.constants import CHANNEL_BLOCK
from aramvs.ops._backend import direct_backward, direct_call
from aramvs.runtime import runtime

# Kernel layout per device type, from bench/RESULTS.md; the runtime configuration's cv_layout
# (ARAMVS_CV_LAYOUT) overrides it (A/B runs).
DEFAULT_LAYOUT = {"cpu": "vec4", "cuda": "planar"}

_MAX_FLAT = 2**31 - 1  # the planar kernels index flat arrays with 32-bit ints


def layout(device: torch.device) -> str:
    """The kernel layout used on ``device`` ("vec4" or "planar")."""
    return runtime().cv_layout or DEFAULT_LAYOUT.get(device.type, "planar")


def cost_volume(ref_feat: torch.Tensor, src_feats: torch.Tensor, rel: torch.Tensor,
                depth: torch.Tensor, channels_last: bool = False) -> torch.Tensor:
    """[B, C, D, H, W] variance volume through the registered custom op (differentiable);
    ``channels_last``: in ``torch.channels_last_3d`` memory."""
    lay = layout(ref_feat.device)
    if lay == "planar":
        ref_feat, src_feats = ref_feat.contiguous(), src_feats.contiguous()
    if direct_call(ref_feat, src_feats, rel, depth):
        return _cost_volume_impl(ref_feat, src_feats, rel, depth, lay, channels_last)[0]
    # for autograd: the planar forward may also keep the samples' means for the backward
    save = runtime().cv_save_mean and torch.is_grad_enabled() and any(
        t.requires_grad for t in (ref_feat, src_feats, depth))
    return torch.ops.aramvs.cost_volume(ref_feat, src_feats, rel, depth, lay, channels_last, save)[0]


def _empty_volume(ref: torch.Tensor, D: int, channels_last: bool) -> torch.Tensor:
    B, C, H, W = ref.shape
    fmt = torch.channels_last_3d if channels_last else torch.contiguous_format
    return torch.empty(B, C, D, H, W, dtype=ref.dtype, device=ref.device, memory_format=fmt)


# ----------------------------------------------------------------------------- vec4 layout


def _channels_last4(t: torch.Tensor) -> torch.Tensor:
    """[..., C, H, W] -> [..., H, W, 4 * ceil(C / 4)] contiguous, zero-padded channels."""
    C = t.shape[-3]
    cl = t.movedim(-3, -1)
    pad = (-C) % CHANNEL_BLOCK
    if pad:
        cl = torch.nn.functional.pad(cl, (0, pad))
    return cl.contiguous()


def _vec4_view(t: torch.Tensor, shape4):
    """Warp view of a channels-last padded tensor as a 4d array of vec4 blocks."""
    from aramvs.kernels import _launch

    vec = _launch.warp().types.vector(CHANNEL_BLOCK, _launch.wp_dtype(t.dtype))
    return _launch.view(t, (*shape4, CHANNEL_BLOCK), dtype=vec)


def _forward_vec4(ref, src, rel, depth, channels_last=False) -> torch.Tensor:
    from aramvs.kernels import _launch
    from aramvs.kernels import cost_volume as k

    B, C, H, W = ref.shape
    V = src.shape[1]
    D = depth.shape[1]
    Cb = -(-C // CHANNEL_BLOCK)
    direct = channels_last and B == 1  # the kernel's out[b * C + c, d, y, x] as a strided view
    out = _empty_volume(ref, D, direct)
    a_ref = _vec4_view(_channels_last4(ref), (B, H, W, Cb))
    a_src = _vec4_view(_channels_last4(src), (B * V, H, W, Cb))
    a_rel = _launch.view(rel)
    a_dep = _launch.view(depth)
    if direct:
        a_out = _launch.view(out.view(C, D, H, W), strided=True)
    else:
        a_out = _launch.view(out, (B * C, D, H, W))

    def tile(_i, lo, hi):
        _launch.launch(k.cost_volume_fwd, (B, D, H, W), [a_ref, a_src, a_rel, a_dep, V, C, lo, hi],
                       like=ref, outputs=[a_out])

    _launch.run_tiles(tile, Cb, like=ref)
    return out.contiguous(memory_format=torch.channels_last_3d) if channels_last else out


def _backward_vec4(grad, ref, src, rel, depth, want_ref, want_src, want_depth):
    from aramvs.kernels import _launch
    from aramvs.kernels import cost_volume as k

    B, C, H, W = ref.shape
    V = src.shape[1]
    D = depth.shape[1]
    Cb = -(-C // CHANNEL_BLOCK)
    ref_cl = _channels_last4(ref)
    src_cl = _channels_last4(src)
    g_ref = torch.zeros_like(ref_cl)
    g_src = torch.zeros_like(src_cl)
    # the depth gradient is a plain (non-atomic) accumulation: one buffer per tile of the plan
    tiles = _launch.plan_tiles(Cb, like=ref)
    g_dep = torch.zeros((len(tiles),) + tuple(depth.shape), dtype=depth.dtype, device=depth.device)
    a = dict(
        ref=_vec4_view(ref_cl, (B, H, W, Cb)), src=_vec4_view(src_cl, (B * V, H, W, Cb)), rel=_launch.view(rel),
        dep=_launch.view(depth), grad=_launch.view(grad, (B * C, D, H, W)),
        g_ref=_vec4_view(g_ref, (B, H, W, Cb)), g_src=_vec4_view(g_src, (B * V, H, W, Cb)),
    )
    g_dep_views = [_launch.view(g_dep[i]) for i in range(len(tiles))]

    def tile(i, lo, hi):
        _launch.launch(
            k.cost_volume_bwd, (B, D, H, W),
            [a["ref"], a["src"], a["rel"], a["dep"], a["grad"], V, C, lo, hi,
             int(want_ref), int(want_src), int(want_depth)],
            like=ref, outputs=[a["g_ref"], a["g_src"], g_dep_views[i]],
        )

    _launch.run_planned(tile, tiles)
    g_ref = g_ref[..., :C].movedim(-1, -3).contiguous()
    g_src = g_src[..., :C].movedim(-1, -3).contiguous()
    return g_ref, g_src, g_dep.sum(0)


# ----------------------------------------------------------------------------- planar layout


def _flat(t: torch.Tensor, name: str):
    from aramvs.kernels import _launch

    if t.numel() > _MAX_FLAT:
        raise ValueError(f"{name} has {t.numel()} elements, more than the planar cost-volume kernel's 32-bit "
                         f"indices allow ({_MAX_FLAT}); use smaller images or fewer hypotheses, or set "
                         f"ARAMVS_CV_LAYOUT=vec4")
    return _launch.view(t, (t.numel(),))


def _volume_view(t: torch.Tensor, channels_last: bool, name: str):
    """Flat Warp view of a [B, C, D, H, W] volume in its memory order (channels-last-3d or
    contiguous), what the planar kernels index."""
    return _flat(t.permute(0, 2, 3, 4, 1) if channels_last else t, name)


def _forward_planar(ref, src, rel, depth, channels_last=False, save_mean=False):
    """(volume, means): with ``save_mean`` also the means of the samples, in the depth's type
    and the volume's layout (for the backward), else an empty tensor."""
    from aramvs.kernels import _launch
    from aramvs.kernels import cost_volume_planar as k
    from aramvs.ops import _cost_volume_tex

    B, C, H, W = ref.shape
    V = src.shape[1]
    D = depth.shape[1]
    chunks = -(-C // k.CHUNK)
    out = _empty_volume(ref, D, channels_last)  # the kernel writes either layout
    texture = _cost_volume_tex.sampler(ref, src, depth, save_mean) == "texture"
    # the backward stays exact: it takes means from the exact forward only, and recomputes
    # them (exactly) after a texture-sampled one
    save_mean = save_mean and not texture
    if texture:
        _cost_volume_tex.forward_texture(ref, src, rel, depth, out, channels_last)
        return out, depth.new_empty(0)
    if save_mean:
        mean = _empty_volume(depth.new_empty(B, C, H, W), D, channels_last)
        a_mean = _volume_view(mean, channels_last, "the cost volume")
    else:
        mean = depth.new_empty(0)
        a_mean = _launch.view(depth.new_empty(1))  # a stand-in the kernel never writes
    a_ref, a_src = _flat(ref, "ref_feat"), _flat(src, "src_feats")
    a_out = _volume_view(out, channels_last, "the cost volume")
    a_rel = _launch.view(rel)
    a_dep = _launch.view(depth)

    def tile(_i, lo, hi):
        _launch.launch(k.cost_volume_fwd_planar, (hi - lo) * B * D * H * W,
                       [a_ref, a_src, a_rel, a_dep, V, C, lo, int(channels_last), hi - lo, int(save_mean)],
                       like=ref, outputs=[a_out, a_mean])

    _launch.run_tiles(tile, chunks, like=ref)
    return out, mean


def _backward_planar(grad, ref, src, rel, depth, want_ref, want_src, want_depth, out=None, mean=None):
    """Gradients w.r.t. ref, src and depth. With the forward's ``out`` and ``mean`` (its
    ``save_mean``) the kernel does not recompute the samples' sums: one pass over the
    sources instead of two."""
    from aramvs.kernels import _launch
    from aramvs.kernels import cost_volume_planar as k

    B, C, H, W = ref.shape
    D = depth.shape[1]
    chunks = -(-C // k.CHUNK)
    # the kernel reads a channels-last-3d gradient as it is, anything else contiguous
    cl = grad.permute(0, 2, 3, 4, 1).is_contiguous()
    grad_mem = grad.permute(0, 2, 3, 4, 1) if cl else grad.contiguous()
    has_mean = mean is not None and mean.numel() > 0
    # the saved volume and means share the forward's layout
    fwd_cl = has_mean and not mean.is_contiguous()
    saved = [_volume_view(out, fwd_cl, "the cost volume"), _volume_view(mean, fwd_cl, "the cost volume")] \
        if has_mean else []
    # feature gradients accumulate in the depth's type (float32 for 16-bit features)
    g_ref = torch.zeros(ref.shape, dtype=depth.dtype, device=ref.device)
    g_src = torch.zeros(src.shape, dtype=depth.dtype, device=src.device)
    # one depth-gradient plane per channel chunk (plain stores), whatever the tiling
    g_dep = torch.zeros((chunks * B, D, H, W) if want_depth else (1, 1, 1, 1), dtype=depth.dtype,
                        device=depth.device)
    a = dict(ref=_flat(ref, "ref_feat"), src=_flat(src, "src_feats"), rel=_launch.view(rel),
             dep=_launch.view(depth), grad=_flat(grad_mem, "the cost-volume gradient"),
             g_ref=_flat(g_ref, "ref_feat"), g_src=_flat(g_src, "src_feats"), g_dep=_launch.view(g_dep))

    kernel = k.cost_volume_bwd_planar_saved if has_mean else k.cost_volume_bwd_planar
    layout_args = [int(cl), int(fwd_cl)] if has_mean else [int(cl)]

    def tile(_i, lo, hi):
        _launch.launch(
            kernel, ((hi - lo) * B, D, H, W),
            [a["ref"], a["src"], a["rel"], a["dep"], a["grad"], *saved, src.shape[1], C, lo, *layout_args,
             int(want_ref), int(want_src), int(want_depth)],
            like=ref, outputs=[a["g_ref"], a["g_src"], a["g_dep"]],
        )

    _launch.run_tiles(tile, chunks, like=ref)
    g_dep = g_dep.view(chunks, B, D, H, W).sum(0) if want_depth else torch.zeros_like(depth)
    return g_ref.to(ref.dtype), g_src.to(src.dtype), g_dep


# ----------------------------------------------------------------------------- registration


def _cost_volume_impl(ref_feat, src_feats, rel, depth, layout, channels_last=False, save_mean=False):
    """(volume, means): the means only from the planar layout with ``save_mean`` (else empty)."""
    if layout == "planar":
        return _forward_planar(ref_feat, src_feats, rel, depth, channels_last, save_mean)
    none = depth.new_empty(0)
    if ref_feat.dtype != depth.dtype:  # 16-bit features: the vec4 kernels work in the depth's type
        out = _forward_vec4(ref_feat.to(depth.dtype), src_feats.to(depth.dtype), rel, depth, channels_last)
        return out.to(ref_feat.dtype), none
    return _forward_vec4(ref_feat, src_feats, rel, depth, channels_last), none


@torch.library.custom_op("aramvs::cost_volume", mutates_args=())
def _cost_volume_op(ref_feat: torch.Tensor, src_feats: torch.Tensor, rel: torch.Tensor, depth: torch.Tensor,
                    layout: str, channels_last: bool = False,
                    save_mean: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    return _cost_volume_impl(ref_feat, src_feats, rel, depth, layout, channels_last, save_mean)


@_cost_volume_op.register_fake
def _(ref_feat, src_feats, rel, depth, layout, channels_last=False, save_mean=False):
    out = _empty_volume(ref_feat, depth.shape[1], channels_last)
    if save_mean and layout == "planar":
        B, C, H, W = ref_feat.shape
        return out, _empty_volume(depth.new_empty(B, C, H, W), depth.shape[1], channels_last)
    return out, depth.new_empty(0)


def _cost_volume_backward_impl(grad, ref_feat, src_feats, rel, depth, want_ref, want_src, want_depth, layout,
                               out=None, mean=None):
    if layout == "planar":
        return _backward_planar(grad, ref_feat, src_feats, rel, depth, want_ref, want_src, want_depth, out, mean)
    dt = depth.dtype
    g_ref, g_src, g_dep = _backward_vec4(grad.to(dt).contiguous(), ref_feat.to(dt), src_feats.to(dt), rel, depth,
                                         want_ref, want_src, want_depth)
    return g_ref.to(ref_feat.dtype), g_src.to(src_feats.dtype), g_dep


@torch.library.custom_op("aramvs::cost_volume_backward", mutates_args=())
def _cost_volume_backward_op(
    grad: torch.Tensor, ref_feat: torch.Tensor, src_feats: torch.Tensor, rel: torch.Tensor,
    depth: torch.Tensor, want_ref: bool, want_src: bool, want_depth: bool, layout: str,
    out: torch.Tensor, mean: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    return _cost_volume_backward_impl(grad, ref_feat, src_feats, rel, depth, want_ref, want_src, want_depth, layout,
                                      out, mean)


@_cost_volume_backward_op.register_fake
def _(grad, ref_feat, src_feats, rel, depth, want_ref, want_src, want_depth, layout, out, mean):
    return torch.empty_like(ref_feat), torch.empty_like(src_feats), torch.empty_like(depth)


def _setup_context(ctx, inputs, output):
    ref_feat, src_feats, rel, depth, layout = inputs[:5]
    out, mean = output
    # the volume itself is kept only with the means (for the clamp test; the 3D convolution
    # after the op keeps it alive anyway)
    ctx.save_for_backward(ref_feat, src_feats, rel, depth, out if mean.numel() else mean, mean)
    ctx.mark_non_differentiable(mean)
    ctx.layout = layout


def _backward(ctx, grad, _grad_mean):
    ref_feat, src_feats, rel, depth, out, mean = ctx.saved_tensors
    want_ref, want_src, _, want_depth = ctx.needs_input_grad[:4]
    # the backward implementations take the gradient in any layout (the planar kernel reads
    # a channels-last-3d one as it is); outside torch.compile, on plain tensors, the implementation is called directly (no
    # second custom-op dispatch)
    direct = direct_backward(grad, ref_feat, src_feats, rel, depth, out, mean)
    backward = _cost_volume_backward_impl if direct else torch.ops.aramvs.cost_volume_backward
    g_ref, g_src, g_dep = backward(
        grad, ref_feat, src_feats, rel, depth, bool(want_ref), bool(want_src), bool(want_depth),
        ctx.layout, out, mean,
    )
    # one entry per input the op was called with (channels_last may have been left to its default)
    return (g_ref if want_ref else None, g_src if want_src else None, None, g_dep if want_depth else None) \
        + (None,) * (len(ctx.needs_input_grad) - 4)


_cost_volume_op.register_autograd(_backward, setup_context=_setup_context)
