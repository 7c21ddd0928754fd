"""The network's inference pass replayed from a CUDA graph in :func:`aramvs.pipeline.infer.infer_scene`.

A view's pass queues several hundred kernels (torch's and Warp's), about 30 ms of host time
on the GPU machines' hosts, and more while the reading and writing threads share the
interpreter with it: end to end the device then waits on the host. Every view of a scene
has the same shapes, so :class:`GraphedNetwork` records the pass once in a CUDA graph and
replays it for the later views: one launch a view, whatever the host is doing.

Per input shape:

1. the first view runs eagerly, on a stream of the runner's own (this loads the kernels,
   cuDNN's plans and the cost volume's source textures for the stream);
2. the second view's pass is captured there from static input buffers (nothing runs while
   capturing), then replayed;
3. every later view is copied into the static buffers and replayed on the caller's stream (a
   graph launches into any stream: four copies and one launch, with no second stream to join;
   bench/RESULTS.md, thirty-second session: each torch call on the loop's thread waits for the
   interpreter lock on its way back). The outputs are the graph's static tensors: read them
   (copy them to the host) before the next call, which overwrites them (the copies queued on
   the same stream come first).

The replayed kernels are the eager ones, so the maps are the same numbers. Whatever the
capture cannot hold (an operation that waits for the device, say) makes the capture fail;
the reason is kept (:attr:`GraphedNetwork.failure`) and the views run eagerly from then on.
"""
from __future__ import annotations

from contextlib import nullcontext

import torch

from aramvs.data.datasets import item_image
from aramvs.pipeline._infer_pool import FeaturePool

#: the network's inputs, in its argument order (the dataset item's keys)
INPUTS = ("images", "intrinsics", "extrinsics", "depth_range")
# graphs kept (input shapes): a scene has one; more shapes run eagerly
MAX_GRAPHS = 2


class _Captured:
    """One input shape's state: the eager pass done (``graph`` None) or its graph captured."""

    def __init__(self):
        self.graph: torch.cuda.CUDAGraph | None = None
        self.inputs: dict[str, torch.Tensor] | None = None
        self.outputs: dict | None = None
        self.peak_bytes = 0
        # with the feature pool: the feature network's graph and its inputs (image, slot)
        self.feature_graph: torch.cuda.CUDAGraph | None = None
        self.feature_inputs: dict[str, torch.Tensor] | None = None
        # the small inputs in one device buffer (:func:`pack_inputs`), which the graph's
        # camera, range and slot inputs are views of: one copy a replay instead of four
        self.packed: torch.Tensor | None = None


class GraphedNetwork:
    """``model``'s pass (no gradients, camera values checked by the caller) from CUDA graphs.

    Args:
        model: an :class:`aramvs.model.ARAIMVSNet` in eval mode on a CUDA ``device``.
        amp: "bf16" (autocast, its cast cache off, as graphs need) or "off".
        device: the CUDA device.

    Call it as the model (the four input tensors, batched, on the device or in page-locked
    host memory: a replay copies them straight into its graph's inputs); it returns the
    output dict. After each call :attr:`last_peak_bytes` is the device's peak memory during
    it (the allocator's for an eager pass, the capture's for a replay, which allocates
    nothing). Not thread-safe; one instance per run. :meth:`close` frees the graphs.
    """

    def __init__(self, model, amp: str, device: torch.device, pool: FeaturePool | None = None):
        self.model, self.amp, self.device = model, amp, torch.device(device)
        self.pool = pool
        self.stream = torch.cuda.Stream(self.device)
        self._shapes: dict[tuple, _Captured] = {}
        self.failure: str | None = None
        self.replays = 0
        self.last_peak_bytes = 0
        self._read: tuple[int, ...] | None = None  # the call's images_read
        from aramvs.ops import _cost_volume_tex

        _cost_volume_tex.hold_textures(self.stream.cuda_stream)
        self._held = True

    def _autocast(self):
        if self.amp == "bf16":
            return torch.autocast("cuda", dtype=torch.bfloat16, cache_enabled=False)
        return nullcontext()

    def _run(self, inputs: dict[str, torch.Tensor], step: int | None = None) -> dict:
        """The eager pass: with the feature pool for ``step`` (an int), else the whole network."""
        with torch.no_grad(), self._autocast():
            if step is not None:
                out = self._run_pooled(inputs, step)
                if out is not None:
                    return out
            return self.model(*(inputs[k] for k in INPUTS), check_values=False)

    def _run_pooled(self, inputs: dict[str, torch.Tensor], step: int) -> dict | None:
        """The eager pass from the feature pool (None: the pool could not be made, see
        :attr:`FeaturePool.disabled`): the maps of the views it lacks computed into their
        slots one image at a time, then the network on the item's slots, as the two graphs
        replay it."""
        pool, images = self.pool, inputs["images"]
        first = None
        if pool.maps is None:
            first = pool.extract(self._image(images, 0))  # its size sizes the pool
            if not pool.make(first, images, self.device, views=inputs["intrinsics"].shape[1]):
                return None
        slots, new = pool.slots.assign(step)
        self._check_read(new)
        for pos, s in new:
            maps = first if pos == 0 and first is not None else pool.extract(self._image(images, pos))
            pool.store(maps, torch.full((1,), s, dtype=torch.long, device=self.device))
        idx = torch.tensor(slots, dtype=torch.long).pin_memory().to(self.device, non_blocking=True)
        ref = self._image(images, 0)[:, None]
        return self._network(ref, inputs["intrinsics"], inputs["extrinsics"], inputs["depth_range"], idx)

    def _image(self, images: torch.Tensor, pos: int) -> torch.Tensor:
        """View ``pos``'s image [1, 3, H, W] of the call's ``images`` [1, n, 3, H, W] (n: the
        images read, :func:`aramvs.data.datasets.item_image`)."""
        return item_image(images, self._read, pos)

    def _check_read(self, new: list[tuple[int, int]]) -> None:
        """The pass reads the reference and the ``new`` views' images: were they read?"""
        if self._read is not None and not {0, *(pos for pos, _ in new)} <= set(self._read):
            raise RuntimeError(f"internal: the pass reads images {sorted({0, *(p for p, _ in new)})}, only "
                               f"{list(self._read)} were read")

    def _network(self, ref, intrinsics, extrinsics, depth_range, idx) -> dict:
        """The network after the feature network: the maps of slots ``idx`` (integers, of any
        dtype) gathered from the pool; of the images only the reference ``ref`` [1, 1, 3, H, W]
        is read (by ADRP), so the others are that one seen again (a stride-0 view)."""
        images = ref.expand(ref.shape[0], idx.numel(), *ref.shape[2:])
        return self.model(images, intrinsics, extrinsics, depth_range, features=self.pool.gather(idx.long()),
                          check_values=False)

    def __call__(self, images, intrinsics, extrinsics, depth_range, step: int | None = None,
                 packed: torch.Tensor | None = None, images_read: tuple[int, ...] | None = None) -> dict:
        """The pass of one item (the inputs batched); ``step``: the item's place in the feature
        pool's schedule (with a pool; None runs the whole network); ``packed``: the item's
        :func:`pack_inputs` in page-locked memory (a replay then copies the small inputs at once;
        with the pool the slots are written into its last entries); ``images_read``: the
        positions of ``images`` that hold the item's images where only those were read
        (:meth:`FeaturePool.images_needed`), checked against what the pass reads."""
        inputs = dict(zip(INPUTS, (images, intrinsics, extrinsics, depth_range)))
        views = intrinsics.shape[1]  # images holds only the images read where some were
        if step is not None and (self.pool is None or not self.pool.serves(images, views=views)):
            step = None
        if images_read is not None and step is None:
            raise RuntimeError(f"internal: an item with only its images {list(images_read)} read reached the "
                               f"whole network")
        self._read = images_read
        # the item's shapes with all its views (one graph whatever the images read)
        shapes = [(1, views, *images.shape[2:])] + [tuple(t.shape) for t in inputs.values()][1:]
        key = (step is not None,) + tuple((s, t.dtype) for s, t in zip(shapes, inputs.values()))
        state = self._shapes.get(key)
        if state is not None and state.graph is not None and self.failure is None:
            return self._replay(state, inputs, step, packed)
        torch.cuda.reset_peak_memory_stats(self.device)
        if self.failure is not None or (state is None and len(self._shapes) >= MAX_GRAPHS):
            out = self._run(self._on_device(inputs, record=False), step)
            self.last_peak_bytes = torch.cuda.max_memory_allocated(self.device)
            return out
        current = torch.cuda.current_stream(self.device)
        self.stream.wait_stream(current)
        try:
            with torch.cuda.stream(self.stream):
                inputs = self._on_device(inputs)  # made on the graph's stream
                if state is None:
                    self._shapes[key] = _Captured()
                    out = self._run(inputs, step)
                    if step is not None and self.pool.disabled is not None:  # it ran the whole network
                        self._shapes[(False,) + key[1:]] = self._shapes.pop(key)
                    _record_stream(out, current)  # read, then freed, on the caller's stream
                    self.last_peak_bytes = torch.cuda.max_memory_allocated(self.device)
                else:
                    out = self._capture(state, inputs, current, step, packed)
                    self.last_peak_bytes = max(state.peak_bytes, torch.cuda.max_memory_allocated(self.device))
        finally:
            current.wait_stream(self.stream)
        return out

    def _on_device(self, inputs: dict[str, torch.Tensor], record: bool = True) -> dict[str, torch.Tensor]:
        """The inputs on the device: host tensors copied on the current stream; device ones
        as they are, marked as read on the graph's stream when ``record`` (they were made
        on the caller's)."""
        out = {}
        for k, t in inputs.items():
            if t.device.type == "cuda":
                if record:
                    t.record_stream(self.stream)
                out[k] = t
            else:
                out[k] = _to_device(t, self.device)
        return out

    def _replay(self, state: _Captured, inputs: dict[str, torch.Tensor], step: int | None = None,
                packed: torch.Tensor | None = None) -> dict:
        """Copy the inputs into the graph's and replay it, on the caller's stream: after the
        caller's work so far (the previous replay and the copies of its outputs among it),
        before whatever the caller queues next. With the feature pool (``step``): first the
        feature graph for each view the pool lacks (its image and slot copied in), then the
        network's graph on the item's slots."""
        images = inputs["images"]
        slots = None
        if step is None:
            state.inputs["images"].copy_(images, non_blocking=True)
        else:
            slots, new = self.pool.slots.assign(step)
            self._check_read(new)
            for pos, s in new:
                state.feature_inputs["image"].copy_(self._image(images, pos), non_blocking=True)
                state.feature_inputs["slot"].fill_(s)
                state.feature_graph.replay()
            state.inputs["ref"].copy_(self._image(images, 0)[:, None], non_blocking=True)
        if state.packed is not None and packed is not None and packed.shape == state.packed.shape:
            if slots is not None:
                packed.numpy()[-len(slots):] = slots  # host memory of this item's own: no torch call
            state.packed.copy_(packed, non_blocking=True)
        else:
            for k in INPUTS[1:]:
                state.inputs[k].copy_(inputs[k], non_blocking=True)
            if slots is not None:
                # page-locked: the copy is queued, and the block is not reused before it ran
                idx = state.inputs["idx"]
                idx.copy_(torch.tensor(slots, dtype=idx.dtype).pin_memory(), non_blocking=True)
        state.graph.replay()
        self.replays += 1
        self.last_peak_bytes = state.peak_bytes
        return state.outputs

    def _capture(self, state: _Captured, inputs: dict[str, torch.Tensor], caller: torch.cuda.Stream,
                 step: int | None = None, packed: torch.Tensor | None = None) -> dict:
        """Capture the pass from static copies of ``inputs`` and replay it for them; return
        the outputs. With the feature pool (``step``) two graphs: the feature network on one
        image into one slot, and the rest on the slots of an item. On failure: note why and
        run ``inputs`` eagerly instead (its outputs then belong to the ``caller``'s stream)."""
        images = inputs["images"]
        n = inputs["intrinsics"].shape[1]
        if packed is not None and packed.numel() == packed_size(n) and packed.dtype == inputs["intrinsics"].dtype:
            state.packed = _to_device(packed, self.device)
            K, E, r, idx = unpack_inputs(state.packed, n)
            state.inputs = {"intrinsics": K, "extrinsics": E, "depth_range": r}
        else:
            state.inputs = {k: inputs[k].clone() for k in INPUTS[1:]}
            idx = None
        if step is None:
            state.inputs["images"] = images.clone()
        else:
            if idx is None:
                idx = torch.zeros(n, dtype=torch.long, device=self.device)
            ref = self._image(images, 0)
            state.inputs.update(ref=ref[:, None].clone(), idx=idx)
            state.feature_inputs = {"image": ref.clone(),
                                    "slot": torch.zeros(1, dtype=torch.long, device=self.device)}
        graph = torch.cuda.CUDAGraph()
        try:
            if step is not None:
                state.feature_graph = torch.cuda.CUDAGraph()
                with torch.cuda.graph(state.feature_graph, stream=self.stream, capture_error_mode="thread_local"):
                    with torch.no_grad(), self._autocast():
                        self.pool.store(self.pool.extract(state.feature_inputs["image"]), state.feature_inputs["slot"])
            # thread-local: the reading threads may pin host memory meanwhile
            with torch.cuda.graph(graph, stream=self.stream, capture_error_mode="thread_local"):
                if step is None:
                    outputs = self._run(state.inputs)
                else:
                    with torch.no_grad(), self._autocast():
                        outputs = self._network(*(state.inputs[k] for k in ("ref",) + INPUTS[1:] + ("idx",)))
        except Exception as e:  # noqa: BLE001 - the capture failed: eager from now on
            self.failure = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
            state.inputs = state.feature_inputs = state.feature_graph = state.packed = None
            out = self._run(inputs, step)
            _record_stream(out, caller)
            return out
        state.graph, state.outputs = graph, outputs
        state.peak_bytes = torch.cuda.max_memory_allocated(self.device)
        # the item's own inputs, from the copies on the graph's stream (its stream is current here)
        return self._replay(state, inputs, step, packed)

    def peak_bytes(self) -> int:
        """The largest device memory a captured pass held (allocated while capturing: its
        replays allocate nothing)."""
        return max((s.peak_bytes for s in self._shapes.values()), default=0)

    def close(self) -> None:
        """Free the graphs and their memory (waits for the replays in flight)."""
        if self._shapes:
            self.stream.synchronize()
        self._shapes.clear()
        if self._held:
            from aramvs.ops import _cost_volume_tex

            _cost_volume_tex.release_textures(self.stream.cuda_stream)
            self._held = False


def packed_size(views: int) -> int:
    """Entries of :func:`pack_inputs` for an item of ``views`` views."""
    return 26 * views + 2


def pack_inputs(intrinsics: torch.Tensor, extrinsics: torch.Tensor, depth_range: torch.Tensor) -> torch.Tensor | None:
    """An item's small inputs (unbatched: intrinsics [N, 3, 3], extrinsics [N, 4, 4],
    depth_range [2]) in one 1-D tensor of their dtype, then N entries for the feature pool's
    slots (zeros; exact as floats): [26 N + 2]. None where their dtypes differ."""
    if not intrinsics.dtype == extrinsics.dtype == depth_range.dtype:
        return None
    n = intrinsics.shape[0]
    return torch.cat([intrinsics.reshape(-1), extrinsics.reshape(-1), depth_range.reshape(-1), intrinsics.new_zeros(n)])


def unpack_inputs(packed: torch.Tensor, views: int) -> tuple[torch.Tensor, ...]:
    """Views of :func:`pack_inputs`'s buffer as the network's batched inputs: intrinsics
    [1, N, 3, 3], extrinsics [1, N, 4, 4], depth_range [1, 2], and the slots [N]."""
    a, b, c = 9 * views, 25 * views, 25 * views + 2
    return (packed[:a].view(1, views, 3, 3), packed[a:b].view(1, views, 4, 4), packed[b:c].view(1, 2),
            packed[c:c + views])


def _to_device(t: torch.Tensor, device: torch.device) -> torch.Tensor:
    """A host tensor copied to the device, queued (page-locked memory: the copy overlaps)."""
    return t.to(device, non_blocking=True)


def _record_stream(out, stream) -> None:
    """Mark every tensor of an output dict (nested lists and dicts) as used on ``stream``:
    made on the graph's stream, read and freed on the caller's."""
    if isinstance(out, torch.Tensor):
        out.record_stream(stream)
    elif isinstance(out, dict):
        for v in out.values():
            _record_stream(v, stream)
    elif isinstance(out, (list, tuple)):
        for v in out:
            _record_stream(v, stream)
