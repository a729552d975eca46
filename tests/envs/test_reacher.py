"""Reacher: dynamics against an independent two-link integrator, qpos_match success, reset distribution.

The generic checks (spaces, env checker, bad input, seeded reset, state round trip) are in test_contract.
"""

import numpy as np
import pytest

import aniso_envs.reacher as reacher_module
from aniso_envs.reacher import WRIST_LIMIT, ReacherEnv, forward_kinematics, inverse_kinematics

# ---- reference facts (docs/environments.md, "Reacher"), restated here independently of the MJCF --------
DT = 0.02  # physics timestep (s)
GEAR = 0.05  # N m per unit control
DAMPING = 0.01  # N m s / rad, both hinges
RADIUS = 0.01  # capsule and finger radius (m)
DENSITY = 1000.0
L_ARM, L_HAND, FINGER_AT = 0.12, 0.10, 0.12  # arm capsule, hand capsule, finger offset from the wrist


def _capsule(length):
    """Mass and inertia about its centre, perpendicular to its axis, of a capsule of density 1000."""
    m_cyl = DENSITY * np.pi * RADIUS**2 * length
    m_sph = DENSITY * 4.0 / 3.0 * np.pi * RADIUS**3  # the two hemispherical caps
    inertia = m_cyl * (length**2 / 12 + RADIUS**2 / 4) + m_sph * (
        2 * RADIUS**2 / 5 + length**2 / 4 + 3 * length * RADIUS / 8
    )
    return m_cyl + m_sph, inertia


def _links():
    """(m1, c1, I1, m2, c2, I2): mass, COM distance from the joint and COM inertia of both links."""
    m1, i1 = _capsule(L_ARM)
    m_hand, i_hand = _capsule(L_HAND)
    m_fing = DENSITY * 4.0 / 3.0 * np.pi * RADIUS**3
    i_fing = 2.0 / 5.0 * m_fing * RADIUS**2
    m2 = m_hand + m_fing  # the finger body is welded to the hand
    c2 = (m_hand * L_HAND / 2 + m_fing * FINGER_AT) / m2
    i2 = i_hand + m_hand * (L_HAND / 2 - c2) ** 2 + i_fing + m_fing * (FINGER_AT - c2) ** 2
    return m1, L_ARM / 2, i1, m2, c2, i2


def _reference_rollout(q, v, controls, substeps=2):
    """Planar two-link arm integrated as MuJoCo's Euler integrator does.

    MuJoCo's Euler step treats joint damping implicitly and then integrates positions with the NEW
    velocity:  qacc = (M + dt D)^-1 (gear u - D v - bias);  v += dt qacc;  q += dt v.
    Returns qpos and qvel after every env step ([T, 2] each).
    """
    m1, c1, i1, m2, c2, i2 = _links()
    q, v = np.array(q, float), np.array(v, float)
    qs, vs = [], []
    for u in controls:
        tau = GEAR * np.clip(np.asarray(u, float), -1, 1)
        for _ in range(substeps):
            cos2, sin2 = np.cos(q[1]), np.sin(q[1])
            m11 = i1 + m1 * c1**2 + i2 + m2 * (L_ARM**2 + c2**2 + 2 * L_ARM * c2 * cos2)
            m12 = i2 + m2 * (c2**2 + L_ARM * c2 * cos2)
            m22 = i2 + m2 * c2**2
            h = m2 * L_ARM * c2 * sin2
            bias = np.array([-h * (2 * v[0] * v[1] + v[1] ** 2), h * v[0] ** 2])
            mass = np.array([[m11, m12], [m12, m22]]) + DT * DAMPING * np.eye(2)
            acc = np.linalg.solve(mass, tau - DAMPING * v - bias)
            v = v + DT * acc
            q = q + DT * v
        qs.append(q.copy())
        vs.append(v.copy())
    return np.array(qs), np.array(vs)


@pytest.fixture
def env():
    e = ReacherEnv(resolution=64, pixels=False)  # a renderer costs ~1 s to create; most tests need none
    e.reset(seed=0)
    yield e
    e.close()


def test_model_constants_match_reference_facts(env):
    m = env.model
    np.testing.assert_allclose(m.body_mass[1:], [0.04189, 0.03560, 0.00419], atol=5e-6)
    assert m.opt.timestep == DT
    assert int(m.opt.integrator) == int(reacher_module.mujoco.mjtIntegrator.mjINT_EULER)
    assert int(m.opt.disableflags) & int(reacher_module.mujoco.mjtDisableBit.mjDSBL_CONTACT)
    np.testing.assert_allclose(m.dof_damping, [DAMPING, DAMPING])
    np.testing.assert_allclose(m.actuator_gear[:, 0], [GEAR, GEAR])
    np.testing.assert_allclose(m.jnt_range[1], np.deg2rad([-160, 160]))
    assert not m.jnt_limited[0] and m.jnt_limited[1]


def test_joint_trajectory_matches_independent_integrator(env):
    # 25 steps of full shoulder torque each way (large swings: Coriolis and coupling terms matter),
    # the wrist driven by a sinusoid, then 25 steps of i.i.d. random torques as in the data
    t = np.arange(50)
    controls = np.stack([np.where(t < 25, 1.0, -1.0), 0.3 * np.sin(t / 4)], axis=1)
    controls[25:] = np.random.default_rng(7).uniform(-1, 1, size=(25, 2)) * [1.0, 0.3]
    q0 = np.array([0.4, -0.7])
    ref_q, ref_v = _reference_rollout(q0, [0.0, 0.0], controls)
    assert np.max(np.abs(ref_q[:, 1])) < np.deg2rad(150)  # limit-free (the integrator has no limit)
    assert np.ptp(ref_q[:, 0]) > 2.0 and np.ptp(ref_q[:, 1]) > 0.3  # and both joints really move
    env.set_state(np.concatenate([q0, [0.0, 0.0]]))
    got = np.array([env.step(u)[0]["state"] for u in controls])
    np.testing.assert_allclose(got[:, :2], ref_q, atol=1e-9, rtol=0)
    np.testing.assert_allclose(got[:, 2:], ref_v, atol=1e-9, rtol=0)


def test_action_repeat_is_two_physics_steps(env):
    env.set_state(np.zeros(4))
    env.step([1.0, 1.0])
    assert env.data.time == pytest.approx(2 * DT)


def test_wrist_limit_holds(env):
    env.set_state(np.array([0.0, 2.5, 0.0, 0.0]))
    for _ in range(60):
        obs, *_ = env.step([0.0, 1.0])
    # MuJoCo's limit is soft (default solref 0.02 s): full wrist torque presses ~5 deg past it,
    # where a free wrist would have turned ~10 rad further
    assert np.deg2rad(158) < obs["state"][1] < np.deg2rad(168)


def test_success_requires_both_joints(env):
    env.set_goal_state(np.array([1.0, -0.5]))
    for offset, expected in [((0.04, 0.04), True), ((0.06, 0.0), False), ((0.0, -0.06), False)]:
        env.set_state(np.array([1.0 + offset[0], -0.5 + offset[1], 0.0, 0.0]))
        assert env.is_success() is expected
        assert (env.outcome() < 1.0) is expected
    assert env.outcome(np.array([1.05, -0.5, 0, 0]), np.array([1.0, -0.5])) == pytest.approx(1.0)
    # raw angles: 2 pi away is not a match
    env.set_state(np.array([1.0 + 2 * np.pi, -0.5, 0.0, 0.0]))
    assert not env.is_success()


def test_success_is_checked_after_each_substep(env):
    """Passing through the goal within a step counts even if the arm has left it at the step's end."""
    env.set_goal_state(np.array([0.0, 0.0]))
    env.set_state(np.array([-0.07, 0.0, 4.0, 0.0]))  # 4 rad/s: inside after substep 1, out after 2
    obs, reward, terminated, truncated, info = env.step([0.0, 0.0])
    assert info["is_success"] and env.is_success()
    # the reward is the goal convention's compute_reward of the step's end state: outside the goal
    assert info["outcome"] > 1.0 and reward == 0.0
    assert not terminated and not truncated


def test_goal_from_target_position_and_kinematics(env):
    xy = np.array([0.08, -0.11])
    obs, _ = env.reset(seed=1, options={"target_position": xy})
    np.testing.assert_allclose(forward_kinematics(obs["goal_state"]), xy, atol=1e-12)
    # the MJCF agrees with the kinematics helper: finger body centre at the goal angles
    env.set_state(np.concatenate([obs["goal_state"], [0.0, 0.0]]))
    np.testing.assert_allclose(env.data.body("finger").xpos[:2], xy, atol=1e-12)
    q = inverse_kinematics(np.array([0.05, 0.0]), elbow=-1)
    assert abs(q[1]) <= np.deg2rad(160)
    np.testing.assert_allclose(forward_kinematics(q), [0.05, 0.0], atol=1e-12)


def test_reset_distribution():
    env = ReacherEnv(resolution=64, goal_sampling="target", pixels=False)
    starts = np.array([env.reset(seed=s)[0]["state"] for s in range(200)])
    assert np.all(np.abs(starts[:, 0]) <= np.pi) and np.all(np.abs(starts[:, 1]) <= np.deg2rad(160))
    assert np.all(starts[:, 2:] == 0.0)
    assert starts[:, 0].std() > 1.5  # spread over [-pi, pi] (uniform: std 1.81)
    assert "pixels" not in env.observation_space.spaces
    radii = [np.linalg.norm(forward_kinematics(env.reset(seed=s)[0]["goal_state"])) for s in range(100)]
    assert 0.05 <= min(radii) and max(radii) <= 0.20
    env.close()


def test_render_goal_is_the_arm_placed_at_the_goal():
    env = ReacherEnv(resolution=64)
    obs, _ = env.reset(seed=4)
    goal_img = env.render_goal()
    at_goal = env.set_state(np.concatenate([obs["goal_state"], [0, 0]]))
    np.testing.assert_array_equal(at_goal["pixels"], goal_img)
    env.close()


def test_random_policy_is_seeded_and_in_bounds(env):
    from aniso_envs._mujoco_policies import ReacherRandomPolicy

    obs, _ = env.reset(seed=0)
    p1, p2 = ReacherRandomPolicy(env.action_space, seed=5), ReacherRandomPolicy(env.action_space, seed=5)
    p1.reset(obs)
    a = np.array([p1(obs) for _ in range(200)])
    b = np.array([p2(obs) for _ in range(200)])
    np.testing.assert_array_equal(a, b)
    assert a.dtype == np.float32 and a.shape == (200, 2)
    assert np.all(np.abs(a) <= 1) and np.abs(a).max() > 0.95 and abs(a.mean()) < 0.1


def test_first_policy_actions_are_independent_of_the_start_state():
    """gymnasium seeds the env with default_rng(seed): a policy seeded with the same integer unsalted drew the
    reset's numbers again, its first action exactly the start angles over their limits (correlation 1)."""
    from aniso_envs.policies import make_policy

    env = ReacherEnv(resolution=16, pixels=False)
    actions, starts = [], []
    for seed in range(200):
        obs, _ = env.reset(seed=seed)
        policy = make_policy("reacher", env.action_space, seed=seed)
        policy.reset(obs)
        actions.append([policy(obs) for _ in range(2)])
        starts.append(obs["state"][:2] / [np.pi, WRIST_LIMIT])  # the reset's uniform draws, in [-1, 1]
    actions, starts = np.asarray(actions, np.float64).reshape(200, 4), np.asarray(starts)
    assert not np.any(np.all(np.abs(actions[:, :2] - starts) < 1e-6, axis=1))
    corr = np.corrcoef(actions.T, starts.T)[:4, 4:]  # [first two actions' 4 components, 2 start angles]
    # measured max |r| = 0.13 over these 200 seeds (independent: std of r ~ 1 / sqrt(200) = 0.07); was 1.0
    assert np.abs(corr).max() < 0.25, corr
    env.close()


def test_reflections_option_changes_only_the_look():
    plain, mirrored = ReacherEnv(resolution=64), ReacherEnv(resolution=64, reflections=True)
    a, _ = plain.reset(seed=0)
    b, _ = mirrored.reset(seed=0)
    np.testing.assert_array_equal(a["state"], b["state"])
    diff = np.abs(a["pixels"].astype(int) - b["pixels"])
    assert 0 < diff.mean() < 5  # dm_control's floor reflection: a small visual difference only
    plain.close()
    mirrored.close()


def test_unsalted_policy_collects_the_committed_comparisons_rows(tmp_path):
    """The committed Reacher records (results/compare_cpu, data seed 3072) trained on rows of the unsalted
    policy: episode 1 of that dataset, frozen here (its actions' SHA-256 and its start state, read from the
    dataset whose digest the records name), is what make_unsalted_policy collects; the salted default differs."""
    import hashlib

    from aniso_envs.policies import make_policy, make_unsalted_policy
    from aniso_rl.data import collect_dataset

    ds = collect_dataset("reacher", tmp_path / "unsalted", episodes=2, resolution=16, seed=3072, backend="gymnasium",
                         policy="aniso_envs.policies:make_unsalted_policy", progress=False)
    rows = np.flatnonzero(ds.rows["episode"].numpy() == 1)
    actions, start = ds.rows["action"].numpy()[rows][:-1], ds.rows["state"].numpy()[rows[0]]
    assert hashlib.sha256(np.ascontiguousarray(actions).tobytes()).hexdigest() == \
        "451047851692008b5839893e5f79f9fa62bbba4d594c2fb0f87d9cf3411b464b"
    np.testing.assert_allclose(start, [2.8597716, 2.02022999, 0.0, 0.0], rtol=1e-7)
    assert ds.meta["policy"] == "aniso_envs.policies:make_unsalted_policy"

    box = ReacherEnv(resolution=16, pixels=False).action_space
    salted, unsalted = make_policy("reacher", box, seed=7), make_unsalted_policy("reacher", box, seed=7)
    assert not np.array_equal(salted(None), unsalted(None))
    np.testing.assert_array_equal(unsalted(None), np.random.default_rng(7).uniform(box.low, box.high, size=(2, 2))[1]
                                  .astype(np.float32))
    with pytest.raises(TypeError, match="salted"):
        make_policy("reacher", box, seed=1, salted=0)
