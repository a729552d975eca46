"""Scripted waypoint policy for PointMaze's offline data (imported lazily by ``policies.make_policy``).

The D4RL maze2d recipe: a PD controller towards waypoints on the shortest cell path to a target,
``action = 10 (waypoint - position) - 1 velocity`` (D4RL's ``WaypointController`` gains), clipped to
[-1, 1], plus per-episode Gaussian noise. After reaching a target it draws a new one (a random free cell
with gymnasium-robotics' +-0.25 m noise), so an episode crosses the maze several times; the first
target is the env's ``goal_state``. It reads only the observation (``state``, ``goal_state``).

    policy = MazeWaypointPolicy(action_space, seed=0, maze="umaze")
    policy.reset(obs); action = policy(obs)      # float32 [2]

Cells: (row, col) of the maze map, 1 m each, centred on the origin, row 0 at the top (+y), as in
gymnasium-robotics: x = (col + 0.5) - W / 2, y = H / 2 - (row + 0.5).
"""

from __future__ import annotations

import contextlib
import io
import math
from collections import deque
from typing import Any

import numpy as np

KP, KD = 10.0, 1.0  # D4RL maze2d WaypointController gains
REACHED = 0.2  # m: a target counts as reached (a new one is drawn)
GOAL_NOISE = 0.25  # m: gymnasium-robotics' uniform noise on cell centres


def _maze_map(maze: str) -> list[list[Any]]:
    with contextlib.redirect_stderr(io.StringIO()):  # its import prints an Adroit notification
        from gymnasium_robotics.envs.maze import maps  # lazy: gymnasium-robotics only when used

    return {"umaze": maps.U_MAZE, "medium": maps.MEDIUM_MAZE}[maze]


class MazeWaypointPolicy:
    """Noisy shortest-path waypoint controller (see the module docstring).

    Args:
        action_space: the env's Box(-1, 1, (2,)).
        seed: seed of the policy's generator (noise scale, noise, later targets).
        maze: ``"umaze"`` or ``"medium"`` (the env's maze: the policy plans on its map).
        noise: (low, high) of the per-episode noise std xi ~ U(noise), added to every action component.

    Attributes while running: ``target`` [2], ``xi``, ``reached`` (targets reached this episode).
    """

    def __init__(self, action_space: Any, seed: int | None = None, maze: str = "umaze",
                 noise: tuple[float, float] = (0.1, 0.6)) -> None:
        self.low = np.asarray(action_space.low, dtype=np.float64)
        self.high = np.asarray(action_space.high, dtype=np.float64)
        self.rng = np.random.default_rng(seed)
        self.noise = noise
        grid = _maze_map(maze)
        self.free = np.array([[cell != 1 for cell in row] for row in grid])
        self.rows, self.cols = self.free.shape
        self.free_cells = [tuple(c) for c in np.argwhere(self.free)]
        self._dist: dict[tuple[int, int], np.ndarray] = {}
        self.target = np.zeros(2)
        self.xi = 0.0
        self.reached = 0

    # ---- geometry ------------------------------------------------------------------------------
    def cell_center(self, cell: tuple[int, int]) -> np.ndarray:
        return np.array([cell[1] + 0.5 - self.cols / 2.0, self.rows / 2.0 - cell[0] - 0.5])

    def cell_of(self, xy: np.ndarray) -> tuple[int, int]:
        row = min(max(math.floor(self.rows / 2.0 - xy[1]), 0), self.rows - 1)
        col = min(max(math.floor(xy[0] + self.cols / 2.0), 0), self.cols - 1)
        return int(row), int(col)

    def distances(self, goal: tuple[int, int]) -> np.ndarray:
        """BFS steps [rows, cols] from every free cell to ``goal`` (inf in walls / unreachable)."""
        if goal not in self._dist:
            dist = np.full(self.free.shape, np.inf)
            dist[goal] = 0
            queue = deque([goal])
            while queue:
                r, c = queue.popleft()
                for nr, nc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
                    if 0 <= nr < self.rows and 0 <= nc < self.cols and self.free[nr, nc] and dist[nr, nc] == np.inf:
                        dist[nr, nc] = dist[r, c] + 1
                        queue.append((nr, nc))
            self._dist[goal] = dist
        return self._dist[goal]

    def waypoint(self, xy: np.ndarray) -> np.ndarray:
        """The next point to head for: the neighbouring cell on the shortest path, or the target."""
        here, goal = self.cell_of(xy), self.cell_of(self.target)
        dist = self.distances(goal)
        if here == goal or not np.isfinite(dist[here]):
            return self.target
        r, c = here
        options = [(r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)]
        best = min((n for n in options if 0 <= n[0] < self.rows and 0 <= n[1] < self.cols), key=lambda n: dist[n])
        return self.target if best == goal else self.cell_center(best)

    # ---- interface -----------------------------------------------------------------------------
    def reset(self, obs: dict[str, np.ndarray]) -> None:
        self.xi = float(self.rng.uniform(*self.noise))
        self.reached = 0
        self.target = np.asarray(obs["goal_state"], dtype=np.float64)[:2].copy()

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        state = np.asarray(obs["state"], dtype=np.float64)
        xy, vel = state[:2], state[2:4]
        if np.linalg.norm(xy - self.target) < REACHED:
            self.reached += 1
            cell = self.free_cells[int(self.rng.integers(len(self.free_cells)))]
            self.target = self.cell_center(cell) + self.rng.uniform(-GOAL_NOISE, GOAL_NOISE, 2)
        action = KP * (self.waypoint(xy) - xy) - KD * vel
        action = action + self.rng.normal(0.0, self.xi, 2)
        return np.clip(action, self.low, self.high).astype(np.float32)
