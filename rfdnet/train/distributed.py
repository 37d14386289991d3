"""Distributed data parallel from the same command: `torchrun --nproc_per_node G -m rfdnet.cli train ...`.

torchrun (or any launcher) sets RANK, WORLD_SIZE and LOCAL_RANK (and MASTER_ADDR / MASTER_PORT);
without them the run is one process. gloo on CPU, nccl on CUDA. Only rank 0 writes files.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist

from rfdnet.errors import InputError


@dataclass(frozen=True)
class DistContext:
    """Where this process stands in the job; world_size 1 is a plain single-process run."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def context_from_env() -> DistContext:
    """Read RANK / WORLD_SIZE / LOCAL_RANK; absent means a single process."""
    try:
        world_size = int(os.environ.get("WORLD_SIZE", "1"))
        rank = int(os.environ.get("RANK", "0"))
        local_rank = int(os.environ.get("LOCAL_RANK", str(rank)))
    except ValueError:
        raise InputError("RANK, WORLD_SIZE and LOCAL_RANK must be integers") from None
    if world_size < 1 or not 0 <= rank < world_size:
        raise InputError(f"RANK {rank} is outside WORLD_SIZE {world_size}")
    return DistContext(rank=rank, world_size=world_size, local_rank=local_rank)


def resolve_device(name: str | None, ctx: DistContext) -> torch.device:
    """`cpu`, `cuda` or None (CUDA when there is one); CUDA ranks take GPU LOCAL_RANK."""
    if name is None:
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cpu":
        return torch.device("cpu")
    if name != "cuda":
        raise InputError(f"unknown device {name!r}; choose cpu or cuda")
    if not torch.cuda.is_available():
        raise InputError("--device cuda: CUDA is not available on this machine (torch sees no GPU)")
    if ctx.local_rank >= torch.cuda.device_count():
        raise InputError(f"LOCAL_RANK {ctx.local_rank} but only {torch.cuda.device_count()} GPUs")
    return torch.device("cuda", ctx.local_rank)


def init_process_group(ctx: DistContext, device: torch.device) -> bool:
    """Join the job's process group (env:// rendezvous) unless there is one or the run is one process.

    Returns whether this call created the group, i.e. whether its caller should destroy it.
    """
    if not ctx.is_distributed or dist.is_initialized():
        return False
    if device.type == "cuda":
        torch.cuda.set_device(device)
    backend = "nccl" if device.type == "cuda" else "gloo"
    dist.init_process_group(backend=backend, rank=ctx.rank, world_size=ctx.world_size)
    return True


def destroy_process_group() -> None:
    if dist.is_initialized():
        dist.destroy_process_group()


def barrier(ctx: DistContext) -> None:
    if ctx.is_distributed:
        dist.barrier()


def all_reduce_sum(values: torch.Tensor, ctx: DistContext) -> torch.Tensor:
    """Sum a tensor over ranks (a copy; the input is left as it was)."""
    total = values.clone()
    if ctx.is_distributed:
        dist.all_reduce(total, op=dist.ReduceOp.SUM)
    return total


def gather_to_main(obj: Any, ctx: DistContext) -> list[Any] | None:
    """Each rank's picklable `obj`, in rank order, on rank 0; None on the other ranks."""
    if not ctx.is_distributed:
        return [obj]
    gathered: list[Any] | None = [None] * ctx.world_size if ctx.is_main else None
    dist.gather_object(obj, gathered, dst=0)
    return gathered


def broadcast_from_main(obj: Any, ctx: DistContext) -> Any:
    """Rank 0's picklable `obj` on every rank."""
    if not ctx.is_distributed:
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=0)
    return box[0]
