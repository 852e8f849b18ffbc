"""Process set-up for single-process and DDP training (``torchrun`` sets the environment).

``WORLD_SIZE`` / ``RANK`` / ``LOCAL_RANK`` come from the launcher; without them the run is one
process. The process group uses NCCL on CUDA and Gloo on the CPU; rank 0 writes every file.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

__all__ = ["ProcessInfo", "resolve_device", "setup_processes", "wrap_ddp", "barrier"]


@dataclass(frozen=True)
class ProcessInfo:
    """This process's place in the run: ``world`` processes, global ``rank``, ``local_rank`` on its
    node, its ``device``; ``is_main`` for rank 0 (the one that writes files)."""

    world: int
    rank: int
    local_rank: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """``"auto"`` -> ``cuda:<local_rank>`` when CUDA is available else the CPU; any other name as
    given (an error when it names CUDA on a machine without it)."""
    if name == "auto":
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError(f"train.device={name} but CUDA is not available; use train.device=cpu or auto")
    return dev


def setup_processes(device_name: str) -> ProcessInfo:
    """Read the launcher's environment, pick the device and join the process group when ``world > 1``."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = resolve_device(device_name, local_rank)
    if world > 1 and not dist.is_initialized():
        if device.type == "cuda":
            torch.cuda.set_device(device)
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return ProcessInfo(world, rank, local_rank, device)


def wrap_ddp(module: torch.nn.Module, proc: ProcessInfo) -> torch.nn.Module:
    """``module`` itself for one process, else a ``DistributedDataParallel`` around it."""
    if proc.world == 1:
        return module
    from torch.nn.parallel import DistributedDataParallel as DDP

    return DDP(module, device_ids=[proc.device.index] if proc.device.type == "cuda" else None)


def barrier(proc: ProcessInfo) -> None:
    """Wait for every process (no-op for one process)."""
    if proc.world > 1:
        dist.barrier()
