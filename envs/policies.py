"""Scripted, seedable data-collection policies (they read the observation dict only).

Collection runs policies outside the env process, so a policy sees nothing but the observation
(``"state"``, ``"proprio"``, ``"goal_state"``, ``"pixels"``) and keeps its own episode memory:

    policy = make_policy("tworoom", env.action_space, seed=0)
    policy.reset(obs)            # at the start of every episode
    action = policy(obs)         # float32 [A], inside the action space

Policies (docs/environments.md, "Offline data"):
    tworoom  TwoRoomExpertPolicy: door centre first when the target is in the other room, then the
             target; unit direction + N(0, 2^2) per component, clipped to [-1, 1]
    pusht    PushTPushingPolicy: noisy pushing towards sampled target poses from all directions
    reacher  ReacherRandomPolicy (``aniso_envs._mujoco_policies``): i.i.d. uniform actions (salted seed,
             :func:`policy_rng`, as TwoRoom's and PushT's)
    cube     CubeOraclePolicy (``aniso_envs._mujoco_policies``): noisy pick-and-place phase machine
    pointmaze, pointmaze_medium
             MazeWaypointPolicy (``aniso_envs._maze_policy``): noisy shortest-path waypoint controller

Example:
    >>> import aniso_envs, gymnasium as gym
    >>> env = gym.make("aniso_envs/TwoRoom-v0", resolution=64)
    >>> policy = make_policy("tworoom", env.action_space, seed=0)
    >>> obs, _ = env.reset(seed=0)
    >>> policy.reset(obs)
    >>> action = policy(obs)
    >>> action.dtype, action.shape, bool(abs(action).max() <= 1)
    (dtype('float32'), (2,), True)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from . import pusht as _pusht
from . import tworoom as _tworoom
from .spec import ENV_SPECS, find_env_spec

__all__ = ["TwoRoomExpertPolicy", "PushTPushingPolicy", "make_policy", "make_unsalted_policy"]

_SEED_SALT = 0x5EED_9017


def policy_rng(seed: int | None) -> np.random.Generator:
    """A data policy's generator: PCG64 seeded with ``[salt, seed]`` (``None``: fresh OS entropy).

    Salted: gymnasium seeds an env's ``np_random`` with ``default_rng(seed)`` too (PCG64 from the
    SeedSequence of ``seed``), so an unsalted policy given the env's seed replays the reset's uniform draws
    as its own (Reacher's first action was exactly the start angles divided by their limits).

    Example:
        >>> a = policy_rng(0).uniform(-1, 1)
        >>> a == policy_rng(0).uniform(-1, 1), a == np.random.default_rng(0).uniform(-1, 1)
        (True, False)
    """
    return np.random.default_rng(None if seed is None else [_SEED_SALT, int(seed)])


class _ScriptedPolicy:
    """Shared bits: a seeded generator (:func:`policy_rng`) and clipping into the action space (float32)."""

    def __init__(self, action_space: spaces.Box, seed: int | None = None) -> None:
        self.action_space = action_space
        self.rng = policy_rng(seed)
        self._low = np.asarray(action_space.low, dtype=np.float64)
        self._high = np.asarray(action_space.high, dtype=np.float64)

    def reset(self, obs: dict[str, np.ndarray]) -> None:  # noqa: ARG002 - stateless by default
        return None

    def _clip(self, a: np.ndarray) -> np.ndarray:
        return np.clip(a, self._low, self._high).astype(np.float32)


def _unit(v: np.ndarray) -> np.ndarray:
    n = math.hypot(float(v[0]), float(v[1]))
    return v / n if n > 1e-8 else np.zeros(2)


class TwoRoomExpertPolicy(_ScriptedPolicy):
    """The reference noisy expert: door centre (112, 49) until within 10.5 px, then the target.

    Stateless (re-decided every step from the observation): an agent knocked back by the wall heads for
    the door again. ``noise_std = 2`` on a unit direction makes it very noisy (mean progress ~0.4 x 5 px
    per step), as in the reference data.

    Args:
        action_space: the env's Box(-1, 1, (2,)).
        seed: seed of the noise generator.
        noise_std: std of the Gaussian noise per action component.
    """

    DOOR = np.array([_tworoom.WALL_CENTER_X, _tworoom.DOOR_CENTER_Y])
    DOOR_REACHED = 10.5  # 3 px in the 64-px reference layout x 3.5

    def __init__(self, action_space: spaces.Box, seed: int | None = None, noise_std: float = 2.0) -> None:
        super().__init__(action_space, seed)
        self.noise_std = float(noise_std)

    def waypoint(self, agent: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Where the expert heads: the door if the target is in the other room and the door is far."""
        wall_x = _tworoom.WALL_CENTER_X
        other_room = (agent[0] > wall_x) != (target[0] > wall_x)
        if other_room and math.dist(agent, self.DOOR) > self.DOOR_REACHED:
            return self.DOOR
        return target

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        agent = np.asarray(obs["proprio"], dtype=np.float64)[:2]
        target = np.asarray(obs["goal_state"], dtype=np.float64)[:2]
        direction = _unit(self.waypoint(agent, target) - agent)
        return self._clip(direction + self.rng.normal(0.0, self.noise_std, size=2))


def _rot(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


# The 8 corners of the T in body coordinates (for the support distance along a push direction).
_T_CORNERS = np.array(_pusht.T_BAR + _pusht.T_STEM)
_T_COG = np.array(_pusht.T_COG)
# Targets for the T's centre of gravity: the block's reset range shifted by ~the CoG offset, which
# keeps the whole T (<= 75 px from its CoG) off the walls at 5 / 506.
_COG_RANGE = (110.0, 400.0)


class PushTPushingPolicy(_ScriptedPolicy):
    """Noisy pushing: sample a target pose, get behind the T, push it there; repeat.

    Each *segment* (``segment_steps`` env steps, or until the T's centre of gravity is within
    ``reach_px`` of the segment's target) samples a target pose: the T's centre of gravity moved by
    ``U(push_dist)`` px in a uniformly random direction (kept inside the arena) and its angle changed
    by ``U(-max_turn, max_turn)``. The agent then

    1. *approaches*: orbits the T (60 degrees per step at >= 100 px from its centre of gravity, the
       shorter way round) until it is within 50 degrees of behind it (relative to the push
       direction), then goes to a pre-contact point ``15 + 8`` px behind the T's support on the push
       line;
    2. *pushes*: moves along the push direction at ``U(push_speed)`` px per step on a line offset
       sideways from the centre of gravity in proportion to the remaining angle error (an off-centre
       push turns the T), correcting its lateral drift.

    Noise: a per-episode scale ``xi ~ U(noise)``, Gaussian N(0, xi^2) on every action component, and
    with probability ``random_segment_prob`` a segment is a short random straight move instead
    (``U(3, 10)`` steps), so the data also holds off-policy contacts. With probability
    ``continue_prob`` a new segment keeps the previous push direction within +-45 degrees (less time
    spent walking round the T); otherwise the direction is uniform. Pushes thus go in all directions
    (about half of the steps push the T with the defaults).

    Args:
        action_space: the env's Box(-1, 1, (2,)); the action is a PD target offset of 100 px * a.
        seed: seed of the policy's generator.
        noise, segment_steps, push_dist, push_speed: (low, high) ranges of the uniform draws above.
        random_segment_prob, continue_prob: segment-type probabilities.
        max_turn: largest target angle change per segment (rad).
        reach_px: a segment ends when the T's centre of gravity is this close to its target.
    """

    def __init__(
        self,
        action_space: spaces.Box,
        seed: int | None = None,
        noise: tuple[float, float] = (0.05, 0.3),
        random_segment_prob: float = 0.15,
        segment_steps: tuple[int, int] = (20, 60),
        push_dist: tuple[float, float] = (50.0, 200.0),
        max_turn: float = math.pi / 2,
        push_speed: tuple[float, float] = (8.0, 25.0),
        reach_px: float = 15.0,
        continue_prob: float = 0.5,
    ) -> None:
        super().__init__(action_space, seed)
        self.noise = noise
        self.random_segment_prob = random_segment_prob
        self.segment_steps = segment_steps
        self.push_dist = push_dist
        self.max_turn = max_turn
        self.push_speed = push_speed
        self.reach_px = reach_px
        self.continue_prob = continue_prob
        self._phi: float | None = None
        self._xi = 0.0
        self._steps_left = 0

    # ---- episode / segment bookkeeping ---------------------------------------------------------
    def reset(self, obs: dict[str, np.ndarray]) -> None:
        self._xi = float(self.rng.uniform(*self.noise))
        self._phi = None
        self._new_segment(np.asarray(obs["state"], dtype=np.float64))

    def _new_segment(self, state: np.ndarray) -> None:
        rng = self.rng
        if rng.random() < self.random_segment_prob:
            self._mode = "random"
            self._steps_left = int(rng.integers(3, 11))
            self._random_action = rng.uniform(0.2, 1.0) * _unit(rng.normal(size=2))
            return
        self._mode = "approach"
        self._orbit_sign = 0.0  # chosen at the first approach step, then kept (no dithering)
        self._steps_left = int(rng.integers(self.segment_steps[0], self.segment_steps[1] + 1))
        cog = self._cog(state)
        lo, hi = _COG_RANGE
        keep_going = self._phi is not None and rng.random() < self.continue_prob
        for _ in range(10):
            # Often keep pushing roughly the same way (no walk round the T); the direction still
            # performs a random walk over the circle, so all directions occur.
            if keep_going:
                phi = self._phi + rng.uniform(-math.pi / 4, math.pi / 4)
            else:
                phi = rng.uniform(0.0, 2.0 * math.pi)
            goal = cog + rng.uniform(*self.push_dist) * np.array([math.cos(phi), math.sin(phi)])
            if lo <= goal[0] <= hi and lo <= goal[1] <= hi:
                break
        self._target_cog = np.clip(goal, lo, hi)
        self._phi = phi
        self._target_angle = float(state[4]) + rng.uniform(-self.max_turn, self.max_turn)
        self._speed = float(rng.uniform(*self.push_speed))
        self._offset_jitter = float(rng.normal(0.0, 5.0))

    @staticmethod
    def _cog(state: np.ndarray) -> np.ndarray:
        return state[2:4] + _rot(float(state[4])) @ _T_COG

    # ---- control -------------------------------------------------------------------------------
    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        state = np.asarray(obs["state"], dtype=np.float64)
        if self._steps_left <= 0:
            self._new_segment(state)
        self._steps_left -= 1
        if self._mode == "random":
            a = self._random_action
        else:
            agent = state[:2]
            waypoint = self._waypoint(agent, state)
            a = (np.clip(waypoint, 10.0, _pusht.WORLD - 10.0) - agent) / _pusht.ACTION_SCALE
        return self._clip(a + self.rng.normal(0.0, self._xi, size=2))

    def _waypoint(self, agent: np.ndarray, state: np.ndarray) -> np.ndarray:
        cog = self._cog(state)
        to_goal = self._target_cog - cog
        if math.hypot(*to_goal) < self.reach_px:  # this push is done: next segment from here
            self._new_segment(state)
            if self._mode == "random":
                return agent + _pusht.ACTION_SCALE * self._random_action
            to_goal = self._target_cog - cog
        d = _unit(to_goal)
        perp = np.array([-d[1], d[0]])
        # Torque of a push along d applied at cog + o * perp is -o (2-D cross product): to turn by
        # +err push on the -perp side. 40 px per rad, at most 35 px (the bar's half-length is 60).
        err = _pusht.wrap_angle(self._target_angle - float(state[4]))
        offset = float(np.clip(-40.0 * err + self._offset_jitter, -35.0, 35.0))
        line = cog + offset * perp
        corners = (_T_CORNERS @ _rot(float(state[4])).T) + state[2:4]
        support = float(np.max((corners - line) @ -d))
        pre_contact = line - d * (support + _pusht.AGENT_RADIUS + 8.0)

        rel = agent - cog
        along = float(rel @ d)
        lateral = float((agent - line) @ perp)
        if self._mode == "push":
            # Lost the T (slipped past its centre of gravity or far off the line): approach again.
            if along > 0.0 or abs(lateral) > 60.0:
                self._mode, self._orbit_sign = "approach", 0.0
            else:
                return agent + self._speed * d - 0.5 * lateral * perp
        # Approach: come round the T at a safe radius until behind it, then to the pre-contact point.
        behind = _unit(rel) @ -d
        if behind < math.cos(math.radians(50.0)):
            radius = max(100.0, support + 40.0)
            if self._orbit_sign == 0.0:  # go round the shorter way: the sign of rel x (-d)
                self._orbit_sign = 1.0 if rel[0] * -d[1] - rel[1] * -d[0] > 0 else -1.0
            return cog + radius * (_rot(self._orbit_sign * math.radians(60.0)) @ _unit(rel))
        if math.dist(agent, pre_contact) < 10.0:
            self._mode = "push"
        return pre_contact


def make_policy(env_name: str, action_space: spaces.Box, seed: int | None = None, **kwargs: Any) -> Any:
    """Build the data policy of an environment.

    Args:
        env_name: ``"tworoom"``, ``"pusht"``, ``"reacher"``, ``"cube"``, ``"pointmaze"`` or
            ``"pointmaze_medium"`` (a registered id such as ``"aniso_envs/PushT-v0"`` works too).
        action_space: the env's action space.
        seed: seed of the policy's own generator.
        **kwargs: forwarded to the policy class.

    The class is the env's :attr:`~aniso_envs.spec.EnvSpec.policy` (imported on first use: mujoco and
    gymnasium-robotics only when needed), built with its ``policy_kwargs`` (PointMaze: the maze).
    """
    spec = find_env_spec(env_name)
    if spec is None:
        raise ValueError(f"make_policy: unknown env {env_name!r}; expected {', '.join(ENV_SPECS)} (or their ids)")
    return spec.make_policy(action_space, seed=seed, **kwargs)


def make_unsalted_policy(env_name: str, action_space: spaces.Box, seed: int | None = None, **kwargs: Any) -> Any:
    """:func:`make_policy`, with Reacher's generator unsalted (``ReacherRandomPolicy(salted=False)``).

    The data policy of the Reacher datasets in ``results/compare_cpu`` (and the kappa sweep paired with it):
    ``collect_dataset(..., policy="aniso_envs.policies:make_unsalted_policy")`` with ``seed=3072`` writes
    rows bit-identical to theirs (the recorded dataset digest), which the salted default does not. The other
    envs' policies were salted from the start: they are :func:`make_policy`'s.

    Example:
        >>> from gymnasium import spaces
        >>> box = spaces.Box(-1.0, 1.0, (2,))
        >>> bool((make_unsalted_policy("reacher", box, 3)() == make_policy("reacher", box, 3)()).all())
        False
    """
    spec = find_env_spec(env_name)
    if spec is not None and spec.name == "reacher":
        kwargs = {"salted": False, **kwargs}
    return make_policy(env_name, action_space, seed=seed, **kwargs)
