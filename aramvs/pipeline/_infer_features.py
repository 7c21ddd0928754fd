"""Each image's feature maps computed once per scene in :func:`aramvs.pipeline.infer.infer_scene`.

A view is the reference of one item and a source of several others (DTU's 1 + 6 setting
uses every image about seven times), and in eval mode an image's ASPFNet maps depend on the
image alone. :class:`FeatureCache` keeps the maps of the views still to come on the device
and runs the feature network only for the views of an item it does not hold, one image at a
time: a view's maps are then the same numbers whichever views were held, and the
convolutions see one batch size (one set of cuDNN plans). What is evicted is chosen from the
known order of the items: a view no later item uses goes at once; beyond the capacity, the
one needed again last (Belady's rule, optimal for a known sequence).
"""
from __future__ import annotations

from typing import Callable, Sequence

import torch


class FeatureCache:
    """Per-view feature maps for a known sequence of items.

    Args:
        extract: ``extract(images [1, 3, H, W]) -> list of [1, C_k, h_k, w_k]`` (the model's
            ``extract_features``), called under the caller's no-grad / autocast context.
        schedule: the view ids of each item, in the order :meth:`features` will be asked
            for them.
        capacity_bytes: at most this much is held between items (the maps of the item in
            use are held whatever the size; 0 holds nothing between items).

    Attributes:
        computed, reused: views whose maps were computed / taken from the cache so far.
    """

    def __init__(self, extract: Callable[[torch.Tensor], list[torch.Tensor]], schedule: Sequence[Sequence[int]],
                 capacity_bytes: int):
        if capacity_bytes < 0:
            raise ValueError(f"capacity_bytes must be >= 0, got {capacity_bytes}")
        self._extract = extract
        self._schedule = [list(v) for v in schedule]
        self.capacity_bytes = int(capacity_bytes)
        self._uses = _uses(self._schedule)
        self._held: dict[int, list[torch.Tensor]] = {}
        self._step = 0
        self.computed = self.reused = 0

    @property
    def nbytes(self) -> int:
        """Bytes of the maps held now."""
        return sum(_nbytes(f) for f in self._held.values())

    def clear(self) -> None:
        """Drop every held map (e.g. when the device runs short of memory)."""
        self._held.clear()

    def features(self, step: int, images: torch.Tensor) -> list[torch.Tensor]:
        """The feature maps of item ``step``'s views, as the model's ``forward`` takes them.

        Args:
            step: the item's position in ``schedule`` (items are asked for in order; one may
                be skipped, not revisited).
            images: [N, 3, H, W] the item's images, on the model's device, in the order of
                ``schedule[step]``.

        Returns:
            list of [N, C_k, h_k, w_k], the stacked maps of the N views (coarse to fine).
        """
        if step < self._step or step >= len(self._schedule):
            raise ValueError(f"FeatureCache: item {step} asked for after item {self._step - 1} "
                             f"(items are served in order, 0..{len(self._schedule) - 1})")
        views = self._schedule[step]
        if images.shape[0] != len(views):
            raise ValueError(f"FeatureCache: item {step} has {len(views)} views but {images.shape[0]} images")
        self._step = step + 1
        maps = []
        for i, v in enumerate(views):
            f = self._held.get(v)
            if f is None:
                f = self._extract(images[i:i + 1])
                self.computed += 1
            else:
                self.reused += 1
            self._held[v] = f
            maps.append(f)
        out = [torch.cat([m[k] for m in maps], 0) for k in range(len(maps[0]))]
        self._evict(step)
        return out

    def _next_use(self, v: int, step: int) -> int | None:
        return _next_use(self._uses, v, step)

    def _evict(self, step: int) -> None:
        """Keep only views used after ``step``, at most ``capacity_bytes`` of them (the soonest
        needed)."""
        nxt = {v: self._next_use(v, step) for v in self._held}
        for v in [v for v, s in nxt.items() if s is None]:
            del self._held[v]
        total = self.nbytes
        for v in sorted(self._held, key=lambda v: nxt[v], reverse=True):
            if total <= self.capacity_bytes:
                break
            total -= _nbytes(self._held.pop(v))


def _uses(schedule: list[list[int]]) -> dict[int, list[int]]:
    """The steps that use each view, ascending."""
    uses: dict[int, list[int]] = {}
    for step, views in enumerate(schedule):
        for v in views:
            steps = uses.setdefault(v, [])
            if not steps or steps[-1] != step:
                steps.append(step)
    return uses


def _next_use(uses: dict[int, list[int]], v: int, step: int) -> int | None:
    """The first step after ``step`` that uses view ``v`` (None: none)."""
    for s in uses.get(v, ()):
        if s > step:
            return s
    return None


def _nbytes(maps: list[torch.Tensor]) -> int:
    return sum(t.numel() * t.element_size() for t in maps)


class FeatureSlots:
    """Which slot of a fixed pool holds each view's feature maps, for a known sequence of items.

    The CUDA-graph runner (:mod:`aramvs.pipeline._infer_graph`) keeps the maps in one
    preallocated tensor per level ([slots, C_k, h_k, w_k]): its graphs read and write fixed
    addresses, so the cache hands out slot numbers instead of tensors. The policy is
    :class:`FeatureCache`'s: a view is computed once while it is held; when no slot is free,
    the held view needed again last (or never) gives up its slot (Belady's rule).

    Args:
        schedule: the view ids of each item, in the order :meth:`assign` is asked for them.
        slots: the pool's size, at least the most views of one item.

    Attributes:
        computed, reused: views whose maps were computed / found in a slot so far.
    """

    def __init__(self, schedule: Sequence[Sequence[int]], slots: int):
        self._schedule = [list(v) for v in schedule]
        most = max((len(set(v)) for v in self._schedule), default=0)
        if slots < most:
            raise ValueError(f"FeatureSlots: {slots} slots cannot hold an item of {most} views")
        self.slots = int(slots)
        self._uses = _uses(self._schedule)
        self._slot_of: dict[int, int] = {}
        self._free = list(range(self.slots - 1, -1, -1))  # popped from the end: slot 0 first
        self._step = 0
        self.computed = self.reused = 0

    @staticmethod
    def distinct_views(schedule: Sequence[Sequence[int]]) -> int:
        """How many different views a schedule uses (more slots than that are never needed)."""
        return len({v for views in schedule for v in views})

    def new_positions(self) -> list[tuple[int, ...]]:
        """For every item of the schedule, the positions of its views whose maps
        :meth:`assign` will have to be computed, from a fresh copy of this policy (the
        schedule is known, so the answer is too; this instance is left as it is)."""
        twin = FeatureSlots(self._schedule, self.slots)
        return [tuple(pos for pos, _ in twin.assign(step)[1]) for step in range(len(self._schedule))]

    def assign(self, step: int) -> tuple[list[int], list[tuple[int, int]]]:
        """Slots for item ``step``'s views.

        Returns:
            (slots, new): the slot of each of the item's views, in the schedule's order, and
            ``(position, slot)`` for each view whose maps the caller must compute into its slot
            now (the others are held from earlier items).
        """
        if step < self._step or step >= len(self._schedule):
            raise ValueError(f"FeatureSlots: item {step} asked for after item {self._step - 1} "
                             f"(items are served in order, 0..{len(self._schedule) - 1})")
        self._step = step + 1
        views = self._schedule[step]
        slots, new = [], []
        for pos, v in enumerate(views):
            s = self._slot_of.get(v)
            if s is None:
                s = self._take(step, views)
                self._slot_of[v] = s
                new.append((pos, s))
                self.computed += 1
            else:
                self.reused += 1
            slots.append(s)
        for v in [v for v in self._slot_of if self._next_use(v, step) is None]:
            self._free.append(self._slot_of.pop(v))  # needed by no later item
        return slots, new

    def _take(self, step: int, views: list[int]) -> int:
        if self._free:
            return self._free.pop()
        current = set(views)
        never = len(self._schedule)
        victim = max((v for v in self._slot_of if v not in current),
                     key=lambda v: (self._next_use(v, step) or never, v))
        return self._slot_of.pop(victim)

    def _next_use(self, v: int, step: int) -> int | None:
        return _next_use(self._uses, v, step)
