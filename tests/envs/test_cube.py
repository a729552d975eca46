"""Cube: measured reference response (per-direction steps, yaw, closing curve), the oracle, success
rule, object API.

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
# OGBench cube-single (ogbench 1.2.2; MuJoCo 3.1.6 and 3.3.7 give the same numbers to 0.01 mm): the
# arm's hand placed by its IK at the workspace centre, at rest, yaw 0, then a saturated action held.
# Hand displacement (x, y, z) in mm, in the first and in the third step.
CENTRE = (0.425, 0.0, 0.25)
REFERENCE_STEPS = {  # direction: (axis, sign, first step, third step)
    "+x": (0, 1.0, (19.60, 0.16, 0.91), (20.93, -0.24, -1.08)),
    "-x": (0, -1.0, (-22.42, -0.16, -2.98), (-24.47, 0.49, -1.02)),
    "+y": (1, 1.0, (0.27, 19.10, -1.56), (0.43, 21.36, -1.32)),
    "-y": (1, -1.0, (0.17, -18.74, -1.16), (0.46, -21.25, -1.35)),
    "+z": (2, 1.0, (-5.36, 1.76, 15.10), (-3.91, 1.30, 18.46)),
    "-z": (2, -1.0, (5.23, -1.68, -18.80), (4.75, -1.57, -21.04)),
}
# Tolerances (mm). Over 36 interior start poses (x 0.4 / 0.45, y -0.15 / 0 / 0.15, z 0.2 / 0.25, three
# yaws) the reference's own first step varies by 1.7-2.0 mm in x (-x 21.2-23.1) and 0.6-1.3 mm in y and
# z, so these pin the fit well inside the reference's spread over the workspace. The third step is
# fitted exactly along the moving axis; the other components miss by the cross entries left out
# (< 0.03 of the action, <= 0.5 mm) and the reference's x / y sag (0.4 / 0.2 mm per step). The model's
# one first-to-steady ratio per axis cannot give both z directions theirs (reference +z 15.1 / 18.5,
# -z 18.8 / 21.0): 0.8 mm there.
FIRST_TOL = {0: 0.3, 1: 0.3, 2: 0.8}
THIRD_TOL_AXIS, THIRD_TOL_VECTOR = 0.05, 0.6
# Saturated diagonal actions at the centre, third step (mm): the reference's response adds up over the
# components within 1.6 mm; ours (which adds up exactly) is within 2.2 mm of it.
REFERENCE_DIAGONALS = {
    (1, 1, 0): (21.4, 20.0, -1.0), (-1, 1, 0): (-22.9, 23.1, -1.0), (-1, -1, 0): (-22.7, -21.8, -1.1),
    (1, 0, 1): (17.6, 0.7, 18.1), (1, 0, -1): (25.3, -1.5, -19.8), (-1, 0, 1): (-26.9, 1.4, 19.2),
    (-1, 0, -1): (-18.7, -1.8, -20.8), (0, 1, 1): (-3.2, 22.0, 18.4), (0, 1, -1): (5.6, 20.5, -20.9),
    (1, 1, 1): (18.0, 20.5, 18.1), (-1, -1, -1): (-17.5, -25.0, -21.0),
}
YAW_FIRST, YAW_STEADY = 0.0560, 0.0661  # rad, saturated yaw (either sign), first and third step
SAG_PER_STEP = 0.0014  # m per step under a zero action (the reference's arm is not gravity compensated)
# static offset of the z servo under the uncompensated weight: (1 - 0.678) 1.3 kg g / kp_z 1167 N/m
SAG_OFFSET = 0.0035
REACH_PER_STEP = 0.0215  # m, saturated translation, any direction ("~2.1-2.2 cm"; 18.5-24.5 mm above)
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


def test_saturated_translation_per_step(env):
    """Past the first steps the hand keeps one step length per direction (the model is the same at
    every pose: the reference's drifts by ~0.5 mm per step along -x, see docs/environments.md)."""
    for action in ([1, 0, 0], [0, -1, 0], [0, 0, -1], [-1, 1, 0]):
        env.set_state(_state(hand=(0.45, 0.0, 0.3)))
        steps = np.diff(_hold(env, np.r_[action, 0, 0], 6)[:, :3], axis=0)[2:]
        np.testing.assert_allclose(steps, np.broadcast_to(steps[0], steps.shape), atol=2e-5)
        moving = np.flatnonzero(action)
        np.testing.assert_allclose(np.abs(steps[:, moving]), REACH_PER_STEP, rtol=0.15)


def test_saturated_yaw_per_step(env):
    env.set_state(_state(yaw=-1.0))
    yaws = _hold(env, [0, 0, 0, 1, 0], 6)[:, cube_module.HAND_YAW]
    np.testing.assert_allclose(np.diff(yaws), YAW_STEADY, rtol=0.01)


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
    # z: the uncompensated weight (4.1 N) holds the hand 4.1 N / 1167 N/m = 3.5 mm under a target
    np.testing.assert_allclose(s[:3], [0.6, 0.35, 0.35 - SAG_OFFSET], atol=1e-3)
    assert s[3] == pytest.approx(np.pi, abs=1e-2)
    s = _hold(env, [-1, -1, -1, 0, 0], 40)[-1]  # 0.7 m in y at ~2.1 cm per step
    np.testing.assert_allclose(s[:3], [0.25, -0.35, 0.02 - SAG_OFFSET], atol=1e-3)


def test_zero_action_sags_like_the_reference(env):
    """The reference arm is not gravity compensated: under a zero action its hand sinks 1.4 mm per
    step at the workspace centre (each step re-targets the sagged pose); x, y and yaw hold still."""
    start = _state(hand=(0.5, -0.1, 0.3), yaw=0.7)
    env.set_state(start)
    states = _hold(env, np.zeros(5), 20)
    np.testing.assert_allclose(states[-1][[0, 1, 3]], start[[0, 1, 3]], atol=1e-6)
    sag = -np.diff(states[:, 2])[5:]  # steady after ~3 steps
    np.testing.assert_allclose(sag, SAG_PER_STEP, rtol=0.02)


def _steps(env, action, n=3, start=CENTRE, yaw=0.0):
    """Hand displacement (x, y, z, yaw) per step [n, 4] of ``action`` [5] held from rest at ``start``."""
    env.set_state(_state(hand=start, yaw=yaw))
    trace = np.r_[env.get_state()[None, :4], _hold(env, action, n)[:, :4]]
    return np.diff(trace, axis=0)


@pytest.mark.parametrize("direction", sorted(REFERENCE_STEPS))
def test_first_steps_from_rest_match_the_reference_by_direction(env, direction):
    """Per direction, as the reference arm: a shorter first step from rest, then its own step length
    (-x 24.5 mm but +x 20.9), and vertical moves that lean toward the arm's base (+z moves x -3.9 mm)."""
    axis, sign, first, third = REFERENCE_STEPS[direction]
    action = np.zeros(5)
    action[axis] = sign
    steps = _steps(env, action)[:, :3] * 1000  # mm
    assert steps[0, axis] == pytest.approx(first[axis], abs=FIRST_TOL[axis])
    assert steps[2, axis] == pytest.approx(third[axis], abs=THIRD_TOL_AXIS)
    np.testing.assert_allclose(steps[2], third, atol=THIRD_TOL_VECTOR)
    assert abs(steps[0, axis]) < abs(steps[2, axis])  # the first step from rest is the shorter


def test_the_hand_moves_faster_toward_the_arm_base(env):
    """The reference's direction asymmetry: -x is 3.5 mm per step faster than +x, y is symmetric."""
    def third(action):
        return _steps(env, np.r_[action, 0, 0])[2, :3] * 1000

    assert abs(third([-1, 0, 0])[0]) - abs(third([1, 0, 0])[0]) == pytest.approx(24.47 - 20.93, abs=0.1)
    assert abs(third([0, 1, 0])[1]) - abs(third([0, -1, 0])[1]) == pytest.approx(21.36 - 21.25, abs=0.1)


def test_diagonal_moves_match_the_reference(env):
    for action, reference in REFERENCE_DIAGONALS.items():
        step = _steps(env, np.r_[action, 0, 0])[2, :3] * 1000
        np.testing.assert_allclose(step, reference, atol=2.5, err_msg=str(action))


def test_half_action_moves_half_as_far(env):
    """The reference's response is linear in the action (|u| 0.5: +x 10.5, -x 12.1 mm per step)."""
    for sign, reference in ((1.0, 10.5), (-1.0, 12.1)):
        step = _steps(env, [0.5 * sign, 0, 0, 0, 0])[2, 0] * 1000
        assert abs(step) == pytest.approx(reference, abs=0.3)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_first_yaw_step_from_rest_matches_the_reference(env, sign):
    steps = _steps(env, [0, 0, 0, sign, 0], n=4, yaw=0.5)[:, 3]
    assert abs(steps[0]) == pytest.approx(YAW_FIRST, rel=0.01)
    np.testing.assert_allclose(np.abs(steps[2:]), YAW_STEADY, rtol=0.01)


def test_zero_action_after_a_move_stops_the_hand(env):
    """A zero action re-targets the current pose: the hand coasts 1.8 mm after a saturated -x move (the
    reference 0.8 mm) and then holds."""
    env.set_state(_state(hand=(0.45, 0.0, 0.25)))
    _hold(env, [-1, 0, 0, 0, 0], 6)
    x = np.r_[env.get_state()[0], _hold(env, np.zeros(5), 6)[:, 0]]
    coast = np.diff(x)
    assert np.all(coast[:1] < 0) and np.abs(coast).max() < 0.0025 and np.abs(coast[2:]).max() < 5e-4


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
