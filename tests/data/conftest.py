"""Shared fixtures of the data tests: the fake env's id and one small collected dataset."""

import pytest

from . import fake_env


@pytest.fixture(scope="session")
def fake_env_name() -> str:
    # "module:id": gymnasium imports the module (which registers the env) first, also in spawned workers
    return f"{fake_env.__name__}:{fake_env.FAKE_ENV_ID}"


@pytest.fixture(scope="session")
def fake_dataset(tmp_path_factory, fake_env_name):
    from aniso_rl.data import collect_dataset

    out = tmp_path_factory.mktemp("fake") / "ds"
    return collect_dataset(
        fake_env_name, out, episodes=12, resolution=16, workers=1, seed=0, policy=fake_env.make_fake_policy,
        progress=False,
    )
