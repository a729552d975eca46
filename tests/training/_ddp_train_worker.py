"""Worker of test_ddp_training.py: two gloo ranks run Trainer steps on different half-batches."""

import sys

import torch
import torch.distributed as dist
from tensordict import TensorDict

from aniso_rl.training import Trainer, make_lewm_loss, make_optimization, make_world_model


def main(rank: int, world: int, init_file: str, out_file: str) -> None:
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
    torch.manual_seed(0)  # identical initial parameters on every rank
    model = make_world_model("smoke", action_dim=2, frameskip=5)
    loss = make_lewm_loss(model, kappa=2.0, num_directions=32, process_group="world")
    opt, sched = make_optimization(loss, total_steps=3, lr=1e-3)
    gen = torch.Generator().manual_seed(100 + rank)  # each rank sees different data

    def sample():
        return TensorDict({"pixels": torch.randn(8, 4, 3, 32, 32, generator=gen),
                           "action": torch.randn(8, 4, 10, generator=gen)}, [8, 4])

    trainer = Trainer(loss, opt, sample, 3, scheduler=sched, process_group=None if world == 1 else dist.group.WORLD,
                      progress=False)
    metrics = trainer.train()
    flat = torch.cat([p.detach().reshape(-1) for p in loss.parameters()])
    torch.save({"params": flat, "loss": metrics["loss_total"], "alpha": loss.regularizer.target.alpha.detach()}, out_file)
    # Both ranks reach teardown before either leaves: a gloo rank that destroys its group while its peer is
    # still writing its result can leave the peer waiting in its own destroy (seen once under a full CI run).
    dist.barrier()
    dist.destroy_process_group()


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4])
