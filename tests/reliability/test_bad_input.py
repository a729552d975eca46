"""Bad input to the planner, the losses and the trainer: a clear error, never a NaN or a plausible lie."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.objectives import LambdaReg, LambdaRegLoss, LeWMLoss, SIGReg
from aniso_rl.planners import LatentCEMPlanner
from aniso_rl.training import make_regularizer

CEM = {"planning_horizon": 5, "optim_steps": 3, "num_candidates": 16, "top_k": 4}  # a small planner budget


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return LeWorldModel(world_model_config("smoke")).eval()


def _frames(n=2):
    return TensorDict({"pixels": torch.randn(n, 3, 32, 32), ("goal", "pixels"): torch.randn(n, 3, 32, 32)}, [n])


def test_planner_refuses_nan_pixels(model):
    planner = LatentCEMPlanner.from_world_model(model, **CEM, seed=0)
    assert torch.isfinite(planner(_frames())["action"]).all()
    for key in ["pixels", ("goal", "pixels")]:
        td = _frames()
        td[key][1, 0, 3, 3] = float("nan")
        with pytest.raises(ValueError, match="NaN / inf"):
            planner(td)


@pytest.mark.parametrize("bad", [float("nan"), 0.0, -1.0, float("inf")])
def test_planner_refuses_bad_init_std(model, bad):
    with pytest.raises(ValueError, match="init_std"):
        LatentCEMPlanner.from_world_model(model, **CEM, init_std=bad)


@pytest.mark.parametrize("kappa", [np.float32(2.0), np.float64(2.0), torch.tensor(2.0), 2, 2.0])
def test_kappa_accepts_real_scalars(kappa):
    assert LambdaReg(8, kappa).kappa == 2.0
    assert make_regularizer(kappa, 8).kappa == 2.0


@pytest.mark.parametrize("kappa, error", [(0.5, ValueError), (float("nan"), ValueError), (True, TypeError),
                                          ("2", TypeError), (torch.ones(2), TypeError)])
def test_kappa_rejects_non_numbers_and_out_of_range(kappa, error):
    with pytest.raises(error, match="kappa"):
        LambdaReg(8, kappa)


@pytest.mark.parametrize("coeff", [-1.0, float("nan"), float("inf")])
def test_negative_or_non_finite_coeff_is_refused(model, coeff):
    with pytest.raises(ValueError, match="coeff"):
        LambdaRegLoss(8, coeff=coeff)
    with pytest.raises(ValueError, match="coeff"):
        LeWMLoss(model, SIGReg(num_directions=8), coeff=coeff)


@pytest.mark.parametrize("t_max", [0.0, -3.0, float("nan")])
def test_sigreg_t_max_must_be_positive(t_max):
    with pytest.raises(ValueError, match="t_max"):
        SIGReg(t_max=t_max)


def test_lambdareg_loss_refuses_integer_embeddings():
    loss = LambdaRegLoss(4, num_directions=8)
    td = TensorDict({"embedding": torch.randint(0, 5, (8, 2, 4))}, [8, 2])
    with pytest.raises(TypeError, match="floating point"):
        loss(td)


def test_trainer_raises_on_a_non_finite_loss_and_does_not_save_it(tmp_path):
    from aniso_rl.training import Trainer, make_lewm_loss, make_optimization, make_world_model

    torch.manual_seed(0)
    loss = make_lewm_loss(make_world_model("smoke", action_dim=2, frameskip=5), kappa=1.0, num_directions=8)
    opt, sched = make_optimization(loss, total_steps=6, lr=1e-3)
    good = TensorDict({"pixels": torch.randn(4, 4, 3, 32, 32), "action": torch.randn(4, 4, 10)}, [4, 4])
    bad = good.clone()
    bad["action"][0, 0, 0] = float("inf")  # inf action -> inf prediction loss (the encoder stays finite)
    batches = iter([good, good, bad, good, good, good])
    trainer = Trainer(loss, opt, lambda: next(batches), 6, scheduler=sched, progress=False, log_every=3,
                      checkpoint_path=tmp_path / "checkpoint.pt", checkpoint_every=2)
    with pytest.raises(FloatingPointError, match="non-finite loss at step 3"):
        trainer.train()
    # the last checkpoint is the finite one of step 2
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["step"] == 2
