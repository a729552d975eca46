"""PushT: physics constants, zero-damping pushing, PD agent, success rule, its state layout and ranges.

The generic checks (spaces, env checker, bad input, seeded reset, state round trip) are in test_contract.
"""

import math

import numpy as np
import pymunk
import pytest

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


def test_proprio_is_the_agent_part_of_the_state():
    obs, _ = PushTEnv(resolution=64).reset(seed=1)
    assert np.array_equal(obs["proprio"], obs["state"][[0, 1, 5, 6]])  # agent x, y, vx, vy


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
    assert info["is_success"] and info["outcome"] == 0.0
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


def test_set_state_does_not_depend_on_history_while_pushing_the_t():
    """test_contract's round trip with random actions, here through a push (contacts, agent velocity)."""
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


def test_reset_samples_the_reference_ranges():
    a = PushTEnv(resolution=64)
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


# ---- walls: the reference's construction, restated (stable-worldmodel PushT ``_setup``) ------------
REF_WALLS = [((5, 506), (5, 5)), ((5, 5), (506, 5)), ((506, 5), (506, 506)), ((5, 506), (506, 506))]


def _reference_rollout(state, actions):
    """The reference: walls from its list, then the agent, then the T (bodies created at their pose,
    T vertices in its order), ``_set_state`` (settling step), then its PD step loop."""
    space = pymunk.Space()
    space.gravity, space.damping = (0, 0), 0
    space.add(*[pymunk.Segment(space.static_body, a, b, 2) for a, b in REF_WALLS])
    agent = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
    agent.position = tuple(state[:2])
    space.add(agent, pymunk.Circle(agent, 0.375 * 40))
    bar = [(-60, 30), (60, 30), (60, 0), (-60, 0)]
    stem = [(-15, 30), (-15, 120), (15, 120), (15, 30)]
    block = pymunk.Body(1, 2 * pymunk.moment_for_poly(1, vertices=bar))
    s1, s2 = pymunk.Poly(block, bar), pymunk.Poly(block, stem)
    block.center_of_gravity = (s1.center_of_gravity + s2.center_of_gravity) / 2
    block.position, block.angle = tuple(state[2:4]), state[4]
    space.add(block, s1, s2)
    agent.velocity, agent.position = (0, 0), tuple(state[:2])
    block.angle, block.position = state[4], tuple(state[2:4])
    space.step(0.01)
    out = []
    for a in actions:
        target = agent.position + pymunk.Vec2d(*a) * 100
        for _ in range(10):
            agent.velocity += (100 * (target - agent.position) + 20 * (pymunk.Vec2d(0, 0) - agent.velocity)) * 0.01
            space.step(0.01)
        out.append([*agent.position, *block.position, block.angle % (2 * math.pi), *agent.velocity])
    return np.array(out)


def _against_wall(rng, side):
    """A T touching (or pressed up to 3 px into) wall ``side`` and an agent behind it pushing into it."""
    angle = rng.uniform(0, 2 * math.pi)
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    corners = np.array(pusht_module.T_BAR + pusht_module.T_STEM) @ rot.T
    bx, by = rng.uniform(150, 350, 2)
    pen = rng.uniform(-2, 3)
    bx = {0: 7 - corners[:, 0].min() - pen, 1: 504 - corners[:, 0].max() + pen}.get(side, bx)
    by = {2: 7 - corners[:, 1].min() - pen, 3: 504 - corners[:, 1].max() + pen}.get(side, by)
    push = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]][side], dtype=float)
    cog = np.array([bx, by]) + rot @ np.array([0.0, 45.0])
    actions = [np.clip(0.5 * push + rng.normal(0, 0.3, 2), -1, 1) for _ in range(20)]
    return np.array([*(cog - 110 * push), bx, by, angle, 0.0, 0.0]), actions


@pytest.mark.parametrize("side", ["left", "right", "top", "bottom"])
def test_block_pushed_into_each_wall_is_bit_exact_with_the_reference_construction(side):
    """With the segment ring in another order (and bodies added after the walls in one call, then
    moved), 11 of these 160 wall pushes left bit-exactness, by up to 53 px within 20 steps."""
    rng = np.random.default_rng(["left", "right", "top", "bottom"].index(side))
    env = PushTEnv(resolution=16)
    for _ in range(40):
        state, actions = _against_wall(rng, ["left", "right", "top", "bottom"].index(side))
        env.set_state(state)
        ours = np.array([env.step(a)[0]["state"] for a in actions])
        np.testing.assert_array_equal(ours, _reference_rollout(state, actions))


def test_wall_segments_are_the_reference_list():
    walls = [s for s in PushTEnv(resolution=16)._space.shapes if isinstance(s, pymunk.Segment)]
    assert [(tuple(w.a), tuple(w.b)) for w in walls] == [tuple(map(tuple, seg)) for seg in REF_WALLS]


# ---- angles: canonical everywhere, so the reference's raw rule and ours agree --------------------------
def test_angles_are_canonical_in_state_goal_and_dataset_goals(env):
    obs = env.set_state([100.0, 100.0, 250.0, 250.0, -1e-17, 0.0, 0.0])
    assert obs["state"][4] == 0.0  # -1e-17 % 2 pi == 2 pi in floats: mapped to 0, not 2 pi
    env.set_goal_state([100.0, 100.0, 250.0, 250.0, 2 * math.pi + 1.0, 0.0, 0.0])
    assert env.get_goal_state()[4] == pytest.approx(1.0) and env.get_goal_state()[4] < 2 * math.pi
    assert env.goal_state_from_state([1, 2, 3, 4, -0.5, 0, 0])[4] == pytest.approx(2 * math.pi - 0.5)
    for s in (7.2832, -3.0, 4 * math.pi, -1e-17):
        a = pusht_module.canonical_angle(s)
        assert 0.0 <= a < 2 * math.pi


def test_reference_angle_rule_agrees_with_ours_on_canonical_angles():
    rng = np.random.default_rng(0)
    g = np.r_[rng.uniform(0, 2 * math.pi, 20000), [0.0, 2 * math.pi - 1e-9, 0.1]]
    s = np.r_[rng.uniform(0, 2 * math.pi, 20000), [2 * math.pi - 1e-9, 0.0, 2 * math.pi - 0.1]]
    ours = np.abs((g - s + math.pi) % (2 * math.pi) - math.pi)
    np.testing.assert_allclose(pusht_module.reference_angle_error(g, s), ours, atol=1e-12)
    # a raw goal angle outside [0, 2 pi) is where they part: the reference reports "success"
    assert pusht_module.reference_angle_error(7.2832, 0.5) < 0 < math.pi / 9
    assert abs(pusht_module.wrap_angle(0.5 - 7.2832)) > math.pi / 9


def test_wild_velocity_is_refused_naming_its_index(env):
    with pytest.raises(ValueError, match=r"state\[5\]"):
        env.set_state([100.0, 100.0, 250.0, 250.0, 0.0, 1e5, 0.0])


def test_object_api_is_the_block_xy():
    assert PushTEnv.object_xy == slice(2, 4) and PushTEnv.object_half_width == 60.0


def test_resting_state_zeroes_only_the_agent_velocity(env):
    moving = np.array([200.0, 315.0, 300.0, 300.0, 1.0, 250.0, -40.0])
    rest = env.resting_state(moving)
    np.testing.assert_array_equal(rest, [200.0, 315.0, 300.0, 300.0, 1.0, 0.0, 0.0])
    assert moving[5] == 250.0  # a copy: the input is untouched
    with pytest.raises(ValueError, match="far outside"):
        env.resting_state([1e6, 0.0, 300.0, 300.0, 0.0, 0.0, 0.0])


def test_moving_the_block_via_the_api_moves_exactly_the_block(env):
    """A local-cost grid around a goal: every cell's block sits where it was put, nothing else moves
    (also in the cells where the block overlaps the agent's disk: the settling step holds the agent)."""
    goal = env.resting_state([300.0, 280.0, 300.0, 300.0, 0.4, 120.0, 30.0])
    half = env.object_half_width
    for dx in np.linspace(-half, half, 5):
        for dy in np.linspace(-half, half, 5):
            xy = goal[env.object_xy] + [dx, dy]
            moved = env.with_object_xy(goal, xy)
            assert set(np.flatnonzero(moved != goal)) <= {2, 3}
            obs = env.set_state(moved)
            # pymunk's centre-of-gravity transform rounds the block position by ~1e-13 px
            np.testing.assert_allclose(obs["state"], moved, rtol=0, atol=1e-9)
            np.testing.assert_array_equal(obs["pixels"], env._draw(moved))
