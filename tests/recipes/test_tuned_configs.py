"""Per-env settings of a preset (recipes/configs/tuned/<env>_<preset>.yaml) reach every recipe."""

from pathlib import Path

import pytest
from omegaconf import OmegaConf

TUNED = Path(__file__).resolve().parents[2] / "recipes" / "configs" / "tuned"


@pytest.mark.parametrize("recipe", ["train_lewm", "evaluate", "rank_diagnostic", "local_cost_geometry", "kappa_sweep"])
def test_an_env_preset_pair_with_a_tuned_file_gets_its_settings(recipes, recipe):
    cfg = recipes.compose(recipe, ["env=pusht", "preset=cpu"])
    tuned = OmegaConf.load(TUNED / "pusht_cpu.yaml").preset
    assert cfg.preset.planning.optim_steps == tuned.planning.optim_steps == 30
    if "planner" in cfg:  # the recipes that plan: their planner takes the tuned budget
        assert cfg.planner.optim_steps == 30
    assert cfg.preset.train.steps == tuned.train.steps


@pytest.mark.parametrize("env, preset", [("tworoom", "cpu"), ("pusht", "smoke")])
def test_untuned_pairs_keep_the_preset(recipes, env, preset):
    cfg = recipes.compose("train_lewm", [f"env={env}", f"preset={preset}"])
    base = OmegaConf.load(TUNED.parent / "preset" / f"{preset}.yaml")
    assert cfg.preset.train.steps == base.train.steps and cfg.preset.planning.optim_steps == base.planning.optim_steps
    # the preset's default planner on the preset's own budget (cpu: iCEM's icem_planning, else CEM's planning)
    budget = base.icem_planning if preset == "cpu" else base.planning
    assert cfg.planner.optim_steps == budget.optim_steps and cfg.planner.num_candidates == budget.num_candidates


def test_a_command_line_override_beats_the_tuned_file(recipes):
    cfg = recipes.compose("train_lewm", ["env=pusht", "preset.train.steps=123"])
    assert cfg.preset.train.steps == 123
    # the planner's own option beats the tuned budget, for any planner
    for name in ("cem", "icem", "grad"):
        cfg = recipes.compose("train_lewm", ["env=pusht", f"planner={name}", "planner.optim_steps=12"])
        assert cfg.planner.optim_steps == 12 and cfg.preset.planning.optim_steps == 30
        assert recipes.compose("train_lewm", ["env=pusht", f"planner={name}"]).planner.optim_steps == 30


def test_every_tuned_file_names_an_existing_env_and_preset():
    for path in TUNED.glob("*.yaml"):
        env, preset = path.stem.rsplit("_", 1)
        assert (TUNED.parent / "env" / f"{env}.yaml").is_file(), path
        assert (TUNED.parent / "preset" / f"{preset}.yaml").is_file(), path


@pytest.mark.parametrize("recipe", ["train_lewm", "evaluate", "rank_diagnostic", "local_cost_geometry", "kappa_sweep"])
def test_reacher_at_the_cpu_preset_renders_at_96_px_with_4000_steps(recipes, recipe):
    # Reacher's success test (joints within 0.05 rad) is ~1 px of finger motion at 64 px: the tuned file
    # moves it to 96 px, where 4,000 steps planned 52.7 % vs 43.8 % at 64 px on the same pairs.
    cfg = recipes.compose(recipe, ["env=reacher", "preset=cpu"])
    assert cfg.preset.resolution == 96 and cfg.preset.train.steps == 4000 and cfg.preset.planning.optim_steps == 30


def test_reacher_trains_on_its_96_px_dataset_and_other_envs_keep_64_px(recipes):
    assert recipes.compose("train_lewm", ["env=reacher", "preset=cpu"]).data_dir == "data/reacher_96px_2000ep"
    for env in ("pusht", "tworoom", "cube"):
        assert recipes.compose("train_lewm", [f"env={env}", "preset=cpu"]).preset.resolution == 64


@pytest.mark.parametrize("recipe", ["train_lewm", "evaluate", "rank_diagnostic", "local_cost_geometry", "kappa_sweep"])
def test_reacher_at_the_cpu_preset_collects_the_comparisons_data(recipes, recipe):
    # The committed Reacher records trained on data of the unsalted policy (tests/envs/test_reacher.py
    # checks its rows); any other env or preset collects with the default policy.
    cfg = recipes.compose(recipe, ["env=reacher", "preset=cpu"])
    assert cfg.preset.data.policy == "aniso_envs.policies:make_unsalted_policy"
    assert recipes.compose("train_lewm", ["env=reacher", "preset=cpu"]).data_policy == cfg.preset.data.policy
    for env, preset in (("pusht", "cpu"), ("cube", "cpu"), ("reacher", "smoke")):
        assert recipes.compose("train_lewm", [f"env={env}", f"preset={preset}"]).data_policy == \
            "aniso_envs.policies:make_policy"
