"""The evaluation's goal cost (``cost`` / ``cost_gamma``): LeWM's terminal cost by default, the cumulative one by name,
built into the planner, recorded in evaluation.json and replayed from it; bad values refused up front."""

from __future__ import annotations

import json

import pytest
import torch

from aniso_rl.eval import EvaluationConfig, evaluate_checkpoint, make_planner
from aniso_rl.goal_costs import CumulativeGoalCost, TerminalGoalCost, make_goal_cost
from aniso_rl.training import make_world_model

SMALL = {"num_candidates": 16, "top_k": 4, "optim_steps": 2}


def test_default_is_lewms_terminal_cost_and_cumulative_is_built_by_name():
    model = make_world_model("smoke", action_dim=2)
    assert type(make_planner(model, EvaluationConfig(cem=SMALL)).cost) is TerminalGoalCost
    planner = make_planner(model, EvaluationConfig(cem=SMALL, cost="cumulative", cost_gamma=0.5))
    assert type(planner.cost) is CumulativeGoalCost and planner.cost.gamma == 0.5


def test_the_cumulative_cost_changes_the_plan_the_terminal_cost_ignores_early_steps():
    """Plans of equal terminal latents but different paths: the terminal cost cannot tell them apart, the
    cumulative one ranks the path that reaches the goal early first."""
    goal = torch.zeros(1, 3)
    early = torch.zeros(1, 1, 4, 3)       # at the goal from the first step on
    late = torch.ones(1, 1, 4, 3)
    late[..., -1, :] = 0.0                 # only the last step at the goal
    both = torch.cat([late, early], 1)     # [B=1, N=2, H=4, D=3]
    assert torch.equal(TerminalGoalCost()(both, goal), torch.zeros(1, 2))
    assert make_goal_cost("cumulative")(both, goal).argmin(1).item() == 1


@pytest.mark.parametrize("kwargs, error, message", [
    ({"cost": "geodesic"}, ValueError, "unknown goal cost 'geodesic'"),
    ({"cost": "terminal", "cost_gamma": 0.5}, ValueError, "terminal cost has no gamma"),
    ({"cost": "cumulative", "cost_gamma": 1.5}, ValueError, "gamma must be in"),
    ({"cost": "cumulative", "cost_gamma": "0.5"}, TypeError, "gamma must be a number"),
])
def test_bad_costs_are_refused_when_the_config_is_built(kwargs, error, message):
    with pytest.raises(error, match=message):
        EvaluationConfig(**kwargs)


def test_an_evaluation_records_its_cost_and_replays_it(recipes, smoke_data, smoke_checkpoint, tmp_path):
    recipes.main("evaluate", [f"checkpoint={smoke_checkpoint}", f"data_dir={smoke_data}", "preset=smoke",
                              "preset.eval.num_pairs=2", "random_baseline=false", "cost=cumulative", "cost_gamma=0.5",
                              f"out_dir={tmp_path / 'a'}"])
    record = json.loads((tmp_path / "a" / "evaluation.json").read_text())
    assert record["config"]["cost"] == {"name": "cumulative", "gamma": 0.5}
    again = EvaluationConfig.from_record(record, parallel=False, random_baseline=False, media_episodes=0)
    assert (again.cost, again.cost_gamma) == ("cumulative", 0.5)
    replay = evaluate_checkpoint(smoke_checkpoint, smoke_data, again, env_name="tworoom", out_dir=tmp_path / "b")
    assert [r["success"] for r in replay["per_pair"]] == [r["success"] for r in record["per_pair"]]
    # a record without a cost (written before costs had names) planned with the terminal cost
    del record["config"]["cost"]
    assert EvaluationConfig.from_record(record).cost == "terminal"
