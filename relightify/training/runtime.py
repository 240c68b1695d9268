"""Where training runs: one process, or one of ``torchrun``'s data-parallel processes.

``torchrun --nproc_per_node N -m relightify.train ...`` sets RANK, WORLD_SIZE, LOCAL_RANK and
the rendezvous variables; ``Runtime.start`` then joins the process group (NCCL on GPUs, gloo on
CPU) and ``wrap`` puts modules in ``DistributedDataParallel``, which averages gradients over
the processes in ``backward``. Each process takes its own slice of every global batch.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn

__all__ = ["Runtime"]


@dataclass
class Runtime:
    rank: int
    world_size: int
    local_rank: int
    device: torch.device
    amp_dtype: torch.dtype | None
    """bf16 autocast on CUDA (no loss scaling needed, unlike fp16), None for fp32."""

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @classmethod
    def start(cls, device: str = "auto", precision: str = "auto", threads: int | None = None):
        """Read torchrun's environment (or none: a single process), pick the device and
        precision, set torch's CPU threads, and join the process group when there are peers."""
        world = int(os.environ.get("WORLD_SIZE", "1"))
        rank = int(os.environ.get("RANK", "0"))
        local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        local_world = int(os.environ.get("LOCAL_WORLD_SIZE", str(world)))
        use_cuda = torch.cuda.is_available() if device == "auto" else device == "cuda"
        if use_cuda and not torch.cuda.is_available():
            raise ValueError("--device cuda: CUDA is not available")
        dev = torch.device(f"cuda:{local_rank}" if use_cuda else "cpu")
        if use_cuda:
            torch.cuda.set_device(dev)
        if threads is not None:
            torch.set_num_threads(threads)
        elif not use_cuda and local_world > 1:
            torch.set_num_threads(max(1, (os.cpu_count() or 1) // local_world))
        if precision == "auto":
            precision = "bf16" if use_cuda and torch.cuda.is_bf16_supported() else "fp32"
        if precision == "bf16" and not use_cuda:
            raise ValueError("--precision bf16 is for CUDA; use fp32 on CPU")
        amp = torch.bfloat16 if precision == "bf16" else None
        if world > 1 and not dist.is_initialized():
            dist.init_process_group("nccl" if use_cuda else "gloo")
        return cls(rank, world, local_rank, dev, amp)

    def stop(self) -> None:
        if self.distributed and dist.is_initialized():
            dist.destroy_process_group()

    def autocast(self):
        if self.amp_dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=self.amp_dtype)

    def wrap(self, module: nn.Module) -> nn.Module:
        """DistributedDataParallel around ``module`` when there are peers, else ``module``."""
        if not self.distributed:
            return module
        from torch.nn.parallel import DistributedDataParallel

        ids = [self.device.index] if self.device.type == "cuda" else None
        return DistributedDataParallel(module, device_ids=ids)

    def local_slice(self, global_batch: int) -> slice:
        """This process's part of a global batch (which must split evenly)."""
        if global_batch % self.world_size:
            raise ValueError(
                f"batch size {global_batch} does not split over {self.world_size} processes"
            )
        b = global_batch // self.world_size
        return slice(self.rank * b, (self.rank + 1) * b)

    def mean(self, values: torch.Tensor) -> torch.Tensor:
        """The mean over processes of a (K,) tensor of per-process means (equal batches)."""
        if not self.distributed:
            return values
        v = values.detach().to(self.device, torch.float32).clone()
        dist.all_reduce(v)
        return v.cpu() / self.world_size

    def barrier(self) -> None:
        if self.distributed:
            dist.barrier()
