"""Scripted data policies of the 2-D envs: dispatch, lazy imports, and that they do their job.

Every id's policy gives seeded float32 actions in bounds: test_contract.
"""

import math
import subprocess
import sys

import numpy as np
import pytest

from aniso_envs.policies import PushTPushingPolicy, TwoRoomExpertPolicy, make_policy
from aniso_envs.pusht import PushTEnv
from aniso_envs.tworoom import TwoRoomEnv


def _rollout(env, policy, seed, steps):
    obs, _ = env.reset(seed=seed)
    policy.reset(obs)
    states, actions, info = [obs["state"]], [], {}
    for _ in range(steps):
        action = policy(obs)
        actions.append(action)
        obs, _, terminated, _, info = env.step(action)
        states.append(obs["state"])
        if terminated:
            break
    return np.array(states), np.array(actions), info


def test_make_policy_dispatch():
    space = TwoRoomEnv(resolution=64).action_space
    assert isinstance(make_policy("tworoom", space, seed=0), TwoRoomExpertPolicy)
    assert isinstance(make_policy("aniso_envs/PushT-v0", space, seed=0), PushTPushingPolicy)
    with pytest.raises(ValueError, match="unknown env"):
        make_policy("pong", space, seed=0)


def test_mujoco_policies_are_imported_lazily():
    code = "import sys, aniso_envs.policies; assert 'mujoco' not in sys.modules, sorted(sys.modules)"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("name", ["reacher", "cube"])
def test_mujoco_policies_come_from_their_module(name):
    mod = pytest.importorskip("aniso_envs._mujoco_policies")
    from gymnasium import spaces

    space = spaces.Box(-1.0, 1.0, shape=(2 if name == "reacher" else 5,), dtype=np.float32)
    expected = mod.ReacherRandomPolicy if name == "reacher" else mod.CubeOraclePolicy
    assert isinstance(make_policy(name, space, seed=0), expected)


def test_tworoom_expert_heads_for_the_door_then_the_target():
    space = TwoRoomEnv(resolution=64).action_space
    expert = TwoRoomExpertPolicy(space, seed=0, noise_std=0.0)
    obs = {"proprio": np.array([50.0, 150.0]), "goal_state": np.array([180.0, 150.0])}
    a = expert(obs)
    door = np.array([112.0, 49.0]) - obs["proprio"]
    np.testing.assert_allclose(a, door / np.linalg.norm(door), atol=1e-6)
    obs["proprio"] = np.array([105.0, 52.0])  # within 10.5 px of the door centre: go for the target
    target = obs["goal_state"] - obs["proprio"]
    np.testing.assert_allclose(expert(obs), target / np.linalg.norm(target), atol=1e-6)
    obs["goal_state"] = np.array([60.0, 100.0])  # same room: straight to the target
    target = obs["goal_state"] - obs["proprio"]
    np.testing.assert_allclose(expert(obs), target / np.linalg.norm(target), atol=1e-6)


def test_tworoom_expert_crosses_rooms_without_noise():
    env = TwoRoomEnv(resolution=64, terminate_on_success=True)
    expert = TwoRoomExpertPolicy(env.action_space, seed=0, noise_std=0.0)
    env.reset(options={"state": [40.0, 180.0, 190.0, 190.0]})
    obs = env.set_state([40.0, 180.0, 190.0, 190.0])
    expert.reset(obs)
    for _ in range(100):
        obs, _, terminated, _, info = env.step(expert(obs))
        if terminated:
            break
    assert info["is_success"]


def test_tworoom_noisy_expert_reaches_the_target_in_most_episodes():
    env = TwoRoomEnv(resolution=64, terminate_on_success=True)
    policy = make_policy("tworoom", env.action_space, seed=0)
    successes = [_rollout(env, policy, seed=s, steps=100)[2]["is_success"] for s in range(30)]
    assert sum(successes) >= 18, sum(successes)  # ~75 % with the reference's N(0, 2^2) noise


def test_pusht_policy_pushes_the_block_in_all_directions():
    env = PushTEnv(resolution=64)
    policy = make_policy("pusht", env.action_space, seed=0)
    moved_episodes, sectors, turns = 0, set(), []
    for seed in range(8):
        states, _, _ = _rollout(env, policy, seed=seed, steps=60)
        step = np.diff(states[:, 2:4], axis=0)
        fast = np.linalg.norm(step, axis=1) > 2.0  # a real push, not contact jitter
        angles = np.arctan2(step[fast, 1], step[fast, 0])
        sectors |= set(((angles + math.pi) // (math.pi / 4)).astype(int) % 8)
        moved_episodes += np.linalg.norm(states[-1, 2:4] - states[0, 2:4]) > 20.0
        turns.append(np.abs(np.diff(np.unwrap(states[:, 4]))).sum())
    assert moved_episodes >= 6
    assert len(sectors) == 8, sorted(sectors)  # pushes in every 45-degree sector
    assert np.median(turns) > 0.3  # and the T gets turned, not only translated
