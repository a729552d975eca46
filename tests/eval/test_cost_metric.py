"""The goal cost in the learned target's metric (``cost_metric="target"``): the Mahalanobis distance of the
Lambda-Reg target N(0, diag(v)) that ``model.pt`` records; Euclidean for a SIGReg (kappa 1) model."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest
import torch

from aniso_rl.eval import EvaluationConfig, cost_metric_weights, evaluate_checkpoint, make_planner
from aniso_rl.goal_costs import CumulativeGoalCost, TerminalGoalCost, make_goal_cost, target_metric
from aniso_rl.objectives import LeWMLoss
from aniso_rl.training import load_world_model, make_lewm_loss, make_world_model, save_world_model

SMALL = {"num_candidates": 16, "top_k": 4, "optim_steps": 2}


def test_the_metric_cost_is_the_mahalanobis_distance_and_ones_are_euclidean():
    torch.manual_seed(0)
    pred, goal = torch.randn(2, 5, 3, 4), torch.randn(2, 4)  # B 2, N 5, H 3, D 4
    v = torch.tensor([2.0, 1.0, 0.5, 0.25])
    diff = pred[..., -1, :] - goal[:, None, :]
    expected = (diff.pow(2) / v).sum(-1)
    torch.testing.assert_close(TerminalGoalCost(target_metric(v))(pred, goal), expected)
    assert torch.equal(TerminalGoalCost(torch.ones(4))(pred, goal), TerminalGoalCost()(pred, goal))
    cumulative = CumulativeGoalCost(0.5, target_metric(v))(pred, goal)
    steps = ((pred - goal[:, None, None, :]).pow(2) / v).sum(-1)  # [B, N, H]
    torch.testing.assert_close(cumulative, (steps * torch.tensor([0.25, 0.5, 1.0])).sum(-1))


def test_the_metric_changes_which_candidate_is_best():
    """Two candidates at the same Euclidean distance, off the goal in different coordinates: the metric
    prefers the one whose error lies in the coordinate of larger target variance."""
    goal = torch.zeros(1, 2)
    off_wide = torch.tensor([[[[1.0, 0.0]]]])   # error in coordinate 0 (v = 2)
    off_narrow = torch.tensor([[[[0.0, 1.0]]]])  # error in coordinate 1 (v = 0.5)
    both = torch.cat([off_narrow, off_wide], 1)  # [1, 2, 1, 2]
    assert torch.equal(TerminalGoalCost()(both, goal), torch.ones(1, 2))
    weighted = make_goal_cost("terminal", metric=target_metric(torch.tensor([2.0, 0.5])))(both, goal)
    assert weighted.tolist() == [[2.0, 0.5]] and weighted.argmin(1).item() == 1


@pytest.mark.parametrize("metric, message", [
    (torch.tensor([1.0, -1.0]), "positive finite"), (torch.tensor([1.0, float("nan")]), "positive finite"),
    (torch.ones(2, 2), "1-D"), (torch.ones(0), "1-D"),
])
def test_bad_metrics_are_refused(metric, message):
    with pytest.raises(ValueError, match=message):
        TerminalGoalCost(metric)


def test_a_metric_of_another_dimension_is_refused_when_scoring():
    with pytest.raises(ValueError, match="3 weights, the latents 4 dims"):
        TerminalGoalCost(torch.ones(3))(torch.zeros(1, 1, 2, 4), torch.zeros(1, 4))


def test_the_loss_reports_its_learned_target_and_none_for_sigreg():
    model = make_world_model("smoke", action_dim=2)
    anisotropic = make_lewm_loss(model, kappa=2.0)
    with torch.no_grad():
        anisotropic.lambdareg.target.alpha.copy_(torch.linspace(-0.3, 0.3, model.latent_dim))
    v = anisotropic.target_variances()
    assert v.shape == (model.latent_dim,) and not v.requires_grad
    torch.testing.assert_close(v.sum(), torch.tensor(float(model.latent_dim)))
    assert v[-1] > v[0]  # coordinate order, not sorted
    assert make_lewm_loss(model, kappa=1.0).target_variances() is None
    assert isinstance(anisotropic, LeWMLoss)


def _save(path, model, **kw):
    return save_world_model(path, model, action_mean=torch.zeros(2), action_std=torch.ones(2), env="tworoom",
                            env_id="aniso_envs/TwoRoom-v0", resolution=32, action_dim=2, frameskip=5, split_seed=0,
                            val_fraction=0.2, **kw)


def test_model_files_record_the_target_variances(tmp_path):
    model = make_world_model("smoke", action_dim=2)
    v = torch.linspace(0.5, 1.5, model.latent_dim)
    _, record = load_world_model(_save(tmp_path / "a.pt", model, kappa=3.0, target_variances=v))
    assert torch.equal(record.target_variances, v)
    _, plain = load_world_model(_save(tmp_path / "b.pt", model, kappa=1.0))
    assert plain.target_variances is None
    with pytest.raises(ValueError, match=rf"must be \[{model.latent_dim}\]"):
        _save(tmp_path / "c.pt", model, target_variances=torch.ones(3))
    with pytest.raises(ValueError, match="positive and finite"):
        _save(tmp_path / "d.pt", model, target_variances=torch.zeros(model.latent_dim))
    assert not (tmp_path / "c.pt").exists() and not (tmp_path / "d.pt").exists()


def test_metric_weights_of_a_record():
    target = EvaluationConfig(cost_metric="target")
    v = torch.tensor([2.0, 0.5])
    torch.testing.assert_close(cost_metric_weights(target, SimpleNamespace(kappa=2.0, target_variances=v)),
                               torch.tensor([0.5, 2.0]))
    assert cost_metric_weights(target, SimpleNamespace(kappa=1.0, target_variances=None)) is None
    assert cost_metric_weights(EvaluationConfig(), SimpleNamespace(kappa=2.0, target_variances=v)) is None
    with pytest.raises(ValueError, match="written before model.pt recorded them"):
        cost_metric_weights(target, SimpleNamespace(kappa=2.0, target_variances=None))
    with pytest.raises(ValueError, match="cost_metric must be one of"):
        EvaluationConfig(cost_metric="cosine")
    model = make_world_model("smoke", action_dim=2)
    planner = make_planner(model, EvaluationConfig(cem=SMALL, cost_metric="target"), torch.ones(model.latent_dim))
    assert torch.equal(planner.cost.metric, torch.ones(model.latent_dim))


def test_an_evaluation_in_the_target_metric_records_it_and_replays(recipes, smoke_data, smoke_checkpoint, tmp_path):
    _, record = load_world_model(smoke_checkpoint)
    assert record.kappa == 2.0 and record.target_variances.shape == (record.config.latent_dim,)
    recipes.main("evaluate", [f"checkpoint={smoke_checkpoint}", f"data_dir={smoke_data}", "preset=smoke",
                              "preset.eval.num_pairs=2", "random_baseline=false", "cost_metric=target",
                              f"out_dir={tmp_path / 'a'}"])
    ev = json.loads((tmp_path / "a" / "evaluation.json").read_text())
    assert ev["config"]["cost"] == {"name": "terminal", "metric": "target"}
    again = EvaluationConfig.from_record(ev, parallel=False, random_baseline=False, media_episodes=0)
    assert again.cost_metric == "target"
    replay = evaluate_checkpoint(smoke_checkpoint, smoke_data, again, env_name="tworoom", out_dir=tmp_path / "b")
    assert [r["success"] for r in replay["per_pair"]] == [r["success"] for r in ev["per_pair"]]
    assert EvaluationConfig.from_record({**ev["config"], "cost": {"name": "terminal"}}).cost_metric == "euclidean"
