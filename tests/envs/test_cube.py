"""Cube: measured reference response (reach, yaw, closing curve), the oracle, success rule, object API.

The generic checks (spaces, env checker, bad input, seeded reset and policy, state round trip, the
invisible target) are in test_contract.
"""

import mujoco
import numpy as np
import pytest

import aniso_envs.cube as cube_module
from aniso_envs._mujoco_policies import CubeOraclePolicy
from aniso_envs.cube import CubeEnv

# ---- measured response of the reference (docs/environments.md, "Cube") ------------------------------
REACH_PER_STEP = 0.0215  # m, saturated translation ("~2.1-2.2 cm")
YAW_PER_STEP = 0.066  # rad, saturated yaw ("~0.065-0.067")
FIRST_STEP = 0.0240  # m, first saturated -x step from rest (recorded reference episodes)
FIRST_YAW_STEP = 0.063  # rad, first saturated yaw step from rest
UP_PER_STEP = 0.0183  # m, saturated +z step
SAG_PER_STEP = 0.0011  # m per step under a zero action (the reference's arm is not gravity compensated)
SAG_OFFSET = 0.0024  # m: static offset of the z servo under the 4.8 N uncompensated weight
CLOSING = [0.35, 0.60, 0.76, 0.85, 0.91, 0.95]  # holding +1 from open
OPENING = [0.65, 0.40, 0.24, 0.15]  # holding -1 from closed
TOL = 0.10  # relative


def _state(hand=(0.4, 0.0, 0.25), yaw=0.0, cube=(0.45, 0.2, 0.02), cube_yaw=0.0):
    s = np.zeros(cube_module.STATE_DIM)
    s[cube_module.HAND_POS] = hand
    s[cube_module.HAND_YAW] = yaw
    s[cube_module.CUBE_POS] = cube
    s[cube_module.CUBE_QUAT] = cube_module.yaw_quat(cube_yaw)
    return s


@pytest.fixture
def env():
    e = CubeEnv(resolution=64, pixels=False)  # a renderer costs ~1 s to create; most tests need none
    e.reset(seed=0)
    yield e
    e.close()


def _hold(env, action, steps):
    return np.array([env.step(action)[0]["state"] for _ in range(steps)])


def test_model_constants_match_reference_facts(env):
    m = env.model
    assert m.opt.timestep == 0.002 and cube_module.N_SUBSTEPS == 25
    assert int(m.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    assert int(m.opt.cone) == int(mujoco.mjtCone.mjCONE_ELLIPTIC)
    assert m.opt.impratio == 10
    cube = m.geom("cube")
    np.testing.assert_allclose(cube.size, [0.02, 0.02, 0.02])
    assert m.body("cube").mass[0] == pytest.approx(1240 * 0.04**3)  # 0.0794 kg
    np.testing.assert_allclose(cube.friction, [1.0, 0.005, 0.0001])
    np.testing.assert_allclose(cube.solref, [0.004, 1.0])
    target = m.geom("target")
    assert target.contype[0] == 0 and target.conaffinity[0] == 0
    assert m.mat_rgba[target.matid[0]][3] == 0.0  # invisible
    np.testing.assert_allclose(m.mat_rgba[cube.matid[0]][:3], [0.96, 0.26, 0.33])
    cam = m.camera("front_pixels")
    np.testing.assert_allclose(cam.pos, [1.053, -0.014, 0.639])
    assert cam.fovy[0] == 45


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_saturated_translation_per_step(env, axis):
    env.set_state(_state(hand=(0.3, -0.2, 0.3)))
    action = np.zeros(5)
    action[axis] = 1.0 if axis < 2 else -1.0
    xs = _hold(env, action, 6)[:, axis]
    steps = np.abs(np.diff(xs))  # steady state: step 1 onwards (the first step starts from rest)
    np.testing.assert_allclose(steps, REACH_PER_STEP, rtol=TOL)
    others = [i for i in range(2) if i != axis]  # z sags by design (test_zero_action_sags_like_the_reference)
    assert np.abs(_hold(env, np.zeros(5), 1)[0, others] - np.array((0.3, -0.2, 0.3))[others]).max() < 1e-4


def test_saturated_yaw_per_step(env):
    env.set_state(_state(yaw=-1.0))
    yaws = _hold(env, [0, 0, 0, 1, 0], 6)[:, cube_module.HAND_YAW]
    np.testing.assert_allclose(np.diff(yaws), YAW_PER_STEP, rtol=TOL)


def test_gripper_closing_and_opening_curves(env):
    env.set_state(_state())
    closing = [env.step([0, 0, 0, 0, 1])[0]["proprio"][4] for _ in range(len(CLOSING))]
    np.testing.assert_allclose(closing, CLOSING, rtol=TOL)
    _hold(env, [0, 0, 0, 0, 1], 6)  # fully closed
    opening = [env.step([0, 0, 0, 0, -1])[0]["proprio"][4] for _ in range(len(OPENING))]
    np.testing.assert_allclose(opening, OPENING, rtol=TOL)


def test_workspace_and_yaw_clipping(env):
    env.set_state(_state(hand=(0.55, 0.3, 0.3), yaw=3.0))
    s = _hold(env, [1, 1, 1, 1, 0], 20)[-1]  # yaw closes ~22 % of its gap to the pi limit per step
    # z: the uncompensated weight (4.8 N) holds the hand 4.8 N / 2000 N/m = 2.4 mm under a target
    np.testing.assert_allclose(s[:3], [0.6, 0.35, 0.35 - SAG_OFFSET], atol=1e-3)
    assert s[3] == pytest.approx(np.pi, abs=1e-2)
    s = _hold(env, [-1, -1, -1, 0, 0], 40)[-1]  # 0.7 m in y at 2.15 cm per step
    np.testing.assert_allclose(s[:3], [0.25, -0.35, 0.02 - SAG_OFFSET], atol=1e-3)


def test_zero_action_sags_like_the_reference(env):
    """The reference arm is not gravity compensated: under a zero action its hand sinks 1.1 mm per
    step (each step re-targets the sagged pose); x, y and yaw hold still."""
    start = _state(hand=(0.5, -0.1, 0.3), yaw=0.7)
    env.set_state(start)
    states = _hold(env, np.zeros(5), 20)
    np.testing.assert_allclose(states[-1][[0, 1, 3]], start[[0, 1, 3]], atol=1e-6)
    sag = -np.diff(states[:, 2])[5:]  # steady after ~3 steps
    np.testing.assert_allclose(sag, SAG_PER_STEP, rtol=0.02)


def _first_steps(env, axis, sign, start=None, n=6):
    env.set_state(start if start is not None else _state(hand=(0.45, 0.0, 0.15), yaw=-1.0))
    action = np.zeros(5)
    action[axis] = sign
    trace = np.r_[env.get_state()[axis], _hold(env, action, n)[:, axis]]
    return np.abs(np.diff(trace))


@pytest.mark.parametrize("axis,sign", [(0, -1.0), (0, 1.0), (1, 1.0)])
def test_first_step_from_rest_matches_the_reference_transient(env, axis, sign):
    """The reference arm's first saturated step from rest is its longest (24.0 mm in -x; a plain PD
    servo made 19.9 mm), then ~21.5 mm per step."""
    steps = _first_steps(env, axis, sign)
    assert steps[0] == pytest.approx(FIRST_STEP, rel=0.01)
    np.testing.assert_allclose(steps[3:], REACH_PER_STEP, rtol=0.01)


def test_vertical_gain_matches_the_reference(env):
    """+z is slower than x / y in the reference (18.3 mm per step; ours made 21.3 before)."""
    up = _first_steps(env, 2, 1.0)
    np.testing.assert_allclose(up[3:], UP_PER_STEP, rtol=0.01)
    down = _first_steps(env, 2, -1.0, n=4)  # gravity helps: faster down than up
    assert down[-1] > up[-1] + 2 * SAG_PER_STEP * 0.8


def test_first_yaw_step_from_rest_matches_the_reference(env):
    steps = _first_steps(env, 3, 1.0)
    assert steps[0] == pytest.approx(FIRST_YAW_STEP, rel=0.02)  # a plain servo with more lag made 0.045
    np.testing.assert_allclose(steps[2:], YAW_PER_STEP, rtol=0.02)


def test_zero_action_after_a_move_stops_the_hand(env):
    """The velocity term scales with |action|: a zero action stops the hand (it does not pull back)."""
    env.set_state(_state(hand=(0.45, 0.0, 0.25)))
    _hold(env, [-1, 0, 0, 0, 0], 6)
    x = np.r_[env.get_state()[0], _hold(env, np.zeros(5), 6)[:, 0]]
    coast = np.diff(x)
    assert np.all(coast[:1] < 0) and np.abs(coast).max() < 0.004 and np.abs(coast[2:]).max() < 5e-4


def test_success_rule(env):
    target = np.array([0.4, 0.1, 0.02])
    env.set_goal_state(target)
    for dx, expected in [(0.039, True), (0.041, False)]:
        env.set_state(_state(cube=target + [dx, 0, 0]))
        assert env.is_success() is expected
        assert env.outcome() == pytest.approx(dx / 0.04)
        obs, reward, terminated, truncated, info = env.step(np.zeros(5))  # the cube rests
        assert bool(info["is_success"]) is expected and reward == float(expected) and not terminated
    assert env.outcome(_state(cube=(0.4, 0.1, 0.06)), target) == pytest.approx(1.0)  # 3-D distance


def test_scripted_oracle_places_cube(env):
    """The noisy data oracle (xi ~ U(0, 0.1) per episode) places the cube within 0.04 m of its target."""
    placed = 0
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        oracle = CubeOraclePolicy(env.action_space, seed=seed)
        oracle.reset(obs)
        np.testing.assert_array_equal(oracle.target, obs["goal_state"])  # first target = env goal
        for _ in range(200):
            obs, _, _, _, info = env.step(oracle(obs))
            if oracle.placements:
                break
        if oracle.placements and oracle.placements[0] <= 0.04:
            placed += 1
            assert info["is_success"]  # the env agrees on the first target
    assert placed >= 8


def test_noiseless_oracle_runs_several_cycles(env):
    obs, _ = env.reset(seed=3)
    oracle = CubeOraclePolicy(env.action_space, seed=3, noise_scale=0.0)
    oracle.reset(obs)
    first_target = oracle.target.copy()
    phases = []
    for _ in range(200):
        obs, *_ = env.step(oracle(obs))
        phases.append(oracle.phase)
    assert len(oracle.placements) >= 2 and max(oracle.placements) <= 0.02
    assert not np.array_equal(oracle.target, first_target)
    np.testing.assert_array_equal(env.get_goal_state(), first_target)  # env goal unchanged
    first_cycle = [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]][:9]
    assert first_cycle == [1, 2, 3, 4, 5, 6, 7, 8, 9]
    a = oracle(obs)
    assert a.dtype == np.float32 and a.shape == (5,) and np.all(np.abs(a) <= 1)


def test_state_round_trip_and_continuation_with_contacts(env):
    """test_contract's round trip with random actions, here mid-grasp (the cube between the pads)."""
    obs, _ = env.reset(seed=0)
    oracle = CubeOraclePolicy(env.action_space, seed=0, noise_scale=0.0)
    oracle.reset(obs)
    for _ in range(40):  # into the grasp: cube between the pads, many contacts
        obs, *_ = env.step(oracle(obs))
    saved = env.get_state()
    actions = np.random.default_rng(0).uniform(-1, 1, (10, 5))
    first = np.array([env.step(a)[0]["state"] for a in actions])
    restored = env.set_state(saved)
    np.testing.assert_array_equal(restored["state"], saved)
    second = np.array([env.step(a)[0]["state"] for a in actions])
    np.testing.assert_array_equal(first, second)


def test_object_api_is_the_cube_xy():
    assert CubeEnv.object_xy == slice(6, 8) and CubeEnv.object_half_width == 0.08
    assert CubeEnv.object_xy.start == cube_module.CUBE_POS.start


def test_resting_state_zeroes_every_velocity(env):
    moving = _state()
    moving[cube_module.NQ:] = np.linspace(-1.0, 1.0, cube_module.NV)
    rest = env.resting_state(moving)
    np.testing.assert_array_equal(rest[: cube_module.NQ], moving[: cube_module.NQ])
    assert not rest[cube_module.NQ:].any() and moving[cube_module.NQ:].any()  # a copy


def test_moving_the_cube_via_the_api_moves_exactly_the_cube(env):
    """Every cell of a local-cost grid: the cube's xy where it was put (z, orientation, hand, fingers
    unchanged); set_state runs no physics, so nothing else moves either."""
    goal = env.resting_state(_state(cube=(0.45, 0.1, 0.02), cube_yaw=0.7))
    half = env.object_half_width
    for dx in np.linspace(-half, half, 3):
        for dy in np.linspace(-half, half, 3):
            moved = env.with_object_xy(goal, goal[env.object_xy] + [dx, dy])
            assert set(np.flatnonzero(moved != goal)) <= {6, 7}
            np.testing.assert_array_equal(env.set_state(moved)["state"], moved)
            np.testing.assert_array_equal(env.data.qpos[cube_module.CUBE_POS][:2], goal[6:8] + [dx, dy])
