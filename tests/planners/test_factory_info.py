"""make_env reads the aniso_envs' numpy ``info`` scalars with TorchRL's own default_info_dict_reader."""

import pytest
import torch
from torchrl.envs import default_info_dict_reader
from torchrl.envs.utils import check_env_specs

from aniso_rl.envs.factory import GoalInfoReader, make_env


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
