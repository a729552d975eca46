"""TwoRoom: a point agent in two rooms joined by one door (pure numpy, no physics engine).

Faithful to the reference ``swm/TwoRoom-v1`` as described in ENVIRONMENTS.md. All geometry is given
in the reference's 224-px units, where a coordinate ``u`` is the centre of pixel column/row ``u``:

    border   black lines at rows/cols 10..13 and 210..213 (4 px thick)
    wall     black, x in [107, 117] (10 px thick, centred at x = 112), full height
    door     a gap in the wall, y in [35, 63] (centre 49, half-extent 14)
    agent    red (255, 0, 0) Gaussian blob exp(-d^2 / (2 sigma^2)), sigma = 7 px, alpha-blended

Units: ``state``, ``proprio`` and ``goal_state`` are always in the 224-px reference units, at every
``resolution``; only the rendering scales (factor ``resolution / 224``; the 64-px PLDM / DINO-WM layout
is the 224 layout / 3.5). So a dataset rendered at 64 px has the same states, success rule and outcome
as one at 224 px, and the geometry is drawn at the output size (with exact area coverage at the edges)
instead of rendering at 224 and shrinking.

Vectors (float64):
    state       [4]  agent x, y, target x, y
    proprio     [2]  agent x, y
    goal_state  [2]  target x, y (the success target). For the evaluation protocol pass the goal row's
                     agent position, i.e. ``dataset_state[:2]`` of the row 25 steps later.

Dynamics: action in [-1, 1]^2 (clipped), ``agent += 5 px * action``, then the collision rule of
ENVIRONMENTS.md (clamp to [21, 203]; a crossing outside the door is pushed back to x = 99.5 / 124.5).
Success: ||agent - target|| < 16 px; ``outcome = distance / 16`` (1 = success boundary).
Reward: ``-outcome`` (dense; the reference returns 0). ``terminated`` is True on success only when
``terminate_on_success=True`` (data collection: the reference episodes end early on success); the
default False suits evaluation, where success may be reached at any step of the budget.

Reset options: ``{"state": [ax, ay, tx, ty]}`` sets agent and target, ``{"goal_state": [tx, ty]}``
sets the target (applied after ``state``); otherwise agent and target are uniform in [14, 209]^2 with
the agent rejected inside the wall band x in [100, 124] (the target may lie in either room).

Example:
    >>> env = TwoRoomEnv(resolution=64)
    >>> obs, info = env.reset(seed=0, options={"state": [50.0, 50.0, 180.0, 60.0]})
    >>> obs["pixels"].shape, obs["pixels"].dtype
    ((64, 64, 3), dtype('uint8'))
    >>> obs, reward, terminated, truncated, info = env.step([1.0, 0.0])
    >>> obs["proprio"].tolist()
    [55.0, 50.0]
    >>> round(info["outcome"], 4)  # distance 125.4 px / 16 px
    7.8375
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from .base import GoalEnv

# ---- reference geometry (224-px units, pixel-centre coordinates) -------------------------------
REF_SIZE = 224
BORDER_OUTER = (10, 213)  # border lines: rows/cols 10..13 and 210..213 -> outer box 10..213
BORDER_INNER = (14, 209)  # ... inner (white) box 14..209
WALL_X = (107, 117)  # drawn wall columns: 10 px thick, centred at x = 112
WALL_CENTER_X = 112.0
DOOR_CENTER_Y = 49.0
DOOR_HALF = 14.0  # drawn door rows 35..63
AGENT_SIGMA = 7.0  # Gaussian blob std, px
AGENT_COLOR = np.array([255.0, 0.0, 0.0], dtype=np.float32)

# ---- reference dynamics / task ------------------------------------------------------------------
STEP_PX = 5.0  # position += action * 5 px
CLAMP = (21.0, 203.0)  # the agent centre stays inside the border by ~sigma
WALL_BAND = (100.0, 124.0)  # a crossing is tested against this band (wall +- ~agent size)
DOOR_PASS = 15.75  # the new y must be within this of the door centre to pass
BLOCK_LEFT_X, BLOCK_RIGHT_X = 99.5, 124.5
SUCCESS_PX = 16.0
SAMPLE_RANGE = (14.0, 209.0)

# The blob is blended only in a window of +-4 sigma around the agent: exp(-8) * 255 = 0.09 < 0.5, so
# rounding makes the windowed frame identical to blending the whole frame.
_WINDOW_SIGMAS = 4.0


def _coverage(lo: float, hi: float, n: int) -> np.ndarray:
    """Fraction of each of ``n`` pixels (pixel j spans [j - 0.5, j + 0.5]) covered by [lo, hi]."""
    j = np.arange(n, dtype=np.float64)
    return np.clip(np.minimum(hi, j + 0.5) - np.maximum(lo, j - 0.5), 0.0, 1.0)


class TwoRoomEnv(GoalEnv):
    """Two rooms, one door, a red Gaussian agent; goal = a target position (not drawn).

    Args:
        resolution: output image size H = W (default 224; 64 for the cpu presets).
        render_mode: only ``"rgb_array"``.
        terminate_on_success: end the episode (``terminated=True``) when the success test holds.

    Observation dict: ``pixels`` uint8 [H, W, 3], ``state`` [4], ``proprio`` [2], ``goal_state`` [2].
    """

    state_dim = 4
    goal_state_dim = 2

    def __init__(
        self,
        resolution: int = 224,
        render_mode: str = "rgb_array",
        terminate_on_success: bool = False,
    ) -> None:
        if render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"TwoRoomEnv: render_mode must be 'rgb_array', got {render_mode!r}")
        resolution = int(resolution)
        if resolution < 8:
            raise ValueError(f"TwoRoomEnv: resolution must be >= 8, got {resolution}")
        self.render_mode = render_mode
        self.resolution = resolution
        self.terminate_on_success = bool(terminate_on_success)
        self._scale = resolution / REF_SIZE

        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        pos = dict(low=0.0, high=float(REF_SIZE), dtype=np.float64)
        self.observation_space = spaces.Dict(
            {
                "pixels": spaces.Box(0, 255, shape=(resolution, resolution, 3), dtype=np.uint8),
                "state": spaces.Box(shape=(4,), **pos),
                "proprio": spaces.Box(shape=(2,), **pos),
                "goal_state": spaces.Box(shape=(2,), **pos),
            }
        )

        self._build_scene()
        self._sigma = AGENT_SIGMA * self._scale
        self._half_window = int(np.ceil(_WINDOW_SIGMAS * self._sigma))
        self._agent = np.array([56.0, 112.0])
        self._target = np.array([168.0, 112.0])
        self._goal_image: np.ndarray | None = None

    # ---- geometry ------------------------------------------------------------------------------
    def _to_px(self, u: float) -> float:
        """Reference coordinate -> output pixel coordinate (the image extent maps onto itself)."""
        return (u + 0.5) * self._scale - 0.5

    def _span(self, first: float, last: float) -> np.ndarray:
        """Coverage of the reference pixel range first..last (inclusive) on the output grid."""
        return _coverage(self._to_px(first - 0.5), self._to_px(last + 0.5), self.resolution)

    def _build_scene(self) -> None:
        """Pre-render the static scene once (float for blending, uint8 for copying)."""
        outer = self._span(*BORDER_OUTER)
        inner = self._span(*BORDER_INNER)
        frame = np.outer(outer, outer) - np.outer(inner, inner)  # nested boxes: exact area
        door = self._span(DOOR_CENTER_Y - DOOR_HALF, DOOR_CENTER_Y + DOOR_HALF)
        wall = np.outer(outer - door, self._span(*WALL_X))  # rows x cols; the door is a gap
        black = np.maximum(frame, wall)  # union (exact at 224 px, where coverage is 0/1)
        gray = 255.0 * (1.0 - black)
        self._scene_f = np.repeat(gray[:, :, None], 3, axis=2).astype(np.float32)
        self._scene_u8 = np.rint(self._scene_f).astype(np.uint8)

    # ---- rendering -----------------------------------------------------------------------------
    def _draw(self, agent: np.ndarray) -> np.ndarray:
        img = self._scene_u8.copy()
        cx, cy = self._to_px(float(agent[0])), self._to_px(float(agent[1]))
        h, n = self._half_window, self.resolution
        x0, x1 = max(int(np.floor(cx)) - h, 0), min(int(np.ceil(cx)) + h + 1, n)
        y0, y1 = max(int(np.floor(cy)) - h, 0), min(int(np.ceil(cy)) + h + 1, n)
        if x0 >= x1 or y0 >= y1:  # agent far outside the image
            return img
        inv = -0.5 / (self._sigma * self._sigma)
        ax = np.exp(inv * (np.arange(x0, x1, dtype=np.float32) - cx) ** 2)
        ay = np.exp(inv * (np.arange(y0, y1, dtype=np.float32) - cy) ** 2)
        alpha = (ay[:, None] * ax[None, :])[:, :, None]
        win = self._scene_f[y0:y1, x0:x1]
        img[y0:y1, x0:x1] = np.rint(win + alpha * (AGENT_COLOR - win)).astype(np.uint8)
        return img

    def render(self) -> np.ndarray:
        """The current frame, uint8 [H, W, 3]."""
        return self._draw(self._agent)

    def render_goal(self) -> np.ndarray:
        """The scene with the agent drawn at the target (the reference's goal image)."""
        if self._goal_image is None:
            self._goal_image = self._draw(self._target)
        return self._goal_image.copy()

    # ---- state API -----------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        return np.concatenate([self._agent, self._target])

    def set_state(self, state: Any) -> dict[str, np.ndarray]:
        """Set agent and target from a 4-vector [ax, ay, tx, ty]; returns the observation."""
        s = self._validate_state(state)
        self._agent = s[:2].copy()
        self._set_target(s[2:])
        return self._obs()

    def get_goal_state(self) -> np.ndarray:
        return self._target.copy()

    def goal_state_from_state(self, state: Any) -> np.ndarray:
        """The target a dataset row represents: its agent position [2] (the goal frame shows the agent there)."""
        return self._validate_state(state)[:2].copy()

    def set_goal_state(self, goal_state: Any) -> None:
        """Set the success target [tx, ty] (independent of any image)."""
        self._set_target(self._validate_goal_state(goal_state))

    def _set_target(self, target: np.ndarray) -> None:
        self._target = np.array(target, dtype=np.float64)
        self._goal_image = None

    def outcome(self, state: Any = None, goal_state: Any = None) -> float:
        """distance(agent, target) / 16 px. ``state`` may be a full state [4] or an agent xy [2]."""
        agent = self._agent
        if state is not None:
            s = np.asarray(state, dtype=np.float64)
            if s.shape not in ((4,), (2,)):
                raise ValueError(f"TwoRoomEnv: state must have shape (4,) or (2,), got {s.shape}")
            agent = s[:2]
        target = self._target if goal_state is None else self._validate_goal_state(goal_state)
        d = agent - target
        return float(np.sqrt(d[0] * d[0] + d[1] * d[1]) / SUCCESS_PX)

    # ---- gym API -------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        if options.get("state") is not None:
            s = self._validate_state(options["state"])
            self._agent, target = s[:2].copy(), s[2:]
        else:
            self._agent = self._sample_agent()
            target = self.np_random.uniform(*SAMPLE_RANGE, size=2)
        self._set_target(target)
        if options.get("goal_state") is not None:
            self.set_goal_state(options["goal_state"])
        return self._obs(), self._info()

    def _sample_agent(self) -> np.ndarray:
        while True:  # rejection: not inside the wall band (acceptance ~88 %)
            p = self.np_random.uniform(*SAMPLE_RANGE, size=2)
            if not WALL_BAND[0] <= p[0] <= WALL_BAND[1]:
                return p

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        a = self._validate_action(action)
        old_x = self._agent[0]
        x = min(max(old_x + STEP_PX * a[0], CLAMP[0]), CLAMP[1])
        y = min(max(self._agent[1] + STEP_PX * a[1], CLAMP[0]), CLAMP[1])
        # The wall: only the new y is tested against the door (reference behaviour).
        outside_door = abs(y - DOOR_CENTER_Y) > DOOR_PASS
        if old_x < WALL_CENTER_X:
            if x > WALL_BAND[0] and outside_door:
                x = BLOCK_LEFT_X
        elif x < WALL_BAND[1] and outside_door:
            x = BLOCK_RIGHT_X
        self._agent = np.array([x, y])
        info = self._info()
        terminated = self.terminate_on_success and info["is_success"]
        return self._obs(), -info["outcome"], terminated, False, info

    def _obs(self) -> dict[str, np.ndarray]:
        return {
            "pixels": self._draw(self._agent),
            "state": np.concatenate([self._agent, self._target]),
            "proprio": self._agent.copy(),
            "goal_state": self._target.copy(),
        }

    def _info(self) -> dict[str, Any]:
        out = self.outcome()
        return {"is_success": out < 1.0, "outcome": out}
