"""The planar cost volume's texture-sampled forward: the source texture and its launch.

:func:`forward_texture` computes what ``_cost_volume_warp._forward_planar`` computes, with
the source views sampled by ``kernels/cost_volume_tex.py`` from one 4-channel 2D texture
(layout in that module's docstring; float16 texels for 16-bit features, float32 otherwise).
:func:`sampler` says when it is used: the runtime configuration's ``cv_sampler``, by default
in inference with 16-bit (autocast) features on CUDA and at least :data:`MIN_SAMPLES`
source samples.

The texture's memory is a CUDA array, outside torch's caching allocator: on CUDA one texture
per (stream, shape) is kept (a few per model, one per stage; least recently used dropped
beyond :data:`MAX_TEXTURES`), refilled on the stream of each call, so no call allocates or
frees device memory (which would synchronise the device). :func:`texture_bytes` is what
they hold, for memory reports to add to torch's peak. On the CPU a texture is made per call.
"""
from __future__ import annotations

import threading
from collections import OrderedDict

import torch

from aramvs.runtime import runtime

# CUDA's 2D texture limits (compute capability 9.x: 131072 x 65536 texels); taller stacks of
# tiles fall back to the exact kernel.
MAX_WIDTH = 131072
MAX_HEIGHT = 65536
# textures kept per process on CUDA (least recently used dropped first)
MAX_TEXTURES = 8
# the default picks the texture where there are at least this many source samples
# (V * B * C * D * H * W): on an H200 (bench/RESULTS.md, twenty-seventh session, float16
# texels) it was 1.27-2.51x faster than the exact forward at the DTU cases (1 + 6 views,
# 118-944 M samples) and 0.83-1.13x at the training cases (1 + 2 views, 42-63 M), where
# refilling the texture costs about what it saves
MIN_SAMPLES = 100_000_000

_lock = threading.Lock()
_cache: OrderedDict[tuple, tuple] = OrderedDict()  # key -> (texture, bytes)
_held: dict[int, int] = {}  # CUDA stream handle -> holders: its textures are never dropped


def hold_textures(cuda_stream: int) -> None:
    """Keep the textures of this CUDA stream (its handle) cached until
    :func:`release_textures`: a CUDA graph captured on the stream reads them at every
    replay, where no Python code runs to refill or re-create them."""
    with _lock:
        _held[cuda_stream] = _held.get(cuda_stream, 0) + 1


def release_textures(cuda_stream: int) -> None:
    """Undo one :func:`hold_textures`; the stream's textures are then dropped like any other."""
    with _lock:
        n = _held.get(cuda_stream, 0) - 1
        if n > 0:
            _held[cuda_stream] = n
        else:
            _held.pop(cuda_stream, None)


def sampler(ref: torch.Tensor, src: torch.Tensor, depth: torch.Tensor, save_mean: bool = False) -> str:
    """"texture" or "exact": how the planar forward samples the sources for these inputs
    (ref [B, C, H, W], src [B, V, C, H, W], depth [B, D, H, W]).

    The runtime's ``cv_sampler`` when set, else texture for bfloat16 / float16 features on
    CUDA with at least :data:`MIN_SAMPLES` source samples where the forward need not keep
    its means for a backward (``save_mean``: training; the exact forward that keeps them
    saves the backward more than the texture saves the forward, and a texture forward's
    backward must recompute them, exactly); exact for float64 geometry (the texture is float32) and for sizes past the
    texture limits (:func:`fits`), whatever was asked.
    """
    choice = runtime().cv_sampler
    B, V, C, H, W = src.shape
    if choice is None:
        big = V * B * C * depth.shape[1] * H * W >= MIN_SAMPLES
        half = ref.dtype in (torch.bfloat16, torch.float16)
        choice = "texture" if ref.device.type == "cuda" and half and big and not save_mean else "exact"
    if choice == "texture" and (depth.dtype != torch.float32 or not fits(B * V, C, H, W)):
        return "exact"
    return choice


def fits(BV: int, C: int, H: int, W: int) -> bool:
    """Whether the texture of BV views of C channels at H x W stays within the limits."""
    return W <= MAX_WIDTH and BV * -(-C // 4) * (H + 1) <= MAX_HEIGHT


def texture_bytes() -> int:
    """Device bytes held by the cached textures."""
    with _lock:
        return sum(nbytes for _, nbytes in _cache.values())


# the largest bfloat16 value that float16 holds (float16's own largest is 65504, which
# bfloat16 rounds to 65536, inf in float16): bfloat16 features beyond it saturate there
HALF_MAX = 65280.0


def texel_dtype(features: torch.dtype) -> torch.dtype:
    """The texture's type for features of ``features``' type: float16 for 16-bit features
    (twice the texels a fetch cycle of float32's, half the memory), float32 otherwise.
    bfloat16 values are float16 values except beyond +-:data:`HALF_MAX`, where they
    saturate, and below 2^-14 in magnitude, where float16 keeps fewer bits (below 2^-24
    none): a change smaller than the texture units' own blend rounding for features of a
    normal size."""
    return torch.float16 if features in (torch.bfloat16, torch.float16) else torch.float32


def _stack(src: torch.Tensor, H: int, W: int) -> torch.Tensor:
    """[BV * G * (H + 1), W, 4] tiles of ``src`` [BV, C, H, W] (zero rows between, zero
    channels past C) in :func:`texel_dtype`: the texture's texels."""
    BV, C = src.shape[:2]
    G = -(-C // 4)
    dt = texel_dtype(src.dtype)
    tiles = torch.empty(BV * G, H + 1, W, 4, dtype=dt, device=src.device)
    tiles[:, H].zero_()
    s = src.clamp(-HALF_MAX, HALF_MAX) if src.dtype == torch.bfloat16 else src
    if 4 * G != C:
        s = torch.nn.functional.pad(s, (0, 0, 0, 0, 0, 4 * G - C))
    tiles[:, :H].copy_(s.view(BV, G, 4, H, W).permute(0, 1, 3, 4, 2).reshape(BV * G, H, W, 4))
    return tiles.view(BV * G * (H + 1), W, 4)


def _texture(wp, texels: torch.Tensor, device: str, stream):
    """A texture holding ``texels`` (filled on ``stream``); cached per (stream, shape, type)
    on CUDA."""
    h, w = texels.shape[:2]
    wdt = wp.float16 if texels.dtype == torch.float16 else wp.float32
    make = lambda: wp.Texture2D(  # noqa: E731
        width=w, height=h, num_channels=4, dtype=wdt, filter_mode=wp.TextureFilterMode.LINEAR,
        address_mode=wp.TextureAddressMode.BORDER, normalized_coords=False, device=device)
    if stream is None:
        tex = make()
        tex.copy_from(wp.from_torch(texels))
        return tex
    key = (device, stream.cuda_stream, h, w, texels.dtype)
    entry = _cache.get(key)
    if entry is None:
        droppable = [k for k in _cache if k[1] not in _held]
        if len(_cache) >= MAX_TEXTURES and droppable:
            # a launch in flight may still read the texture dropped: wait for the device first
            # (only past MAX_TEXTURES shapes, e.g. a new image size); held ones stay
            wp.synchronize_device(device)
            for k in droppable[:len(_cache) - MAX_TEXTURES + 1]:
                del _cache[k]
        entry = _cache[key] = (make(), texels.numel() * texels.element_size())
    _cache.move_to_end(key)
    tex = entry[0]
    # the copy goes on the call's stream, ordered with its launches (no wait on Warp's own stream)
    with wp.ScopedStream(stream, sync_enter=False):
        tex.copy_from(wp.from_torch(texels))
    return tex


def forward_texture(ref: torch.Tensor, src: torch.Tensor, rel: torch.Tensor, depth: torch.Tensor,
                    out: torch.Tensor, channels_last: bool) -> torch.Tensor:
    """Fill ``out`` [B, C, D, H, W] (contiguous, or channels-last-3d with ``channels_last``)
    with the variance volume, sources sampled through the texture; returns ``out``.

    Args:
        ref: [B, C, H, W] contiguous features (float32, bfloat16 or float16).
        src: [B, V, C, H, W] contiguous features of the same type.
        rel: [B * V, 12] float32 reference-to-source rows; depth: [B, D, H, W] float32.
    """
    from aramvs.kernels import _launch
    from aramvs.kernels import cost_volume_tex as k

    from aramvs.ops._cost_volume_warp import _flat

    B, C, H, W = ref.shape
    V = src.shape[1]
    D = depth.shape[1]
    wp = _launch.warp()
    device = _launch.wp_device(ref)
    stream = _launch.stream(ref)
    texels = _stack(src.reshape(B * V, C, H, W), H, W)
    a_ref = _flat(ref, "ref_feat")
    a_out = _flat(out.permute(0, 2, 3, 4, 1) if channels_last else out, "the cost volume")
    a_rel, a_dep = _launch.view(rel), _launch.view(depth)
    chunks = -(-C // k.CHUNK)
    # the texture is refilled and read under one lock, so that no other call's refill of the
    # same cached texture is queued between them
    with _lock:
        tex = _texture(wp, texels, device, stream)

        def tile(_i, lo, hi):
            _launch.launch(k.cost_volume_fwd_tex, (hi - lo) * B * D * H * W,
                           [a_ref, tex, a_rel, a_dep, V, C, lo, int(channels_last), hi - lo],
                           like=ref, outputs=[a_out])

        _launch.run_tiles(tile, chunks, like=ref)
    return out
