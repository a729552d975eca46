"""Dataset metadata and check_dataset_compatible: the env / resolution / dims a dataset was made for."""

import json
import logging

import pytest

from aniso_rl.data import DatasetMismatchError, canonical_env_name, check_dataset_compatible, collect_dataset

from . import fake_env
from .helpers import write_dataset


@pytest.fixture(scope="module")
def tworoom(tmp_path_factory):
    # the real env through the recipes' short name: what train_lewm / evaluate will check against
    return collect_dataset("tworoom", tmp_path_factory.mktemp("tr") / "ds", episodes=2, resolution=16,
                           max_steps=5, progress=False)


def test_meta_records_env_resolution_and_dims(tworoom):
    import gymnasium as gym

    env = gym.make("aniso_envs/TwoRoom-v0", resolution=16).unwrapped
    meta = tworoom.meta
    assert meta["env_id"] == "aniso_envs/TwoRoom-v0" and meta["env_name"] == "tworoom"
    assert meta["resolution"] == 16 and meta["format_version"] == 4
    assert meta["action_dim"] == env.action_space.shape[0]
    assert meta["state_dim"] == env.state_dim and meta["goal_state_dim"] == env.goal_state_dim
    assert meta["proprio_dim"] == tworoom.rows["proprio"].shape[1]
    env.close()


@pytest.mark.parametrize("name", ["tworoom", "TwoRoom", "aniso_envs/TwoRoom-v0"])
def test_matching_run_passes_with_any_spelling_of_the_env(tworoom, name):
    check_dataset_compatible(tworoom, env_name=name, resolution=16, action_dim=tworoom.meta["action_dim"],
                             state_dim=tworoom.meta["state_dim"], proprio_dim=tworoom.meta["proprio_dim"])
    check_dataset_compatible(tworoom.path, env_name=name)  # a directory works too


def test_pusht_run_on_a_tworoom_dataset_fails_listing_every_difference(tworoom):
    with pytest.raises(DatasetMismatchError) as info:
        check_dataset_compatible(tworoom, env_name="pusht", resolution=64, action_dim=tworoom.meta["action_dim"] + 1)
    message = str(info.value)
    assert str(tworoom.path) in message
    assert "env: expected 'pusht', found 'tworoom' (aniso_envs/TwoRoom-v0)" in message
    assert "resolution: expected 64, found 16" in message
    assert f"action_dim: expected {tworoom.meta['action_dim'] + 1}, found {tworoom.meta['action_dim']}" in message
    assert set(info.value.differences) == {"env", "resolution", "action_dim"}
    assert isinstance(info.value, ValueError)


def test_module_colon_id_form_is_the_same_env(fake_dataset, fake_env_name):
    # collection records "tests.data.fake_env:aniso_fake/Point-v0"; a run may name the bare id
    assert canonical_env_name(fake_env_name) == canonical_env_name(fake_env.FAKE_ENV_ID) == "aniso_fake/point-v0"
    check_dataset_compatible(fake_dataset, env_name=fake_env.FAKE_ENV_ID, resolution=16, action_dim=2)
    with pytest.raises(DatasetMismatchError, match="env: expected 'tworoom'"):
        check_dataset_compatible(fake_dataset, env_name="tworoom")


def test_unrecorded_fields_are_skipped_with_a_warning(tmp_path, caplog):
    # e.g. an HDF5 import without env_name: the env is unknown; the resolution falls back to the pixels
    ds = write_dataset(tmp_path / "ds", [[3, 4]], meta={"env_name": None})
    with caplog.at_level(logging.WARNING):
        check_dataset_compatible(ds, env_name="pusht", resolution=8, action_dim=2)
    assert "does not record env: not checked" in caplog.text
    with pytest.raises(DatasetMismatchError, match="resolution: expected 64, found 8"):
        check_dataset_compatible(ds, resolution=64)
    with pytest.raises(DatasetMismatchError, match="action_dim: expected 3, found 2"):
        check_dataset_compatible(json.loads((tmp_path / "ds" / "meta.json").read_text()), action_dim=3)
