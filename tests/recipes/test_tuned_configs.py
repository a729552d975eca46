"""Per-env settings of a preset (recipes/configs/tuned/<env>_<preset>.yaml) reach every recipe."""

from pathlib import Path

import pytest
from omegaconf import OmegaConf

TUNED = Path(__file__).resolve().parents[2] / "recipes" / "configs" / "tuned"


@pytest.mark.parametrize("recipe", ["train_lewm", "evaluate", "rank_diagnostic", "local_cost_geometry", "kappa_sweep"])
def test_an_env_preset_pair_with_a_tuned_file_gets_its_settings(recipes, recipe):
    cfg = recipes.compose(recipe, ["env=pusht", "preset=cpu"])
    tuned = OmegaConf.load(TUNED / "pusht_cpu.yaml").preset
    assert cfg.preset.cem.optim_steps == tuned.cem.optim_steps == 30
    assert cfg.preset.train.steps == tuned.train.steps


@pytest.mark.parametrize("env, preset", [("tworoom", "cpu"), ("pusht", "smoke")])
def test_untuned_pairs_keep_the_preset(recipes, env, preset):
    cfg = recipes.compose("train_lewm", [f"env={env}", f"preset={preset}"])
    base = OmegaConf.load(TUNED.parent / "preset" / f"{preset}.yaml")
    assert cfg.preset.train.steps == base.train.steps and cfg.preset.cem.optim_steps == base.cem.optim_steps


def test_a_command_line_override_beats_the_tuned_file(recipes):
    cfg = recipes.compose("train_lewm", ["env=pusht", "preset.train.steps=123"])
    assert cfg.preset.train.steps == 123


def test_every_tuned_file_names_an_existing_env_and_preset():
    for path in TUNED.glob("*.yaml"):
        env, preset = path.stem.rsplit("_", 1)
        assert (TUNED.parent / "env" / f"{env}.yaml").is_file(), path
        assert (TUNED.parent / "preset" / f"{preset}.yaml").is_file(), path
