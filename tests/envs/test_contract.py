"""The contract every aniso_envs env keeps, one parametrized test per property over every registered id:
spaces and dtypes, gymnasium's env checker, goal convention, numpy info, render modes, input checks,
seeded resets, the state API (round trip, identical continuation), the invisible goal and the seeded
data policy. What is specific to one env (its physics, reference constants, sampling ranges) is tested
in that env's file; every module's docstring examples run in tests/test_doctests.py."""

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import aniso_envs
from aniso_envs.base import GoalObservation
from aniso_envs.policies import make_policy

IDS = sorted(aniso_envs.ENV_IDS.values())
# (state S, proprio P, goal_state G, action A, max episode steps), as each module docstring states them.
SPECS = {
    "aniso_envs/TwoRoom-v0": (4, 2, 2, 2, 100),
    "aniso_envs/PushT-v0": (7, 4, 7, 2, 300),
    "aniso_envs/Reacher-v0": (4, 4, 2, 2, 200),
    "aniso_envs/Cube-v0": (25, 5, 3, 5, 200),
    "aniso_envs/PointMaze-UMaze-v0": (4, 4, 2, 2, 300),  # gymnasium-robotics' limits (test_pointmaze)
    "aniso_envs/PointMaze-Medium-v0": (4, 4, 2, 2, 600),
}
# Only TwoRoom bounds its observation spaces (positions in the image); the others' states hold unbounded
# quantities (PushT's kinematic agent, joint velocities), which gymnasium's env checker warns about.
BOUNDED_OBSERVATIONS = {"aniso_envs/TwoRoom-v0"}
# A state far outside each env's world (positions 1e6; see each module docstring for its limits).
WILD = {
    "aniso_envs/TwoRoom-v0": [1e6, 50.0, 60.0, 60.0],
    "aniso_envs/PushT-v0": [1e6, 100.0, 300.0, 300.0, 0.0, 0.0, 0.0],
    "aniso_envs/Reacher-v0": [0.0, 4.0, 0.0, 0.0],  # wrist 229 deg: past its 160 deg limit
    "aniso_envs/Cube-v0": np.r_[[0.4, 0.0, 5.0], np.zeros(3), [0.4, 0.0, 0.02, 1.0, 0, 0, 0], np.zeros(12)],
    "aniso_envs/PointMaze-UMaze-v0": [40.0, 0.0, 0.0, 0.0],
    "aniso_envs/PointMaze-Medium-v0": [0.0, 0.0, 1e3, 0.0],
}


# A fresh env per test: with mujoco 3.17's EGL backend an env kept alive while other instances of it are
# made and closed (the tests below do both) rendered stale frames in later tests (mujoco 3.11 did not).
@pytest.fixture(params=IDS)
def made(request):
    env = gym.make(request.param, resolution=16, disable_env_checker=True)
    yield request.param, env
    env.close()


def _make(env_id, **kwargs):
    kwargs.setdefault("resolution", 16)
    return gym.make(env_id, disable_env_checker=True, **kwargs)


def _assert_same_obs(a, b, what=""):
    assert set(a) == set(b), what
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=f"{what} {key}")


def _assert_same_steps(first, second):
    """Two lists of ``step`` results: identical observations, rewards, flags and info."""
    assert len(first) == len(second)
    for t, (a, b) in enumerate(zip(first, second)):
        _assert_same_obs(a[0], b[0], f"step {t}")
        assert a[1:4] == b[1:4] and a[4] == b[4], f"step {t}"


def _actions(env, n, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (n, *env.action_space.shape)).astype(np.float32)


def test_ids_cover_every_registered_env():
    assert set(WILD) == set(SPECS) == set(IDS)
    assert aniso_envs.ENV_IDS["pointmaze"] == "aniso_envs/PointMaze-UMaze-v0"


def test_info_holds_numpy_values_and_goal_keys(made):
    env_id, env = made
    obs, info = env.reset(seed=0)
    for o, i in [(obs, info), env.step(env.action_space.sample())[::4]]:
        flag = i["is_success"]
        assert isinstance(flag, np.ndarray) and flag.shape == () and flag.dtype == bool, env_id
        assert isinstance(i["outcome"], np.float64), env_id
        # what gymnasium's vector envs batch into typed arrays: an ndarray or an np.number
        assert all(isinstance(v, (np.ndarray, np.number)) for v in i.values())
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


@pytest.mark.parametrize("env_id", IDS)
def test_sync_vector_env_batches_the_info_into_typed_arrays(env_id):
    """gymnasium batches an ``np.bool_`` info value into an object array (np.bool_ is no np.number), which
    ``torch.as_tensor`` refuses; the envs' 0-d bool arrays batch to bool [num_envs]."""
    import torch

    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync", resolution=16)
    _, info = envs.reset(seed=0)
    for i in (info, envs.step(envs.action_space.sample())[4]):
        assert i["is_success"].dtype == bool and i["is_success"].shape == (2,), env_id
        assert i["outcome"].dtype == np.float64 and i["outcome"].shape == (2,), env_id
        assert torch.as_tensor(i["is_success"]).dtype == torch.bool
        assert torch.as_tensor(i["outcome"]).dtype == torch.float64
        if "success" in i:  # PointMaze: gymnasium-robotics' key, the same flag
            np.testing.assert_array_equal(i["success"], i["is_success"])
    envs.close()


def _render_then_step_an_async_vector_env(env_id):
    """The parent renders an env first (MuJoCo: an EGL context), then steps a spawn AsyncVectorEnv."""
    parent = gym.make(env_id, resolution=16)
    parent.reset(seed=0)
    assert parent.render().shape == (16, 16, 3)
    # make_vec hands the workers the EnvSpec (entry point "aniso_envs.<module>:<Class>"): a spawned
    # worker imports it without the registrations of the parent
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="async", vector_kwargs={"context": "spawn"},
                        resolution=16)
    try:
        obs, info = envs.reset(seed=0)
        assert obs["pixels"].shape == (2, 16, 16, 3) and info["is_success"].dtype == bool
        obs, _, _, _, info = envs.step(envs.action_space.sample())
        assert info["is_success"].dtype == bool and info["outcome"].dtype == np.float64
    finally:
        envs.close()
        parent.close()


@pytest.mark.timeout(120)
def test_spawn_async_vector_env_of_a_mujoco_env_after_the_parent_rendered():
    """A forked worker of a process that rendered with MuJoCo hangs (gymnasium's Reacher-v5 too); spawn
    workers start fresh interpreters: docs/environments.md tells users to pass ``context="spawn"``."""
    _render_then_step_an_async_vector_env("aniso_envs/Reacher-v0")


def test_render_mode_none_renders_nothing_but_keeps_pixels():
    for env_id in IDS:
        env = gym.make(env_id, resolution=16, render_mode=None, disable_env_checker=True)
        obs, _ = env.reset(seed=0)
        assert env.render() is None and obs["pixels"].shape == (16, 16, 3), env_id
        env.close()


@pytest.mark.parametrize("resolution", [3, 8, 15, 0, -1, 20.5, 64.5])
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



# ---- spaces, dtypes, registration ---------------------------------------------------------------------
@pytest.mark.parametrize("resolution", [64, 224])
@pytest.mark.parametrize("env_id", IDS)
def test_pixels_shape_dtype_and_space(env_id, resolution):
    n_state, n_proprio, n_goal, n_action, _ = SPECS[env_id]
    env = _make(env_id, resolution=resolution)
    env.action_space.seed(0)
    assert env.action_space.shape == (n_action,) and env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1.0) and np.all(env.action_space.high == 1.0)
    for step in range(2):  # after reset, after a step
        obs, info = env.reset(seed=1) if step == 0 else env.step(env.action_space.sample())[::4]
        assert obs["pixels"].shape == (resolution, resolution, 3) and obs["pixels"].dtype == np.uint8
        assert env.observation_space.contains(obs)
        assert obs["state"].shape == (n_state,) and obs["proprio"].shape == (n_proprio,)
        for key in ("goal_state", "achieved_goal", "desired_goal"):
            assert obs[key].shape == (n_goal,)
        assert all(obs[key].dtype == np.float64 for key in obs if key != "pixels")
        assert np.array_equal(env.render(), obs["pixels"])
        assert {"is_success", "outcome"} <= set(info)
    assert obs["pixels"].std() > 5  # not a blank frame
    goal_img = env.unwrapped.render_goal()
    assert goal_img.shape == (resolution, resolution, 3) and goal_img.dtype == np.uint8
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_registered_id_and_env_checker(env_id):
    env = gym.make(env_id, resolution=64)  # as users make it: with gymnasium's passive checker
    obs, _ = env.reset(seed=0)
    assert env.spec.id == env_id and env.spec.max_episode_steps == SPECS[env_id][4]
    assert obs["pixels"].shape == (64, 64, 3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    messages = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    # the only complaint allowed: an unbounded float space, and only where the env has one
    assert [m for m in messages if "infinity" not in m] == []
    assert bool(messages) == (env_id not in BOUNDED_OBSERVATIONS), messages
    env.close()


# ---- input checks --------------------------------------------------------------------------------------
def test_bad_actions_are_refused_or_clipped(made):
    env_id, env = made
    base, n_action = env.unwrapped, SPECS[env_id][3]
    env.reset(seed=0)
    for i, bad in ((0, np.nan), (0, np.inf), (n_action - 1, -np.inf)):
        action = np.zeros(n_action)
        action[i] = bad
        with pytest.raises(ValueError, match="NaN or inf"):
            env.step(action)
    with pytest.raises(ValueError, match=rf"action must have shape \({n_action},\)"):
        env.step(np.zeros(n_action + 1))
    # out-of-range values are clipped to [-1, 1]: the same step as the saturated action
    big = np.array([3.0, -7.0, 2.0, 9.0, -4.0])[:n_action]
    saved = base.get_state()
    base.set_state(saved)
    clipped = env.step(big)
    base.set_state(saved)
    _assert_same_steps([clipped], [env.step(np.clip(big, -1.0, 1.0))])


def test_wrong_shape_state_names_the_expected_shape(made):
    env_id, env = made
    base = env.unwrapped
    n_state, _, n_goal, _, _ = SPECS[env_id]
    env.reset(seed=0)
    for size in (n_state - 1, n_state + 1):
        with pytest.raises(ValueError, match=rf"state must have shape \({n_state},\)"):
            base.set_state(np.zeros(size))
        with pytest.raises(ValueError, match=rf"state must have shape \({n_state},\)"):
            env.reset(options={"state": np.zeros(size)})
    for size in (n_goal - 1, n_goal + 1):
        with pytest.raises(ValueError, match=rf"goal_state must have shape \({n_goal},\)"):
            base.set_goal_state(np.zeros(size))
        with pytest.raises(ValueError, match=rf"goal_state must have shape \({n_goal},\)"):
            env.reset(options={"goal_state": np.zeros(size)})
    with pytest.raises(ValueError, match="NaN"):
        base.set_goal_state(np.full(n_goal, np.nan))


# ---- seeding and the state API -------------------------------------------------------------------------
def test_seeded_reset_is_deterministic(made):
    env_id, env = made
    other = _make(env_id)
    first, info = env.reset(seed=7)
    again, info_again = other.reset(seed=7)  # another instance, another history
    _assert_same_obs(first, again)
    assert info == info_again
    actions = _actions(env, 3)
    _assert_same_steps([env.step(a) for a in actions], [other.step(a) for a in actions])
    _assert_same_obs(env.reset(seed=7)[0], first)  # the same instance after steps
    assert not np.array_equal(env.reset(seed=8)[0]["state"], first["state"])
    other.close()


def test_state_round_trip_and_continuation(made):
    """``set_state(get_state())`` restores the env exactly: the same steps follow, in this env and in
    another instance with another history (set_state depends on the state alone)."""
    env_id, env = made
    base = env.unwrapped
    env.reset(seed=4)
    for a in _actions(env, 20, seed=1):  # random forces: contacts in the envs that have them
        env.step(a)
    saved, goal = base.get_state(), base.get_goal_state()
    actions = _actions(env, 10, seed=2)
    first = [env.step(a) for a in actions]
    obs = base.set_state(saved)
    np.testing.assert_array_equal(obs["state"], saved)
    np.testing.assert_array_equal(base.get_state(), saved)
    _assert_same_steps(first, [env.step(a) for a in actions])

    other = _make(env_id)
    other.reset(seed=5)
    for a in _actions(other, 5, seed=3):
        other.step(a)
    other.unwrapped.set_goal_state(goal)
    _assert_same_obs(other.unwrapped.set_state(saved), base.set_state(saved))
    _assert_same_steps([other.step(a) for a in actions], [env.step(a) for a in actions])
    other.close()


def test_render_goal_restores_the_env_and_the_goal_is_invisible(made):
    """The goal is shown only by ``render_goal`` (planning gets it as an image): it is not drawn in the
    frames, and rendering it leaves the env as it was."""
    env_id, env = made
    base = env.unwrapped
    obs, _ = env.reset(seed=2)
    saved = base.get_state()
    goal_img = base.render_goal()
    np.testing.assert_array_equal(base.get_state(), saved)
    np.testing.assert_array_equal(env.render(), obs["pixels"])
    assert np.abs(goal_img.astype(int) - obs["pixels"]).sum() > 0  # the goal configuration is drawn
    other_goal = env.reset(seed=9)[0]["goal_state"]
    obs, _ = env.reset(seed=2)
    assert not np.array_equal(other_goal, obs["goal_state"])
    base.set_goal_state(other_goal)
    np.testing.assert_array_equal(env.render(), obs["pixels"])


# ---- the scripted data policy of every id ----------------------------------------------------------------
@pytest.mark.parametrize("env_id", IDS)
def test_policy_actions_are_float32_in_bounds_and_seeded(env_id):
    env = _make(env_id)

    def rollout(seed):
        policy = make_policy(env_id, env.action_space, seed=seed)
        obs, _ = env.reset(seed=0)
        policy.reset(obs)
        actions = []
        for _ in range(30):
            actions.append(policy(obs))
            obs, *_ = env.step(actions[-1])
        return np.array(actions)

    a1, a2, a3 = rollout(3), rollout(3), rollout(4)
    assert a1.dtype == np.float32 and a1.shape == (30, SPECS[env_id][3])
    assert np.all(np.abs(a1) <= 1.0)
    np.testing.assert_array_equal(a1, a2)  # same seed, same episode: same actions
    assert not np.array_equal(a1, a3)
    env.close()
