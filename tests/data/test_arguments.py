"""Arguments that cannot give a trainable dataset or batch are refused up front, naming the argument."""

import pytest
import torch

from aniso_rl.data import MIN_RESOLUTION, collect_dataset, is_complete, make_clip_replay_buffer
from aniso_rl.data.storage import finalize_dataset, prepare_dataset_dir, write_shard

from . import fake_env
from .helpers import synthetic_rows, write_dataset

BAD_COLLECTION = [
    # (argument overrides, exception, message): each one used to run to a COMPLETE useless dataset or
    # to fail deep inside (max_steps=-1: 2 frames, no action; resolution=0: pixels [N, 0, 0, 3];
    # episodes_per_shard=0: "range() arg 3 must not be zero"; cube accepted resolution=3)
    ({"max_steps": -1}, ValueError, "max_steps must be >= 1, got -1"),
    ({"max_steps": 0}, ValueError, "max_steps must be >= 1, got 0"),
    ({"max_steps": 2.5}, TypeError, r"max_steps must be an integer, got 2.5 \(float\)"),
    ({"resolution": 0}, ValueError, rf"resolution must be >= {MIN_RESOLUTION} pixels \(MIN_RESOLUTION\), got 0"),
    ({"resolution": -1}, ValueError, "resolution must be >= 16 pixels .* got -1"),
    ({"resolution": 3}, ValueError, "resolution must be >= 16 pixels .* got 3"),
    ({"resolution": 32.0}, TypeError, "resolution must be an integer, got 32.0"),
    ({"episodes": 2.5}, TypeError, r"episodes must be an integer, got 2.5 \(float\)"),
    ({"episodes": 0}, ValueError, "episodes must be >= 1, got 0"),
    ({"episodes": -4}, ValueError, "episodes must be >= 1, got -4"),
    ({"episodes": True}, TypeError, "episodes must be an integer, got True"),
    ({"episodes_per_shard": 0}, ValueError, "episodes_per_shard must be >= 1, got 0"),
    ({"workers": 0}, ValueError, "workers must be >= 1, got 0"),
    ({"workers": 1.5}, TypeError, "workers must be an integer"),
    ({"seed": -1}, ValueError, "seed must be >= 0, got -1"),
]


@pytest.mark.parametrize("overrides, error, message", BAD_COLLECTION)
def test_bad_collection_arguments_are_refused_before_any_work(tmp_path, fake_env_name, overrides, error, message):
    kwargs = {"episodes": 3, "resolution": 16, "policy": fake_env.make_fake_policy, "progress": False, **overrides}
    fake_env.reset_call_counter()
    with pytest.raises(error, match=message):
        collect_dataset(fake_env_name, tmp_path / "ds", **kwargs)
    assert not (tmp_path / "ds").exists() and fake_env._calls == 0  # nothing written, nothing stepped


@pytest.mark.parametrize("name", ["cube", "tworoom"])
def test_real_envs_refuse_a_tiny_resolution(tmp_path, name):
    with pytest.raises(ValueError, match="resolution must be >= 16 pixels"):
        collect_dataset(name, tmp_path / "ds", episodes=1, resolution=3, progress=False)


def test_numpy_integers_are_accepted(tmp_path, fake_env_name):
    import numpy as np

    ds = collect_dataset(fake_env_name, tmp_path / "ds", episodes=np.int64(2), resolution=np.int32(16),
                         max_steps=np.int64(4), policy=fake_env.make_fake_policy, progress=False)
    assert ds.num_episodes == 2 and ds.meta["resolution"] == 16 and (ds.episode_bounds()[2] <= 5).all()


def test_finalize_refuses_a_dataset_without_any_action(tmp_path):
    # what max_steps=-1 used to produce: single-frame episodes, whose only action is the final NaN
    path = tmp_path / "ds"
    prepare_dataset_dir(path, {"kind": "synthetic"})
    write_shard(path, 0, synthetic_rows([1, 1, 1]))
    with pytest.raises(ValueError, match="no valid action .*nothing to train on"):
        finalize_dataset(path, 1, {})
    assert not is_complete(path) and not (path / "rows.tmp").exists()


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("args") / "ds", [[30, 25, 40, 22]])


BAD_REPLAY = [
    ({"batch_size": 0}, ValueError, "batch_size must be >= 1, got 0"),  # was a ZeroDivisionError
    ({"batch_size": -8}, ValueError, "batch_size must be >= 1, got -8"),
    ({"batch_size": 2.5}, TypeError, "batch_size must be an integer, got 2.5"),
    ({"num_frames": 0}, ValueError, "num_frames must be >= 1, got 0"),
    ({"frameskip": 0}, ValueError, "frameskip must be >= 1, got 0"),
    ({"frameskip": -1}, ValueError, "frameskip must be >= 1, got -1"),
    ({"frameskip": 1.5}, TypeError, "frameskip must be an integer"),
    ({"resolution": 0}, ValueError, "resolution must be >= 1, got 0"),
    ({"split": "val", "val_fraction": 0.0}, ValueError, r"split='val' is empty \(val_fraction=0.0, 4 episodes\)"),
    ({"num_frames": 9, "frameskip": 5}, ValueError,
     r"no episode of split='all' \(4 episodes, longest 40 rows\) has the slice_len=45"),
]


@pytest.mark.parametrize("overrides, error, message", BAD_REPLAY)
def test_bad_replay_arguments_are_refused_when_building(synthetic, overrides, error, message):
    kwargs = {"num_frames": 4, "frameskip": 5, "batch_size": 4, "split": "all", **overrides}
    with pytest.raises(error, match=message):
        make_clip_replay_buffer(synthetic, **kwargs)


def test_bad_sample_size_is_refused(synthetic):
    rb = make_clip_replay_buffer(synthetic, batch_size=4, split="all", seed=0)
    for bad, error in ((0, ValueError), (-1, ValueError), (1.5, TypeError)):
        with pytest.raises(error, match="batch_size must be"):
            rb.sample(bad)
    assert rb.sample(torch.tensor(3).item()).shape == (3, 4)
