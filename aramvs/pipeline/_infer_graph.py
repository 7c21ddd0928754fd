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

    def __init__(self, model, amp: str, device: torch.device):
        self.model, self.amp, self.device = model, amp, torch.device(device)
        self.stream = torch.cuda.Stream(self.device)
        self._shapes: dict[tuple, _Captured] = {}
        self.failure: str | None = None
        self.replays = 0
        self.last_peak_bytes = 0
        from aramvs.ops import _cost_volume_tex

        _cost_volume_tex.hold_textures(self.stream.cuda_stream)
        self._held = True

    def _autocast(self):
        if self.amp == "bf16":
            return torch.autocast("cuda", dtype=torch.bfloat16, cache_enabled=False)
        return nullcontext()

    def _run(self, inputs: dict[str, torch.Tensor]) -> dict:
        with torch.no_grad(), self._autocast():
            return self.model(*(inputs[k] for k in INPUTS), check_values=False)

    def __call__(self, images, intrinsics, extrinsics, depth_range) -> dict:
        inputs = dict(zip(INPUTS, (images, intrinsics, extrinsics, depth_range)))
        key = tuple((tuple(t.shape), t.dtype) for t in inputs.values())
        state = self._shapes.get(key)
        if state is not None and state.graph is not None and self.failure is None:
            return self._replay(state, inputs)
        torch.cuda.reset_peak_memory_stats(self.device)
        if self.failure is not None or (state is None and len(self._shapes) >= MAX_GRAPHS):
            out = self._run(self._on_device(inputs, record=False))
            self.last_peak_bytes = torch.cuda.max_memory_allocated(self.device)
            return out
        current = torch.cuda.current_stream(self.device)
        self.stream.wait_stream(current)
        try:
            with torch.cuda.stream(self.stream):
                inputs = self._on_device(inputs)  # made on the graph's stream
                if state is None:
                    self._shapes[key] = _Captured()
                    out = self._run(inputs)
                    _record_stream(out, current)  # read, then freed, on the caller's stream
                    self.last_peak_bytes = torch.cuda.max_memory_allocated(self.device)
                else:
                    out = self._capture(state, inputs, current)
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

    def _replay(self, state: _Captured, inputs: dict[str, torch.Tensor]) -> dict:
        """Copy the inputs into the graph's and replay it, on the caller's stream: after the
        caller's work so far (the previous replay and the copies of its outputs among it),
        before whatever the caller queues next."""
        for k, t in inputs.items():
            state.inputs[k].copy_(t, non_blocking=True)
        state.graph.replay()
        self.replays += 1
        self.last_peak_bytes = state.peak_bytes
        return state.outputs

    def _capture(self, state: _Captured, inputs: dict[str, torch.Tensor], caller: torch.cuda.Stream) -> dict:
        """Capture the pass from static copies of ``inputs`` and replay it for them; return
        the outputs. On failure: note why and run ``inputs`` eagerly instead (its outputs
        then belong to the ``caller``'s stream)."""
        state.inputs = {k: t.clone() for k, t in inputs.items()}
        graph = torch.cuda.CUDAGraph()
        try:
            # thread-local: the reading threads may pin host memory meanwhile
            with torch.cuda.graph(graph, stream=self.stream, capture_error_mode="thread_local"):
                outputs = self._run(state.inputs)
        except Exception as e:  # noqa: BLE001 - the capture failed: eager from now on
            self.failure = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
            state.inputs = None
            out = self._run(inputs)
            _record_stream(out, caller)
            return out
        state.graph, state.outputs = graph, outputs
        state.peak_bytes = torch.cuda.max_memory_allocated(self.device)
        graph.replay()
        self.replays += 1
        return outputs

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
