"""EvaluationConfig: the recipes' one place from hydra config to evaluation settings, validated up front."""

from __future__ import annotations

from pathlib import Path

import pytest

from aniso_rl.eval import CEMConfig, EvaluationConfig, make_planner
from aniso_rl.training import make_world_model

CONFIGS = Path(__file__).resolve().parents[2] / "recipes" / "configs"
PRESETS = sorted(p.stem for p in (CONFIGS / "preset").glob("*.yaml"))


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("recipe", ["evaluate", "train_lewm"])
def test_from_preset_takes_every_setting_of_the_hydra_config(recipes, recipe, preset):
    overrides = [f"preset={preset}", "env=pusht"] + (["checkpoint=m.pt", "data_dir=d"] if recipe == "evaluate" else [])
    cfg = recipes.compose(recipe, overrides)
    config = EvaluationConfig.from_preset(cfg.preset, cfg.env, split_seed=7)
    e = cfg.preset.eval
    assert (config.num_pairs, config.num_envs, config.parallel, config.split, config.seed) == (
        e.num_pairs, e.num_envs, e.parallel, e.split, e.seed)
    assert (config.goal_offset, config.budget) == (cfg.env.eval_offset, cfg.env.eval_budget)
    assert config.precision == cfg.preset.precision and config.cem == CEMConfig(**cfg.preset.cem)
    assert config.split_seed == 7 and config.val_fraction is None and config.random_baseline


def test_the_evaluate_recipe_builds_its_config_in_one_place(recipes):
    module = recipes.module("evaluate")
    cfg = recipes.compose("evaluate", ["checkpoint=m.pt", "data_dir=d", "preset=smoke", "random_baseline=false"])
    config = module.evaluation_config(cfg)
    assert config == EvaluationConfig.from_preset(cfg.preset, cfg.env, random_baseline=False)
    assert config.split_seed is None  # model.pt's split


def test_defaults_are_lewms_protocol():
    config = EvaluationConfig()
    assert (config.num_pairs, config.goal_offset, config.budget, config.split) == (50, 25, 50, "val")
    assert config.cem == CEMConfig(num_candidates=300, top_k=30, optim_steps=30, planning_horizon=5, replan_every=5)
    assert EvaluationConfig(cem={"num_candidates": 16, "top_k": 4}).cem == CEMConfig(num_candidates=16, top_k=4)


@pytest.mark.parametrize("kwargs, message", [
    ({"num_pairs": 0}, "num_pairs must be an integer >= 1"),
    ({"budget": 2.5}, "budget must be an integer"),
    ({"split": "test"}, "split must be one of"),
    ({"precision": "fp16"}, "precision must be one of"),
    ({"val_fraction": 1.0}, "val_fraction must be in"),
    ({"cem": {"top_k": 500}}, r"2 <= top_k <= num_candidates .*got top_k=500, num_candidates=300"),
    ({"cem": {"top_k": 1}}, r"2 <= top_k <= num_candidates .*got top_k=1, num_candidates=300"),
    ({"cem": {"replan_every": 6}}, r"replan_every \(6\) must be <= planning_horizon"),
    ({"cem": {"optim_steps": 0}}, "CEMBudget.optim_steps must be an integer >= 1"),
])
def test_bad_settings_are_refused_before_any_work(kwargs, message):
    with pytest.raises(ValueError, match=message):
        EvaluationConfig(**kwargs)


def test_unknown_preset_keys_are_refused(recipes):
    cfg = recipes.compose("evaluate", ["checkpoint=m.pt", "data_dir=d", "preset=smoke", "+preset.cem.elites=3"])
    with pytest.raises(TypeError, match="elites"):
        EvaluationConfig.from_preset(cfg.preset, cfg.env)


def test_make_planner_uses_the_budget_seed_and_precision():
    config = EvaluationConfig(seed=3, precision="fp32", cem=CEMConfig(num_candidates=16, top_k=4, optim_steps=2,
                                                                      planning_horizon=4, replan_every=2))
    planner = make_planner(make_world_model("smoke", action_dim=2), config)
    assert (planner.num_candidates, planner.top_k, planner.optim_steps, planner.planning_horizon,
            planner.replan_every, planner.seed, planner.precision) == (16, 4, 2, 4, 2, 3, "fp32")


def test_from_record_replays_an_evaluation(smoke_data, smoke_checkpoint, tmp_path):
    """The settings rebuilt from an ``evaluation.json`` draw the same pairs and plan them the same way."""
    import json

    from aniso_rl.eval import evaluate_checkpoint

    config = EvaluationConfig(num_pairs=3, goal_offset=5, budget=10, seed=4, num_envs=3, parallel=False,
                              precision="fp32", media_episodes=0,
                              cem=CEMConfig(num_candidates=8, top_k=2, optim_steps=2, planning_horizon=2,
                                            replan_every=2))
    first = evaluate_checkpoint(smoke_checkpoint, smoke_data, config, env_name="tworoom", out_dir=tmp_path / "a")
    record = json.loads((tmp_path / "a" / "evaluation.json").read_text())
    again = EvaluationConfig.from_record(record, parallel=False, media_episodes=0)
    # split_seed / val_fraction / resolution come back resolved from the checkpoint and dataset
    assert again.cem == config.cem and (again.num_pairs, again.seed, again.budget, again.goal_offset,
                                        again.precision) == (3, 4, 10, 5, "fp32")
    assert again.split_seed is not None and again.resolution == 32
    second = evaluate_checkpoint(smoke_checkpoint, smoke_data, again, env_name="tworoom", out_dir=tmp_path / "b")
    assert second["per_pair"] == first["per_pair"]
    assert second["random"]["per_pair_success"] == first["random"]["per_pair_success"]
    with pytest.raises(KeyError, match="not an evaluation record"):
        EvaluationConfig.from_record({"num_pairs": 3})
