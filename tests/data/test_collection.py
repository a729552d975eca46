"""Data collection: row layout, determinism, crash / kill / resume behaviour, real environments."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import aniso_envs
import gymnasium as gym
import numpy as np
import pytest
import torch

from aniso_rl.data import IncompleteDatasetError, collect_dataset, load_dataset
from aniso_rl.data.collection import episode_seeds
from aniso_rl.data.storage import finished_shards, prepare_dataset_dir

from . import fake_env
from .helpers import rows_equal


def test_rows_follow_the_reference_layout(fake_dataset):
    rows, meta = fake_dataset.read(), fake_dataset.meta
    ids, offsets, lengths = fake_dataset.episode_bounds()
    assert ids.tolist() == list(range(12)) and fake_dataset.num_episodes == 12
    assert len(set(lengths.tolist())) > 1  # early success: lengths vary, as they will in TwoRoom
    for e, start, n in zip(ids.tolist(), offsets.tolist(), lengths.tolist()):
        ep = rows[start : start + n]
        assert ep["step"].tolist() == list(range(n))
        assert ep["action"][-1].isnan().all() and ep["action"][:-1].isfinite().all()
        # row t holds o_t and the a_t taken from it: o_{t+1} = clip(o_t + 0.04 clip(a_t)) in the fake env
        pos, act = ep["proprio"], ep["action"][:-1].double()
        expected = (pos[:-1] + 0.04 * act.clamp(-1, 1)).clamp(0, 1)
        torch.testing.assert_close(pos[1:], expected, rtol=0, atol=1e-12)
        assert (ep["state"][:, :2] == pos).all() and (ep["goal_state"] == ep["state"][:, 2:]).all()
        # the episode ends on success (the last row) or at the time limit
        assert bool(ep["is_success"][-1]) or n == fake_env.MAX_STEPS + 1
        assert not ep["is_success"][:-1].any()
    assert rows["pixels"].dtype == torch.uint8 and rows["pixels"].shape[1:] == (16, 16, 3)
    assert meta["env_id"] == f"{fake_env.__name__}:{fake_env.FAKE_ENV_ID}"
    assert meta["resolution"] == 16 and meta["seed"] == 0 and meta["policy"].endswith(":make_fake_policy")
    valid = rows["action"][rows["action"].isfinite().all(-1)].double()
    np.testing.assert_allclose(meta["action_mean"], valid.mean(0).numpy(), rtol=1e-9)
    np.testing.assert_allclose(meta["action_std"], valid.std(0, correction=0).numpy(), rtol=1e-9)


def test_episode_seeds_depend_only_on_seed_and_episode(fake_dataset):
    env_seed, _ = episode_seeds(0, 7)
    env = fake_env.FakePointEnv(resolution=16)
    obs, _ = env.reset(seed=env_seed)
    start = int(fake_dataset.episode_bounds()[1][7])
    assert np.array_equal(obs["state"], fake_dataset.rows["state"][start].numpy())
    assert episode_seeds(0, 7) != episode_seeds(0, 8) and episode_seeds(0, 7) != episode_seeds(1, 7)


def test_same_data_for_any_backend_and_shards(tmp_path, fake_env_name, fake_dataset):
    kwargs = dict(episodes=12, resolution=16, seed=0, policy=fake_env.make_fake_policy, progress=False)
    gym_backend = collect_dataset(fake_env_name, tmp_path / "gym", backend="gymnasium", episodes_per_shard=5, **kwargs)
    assert rows_equal(gym_backend.rows, fake_dataset.rows)
    other_seed = collect_dataset(fake_env_name, tmp_path / "s1", **{**kwargs, "seed": 1, "episodes": 3})
    assert not torch.equal(other_seed.rows["state"][:3], fake_dataset.rows["state"][:3])


def test_two_worker_processes_give_the_same_data(tmp_path):
    # spawned workers (both cores) on a real env id: registration, seeding and shard order must hold
    kwargs = dict(episodes=6, resolution=32, seed=0, max_steps=15, progress=False)
    one = collect_dataset("tworoom", tmp_path / "w1", workers=1, **kwargs)
    two = collect_dataset("tworoom", tmp_path / "w2", workers=2, episodes_per_shard=1, backend="gymnasium", **kwargs)
    assert two.meta["collection"]["workers"] == 2
    assert rows_equal(one.rows, two.rows)


def test_crash_midway_never_loads_and_rerun_resumes(tmp_path, fake_env_name, fake_dataset, monkeypatch):
    out = tmp_path / "ds"
    kwargs = dict(episodes=12, resolution=16, seed=0, policy=fake_env.make_fake_policy, progress=False)
    fake_env.reset_call_counter()
    monkeypatch.setattr(fake_env, "FAIL_AFTER_CALLS", 60)  # ~4 of 12 one-episode shards
    with pytest.raises(RuntimeError, match="simulated crash"):
        collect_dataset(fake_env_name, out, **kwargs)
    with pytest.raises(IncompleteDatasetError):
        load_dataset(out)
    done = finished_shards(out)
    assert 0 < len(done) < 12 and done == set(range(len(done)))

    monkeypatch.setattr(fake_env, "FAIL_AFTER_CALLS", None)
    fake_env.reset_call_counter()
    ds = collect_dataset(fake_env_name, out, **kwargs)
    resumed_calls = fake_env._calls
    steps_total = int(fake_dataset.rows["action"].isfinite().all(-1).sum())
    steps_done = sum(int(load_rows) for load_rows in _episode_steps(fake_dataset, done))
    assert resumed_calls == steps_total - steps_done  # finished shards were not recollected
    assert ds.meta["collection"]["resumed_episodes"] == len(done)
    assert rows_equal(ds.rows, fake_dataset.rows)

    # rerunning a complete dataset with the same arguments does nothing; different arguments are refused
    fake_env.reset_call_counter()
    assert rows_equal(collect_dataset(fake_env_name, out, **kwargs).rows, fake_dataset.rows)
    assert fake_env._calls == 0
    with pytest.raises(FileExistsError, match="seed"):
        collect_dataset(fake_env_name, out, **{**kwargs, "seed": 3})
    again = collect_dataset(fake_env_name, out, overwrite=True, **{**kwargs, "seed": 3, "episodes": 2})
    assert again.num_episodes == 2 and again.meta["seed"] == 3


def _episode_steps(ds, shard_ids):
    # one episode per shard here (12 episodes -> episodes_per_shard = 1)
    lengths = ds.episode_bounds()[2]
    return [lengths[i] - 1 for i in shard_ids]


def test_killed_process_leaves_an_incomplete_resumable_dataset(tmp_path):
    out = tmp_path / "ds"
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parents[1])!r})
        from data import fake_env
        from aniso_rl.data import collect_dataset
        collect_dataset("data.fake_env:" + fake_env.FAKE_ENV_ID, {str(out)!r}, episodes=100000, resolution=16,
                        policy=fake_env.make_fake_policy, episodes_per_shard=5, progress=False)
        """
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-c", script], start_new_session=True, env=env)
    try:
        deadline = time.time() + 60
        while len(finished_shards(out)) < 2 and time.time() < deadline and proc.poll() is None:
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # our own child's process group only
        proc.wait()
    done = finished_shards(out)
    assert len(done) >= 2, "the collection did not get going"
    with pytest.raises(IncompleteDatasetError, match="resume"):
        load_dataset(out)
    plan = json.loads((out / "_shards" / "plan.json").read_text())
    assert prepare_dataset_dir(out, plan) >= done  # a rerun with the same arguments keeps them


def test_bad_arguments(tmp_path, fake_env_name):
    with pytest.raises(ValueError, match="episodes"):
        collect_dataset(fake_env_name, tmp_path / "a", episodes=0)
    with pytest.raises(ValueError, match="backend"):
        collect_dataset(fake_env_name, tmp_path / "b", episodes=1, backend="ray")
    with pytest.raises(ValueError, match="policy"):
        collect_dataset(fake_env_name, tmp_path / "c", episodes=1, policy="not-a-path")


REAL_ENVS = ["tworoom", "pusht", "reacher", "cube"]


@pytest.mark.parametrize("name", REAL_ENVS)
def test_real_env_collection_end_to_end(tmp_path, name):
    # no skip guard: a broken aniso_envs must fail here, not pass silently
    ds = collect_dataset(name, tmp_path / name, episodes=2, resolution=32, max_steps=10, progress=False)

    rows = ds.read()
    env = gym.make(aniso_envs.ENV_IDS[name], resolution=32).unwrapped
    assert ds.meta["env_id"] == aniso_envs.ENV_IDS[name] and ds.meta["policy"] == "aniso_envs.policies:make_policy"
    assert rows["pixels"].shape[1:] == (32, 32, 3) and rows["pixels"].dtype == torch.uint8
    assert rows["state"].shape[1:] == (env.state_dim,) and rows["goal_state"].shape[1:] == (env.goal_state_dim,)
    assert rows["action"].shape[1:] == env.action_space.shape
    ids, offsets, lengths = ds.episode_bounds()
    assert ids.tolist() == [0, 1] and (lengths <= 11).all()
    assert rows["action"][offsets + lengths - 1].isnan().all()
    # alignment: restoring row t's state and applying its action gives row t+1's state
    env.reset(seed=0)
    tol = 1.0 if name == "pusht" else 1e-9  # PushT's set_state runs one physics step (docs/environments.md)
    for t in range(int(lengths[0]) - 1):
        env.set_goal_state(rows["goal_state"][t].numpy())
        env.set_state(rows["state"][t].numpy())
        env.step(rows["action"][t].numpy())
        np.testing.assert_allclose(env.get_state(), rows["state"][t + 1].numpy(), atol=tol, rtol=0)
    env.close()


@pytest.mark.parametrize("env_name", ["tworoom", "pusht", "reacher", "cube"])
def test_the_resolution_changes_only_the_pixels(tmp_path, env_name):
    # A dataset at another resolution holds the same episodes (the scripted policies act on the state):
    # its rows are the same tasks, so evaluation pairs of one are the same pairs of the other.
    kwargs = dict(episodes=2, seed=3072, max_steps=12, progress=False, backend="gymnasium")
    low = collect_dataset(env_name, tmp_path / "16", resolution=16, **kwargs)
    high = collect_dataset(env_name, tmp_path / "24", resolution=24, **kwargs)
    assert low.pixels.shape[-3:] == (16, 16, 3) and high.pixels.shape[-3:] == (24, 24, 3)
    assert rows_equal(low.rows.exclude("pixels"), high.rows.exclude("pixels"))
    assert not torch.equal(low.rows["state"], collect_dataset(env_name, tmp_path / "s1", resolution=16,
                                                              **{**kwargs, "seed": 1}).rows["state"])
