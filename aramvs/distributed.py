"""torchrun integration: process group set-up, ranks and devices (PyTorch's own engine).

Under ``torchrun`` (WORLD_SIZE > 1) the group uses NCCL on GPUs and gloo on CPUs; each
process takes the GPU of its LOCAL_RANK. Without torchrun everything is a no-op with
rank 0 of 1. Used by the training loop and the pipelines alike (it sits below both).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

from aramvs.devices import resolve_device


@dataclass(frozen=True)
class DistInfo:
    rank: int
    world_size: int
    local_rank: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1


def setup(device: str = "auto") -> DistInfo:
    """Initialise the process group when launched by torchrun; pick this process's device."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    dev = resolve_device(device, local)
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
    if world > 1 and not dist.is_initialized():
        # ranks can wait long at a barrier when their shares of work differ (resumed
        # inference); the runtime configuration's dist_timeout_min (ARAMVS_DIST_TIMEOUT_MIN,
        # default 120) sets the collective timeout
        from datetime import timedelta

        from aramvs.runtime import runtime

        minutes = runtime().dist_timeout_min
        dist.init_process_group(backend="nccl" if dev.type == "cuda" else "gloo", timeout=timedelta(minutes=minutes))
    return DistInfo(rank, world, local, dev)


def barrier(info: DistInfo) -> None:
    if info.enabled:
        dist.barrier()


def all_reduce_mean(t: torch.Tensor, info: DistInfo) -> torch.Tensor:
    if not info.enabled:
        return t
    t = t.detach().clone()
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return t / info.world_size


def broadcast_flag(flag: bool, info: DistInfo) -> bool:
    """True on every rank if any rank says True (e.g. a signal arrived on one of them)."""
    if not info.enabled:
        return flag
    t = torch.tensor([1.0 if flag else 0.0], device=info.device if info.device.type == "cuda" else "cpu")
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item() > 0)


def params_in_sync(module: torch.nn.Module, info: DistInfo) -> bool:
    """Whether every rank holds the same parameters (a float64 checksum per rank, gathered)."""
    if not info.enabled:
        return True
    dev = info.device if info.device.type == "cuda" else torch.device("cpu")
    with torch.no_grad():
        s = torch.zeros(2, dtype=torch.float64, device=dev)
        for p in module.parameters():
            q = p.detach().to(dev, torch.float64)
            s[0] += q.sum()
            s[1] += (q * q).sum()
    got = [torch.zeros_like(s) for _ in range(info.world_size)]
    dist.all_gather(got, s)
    return all(bool(torch.equal(g, got[0])) for g in got)


def gather_records(records: list, info: DistInfo) -> list:
    """Every rank's list of records, concatenated (on every rank); a barrier as well."""
    if not info.enabled:
        return records
    out = [None] * info.world_size
    dist.all_gather_object(out, records)
    return [r for part in out for r in part]


def teardown(info: DistInfo) -> None:
    """Leave the process group together: a barrier first, so that no rank destroys its
    group (closing its gloo pairs) while another still has work in flight on them; a rank
    that exits early can make a slower peer's gloo thread abort the process at exit
    ("terminate called without an active exception", seen under load in CI).

    The barrier alone still let that happen under load (CI, 2026-12-21): a rank can leave a
    gloo barrier while the last message of its peer's barrier is still on the wire. So each
    rank also marks itself done in the rendezvous store (TCP, not the gloo pairs) and waits
    for every other rank's mark: once all marks are there, no gloo operation is in flight
    on any rank, and the groups are destroyed with idle pairs."""
    if info.enabled and dist.is_initialized():
        dist.barrier()
        store = getattr(dist.distributed_c10d, "_get_default_store", lambda: None)()
        if store is not None:
            store.set(f"aramvs/teardown/{info.rank}", "1")
            store.wait([f"aramvs/teardown/{r}" for r in range(info.world_size)])
        dist.destroy_process_group()
