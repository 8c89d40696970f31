"""``scl train`` under ``torchrun``: the process group and the rank's part of each batch.

``torchrun --nproc_per_node N -m scl.cli train dependency ...`` starts N processes with
``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK`` and ``MASTER_ADDR``/``MASTER_PORT`` set;
:func:`distributed_context` joins them into one process group (gloo on CPU, nccl on CUDA). Each
process then takes a contiguous part of every global batch (:meth:`DistributedContext.part`) and
the model is wrapped in :class:`torch.nn.parallel.DistributedDataParallel`, which averages the
gradients over the processes; only rank 0 writes checkpoints, weights and logs.

Without ``WORLD_SIZE`` (or with 1) nothing of this runs: an ordinary single process.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DistributedContext:
    """Where this process stands in a ``torchrun`` job (rank 0 of 1 when there is none)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    backend: str | None = None
    """``gloo`` or ``nccl`` when a process group was joined."""

    @property
    def is_main(self) -> bool:
        """Whether this process writes checkpoints, weights and logs (rank 0)."""
        return self.rank == 0

    @property
    def is_distributed(self) -> bool:
        return self.world_size > 1

    def part(self, count: int) -> np.ndarray:
        """This rank's positions among ``count`` samples of a global batch: contiguous, sizes
        differing by at most one (ranks past the end of a short last batch get none)."""
        return np.array_split(np.arange(count), self.world_size)[self.rank]

    def barrier(self) -> None:
        if self.is_distributed:
            import torch.distributed as dist

            dist.barrier()

    def sum(self, value: float) -> float:
        """``value`` summed over the processes (itself when there is one)."""
        if not self.is_distributed:
            return value
        import torch
        import torch.distributed as dist

        t = torch.tensor([value], dtype=torch.float64)
        dist.all_reduce(t)
        return float(t.item())


def distributed_context(device: str = "cpu") -> DistributedContext:
    """Join the ``torchrun`` process group of this process (once), or return the single-process
    context when ``WORLD_SIZE`` is unset or 1."""
    world = int(os.environ.get("WORLD_SIZE", "1") or 1)
    if world <= 1:
        return DistributedContext()
    import torch.distributed as dist

    backend = "nccl" if str(device).startswith("cuda") else "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend)
    return DistributedContext(
        dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")), backend
    )


def rank_device(device: str, context: DistributedContext) -> str:
    """``cuda`` becomes this process's own GPU (``cuda:LOCAL_RANK``) under ``torchrun``."""
    if context.is_distributed and device == "cuda":
        return f"cuda:{context.local_rank}"
    return device


def wrap(module, context: DistributedContext, device: str):
    """``module`` in :class:`~torch.nn.parallel.DistributedDataParallel` (itself when single)."""
    if not context.is_distributed:
        return module
    from torch.nn.parallel import DistributedDataParallel

    if str(device).startswith("cuda"):
        index = int(str(device).split(":")[1]) if ":" in str(device) else context.local_rank
        return DistributedDataParallel(module, device_ids=[index])
    return DistributedDataParallel(module)
