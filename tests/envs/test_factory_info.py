"""make_env reads the aniso_envs' numpy ``info`` scalars with TorchRL's own default_info_dict_reader, and
wrapping its env in a TransformedEnv prints no nested-TransformedEnv warning."""

import warnings

import pytest
import torch
import torchrl._utils
import torchrl.envs.transforms._base
from torchrl.envs import StepCounter, TransformedEnv, default_info_dict_reader
from torchrl.envs.utils import check_env_specs

from aniso_rl.envs.factory import GoalInfoReader, GymGoalEnv, make_env


@pytest.mark.parametrize("name", ["tworoom", "pusht", "reacher", "cube"])
def test_the_stock_info_reader_reads_the_envs_info(name):
    env = make_env(name, resolution=32, seed=0)
    (reader,) = env.base_env.info_dict_reader
    assert type(reader) is default_info_dict_reader and not isinstance(reader, GoalInfoReader)
    check_env_specs(env)  # the declared bool / float64 [] specs are what the reader writes
    td = env.rollout(3)
    assert td["next", "is_success"].dtype == torch.bool and td["next", "is_success"].shape == (3,)
    assert td["next", "outcome"].dtype == torch.float64 and td["next", "outcome"].shape == (3,)
    gym_env = env.base_env._env.unwrapped
    assert td["next", "outcome"][-1].item() == gym_env.outcome()  # the env's float64, not rounded to float32
    assert td["next", "is_success"][-1].item() == gym_env.is_success()
    env.close()


def test_the_module_form_of_an_aniso_envs_id_gets_the_stock_reader_too():
    env = make_env("aniso_envs:aniso_envs/TwoRoom-v0", resolution=32)
    assert type(env.base_env.info_dict_reader[0]) is default_info_dict_reader
    env.close()


def test_wrapping_the_env_in_a_transformed_env_does_not_warn(monkeypatch):
    # torchrl 0.15 warns once per process, and only while no auto-unwrap setting is made: reset both.
    monkeypatch.setattr(torchrl.envs.transforms._base, "_AUTO_UNWRAP_WARNING_EMITTED", False)
    monkeypatch.setattr(torchrl._utils, "_AUTO_UNWRAP", None)
    env = make_env("tworoom", resolution=16, seed=0)
    assert isinstance(env, GymGoalEnv) and isinstance(env, TransformedEnv)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        wrapped = TransformedEnv(env, StepCounter(max_steps=2))
    assert [str(w.message) for w in caught if "TransformedEnv" in str(w.message)] == []
    assert wrapped.base_env is env  # nested: the rename stays in the inner layer
    td = wrapped.rollout(5)
    assert td.shape == (2,) and td["state"].shape == (2, 4) and td["next", "step_count"][-1].item() == 2
    env.append_transform(StepCounter())  # or add to the env itself, one layer
    assert env.rollout(2)["next", "step_count"].squeeze(-1).tolist() == [1, 2]
    # not vacuous: an exact TransformedEnv inside another still warns
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        TransformedEnv(TransformedEnv(env.base_env), StepCounter())
    assert any("Nested TransformedEnvs" in str(w.message) for w in caught)
    wrapped.close()
