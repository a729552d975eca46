"""The planner refuses what would give a plausible-looking plan from nonsense: a non-finite rollout (the
probe: NaN in ``predictor.pos_embedding`` gave finite actions with cost NaN), fractional budgets, and
inputs of the wrong shape (raw torch index errors before)."""

from __future__ import annotations

import pytest
import torch

from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.planners import CEM_BUDGETS, LatentCEMPlanner


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return LeWorldModel(world_model_config("smoke")).eval()


def _planner(model, **kw):
    return LatentCEMPlanner.from_world_model(model, **{**CEM_BUDGETS["smoke"].as_kwargs(), **kw}, seed=0)


def test_a_nan_predictor_weight_is_refused_not_planned(model):
    import copy

    broken = copy.deepcopy(model)
    with torch.no_grad():
        broken.state_dict()["predictor.module.transformer.pos_embedding"][..., 0] = float("nan")
    z, g = torch.randn(3, 32), torch.randn(3, 32)
    mean, _, cost = _planner(model).plan(z, g)  # the intact model plans
    assert torch.isfinite(mean).all() and torch.isfinite(cost).all()
    with pytest.raises(ValueError, match=r"planning cost is NaN / inf for env\(s\) \[0, 1, 2\] of 3"):
        _planner(broken).plan(z, g)


@pytest.mark.parametrize("name", ["planning_horizon", "num_candidates", "optim_steps", "top_k", "replan_every"])
def test_fractional_budgets_are_refused_not_truncated(model, name):
    with pytest.raises(TypeError, match=rf"{name} must be an integer, got 2.5"):
        _planner(model, **{name: 2.5})


@pytest.mark.parametrize("goal_shape, match", [
    ((3, 31), r"goal must be \[B, D\] = \[3, 32\]"),
    ((2, 32), r"goal must be \[B, D\] = \[3, 32\]"),
    ((3, 1, 32), r"goal must be \[B, D\]"),
])
def test_a_goal_of_the_wrong_shape_is_named(model, goal_shape, match):
    with pytest.raises(ValueError, match=match):
        _planner(model).plan(torch.randn(3, 32), torch.randn(*goal_shape))


def test_a_warm_start_of_the_wrong_shape_is_named(model):
    with pytest.raises(ValueError, match=r"init_mean must be \[B, H, A\] = \[3, 5, 10\], got \(3, 4, 10\)"):
        _planner(model).plan(torch.randn(3, 32), torch.randn(3, 32), init_mean=torch.zeros(3, 4, 10))
