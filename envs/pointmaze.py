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
``info`` carries ``"is_success"`` (the contract's key) and ``"success"`` (gymnasium-robotics' key), the
same flag.

gymnasium-robotics' constructor keywords are taken with its meaning, so code written for
``gym.make("PointMaze_UMaze-v3", ...)`` runs unchanged: ``maze_map`` (a custom map, replacing ``maze``),
``continuing_task`` (``False`` = ``terminate_on_success=True``) and ``reset_target`` (with a continuing
task, a reached goal is replaced by a new random one, drawn from the reset's seeded generator as
gymnasium-robotics draws it: that step's observation and reward still refer to the goal it reached, the
next step's to the new one).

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

gymnasium-robotics' keywords (a custom map; ``"g"`` / ``"r"`` mark goal / start cells as in
``gymnasium_robotics.envs.maze.maps``):
    >>> env = PointMazeEnv(resolution=16, maze_map=[[1, 1, 1, 1], [1, "r", 0, 1], [1, 0, "g", 1], [1, 1, 1, 1]],
    ...                    continuing_task=False)
    >>> obs, info = env.reset(seed=0)
    >>> env.maze_name, env.terminate_on_success
    ('custom', True)
    >>> bool(np.abs(obs["goal_state"] - [0.5, -0.5]).max() <= 0.25)  # the "g" cell's centre +- 0.25 m noise
    True
    >>> bool(info["success"]) == bool(info["is_success"])
    True
    >>> env.close()
"""

from __future__ import annotations

import contextlib
import io
import os
from typing import Any

import mujoco
import numpy as np

from .base import GoalEnv, check_flag, float_box
from .mujoco_base import MujocoEnvMixin

# gymnasium_robotics prints a notification about its Adroit envs to stderr at import: silence it.
with contextlib.redirect_stderr(io.StringIO()):
    from gymnasium_robotics.envs.maze import maps
    from gymnasium_robotics.envs.maze.point_maze import (
        PointMazeEnv as _RoboticsPointMaze,
    )

MAZES = {"umaze": maps.U_MAZE, "medium": maps.MEDIUM_MAZE}
MAZE_CELLS = (0, 1, maps.RESET, maps.GOAL, maps.COMBINED)  # free, wall, start, goal, start-or-goal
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
        terminate_on_success: end the episode on success (default False).
        maze_map: gymnasium-robotics' custom map (rows of ``1`` wall, ``0`` free, ``"r"`` start, ``"g"``
            goal, ``"c"`` start or goal cells; 1 m cells); given, it replaces ``maze`` (``maze_name`` is
            then ``"custom"``), as in gymnasium-robotics, where it overrides a registered id's map.
        continuing_task: gymnasium-robotics' name for ``not terminate_on_success`` (its default True);
            give either, or both agreeing.
        reset_target: gymnasium-robotics' option (default False): with a continuing task, a goal reached
            is replaced by a new random goal (when the maze has more than one goal cell).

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
        terminate_on_success: bool | None = None,
        *,
        maze_map: list[list[Any]] | None = None,
        continuing_task: bool | None = None,
        reset_target: bool = False,
    ) -> None:
        if maze_map is None and maze not in MAZES:
            raise ValueError(f"PointMazeEnv: maze must be one of {sorted(MAZES)}, got {maze!r}")
        if reward_type not in ("sparse", "dense"):
            raise ValueError(f"PointMazeEnv: reward_type must be 'sparse' or 'dense', got {reward_type!r}")
        terminate = _resolve_termination(terminate_on_success, continuing_task)
        # action [-1, 1]^2, gymnasium-robotics' own action space (its actuators' ctrlrange)
        super().__init__(
            resolution, render_mode, action_dim=2, proprio_space=float_box(4), pixels=pixels,
            terminate_on_success=terminate,
        )
        self.maze_name = "custom" if maze_map is not None else maze
        self.maze_map = MAZES[maze] if maze_map is None else _check_maze_map(maze_map)
        self.reward_type = reward_type
        self.continuing_task = not terminate
        self.reset_target = check_flag(reset_target, "reset_target", "PointMazeEnv")
        # gymnasium-robotics' own flags: its step then redraws a reached goal exactly as it would.
        self._maze = _RoboticsPointMaze(
            maze_map=self.maze_map, render_mode=None, reward_type=reward_type,
            continuing_task=self.continuing_task, reset_target=self.reset_target,
        )
        with contextlib.suppress(OSError):  # the model is loaded: drop gymnasium-robotics' temp MJCF
            os.remove(self._maze.tmp_xml_file_path)
        _check_start_and_goal_cells(self._maze.maze)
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
        """One gymnasium-robotics step (velocity clip, 0.01 s of physics); returns the 5-tuple.

        With ``reset_target`` a reached goal is redrawn inside gymnasium-robotics' step; as there, this
        step's observation, reward and info are those of the goal it reached (``get_goal_state()``
        already returns the new one).
        """
        a = self._validate_action(action)
        goal = self.get_goal_state()
        self._maze.step(a)
        # mj_step leaves body poses at the start of the step: refresh them for the image.
        mujoco.mj_forward(self.model, self.data)
        obs, info = self._obs(goal), self._step_info(goal)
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

    def _obs(self, goal: np.ndarray | None = None) -> dict[str, np.ndarray]:
        obs: dict[str, np.ndarray] = {}
        if self.pixels:
            obs["pixels"] = self._render()
        state = self.get_state()
        goal = self.get_goal_state() if goal is None else goal
        obs.update(state=state, proprio=state.copy(), goal_state=goal, **self._goal_entries(state, goal))
        return obs

    def _step_info(self, goal: np.ndarray | None = None) -> dict[str, Any]:
        achieved = self.data.qpos[:2]
        goal = self.get_goal_state() if goal is None else goal
        info = self._info(self.compute_success(achieved, goal), maze_outcome(achieved, goal))
        info["success"] = info["is_success"].copy()  # gymnasium-robotics' key for the same flag
        return info


def _resolve_termination(terminate_on_success: bool | None, continuing_task: bool | None) -> bool:
    """``terminate_on_success`` from it and / or gymnasium-robotics' ``continuing_task`` (its negation)."""
    if continuing_task is not None:
        continuing_task = check_flag(continuing_task, "continuing_task", "PointMazeEnv")
    if terminate_on_success is None:
        return False if continuing_task is None else not continuing_task
    terminate_on_success = check_flag(terminate_on_success, "terminate_on_success", "PointMazeEnv")
    if continuing_task is not None and bool(continuing_task) == bool(terminate_on_success):
        raise ValueError(
            f"PointMazeEnv: terminate_on_success={terminate_on_success!r} contradicts continuing_task="
            f"{continuing_task!r} (continuing_task is gymnasium-robotics' name for not terminate_on_success)"
        )
    return bool(terminate_on_success)


def _check_maze_map(maze_map: Any) -> list[list[Any]]:
    """A rectangular map of gymnasium-robotics' cells (``MAZE_CELLS``) at least 3 x 3, as a list of lists."""
    try:
        rows = [list(row) for row in maze_map]
    except TypeError:
        raise ValueError(f"PointMazeEnv: maze_map must be a list of rows, got {maze_map!r}") from None
    if len(rows) < 3 or len({len(r) for r in rows}) != 1 or len(rows[0]) < 3:
        raise ValueError("PointMazeEnv: maze_map must be rectangular with at least 3 rows and 3 columns "
                         f"(a wall ring around the free cells), got row lengths {[len(r) for r in rows]}")
    bad = [(i, j, c) for i, r in enumerate(rows) for j, c in enumerate(r) if c not in MAZE_CELLS]
    if bad:
        i, j, c = bad[0]
        raise ValueError(f"PointMazeEnv: maze_map[{i}][{j}] = {c!r} is not a cell of gymnasium-robotics' maps "
                         f"(one of {list(MAZE_CELLS)})")
    return rows


def _check_start_and_goal_cells(maze: Any) -> None:
    """Refuse a map whose resets cannot end: gymnasium-robotics redraws the start until it lies in another
    cell than the goal (> 0.5 m away), forever if every start cell is the goal's cell."""
    goals, starts = maze.unique_goal_locations, maze.unique_reset_locations
    if not goals or not all(any(np.linalg.norm(s - g) > 0.5 for s in starts) for g in goals):
        raise ValueError("PointMazeEnv: maze_map needs a goal cell and, for every goal cell, a start cell "
                         "elsewhere (gymnasium-robotics' reset never places the ball in the goal's cell)")
