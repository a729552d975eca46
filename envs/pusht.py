"""PushT: push a T-shaped block with a kinematic disk agent (pymunk 7, 512 x 512 world).

Faithful to the reference ``swm/PushT-v1`` (LeWM action variant), see docs/environments.md:

    space     gravity 0, damping 0 (bodies lose all velocity each step: the T moves only while
              pushed), 10 solver iterations, dt = 0.01 s, 10 substeps per env step (10 Hz control)
    walls     4 static segments through (5,5), (506,5), (506,506), (5,506), radius 2, built as the
              reference builds them: the segment list (5,506)->(5,5), (5,5)->(506,5),
              (506,5)->(506,506), (5,506)->(506,506) in that order and direction, added first,
              then the agent (body + circle), then the T (body + bar + stem), each body created at
              its pose. pymunk's contact order (and so the last bits of every solve) follows the
              shapes' insertion order and their spatial-index history: with a ring of segments in
              another order 7 % of 300 rollouts with the block against a wall left bit-exactness
              (1.66 px at the first step in the worst recorded episode, then hundreds of px);
              see docs/environments.md for the measurement
    agent     KINEMATIC disk, radius 15 (it can pass through walls); per substep a PD controller
              vel += (100 (target - pos) + 20 (0 - vel)) dt, with target = pos + 100 * action
    T block   mass 1, moment 3000 (legacy quirk: twice the bar's moment), centre of gravity (0, 45)
              in body coordinates; bar x in [-60, 60], y in [0, 30]; stem x in [-15, 15], y in
              [30, 120]; ``body.position`` is the body origin (the middle of the bar's top edge)
    shapes    friction 0, elasticity 0

Vectors (float64, world units = px of the 512 world, y down in the image):
    state       [7]  agent x, y, block x, y, block angle (canonical: in [0, 2 pi)), agent vx, vy;
                     ``set_state`` refuses positions outside [-512, 1024] (one world width past the
                     walls), speeds above 1e4 px/s (the PD agent peaks near 700)
    proprio     [4]  agent x, y, vx, vy
    goal_state  [7]  the same layout as ``state`` (so a dataset row's state can be passed as is);
                     only the first 5 entries (agent xy, block xy, angle) enter the success test;
                     its angle is stored canonical too
    achieved_goal [7] = state;  desired_goal [7] = goal_state (gymnasium-robotics convention)

Success (LeWM): ||(agent xy, block xy) - goal||_2 < 20 px (the 4-D norm) AND the wrapped angle error
< pi/9. ``outcome = max(pos_err / 20, angle_err / (pi/9))`` with the same 4-D ``pos_err``, so
``outcome < 1`` is exactly the success test. Reward: ``-outcome``. ``terminated`` on success only with
``terminate_on_success=True``.

Angles: the reference (LeWM's version) compares ``min(|g - s|, 2 pi - |g - s|)`` on raw angles, which
is the wrapped error whenever both angles lie in [0, 2 pi] and wrong (negative, so "success")
otherwise, e.g. goal 7.2832 vs state 0.5. Every angle this env emits or stores (state, goal_state,
achieved/desired goal, ``goal_state_from_state``) is canonical, in [0, 2 pi), so datasets collected
here hold canonical goal angles and the two rules agree on every evaluation pair;
:func:`reference_angle_error` is the reference's rule, for comparisons.

``set_state`` follows the reference: angle first, then position (pymunk keeps the centre of gravity
fixed when the angle changes, so the other order would shift the body origin), then one
``space.step(dt)``. The space is rebuilt from scratch (the reference's construction, bodies created at the
state's pose) and, unlike the reference, the agent is held still during that settling step (its
velocity is restored afterwards), so the round trip ``get_state(set_state(s))`` returns ``s`` (nothing
drifts; the block position only picks up float64 rounding of ~1e-13 px from pymunk's
centre-of-gravity transform) and what follows does not depend on the history before it. (The
reference's ``reset`` first visits the goal pose in the same space: that history changes the last
bits of later wall contacts, so no state-only restore can follow it everywhere.)

Rendering is drawn with OpenCV at the output size directly (no 512-px canvas and resize), in
world coordinates scaled by ``resolution / 512``: white canvas, a fixed light-green T at
(256, 256, pi/4) (decoration, not the planning goal), grey walls, the T in LightSlateGray lightened
x1.2 with a 2-px outline, the agent as a RoyalBlue disk (r = 15) with a lighter inner disk (r = 11).

Reset options: ``{"state": s7}`` and/or ``{"goal_state": g7}``; otherwise agent U[50, 450]^2, block
U[100, 400]^2, angle U[-pi, pi], zero velocity, and the goal is sampled the same way.

Example:
    >>> env = PushTEnv(resolution=64)
    >>> obs, info = env.reset(seed=0, options={"state": [100, 100, 300, 300, 0, 0, 0]})
    >>> obs["pixels"].shape, obs["state"].shape
    ((64, 64, 3), (7,))
    >>> obs, reward, terminated, truncated, info = env.step([1.0, 0.0])  # PD target 100 px right
    >>> bool(obs["proprio"][0] > 110), obs["state"][2:5].tolist()  # the T was not touched
    (True, [300.0, 300.0, 0.0])
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
import pymunk

from .base import GoalEnv, float_box

# ---- physics (the reference) ---------------------------------------------------------------------
WORLD = 512.0
DT = 0.01
SUBSTEPS = 10  # 10 x 0.01 s = one 10 Hz control step
SOLVER_ITERATIONS = 10
KP, KV = 100.0, 20.0  # PD gains (critically damped, time constant 0.1 s = one env step)
ACTION_SCALE = 100.0  # PD target = agent position + 100 px * action (not clipped)
AGENT_RADIUS = 15.0
# The reference's segment list: this order and direction (left, top, right, bottom; the bottom one
# runs left to right). pymunk solves contacts in an order that follows it.
WALL_SEGMENTS = (
    ((5.0, 506.0), (5.0, 5.0)),
    ((5.0, 5.0), (506.0, 5.0)),
    ((506.0, 5.0), (506.0, 506.0)),
    ((5.0, 506.0), (506.0, 506.0)),
)
WALL_RADIUS = 2.0
# T boxes with the reference's vertex order (pymunk takes their convex hull)
T_BAR = ((-60.0, 30.0), (60.0, 30.0), (60.0, 0.0), (-60.0, 0.0))
T_STEM = ((-15.0, 30.0), (-15.0, 120.0), (15.0, 120.0), (15.0, 30.0))
T_MASS = 1.0
T_MOMENT = 3000.0  # legacy reference value: 2 x moment_for_poly(bar) about the body origin
T_COG = (0.0, 45.0)  # mean of the bar (0, 15) and stem (0, 75) centroids

# ---- task ---------------------------------------------------------------------------------------
SUCCESS_POS = 20.0  # px, on the 4-D (agent xy, block xy) error
SUCCESS_ANGLE = math.pi / 9
TWO_PI = 2.0 * math.pi
POS_LIMIT = (-WORLD, 2.0 * WORLD)  # set_state: one world width past the walls ("wildly" beyond that)
SPEED_LIMIT = 1e4  # px/s; the PD agent (target <= 141 px away) peaks near 700 px/s
AGENT_RANGE = (50.0, 450.0)
BLOCK_RANGE = (100.0, 400.0)

# ---- rendering (RGB) ----------------------------------------------------------------------------
WHITE = (255, 255, 255)
DECOR_COLOR = (144, 238, 144)  # LightGreen
DECOR_POSE = (256.0, 256.0, math.pi / 4)
WALL_COLOR = (211, 211, 211)  # LightGray
T_COLOR = (119, 136, 153)  # LightSlateGray: the 2-px outline
T_FILL = tuple(min(int(1.2 * c), 255) for c in T_COLOR)  # lightened x1.2: (142, 163, 183)
AGENT_COLOR = (65, 105, 225)  # RoyalBlue
AGENT_INNER = tuple(min(int(1.2 * c), 255) for c in AGENT_COLOR)  # (78, 126, 255)
AGENT_INNER_RADIUS = 11.0
T_OUTLINE = 2.0  # outline half-width (the reference draws 4-px-wide fat segments on each edge)
_SHIFT = 4  # fractional bits for cv2 sub-pixel vertices
_ONE = 1 << _SHIFT


def _box(x0: float, y0: float, x1: float, y1: float) -> list[tuple[float, float]]:
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def _grow(box: tuple[tuple[float, float], ...], d: float) -> list[tuple[float, float]]:
    xs, ys = [p[0] for p in box], [p[1] for p in box]
    return _box(min(xs) - d, min(ys) - d, max(xs) + d, max(ys) + d)


# T polygons in body coordinates, drawn in this order: bar outline, bar fill, stem outline, stem
# fill. Growing/shrinking each box by the outline half-width gives the reference's look (a fill with
# a 4-px edge line, including the line across the bar/stem junction).
_T_DRAW = np.array([_grow(box, d) for box in (T_BAR, T_STEM) for d in (T_OUTLINE, -T_OUTLINE)])
_T_DRAW_COLORS = (T_COLOR, T_FILL, T_COLOR, T_FILL)
_T_SHAPES = np.array([T_BAR, T_STEM])


def wrap_angle(a: float) -> float:
    """Angle difference wrapped to [-pi, pi)."""
    return (a + math.pi) % TWO_PI - math.pi


def canonical_angle(a: float) -> float:
    """``a`` mod 2 pi in [0, 2 pi) strictly: Python's ``%`` returns 2 pi itself for tiny negative ``a``
    (e.g. -1e-17), which the reference's raw comparison would then see as a different angle."""
    r = a % TWO_PI
    return 0.0 if r >= TWO_PI else r


def reference_angle_error(goal_angle, angle) -> np.ndarray:
    """The reference's angle error ``min(d, 2 pi - d)``, ``d = |goal - angle|`` on raw angles [...]:
    the wrapped error for angles in [0, 2 pi], negative (a false success) for some others."""
    d = np.abs(np.asarray(goal_angle, dtype=np.float64) - np.asarray(angle, dtype=np.float64))
    return np.minimum(d, TWO_PI - d)


def push_t_errors(achieved_goal, desired_goal) -> tuple[np.ndarray, np.ndarray]:
    """(4-D position error in px, |wrapped angle error| in rad) [...] of states/goals [..., >= 5]."""
    a = np.asarray(achieved_goal, dtype=np.float64)
    g = np.asarray(desired_goal, dtype=np.float64)
    d = a[..., :4] - g[..., :4]
    pos = np.sqrt(np.sum(d * d, axis=-1))
    ang = np.abs((a[..., 4] - g[..., 4] + math.pi) % TWO_PI - math.pi)
    return pos, ang


def push_t_outcome(achieved_goal, desired_goal) -> np.ndarray:
    """max(pos_err / 20 px, angle_err / (pi/9)) [...]; < 1 exactly when the LeWM success test holds."""
    pos, ang = push_t_errors(achieved_goal, desired_goal)
    return np.maximum(pos / SUCCESS_POS, ang / SUCCESS_ANGLE)


class PushTEnv(GoalEnv):
    """Push the T to a goal pose; the agent is a kinematic disk driven by a PD controller.

    Args:
        resolution: output image size H = W (default 224; 64 for the cpu presets; >= 16).
        render_mode: ``"rgb_array"`` or ``None`` (``render()`` returns None; observations keep pixels).
        terminate_on_success: end the episode (``terminated=True``) when the success test holds.

    Observation dict: ``pixels`` uint8 [H, W, 3], ``state`` [7], ``proprio`` [4], ``goal_state`` [7],
    ``achieved_goal`` [7], ``desired_goal`` [7].
    """

    state_dim = 7
    goal_state_dim = 7
    state_low = np.array([POS_LIMIT[0]] * 4 + [-np.inf] + [-SPEED_LIMIT] * 2)  # any finite angle
    state_high = np.array([POS_LIMIT[1]] * 4 + [np.inf] + [SPEED_LIMIT] * 2)

    # the movable object: the T block's body origin (x, y), px; default probe neighbourhood +-60 px
    object_xy = slice(2, 4)
    object_half_width = 60.0

    def __init__(
        self,
        resolution: int = 224,
        render_mode: str | None = "rgb_array",
        terminate_on_success: bool = False,
    ) -> None:
        inf = np.inf
        # The kinematic agent can leave the arena (it passes through walls): positions are unbounded.
        obs_low = np.array([-inf, -inf, -inf, -inf, 0.0, -inf, -inf])
        obs_high = np.array([inf, inf, inf, inf, TWO_PI, inf, inf])
        super().__init__(
            resolution, render_mode, action_dim=2, proprio_space=float_box(4),
            state_space=float_box(7, obs_low, obs_high), goal_space=float_box(7, obs_low, obs_high),
            terminate_on_success=terminate_on_success,
        )
        self._scale = self.resolution / WORLD
        self._background = self._draw_background()
        disks = ((AGENT_RADIUS, AGENT_COLOR), (AGENT_INNER_RADIUS, AGENT_INNER))
        self._agent_disks = [(round(r * self._scale * _ONE), color) for r, color in disks]
        self._goal = np.array([256.0, 256.0, 256.0, 256.0, math.pi / 4, 0.0, 0.0])
        self.set_state(np.array([256.0, 400.0, 400.0, 100.0, 0.0, 0.0, 0.0]))

    # ---- physics -------------------------------------------------------------------------------
    def _build_space(self, agent_pos: tuple[float, float], block_pos: tuple[float, float], angle: float) -> None:
        """A fresh space built as the reference's ``_setup`` builds it (no contact caches survive).

        Order matters for bit-exactness (pymunk's contact order): the walls in the reference's list,
        then the agent body with its circle, then the T body with bar and stem; each body gets its
        pose before it is added (the reference creates them at their start pose).
        """
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = 0.0
        space.iterations = SOLVER_ITERATIONS
        walls = [pymunk.Segment(space.static_body, a, b, WALL_RADIUS) for a, b in WALL_SEGMENTS]
        space.add(*walls)
        agent = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        agent.position = agent_pos
        circle = pymunk.Circle(agent, AGENT_RADIUS)
        space.add(agent, circle)
        block = pymunk.Body(T_MASS, T_MOMENT)
        bar, stem = pymunk.Poly(block, T_BAR), pymunk.Poly(block, T_STEM)
        block.center_of_gravity = T_COG
        block.position = block_pos
        block.angle = angle
        space.add(block, bar, stem)
        for shape in (*walls, circle, bar, stem):  # pymunk's defaults, stated: no friction, no bounce
            shape.friction = 0.0
            shape.elasticity = 0.0
        self._space, self._agent, self._block = space, agent, block

    def get_state(self) -> np.ndarray:
        (ax, ay), (bx, by), (vx, vy) = self._agent.position, self._block.position, self._agent.velocity
        return np.array([ax, ay, bx, by, canonical_angle(self._block.angle), vx, vy])

    def set_state(self, state: Any) -> dict[str, np.ndarray]:
        """Restore [agent xy, block xy, angle, agent vxy] (a dataset row); returns the observation."""
        s = self._validate_state(state)
        self._build_space((s[0], s[1]), (s[2], s[3]), s[4])
        agent, block = self._agent, self._block
        agent.position = (s[0], s[1])
        block.angle = s[4]  # angle first: setting it rotates about the centre of gravity
        block.position = (s[2], s[3])
        self._space.step(DT)  # let pymunk update its contacts (reference behaviour)
        agent.velocity = (s[5], s[6])
        return self._obs()

    def resting_state(self, state: Any) -> np.ndarray:
        """A copy of ``state`` [7] with the agent's velocity zeroed: the same configuration, at rest.

        What a frame shows (velocities are not drawn), and a start from which the next step moves only what
        the action pushes. ``set_state`` restores the positions exactly either way (its settling step holds
        the agent still), so a block moved with ``with_object_xy`` stays where it was put.
        """
        s = self._validate_state(state).copy()
        s[5:7] = 0.0
        return s

    def get_goal_state(self) -> np.ndarray:
        return self._goal.copy()

    def goal_state_from_state(self, state: Any) -> np.ndarray:
        """The goal a dataset row represents: the row's state (7-D, angle canonical; velocities ignored)."""
        goal = self._validate_state(state).copy()
        goal[4] = canonical_angle(goal[4])
        return goal

    def _achieved_goal(self, state: np.ndarray) -> np.ndarray:
        return state.copy()  # get_state is canonical already

    def set_goal_state(self, goal_state: Any) -> None:
        """Set the success target (7-D, the state layout; velocities are ignored).

        The angle is stored canonical, in [0, 2 pi), like the state's.
        """
        goal = self._validate_goal_state(goal_state).copy()
        goal[4] = canonical_angle(goal[4])
        self._goal = goal

    def errors(self, state: Any = None, goal_state: Any = None) -> tuple[float, float]:
        """(4-D position error in px, |wrapped angle error| in rad) between a state and the goal."""
        s = self.get_state() if state is None else self._validate_state(state)
        g = self._goal if goal_state is None else self._validate_goal_state(goal_state)
        pos, ang = push_t_errors(s, g)
        return float(pos), float(ang)

    def compute_outcome(self, achieved_goal: Any, desired_goal: Any) -> np.ndarray:
        """max(pos_err / 20 px, angle_err / (pi/9)) [...] of [..., 7] goals (vectorised)."""
        return push_t_outcome(achieved_goal, desired_goal)

    def outcome(self, state: Any = None, goal_state: Any = None) -> float:
        """max(pos_err / 20 px, angle_err / (pi/9)); < 1 exactly when the LeWM success test holds."""
        s = self.get_state() if state is None else self._validate_state(state)
        g = self._goal if goal_state is None else self._validate_goal_state(goal_state)
        return float(push_t_outcome(s, g))

    # ---- gym API -------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        state = options.get("state")
        state = self._sample_state() if state is None else self._validate_state(state)
        goal = options.get("goal_state")
        self.set_goal_state(self._sample_state() if goal is None else goal)
        obs = self.set_state(state)
        return obs, self._step_info(obs["state"])

    def _sample_state(self) -> np.ndarray:
        rng = self.np_random
        agent = rng.uniform(*AGENT_RANGE, size=2)
        block = rng.uniform(*BLOCK_RANGE, size=2)
        angle = canonical_angle(rng.uniform(-math.pi, math.pi))
        return np.array([agent[0], agent[1], block[0], block[1], angle, 0.0, 0.0])

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        a = self._validate_action(action)
        agent, space = self._agent, self._space
        (px, py), (vx, vy) = agent.position, agent.velocity
        tx, ty = px + ACTION_SCALE * float(a[0]), py + ACTION_SCALE * float(a[1])
        for _ in range(SUBSTEPS):
            vx += (KP * (tx - px) - KV * vx) * DT
            vy += (KP * (ty - py) - KV * vy) * DT
            agent.velocity = (vx, vy)
            space.step(DT)
            # A kinematic body ignores contacts: pymunk integrates p += v dt, the same float
            # operation as here, so tracking p locally saves two property reads per substep.
            px += vx * DT
            py += vy * DT
        s = self.get_state()
        obs = self._obs(s)
        info = self._step_info(s)
        reward, terminated = self._reward_terminated(obs, info)
        return obs, reward, terminated, False, info

    def _obs(self, s: np.ndarray | None = None) -> dict[str, np.ndarray]:
        s = self.get_state() if s is None else s
        return {
            "pixels": self._draw(s),
            "state": s,
            "proprio": s[[0, 1, 5, 6]],
            "goal_state": self._goal.copy(),
            **self._goal_entries(s, self._goal),
        }

    def _step_info(self, s: np.ndarray) -> dict[str, Any]:
        pos, ang = push_t_errors(s, self._goal)
        out = max(pos / SUCCESS_POS, ang / SUCCESS_ANGLE)
        return self._info(out < 1.0, out, pos_error=pos, angle_error=ang)

    # ---- rendering -----------------------------------------------------------------------------
    def _to_px(self, x: float) -> float:
        """World coordinate -> output pixel coordinate (pixel centres aligned as a bilinear resize
        of the 512 canvas would align them), in cv2 fixed point."""
        return ((x + 0.5) * self._scale - 0.5) * _ONE

    def _px(self, world: np.ndarray) -> np.ndarray:
        return np.rint(((world + 0.5) * self._scale - 0.5) * _ONE).astype(np.int32)

    def _polys(self, local: np.ndarray, x: float, y: float, angle: float) -> np.ndarray:
        """Body-frame polygons [..., 2] at pose (x, y, angle) -> int32 fixed-point pixels."""
        k = self._scale * _ONE
        c, s = k * math.cos(angle), k * math.sin(angle)
        # One affine map (rotation, scale, offset) on all vertices at once: p @ [[c, s], [-s, c]]
        # is R(angle) p for row vectors.
        affine = np.array([[c, s], [-s, c]])
        return np.rint(local @ affine + (self._to_px(x), self._to_px(y))).astype(np.int32)

    def _draw_background(self) -> np.ndarray:
        img = np.full((self.resolution, self.resolution, 3), WHITE, dtype=np.uint8)
        for poly in self._polys(_T_SHAPES, *DECOR_POSE):
            cv2.fillPoly(img, [poly], DECOR_COLOR, cv2.LINE_AA, _SHIFT)
        for (x0, y0), (x1, y1) in WALL_SEGMENTS:
            r = WALL_RADIUS
            rect = _box(min(x0, x1) - r, min(y0, y1) - r, max(x0, x1) + r, max(y0, y1) + r)
            cv2.fillPoly(img, [self._px(np.array(rect))], WALL_COLOR, cv2.LINE_AA, _SHIFT)
        return img

    def _draw(self, state: np.ndarray) -> np.ndarray:
        img = self._background.copy()
        for poly, color in zip(self._polys(_T_DRAW, state[2], state[3], state[4]), _T_DRAW_COLORS):
            cv2.fillPoly(img, [poly], color, cv2.LINE_AA, _SHIFT)
        center = (round(self._to_px(float(state[0]))), round(self._to_px(float(state[1]))))
        for radius, color in self._agent_disks:
            cv2.circle(img, center, radius, color, -1, cv2.LINE_AA, _SHIFT)
        return img

    def _render(self) -> np.ndarray:
        return self._draw(self.get_state())

    def render_goal(self) -> np.ndarray:
        """The T drawn at the goal pose with the agent at the goal agent position."""
        return self._draw(self._goal)
