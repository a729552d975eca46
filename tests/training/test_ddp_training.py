"""A DDP smoke run: 2 gloo CPU processes, all-reduced statistic and gradients keep the ranks in sync."""

import math
from pathlib import Path

import torch

from tests.ranks import run_ranks

WORKER = Path(__file__).with_name("_ddp_train_worker.py")


def test_two_process_training_steps_stay_in_sync(tmp_path):
    run_ranks(WORKER, [[r, 2, tmp_path / "init", tmp_path / f"r{r}.pt"] for r in range(2)], timeout=180)
    r0, r1 = (torch.load(tmp_path / f"r{r}.pt", weights_only=True) for r in range(2))
    # Different data on each rank, yet identical parameters after 3 steps: gradients were averaged.
    assert torch.equal(r0["params"], r1["params"])  # both ranks apply the same all-reduced gradients: bit-equal
    assert math.isfinite(r0["loss"]) and math.isfinite(r1["loss"])
    assert float(r0["alpha"].abs().max()) > 0  # the target logits trained (and stayed in sync)
    # And training did change them from the common initialisation.
    torch.manual_seed(0)
    from aniso_rl.training import make_lewm_loss, make_world_model

    init = make_lewm_loss(make_world_model("smoke", action_dim=2, frameskip=5), kappa=2.0, num_directions=32)
    flat0 = torch.cat([p.detach().reshape(-1) for p in init.parameters()])
    assert not torch.equal(flat0, r0["params"])
