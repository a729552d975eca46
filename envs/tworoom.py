"""TwoRoom: a point agent in two rooms joined by one door (pure numpy, no physics engine).

Faithful to the reference ``swm/TwoRoom-v1`` (docs/environments.md). All geometry is given
in the reference's 224-px units, where a coordinate ``u`` is the centre of pixel column/row ``u``:

    border   black lines at rows/cols 10..13 and 210..213 (4 px thick), each across the whole image
             (full-length lines into the 10-px margin, not a box: the reference's mask)
    wall     black, x in [107, 117] (10 px thick, centred at x = 112), the full image height
    door     a gap in the wall, y in [35, 63] (centre 49, half-extent 14)
    agent    red (255, 0, 0) Gaussian blob exp(-d^2 / (2 sigma^2)), sigma = 7 px, divided by its
             largest pixel value (the reference's normalisation), alpha-blended in float32 and
             truncated to uint8 (the reference's ``.to(torch.uint8)``), as the reference computes it

At 224 px the frames equal the reference's (``swm/TwoRoom-v1``) pixel for pixel: the geometry exactly,
the blob up to the last bit of float32 ``exp`` (numpy and torch round it differently in ~30 % of
values; after truncation ~1e-5 of the pixels differ, by 1 grey level).

Units: ``state``, ``proprio`` and ``goal_state`` are always in the 224-px reference units, at every
``resolution``; only the rendering scales (factor ``resolution / 224``; the 64-px PLDM / DINO-WM layout
is the 224 layout / 3.5). So a dataset rendered at 64 px has the same states, success rule and outcome
as one at 224 px, and the geometry is drawn at the output size (with exact area coverage at the edges,
rounded) instead of rendering at 224 and shrinking; the blob follows the same float32 recipe.

Vectors (float64):
    state       [4]  agent x, y, target x, y; ``set_state`` refuses values outside [-22.4, 246.4]
                     (the image plus a 10 % margin: the agent lives in [21, 203])
    proprio     [2]  agent x, y
    goal_state  [2]  target x, y (the success target). For the evaluation protocol pass the goal row's
                     agent position, i.e. ``dataset_state[:2]`` of the row 25 steps later.
    achieved_goal [2] agent x, y;  desired_goal [2] = goal_state (gymnasium-robotics convention)

Dynamics: action in [-1, 1]^2 (clipped), ``agent += 5 px * action``, then the collision rule of
the reference (clamp to [21, 203]; a crossing outside the door is pushed back to x = 99.5 / 124.5).
Success: ||agent - target|| < 16 px; ``outcome = distance / 16`` (1 = success boundary).
Reward: ``-outcome`` (dense; the reference returns 0), ``= compute_reward(achieved_goal, desired_goal)``.
``terminated`` is True on success only when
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
    >>> round(float(info["outcome"]), 4)  # distance 125.4 px / 16 px
    7.8375
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .base import GoalEnv, float_box

# ---- reference geometry (224-px units, pixel-centre coordinates) -------------------------------
REF_SIZE = 224
BORDER_LINES = ((10, 13), (210, 213))  # rows and cols of the two 4-px border lines on each axis
WALL_X = (107, 117)  # drawn wall columns: 10 px thick, centred at x = 112
WALL_CENTER_X = 112.0
DOOR_CENTER_Y = 49.0
DOOR_HALF = 14.0  # drawn door rows 35..63
AGENT_SIGMA = 7.0  # Gaussian blob std, px
AGENT_COLOR = (255.0, 0.0, 0.0)

# ---- reference dynamics / task ------------------------------------------------------------------
STEP_PX = 5.0  # position += action * 5 px
CLAMP = (21.0, 203.0)  # the agent centre stays inside the border by ~sigma
WALL_BAND = (100.0, 124.0)  # a crossing is tested against this band (wall +- ~agent size)
DOOR_PASS = 15.75  # the new y must be within this of the door centre to pass
BLOCK_LEFT_X, BLOCK_RIGHT_X = 99.5, 124.5
SUCCESS_PX = 16.0
SAMPLE_RANGE = (14.0, 209.0)
STATE_MARGIN = 0.1 * REF_SIZE  # set_state accepts [-22.4, 246.4]: the image plus 10 %

# The blob is blended in a window of +-R around the agent. Outside it alpha <= 2^-25, where the
# reference's float32 blend 255 (1 - a) + c a rounds back to the background value exactly
# (1 - 2^-25 rounds to 1 in float32), so the window changes nothing: exp(-R^2 / (2 sigma^2)) * 1.01
# <= 2^-25 needs R >= sigma sqrt(2 ln(2^25 1.01)) = 5.89 sigma (41.2 px at 224; 1.01 covers the
# normalisation by the peak pixel, >= exp(-0.5 / (2 sigma^2))).
_WINDOW_SIGMAS = float(np.sqrt(2.0 * np.log(2.0**25 * 1.01)))


def _coverage(lo: float, hi: float, n: int) -> np.ndarray:
    """Fraction of each of ``n`` pixels (pixel j spans [j - 0.5, j + 0.5]) covered by [lo, hi]."""
    j = np.arange(n, dtype=np.float64)
    return np.clip(np.minimum(hi, j + 0.5) - np.maximum(lo, j - 0.5), 0.0, 1.0)


def agent_blob(agent_px: tuple[float, float], sigma: float, n: int) -> tuple[slice, slice, np.ndarray] | None:
    """The reference's normalised Gaussian alpha around an agent at output-pixel coords (x, y).

    Returns ``(rows, cols, alpha)`` with alpha float32 [h, w] in [0, 1] on the window that can change a
    pixel, or ``None`` when nothing is drawn. float32 throughout, like the reference (torch float32):
    dx = x_grid - x, dist2 = dx dx + dy dy, exp(-dist2 / (2 sigma^2)), divided by its maximum.
    """
    cx, cy = np.float32(agent_px[0]), np.float32(agent_px[1])
    inside = 0.0 <= cx <= n - 1 and 0.0 <= cy <= n - 1
    if inside:
        r = int(np.ceil(_WINDOW_SIGMAS * sigma)) + 1
        x0, x1 = max(int(np.floor(cx)) - r, 0), min(int(np.ceil(cx)) + r + 1, n)
        y0, y1 = max(int(np.floor(cy)) - r, 0), min(int(np.ceil(cy)) + r + 1, n)
    else:  # off the image (only a goal image can be): the peak pixel is on the edge, use all pixels
        x0, x1, y0, y1 = 0, n, 0, n
    dx = np.arange(x0, x1, dtype=np.float32) - cx
    dy = np.arange(y0, y1, dtype=np.float32) - cy
    dist2 = (dy * dy)[:, None] + (dx * dx)[None, :]
    # exp in float64, rounded once to float32: deterministic across CPUs (float32 SIMD exp is not)
    dot = np.exp((-dist2 / np.float32(2.0 * sigma * sigma)).astype(np.float64)).astype(np.float32)
    peak = dot.max()
    if not peak > 0.0:
        return None
    return slice(y0, y1), slice(x0, x1), np.clip(dot / peak, np.float32(0.0), np.float32(1.0))


def two_room_outcome(achieved_goal, desired_goal) -> np.ndarray:
    """distance / 16 px [...] of agent positions [..., 2] to targets [..., 2]."""
    d = np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, dtype=np.float64)
    return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) / SUCCESS_PX


class TwoRoomEnv(GoalEnv):
    """Two rooms, one door, a red Gaussian agent; goal = a target position (not drawn).

    Args:
        resolution: output image size H = W (default 224; 64 for the cpu presets; >= 16).
        render_mode: ``"rgb_array"`` or ``None`` (``render()`` returns None; observations keep pixels).
        terminate_on_success: end the episode (``terminated=True``) when the success test holds.

    Observation dict: ``pixels`` uint8 [H, W, 3], ``state`` [4], ``proprio`` [2], ``goal_state`` [2],
    ``achieved_goal`` [2], ``desired_goal`` [2].
    """

    state_dim = 4
    goal_state_dim = 2
    state_low = np.full(4, -STATE_MARGIN)
    state_high = np.full(4, REF_SIZE + STATE_MARGIN)

    def __init__(
        self,
        resolution: int = 224,
        render_mode: str | None = "rgb_array",
        terminate_on_success: bool = False,
    ) -> None:
        size = float(REF_SIZE)  # state, proprio and goal are positions on the 224-px reference image
        super().__init__(
            resolution, render_mode, action_dim=2, proprio_space=float_box(2, 0.0, size),
            state_space=float_box(4, 0.0, size), goal_space=float_box(2, 0.0, size),
            terminate_on_success=terminate_on_success,
        )
        self._scale = self.resolution / REF_SIZE

        self._build_scene()
        self._sigma = AGENT_SIGMA * self._scale
        self._agent = np.array([56.0, 112.0])
        self._target = np.array([168.0, 112.0])
        self._goal_image: np.ndarray | None = None

    # ---- geometry ------------------------------------------------------------------------------
    def _to_px(self, u: float) -> float:
        """Reference coordinate -> output pixel coordinate (the image extent maps onto itself).

        ``u s + (s - 1) / 2`` rather than ``(u + 0.5) s - 0.5``: at 224 px (s = 1) it is ``u`` exactly.
        """
        s = self._scale
        return u * s + 0.5 * (s - 1.0)

    def _span(self, first: float, last: float) -> np.ndarray:
        """Coverage of the reference pixel range first..last (inclusive) on the output grid."""
        return _coverage(self._to_px(first - 0.5), self._to_px(last + 0.5), self.resolution)

    def _build_scene(self) -> None:
        """Pre-render the static scene once (uint8, and float32 for blending)."""
        lines = sum(self._span(*line) for line in BORDER_LINES)  # per axis: both 4-px lines
        door = self._span(DOOR_CENTER_Y - DOOR_HALF, DOOR_CENTER_Y + DOOR_HALF)
        # full-length lines and the full-height wall (reference masks); the door is a gap in the wall
        wall = np.outer(1.0 - door, self._span(*WALL_X))
        black = np.maximum(np.maximum(lines[:, None], lines[None, :]), wall)  # exact union at 224 px
        gray = np.rint(255.0 * (1.0 - black)).astype(np.uint8)
        self._scene_u8 = np.repeat(gray[:, :, None], 3, axis=2)
        self._scene_f = self._scene_u8.astype(np.float32)  # the reference blends over uint8 values

    # ---- rendering -----------------------------------------------------------------------------
    def _draw(self, agent: np.ndarray) -> np.ndarray:
        img = self._scene_u8.copy()
        blob = agent_blob((self._to_px(float(agent[0])), self._to_px(float(agent[1]))), self._sigma, self.resolution)
        if blob is None:
            return img
        rows, cols, alpha = blob
        win = self._scene_f[rows, cols]
        one_minus = np.float32(1.0) - alpha
        for c, color in enumerate(AGENT_COLOR):  # per channel: img (1 - a) + color a, as the reference
            value = win[:, :, c] * one_minus
            if color:
                value = value + np.float32(color) * alpha
            img[rows, cols, c] = value.astype(np.uint8)  # truncation, as torch's .to(uint8)
        return img

    def _render(self) -> np.ndarray:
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

    def _achieved_goal(self, state: np.ndarray) -> np.ndarray:
        return state[:2].copy()

    def set_goal_state(self, goal_state: Any) -> None:
        """Set the success target [tx, ty] (independent of any image)."""
        self._set_target(self._validate_goal_state(goal_state))

    def _set_target(self, target: np.ndarray) -> None:
        self._target = np.array(target, dtype=np.float64)
        self._goal_image = None

    def compute_outcome(self, achieved_goal: Any, desired_goal: Any) -> np.ndarray:
        """distance / 16 px [...] (vectorised over leading dims of [..., 2])."""
        return two_room_outcome(achieved_goal, desired_goal)

    def outcome(self, state: Any = None, goal_state: Any = None) -> float:
        """distance(agent, target) / 16 px. ``state`` may be a full state [4] or an agent xy [2]."""
        agent = self._agent
        if state is not None:
            s = np.asarray(state, dtype=np.float64)
            if s.shape not in ((4,), (2,)):
                raise ValueError(f"TwoRoomEnv: state must have shape (4,) or (2,), got {s.shape}")
            agent = s[:2]
        target = self._target if goal_state is None else self._validate_goal_state(goal_state)
        return float(two_room_outcome(agent, target))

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
        return self._obs(), self._step_info()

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
        obs, info = self._obs(), self._step_info()
        reward, terminated = self._reward_terminated(obs, info)
        return obs, reward, terminated, False, info

    def _obs(self) -> dict[str, np.ndarray]:
        state = np.concatenate([self._agent, self._target])
        return {
            "pixels": self._draw(self._agent),
            "state": state,
            "proprio": self._agent.copy(),
            "goal_state": self._target.copy(),
            **self._goal_entries(state, self._target),
        }

    def _step_info(self) -> dict[str, Any]:
        out = two_room_outcome(self._agent, self._target)
        return self._info(out < 1.0, out)
