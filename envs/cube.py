"""Cube: single-cube pick-and-place with a floating parallel gripper (OGBench ``cube-single``, smaller).

The reference is a UR5e arm with a Robotiq 2F-85 gripper driven through differential IK. Following
ENVIRONMENTS.md ("a faithful smaller model is acceptable"), the arm is replaced by a floating,
gravity-compensated hand (x, y, z slides + yaw hinge, PD position servos) with two coupled sliding
fingers, tuned so that one control step moves it as the reference does (``assets/cube.xml``). Kept
exactly: physics options (dt 0.002 s x 25 substeps, implicitfast, elliptic cones, impratio 10), the
cube (4 cm, density 1240, friction (1, 0.005, 0.0001), solref 0.004 1), the action semantics, the
workspace, the sampling ranges, the ``front_pixels`` camera and the 0.04 m success rule.

Action (A = 5), ``Box(-1, 1)``, de-normalised to increments relative to the *current* pose:
    (dx, dy, dz) * 0.05 m, dyaw * 0.3 rad, dclosure * 1.0
    position target = hand position + (dx, dy, dz), clipped to the workspace
                      [0.25, 0.6] x [-0.35, 0.35] x [0.02, 0.35] m
    yaw target      = hand yaw + dyaw, clipped to [-pi, pi] (as the reference clips it)
    closure target  = current closure + dclosure, clipped to [0, 1]; +1 closes

State layout (S = 25, float64) = ``qpos`` (13) then ``qvel`` (12):
    [0:3]   hand position x, y, z (m; the pinch point between the pads)
    [3]     hand yaw (rad)
    [4:6]   finger travel left, right (m, 0 open .. 0.0425 closed; coupled)
    [6:9]   cube position (m)            [9:13]  cube orientation quaternion (w, x, y, z)
    [13:16] hand linear velocity         [16]    hand yaw rate
    [17:19] finger velocities            [19:22] cube linear velocity   [22:25] cube angular velocity
The servo targets are not state: every step recomputes them from the current pose and the action, and
the model runs without solver warm start, so ``set_state(get_state())`` continues bit-for-bit.

proprio (P = 5): hand x, y, z, yaw, closure.   goal_state (G = 3): target cube position (m). The
target also has a yaw (sampled, used only to draw the goal image); it is not part of the success test.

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

import os
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")  # must precede the mujoco import (STACK.md)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from gymnasium import spaces  # noqa: E402

from ._egl import MujocoEnvMixin, open_renderer  # noqa: E402
from .base import GoalEnv  # noqa: E402

ASSET = Path(__file__).resolve().parent / "assets" / "cube.xml"

# ---- reference constants (ENVIRONMENTS.md / OGBench manipspace) ----------------------------------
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
        render_mode: only ``"rgb_array"``.
        pixels: include "pixels" in observations (False skips rendering: scripted tests, fast rollouts).

    Shapes: pixels uint8 [H, W, 3]; state float64 [25]; proprio float64 [5]; goal_state float64 [3];
    action float32 [5].
    """

    state_dim = STATE_DIM
    goal_state_dim = GOAL_DIM
    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, resolution: int = 224, render_mode: str | None = "rgb_array", pixels: bool = True):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"CubeEnv: render_mode must be 'rgb_array' or None, got {render_mode!r}")
        self.resolution = int(resolution)
        self.render_mode = render_mode
        self.pixels = bool(pixels)
        self.model = mujoco.MjModel.from_xml_path(str(ASSET))
        self.data = mujoco.MjData(self.model)
        if self.model.nq != NQ or self.model.nv != NV:
            raise RuntimeError(f"cube.xml changed: nq={self.model.nq}, nv={self.model.nv}; update the layout")
        self._cube_qposadr = int(self.model.jnt_qposadr[self.model.joint("cube").id])
        self._target_mocap = int(self.model.body_mocapid[self.model.body("target").id])
        self._camera = self.model.camera("front_pixels").id
        self._renderer: mujoco.Renderer | None = None
        self._target_yaw = 0.0
        self._success = False

        self.action_space = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)
        obs_spaces: dict[str, spaces.Space] = {}
        if self.pixels:
            obs_spaces["pixels"] = spaces.Box(0, 255, (self.resolution, self.resolution, 3), np.uint8)
        obs_spaces["state"] = spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float64)
        obs_spaces["proprio"] = spaces.Box(-np.inf, np.inf, (PROPRIO_DIM,), np.float64)
        obs_spaces["goal_state"] = spaces.Box(-np.inf, np.inf, (GOAL_DIM,), np.float64)
        self.observation_space = spaces.Dict(obs_spaces)
        self._place_hand_default()

    # ---- gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Sample a start and a target (ENVIRONMENTS.md "Sampling").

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
        return obs, self._info()

    def step(self, action):
        """Apply one 0.05 s control step; returns (obs, reward, terminated, truncated, info)."""
        a = self._validate_action(action) * ACTION_SCALE
        q = self.data.qpos
        self.data.ctrl[0:3] = np.clip(q[HAND_POS] + a[:3], WORKSPACE_LOW, WORKSPACE_HIGH)
        self.data.ctrl[3] = np.clip(q[HAND_YAW] + a[3], -YAW_LIMIT, YAW_LIMIT)
        self.data.ctrl[4] = np.clip(closure_from_state(q) + a[4], 0.0, 1.0) * FINGER_TRAVEL
        mujoco.mj_step(self.model, self.data, nstep=N_SUBSTEPS)
        # mj_step leaves body poses at the start of the last substep: refresh them for rendering.
        mujoco.mj_forward(self.model, self.data)
        self._success = self.outcome() < 1.0 + 1e-12  # <= 0.04 m counts (the reference uses <=)
        return self._obs(), float(self._success), False, False, self._info()

    # ---- GoalEnv API (render / close / get_state come from MujocoEnvMixin) -----------------------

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
        # Servo targets at the current pose: a restored state holds still until the next action.
        self.data.ctrl[0:3] = np.clip(s[HAND_POS], WORKSPACE_LOW, WORKSPACE_HIGH)
        self.data.ctrl[3] = np.clip(s[HAND_YAW], -YAW_LIMIT, YAW_LIMIT)
        self.data.ctrl[4] = closure_from_state(s) * FINGER_TRAVEL
        mujoco.mj_forward(self.model, self.data)
        self._success = self.outcome() < 1.0 + 1e-12
        return self._obs()

    def get_goal_state(self) -> np.ndarray:
        return self.data.mocap_pos[self._target_mocap].copy()

    def goal_state_from_state(self, state) -> np.ndarray:
        """The goal a dataset row represents: the cube position [3] in that row (position-only success)."""
        s = self._validate_state(state)
        return s[self._cube_qposadr : self._cube_qposadr + 3].copy()

    def set_goal_state(self, goal_state) -> None:
        g = self._validate_goal_state(goal_state)
        self.data.mocap_pos[self._target_mocap] = g
        self.data.mocap_quat[self._target_mocap] = yaw_quat(self._target_yaw)
        mujoco.mj_kinematics(self.model, self.data)
        self._success = self.outcome() < 1.0 + 1e-12

    def render_goal(self) -> np.ndarray:
        """The scene with the cube drawn at the target pose (hand where it is), uint8 [H, W, 3]."""
        qpos = self.data.qpos.copy()
        adr = self._cube_qposadr
        self.data.qpos[adr : adr + 3] = self.get_goal_state()
        self.data.qpos[adr + 3 : adr + 7] = yaw_quat(self._target_yaw)
        mujoco.mj_kinematics(self.model, self.data)
        try:
            return self._render()
        finally:
            self.data.qpos[:] = qpos
            mujoco.mj_forward(self.model, self.data)

    def outcome(self, state: np.ndarray | None = None, goal_state: np.ndarray | None = None) -> float:
        """Cube-target distance / 0.04 m (1 = success boundary)."""
        s = self.get_state() if state is None else self._validate_state(state)
        g = self.get_goal_state() if goal_state is None else self._validate_goal_state(goal_state)
        return float(np.linalg.norm(s[CUBE_POS] - g) / SUCCESS_RADIUS)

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

    def _render(self) -> np.ndarray:
        if self._renderer is None:
            self._renderer = open_renderer(self, self.model, self.resolution)
        self._renderer.update_scene(self.data, camera=self._camera)
        return self._renderer.render()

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
        return obs

    def _info(self) -> dict[str, Any]:
        return {"is_success": bool(self._success), "outcome": self.outcome()}
