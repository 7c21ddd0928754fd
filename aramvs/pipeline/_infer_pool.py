"""Each image's feature maps computed once per scene, for the CUDA-graph runner.

A view is the reference of one item and a source of several others (DTU's 1 + 6 setting uses
every image about seven times), and in eval mode an image's ASPFNet maps depend on that image
alone. :class:`FeaturePool` keeps the maps of the views still to come in one preallocated
device tensor per level, and the runner (:class:`aramvs.pipeline._infer_graph.GraphedNetwork`)
replays two graphs instead of one: the feature network on one image, written into its slot,
for each view of an item the pool does not hold, then the rest of the network on the item's
slots gathered. A graph reads and writes fixed addresses, which a pool of slots gives; which
view holds which slot is :class:`aramvs.pipeline._infer_features.FeatureSlots`'s
(Belady's rule over the known order of the items).

The feature network then runs on one image at a time: a view's maps are the same numbers
whichever views were held, eager or replayed. They are not the same numbers as the maps of
seven images in one batch at 16 bits (other convolution kernels), as with the eager cache.
"""
from __future__ import annotations

from typing import Sequence

import torch

from aramvs.pipeline._infer_features import FeatureSlots

# the pool takes at most this share of the device memory free when it is made (the pass
# itself needs the rest)
POOL_FREE_SHARE = 0.5


class FeaturePool:
    """The feature maps of a run's views in fixed device tensors ([slots, ...] per level).

    Args:
        extract: the model's ``extract_features`` (``[1, 3, H, W] -> list of [1, C_k, h_k, w_k]``).
        schedule: the view ids of each item of the run, in the order of the steps.
        budget_bytes: the most device memory the pool may take.

    The pool is made by :meth:`make` at the first view (the maps' sizes are known once one
    image's are computed), for that call's image size; :attr:`disabled` says why it was not
    (too small a budget to hold more than one item's views), and the runner then runs the
    plain network. :meth:`plan`, called before the first view with the maps' predicted size,
    lets :meth:`images_needed` answer from the first read on.
    """

    def __init__(self, extract, schedule: Sequence[Sequence[int]], budget_bytes: int):
        if budget_bytes < 0:
            raise ValueError(f"budget_bytes must be >= 0, got {budget_bytes}")
        self.extract = extract
        self.schedule = [list(v) for v in schedule]
        self.budget_bytes = int(budget_bytes)
        self.maps: list[torch.Tensor] | None = None  # per level [slots, *physical shape]
        self._perms: list[tuple[int, ...]] = []
        self.slots: FeatureSlots | None = None
        self.image_shape: tuple[int, ...] | None = None
        self.disabled: str | None = None
        self._distinct = FeatureSlots.distinct_views(self.schedule)
        # per step, the positions of the images the pool's path reads (set once it is planned or made)
        self._needed: list[tuple[int, ...]] | None = None
        self._planned: tuple | None = None  # (image shape, slots) of plan()
        self.replanned = False  # make() found other maps or less memory than plan() assumed

    @property
    def nbytes(self) -> int:
        """Device bytes the pool holds."""
        return sum(m.numel() * m.element_size() for m in self.maps or ())

    def serves(self, images: torch.Tensor, views: int | None = None) -> bool:
        """Whether the pool takes an item of ``images`` [1, N, 3, H, W] (its first item's size,
        or any while it is not made yet): not where the run uses no more views than one item
        has (nothing would be reused). ``views``: the item's N where ``images`` holds only the
        images read."""
        return self._serves(images.shape[1] if views is None else views, tuple(images.shape[2:]))

    def _serves(self, views: int, image_shape: tuple[int, ...]) -> bool:
        if self.disabled is not None or self._distinct <= views:
            return False
        return self.image_shape is None or image_shape == self.image_shape

    def images_needed(self, step: int) -> tuple[int, ...] | None:
        """The positions of item ``step``'s images that its pass through the pool reads (the
        reference, and the views whose maps it computes): the reading threads need not stack
        the others. None while the pool is neither planned (:meth:`plan`) nor made, or where
        it could not be: every image is read. Safe to call from any thread; where :meth:`make`
        plans again (:attr:`replanned`), an item read by the plan before may lack images,
        which :meth:`reads_enough` tells."""
        needed = self._needed
        if needed is None or self.disabled is not None or not 0 <= step < len(needed):
            return None
        return needed[step]

    def reads_enough(self, step: int, images_shape: tuple[int, ...], images_read: tuple[int, ...] | None) -> bool:
        """Whether item ``step``, of images of ``images_shape`` (N, 3, H, W) with only the
        positions ``images_read`` read (None: all), holds every image its pass reads: through
        the pool its reference and new views (:meth:`images_needed`), else (another size, the
        pool disabled) all of them."""
        if images_read is None:
            return True
        need = self.images_needed(step) if self._serves(images_shape[0], tuple(images_shape[1:])) else None
        return need is not None and set(need) <= set(images_read)

    def plan(self, image_shape: tuple[int, ...], per_image: int, views: int) -> bool:
        """Plan the pool before its first maps exist, so that the reading threads stack only
        the images each pass reads from the first items on (the first view's reads ahead
        then copy and pin one or two images an item instead of all of them).

        Args:
            image_shape: the network's input image (3, H, W).
            per_image: the bytes of one image's maps, as predicted (the model's
                ``feature_shapes`` at the autocast dtype).
            views: the most views an item has.

        Returns:
            Whether it was planned (False: the budget holds no more than one item's views;
            :meth:`make` then decides). :meth:`make` keeps the plan where the first maps give
            the pool as many slots (the images to read follow from the slots and the
            schedule alone), and plans again otherwise (:attr:`replanned`).
        """
        if self.maps is not None or self.disabled is not None or per_image <= 0:
            return False
        slots = self._budget_slots(per_image)
        if slots < views + 1 or self._distinct <= views:
            return False
        self._set_slots(FeatureSlots(self.schedule, slots))
        self._planned = (tuple(image_shape), slots)
        return True

    def _budget_slots(self, per_image: int) -> int:
        """The slots the budget allows for maps of ``per_image`` bytes (no more than the run's views)."""
        return min(self._distinct, self.budget_bytes // per_image)

    def _set_slots(self, policy: FeatureSlots) -> None:
        # the plan first: a reading thread may ask images_needed meanwhile
        self._needed = [tuple(sorted({0, *new})) for new in policy.new_positions()]
        self.slots = policy

    def store(self, maps: list[torch.Tensor], slot: torch.Tensor) -> None:
        """Write one image's maps (``[1, C_k, h_k, w_k]`` each) into slot ``slot`` ([1] int64,
        on the device)."""
        for pool, m, perm in zip(self.maps, maps, self._perms):
            pool.index_copy_(0, slot, m.permute(perm))

    def gather(self, idx: torch.Tensor) -> list[torch.Tensor]:
        """The maps of slots ``idx`` ([N] int64, on the device) stacked, as the network takes
        them ([N, C_k, h_k, w_k], in the feature network's memory layout)."""
        return [pool.index_select(0, idx).permute(_inverse(perm)) for pool, perm in zip(self.maps, self._perms)]

    def make(self, first: list[torch.Tensor], images: torch.Tensor, device: torch.device,
             views: int | None = None) -> bool:
        """Size and allocate the pool from one image's maps ``first`` (of the item's
        ``images`` [1, N, 3, H, W]; ``views``: its N where they are only the images read);
        False (and :attr:`disabled` set) if it could hold no more than one item's views. A
        :meth:`plan` made for this image size and as many slots is kept (its
        :meth:`images_needed` are the pool's); else the slots are planned again here
        (:attr:`replanned`)."""
        self.image_shape = tuple(images.shape[2:])
        n = images.shape[1] if views is None else views
        per_image = sum(m.numel() * m.element_size() for m in first)
        slots = self._budget_slots(per_image)
        if device.type == "cuda":
            slots = min(slots, int(POOL_FREE_SHARE * torch.cuda.mem_get_info(device)[0]) // per_image)
        planned = self._planned
        if planned is not None and planned != (self.image_shape, slots):
            self.replanned = True
        if slots < n + 1:
            self.disabled = (f"a feature pool of {self.budget_bytes >> 20} MiB holds {slots} views' maps "
                             f"({per_image / 2**20:.1f} MiB each), not more than one item's {n}")
            self.slots = self._needed = None  # a plan made before is void
            return False
        if planned is None or self.replanned:
            self._set_slots(FeatureSlots(self.schedule, slots))
        self._perms = [_physical(m) for m in first]
        self.maps = [torch.empty((slots,) + tuple(m.permute(p).shape[1:]), dtype=m.dtype, device=m.device)
                     for m, p in zip(first, self._perms)]
        return True


def _physical(m: torch.Tensor) -> tuple[int, ...]:
    """The permutation of ``m`` ([1, C, h, w]) that is contiguous: channels-last maps are
    held as [h, w, C] rows (so gathering them keeps the layout), others as they are."""
    if m.dim() == 4 and m.shape[1] > 1 and m.permute(0, 2, 3, 1).is_contiguous():
        return (0, 2, 3, 1)
    return tuple(range(m.dim()))


def _inverse(perm: tuple[int, ...]) -> tuple[int, ...]:
    inv = [0] * len(perm)
    for i, p in enumerate(perm):
        inv[p] = i
    return tuple(inv)
