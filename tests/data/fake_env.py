"""A tiny gymnasium env with the aniso_envs observation contract, for the data tests.

Observation dict: "pixels" uint8 [R, R, 3] (a red square at the agent position), "state" float64 [4]
(agent xy, target xy), "proprio" float64 [2] (agent xy), "goal_state" float64 [2] (target xy).
``info`` has "is_success" and "outcome" (distance / success radius). Positions live in [0, 1]^2; an
action in [-1, 1]^2 moves the agent by 0.04 * action. Episodes end on success (so lengths vary) or at
the TimeLimit of the registration (``max_episode_steps=MAX_STEPS``).

Spawned collection workers do not inherit registrations, so tests pass the env as
``f"{fake_env.__name__}:{FAKE_ENV_ID}"``: gymnasium imports the module (which registers it) first.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import register, registry

FAKE_ENV_ID = "aniso_fake/Point-v0"
MAX_STEPS = 40
SUCCESS_RADIUS = 0.05

# A test may set this (in-process collection only) to make the policy raise after that many calls,
# which simulates a crash in the middle of a collection.
FAIL_AFTER_CALLS: int | None = None
_calls = 0


class FakePointEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, resolution: int = 16, render_mode: str | None = None):
        self.resolution = int(resolution)
        self.render_mode = render_mode
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        r = self.resolution
        self.observation_space = gym.spaces.Dict(
            {
                "pixels": gym.spaces.Box(0, 255, (r, r, 3), dtype=np.uint8),
                "state": gym.spaces.Box(-np.inf, np.inf, (4,), dtype=np.float64),
                "proprio": gym.spaces.Box(-np.inf, np.inf, (2,), dtype=np.float64),
                "goal_state": gym.spaces.Box(-np.inf, np.inf, (2,), dtype=np.float64),
            }
        )
        self._agent = np.zeros(2)
        self._target = np.zeros(2)

    def _obs(self) -> dict[str, np.ndarray]:
        r = self.resolution
        img = np.full((r, r, 3), 255, dtype=np.uint8)
        x, y = (self._agent * (r - 2)).astype(int)
        img[y : y + 2, x : x + 2] = (255, 0, 0)
        return {
            "pixels": img,
            "state": np.concatenate([self._agent, self._target]),
            "proprio": self._agent.copy(),
            "goal_state": self._target.copy(),
        }

    def _info(self) -> dict:
        outcome = float(np.linalg.norm(self._agent - self._target) / SUCCESS_RADIUS)
        return {"is_success": outcome < 1.0, "outcome": outcome}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._agent = self.np_random.uniform(0.0, 1.0, 2)
        self._target = self.np_random.uniform(0.0, 1.0, 2)
        return self._obs(), self._info()

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(2)
        if not np.all(np.isfinite(a)):
            raise ValueError("action contains NaN or inf")
        self._agent = np.clip(self._agent + 0.04 * np.clip(a, -1.0, 1.0), 0.0, 1.0)
        info = self._info()
        return self._obs(), 0.0, bool(info["is_success"]), False, info


class FakeExpert:
    """Noisy expert: unit direction to the target + N(0, 0.5^2) noise, clipped (like TwoRoom's)."""

    def __init__(self, action_space, seed: int):
        self.action_space = action_space
        self.rng = np.random.default_rng(seed)

    def reset(self, obs: dict) -> None:
        pass

    def __call__(self, obs: dict) -> np.ndarray:
        global _calls
        _calls += 1
        if FAIL_AFTER_CALLS is not None and _calls > FAIL_AFTER_CALLS:
            raise RuntimeError("simulated crash in the middle of a collection")
        d = np.asarray(obs["goal_state"]) - np.asarray(obs["proprio"])
        d = d / max(np.linalg.norm(d), 1e-8)
        a = d + self.rng.normal(0.0, 0.5, 2)
        return np.clip(a, -1.0, 1.0).astype(np.float32)


def make_fake_policy(env_name: str, action_space, seed: int) -> FakeExpert:
    """Same signature as ``aniso_envs.policies.make_policy``."""
    return FakeExpert(action_space, seed)


def reset_call_counter() -> None:
    global _calls
    _calls = 0


if FAKE_ENV_ID not in registry:
    register(id=FAKE_ENV_ID, entry_point=FakePointEnv, max_episode_steps=MAX_STEPS)
