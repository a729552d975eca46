"""Flags take real booleans only: ``overwrite=no`` on the command line is the string "no", which Python
reads as true (the probe: it deleted a 12-episode dataset and wrote 6 episodes; ``evaluate=no`` evaluated,
``verify_data=off`` verified, ``allow_config_change=no`` resumed a changed config)."""

from __future__ import annotations

import shutil

import pytest
import torch

from aniso_rl.validation import as_bool, check_booleans


@pytest.mark.parametrize("value", ["no", "false", "off", "False", "0", 0, 1, None, 1.0])
def test_as_bool_refuses_anything_but_a_boolean(value):
    with pytest.raises(TypeError, match="must be true or false"):
        as_bool("flag", value)


def test_as_bool_takes_python_and_numpy_booleans():
    import numpy as np

    assert as_bool("flag", True) is True and as_bool("flag", np.bool_(False)) is False


def test_collect_data_overwrite_no_leaves_the_dataset_alone(recipes, smoke_data, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(smoke_data, data)
    before = sorted(p.name for p in data.iterdir())
    with pytest.raises(TypeError, match=r"overwrite='no' \(str\)"):
        recipes.main("collect_data", [f"out_dir={data}", "episodes=6", "overwrite=no", "workers=1"])
    assert sorted(p.name for p in data.iterdir()) == before
    from aniso_rl.data import load_dataset

    assert load_dataset(data).num_episodes == 12


def test_the_evaluation_and_trainer_flags_refuse_strings():
    from aniso_rl.eval import EvaluationConfig
    from aniso_rl.training import Trainer

    with pytest.raises(TypeError, match="random_baseline must be true or false, got 'no'"):
        EvaluationConfig(random_baseline="no")
    with pytest.raises(TypeError, match="parallel must be true or false, got 'off'"):
        EvaluationConfig(parallel="off")
    lin = torch.nn.Linear(2, 2)
    with pytest.raises(TypeError, match="allow_config_change must be true or false, got 'no'"):
        Trainer(lin, torch.optim.SGD(lin.parameters(), lr=0.1), lambda: None, 1, allow_config_change="no")


def test_check_booleans_names_every_offender_in_nested_options():
    with pytest.raises(TypeError, match=r"a='yes' \(str\), b.c=0 \(int\)"):
        check_booleans({"a": "yes", "b": {"c": 0}, "d": True}, ["a", "b.c", "d", "missing"])


def test_compare_flags_refuse_strings_before_any_run(recipes, tmp_path):
    with pytest.raises(TypeError, match=r"aggregate_only='no' \(str\)"):
        recipes.main("compare", [f"results_dir={tmp_path / 'r'}", f"out_dir={tmp_path / 'o'}", "readme=null",
                                 "aggregate_only=no"])
    assert not (tmp_path / "r").exists() and not (tmp_path / "o").exists()


@pytest.mark.parametrize("env_id, kwargs", [
    ("aniso_envs/TwoRoom-v0", {"terminate_on_success": "false"}),
    ("aniso_envs/Reacher-v0", {"pixels": "no"}),
    ("aniso_envs/Reacher-v0", {"reflections": "off"}),
    ("aniso_envs/PointMaze-UMaze-v0", {"reset_target": "false"}),
    ("aniso_envs/PointMaze-UMaze-v0", {"continuing_task": "true"}),
])
def test_env_flags_refuse_strings(env_id, kwargs):
    import gymnasium as gym

    import aniso_envs  # noqa: F401  (registers the ids)

    (name, value), = kwargs.items()
    with pytest.raises(TypeError, match=rf"{name} must be True or False, got {value!r}"):
        gym.make(env_id, resolution=16, **kwargs)


@pytest.mark.parametrize("recipe, overrides, match", [
    ("toy_separation", ["sweep=quick", "overwrite=no"], r"overwrite='no'"),
    ("theory_check", ["checks=quick", "adam_check=off"], r"adam_check='off'"),
])
def test_recipe_flags_refuse_strings_before_any_work(tmp_path, recipe, overrides, match):
    from tests.theory.test_theory_recipes import _config, _load  # loads the recipe as its dataclasses need

    with pytest.raises(TypeError, match=match):
        _load(recipe).main(_config(recipe, *overrides, f"out_dir={tmp_path / 'out'}"))
    assert not (tmp_path / "out").exists()
