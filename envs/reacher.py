"""Reacher: dm_control's two-link planar reacher on plain mujoco, with the ``qpos_match`` goal task.

The MJCF (``assets/reacher.xml``) restates dm_control's ``reacher.xml`` so the joint trajectories
equal dm_control's under the same torques. The wrapper adds what the reference (stable-worldmodel's
``swm/ReacherDMControl-v0``, task ``qpos_match``) adds: action repeat 2, so one env step is
2 x 0.02 s = 0.04 s, and success when both joint angles are within 0.05 rad of the goal angles (raw
angles, no wrapping), checked after each physics substep and held over the substeps of a step.

Action (A = 2): ``Box(-1, 1)`` motor controls (torque = 0.05 * u N m); out-of-range values are clipped,
NaN/inf raise ValueError.

State (S = 4, float64): qpos (shoulder, wrist; rad) then qvel (rad/s). ``set_state`` refuses a wrist
beyond +-180 deg (limit 160; full torque presses ~5 deg into the soft limit), a shoulder beyond
+-1000 rad and speeds beyond 1000 rad/s (random torques reach ~10): such rows are not Reacher states.
proprio (P = 4): the same vector (the arm's joints are all of its state).
goal_state (G = 2): goal qpos (shoulder, wrist; rad).
achieved_goal (2): qpos; desired_goal (2) = goal_state (gymnasium-robotics convention).
Reward: 1.0 when both joints are within 0.05 rad at the end of the step, ``= compute_reward(achieved_goal,
desired_goal)``; ``info["is_success"]`` is the reference's test (any physics substep of the step), so in
the rare step that passes through the goal between substeps it is True while the reward is 0.
pixels: uint8 [R, R, 3] from the top-down camera "fixed" (the target sphere is invisible).

Reset (dm_control's ``randomize_limited_and_rotational_joints``): shoulder U[-pi, pi], wrist
U[-160, 160] deg, velocities 0. The goal qpos is drawn the same way (``goal_sampling="qpos"``, default)
or from a dm_control target position, radius U(0.05, 0.20) m and angle U(0, 2 pi), solved by inverse
kinematics with a random elbow side (``goal_sampling="target"``).

Example:
    >>> from aniso_envs.reacher import ReacherEnv
    >>> env = ReacherEnv(resolution=64)
    >>> obs, info = env.reset(seed=0)
    >>> obs["pixels"].shape, obs["state"].shape, obs["goal_state"].shape
    ((64, 64, 3), (4,), (2,))
    >>> obs, reward, terminated, truncated, info = env.step([0.5, -1.0])
    >>> bool(info["is_success"]), bool(info["outcome"] > 0), sorted(obs)
    (False, True, ['achieved_goal', 'desired_goal', 'goal_state', 'pixels', 'proprio', 'state'])
    >>> env.close()
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from .base import GoalEnv, check_flag, float_box
from .mujoco_base import MujocoEnvMixin

ASSET = Path(__file__).resolve().parent / "assets" / "reacher.xml"

ACTION_REPEAT = 2  # 2 x 0.02 s physics steps per env step
SUCCESS_TOLERANCE = 0.05  # rad, per joint, raw angles
WRIST_LIMIT = np.deg2rad(160.0)
ARM_LENGTH = 0.12  # shoulder -> wrist (m)
HAND_LENGTH = 0.12  # wrist -> finger centre (m)
TARGET_RADIUS = (0.05, 0.20)  # dm_control target radius range (m)
STATE_DIM, GOAL_DIM = 4, 2
# set_state plausibility limits: wrist limit + 20 deg, 1000 rad of shoulder winding, 1000 rad/s
STATE_LIMIT = np.array([1000.0, np.deg2rad(180.0), 1000.0, 1000.0])


def reacher_outcome(achieved_goal, desired_goal) -> np.ndarray:
    """Largest joint-angle error / 0.05 rad [...] of joint angles [..., 2] (raw angles)."""
    d = np.abs(np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, dtype=np.float64))
    return np.max(d, axis=-1) / SUCCESS_TOLERANCE


def forward_kinematics(qpos: np.ndarray) -> np.ndarray:
    """Finger-centre xy (m) of joint angles [2] (shoulder, wrist)."""
    q1, q2 = float(qpos[0]), float(qpos[1])
    return np.array(
        [
            ARM_LENGTH * np.cos(q1) + HAND_LENGTH * np.cos(q1 + q2),
            ARM_LENGTH * np.sin(q1) + HAND_LENGTH * np.sin(q1 + q2),
        ]
    )


def inverse_kinematics(xy: np.ndarray, elbow: float = 1.0) -> np.ndarray:
    """Joint angles [2] that put the finger centre at ``xy``; ``elbow`` = +1 or -1 picks the side.

    Reachable radii are [0, 0.24] m; the wrist limit (160 deg) excludes radii below 0.042 m.
    """
    x, y = float(xy[0]), float(xy[1])
    r2 = x * x + y * y
    c2 = (r2 - ARM_LENGTH**2 - HAND_LENGTH**2) / (2 * ARM_LENGTH * HAND_LENGTH)
    q2 = float(np.sign(elbow) or 1.0) * float(np.arccos(np.clip(c2, -1.0, 1.0)))
    q2 = float(np.clip(q2, -WRIST_LIMIT, WRIST_LIMIT))
    q1 = float(np.arctan2(y, x) - np.arctan2(HAND_LENGTH * np.sin(q2), ARM_LENGTH + HAND_LENGTH * np.cos(q2)))
    return np.array([q1, q2])


class ReacherEnv(MujocoEnvMixin, GoalEnv):
    """Two-link planar reacher with a joint-space goal (see the module docstring for the layouts).

    Args:
        resolution: side of the square "pixels" observation (224 reference, 64 for cpu presets; 16..640).
        render_mode: ``"rgb_array"`` or ``None`` (``render()`` returns None; observations keep pixels).
        pixels: include "pixels" in observations (False skips rendering).
        goal_sampling: ``"qpos"`` (goal angles drawn like the start) or ``"target"`` (from a target
            position, dm_control's distribution).
        action_repeat: physics steps per env step (2 in the reference).
        reflections: draw the floor's mirror reflection (dm_control's material has reflectance 0.2).
            Off by default: it triples the software-rendering cost (~600 -> ~200 frames/s at 64 px)
            and changes the image by ~1.5/255 on average (the thin bright wall rims, a faint arm
            reflection); turn it on to match dm_control frames, e.g. with imported reference data.

    Shapes: pixels uint8 [R, R, 3]; state / proprio float64 [4]; goal_state float64 [2]; action [2].
    """

    state_dim = STATE_DIM
    goal_state_dim = GOAL_DIM
    state_low, state_high = -STATE_LIMIT, STATE_LIMIT
    reward_type = "sparse"
    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        resolution: int = 224,
        render_mode: str | None = "rgb_array",
        pixels: bool = True,
        goal_sampling: str = "qpos",
        action_repeat: int = ACTION_REPEAT,
        reflections: bool = False,
    ):
        super().__init__(resolution, render_mode, action_dim=2, proprio_space=float_box(STATE_DIM), pixels=pixels)
        if goal_sampling not in ("qpos", "target"):
            raise ValueError(f"ReacherEnv: goal_sampling must be 'qpos' or 'target', got {goal_sampling!r}")
        self.goal_sampling = goal_sampling
        self.action_repeat = int(action_repeat)
        self.reflections = check_flag(reflections, "reflections", "ReacherEnv")
        self._init_mujoco(mujoco.MjModel.from_xml_path(str(ASSET)))
        self._camera = self.model.camera("fixed").id
        self._target_geom = self.model.geom("target").id
        self._goal = np.zeros(GOAL_DIM)
        self._success = False
        mujoco.mj_forward(self.model, self.data)

    # ---- gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Sample start and goal angles.

        options (all optional): ``"state"`` [4] or ``"qpos"`` [2] explicit start (velocity 0 with qpos);
        ``"goal_state"`` [2] explicit goal angles; ``"target_position"`` [2] goal finger xy (solved by
        IK, elbow side ``"elbow"`` = +1 / -1, default +1).
        """
        super().reset(seed=seed)
        options = dict(options or {})
        rng = self.np_random
        # Fixed draw order so one seed gives the same start whatever the goal options are.
        start = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-WRIST_LIMIT, WRIST_LIMIT), 0.0, 0.0])
        goal_qpos = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-WRIST_LIMIT, WRIST_LIMIT)])
        radius, angle = rng.uniform(*TARGET_RADIUS), rng.uniform(0.0, 2 * np.pi)
        elbow = 1.0 if rng.uniform() < 0.5 else -1.0

        if "state" in options:
            start = self._validate_state(options["state"])
        elif "qpos" in options:
            qpos = self._validate_vector(options["qpos"], 2, "qpos", "ReacherEnv")
            start = np.concatenate([qpos, [0.0, 0.0]])
        if "goal_state" in options:
            goal = self._validate_goal_state(options["goal_state"])
        elif "target_position" in options:
            xy = self._validate_vector(options["target_position"], 2, "target_position", "ReacherEnv")
            goal = inverse_kinematics(xy, float(options.get("elbow", 1.0)))
        elif self.goal_sampling == "target":
            goal = inverse_kinematics(radius * np.array([np.cos(angle), np.sin(angle)]), elbow)
        else:
            goal = goal_qpos
        self.set_goal_state(goal)
        obs = self.set_state(start)
        return obs, self._step_info()

    def step(self, action):
        """Apply ``action`` for ``action_repeat`` physics steps; returns (obs, reward, terminated,
        truncated, info). ``info["is_success"]`` is True if the goal was matched after any substep;
        ``info["outcome"]`` is read at the end of the step."""
        self.data.ctrl[:] = self._validate_action(action)
        success = False
        for _ in range(self.action_repeat):
            mujoco.mj_step(self.model, self.data)
            success = success or self._qpos_match(self.data.qpos)
        # mj_step leaves body poses at the start of the last substep: refresh them for rendering.
        mujoco.mj_forward(self.model, self.data)
        self._success = success
        obs, info = self._obs(), self._step_info()
        reward, terminated = self._reward_terminated(obs, info)
        return obs, reward, terminated, False, info

    # ---- GoalEnv API (render / close / get_state / _render come from MujocoEnvMixin) -------------

    def set_state(self, state) -> dict[str, np.ndarray]:
        s = self._validate_state(state)
        self.data.qpos[:] = s[:2]
        self.data.qvel[:] = s[2:]
        self.data.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._success = self._qpos_match(self.data.qpos)
        return self._obs()

    def get_goal_state(self) -> np.ndarray:
        return self._goal.copy()

    def goal_state_from_state(self, state) -> np.ndarray:
        """The goal a dataset row represents: its joint angles qpos [2] (``qpos_match``)."""
        return self._validate_state(state)[:2].copy()

    def _achieved_goal(self, state: np.ndarray) -> np.ndarray:
        return state[:2].copy()

    def set_goal_state(self, goal_state) -> None:
        self._goal = self._validate_goal_state(goal_state).copy()
        # The (invisible) target sphere sits at the goal finger position, as dm_control places it.
        self.model.geom_pos[self._target_geom, :2] = forward_kinematics(self._goal)
        self._success = self._qpos_match(self.data.qpos)

    def render_goal(self) -> np.ndarray:
        """The arm drawn at the goal angles (the state is restored afterwards), uint8 [R, R, 3]."""
        def at_goal(qpos):
            qpos[:] = self._goal

        return self._render_with_qpos(at_goal)

    def compute_outcome(self, achieved_goal, desired_goal) -> np.ndarray:
        """Largest joint-angle error / 0.05 rad [...] (raw angles; 1 = success boundary)."""
        return reacher_outcome(achieved_goal, desired_goal)

    def compute_success(self, achieved_goal, desired_goal) -> np.ndarray:
        """Both |qpos - goal| < 0.05 rad [...] (the ``qpos_match`` test at one instant)."""
        d = np.abs(np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, dtype=np.float64))
        return np.all(d < SUCCESS_TOLERANCE, axis=-1)

    def is_success(self) -> bool:
        """The qpos_match test of the last step (any substep), or of the state after reset/set_state."""
        return bool(self._success)

    # ---- internals -----------------------------------------------------------------------------
    def _qpos_match(self, qpos: np.ndarray) -> bool:
        return bool(np.all(np.abs(qpos - self._goal) < SUCCESS_TOLERANCE))

    def _configure_scene(self, scene: mujoco.MjvScene) -> None:
        # The ground fills the top-down view, so the skybox never shows: skip drawing it.
        scene.flags[int(mujoco.mjtRndFlag.mjRND_SKYBOX)] = 0
        scene.flags[int(mujoco.mjtRndFlag.mjRND_REFLECTION)] = int(self.reflections)

    def _obs(self) -> dict[str, np.ndarray]:
        obs: dict[str, np.ndarray] = {}
        if self.pixels:
            obs["pixels"] = self._render()
        state = self.get_state()
        obs["state"] = state
        obs["proprio"] = state.copy()
        obs["goal_state"] = self._goal.copy()
        obs.update(self._goal_entries(state, self._goal))
        return obs

    def _step_info(self) -> dict[str, Any]:
        return self._info(self._success, self.outcome())
