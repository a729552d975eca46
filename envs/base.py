"""The contract every aniso_envs environment follows (goal-conditioned, restorable, image-based).

Observations are dicts with
    "pixels"        uint8 [H, W, 3]  rendered at ``resolution`` (default 224, 64 for cpu presets)
    "state"         float64 [S]      full simulator state (enough for ``set_state``)
    "proprio"       float64 [P]      proprioception (a subset of the state)
    "goal_state"    float64 [G]      the current success target (what ``set_goal_state`` takes); scripted
                                     data policies read it, the world model never does
    "achieved_goal" float64 [G]      gymnasium-robotics' goal convention: the goal that the current
    "desired_goal"  float64 [G]      state achieves (``goal_state_from_state(state)``) and the target
                                     (equal to ``goal_state``), so HER-style relabelling and
                                     goal-conditioned tools work unchanged
``info`` always carries ``"is_success"`` (a 0-d ``np.ndarray`` of dtype bool) and ``"outcome"``
(``np.float64``, the normalised outcome scalar: 1.0 is the success boundary, lower is better). numpy
values, not Python ``bool`` / ``float``: TorchRL's ``default_info_dict_reader`` reads ``.dtype`` of every
value. The flag is a 0-d array, not an ``np.bool_``: gymnasium's vector envs (``SyncVectorEnv`` /
``AsyncVectorEnv``, gymnasium 1.x ``VectorEnv._add_info``) batch Python scalars, ``np.number`` subclasses
and arrays into typed arrays but anything else, ``np.bool_`` included (it is no ``np.number``), into an
object array that ``torch.as_tensor`` refuses; a 0-d array batches to bool ``[num_envs]``.

Goal-conditioned API (vectorised over leading dims, gymnasium-robotics' ``GoalEnv`` signatures):
``compute_reward(achieved [..., G], desired [..., G], info) -> float64 [...]``,
``compute_terminated(...) -> bool [...]``, ``compute_truncated(...) -> bool [...]``; a step's reward and
terminated flag are exactly these functions of the step's ``achieved_goal`` / ``desired_goal``.

Why not subclass ``gymnasium_robotics.core.GoalEnv``: its ``reset`` requires an ``"observation"`` key, and
TorchRL's ``GymEnv`` renames our ``"state"`` entry to ``"observation"`` only while no ``"observation"``
entry exists (the TorchRL factory renames it back); :class:`GoalObservation` adds ``"observation"`` for
tools that insist on it (e.g. HER replay buffers).

The goal is held separately from the image: ``set_goal_state`` sets the success target directly (the
evaluation protocol takes the goal image from the dataset and the goal state from the dataset row).

``render_mode``: ``"rgb_array"`` (default) or ``None`` (gymnasium's "no rendering": ``render()`` returns
``None``). The ``"pixels"`` observation is rendered in both cases: it is part of the observation space.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

# The smallest image side, for the envs and for aniso_rl's datasets (aniso_rl.validation re-exports it):
# below 16 px the 64-px layouts lose whole features (TwoRoom's 4-px border -> 0.3 px), and a ViT with the
# paper's 14 px patches needs one whole patch.
MIN_RESOLUTION = 16
RENDER_MODES = (None, "rgb_array")


def check_resolution(resolution: Any, owner: str) -> int:
    """An integer image side >= MIN_RESOLUTION (a float with a fractional part is refused, not truncated)."""
    try:
        value = int(resolution)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}: resolution must be an integer, got {resolution!r}") from None
    if value != resolution or isinstance(resolution, bool):
        raise ValueError(f"{owner}: resolution must be an integer, got {resolution!r}")
    if value < MIN_RESOLUTION:
        raise ValueError(f"{owner}: resolution must be >= {MIN_RESOLUTION} px to render meaningfully, got {value}")
    return value


def check_flag(value: Any, name: str, owner: str) -> bool:
    """A real boolean (Python or NumPy), else a ``TypeError``: ``bool("false")`` is True, so a string flag
    (``gym.make(..., terminate_on_success="false")``) would mean the opposite of what it says."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise TypeError(f"{owner}: {name} must be True or False, got {value!r} ({type(value).__name__})")


def check_render_mode(render_mode: Any, owner: str) -> str | None:
    if render_mode not in RENDER_MODES:
        raise ValueError(f"{owner}: render_mode must be 'rgb_array' or None, got {render_mode!r}")
    return render_mode


def float_box(size: int, low: Any = -np.inf, high: Any = np.inf) -> spaces.Box:
    """A float64 vector space [size] (the ``state`` / ``proprio`` / ``goal_state`` entries); unbounded by default."""
    if np.ndim(low) or np.ndim(high):
        return spaces.Box(np.asarray(low, np.float64), np.asarray(high, np.float64), dtype=np.float64)
    return spaces.Box(low, high, shape=(size,), dtype=np.float64)


class GoalEnv(gym.Env):
    """Base class: the constructor's shared part, input validation, the goal/state API and the goal convention.

    Subclasses set ``state_dim``, ``goal_state_dim``, optionally ``state_low`` / ``state_high`` (float64
    [S], the "wildly out of bounds" limits ``set_state`` enforces) and ``reward_type`` (``"dense"``:
    ``-outcome``; ``"sparse"``: ``1.0`` on success), call :meth:`__init__` first in theirs, and implement
    ``get_state``, ``set_state``, ``get_goal_state``, ``set_goal_state``, ``goal_state_from_state``,
    ``compute_outcome`` (vectorised), ``_render`` and ``render_goal``.

    Envs with one movable object (PushT's block, Cube's cube) also set ``object_xy`` (the state slice of
    its xy) and ``object_half_width`` (a default neighbourhood half-width, state units) and implement
    :meth:`resting_state`; :meth:`with_object_xy` then moves the object in a state (the local cost
    geometry probes use these).

    Example:
        >>> from aniso_envs.pusht import PushTEnv
        >>> env = PushTEnv(resolution=16)
        >>> env.object_xy, env.object_half_width
        (slice(2, 4, None), 60.0)
        >>> s = env.resting_state([100.0, 100.0, 300.0, 300.0, 0.0, 5.0, 5.0])
        >>> env.set_state(env.with_object_xy(s, [320.0, 310.0]))["state"][:4].round(6).tolist()
        [100.0, 100.0, 320.0, 310.0]
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 10}
    state_dim: int
    goal_state_dim: int
    state_low: np.ndarray | None = None
    state_high: np.ndarray | None = None
    reward_type: str = "dense"
    terminate_on_success: bool = False
    render_mode: str | None = "rgb_array"
    object_xy: slice | None = None
    object_half_width: float | None = None

    def __init__(
        self,
        resolution: int,
        render_mode: str | None,
        *,
        action_dim: int,
        proprio_space: spaces.Box,
        state_space: spaces.Box | None = None,
        goal_space: spaces.Box | None = None,
        pixels: bool = True,
        terminate_on_success: bool = False,
    ) -> None:
        """Validate the shared arguments and build the action and observation spaces.

        Args:
            resolution: side R of the square ``"pixels"`` observation (an integer >= 16).
            render_mode: ``"rgb_array"`` or ``None``.
            action_dim: A, for the action space ``Box(-1, 1, (A,), float32)``.
            proprio_space: the ``"proprio"`` space [P] (:func:`float_box`).
            state_space: the ``"state"`` space [S]; default unbounded float64 [``state_dim``].
            goal_space: the ``"goal_state"`` space [G], also ``"achieved_goal"`` / ``"desired_goal"``;
                default unbounded float64 [``goal_state_dim``].
            pixels: include ``"pixels"`` (uint8 [R, R, 3]) in the observation space (and observations).
            terminate_on_success: end the episode (``terminated=True``) when the success test holds.
        """
        owner = type(self).__name__
        self.render_mode = check_render_mode(render_mode, owner)
        self.resolution = check_resolution(resolution, owner)
        self.pixels = check_flag(pixels, "pixels", owner)
        self.terminate_on_success = check_flag(terminate_on_success, "terminate_on_success", owner)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(int(action_dim),), dtype=np.float32)
        state_space = float_box(self.state_dim) if state_space is None else state_space
        goal_space = float_box(self.goal_state_dim) if goal_space is None else goal_space
        obs_spaces: dict[str, spaces.Space] = {}
        if self.pixels:
            obs_spaces["pixels"] = spaces.Box(0, 255, (self.resolution, self.resolution, 3), np.uint8)
        obs_spaces.update(state=state_space, proprio=proprio_space, goal_state=goal_space, **self._goal_spaces(goal_space))
        self.observation_space = spaces.Dict(obs_spaces)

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
        Cube: the cube position. It is also the observation's ``achieved_goal``.
        """
        raise NotImplementedError

    def render_goal(self) -> np.ndarray:
        """The image of the goal configuration (uint8 [H, W, 3]) where meaningful."""
        raise NotImplementedError

    def resting_state(self, state: Any) -> np.ndarray:
        """A copy of ``state`` at rest (the same configuration, no motion), safe to ``set_state``: nothing
        moves while it is restored, so the object stays where the state puts it. Envs with ``object_xy``
        implement it."""
        raise NotImplementedError(f"{type(self).__name__} defines no resting state (no movable object_xy)")

    def with_object_xy(self, state: Any, xy: Any) -> np.ndarray:
        """A copy of ``state`` [S] (float64) with the movable object's xy (``state[object_xy]``) set to ``xy`` [2]."""
        if self.object_xy is None:
            raise NotImplementedError(f"{type(self).__name__} has no movable object (object_xy is None)")
        s = np.array(state, dtype=np.float64, copy=True)
        s[self.object_xy] = np.asarray(xy, dtype=np.float64).reshape(2)
        return s

    def compute_outcome(self, achieved_goal: Any, desired_goal: Any) -> np.ndarray:
        """Normalised outcome [...] of goals [..., G] (1 = success boundary, lower is better)."""
        raise NotImplementedError

    def compute_success(self, achieved_goal: Any, desired_goal: Any) -> np.ndarray:
        """The success test [...] (bool) of goals [..., G]; default ``outcome < 1``."""
        return np.asarray(self.compute_outcome(achieved_goal, desired_goal)) < 1.0

    def _render(self) -> np.ndarray:
        """The current frame, uint8 [H, W, 3] (what the ``"pixels"`` observation holds)."""
        raise NotImplementedError

    # ---- shared behaviour ----------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """The current frame, uint8 [H, W, 3]; ``None`` when ``render_mode`` is ``None``."""
        if self.render_mode is None:
            return None
        return self._render()

    def outcome(self, state: np.ndarray | None = None, goal_state: np.ndarray | None = None) -> float:
        """Normalised outcome scalar of a full state (default: the current one) and a goal."""
        s = self.get_state() if state is None else self._validate_state(state)
        g = self.get_goal_state() if goal_state is None else self._validate_goal_state(goal_state)
        return float(self.compute_outcome(self.goal_state_from_state(s), g))

    def is_success(self) -> bool:
        return bool(self.compute_success(self.goal_state_from_state(self.get_state()), self.get_goal_state()))

    # ---- gymnasium-robotics goal convention (vectorised) ------------------------------------------
    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> np.ndarray:
        """Reward [...] of goals [..., G]: ``-outcome`` (dense) or ``1.0`` on success (sparse)."""
        if self.reward_type == "dense":
            return -np.asarray(self.compute_outcome(achieved_goal, desired_goal), dtype=np.float64)
        return np.asarray(self.compute_success(achieved_goal, desired_goal), dtype=np.float64)

    def compute_terminated(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> np.ndarray:
        """Terminated [...]: the success test when ``terminate_on_success``, else all False."""
        success = np.asarray(self.compute_success(achieved_goal, desired_goal))
        return success & bool(self.terminate_on_success)

    def compute_truncated(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> np.ndarray:
        """Truncated [...]: always False (the registered TimeLimit truncates episodes)."""
        shape = np.broadcast_shapes(np.shape(achieved_goal)[:-1], np.shape(desired_goal)[:-1])
        return np.zeros(shape, dtype=bool)

    def _achieved_goal(self, state: np.ndarray) -> np.ndarray:
        """``goal_state_from_state`` of an already valid state (envs override it to skip validation)."""
        return self.goal_state_from_state(state)

    def _goal_entries(self, state: np.ndarray, goal: np.ndarray) -> dict[str, np.ndarray]:
        return {"achieved_goal": self._achieved_goal(state), "desired_goal": np.array(goal, dtype=np.float64)}

    def _reward_terminated(self, obs: dict[str, np.ndarray], info: dict) -> tuple[float, bool]:
        """The step's reward and terminated flag, from the convention's functions (so they agree)."""
        achieved, desired = obs["achieved_goal"], obs["desired_goal"]
        reward = float(self.compute_reward(achieved, desired, info))
        return reward, bool(self.compute_terminated(achieved, desired, info))

    @staticmethod
    def _goal_spaces(goal_space: spaces.Box) -> dict[str, spaces.Box]:
        return {"achieved_goal": goal_space, "desired_goal": goal_space}

    @staticmethod
    def _info(success: Any, outcome: Any, **extra: Any) -> dict[str, Any]:
        """``{"is_success": 0-d bool array, "outcome": np.float64, **extra (np.float64)}`` (module docstring)."""
        info = {"is_success": np.array(bool(success)), "outcome": np.float64(outcome)}
        info.update({k: np.float64(v) for k, v in extra.items()})
        return info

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
        """Shape, finiteness and the env's plausibility bounds (a corrupt row or another env's state)."""
        s = self._validate_vector(state, self.state_dim, "state", type(self).__name__)
        if self.state_low is not None:
            bad = np.flatnonzero((s < self.state_low) | (s > self.state_high))
            if bad.size:
                i = int(bad[0])
                raise ValueError(
                    f"{type(self).__name__}: state[{i}] = {s[i]!r} is far outside the env's range "
                    f"[{self.state_low[i]}, {self.state_high[i]}] (a state of another env, or a corrupt row?)"
                )
        return s

    def _validate_goal_state(self, goal_state: Any) -> np.ndarray:
        return self._validate_vector(goal_state, self.goal_state_dim, "goal_state", type(self).__name__)


class GoalObservation(gym.ObservationWrapper):
    """Adds ``"observation"`` (a copy of ``"state"``) for tools that require gymnasium-robotics' three keys.

    Example:
        >>> from aniso_envs.tworoom import TwoRoomEnv
        >>> env = GoalObservation(TwoRoomEnv(resolution=16))
        >>> obs, _ = env.reset(seed=0)
        >>> sorted(k for k in obs if k in ("observation", "achieved_goal", "desired_goal"))
        ['achieved_goal', 'desired_goal', 'observation']
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        inner = env.observation_space
        self.observation_space = spaces.Dict({**inner.spaces, "observation": inner["state"]})

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {**observation, "observation": observation["state"].copy()}

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> np.ndarray:
        return self.env.unwrapped.compute_reward(achieved_goal, desired_goal, info)
