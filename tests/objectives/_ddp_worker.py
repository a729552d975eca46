"""Worker of test_ddp.py: one gloo rank computing Lambda-Reg on its half of a shared batch.

Run as ``python _ddp_worker.py RANK WORLD_SIZE INIT_FILE OUT_FILE``; writes the statistic and the
(DDP-style averaged) gradients of a linear encoder and of the target logits to OUT_FILE.
"""

import sys

import torch
import torch.distributed as dist

from aniso_rl.objectives import LambdaReg


def main(rank: int, world: int, init_file: str, out_file: str) -> None:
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
    stat = reg(enc(local), step=5)
    stat.backward()
    # What DistributedDataParallel does with gradients: average over ranks.
    for p in (enc.weight, reg.target.alpha):
        dist.all_reduce(p.grad)
        p.grad /= world
    torch.save({"stat": stat.detach(), "enc_grad": enc.weight.grad, "alpha_grad": reg.target.alpha.grad}, out_file)
    dist.destroy_process_group()


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4])
