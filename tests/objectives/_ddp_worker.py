"""Worker of test_ddp.py: one gloo rank computing Lambda-Reg on its half of a shared batch.

Run as ``python _ddp_worker.py RANK WORLD_SIZE INIT_FILE OUT_FILE [mask]``; writes the statistic and the
(DDP-style averaged) gradients of a linear encoder and of the target logits to OUT_FILE. With ``mask``
each rank also passes its part of :func:`global_mask` (unequal valid counts per slice and per rank).
"""

import sys

import torch
import torch.distributed as dist

from aniso_rl.objectives import LambdaReg


def global_mask() -> torch.Tensor:
    """[T = 4, N = 64] validity of the global batch: rank 0 holds columns 0-31, rank 1 columns 32-63."""
    mask = torch.ones(4, 64, dtype=torch.bool)
    mask[1, 20:32] = False  # slice 1: 20 valid on rank 0, 32 on rank 1
    mask[2, 33:] = False  # slice 2: 32 on rank 0, 1 on rank 1 (too few alone, fine globally)
    mask[3, :31] = False  # slice 3: 1 on rank 0, 32 on rank 1
    return mask


def main(rank: int, world: int, init_file: str, out_file: str, masked: bool = False) -> None:
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(4, 64, 12, generator=gen, dtype=torch.float64)  # [T, N, D_in], the global batch
    enc = torch.nn.Linear(12, 8, bias=False).double()
    with torch.no_grad():
        enc.weight.copy_(torch.randn(8, 12, generator=gen, dtype=torch.float64) * 0.5)
    reg = LambdaReg(8, kappa=2.0, num_directions=128, process_group="world").double()
    with torch.no_grad():
        reg.target.alpha.copy_(torch.linspace(-0.3, 0.3, 8, dtype=torch.float64))
    local = x.chunk(world, dim=1)[rank]
    mask = global_mask().chunk(world, dim=1)[rank] if masked else None
    stat = reg(enc(local), step=5, mask=mask)
    stat.backward()
    # What DistributedDataParallel does with gradients: average over ranks.
    for p in (enc.weight, reg.target.alpha):
        dist.all_reduce(p.grad)
        p.grad /= world
    torch.save({"stat": stat.detach(), "enc_grad": enc.weight.grad, "alpha_grad": reg.target.alpha.grad}, out_file)
    # Both ranks reach teardown before either leaves: a gloo rank that destroys its group while its peer is
    # still writing its result can leave the peer waiting in its own destroy (seen once under a full CI run).
    dist.barrier()
    dist.destroy_process_group()


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4], masked=sys.argv[5:] == ["mask"])
