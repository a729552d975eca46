"""PointMaze: gymnasium-robotics' dynamics bit for bit, pixels, reset options, the waypoint data policy.

The generic checks (spaces, env checker, bad input, seeded reset, state round trip) are in test_contract.
"""

import contextlib
import io

import gymnasium as gym
import numpy as np
import pytest

import aniso_envs
from aniso_envs._maze_policy import MazeWaypointPolicy
from aniso_envs.pointmaze import PointMazeEnv
from aniso_envs.policies import make_policy

with contextlib.redirect_stderr(io.StringIO()):
    import gymnasium_robotics  # noqa: F401  (registers PointMaze_*-v3)


@pytest.fixture
def env():
    e = PointMazeEnv(resolution=64, pixels=False)
    e.reset(seed=0)
    yield e
    e.close()


@pytest.mark.parametrize("ours,reference", [("aniso_envs/PointMaze-UMaze-v0", "PointMaze_UMaze-v3"),
                                            ("aniso_envs/PointMaze-Medium-v0", "PointMaze_Medium-v3")])
def test_episodes_equal_gymnasium_robotics_bit_for_bit(ours, reference):
    a_env = gym.make(ours, resolution=16, pixels=False)
    b_env = gym.make(reference)
    assert a_env.spec.max_episode_steps == b_env.spec.max_episode_steps
    for seed in range(2):
        a, _ = a_env.reset(seed=seed)
        b, _ = b_env.reset(seed=seed)
        np.testing.assert_array_equal(a["state"], b["observation"])
        np.testing.assert_array_equal(a["desired_goal"], b["desired_goal"])
        rng = np.random.default_rng(seed)
        for _ in range(150):  # random forces: many wall contacts
            action = rng.uniform(-1, 1, 2).astype(np.float32)
            a, ra, _, ta, ia = a_env.step(action)
            b, rb, _, tb, ib = b_env.step(action)
            np.testing.assert_array_equal(a["state"], b["observation"])
            assert ra == rb and bool(ia["is_success"]) == ib["success"]
    a_env.close()
    b_env.close()


RING = [[1, 1, 1, 1, 1], [1, 0, 0, 0, 1], [1, 0, 1, 0, 1], [1, 0, 0, 0, 1], [1, 1, 1, 1, 1]]


@pytest.mark.parametrize("kwargs", [{"continuing_task": True, "reset_target": True}, {"continuing_task": False},
                                    {"maze_map": RING}, {"maze_map": RING, "reset_target": True}],
                         ids=["reset_target", "episodic", "custom_map", "custom_map_reset_target"])
def test_gymnasium_robotics_keywords_give_its_episodes(kwargs):
    """The keywords of ``PointMaze_UMaze-v3`` are taken with its meaning: the same episodes bit for bit,
    through goals reached (the ball is put on the goal: a reached goal is redrawn, or the episode ends)."""
    a_env = gym.make("aniso_envs/PointMaze-UMaze-v0", resolution=16, pixels=False, **kwargs)
    b_env = gym.make("PointMaze_UMaze-v3", **kwargs)
    redrawn = terminated_at_goal = 0
    for seed in range(2):
        a, ia = a_env.reset(seed=seed)
        b, ib = b_env.reset(seed=seed)
        np.testing.assert_array_equal(a["state"], b["observation"])
        np.testing.assert_array_equal(a["desired_goal"], b["desired_goal"])
        assert bool(ia["success"]) == bool(ia["is_success"]) == ib["success"]
        rng = np.random.default_rng(seed)
        for t in range(60):
            if t in (10, 40):  # onto the goal, at rest (both envs: qpos, qvel, mj_forward)
                goal = a_env.unwrapped.get_goal_state()
                a_env.unwrapped.set_state([*goal, 0.0, 0.0])
                b_env.unwrapped.point_env.set_state(goal.copy(), np.zeros(2))
            action = rng.uniform(-1, 1, 2).astype(np.float32)
            goal_before = a_env.unwrapped.get_goal_state()
            a, ra, da, ta, ia = a_env.step(action)
            b, rb, db, tb, ib = b_env.step(action)
            np.testing.assert_array_equal(a["state"], b["observation"])
            np.testing.assert_array_equal(a["desired_goal"], b["desired_goal"])
            np.testing.assert_array_equal(a_env.unwrapped.get_goal_state(), b_env.unwrapped.goal)
            assert (ra, da, ta) == (rb, db, tb)
            assert bool(ia["success"]) == bool(ia["is_success"]) == ib["success"]
            redrawn += not np.array_equal(goal_before, a_env.unwrapped.get_goal_state())
            terminated_at_goal += da
            if da:
                break
    # not vacuous: the goal was reached at t = 10 of every episode
    if kwargs.get("reset_target"):
        assert redrawn >= 2
    else:
        assert redrawn == 0
    assert terminated_at_goal == (2 if kwargs.get("continuing_task") is False else 0)
    a_env.close()
    b_env.close()


def test_keyword_conflicts_and_bad_maps_are_refused():
    with pytest.raises(ValueError, match="contradicts continuing_task"):
        PointMazeEnv(resolution=16, terminate_on_success=True, continuing_task=True)
    assert PointMazeEnv(resolution=16, terminate_on_success=True, continuing_task=False).terminate_on_success
    assert not PointMazeEnv(resolution=16).terminate_on_success  # the default: a continuing task
    with pytest.raises(ValueError, match="rectangular"):
        PointMazeEnv(resolution=16, maze_map=[[1, 1, 1], [1, 0, 0, 1], [1, 1, 1]])
    with pytest.raises(ValueError, match=r"maze_map\[1\]\[1\] = 'x'"):
        PointMazeEnv(resolution=16, maze_map=[[1, 1, 1], [1, "x", 1], [1, 1, 1]])
    # one free cell: gymnasium-robotics' reset would redraw the start forever
    with pytest.raises(ValueError, match="start cell"):
        PointMazeEnv(resolution=16, maze_map=[[1, 1, 1], [1, 0, 1], [1, 1, 1]])
    env = PointMazeEnv(resolution=16, maze="medium", maze_map=RING)  # the map wins, as in gymnasium-robotics
    assert env.maze_name == "custom" and env.maze_map == RING
    env.close()


def test_pixels_top_down_view_and_hidden_goal():
    env = PointMazeEnv(resolution=64)
    obs, _ = env.reset(seed=0, options={"state": [-1.0, 1.0, 0.0, 0.0], "goal_state": [1.0, -1.0]})
    img = obs["pixels"].astype(int)
    ball = np.argwhere((img[..., 1] > 120) & (img[..., 0] < 110))  # the green ball (0.3, 0.6, 0.3)
    # UMaze interior spans [-1.5, 1.5] m (+0.15 m margin) over 64 px: x = -1 -> col ~12, y = +1 -> row ~12
    assert np.abs(ball.mean(0) - [12.6, 12.6]).max() < 2.0
    assert not np.any((img[..., 0] > 200) & (img[..., 1] < 80))  # no red goal marker
    env.set_goal_state([0.5, 1.0])
    np.testing.assert_array_equal(env.render(), obs["pixels"])  # the goal is invisible
    goal_img = env.render_goal()
    assert np.abs(goal_img.astype(int) - img).sum() > 0
    at_goal = env.set_state([0.5, 1.0, 0.0, 0.0])["pixels"]
    np.testing.assert_array_equal(at_goal, goal_img)
    env.close()


def test_success_radius_and_outcome(env):
    env.set_goal_state([1.0, 1.0])
    for dx, expected in ((0.44, True), (0.46, False)):
        obs = env.set_state([1.0 + dx, 1.0, 0.0, 0.0])
        assert env.is_success() is expected
        assert env.outcome() == pytest.approx(dx / 0.45)
        assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], {}) == float(expected)


def test_reset_options(env):
    obs, info = env.reset(seed=3, options={"state": [0.1, 0.2, 0.0, 0.0], "goal_state": [0.3, 0.2]})
    assert obs["state"].tolist() == [0.1, 0.2, 0.0, 0.0] and obs["goal_state"].tolist() == [0.3, 0.2]
    assert info["is_success"] and info["is_success"].dtype == bool and info["is_success"].shape == ()
    obs, _ = env.reset(seed=3, options={"goal_cell": (1, 1), "reset_cell": (3, 1)})
    assert np.abs(obs["goal_state"] - [-1.0, 1.0]).max() <= 0.25  # cell centre + gymnasium-robotics' noise
    assert np.abs(obs["state"][:2] - [-1.0, -1.0]).max() <= 0.25


def test_umaze_bounds_and_unknown_mazes_are_refused(env):
    with pytest.raises(ValueError, match="far outside"):
        env.set_state([0.0, 3.1, 0.0, 0.0])  # UMaze outer walls end at 2.5 m
    with pytest.raises(ValueError, match="maze"):
        PointMazeEnv(maze="large")


@pytest.mark.parametrize("name,maze", [("pointmaze", "umaze"), ("pointmaze_medium", "medium")])
def test_waypoint_policy_reaches_the_goal_through_the_maze(name, maze):
    env = gym.make(aniso_envs.ENV_IDS[name], resolution=16, pixels=False)
    limit = env.spec.max_episode_steps
    reached = 0
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        policy = make_policy(name, env.action_space, seed=seed)
        assert isinstance(policy, MazeWaypointPolicy) and policy.free.shape == (len(env.unwrapped.maze_map),) * 2
        policy.reset(obs)
        for _ in range(limit):
            action = policy(obs)
            assert action.dtype == np.float32 and np.all(np.abs(action) <= 1)
            obs, _, _, truncated, info = env.step(action)
            if info["is_success"]:
                reached += 1
                break
    assert reached == 6  # measured: 40 / 40 episodes reach the env goal (UMaze by step ~120, Medium ~190)
    env.close()


def test_policy_shortest_path_waypoints():
    from gymnasium import spaces

    policy = MazeWaypointPolicy(spaces.Box(-1, 1, (2,), np.float32), seed=0, maze="umaze")
    policy.target = np.array([-1.0, -1.0])  # bottom-left cell (3, 1); start top-left cell (1, 1)
    # the U: right along the top row, down the right column, left along the bottom row
    assert policy.waypoint(np.array([-1.0, 1.0])).tolist() == [0.0, 1.0]
    assert policy.waypoint(np.array([1.0, 1.0])).tolist() == [1.0, 0.0]
    assert policy.waypoint(np.array([0.0, -1.0])).tolist() == [-1.0, -1.0]
    assert policy.distances((3, 1))[1, 1] == 6
