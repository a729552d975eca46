"""PointMaze: gymnasium-robotics' ``PointMaze_UMaze-v3`` / ``PointMaze_Medium-v3``, observed from pixels.

The physics, the maze, the reset distribution and the success radius are gymnasium-robotics' own: this
env holds a ``gymnasium_robotics.envs.maze.point_maze.PointMazeEnv`` and steps it, so a seeded episode
is the one ``gymnasium.make("PointMaze_UMaze-v3")`` gives (tests/envs/test_pointmaze.py checks the
trajectories bit for bit). Added on top, as for the other aniso_envs: a ``pixels`` observation, the
``state`` / ``proprio`` / ``goal_state`` keys, ``set_state`` / ``set_goal_state`` and ``render_goal``.

    ball     2-DoF point mass (sphere r 0.1 m, 4.19 kg), force actuated: action in [-1, 1]^2 times
             100 N; velocity clipped to +-5 m/s per axis before every step; dt 0.01 s, one physics
             step per env step (gymnasium-robotics' v3 settings)
    maze     1 m cells, walls 0.4 m high; UMaze 5 x 5 cells, Medium 8 x 8 (``maps.U_MAZE``,
             ``maps.MEDIUM_MAZE``)
    reset    goal and start at random free cells (start not the goal's cell), each +-0.25 m uniform
             noise (gymnasium-robotics' draws, from the seed passed to ``reset``)
    success  ||ball xy - goal xy|| <= 0.45 m; ``outcome = distance / 0.45``

Pixels: a top-down view of the maze interior (the outer wall ring just visible at the edges), rendered
with shadows, skybox and reflections off (64 px: ~250 frames/s on one core here instead of ~120 with
shadows). The red goal marker of gymnasium-robotics is hidden (the goal is not drawn, as in the other
envs); ``render_goal`` draws the ball at the goal.

Vectors (float64):
    state         [4]  ball x, y (m), vx, vy (m/s) (gymnasium-robotics' "observation"); ``set_state``
                       refuses positions 0.5 m or more outside the maze and speeds above 50 m/s
    proprio       [4]  the same vector
    goal_state    [2]  goal x, y (m)
    achieved_goal [2]  ball x, y;  desired_goal [2] = goal_state

Reward: gymnasium-robotics' ``compute_reward`` (``reward_type="sparse"``: 1.0 within 0.45 m;
``"dense"``: exp(-distance)). ``terminated`` only with ``terminate_on_success=True`` (gymnasium-robotics'
``continuing_task=False``); the registered ids truncate at 300 (UMaze) / 600 (Medium) steps.

``set_state`` zeroes the solver's warm start (as a fresh gymnasium-robotics reset does), so a restored
state continues exactly like a reset to that state; a trajectory in wall contact restored mid-way can
differ from its original in the last bits (the original carried the warm start of its history).

Example:
    >>> env = PointMazeEnv(resolution=64)
    >>> obs, info = env.reset(seed=0)
    >>> obs["pixels"].shape, obs["state"].shape, obs["goal_state"].shape
    ((64, 64, 3), (4,), (2,))
    >>> obs, reward, terminated, truncated, info = env.step([1.0, 0.0])
    >>> bool(obs["state"][2] > 0), bool(info["is_success"]) == (reward == 1.0)
    (True, True)
    >>> env.close()
"""

from __future__ import annotations

import contextlib
import io
import os
from typing import Any

import mujoco
import numpy as np

from .base import GoalEnv, float_box
from .mujoco_base import MujocoEnvMixin

# gymnasium_robotics prints a notification about its Adroit envs to stderr at import: silence it.
with contextlib.redirect_stderr(io.StringIO()):
    from gymnasium_robotics.envs.maze import maps
    from gymnasium_robotics.envs.maze.point_maze import (
        PointMazeEnv as _RoboticsPointMaze,
    )

MAZES = {"umaze": maps.U_MAZE, "medium": maps.MEDIUM_MAZE}
SUCCESS_RADIUS = 0.45  # m, gymnasium-robotics' goal radius
STATE_MARGIN = 0.5  # m beyond the maze's outer walls
SPEED_LIMIT = 50.0  # m/s; the env clips to 5 before each step
VIEW_MARGIN = 0.15  # m of the outer wall ring kept in view
WALL_TOP = 0.4  # m (maze_height 0.4 x scaling 1)


def maze_outcome(achieved_goal, desired_goal) -> np.ndarray:
    """distance / 0.45 m [...] of ball positions [..., 2] to goals [..., 2]."""
    d = np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, dtype=np.float64)
    return np.linalg.norm(d, axis=-1) / SUCCESS_RADIUS


class PointMazeEnv(MujocoEnvMixin, GoalEnv):
    """gymnasium-robotics' PointMaze with pixels and the aniso_envs goal/state API.

    Args:
        maze: ``"umaze"`` (``PointMaze_UMaze-v3``) or ``"medium"`` (``PointMaze_Medium-v3``).
        resolution: side of the square "pixels" observation (224 reference size, 64 for cpu presets).
        render_mode: ``"rgb_array"`` or ``None`` (``render()`` returns None; observations keep pixels).
        pixels: include "pixels" in observations (False skips rendering).
        reward_type: ``"sparse"`` (the registered ids' default) or ``"dense"``.
        terminate_on_success: end the episode on success (gymnasium-robotics' ``continuing_task=False``).

    Shapes: pixels uint8 [R, R, 3]; state / proprio float64 [4]; goal_state float64 [2]; action [2].
    """

    state_dim = 4
    goal_state_dim = 2
    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(
        self,
        maze: str = "umaze",
        resolution: int = 224,
        render_mode: str | None = "rgb_array",
        pixels: bool = True,
        reward_type: str = "sparse",
        terminate_on_success: bool = False,
    ) -> None:
        if maze not in MAZES:
            raise ValueError(f"PointMazeEnv: maze must be one of {sorted(MAZES)}, got {maze!r}")
        if reward_type not in ("sparse", "dense"):
            raise ValueError(f"PointMazeEnv: reward_type must be 'sparse' or 'dense', got {reward_type!r}")
        # action [-1, 1]^2, gymnasium-robotics' own action space (its actuators' ctrlrange)
        super().__init__(
            resolution, render_mode, action_dim=2, proprio_space=float_box(4), pixels=pixels,
            terminate_on_success=terminate_on_success,
        )
        self.maze_name = maze
        self.maze_map = MAZES[maze]
        self.reward_type = reward_type
        self._maze = _RoboticsPointMaze(
            maze_map=self.maze_map, render_mode=None, reward_type=reward_type,
            continuing_task=True, reset_target=False,
        )
        with contextlib.suppress(OSError):  # the model is loaded: drop gymnasium-robotics' temp MJCF
            os.remove(self._maze.tmp_xml_file_path)
        self._init_mujoco(self._maze.point_env.model, self._maze.point_env.data)
        # The goal is not drawn (as in the other envs): hide gymnasium-robotics' red target sphere.
        self.model.site_rgba[self.model.site("target").id, 3] = 0.0
        half_w = len(self.maze_map[0]) / 2.0 * self._maze.maze.maze_size_scaling
        half_h = len(self.maze_map) / 2.0 * self._maze.maze.maze_size_scaling
        self.state_low = np.array([-half_w - STATE_MARGIN, -half_h - STATE_MARGIN, -SPEED_LIMIT, -SPEED_LIMIT])
        self.state_high = -self.state_low
        self._camera = self._top_down_camera(half_w, half_h)
        self._maze.reset(seed=0)  # a valid start; every episode begins with reset() anyway

    def _top_down_camera(self, half_w: float, half_h: float) -> mujoco.MjvCamera:
        """Free camera straight down on the maze centre, x to the right, y up, framing the interior."""
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = (0.0, 0.0, 0.0)
        cam.elevation, cam.azimuth = -90.0, 90.0
        half = max(half_w, half_h) - self._maze.maze.maze_size_scaling + VIEW_MARGIN  # interior + margin
        fovy = np.deg2rad(float(self.model.vis.global_.fovy))
        cam.distance = half / np.tan(fovy / 2.0) + WALL_TOP  # the wall tops' plane fills the frame
        return cam

    # ---- gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """gymnasium-robotics' reset (same seed, same episode), then optional overrides.

        options (all optional): ``"goal_cell"`` / ``"reset_cell"`` (row, col) as in gymnasium-robotics;
        ``"state"`` [4] explicit start; ``"goal_state"`` [2] explicit goal position.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        cells = {k: options[k] for k in ("goal_cell", "reset_cell") if k in options}
        self._maze.reset(seed=seed, options=cells or None)
        if options.get("goal_state") is not None:
            self.set_goal_state(options["goal_state"])
        if options.get("state") is not None:
            obs = self.set_state(options["state"])
        else:
            obs = self._obs()
        return obs, self._step_info()

    def step(self, action):
        """One gymnasium-robotics step (velocity clip, 0.01 s of physics); returns the 5-tuple."""
        a = self._validate_action(action)
        self._maze.step(a)
        # mj_step leaves body poses at the start of the step: refresh them for the image.
        mujoco.mj_forward(self.model, self.data)
        obs, info = self._obs(), self._step_info()
        reward, terminated = self._reward_terminated(obs, info)
        return obs, reward, terminated, False, info

    def close(self) -> None:
        super().close()  # the renderer (MujocoEnvMixin)
        self._maze.close()

    # ---- GoalEnv API ---------------------------------------------------------------------------
    def set_state(self, state) -> dict[str, np.ndarray]:
        s = self._validate_state(state)
        self.data.qacc_warmstart[:] = 0.0
        self._maze.point_env.set_state(s[:2], s[2:])  # gymnasium's MujocoEnv.set_state: mj_forward
        return self._obs()

    def get_goal_state(self) -> np.ndarray:
        return np.array(self._maze.goal, dtype=np.float64)

    def goal_state_from_state(self, state) -> np.ndarray:
        """The goal a dataset row represents: its ball position [2]."""
        return self._validate_state(state)[:2].copy()

    def _achieved_goal(self, state: np.ndarray) -> np.ndarray:
        return state[:2].copy()

    def set_goal_state(self, goal_state) -> None:
        self._maze.goal = self._validate_goal_state(goal_state).copy()
        self._maze.update_target_site_pos()

    def compute_outcome(self, achieved_goal, desired_goal) -> np.ndarray:
        return maze_outcome(achieved_goal, desired_goal)

    def compute_success(self, achieved_goal, desired_goal) -> np.ndarray:
        """gymnasium-robotics' test: distance <= 0.45 m [...]."""
        d = np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, dtype=np.float64)
        return np.linalg.norm(d, axis=-1) <= SUCCESS_RADIUS

    def compute_reward(self, achieved_goal, desired_goal, info=None) -> np.ndarray:
        """gymnasium-robotics' own ``compute_reward`` (sparse: 1.0 within 0.45 m; dense: exp(-d))."""
        a = np.asarray(achieved_goal, dtype=np.float64)
        return np.asarray(self._maze.compute_reward(a, np.asarray(desired_goal, dtype=np.float64), info), np.float64)

    def render_goal(self) -> np.ndarray:
        """The maze with the ball drawn at the goal (the state is restored afterwards), uint8 [R, R, 3]."""
        def at_goal(qpos):
            qpos[:] = self.get_goal_state()

        return self._render_with_qpos(at_goal)

    # ---- internals -----------------------------------------------------------------------------
    def _configure_scene(self, scene: mujoco.MjvScene) -> None:
        for flag in ("mjRND_SHADOW", "mjRND_SKYBOX", "mjRND_REFLECTION"):  # none shows top-down
            scene.flags[int(getattr(mujoco.mjtRndFlag, flag))] = 0

    def _obs(self) -> dict[str, np.ndarray]:
        obs: dict[str, np.ndarray] = {}
        if self.pixels:
            obs["pixels"] = self._render()
        state = self.get_state()
        goal = self.get_goal_state()
        obs.update(state=state, proprio=state.copy(), goal_state=goal, **self._goal_entries(state, goal))
        return obs

    def _step_info(self) -> dict[str, Any]:
        achieved, goal = self.data.qpos[:2], self.get_goal_state()
        return self._info(self.compute_success(achieved, goal), maze_outcome(achieved, goal))
