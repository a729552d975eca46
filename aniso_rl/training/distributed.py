"""Multi-process training: process-group setup from torchrun's environment, DDP with synchronised BatchNorm.

The objective of a ``W``-process run is the single-process objective on the union of the ranks' batches
(equal shards of ``B / W`` clips):

* gradients are averaged by :class:`torch.nn.parallel.DistributedDataParallel` (which also broadcasts
  rank 0's initial parameters and buffers, so every rank starts from the same weights);
* the SIGReg / Lambda-Reg statistic is computed from the all-reduced characteristic function with the
  same seeded directions on every rank (``process_group`` of the regulariser);
* LeWM's projector BatchNorm normalises with the statistics of the *global* batch
  (:class:`GlobalBatchNorm1d`): torch's ``SyncBatchNorm`` does this on GPUs only (it raises on CPU
  tensors in torch 2.13), so CPU (gloo) runs would otherwise normalise each shard by its own statistics.

The reference LeWM code trains with per-device BatchNorm and per-device SIGReg statistics; here a
``torchrun --nproc_per_node 2`` run matches a one-process run of the same global batch to float
tolerance (``tests/reliability/test_ddp_recipe.py``).
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import Tensor, nn

from ..objectives.functional import all_reduce_sum  # autograd all-reduce: backward sums the gradients

__all__ = ["DistributedContext", "setup_distributed", "die_with_launcher", "GlobalBatchNorm1d",
           "convert_global_batchnorm", "wrap_distributed"]


@dataclass(frozen=True)
class DistributedContext:
    """Where this process runs: ``rank`` of ``world`` processes, its ``device``, the ``process_group``."""

    rank: int = 0
    world: int = 1
    device: torch.device = torch.device("cpu")
    process_group: object | None = None

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def barrier(self) -> None:
        if self.process_group is not None:
            dist.barrier(group=self.process_group)

    def close(self) -> None:
        if self.process_group is not None and dist.is_initialized():
            dist.destroy_process_group()


def setup_distributed(device: str | torch.device = "cpu") -> DistributedContext:
    """Read torchrun's ``WORLD_SIZE`` / ``RANK`` / ``LOCAL_RANK`` and initialise the default group.

    One process (no torchrun): rank 0 of 1, no process group. CUDA ranks use ``cuda:LOCAL_RANK`` and
    NCCL; CPU ranks use gloo. A rank started by torchrun dies with it (:func:`die_with_launcher`).
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    dev = torch.device(device)
    if world == 1:
        return DistributedContext(0, 1, dev, None)
    if "TORCHELASTIC_RUN_ID" in os.environ:
        die_with_launcher()
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if dev.type == "cuda":
        dev = torch.device("cuda", local)
        torch.cuda.set_device(dev)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if dev.type == "cuda" else "gloo")
    return DistributedContext(rank, world, dev, dist.group.WORLD)


def die_with_launcher() -> bool:
    """Have the kernel SIGKILL this process when its parent (torchrun's agent) dies; returns whether it could.

    torchrun starts every rank in a session of its own, so ``kill -9`` of torchrun's process group leaves
    the ranks training on: a rerun then shares the run folder with them (duplicated ``metrics.csv`` rows).
    Linux only (``prctl(PR_SET_PDEATHSIG)``); elsewhere a no-op that returns False.
    """
    if not sys.platform.startswith("linux"):
        return False
    parent = os.getppid()
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) != 0:  # 1 = PR_SET_PDEATHSIG
        return False
    if os.getppid() != parent:  # the launcher died before the request took effect
        os._exit(1)
    return True


class GlobalBatchNorm1d(nn.BatchNorm1d):
    """``BatchNorm1d`` whose training statistics are those of the batch across all ranks of a group.

    Two all-reduces per call (global count and sum, then the sum of squared deviations from the global
    mean: the two-pass variance keeps float32 precision when |mean| >> std). Running statistics are
    updated from the global mean and unbiased global variance, so they are identical on every rank and
    equal to a one-process run on the union of the batches. Outside training, or without an initialised
    process group of more than one rank, it is plain ``BatchNorm1d``. Input ``[M, C]`` or ``[M, C, L]``.
    """

    def __init__(self, *args, process_group=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.process_group = process_group

    def _synchronised(self) -> bool:
        return (self.training and dist.is_available() and dist.is_initialized()
                and dist.get_world_size(self.process_group) > 1)

    def forward(self, x: Tensor) -> Tensor:
        if not self._synchronised():
            return super().forward(x)
        self._check_input_dim(x)
        dims = [0] + list(range(2, x.dim()))
        shape = [1, -1] + [1] * (x.dim() - 2)
        xf = x.float()
        local_n = torch.tensor([float(x.numel() // x.shape[1])], device=x.device)
        packed = all_reduce_sum(torch.cat([local_n, xf.sum(dims)]), self.process_group)
        n, mean = packed[0], packed[1:] / packed[0]
        sq = all_reduce_sum(((xf - mean.view(shape)) ** 2).sum(dims), self.process_group)
        var = sq / n
        y = (xf - mean.view(shape)) * torch.rsqrt(var.view(shape) + self.eps)
        if self.affine:
            y = y * self.weight.view(shape) + self.bias.view(shape)
        if self.track_running_stats:
            with torch.no_grad():
                self.num_batches_tracked.add_(1)
                m = self.momentum if self.momentum is not None else 1.0 / float(self.num_batches_tracked)
                self.running_mean.mul_(1 - m).add_(mean.detach(), alpha=m)
                self.running_var.mul_(1 - m).add_((var * n / (n - 1)).detach(), alpha=m)
        return y.to(x.dtype)


def convert_global_batchnorm(module: nn.Module, process_group=None) -> nn.Module:
    """Replace every ``BatchNorm1d`` of ``module`` by a :class:`GlobalBatchNorm1d` sharing its parameters and
    buffers."""
    for name, child in list(module.named_children()):
        if type(child) is nn.BatchNorm1d:
            new = GlobalBatchNorm1d(child.num_features, child.eps, child.momentum, child.affine,
                                    child.track_running_stats, process_group=process_group)
            # The same Parameter / buffer objects, not copies: an optimizer built before the conversion
            # must keep updating them (copies would silently freeze the BatchNorm affine parameters).
            for pname, param in child.named_parameters(recurse=False):
                setattr(new, pname, param)
            for bname, buf in child.named_buffers(recurse=False):
                setattr(new, bname, buf)
            new.train(child.training)
            setattr(module, name, new)
        else:
            convert_global_batchnorm(child, process_group)
    return module


def wrap_distributed(loss_module: nn.Module, process_group) -> nn.Module:
    """The module a multi-process ``Trainer`` calls: global BatchNorm, then ``DistributedDataParallel``.

    ``DistributedDataParallel`` broadcasts rank 0's parameters and buffers at construction (every rank
    starts from the same model whatever its seed) and averages gradients bucket by bucket while the
    backward runs. Its state_dict keys carry a ``module.`` prefix: checkpoint ``loss_module`` itself.
    """
    convert_global_batchnorm(loss_module, process_group)
    device = next(loss_module.parameters()).device
    device_ids = [device] if device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(loss_module, device_ids=device_ids, process_group=process_group)
