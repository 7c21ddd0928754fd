"""Warp glue of the hypothesis ops: tiled launches and the torch.library registrations.

The Warp paths are registered with torch as the custom ops ``aramvs::adia_hypotheses``,
``aramvs::depth_regression`` and their ``*_backward`` ops (``torch.library.custom_op`` with
fake and autograd registrations, so they trace under torch.compile). Outside torch.compile,
on plain tensors, the autograd formulas call the backward implementations directly: the
same functions, without a second trip through the custom-op dispatcher (~0.1 ms a call on
the 2-core CPU, as much as the launch itself). The regression in eager training goes further:
it is a plain ``torch.autograd.Function`` (:class:`_RegressionFunction`) around the same two
functions, which skips the dispatcher in the forward too and reuses the forward's Warp
descriptors in the backward; torch.compile still gets the custom op. CPU launches of the kernels of
``kernels/hypotheses.py`` are tiled over disjoint pixel ranges. The regression's custom op
returns a fourth tensor, the per-pixel sums its backward reads (the public function drops
it; inference does not compute it).
Inputs arrive checked and contiguous from :mod:`aramvs.ops.hypotheses`.
"""
from __future__ import annotations

import torch

from aramvs.ops import _hypotheses_torch as _ref
from aramvs.ops._backend import direct_backward, direct_call

# Fewer pixels than this per CPU tile are not worth a thread of their own.
MIN_TILE_PIXELS = 4096
# The regression's backward kernel: a thread per (pixel, plane) (True), per pixel (False), or
# None: per plane on CUDA, per pixel on the CPU, the faster one on each (bench/RESULTS.md).
# Tests set True to run the GPU kernel on the CPU.
REGRESSION_BWD_PER_PLANE: bool | None = None


def adia_hypotheses(depth: torch.Tensor, sigma: torch.Tensor, num_planes: int, zscore: bool,
                    authors: bool) -> torch.Tensor:
    """[B, D, H, W] ADIA planes through the registered custom op (differentiable)."""
    if direct_call(depth, sigma):
        return _adia_forward(depth, sigma, num_planes, zscore, authors)
    return torch.ops.aramvs.adia_hypotheses(depth, sigma, num_planes, zscore, authors)


def depth_regression(prob: torch.Tensor, hyp: torch.Tensor, sigma_scale: float):
    """(depth, sigma, confidence), each [B, H, W]: called directly where no gradient is
    recorded, through :class:`_RegressionFunction` in eager training, and through the
    registered custom op under torch.compile (or on tensor subclasses)."""
    if direct_call(prob, hyp):
        return _regression_forward(prob, hyp, sigma_scale, False)[:3]
    if direct_backward(prob, hyp):
        return _RegressionFunction.apply(prob, hyp, sigma_scale)
    return torch.ops.aramvs.depth_regression(prob, hyp, sigma_scale)[:3]


def _tiled(like: torch.Tensor, n_pixels: int, fn) -> None:
    """Run ``fn(p0, p1)`` over disjoint pixel ranges (CPU: from the thread pool)."""
    from aramvs.kernels import _launch

    def tile(_i, lo, hi):
        if hi > lo:
            fn(lo, hi)

    _launch.run_tiles(tile, n_pixels, like=like, min_tile=MIN_TILE_PIXELS)


def _adia_forward(depth, sigma, num_planes, zscore, authors):
    from aramvs.kernels import _launch
    from aramvs.kernels import hypotheses as k

    B, H, W = depth.shape
    n = H * W
    out = torch.empty(B, num_planes, H, W, dtype=depth.dtype, device=depth.device)
    a_dep, a_sig = _launch.view(depth, (B, n)), _launch.view(sigma, (B, n))
    a_out = _launch.view(out, (B, num_planes, n))
    floor = _launch.scalar(_ref.SIGMA_FLOOR, depth.dtype)
    _tiled(depth, n, lambda lo, hi: _launch.launch(
        k.adia_fwd, (B, hi - lo), [a_dep, a_sig, floor, num_planes, int(zscore), int(authors), lo],
        like=depth, outputs=[a_out]))
    return out


def _adia_backward(grad, depth, sigma, num_planes, zscore, authors):
    from aramvs.kernels import _launch
    from aramvs.kernels import hypotheses as k

    B, H, W = depth.shape
    n = H * W
    g_dep, g_sig = torch.empty_like(depth), torch.empty_like(sigma)
    a = [_launch.view(depth, (B, n)), _launch.view(sigma, (B, n)), _launch.view(grad, (B, num_planes, n))]
    outs = [_launch.view(g_dep, (B, n)), _launch.view(g_sig, (B, n))]
    floor = _launch.scalar(_ref.SIGMA_FLOOR, depth.dtype)
    _tiled(depth, n, lambda lo, hi: _launch.launch(
        k.adia_bwd, (B, hi - lo), a + [floor, num_planes, int(zscore), int(authors), lo],
        like=depth, outputs=outs))
    return g_dep, g_sig


@torch.library.custom_op("aramvs::adia_hypotheses", mutates_args=())
def _adia_op(depth: torch.Tensor, sigma: torch.Tensor, num_planes: int, zscore: bool,
             authors: bool) -> torch.Tensor:
    return _adia_forward(depth, sigma, num_planes, zscore, authors)


@_adia_op.register_fake
def _(depth, sigma, num_planes, zscore, authors):
    B, H, W = depth.shape
    return depth.new_empty(B, num_planes, H, W)


@torch.library.custom_op("aramvs::adia_hypotheses_backward", mutates_args=())
def _adia_backward_op(grad: torch.Tensor, depth: torch.Tensor, sigma: torch.Tensor, num_planes: int,
                      zscore: bool, authors: bool) -> tuple[torch.Tensor, torch.Tensor]:
    return _adia_backward(grad, depth, sigma, num_planes, zscore, authors)


@_adia_backward_op.register_fake
def _(grad, depth, sigma, num_planes, zscore, authors):
    return torch.empty_like(depth), torch.empty_like(sigma)


def _adia_setup_context(ctx, inputs, output):
    depth, sigma, num_planes, zscore, authors = inputs
    ctx.save_for_backward(depth, sigma)
    ctx.args = (num_planes, zscore, authors)


def _adia_autograd(ctx, grad):
    depth, sigma = ctx.saved_tensors
    direct = direct_backward(grad, depth, sigma)
    backward = _adia_backward if direct else torch.ops.aramvs.adia_hypotheses_backward
    g_dep, g_sig = backward(grad.contiguous(), depth, sigma, *ctx.args)
    want_dep, want_sig = ctx.needs_input_grad[:2]
    return g_dep if want_dep else None, g_sig if want_sig else None, None, None, None


_adia_op.register_autograd(_adia_autograd, setup_context=_adia_setup_context)


def _regression_forward(prob, hyp, sigma_scale, want_aux: bool = True, views: list | None = None):
    """(depth, sigma, conf, aux): aux [B, 2, H, W] holds the per-pixel sums the backward reads
    (var and r, see ``kernels/hypotheses.regression_fwd``); without ``want_aux`` (inference)
    it is empty and not written. A list ``views`` receives the Warp descriptors of prob, hyp,
    depth and aux and the two scalars, which the backward takes as they are."""
    from aramvs.kernels import _launch
    from aramvs.kernels import hypotheses as k

    B, D, H, W = prob.shape
    n = H * W
    depth, sigma, conf = (prob.new_empty(B, H, W) for _ in range(3))
    aux = prob.new_empty(B, 2, H, W) if want_aux else prob.new_empty(0)
    a = [_launch.view(prob, (B, D, n)), _launch.view(hyp, (B, D, n)),
         _launch.scalar(sigma_scale, prob.dtype), _launch.scalar(_ref.VAR_FLOOR, prob.dtype)]
    outs = [_launch.view(t, (B, n)) for t in (depth, sigma, conf)]
    # an aux not wanted is a 1-element stand-in that the kernel never writes
    outs.append(_launch.view(aux, (B, 2, n)) if want_aux else _launch.view(prob.new_empty(1), (1, 1, 1)))
    _tiled(prob, n, lambda lo, hi: _launch.launch(
        k.regression_fwd, (B, hi - lo), a + [lo, int(want_aux)], like=prob, outputs=outs))
    if views is not None:
        views[:] = a[:2] + [outs[0], outs[3]] + a[2:]
    return depth, sigma, conf, aux


def _regression_backward(grad_depth, grad_sigma, prob, hyp, depth, aux, sigma_scale, want_prob, want_hyp,
                         views: list | None = None):
    """Gradients w.r.t. prob and hypotheses, by ``regression_bwd`` (a thread per pixel and
    plane) or ``regression_bwd_pixel`` (a thread per pixel), see REGRESSION_BWD_PER_PLANE.
    ``views``: the forward's descriptors (:func:`_regression_forward`), else made here."""
    from aramvs.kernels import _launch
    from aramvs.kernels import hypotheses as k

    B, D, H, W = prob.shape
    n = H * W
    g_prob = torch.empty_like(prob) if want_prob else prob.new_empty(0)
    g_hyp = torch.empty_like(hyp) if want_hyp else hyp.new_empty(0)
    if views is None:
        views = [_launch.view(prob, (B, D, n)), _launch.view(hyp, (B, D, n)), _launch.view(depth, (B, n)),
                 _launch.view(aux, (B, 2, n)), _launch.scalar(sigma_scale, prob.dtype),
                 _launch.scalar(_ref.VAR_FLOOR, prob.dtype)]
    a = views[:4] + [_launch.view(grad_depth, (B, n)), _launch.view(grad_sigma, (B, n))] + views[4:]
    # an unwanted gradient gets a 1-element stand-in that the kernel never writes
    outs = [_launch.view(g, (B, D, n)) if g.numel() else _launch.view(prob.new_empty(1), (1, 1, 1))
            for g in (g_prob, g_hyp)]
    per_plane = REGRESSION_BWD_PER_PLANE
    if per_plane is None:
        per_plane = prob.device.type == "cuda"
    kernel = k.regression_bwd if per_plane else k.regression_bwd_pixel
    _tiled(prob, n, lambda lo, hi: _launch.launch(
        kernel, (B, D, hi - lo) if per_plane else (B, hi - lo), a + [lo, int(want_prob), int(want_hyp)],
        like=prob, outputs=outs))
    return g_prob, g_hyp


@torch.library.custom_op("aramvs::depth_regression", mutates_args=())
def _regression_op(prob: torch.Tensor, hypotheses: torch.Tensor,
                   sigma_scale: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    return _regression_forward(prob, hypotheses, sigma_scale)


@_regression_op.register_fake
def _(prob, hypotheses, sigma_scale):
    B, _, H, W = prob.shape
    return prob.new_empty(B, H, W), prob.new_empty(B, H, W), prob.new_empty(B, H, W), prob.new_empty(B, 2, H, W)


@torch.library.custom_op("aramvs::depth_regression_backward", mutates_args=())
def _regression_backward_op(grad_depth: torch.Tensor, grad_sigma: torch.Tensor, prob: torch.Tensor,
                            hypotheses: torch.Tensor, depth: torch.Tensor, aux: torch.Tensor, sigma_scale: float,
                            want_prob: bool, want_hyp: bool) -> tuple[torch.Tensor, torch.Tensor]:
    return _regression_backward(grad_depth, grad_sigma, prob, hypotheses, depth, aux, sigma_scale,
                                want_prob, want_hyp)


@_regression_backward_op.register_fake
def _(grad_depth, grad_sigma, prob, hypotheses, depth, aux, sigma_scale, want_prob, want_hyp):
    return (torch.empty_like(prob) if want_prob else prob.new_empty(0),
            torch.empty_like(hypotheses) if want_hyp else hypotheses.new_empty(0))


def _regression_setup_context(ctx, inputs, output):
    prob, hyp, sigma_scale = inputs
    ctx.save_for_backward(prob, hyp, output[0], output[3])
    ctx.sigma_scale = sigma_scale
    ctx.mark_non_differentiable(output[2], output[3])


def _regression_autograd(ctx, grad_depth, grad_sigma, _grad_conf, _grad_aux):
    prob, hyp, depth, aux = ctx.saved_tensors
    want_prob, want_hyp = (bool(w) for w in ctx.needs_input_grad[:2])
    grad_depth = torch.zeros_like(depth) if grad_depth is None else grad_depth.contiguous()
    grad_sigma = torch.zeros_like(depth) if grad_sigma is None else grad_sigma.contiguous()
    direct = direct_backward(grad_depth, grad_sigma, prob, hyp, depth, aux)
    backward = _regression_backward if direct else torch.ops.aramvs.depth_regression_backward
    g_prob, g_hyp = backward(grad_depth, grad_sigma, prob, hyp, depth, aux, ctx.sigma_scale, want_prob, want_hyp)
    return g_prob if want_prob else None, g_hyp if want_hyp else None, None


_regression_op.register_autograd(_regression_autograd, setup_context=_regression_setup_context)


class _RegressionFunction(torch.autograd.Function):
    """The regression in eager training (plain tensors, not compiling): the same forward and
    backward functions as the custom op, with less host time around them (bench/RESULTS.md):
    no custom-op dispatch, no zero gradients made for the outputs without one (confidence,
    aux), and the forward's Warp descriptors reused by the backward."""

    @staticmethod
    def forward(ctx, prob, hyp, sigma_scale):
        views: list = []
        depth, sigma, conf, aux = _regression_forward(prob, hyp, sigma_scale, True, views)
        ctx.save_for_backward(prob, hyp, depth, aux)
        ctx.views, ctx.sigma_scale = views, sigma_scale
        ctx.mark_non_differentiable(conf)
        ctx.set_materialize_grads(False)
        return depth, sigma, conf

    @staticmethod
    def backward(ctx, grad_depth, grad_sigma, _grad_conf):
        prob, hyp, depth, aux = ctx.saved_tensors  # also checks nothing was changed in place
        want_prob, want_hyp = ctx.needs_input_grad[:2]
        if grad_depth is None and grad_sigma is None:
            return None, None, None
        grad_depth = torch.zeros_like(depth) if grad_depth is None else grad_depth.contiguous()
        grad_sigma = torch.zeros_like(depth) if grad_sigma is None else grad_sigma.contiguous()
        g_prob, g_hyp = _regression_backward(grad_depth, grad_sigma, prob, hyp, depth, aux, ctx.sigma_scale,
                                             want_prob, want_hyp, ctx.views)
        return g_prob if want_prob else None, g_hyp if want_hyp else None, None
