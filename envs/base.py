"""The contract every aniso_envs environment follows (goal-conditioned, restorable, image-based).

Observations are dicts with
    "pixels"  uint8 [H, W, 3]   rendered at ``resolution`` (default 224, 64 for cpu presets)
    "state"   float64 [S]        full simulator state (enough for ``set_state``)
    "proprio" float64 [P]        proprioception (a subset of the state)
    "goal_state" float64 [G]     the current success target (what ``set_goal_state`` takes); scripted
                                 data policies read it, the world model never does
``info`` always carries ``"is_success"`` (bool) and ``"outcome"`` (float, the normalised outcome scalar
of ENVIRONMENTS.md: 1.0 is the success boundary, lower is better).

The goal is held separately from the image: ``set_goal_state`` sets the success target directly (the
evaluation protocol takes the goal image from the dataset and the goal state from the dataset row).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


class GoalEnv(gym.Env):
    """Base class: input validation and the goal/state API shared by the four environments.

    Subclasses set ``state_dim``, ``goal_state_dim`` and ``action_space`` and implement
    ``get_state``, ``set_state``, ``get_goal_state``, ``set_goal_state``, ``outcome`` and rendering.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 10}
    state_dim: int
    goal_state_dim: int

    # ---- API every env implements -------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        raise NotImplementedError

    def set_state(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """Restore the full state from a dataset row; returns the new observation."""
        raise NotImplementedError

    def get_goal_state(self) -> np.ndarray:
        raise NotImplementedError

    def set_goal_state(self, goal_state: np.ndarray) -> None:
        raise NotImplementedError

    def goal_state_from_state(self, state: np.ndarray) -> np.ndarray:
        """The success target that a full state represents (the evaluation goal = a dataset row's state).

        E.g. TwoRoom: the agent position; Reacher: the joint angles; PushT: agent and block pose;
        Cube: the cube position.
        """
        raise NotImplementedError

    def render_goal(self) -> np.ndarray:
        """The image of the goal configuration (uint8 [H, W, 3]) where meaningful."""
        raise NotImplementedError

    def outcome(self, state: np.ndarray | None = None, goal_state: np.ndarray | None = None) -> float:
        """Normalised outcome scalar (1 = success boundary, lower is better)."""
        raise NotImplementedError

    def is_success(self) -> bool:
        return bool(self.outcome() < 1.0)

    # ---- shared validation ---------------------------------------------------------------------
    def _validate_action(self, action: Any) -> np.ndarray:
        """NaN/inf -> ValueError; wrong shape -> ValueError; out-of-range values are clipped."""
        a = np.asarray(action, dtype=np.float64)
        shape = self.action_space.shape
        if a.shape != shape:
            if a.size == int(np.prod(shape)):
                a = a.reshape(shape)
            else:
                raise ValueError(f"{type(self).__name__}: action must have shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{type(self).__name__}: action contains NaN or inf: {a}")
        return np.clip(a, self.action_space.low, self.action_space.high)

    @staticmethod
    def _validate_vector(x: Any, size: int, name: str, owner: str) -> np.ndarray:
        v = np.asarray(x, dtype=np.float64)
        if v.shape != (size,):
            raise ValueError(f"{owner}: {name} must have shape ({size},), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{owner}: {name} contains NaN or inf")
        return v

    def _validate_state(self, state: Any) -> np.ndarray:
        return self._validate_vector(state, self.state_dim, "state", type(self).__name__)

    def _validate_goal_state(self, goal_state: Any) -> np.ndarray:
        return self._validate_vector(goal_state, self.goal_state_dim, "goal_state", type(self).__name__)
