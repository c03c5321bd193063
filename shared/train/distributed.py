"""Running unchanged under ``torchrun``: ranks from the environment, DDP with NCCL or gloo.

``torchrun --nproc-per-node N fsnet-train ...`` (and multi-node ``--nnodes``) sets RANK,
WORLD_SIZE and LOCAL_RANK; without them the process is rank 0 of 1 and nothing is initialised.
Gradients travel over torch.distributed, never over zenoh. Each rank trains on its own share
of the frames (:meth:`DistInfo.owns`), and only rank 0 writes checkpoints, logs and
announcements.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class DistInfo:
    rank: int
    world_size: int
    local_rank: int
    device: torch.device
    backend: str | None

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def is_distributed(self) -> bool:
        return self.world_size > 1

    def owns(self, index: int) -> bool:
        """Whether this rank trains on item ``index`` of a stream (round-robin shares)."""
        return index % self.world_size == self.rank


def pick_device(requested: str, local_rank: int = 0) -> torch.device:
    """``auto`` means CUDA (this rank's GPU) when available, else the CPU."""
    if requested == "auto":
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    device = torch.device(requested)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {requested!r} requested but CUDA is not available")
    return device


def init_distributed(requested_device: str = "auto") -> DistInfo:
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = pick_device(requested_device, local_rank)
    backend = None
    if world_size > 1:
        backend = "nccl" if device.type == "cuda" else "gloo"
        if device.type == "cuda":
            torch.cuda.set_device(device)
        if not dist.is_initialized():
            dist.init_process_group(backend=backend)
    return DistInfo(rank=rank, world_size=world_size, local_rank=local_rank, device=device, backend=backend)


def shutdown_distributed() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()
