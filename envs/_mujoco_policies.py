"""Scripted data policies for the two MuJoCo environments (Reacher, Cube).

``envs/policies.py`` re-exports these lazily (importing this module imports mujoco through the Cube
layout constants). Every policy follows the same small interface and reads only the observation dict
(policies run outside the env process, e.g. in a TorchRL collector):

    policy = Cls(action_space, seed)
    policy.reset(obs)            # obs: the env observation dict of reset()
    action = policy(obs)         # float32 [A], inside action_space

Example:
    >>> from aniso_envs.cube import CubeEnv
    >>> env = CubeEnv(resolution=64, pixels=False)
    >>> obs, _ = env.reset(seed=0)
    >>> policy = CubeOraclePolicy(env.action_space, seed=0)
    >>> policy.reset(obs)
    >>> obs, *_ = env.step(policy(obs))
    >>> env.close()
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .cube import (
    CUBE_HALF_SIZE,
    CUBE_POS,
    CUBE_QUAT,
    CUBE_SAMPLING_HIGH,
    CUBE_SAMPLING_LOW,
    FINGERS,
    HAND_SAMPLING_HIGH,
    HAND_SAMPLING_LOW,
    NQ,
    quat_yaw,
)
from .policies import policy_rng


class ReacherRandomPolicy:
    """i.i.d. uniform random actions in the action box (the reference Reacher data policy).

    Args:
        action_space: a gymnasium Box (2-D for Reacher; any Box works).
        seed: seed of the policy's own generator (salted, :func:`aniso_envs.policies.policy_rng`: with the
            env's seed unsalted, the first action was the reset's start angles over their limits).
        salted: ``False``: ``numpy.random.default_rng(seed)``, the generator of the Reacher datasets the
            committed cpu comparison trained on (:func:`aniso_envs.policies.make_unsalted_policy`). In a
            collection the env's and the policy's seeds are different words of one ``SeedSequence``
            (``aniso_rl.data.episode_seeds``), so there the unsalted draws are independent of the reset's.
    """

    def __init__(self, action_space: Any, seed: int | None = None, *, salted: bool = True):
        if not isinstance(salted, bool):
            raise TypeError(f"salted must be a bool, got {salted!r}")
        self.low = np.asarray(action_space.low, dtype=np.float64)
        self.high = np.asarray(action_space.high, dtype=np.float64)
        self.rng = policy_rng(seed) if salted else np.random.default_rng(seed)

    def reset(self, obs: dict[str, np.ndarray] | None = None) -> None:
        """Nothing to reset: actions are independent of the observation."""

    def __call__(self, obs: dict[str, np.ndarray] | None = None) -> np.ndarray:
        return self.rng.uniform(self.low, self.high).astype(np.float32)


def _shortest_symmetric(current: float, angle: float, order: int = 4) -> float:
    """The member of {angle + k 2 pi / order} nearest to ``current`` (a 4 cm cube looks the same
    every 90 deg, so the gripper never turns more than 45 deg to align with it)."""
    period = 2 * np.pi / order
    return float(angle + np.round((current - angle) / period) * period)


class CubeOraclePolicy:
    """Noisy Markov pick-and-place oracle (OGBench's cube oracle, re-derived for the floating hand).

    Phases, chosen afresh each step from the observation (so a dropped cube is simply picked again):
        1 move 0.18 m above the cube (gripper open)   2 descend to the cube
        3 close until the fingers stall on the cube   4 lift to z 0.36 (the workspace clips at 0.35)
        5 move 0.18 m above the target                6 descend to the target
        7 release                                     8 rise to 0.32 m   9 move to a random pose
    After 9 the oracle draws a NEW target (xy in [0.3, 0.55] x [-0.3, 0.3], z 0.02, yaw U[0, 2 pi)) and
    a new final pose, so an episode holds several pick-and-place cycles. The first target is the env's
    ``goal_state``; later ones are internal (``self.target``); the env's goal state is not changed.

    Actions: position diff (m) shaped to a minimum norm of 0.4 m, times gain 5 (so the hand moves at
    full speed until aligned, as the reference); yaw diff times 3; gripper +-1. Then per-episode noise:
    xi ~ U(0, 0.1) drawn at ``reset`` and N(0, (xi, xi, xi, 3 xi, 10 xi)) added before clipping to [-1, 1].

    Args:
        action_space: the env's Box(-1, 1, (5,)).
        seed: seed of the oracle's generator (noise, targets, final poses).
        noise_scale: fix xi instead of drawing it (0 gives the noiseless oracle).
        max_cycle_steps: give up a cycle (new target) after this many steps, e.g. a cube on its edge.

    Attributes set while running: ``target`` [3], ``phase`` (1..9), ``xi``, ``placements`` (list of
    cube-to-target distances in m, one per completed cycle, measured when the cycle completes).
    """

    ABOVE_OFFSET = 0.18  # m above the cube / target
    ABOVE_THRESHOLD = 0.16  # hand z above which it counts as "in the air"
    GAIN_POS = 5.0
    GAIN_YAW = 3.0
    MIN_NORM = 0.4  # m: shaped diffs saturate the 0.05 m action until aligned
    CLOSED_MIN = 0.4  # closure: fingers around a 4 cm cube stall at ~0.53
    STALL_SPEED = 0.01  # m/s finger speed below which closing has stalled
    OPEN_MAX = 0.3  # closure below which the cube is released

    def __init__(
        self,
        action_space: Any,
        seed: int | None = None,
        noise_scale: float | None = None,
        max_cycle_steps: int = 150,
    ):
        self.low = np.asarray(action_space.low, dtype=np.float64)
        self.high = np.asarray(action_space.high, dtype=np.float64)
        self.rng = np.random.default_rng(seed)
        self.noise_scale = noise_scale
        self.max_cycle_steps = int(max_cycle_steps)
        self.xi = 0.0
        self.target = np.zeros(3)
        self.target_yaw = 0.0
        self.final_pos = np.zeros(3)
        self.final_yaw = 0.0
        self.phase = 1
        self.placements: list[float] = []
        self._cycle_steps = 0

    # ---- interface -----------------------------------------------------------------------------
    def reset(self, obs: dict[str, np.ndarray]) -> None:
        self.xi = float(self.rng.uniform(0.0, 0.1)) if self.noise_scale is None else float(self.noise_scale)
        self.placements = []
        self._new_cycle(np.asarray(obs["goal_state"], dtype=np.float64)[:3])

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        action = self.clean_action(obs)
        std = self.xi * np.array([1.0, 1.0, 1.0, 3.0, 10.0])
        action = action + self.rng.normal(0.0, 1.0, 5) * std
        return np.clip(action, self.low, self.high).astype(np.float32)

    # ---- the phase machine ---------------------------------------------------------------------
    def clean_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The noiseless oracle action [5] for ``obs`` (advances the cycle bookkeeping)."""
        state = np.asarray(obs["state"], dtype=np.float64)
        proprio = np.asarray(obs["proprio"], dtype=np.float64)
        eff, eff_yaw, closure = proprio[:3], float(proprio[3]), float(proprio[4])
        cube = state[CUBE_POS]
        cube_yaw = _shortest_symmetric(eff_yaw, quat_yaw(state[CUBE_QUAT]))
        target_yaw = _shortest_symmetric(eff_yaw, self.target_yaw)
        finger_speed = float(np.max(np.abs(state[NQ + FINGERS.start : NQ + FINGERS.stop])))

        above_offset = np.array([0.0, 0.0, self.ABOVE_OFFSET])
        closed = closure > self.CLOSED_MIN and finger_speed < self.STALL_SPEED
        opened = closure < self.OPEN_MAX
        above = eff[2] > self.ABOVE_THRESHOLD
        xy_aligned = np.linalg.norm(cube[:2] - eff[:2]) <= 0.04
        pos_aligned = np.linalg.norm(cube - eff) <= 0.02
        target_xy_aligned = np.linalg.norm(self.target[:2] - cube[:2]) <= 0.04
        target_pos_aligned = np.linalg.norm(self.target - cube) <= 0.02
        final_aligned = np.linalg.norm(self.final_pos - eff) <= 0.04

        # while carrying, turn by the cube's yaw error to the target's (the hand holds the cube)
        carry_yaw = eff_yaw + target_yaw - cube_yaw
        lift = np.array([cube[0], cube[1], 2 * self.ABOVE_OFFSET])  # z 0.36, clipped to 0.35 by the env
        rise = np.array([cube[0], cube[1], 2 * self.ABOVE_THRESHOLD])
        if not target_pos_aligned:
            if not xy_aligned:
                self.phase, goal, yaw_goal, grip = 1, cube + above_offset, cube_yaw, -1.0
            elif not pos_aligned:
                self.phase, goal, yaw_goal, grip = 2, cube, cube_yaw, -1.0
            elif not closed:
                self.phase, goal, yaw_goal, grip = 3, cube, cube_yaw, 1.0
            elif not above and not target_xy_aligned:
                self.phase, goal, yaw_goal, grip = 4, lift, carry_yaw, 1.0
            elif not target_xy_aligned:
                self.phase, goal, yaw_goal, grip = 5, self.target + above_offset, carry_yaw, 1.0
            else:
                self.phase, goal, yaw_goal, grip = 6, self.target, carry_yaw, 1.0
        elif not opened:
            self.phase, goal, yaw_goal, grip = 7, self.target, eff_yaw, -1.0
        elif not above:
            self.phase, goal, yaw_goal, grip = 8, rise, self.final_yaw, -1.0
        else:
            self.phase, goal, yaw_goal, grip = 9, self.final_pos, self.final_yaw, -1.0

        diff = goal - eff
        norm = np.linalg.norm(diff)
        if norm < self.MIN_NORM:
            diff = diff / (norm + 1e-6) * self.MIN_NORM
        action = np.zeros(5)
        action[:3] = diff * self.GAIN_POS
        action[3] = (yaw_goal - eff_yaw) * self.GAIN_YAW
        action[4] = grip

        self._cycle_steps += 1
        if self.phase == 9 and final_aligned:
            self.placements.append(float(np.linalg.norm(self.target - cube)))
            self._new_cycle(self._sample_target())
        elif self._cycle_steps >= self.max_cycle_steps:
            self._new_cycle(self._sample_target())
        return np.clip(action, -1.0, 1.0)

    def _sample_target(self) -> np.ndarray:
        xy = self.rng.uniform(CUBE_SAMPLING_LOW, CUBE_SAMPLING_HIGH)
        return np.array([xy[0], xy[1], CUBE_HALF_SIZE])

    def _new_cycle(self, target: np.ndarray) -> None:
        self.target = np.array(target, dtype=np.float64)
        self.target_yaw = float(self.rng.uniform(0.0, 2 * np.pi))
        self.final_pos = self.rng.uniform(HAND_SAMPLING_LOW, HAND_SAMPLING_HIGH)
        self.final_yaw = float(self.rng.uniform(-np.pi, np.pi))
        self.phase = 1
        self._cycle_steps = 0
