"""PushT: physics constants, zero-damping pushing, PD agent, success rule, state API and bad input."""

import doctest
import math

import gymnasium as gym
import numpy as np
import pymunk
import pytest

import aniso_envs
import aniso_envs.pusht as pusht_module
from aniso_envs.pusht import PushTEnv

# Agent left of the T's bar (bar x in [240, 360], y in [300, 330] at angle 0), not touching it.
BESIDE_BAR = np.array([200.0, 315.0, 300.0, 300.0, 0.0, 0.0, 0.0])


@pytest.fixture
def env():
    e = PushTEnv(resolution=64)
    e.reset(seed=0)
    return e


def _block_pose(obs):
    return obs["state"][2:5].copy()


@pytest.mark.parametrize("resolution", [64, 224])
def test_pixels_shape_dtype_and_space(resolution):
    env = PushTEnv(resolution=resolution)
    obs, _ = env.reset(seed=1)
    assert obs["pixels"].shape == (resolution, resolution, 3) and obs["pixels"].dtype == np.uint8
    assert env.observation_space.contains(obs)
    assert obs["state"].shape == (7,) and obs["proprio"].shape == (4,) and obs["goal_state"].shape == (7,)
    assert np.array_equal(obs["proprio"], obs["state"][[0, 1, 5, 6]])
    assert np.array_equal(env.render(), obs["pixels"])


def test_rendering_draws_agent_and_block_where_they_are():
    env = PushTEnv(resolution=512)  # scale 1: thin features have pure colours
    img = env.set_state([100.0, 400.0, 300.0, 150.0, 0.0, 0.0, 0.0])["pixels"].astype(int)

    def px(x, y):
        return img[y, x]

    assert tuple(px(100, 400)) == (78, 126, 255)  # inner disk of the agent: RoyalBlue x 1.2
    assert tuple(px(100 + 13, 400)) == (65, 105, 225)  # the RoyalBlue ring (r 11..15)
    assert tuple(px(300, 150 + 70)) == (142, 163, 183)  # inside the stem: LightSlateGray x 1.2
    assert tuple(px(300, 150 + 30)) == (119, 136, 153)  # the outline across the bar/stem junction
    assert tuple(px(256, 256)) == (144, 238, 144)  # the fixed light-green decoration T
    assert tuple(px(40, 40)) == (255, 255, 255)


def test_physics_constants(env):
    space, block, agent = env._space, env._block, env._agent
    assert space.damping == 0.0 and tuple(space.gravity) == (0.0, 0.0) and space.iterations == 10
    assert block.mass == 1.0 and block.moment == 3000.0 and tuple(block.center_of_gravity) == (0.0, 45.0)
    assert agent.body_type == pymunk.Body.KINEMATIC
    circles = [s for s in space.shapes if isinstance(s, pymunk.Circle)]
    assert len(circles) == 1 and circles[0].radius == 15.0
    assert all(s.friction == 0.0 and s.elasticity == 0.0 for s in space.shapes)
    walls = [s for s in space.shapes if isinstance(s, pymunk.Segment)]
    assert len(walls) == 4 and all(w.radius == 2.0 for w in walls)


def test_agent_follows_the_pd_law(env):
    env.set_state([100.0, 100.0, 300.0, 300.0, 0.0, 0.0, 0.0])
    obs, *_ = env.step([1.0, -0.5])
    # Reference recurrence per substep: v += (100 (target - p) - 20 v) dt; p += v dt.
    p, v = np.array([100.0, 100.0]), np.zeros(2)
    target = p + 100.0 * np.array([1.0, -0.5])
    for _ in range(10):
        v = v + (100.0 * (target - p) - 20.0 * v) * 0.01
        p = p + v * 0.01
    np.testing.assert_allclose(obs["state"][[0, 1]], p, atol=1e-9)
    np.testing.assert_allclose(obs["state"][[5, 6]], v, atol=1e-9)


def test_kinematic_agent_passes_through_walls(env):
    env.set_state([480.0, 256.0, 200.0, 200.0, 0.0, 0.0, 0.0])
    for _ in range(3):
        obs, *_ = env.step([1.0, 0.0])
    assert obs["proprio"][0] > 520.0


def test_t_moves_only_while_pushed(env):
    obs = env.set_state(BESIDE_BAR)
    start = _block_pose(obs)
    for _ in range(4):  # push right into the bar's left end
        obs, *_ = env.step([1.0, 0.0])
    pushed = _block_pose(obs)
    assert pushed[0] - start[0] > 20.0
    for _ in range(3):  # back off: contact ends
        obs, *_ = env.step([-1.0, 0.0])
    assert min(s.point_query(env._agent.position).distance for s in env._block.shapes) > 30.0
    # Zero damping: without contact the block has no velocity left and its pose stays put exactly.
    assert tuple(env._block.velocity) == (0.0, 0.0) and env._block.angular_velocity == 0.0
    rest = _block_pose(obs)
    for action in ([-1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [0.5, -1.0]):
        obs, *_ = env.step(action)
        assert np.array_equal(_block_pose(obs), rest)


def test_success_needs_position_and_angle(env):
    goal = np.array([100.0, 100.0, 250.0, 250.0, 1.0, 0.0, 0.0])
    env.set_goal_state(goal)
    tol = math.pi / 9

    def state(da=0.0, dx_agent=0.0, dy_block=0.0):
        return goal + np.array([dx_agent, 0.0, 0.0, dy_block, da, 5.0, -5.0])  # velocity is ignored

    assert env.outcome(state()) == 0.0
    assert env.outcome(state(da=tol - 0.01)) < 1.0
    assert env.outcome(state(da=tol + 0.01)) > 1.0  # position perfect, angle off: failure
    assert env.outcome(state(dx_agent=19.0)) < 1.0
    assert env.outcome(state(dx_agent=21.0)) > 1.0  # angle perfect, position off: failure
    # The position test is the 4-D norm of (agent xy, block xy): 15 and 15 -> 21.2 px > 20 px.
    assert env.outcome(state(dx_agent=15.0, dy_block=15.0)) == pytest.approx(math.hypot(15, 15) / 20)
    # Angles wrap: 0.05 vs 2 pi - 0.05 is an error of 0.1 rad.
    wrapped = env.outcome(np.r_[goal[:4], 0.05, 0, 0], np.r_[goal[:4], 2 * math.pi - 0.05, 0, 0])
    assert wrapped == pytest.approx(0.1 / tol)
    assert env.outcome(state(da=0.2, dx_agent=10.0)) == pytest.approx(max(10 / 20, 0.2 / tol))
    # The env's own test agrees with the outcome scalar.
    env.set_state(state(da=tol - 0.01))
    assert env.is_success()
    info = env.step([0.0, 0.0])[4]
    assert info["is_success"] == (info["outcome"] < 1.0)
    env.set_state(state(da=tol + 0.01))
    assert not env.is_success()


def test_info_and_terminate_on_success():
    env = PushTEnv(resolution=64, terminate_on_success=True)
    goal = [100.0, 100.0, 300.0, 300.0, 0.5, 0.0, 0.0]
    obs, info = env.reset(options={"state": goal, "goal_state": goal})
    assert info["is_success"] is True and info["outcome"] == 0.0
    _, reward, terminated, truncated, info = env.step([0.0, 0.0])
    assert terminated and not truncated and reward == -info["outcome"]
    assert set(info) >= {"is_success", "outcome"}
    plain = PushTEnv(resolution=64)
    plain.reset(options={"state": goal, "goal_state": goal})
    assert plain.step([0.0, 0.0])[2] is False


def test_set_state_round_trip_exact(env):
    rng = np.random.default_rng(0)
    for _ in range(50):
        s = np.r_[rng.uniform(0, 512, 2), rng.uniform(100, 400, 2), rng.uniform(0, 2 * math.pi)]
        s = np.r_[s, rng.normal(0, 50, 2)]
        got = env.set_state(s)["state"]
        # No drift from the settling step; only float64 rounding of the CoG transform (~1e-13 px).
        np.testing.assert_allclose(got, s, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(got[[0, 1, 4, 5, 6]], s[[0, 1, 4, 5, 6]])
    # Angle before position: a new angle must not move the body origin (it would by R * cog otherwise).
    env.set_state([50.0, 50.0, 200.0, 200.0, 0.0, 0.0, 0.0])
    got = env.set_state([50.0, 50.0, 200.0, 200.0, 2.0, 0.0, 0.0])["state"]
    np.testing.assert_allclose(got[2:4], [200.0, 200.0], atol=1e-9)


def test_set_state_does_not_depend_on_history():
    a, b = PushTEnv(resolution=64), PushTEnv(resolution=64)
    a.reset(seed=0)
    b.reset(seed=5)
    for _ in range(5):
        b.step(b.action_space.sample())
    s = BESIDE_BAR + np.array([0, 0, 0, 0, 0, 40.0, 0])
    oa, ob = a.set_state(s), b.set_state(s)
    b.set_goal_state(a.get_goal_state())
    for _ in range(5):
        oa, ob = a.step([0.8, 0.1])[0], b.step([0.8, 0.1])[0]
    assert all(np.array_equal(oa[k], ob[k]) for k in oa)


def test_reset_is_deterministic_and_samples_the_reference_ranges():
    a, b = PushTEnv(resolution=64), PushTEnv(resolution=64)
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    assert all(np.array_equal(oa[k], ob[k]) for k in oa)
    assert not np.array_equal(a.reset(seed=4)[0]["state"], oa["state"])
    states = np.array([a.reset(seed=s)[0]["state"] for s in range(100)])
    assert states[:, :2].min() >= 50 and states[:, :2].max() <= 450
    assert states[:, 2:4].min() >= 100 and states[:, 2:4].max() <= 400
    assert states[:, 4].min() >= 0 and states[:, 4].max() < 2 * math.pi and np.all(states[:, 5:] == 0)


def test_render_goal_draws_the_goal_configuration(env):
    goal = np.array([120.0, 380.0, 260.0, 220.0, 2.5, 0.0, 0.0])
    env.set_goal_state(goal)
    reference = PushTEnv(resolution=64)
    assert np.array_equal(env.render_goal(), reference.set_state(goal)["pixels"])
    assert np.array_equal(env.get_goal_state(), goal)


def test_bad_actions(env):
    with pytest.raises(ValueError, match="NaN"):
        env.step([0.0, np.nan])
    s = BESIDE_BAR
    env.set_state(s)
    big = env.step([3.0, -7.0])[0]["state"]
    env.set_state(s)
    unit = env.step([1.0, -1.0])[0]["state"]
    assert np.array_equal(big, unit)


def test_wrong_shape_state_names_the_expected_shape(env):
    with pytest.raises(ValueError, match=r"\(7,\)"):
        env.set_state(np.zeros(5))
    with pytest.raises(ValueError, match=r"\(7,\)"):
        env.set_goal_state(np.zeros(5))
    with pytest.raises(ValueError, match=r"\(7,\)"):
        env.reset(options={"state": np.zeros(4)})


def test_registered_id_and_env_checker():
    env = gym.make(aniso_envs.ENV_IDS["pusht"], resolution=64)
    obs, _ = env.reset(seed=0)
    assert obs["pixels"].shape == (64, 64, 3) and env.spec.max_episode_steps == 300
    from gymnasium.utils.env_checker import check_env

    with pytest.warns(UserWarning, match="infinity"):  # positions are unbounded (kinematic agent)
        check_env(env.unwrapped, skip_render_check=True)


def test_docstring_example_runs():
    assert doctest.testmod(pusht_module).failed == 0
