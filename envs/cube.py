"""Cube: single-cube pick-and-place with a floating parallel gripper (OGBench ``cube-single``, smaller).

The reference is a UR5e arm with a Robotiq 2F-85 gripper driven through differential IK. As a
faithful smaller model (docs/environments.md), the arm is replaced by a floating hand (x, y, z slides
+ yaw hinge, PD position servos, gravity partly compensated) with two coupled sliding fingers, tuned
so that one control step moves it as the reference arm does at the workspace centre, per direction
(``assets/cube.xml``, ``TARGET_GAIN_PLUS`` / ``_MINUS``): the shorter first step from rest, the steady
step (-x 24.5 mm, +x 20.9, +-y 21.4, +z 18.5, -z 21.0; yaw 0.056 then 0.066 rad), the lean of
vertical moves toward the arm's base and the 1.4 mm-per-step sag under a zero action of the
reference's uncompensated arm. Kept exactly: physics options (dt 0.002 s x 25 substeps,
implicitfast, elliptic cones, impratio 10), the cube (4 cm, density 1240, friction
(1, 0.005, 0.0001), solref 0.004 1), the action semantics, the workspace, the sampling ranges, the
``front_pixels`` camera and the 0.04 m success rule.

Action (A = 5), ``Box(-1, 1)``, de-normalised to increments relative to the *current* pose:
    (dx, dy, dz) * 0.05 m, dyaw * 0.3 rad, dclosure * 1.0
    position target = hand position + 0.05 m (G+ max(u, 0) + G- min(u, 0)), clipped to the
                      workspace [0.25, 0.6] x [-0.35, 0.35] x [0.02, 0.35] m (u: the xyz action in
                      [-1, 1]; G+- ~ identity: the reference arm's per-direction response)
    yaw target      = hand yaw + dyaw, clipped to [-pi, pi] (as the reference clips it)
    closure target  = current closure + dclosure, clipped to [0, 1]; +1 closes

State layout (S = 25, float64) = ``qpos`` (13) then ``qvel`` (12):
    [0:3]   hand position x, y, z (m; the pinch point between the pads)
    [3]     hand yaw (rad)
    [4:6]   finger travel left, right (m, 0 open .. 0.0425 closed; coupled)
    [6:9]   cube position (m)            [9:13]  cube orientation quaternion (w, x, y, z)
    [13:16] hand linear velocity         [16]    hand yaw rate
    [17:19] finger velocities            [19:22] cube linear velocity   [22:25] cube angular velocity
The servo targets are not state: every step recomputes them from the current pose and action, and
the model runs without solver warm start, so ``set_state(get_state())`` continues bit-for-bit.
``set_state`` refuses states wildly outside the scene: hand beyond the workspace by 0.1 m or yaw
beyond pi + 0.5, fingers beyond their travel by 5 mm, cube outside [-1, 2] x [-1.5, 1.5] x [-0.02, 1] m,
speeds beyond 10 m/s (hand), 20 m/s (cube), 100 / 500 rad/s.

proprio (P = 5): hand x, y, z, yaw, closure.   goal_state (G = 3): target cube position (m). The
target also has a yaw (sampled, used only to draw the goal image); it is not part of the success test.
achieved_goal (3): cube position; desired_goal (3) = goal_state (gymnasium-robotics convention).
Reward: 1.0 when ||cube - target|| <= 0.04 m, ``= compute_reward(achieved_goal, desired_goal)``.

Example:
    >>> from aniso_envs.cube import CubeEnv
    >>> env = CubeEnv(resolution=64)
    >>> obs, info = env.reset(seed=0)
    >>> obs["pixels"].shape, obs["state"].shape, obs["goal_state"].shape
    ((64, 64, 3), (25,), (3,))
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> sorted(k for k in info)
    ['is_success', 'outcome']
    >>> env.close()
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from .base import GoalEnv, float_box
from .mujoco_base import MujocoEnvMixin

ASSET = Path(__file__).resolve().parent / "assets" / "cube.xml"

# ---- reference constants (OGBench manipspace) -------------------------------------------------------
N_SUBSTEPS = 25  # 25 x 0.002 s = one 0.05 s control step
ACTION_SCALE = np.array([0.05, 0.05, 0.05, 0.3, 1.0])  # m, m, m, rad, closure per unit action
WORKSPACE_LOW = np.array([0.25, -0.35, 0.02])
WORKSPACE_HIGH = np.array([0.6, 0.35, 0.35])
YAW_LIMIT = np.pi
HAND_SAMPLING_LOW = np.array([0.25, -0.35, 0.20])  # hand start: inside the workspace, 0.20-0.35 m high
HAND_SAMPLING_HIGH = np.array([0.6, 0.35, 0.35])
CUBE_SAMPLING_LOW = np.array([0.3, -0.3])  # cube and target xy
CUBE_SAMPLING_HIGH = np.array([0.55, 0.3])
CUBE_HALF_SIZE = 0.02  # resting cube centre height z = 0.02
SUCCESS_RADIUS = 0.04  # m, position only
FINGER_TRAVEL = 0.0425  # m per finger: 8.5 cm opening, as the 2F-85
# Servo position target = pose + 0.05 m (TARGET_GAIN_PLUS @ max(u, 0) + TARGET_GAIN_MINUS @ min(u, 0))
# (u = the normalised xyz action): column j is the target offset, in units of the 0.05 m action, for
# u_j = +1 (PLUS) or u_j = -1 (MINUS, sign flipped). The identity would be OGBench's own rule (target =
# pose + action); the reference's arm does not move like that: its joint PD has different time constants
# per joint (kp / kv 11.25 /s shoulder and elbow, 20 /s wrist 1-2, 5 /s wrist 3) and no gravity
# compensation, which through its kinematics makes it answer by direction. Measured at the workspace
# centre (0.425, 0, 0.25), steady saturated step: -x 24.5 mm but +x 20.9 (x gains 1.078 / 0.922), +-y
# 21.4 / 21.3; and +-z lean toward the base, moving x by -3.9 / +4.8 mm per step (the z column's x
# entries) and y by +1.3 / -1.6. Entries below 0.03 (cross motions under 0.5 mm per step) are left out.
# Fitted with the servo gains of assets/cube.xml (docs/environments.md, tests/envs/test_cube.py). The
# response adds up over the components, as the reference's nearly does: over 11 saturated diagonal
# actions ours is within 2.2 mm per step of the reference's.
TARGET_GAIN_PLUS = np.array([
    [0.9222, 0.0, -0.1723],
    [0.0, 1.0022, 0.0609],
    [0.0, 0.0, 1.0052],
])
TARGET_GAIN_MINUS = np.array([
    [1.0781, 0.0, -0.2092],
    [0.0, 0.9969, 0.0737],
    [0.0, 0.0, 0.9954],
])

# ---- state layout (documented in the module docstring) ---------------------------------------------
NQ, NV = 13, 12
STATE_DIM = NQ + NV
HAND_POS = slice(0, 3)
HAND_YAW = 3
FINGERS = slice(4, 6)
CUBE_POS = slice(6, 9)
CUBE_QUAT = slice(9, 13)
PROPRIO_DIM = 5  # hand x, y, z, yaw, closure
GOAL_DIM = 3

# set_state plausibility limits (module docstring): qpos then qvel
_M, _Y, _F = 0.1, np.pi + 0.5, 0.005  # workspace margin (m), yaw limit (rad), finger margin (m)
STATE_LOW = np.r_[WORKSPACE_LOW - _M, -_Y, [-_F] * 2, [-1.0, -1.5, -0.02], [-1.01] * 4,
                  [-10.0] * 3, -100.0, [-10.0] * 2, [-20.0] * 3, [-500.0] * 3]
STATE_HIGH = np.r_[WORKSPACE_HIGH + _M, _Y, [FINGER_TRAVEL + _F] * 2, [2.0, 1.5, 1.0], [1.01] * 4,
                   [10.0] * 3, 100.0, [10.0] * 2, [20.0] * 3, [500.0] * 3]


def cube_outcome(achieved_goal, desired_goal) -> np.ndarray:
    """Cube-target distance / 0.04 m [...] of positions [..., 3]."""
    d = np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, dtype=np.float64)
    return np.sqrt(np.sum(d * d, axis=-1)) / SUCCESS_RADIUS


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` about z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def quat_yaw(quat: np.ndarray) -> float:
    """Yaw (rad, in (-pi, pi]) of a quaternion (w, x, y, z): heading of the rotated x axis."""
    w, x, y, z = quat
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def closure_from_state(state: np.ndarray) -> float:
    """Gripper closure in [0, 1] (0 open, 1 closed) from a state vector [S] (or qpos [13])."""
    return float(np.clip(np.mean(state[FINGERS]) / FINGER_TRAVEL, 0.0, 1.0))


class CubeEnv(MujocoEnvMixin, GoalEnv):
    """Single-cube pick-and-place with a floating gripper; see the module docstring for layouts.

    Args:
        resolution: side of the square "pixels" observation (224 reference, 64 for cpu presets).
        render_mode: ``"rgb_array"`` or ``None`` (``render()`` returns None; observations keep pixels).
        pixels: include "pixels" in observations (False skips rendering: scripted tests, fast rollouts).

    Shapes: pixels uint8 [H, W, 3]; state float64 [25]; proprio float64 [5]; goal_state float64 [3];
    action float32 [5].
    """

    state_dim = STATE_DIM
    goal_state_dim = GOAL_DIM
    state_low, state_high = STATE_LOW, STATE_HIGH
    reward_type = "sparse"
    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    # the movable object: the cube's centre x, y (m); default probe neighbourhood +-0.08 m (2 cube widths)
    object_xy = slice(CUBE_POS.start, CUBE_POS.start + 2)
    object_half_width = 0.08

    def __init__(self, resolution: int = 224, render_mode: str | None = "rgb_array", pixels: bool = True):
        super().__init__(resolution, render_mode, action_dim=5, proprio_space=float_box(PROPRIO_DIM), pixels=pixels)
        self._init_mujoco(mujoco.MjModel.from_xml_path(str(ASSET)))
        if self.model.nq != NQ or self.model.nv != NV:
            raise RuntimeError(f"cube.xml changed: nq={self.model.nq}, nv={self.model.nv}; update the layout")
        self._cube_qposadr = int(self.model.jnt_qposadr[self.model.joint("cube").id])
        self._target_mocap = int(self.model.body_mocapid[self.model.body("target").id])
        self._camera = self.model.camera("front_pixels").id
        self._target_yaw = 0.0
        self._success = False
        self._place_hand_default()

    # ---- gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Sample a start and a target (OGBench's sampling ranges, docs/environments.md).

        options (all optional): ``"state"`` [25] explicit start (overrides sampling);
        ``"goal_state"`` [3] explicit target position; ``"target_yaw"`` (rad) its drawn yaw.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        rng = self.np_random
        # Fixed draw order (hand, cube, target) so a seed gives the same episode whatever options set.
        hand = rng.uniform(HAND_SAMPLING_LOW, HAND_SAMPLING_HIGH)
        hand_yaw = rng.uniform(-np.pi, np.pi)
        cube_xy = rng.uniform(CUBE_SAMPLING_LOW, CUBE_SAMPLING_HIGH)
        cube_yaw = rng.uniform(0.0, 2 * np.pi)
        target_xy = rng.uniform(CUBE_SAMPLING_LOW, CUBE_SAMPLING_HIGH)
        target_yaw = rng.uniform(0.0, 2 * np.pi)

        if "state" in options:
            state = self._validate_state(options["state"])
        else:
            state = np.zeros(STATE_DIM)
            state[HAND_POS] = hand
            state[HAND_YAW] = hand_yaw
            state[CUBE_POS] = [cube_xy[0], cube_xy[1], CUBE_HALF_SIZE]
            state[CUBE_QUAT] = yaw_quat(cube_yaw)
        if "goal_state" in options:
            goal = self._validate_goal_state(options["goal_state"])
        else:
            goal = np.array([target_xy[0], target_xy[1], CUBE_HALF_SIZE])
        self._target_yaw = float(options.get("target_yaw", target_yaw))
        self.set_goal_state(goal)
        obs = self.set_state(state)
        return obs, self._step_info()

    def step(self, action):
        """Apply one 0.05 s control step; returns (obs, reward, terminated, truncated, info)."""
        u = self._validate_action(action)
        a = u * ACTION_SCALE
        q = self.data.qpos
        # Servo targets: pose + the per-direction offset of the action (TARGET_GAIN_PLUS / _MINUS)
        xyz = u[:3]
        offset = ACTION_SCALE[0] * (TARGET_GAIN_PLUS @ np.maximum(xyz, 0.0)
                                    + TARGET_GAIN_MINUS @ np.minimum(xyz, 0.0))
        self.data.ctrl[0:3] = np.clip(q[HAND_POS] + offset, WORKSPACE_LOW, WORKSPACE_HIGH)
        self.data.ctrl[3] = np.clip(q[HAND_YAW] + a[3], -YAW_LIMIT, YAW_LIMIT)
        self.data.ctrl[4] = np.clip(closure_from_state(q) + a[4], 0.0, 1.0) * FINGER_TRAVEL
        mujoco.mj_step(self.model, self.data, nstep=N_SUBSTEPS)
        # mj_step leaves body poses at the start of the last substep: refresh them for rendering.
        mujoco.mj_forward(self.model, self.data)
        self._success = self.is_success_now()
        obs, info = self._obs(), self._step_info()
        reward, terminated = self._reward_terminated(obs, info)
        return obs, reward, terminated, False, info

    # ---- GoalEnv API (render / close / get_state / _render come from MujocoEnvMixin) -------------

    def set_state(self, state) -> dict[str, np.ndarray]:
        s = self._validate_state(state)
        s = s.copy()
        quat = s[CUBE_QUAT]
        norm = np.linalg.norm(quat)
        if norm < 1e-9:
            raise ValueError("CubeEnv: state[9:13] (cube quaternion) must be non-zero")
        if abs(norm - 1.0) > 1e-9:  # e.g. float32 dataset rows; exact states are kept bit-for-bit
            s[CUBE_QUAT] = quat / norm
        self.data.qpos[:] = s[:NQ]
        self.data.qvel[:] = s[NQ:]
        self.data.qacc_warmstart[:] = 0.0
        # Servo targets at the current pose (nothing moves until the next step).
        self.data.ctrl[0:3] = np.clip(s[HAND_POS], WORKSPACE_LOW, WORKSPACE_HIGH)
        self.data.ctrl[3] = np.clip(s[HAND_YAW], -YAW_LIMIT, YAW_LIMIT)
        self.data.ctrl[4] = closure_from_state(s) * FINGER_TRAVEL
        mujoco.mj_forward(self.model, self.data)
        self._success = self.is_success_now()
        return self._obs()

    def resting_state(self, state) -> np.ndarray:
        """A copy of ``state`` [25] with every velocity (``qvel``, ``state[13:]``) zeroed.

        The configuration a still frame shows (velocities are not drawn); ``set_state`` runs no physics
        (it only recomputes the kinematics), so the cube stays exactly where the state puts it.
        """
        s = self._validate_state(state).copy()
        s[NQ:] = 0.0
        return s

    def get_goal_state(self) -> np.ndarray:
        return self.data.mocap_pos[self._target_mocap].copy()

    def goal_state_from_state(self, state) -> np.ndarray:
        """The goal a dataset row represents: the cube position [3] in that row (position-only success)."""
        return self._achieved_goal(self._validate_state(state))

    def _achieved_goal(self, state: np.ndarray) -> np.ndarray:
        return state[self._cube_qposadr : self._cube_qposadr + 3].copy()

    def set_goal_state(self, goal_state) -> None:
        g = self._validate_goal_state(goal_state)
        self.data.mocap_pos[self._target_mocap] = g
        self.data.mocap_quat[self._target_mocap] = yaw_quat(self._target_yaw)
        mujoco.mj_kinematics(self.model, self.data)
        self._success = self.is_success_now()

    def render_goal(self) -> np.ndarray:
        """The scene with the cube drawn at the target pose (hand where it is), uint8 [H, W, 3]."""
        adr = self._cube_qposadr

        def cube_at_target(qpos):
            qpos[adr : adr + 3] = self.get_goal_state()
            qpos[adr + 3 : adr + 7] = yaw_quat(self._target_yaw)

        return self._render_with_qpos(cube_at_target)

    def compute_outcome(self, achieved_goal, desired_goal) -> np.ndarray:
        """Cube-target distance / 0.04 m [...] (1 = success boundary)."""
        return cube_outcome(achieved_goal, desired_goal)

    def compute_success(self, achieved_goal, desired_goal) -> np.ndarray:
        """distance <= 0.04 m [...] (the reference uses <=; 1e-12 absorbs the division's rounding)."""
        return np.asarray(cube_outcome(achieved_goal, desired_goal)) < 1.0 + 1e-12

    def is_success_now(self) -> bool:
        return bool(self.compute_success(self.data.qpos[CUBE_POS], self.get_goal_state()))

    def is_success(self) -> bool:
        """||cube - target|| <= 0.04 m at the last step (or after reset / set_state)."""
        return bool(self._success)

    # ---- internals -----------------------------------------------------------------------------
    def _place_hand_default(self) -> None:
        # qpos0 puts the hand at the world origin, inside the floor; start from a sane pose instead.
        s = np.zeros(STATE_DIM)
        s[HAND_POS] = [0.425, 0.0, 0.25]
        s[CUBE_POS] = [0.425, 0.0, CUBE_HALF_SIZE]
        s[CUBE_QUAT] = [1.0, 0.0, 0.0, 0.0]
        self.set_goal_state(np.array([0.425, 0.0, CUBE_HALF_SIZE]))
        self.data.qpos[:] = s[:NQ]
        mujoco.mj_forward(self.model, self.data)

    def _proprio(self) -> np.ndarray:
        q = self.data.qpos
        return np.array([q[0], q[1], q[2], q[HAND_YAW], closure_from_state(q)], dtype=np.float64)

    def _obs(self) -> dict[str, np.ndarray]:
        obs: dict[str, np.ndarray] = {}
        if self.pixels:
            obs["pixels"] = self._render()
        obs["state"] = self.get_state()
        obs["proprio"] = self._proprio()
        obs["goal_state"] = self.get_goal_state()
        obs.update(self._goal_entries(obs["state"], obs["goal_state"]))
        return obs

    def _step_info(self) -> dict[str, Any]:
        return self._info(self._success, self.outcome())
