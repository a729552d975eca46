"""EvaluationConfig: the recipes' one place from hydra config to evaluation settings, validated up front."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from aniso_rl.eval import CEMConfig, EvaluationConfig, make_planner, recorded_planner
from aniso_rl.planners import PLANNERS, PlannerConfig, default_planner
from aniso_rl.training import make_world_model

CONFIGS = Path(__file__).resolve().parents[2] / "recipes" / "configs"
PRESETS = sorted(p.stem for p in (CONFIGS / "preset").glob("*.yaml"))


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("recipe", ["evaluate", "train_lewm"])
def test_from_preset_takes_every_setting_of_the_hydra_config(recipes, recipe, preset):
    overrides = [f"preset={preset}", "env=pusht"] + (["checkpoint=m.pt", "data_dir=d"] if recipe == "evaluate" else [])
    default = recipes.compose(recipe, overrides)  # the preset's default planner (cpu: iCEM)
    assert EvaluationConfig.from_preset(default.preset, default.env, planner=default.planner).planner == \
        default_planner(preset, env="pusht")
    cfg = recipes.compose(recipe, [*overrides, "planner=cem"])
    config = EvaluationConfig.from_preset(cfg.preset, cfg.env, planner=cfg.planner, split_seed=7)
    e = cfg.preset.eval
    assert (config.num_pairs, config.num_envs, config.parallel, config.split, config.seed) == (
        e.num_pairs, e.num_envs, e.parallel, e.split, e.seed)
    assert (config.goal_offset, config.budget) == (cfg.env.eval_offset, cfg.env.eval_budget)
    assert config.precision == cfg.preset.precision and config.cem == CEMConfig(**cfg.preset.planning)
    # planner=cem composes to exactly what from_preset plans without a planner: CEM on the budget
    assert config == EvaluationConfig.from_preset(cfg.preset, cfg.env, split_seed=7)
    assert config.split_seed == 7 and config.val_fraction is None and config.random_baseline


@pytest.mark.parametrize("name", list(PLANNERS))
@pytest.mark.parametrize("recipe", ["evaluate", "train_lewm"])
def test_every_planner_of_the_group_composes_and_builds_its_class(recipes, recipe, name):
    extra = ["checkpoint=m.pt", "data_dir=d"] if recipe == "evaluate" else []
    cfg = recipes.compose(recipe, ["preset=smoke", f"planner={name}", *extra])
    config = EvaluationConfig.from_preset(cfg.preset, cfg.env, planner=cfg.planner)
    budget = cfg.preset.planning
    assert config.planner.name == name and config.planner.options == {k: v for k, v in cfg.planner.items() if k != "name"}
    # the shared budget fields come from the preset (smoke: 16 / 4 / 2, H 5, replan every 5)
    for key in ("planning_horizon", "replan_every", "optim_steps", "num_candidates", "top_k"):
        if key in config.planner.options:
            assert config.planner.options[key] == budget[key], key
    planner = make_planner(make_world_model("smoke", action_dim=2), config)
    assert type(planner) is PLANNERS[name] and (planner.seed, planner.precision) == (0, "fp32")
    for key, value in config.planner.options.items():
        assert getattr(planner, key) == value, (name, key)


def test_a_planner_option_on_the_command_line_reaches_the_planner(recipes):
    cfg = recipes.compose("train_lewm", ["preset=smoke", "planner=mppi", "planner.temperature=0.25",
                                         "preset.planning.optim_steps=3"])
    planner = make_planner(make_world_model("smoke", action_dim=2), EvaluationConfig.from_preset(
        cfg.preset, cfg.env, planner=cfg.planner))
    assert (planner.temperature, planner.optim_steps, planner.num_candidates) == (0.25, 3, 16)


def test_the_evaluate_recipe_builds_its_config_in_one_place(recipes):
    module = recipes.module("evaluate")
    cfg = recipes.compose("evaluate", ["checkpoint=m.pt", "data_dir=d", "preset=smoke", "random_baseline=false"])
    config = module.evaluation_config(cfg)
    assert config == EvaluationConfig.from_preset(cfg.preset, cfg.env, planner=cfg.planner, random_baseline=False)
    icem = module.evaluation_config(recipes.compose("evaluate", ["checkpoint=m.pt", "data_dir=d", "preset=smoke",
                                                                 "planner=icem"]))
    assert icem.planner.name == "icem" and icem.cem is None
    assert config.split_seed is None  # model.pt's split


def test_defaults_are_lewms_protocol():
    config = EvaluationConfig()
    assert (config.num_pairs, config.goal_offset, config.budget, config.split) == (50, 25, 50, "val")
    assert config.cem == CEMConfig(num_candidates=300, top_k=30, optim_steps=30, planning_horizon=5, replan_every=5)
    assert config.planner == PlannerConfig("cem") == PlannerConfig.from_budget(CEMConfig())
    assert EvaluationConfig(cem={"num_candidates": 16, "top_k": 4}).cem == CEMConfig(num_candidates=16, top_k=4)
    # cem= sets a CEM planner's budget and keeps its other options; beside another planner it is refused
    kept = EvaluationConfig(planner=PlannerConfig("cem", {"keep_mean": False}), cem=CEMConfig(optim_steps=3))
    assert kept.planner.options["keep_mean"] is False and kept.cem.optim_steps == 3
    with pytest.raises(ValueError, match="cem= is a CEM budget, but planner is 'mppi'"):
        EvaluationConfig(planner={"name": "mppi"}, cem=CEMConfig())


@pytest.mark.parametrize("kwargs, message", [
    ({"num_pairs": 0}, "num_pairs must be an integer >= 1"),
    ({"budget": 2.5}, "budget must be an integer"),
    ({"split": "test"}, "split must be one of"),
    ({"precision": "fp16"}, "precision must be one of"),
    ({"val_fraction": 1.0}, "val_fraction must be in"),
    ({"planner_seed": -1}, "planner_seed must be None or an integer >= 0"),
    ({"planner_seed": 1.5}, "planner_seed must be None or an integer >= 0"),
    ({"cem": {"top_k": 500}}, r"2 <= top_k <= num_candidates .*got top_k=500, num_candidates=300"),
    ({"cem": {"top_k": 1}}, r"2 <= top_k <= num_candidates .*got top_k=1, num_candidates=300"),
    ({"cem": {"replan_every": 6}}, r"replan_every \(6\) must be <= planning_horizon"),
    ({"cem": {"optim_steps": 0}}, "CEMBudget.optim_steps must be an integer >= 1"),
    ({"planner": {"name": "cma"}}, r"unknown planner 'cma'; planners: \['cem', 'icem', 'mppi', 'grad', 'cem_grad'\]"),
    ({"planner": {"name": "icem", "top_k": 200}}, r"need 2 \* top_k <= num_candidates"),
    ({"planner": {"name": "mppi", "temperature": 0.0}}, "temperature must be > 0"),
    ({"planner": {"name": "grad", "replan_every": 6}}, r"replan_every must be in \[1, 5\], got 6"),
    ({"planner": {"name": "cem_grad", "grad_restarts": 40}}, "grad_restarts must be <= top_k \+ 1 = 31"),
])
def test_bad_settings_are_refused_before_any_work(kwargs, message):
    with pytest.raises(ValueError, match=message):
        EvaluationConfig(**kwargs)


@pytest.mark.parametrize("planner, message", [
    ({"name": "mppi", "top_k": 30}, r"planner 'mppi' \(LatentMPPIPlanner\) has no option 'top_k'; its options: "
                                    "planning_horizon, optim_steps, num_candidates, temperature"),
    ({"name": "cem", "seed": 3}, "has no option 'seed'"),  # the evaluation's seed, not the planner's
    ({"name": "icem", "keep_mean": "no"}, "planner option keep_mean must be true or false, got 'no'"),
    ({"num_candidates": 16}, "a planner setting is {'name'"),
])
def test_bad_planner_options_are_type_errors_or_named(planner, message):
    with pytest.raises((TypeError, ValueError), match=message):
        EvaluationConfig(planner=planner)


def test_unknown_preset_keys_are_refused(recipes):
    compose = lambda *o: recipes.compose("evaluate", ["checkpoint=m.pt", "data_dir=d", "preset=smoke", *o])
    cfg = compose("+planner.elites=3")
    with pytest.raises(TypeError, match="planner 'cem' .*has no option 'elites'"):
        EvaluationConfig.from_preset(cfg.preset, cfg.env, planner=cfg.planner)
    cfg = compose("+preset.planning.elites=3")
    with pytest.raises(TypeError, match="preset.planning has no field 'elites'"):
        EvaluationConfig.from_preset(cfg.preset, cfg.env, planner=cfg.planner)
    # the budget's old section is refused, naming the new keys (it would be read by nothing)
    cfg = compose("+preset.cem.top_k=3")
    with pytest.raises(ValueError, match=r"preset.cem is no setting: the planner is the `planner` config group"):
        EvaluationConfig.from_preset(cfg.preset, cfg.env, planner=cfg.planner)


def test_preset_cem_on_the_command_line_is_refused_with_the_new_keys(recipes, tmp_path):
    import subprocess
    import sys

    from aniso_rl.eval import check_planner_overrides

    for item in ("preset.cem.top_k=1", "+preset.cem.top_k=1", "~preset.cem", "preset.cem={top_k: 1}"):
        with pytest.raises(ValueError, match="planner.<option>.*preset.planning.<field>"):
            check_planner_overrides([item])
    check_planner_overrides(["planner=icem", "planner.top_k=8", "preset.planning.top_k=8", "preset.cemetery=1"])
    run = subprocess.run([sys.executable, str(CONFIGS.parent / "evaluate.py"), "checkpoint=m.pt", "data_dir=d",
                          "preset.cem.optim_steps=30"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert run.returncode == 1 and "evaluate.py: 'preset.cem.optim_steps=30': preset.cem is no setting" in run.stderr


def test_make_planner_uses_the_budget_seed_and_precision():
    config = EvaluationConfig(seed=3, precision="fp32", cem=CEMConfig(num_candidates=16, top_k=4, optim_steps=2,
                                                                      planning_horizon=4, replan_every=2))
    planner = make_planner(make_world_model("smoke", action_dim=2), config)
    assert (planner.num_candidates, planner.top_k, planner.optim_steps, planner.planning_horizon,
            planner.replan_every, planner.seed, planner.precision) == (16, 4, 2, 4, 2, 3, "fp32")
    assert type(planner).__name__ == "LatentCEMPlanner" and planner.keep_mean and planner.init_std == 1.0
    # planner_seed: another draw of the search on the pairs of `seed`
    assert make_planner(make_world_model("smoke", action_dim=2), replace(config, planner_seed=7)).seed == 7
    record = {"num_pairs": 4, "goal_offset": 25, "budget": 50, "seed": 3, "split": "val", "split_seed": 0}
    assert EvaluationConfig.from_record({**record, "planner_seed": 7}).planner_seed == 7
    assert EvaluationConfig.from_record(record).planner_seed is None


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


def test_from_record_reads_a_record_written_before_planners_had_names():
    base = {"num_pairs": 4, "goal_offset": 25, "budget": 50, "seed": 0, "split": "val", "split_seed": 3072}
    old = {**base, "cem": {"num_candidates": 16, "top_k": 4, "optim_steps": 2, "planning_horizon": 5,
                           "replan_every": 5, "precision": "bf16"}}
    config = EvaluationConfig.from_record(old)
    assert config.planner == PlannerConfig("cem", {"num_candidates": 16, "top_k": 4, "optim_steps": 2})
    assert config.precision == "bf16"
    new = {**base, "planner": {**config.planner.as_dict(), "precision": "bf16"}}
    assert EvaluationConfig.from_record(new) == config and recorded_planner(new) == recorded_planner(old)
    assert recorded_planner(base) is None and EvaluationConfig.from_record(base).planner == PlannerConfig()


def test_an_icem_evaluation_records_its_planner_and_replays_it(recipes, smoke_data, smoke_checkpoint, tmp_path):
    """recipes/evaluate.py planner=icem at the smoke preset: evaluation.json names iCEM with every option, and
    from_record rebuilds the same planner (the same per-pair outcomes)."""
    import json

    from aniso_rl.eval import evaluate_checkpoint

    out = tmp_path / "icem"
    recipes.main("evaluate", [f"checkpoint={smoke_checkpoint}", f"data_dir={smoke_data}", "env=tworoom",
                              "preset=smoke", "preset.eval.num_pairs=2", "planner=icem", "planner.noise_beta=1.5",
                              "random_baseline=false", f"out_dir={out}"])
    record = json.loads((out / "evaluation.json").read_text())
    block = record["config"]["planner"]
    assert "cem" not in record["config"]
    assert block == {"name": "icem", "planning_horizon": 5, "optim_steps": 2, "num_candidates": 16, "top_k": 4,
                     "noise_beta": 1.5, "population_decay": 1.25, "keep_elites": 0.3, "momentum": 0.1,
                     "keep_mean": True, "replan_every": 5, "init_std": 1.0, "clamp_candidates": True,
                     "precision": "fp32"}
    again = EvaluationConfig.from_record(record, parallel=False, random_baseline=False, media_episodes=0)
    assert again.planner == PlannerConfig("icem", {k: v for k, v in block.items() if k not in ("name", "precision")})
    planner = make_planner(make_world_model("smoke", action_dim=2), again)
    assert type(planner).__name__ == "LatentICEMPlanner" and (planner.noise_beta, planner.num_kept) == (1.5, 1)
    second = evaluate_checkpoint(smoke_checkpoint, smoke_data, again, env_name="tworoom", out_dir=tmp_path / "b")
    assert second["per_pair"] == record["per_pair"] and second["config"]["planner"] == block
