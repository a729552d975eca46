"""The contract every aniso_envs env keeps: goal convention, numpy info, render modes, input checks."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import aniso_envs
from aniso_envs.base import GoalObservation

IDS = sorted(aniso_envs.ENV_IDS.values())
# A state far outside each env's world (positions 1e6; see each module docstring for its limits).
WILD = {
    "aniso_envs/TwoRoom-v0": [1e6, 50.0, 60.0, 60.0],
    "aniso_envs/PushT-v0": [1e6, 100.0, 300.0, 300.0, 0.0, 0.0, 0.0],
    "aniso_envs/Reacher-v0": [0.0, 4.0, 0.0, 0.0],  # wrist 229 deg: past its 160 deg limit
    "aniso_envs/Cube-v0": np.r_[[0.4, 0.0, 5.0], np.zeros(3), [0.4, 0.0, 0.02, 1.0, 0, 0, 0], np.zeros(12)],
    "aniso_envs/PointMaze-UMaze-v0": [40.0, 0.0, 0.0, 0.0],
    "aniso_envs/PointMaze-Medium-v0": [0.0, 0.0, 1e3, 0.0],
}


@pytest.fixture(scope="module", params=IDS)
def made(request):
    env = gym.make(request.param, resolution=16, disable_env_checker=True)
    yield request.param, env
    env.close()


def test_ids_cover_every_registered_env():
    assert set(WILD) == set(IDS)
    assert aniso_envs.ENV_IDS["pointmaze"] == "aniso_envs/PointMaze-UMaze-v0"


def test_info_holds_numpy_scalars_and_goal_keys(made):
    env_id, env = made
    obs, info = env.reset(seed=0)
    for o, i in [(obs, info), env.step(env.action_space.sample())[::4]]:
        assert isinstance(i["is_success"], np.bool_) and isinstance(i["outcome"], np.float64), env_id
        assert all(isinstance(v, np.generic) for v in i.values())
        assert np.array_equal(o["desired_goal"], o["goal_state"])
        assert o["achieved_goal"].shape == o["goal_state"].shape
        np.testing.assert_array_equal(o["achieved_goal"], env.unwrapped.goal_state_from_state(o["state"]))


def test_step_reward_and_flags_are_the_vectorised_goal_functions(made):
    env_id, env = made
    base = env.unwrapped
    env.reset(seed=1)
    achieved, desired = [], []
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        a, d = obs["achieved_goal"], obs["desired_goal"]
        assert reward == base.compute_reward(a, d, info)
        assert terminated == base.compute_terminated(a, d, info) and not base.compute_truncated(a, d, info)
        assert info["outcome"] == pytest.approx(float(base.compute_outcome(a, d)), rel=1e-12)
        achieved.append(a)
        desired.append(d)
    a, d = np.stack(achieved), np.stack(desired)
    # HER relabelling: the batch [5] with every step's own achieved goal as the goal succeeds
    assert base.compute_reward(a, d, None).shape == (5,)
    assert np.all(base.compute_success(a, a)) and base.compute_terminated(a, a, None).shape == (5,)
    assert base.compute_truncated(a[None], d[None], None).shape == (1, 5)


def test_torchrl_default_info_reader_reads_the_info(made):
    """TorchRL's stock reader calls .dtype on each value: Python bools failed."""
    from torchrl.envs import GymEnv
    from torchrl.envs.gym_like import default_info_dict_reader

    env_id, _ = made
    env = GymEnv(env_id, resolution=16)
    env.set_info_dict_reader(default_info_dict_reader(["is_success", "outcome"]))
    td = env.rollout(3)
    assert td["next", "is_success"].shape[0] == 3 and td["next", "outcome"].dtype.is_floating_point
    env.close()


def test_render_mode_none_renders_nothing_but_keeps_pixels():
    for env_id in IDS:
        env = gym.make(env_id, resolution=16, render_mode=None, disable_env_checker=True)
        obs, _ = env.reset(seed=0)
        assert env.render() is None and obs["pixels"].shape == (16, 16, 3), env_id
        env.close()


@pytest.mark.parametrize("resolution", [3, 15, 0, -1, 20.5])
def test_too_small_or_fractional_resolution_is_refused(resolution):
    for env_id in IDS:
        with pytest.raises(ValueError, match="resolution"):
            gym.make(env_id, resolution=resolution)


def test_wildly_out_of_bounds_state_is_refused(made):
    env_id, env = made
    env.reset(seed=0)
    with pytest.raises(ValueError, match="far outside"):
        env.unwrapped.set_state(np.asarray(WILD[env_id], dtype=np.float64))
    with pytest.raises(ValueError, match="NaN"):
        env.unwrapped.set_state(np.full(env.unwrapped.state_dim, np.nan))


def test_states_of_the_env_itself_pass_the_bounds(made):
    env_id, env = made
    obs, _ = env.reset(seed=3)
    for _ in range(20):
        obs, *_ = env.step(env.action_space.sample())
    env.unwrapped.set_state(obs["state"])  # no error


def test_movable_object_api_or_a_clear_refusal(made):
    """PushT and Cube name their movable object (``object_xy``); the other envs refuse the object API."""
    env_id, env = made
    base = env.unwrapped
    obs, _ = env.reset(seed=2)
    assert (base.object_xy is not None) == (env_id in ("aniso_envs/PushT-v0", "aniso_envs/Cube-v0"))
    if base.object_xy is None:
        assert base.object_half_width is None
        with pytest.raises(NotImplementedError, match="object"):
            base.with_object_xy(obs["state"], [0.0, 0.0])
        with pytest.raises(NotImplementedError, match="object"):
            base.resting_state(obs["state"])
        return
    rest = base.resting_state(obs["state"])
    moved = base.with_object_xy(rest, rest[base.object_xy] + 0.5 * base.object_half_width)
    np.testing.assert_allclose(base.set_state(moved)["state"], moved, rtol=0, atol=1e-9)


def test_goal_observation_wrapper_adds_the_observation_key():
    env = GoalObservation(gym.make("aniso_envs/TwoRoom-v0", resolution=16))
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs["observation"], obs["state"])
    assert env.observation_space.contains(obs)
    assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], {}) == -obs_outcome(obs)


def obs_outcome(obs):
    return np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"]) / 16.0


def test_module_prefixed_id_works_in_a_fresh_interpreter():
    """gymnasium >= 1.0 loads no plugins: ``module:id`` imports aniso_envs itself."""
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('aniso_envs:aniso_envs/TwoRoom-v0', resolution=16)\n"
        "obs, _ = env.reset(seed=0)\n"
        "assert obs['pixels'].shape == (16, 16, 3)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_base_docstring_example():
    import doctest

    import aniso_envs.base as base_module

    assert doctest.testmod(base_module).failed == 0
