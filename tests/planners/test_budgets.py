"""The named CEM budgets and default planners of the library are exactly the recipes' (every preset x env config
composed, with the preset's default planner and with planner=cem)."""

import dataclasses
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from aniso_rl.eval import CEMConfig, EvaluationConfig
from aniso_rl.planners import (CEM_BUDGETS, DEFAULT_PLANNER_NAMES, ICEM_BUDGETS, CEMBudget, LatentCEMPlanner,
                               PlannerConfig, cem_budget, default_planner)

CONFIGS = Path(__file__).resolve().parents[2] / "recipes" / "configs"
PRESETS = sorted(p.stem for p in (CONFIGS / "preset").glob("*.yaml"))
ENVS = sorted(p.stem for p in (CONFIGS / "env").glob("*.yaml"))


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("recipe", ["train_lewm", "evaluate"])
def test_every_composed_recipe_config_plans_with_the_librarys_budget(recipes, recipe, preset):
    extra = ["checkpoint=m.pt", "data_dir=d"] if recipe == "evaluate" else []
    for env in ENVS:
        default = recipes.compose(recipe, [f"env={env}", f"preset={preset}", *extra])
        assert PlannerConfig.from_dict(default.planner) == default_planner(preset, env=env), (env, preset)
        assert default.planner.name == DEFAULT_PLANNER_NAMES[preset]
        cfg = recipes.compose(recipe, [f"env={env}", f"preset={preset}", "planner=cem", *extra])
        budget = cem_budget(preset, env=env)
        assert CEMBudget(**cfg.preset.planning) == budget == CEMBudget(**default.preset.planning), (env, preset)
        # planner=cem is CEM with exactly that budget and LeWM's other options
        assert PlannerConfig.from_dict(cfg.planner) == PlannerConfig.from_budget(budget), (env, preset)
        config = EvaluationConfig.from_preset(cfg.preset, cfg.env, planner=cfg.planner)
        assert config.cem == budget and config.planner.options["keep_mean"] is True
        assert config.planner.options["init_std"] == 1.0 and config.planner.options["clamp_candidates"] is True


def test_the_cpu_presets_default_is_icem_at_a_fifth_of_the_tuned_cems_flops(recipes):
    """iCEM's budget per env: 220 x 30 (top 16) where the tuned CEM is 300 x 30, 130 x 8 (top 10) where it is
    300 x 10, the settings docs/planning.md measured non-inferior; iCEM's other options its defaults."""
    for env in ENVS:
        cfg = recipes.compose("train_lewm", [f"env={env}", "preset=cpu"])
        p = cfg.planner
        want = (220, 16, 30) if cem_budget("cpu", env=env).optim_steps == 30 else (130, 10, 8)
        assert (p.name, p.num_candidates, p.top_k, p.optim_steps) == ("icem", *want), env
        assert (p.noise_beta, p.population_decay, p.keep_elites, p.momentum) == (2.0, 1.25, 0.3, 0.1)
        assert (p.planning_horizon, p.replan_every) == (5, 5)
        assert CEMBudget(**{**cfg.preset.icem_planning, "planning_horizon": 5, "replan_every": 5}) == \
            ICEM_BUDGETS.get(f"{env}_cpu", ICEM_BUDGETS["cpu"])
        # one option on the command line beats the budget, the rest stays
        p = recipes.compose("train_lewm", [f"env={env}", "preset=cpu", "planner.optim_steps=4"]).planner
        assert (p.name, p.num_candidates, p.optim_steps) == ("icem", want[0], 4)
    # planner=icem is iCEM on the CEM's budget, as the planner sweep runs it
    p = recipes.compose("train_lewm", ["env=pusht", "preset=cpu", "planner=icem"]).planner
    assert (p.num_candidates, p.top_k, p.optim_steps) == (300, 30, 30)


def test_every_preset_has_a_default_planner():
    assert set(DEFAULT_PLANNER_NAMES) == set(PRESETS) == {p.stem.removesuffix("_default")
                                                          for p in (CONFIGS / "planner").glob("*_default.yaml")}
    tuned = {p.stem for p in (CONFIGS / "tuned").glob("*.yaml")
             if "icem_planning" in OmegaConf.load(p).get("preset", {})}
    assert set(ICEM_BUDGETS) == {"cpu"} | tuned
    with pytest.raises(KeyError, match="no default planner for preset 'tiny'"):
        default_planner("tiny")


def test_the_presets_budgets_are_todays_numbers(recipes):
    want = {"paper": (300, 30, 30, 5, 5), "cpu": (300, 30, 10, 5, 5), "smoke": (16, 4, 2, 5, 5)}
    for preset, numbers in want.items():
        b = CEMBudget(**recipes.compose("train_lewm", [f"preset={preset}"]).preset.planning)
        assert (b.num_candidates, b.top_k, b.optim_steps, b.planning_horizon, b.replan_every) == numbers, preset
    for env in ("pusht", "reacher", "cube"):  # their tuned files: the paper's 30 iterations
        assert recipes.compose("train_lewm", [f"env={env}", "preset=cpu", "planner=cem"]).planner.optim_steps == 30


def test_every_library_budget_is_a_preset_or_a_tuned_file():
    tuned = {p.stem for p in (CONFIGS / "tuned").glob("*.yaml") if "planning" in OmegaConf.load(p).get("preset", {})}
    assert set(CEM_BUDGETS) == set(PRESETS) | tuned
    for name in tuned:  # and a tuned budget differs from its preset's (else it needs no name)
        env, preset = name.rsplit("_", 1)
        assert cem_budget(preset, env=env) is CEM_BUDGETS[name] != CEM_BUDGETS[preset]


def test_the_paper_budget_is_lewms_and_the_fields_are_the_planners_and_the_evaluations():
    assert CEM_BUDGETS["paper"] == CEMBudget(num_candidates=300, top_k=30, optim_steps=30, planning_horizon=5,
                                             replan_every=5) == CEMBudget()
    kwargs = CEM_BUDGETS["cpu"].as_kwargs()
    assert kwargs == {"num_candidates": 300, "top_k": 30, "optim_steps": 10, "planning_horizon": 5, "replan_every": 5}
    assert dataclasses.asdict(CEMConfig(**kwargs)) == kwargs  # the evaluation's CEMConfig takes the same fields


def test_a_planner_built_from_a_named_budget(smoke_model):
    planner = LatentCEMPlanner.from_world_model(smoke_model, **CEM_BUDGETS["smoke"].as_kwargs(), seed=0)
    got = {f: getattr(planner, f) for f in CEM_BUDGETS["smoke"].as_kwargs()}
    assert got == {"num_candidates": 16, "top_k": 4, "optim_steps": 2, "planning_horizon": 5, "replan_every": 5}


def test_budgets_are_read_only_and_validated():
    with pytest.raises(TypeError):
        CEM_BUDGETS["paper"] = CEMBudget(num_candidates=10, top_k=2)  # a mapping proxy
    with pytest.raises(dataclasses.FrozenInstanceError):
        CEM_BUDGETS["paper"].optim_steps = 3
    assert CEM_BUDGETS["cpu"].replace(optim_steps=30) == CEM_BUDGETS["pusht_cpu"]
    with pytest.raises(ValueError, match="2 <= top_k <= num_candidates"):
        CEMBudget(top_k=1)
    with pytest.raises(ValueError, match="2 <= top_k <= num_candidates"):
        CEMBudget(num_candidates=10, top_k=11)
    with pytest.raises(ValueError, match="optim_steps must be an integer >= 1"):
        CEMBudget(optim_steps=2.5)
    with pytest.raises(ValueError, match="num_candidates must be an integer >= 1"):
        CEMBudget(num_candidates=True)
    with pytest.raises(ValueError, match=r"replan_every \(6\) must be <= planning_horizon \(5\)"):
        CEM_BUDGETS["paper"].replace(replan_every=6)
    with pytest.raises(KeyError, match="presets: \\['cpu', 'paper', 'smoke'\\]"):
        cem_budget("gpu")
    with pytest.raises(KeyError, match="no CEM budget"):
        cem_budget("pusht_cpu")  # a tuned name is not a preset: cem_budget("cpu", env="pusht")
