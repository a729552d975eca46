"""One-process contracts of the DDP helpers (the two-rank behaviour: tests/reliability/test_ddp_recipe.py)."""

import torch
from torch import nn

from aniso_rl.training import GlobalBatchNorm1d, make_lewm_loss, make_optimization, make_world_model
from aniso_rl.training.distributed import convert_global_batchnorm, setup_distributed


def test_conversion_keeps_the_parameters_an_optimizer_already_holds():
    torch.manual_seed(0)
    loss = make_lewm_loss(make_world_model("smoke", action_dim=2, frameskip=5), kappa=2.0, num_directions=8)
    opt, _ = make_optimization(loss, total_steps=2)
    held = {id(p) for g in opt.param_groups for p in g["params"]}
    before = dict(loss.state_dict())
    convert_global_batchnorm(loss)
    bns = [m for m in loss.modules() if isinstance(m, nn.BatchNorm1d)]
    assert bns and all(type(m) is GlobalBatchNorm1d for m in bns)
    # Every parameter is still the optimizer's object (copies would leave BatchNorm's affine frozen).
    assert {id(p) for p in loss.parameters()} <= held
    after = loss.state_dict()
    assert before.keys() == after.keys() and all(torch.equal(before[k], after[k]) for k in before)


def test_global_batchnorm_without_a_process_group_is_batchnorm():
    torch.manual_seed(0)
    ref, glob = nn.BatchNorm1d(6), GlobalBatchNorm1d(6)
    x = torch.randn(10, 6) * 3 + 1
    assert torch.equal(ref(x), glob(x))
    assert torch.equal(ref.running_mean, glob.running_mean) and torch.equal(ref.running_var, glob.running_var)


def test_one_process_context():
    ctx = setup_distributed("cpu")
    assert (ctx.rank, ctx.world, ctx.process_group, ctx.is_main) == (0, 1, None, True)
    ctx.barrier()  # no-op without a group
