"""Planning on the true simulator: a world-model stand-in whose rollout executes the candidates in the env.

Shape letters: B environments, N candidates, H planning horizon (action blocks), A action-block dim
(F frameskip x R raw action dim, normalised), S full simulator state, G goal-state dim, D latent dim.

:class:`SimulatorRollout` has the interface the planners' cost path uses (:meth:`PlanProblem.cost
<aniso_rl.planners.mpc.PlanProblem.cost>` calls ``model.rollout(embeddings, candidates, ...)`` and then
``cost_fn(predicted, goal)``), so any :class:`~aniso_rl.planners.mpc.LatentMPCPlanner` searches on the
simulator unchanged: ``LatentCEMPlanner.from_world_model(SimulatorRollout(...), cost=...)``. Each of the
B rows holds its start state (``set_start``, or the planner's TensorDict through :meth:`prepare_plan`);
each candidate is run from it: ``set_state(start)``, then its H blocks de-normalised with the dataset's
statistics and expanded to F raw actions each (:func:`~aniso_rl.envs.transforms.denormalize_blocks`,
exactly what :class:`~aniso_rl.envs.transforms.ActionBlockExpander` executes), H x F raw ``step`` calls.
The end state is then scored one of two ways (``mode``):

* ``"outcome"``: the env's own normalised goal distance of the end state to the row's success target
  (``compute_outcome(goal_state_from_state(end), goal_state)``: 1 = the success boundary, lower is
  better), returned as ``[B, N, 1, 1]`` for :class:`SimulatorOutcomeCost`: search + horizon + protocol
  with a perfect model and a perfect cost;
* ``"latent"``: the end frame (``render``) encoded by the world model
  (:func:`~aniso_rl.envs.pixels.to_model_pixels` at the model's image size, then ``encode``), returned as
  the predicted latent ``[B, N, 1, D]`` for the planner's latent goal cost (``TerminalGoalCost``: the
  squared distance to the goal latent): a perfect model, the learned cost geometry.

Both score the end state only (LeWM's terminal cost), not the raw steps on the way.

Cost of one candidate: H x F env steps plus one ``set_state`` (and one render in ``"latent"`` mode); the
candidates run one after another in one env copy per ``SimulatorRollout`` (the env is deterministic, and
each candidate starts with ``set_state``, so one copy serves all rows). Measured on a 2-core AMD EPYC (Zen 3, AVX2)
(64 px, one env, best of runs): TwoRoom 130 us per step (it draws its frame at every step) and 80 us
per ``set_state``, i.e. ~3.4 ms per candidate at H = 5, F = 5; PushT 180 us per step, 320 us per
``set_state`` (~4.8 ms per candidate); Reacher / Cube (built with ``pixels=False``: only the end frame
is drawn) 220 / 520 us per step. The ``"cpu"`` CEM budget (300 candidates x 10 iterations) is 3000
candidates per plan, ~10 s per plan on TwoRoom: reduce it on the slow envs.

A search plans from the planning env's ``"state"`` observation, the env's full state: a copy restored
with ``set_state(get_state())`` and stepped with the same 25 raw actions ends bit-identical to the
original on TwoRoom, Reacher and Cube (one random trajectory each), and on PushT while the agent is away
from the block; in contact PushT's ``set_state`` rebuilds the pymunk space (its contacts settle again),
and the copy drifts by 0.03 - 0.07 world px over 25 raw steps of sustained pushing (5 pushes measured;
the success boundary is 20 px). The search's model of PushT is that close to exact, not exact.

Example:
    >>> from aniso_rl.modules import LeWorldModel, world_model_config
    >>> from aniso_rl.planners import LatentCEMPlanner
    >>> model = LeWorldModel(world_model_config("smoke", image_size=32)).eval()
    >>> sim = SimulatorRollout(model, "tworoom", resolution=32, mode="outcome")
    >>> start = torch.tensor([[50.0, 50.0, 0.0, 0.0]], dtype=torch.float64)  # agent xy, target xy
    >>> sim.set_start(start, goal_state=torch.tensor([[60.0, 50.0]], dtype=torch.float64))
    >>> planner = LatentCEMPlanner.from_world_model(sim, SimulatorOutcomeCost(), num_candidates=16, top_k=4,
    ...                                             optim_steps=2, planning_horizon=2, seed=0)
    >>> mean, std, cost = planner.plan(torch.zeros(1, model.latent_dim), torch.zeros(1, model.latent_dim))
    >>> mean.shape, bool(cost[0] < 0.5)  # 10 px to go, 16 px is the boundary: the search gets close
    (torch.Size([1, 2, 10]), True)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from tensordict import NestedKey, TensorDictBase
from torch import Tensor, nn

from aniso_envs.spec import ENV_SPECS

from .. import keys
from ..envs.factory import resolve_env_id, short_env_name
from ..envs.pixels import to_model_pixels
from ..envs.transforms import denormalize_blocks
from ..goal_costs import GoalCost
from ..modules.protocol import LatentWorldModel, check_latent_world_model
from ..validation import as_int

__all__ = ["SimulatorRollout", "SimulatorOutcomeCost", "SIMULATOR_MODES"]

SIMULATOR_MODES = ("outcome", "latent")
# MuJoCo envs draw their "pixels" observation at every step unless built with pixels=False (Reacher 960
# vs 220 us per step); the end frame comes from render() either way. TwoRoom / PushT take no such option
# (EnvSpec.pixels_option).
_NO_PIXELS_OPTION = tuple(name for name, spec in ENV_SPECS.items() if not spec.pixels_option)


class SimulatorOutcomeCost(GoalCost):
    """The cost of a :class:`SimulatorRollout` in ``"outcome"`` mode: its reported end outcome ``[B, N]``.

    ``predicted`` ``[B, N, H', 1]`` holds the env's normalised goal distance; the goal latent is not used
    (the rollout already scored each candidate against its row's success target).

    Example:
        >>> SimulatorOutcomeCost()(torch.tensor([[[[0.5]], [[2.0]]]]), torch.zeros(1, 32)).tolist()
        [[0.5, 2.0]]
    """

    def step_weights(self, step: Tensor, horizon: int) -> Tensor:
        return (step == horizon - 1).float()

    def forward(self, predicted: Tensor, goal: Tensor) -> Tensor:
        if predicted.shape[-1] != 1:
            raise ValueError(f"SimulatorOutcomeCost scores a SimulatorRollout in 'outcome' mode ([B, N, H', 1]), got "
                             f"{tuple(predicted.shape)}: a latent rollout needs a latent cost (TerminalGoalCost)")
        return predicted[..., -1, 0]


class SimulatorRollout(nn.Module):
    """A :class:`~aniso_rl.modules.LatentWorldModel` whose ``rollout`` runs the candidates in the simulator.

    Args:
        world_model: the :class:`~aniso_rl.modules.LatentWorldModel` whose encoder embeds the frames
            (``encode``; its ``latent_dim``, ``history``, ``action_dim`` and ``image_size`` are this module's).
        env_name: the env (short name or gymnasium id).
        resolution: the render size of the env copy (the dataset's); frames are resized to the model's
            ``image_size`` as the planning env's :class:`~aniso_rl.envs.transforms.ModelPixels` does.
        action_mean, action_std: dataset statistics per raw dim ``[R]`` or per block dim ``[A]`` (default
            0 / 1).
        frameskip: F raw steps per block (A = F x R).
        mode: ``"outcome"`` (the env's goal distance, for :class:`SimulatorOutcomeCost`) or ``"latent"``
            (the encoded end frame, for a latent goal cost).
        state_key, goal_state_key: where :meth:`prepare_plan` reads the rows' full states ``[M, S]`` and
            success targets ``[M, G]`` (the planning env's ``"state"`` and injected ``"goal_state"``).
        env_kwargs: more constructor options of the env copy.

    ``rollout(embeddings [B, c, D], actions [B, N, H, A], context_actions=None) -> [B, N, 1, 1 | D]``
    (the latents and context are ignored: the start is the row's simulator state). Without candidates
    dim (``[B, H, A]``) it returns ``[B, 1, 1 | D]``.
    """

    def __init__(
        self,
        world_model: LatentWorldModel,
        env_name: str,
        *,
        resolution: int,
        action_mean: Tensor | Sequence[float] | None = None,
        action_std: Tensor | Sequence[float] | None = None,
        frameskip: int = 5,
        mode: str = "outcome",
        state_key: NestedKey = keys.STATE,
        goal_state_key: NestedKey = keys.GOAL_STATE,
        env_kwargs: dict | None = None,
    ):
        super().__init__()
        import gymnasium as gym

        import aniso_envs  # noqa: F401  (registers the ids)

        check_latent_world_model(world_model, "SimulatorRollout")
        if mode not in SIMULATOR_MODES:
            raise ValueError(f"mode must be one of {SIMULATOR_MODES}, got {mode!r}")
        self.world_model = world_model
        self.env_name, self.mode = env_name, mode
        self.resolution = as_int("resolution", resolution, low=16)
        self.frameskip = as_int("frameskip", frameskip, low=1)
        action_dim = int(world_model.action_dim)
        if action_dim % self.frameskip:
            raise ValueError(f"the model's action block ({action_dim}) is not a multiple of frameskip {self.frameskip}")
        raw = action_dim // self.frameskip
        self.register_buffer("action_mean", _stat(action_mean, raw, action_dim, 0.0), persistent=False)
        self.register_buffer("action_std", _stat(action_std, raw, action_dim, 1.0), persistent=False)
        if bool((self.action_std <= 0).any()):
            raise ValueError("action_std must be positive")
        self.state_key, self.goal_state_key = state_key, goal_state_key
        kwargs = dict(env_kwargs or {})
        if short_env_name(resolve_env_id(env_name)) not in _NO_PIXELS_OPTION:
            kwargs.setdefault("pixels", False)
        # unwrapped: no TimeLimit (a candidate is H x F steps whatever the episode's step count) and no
        # order enforcement; the env itself is what the planning env steps.
        self.env = gym.make(resolve_env_id(env_name), resolution=self.resolution, **kwargs).unwrapped
        if self.env.action_space.shape != (raw,):
            raise ValueError(f"{env_name} takes raw actions of shape {self.env.action_space.shape}, the model's "
                             f"blocks hold {self.frameskip} x {raw}")
        self._start: np.ndarray | None = None  # [B, S] float64
        self._goal: np.ndarray | None = None   # [B, G] float64
        self.env_steps = 0  # raw steps run so far (the search's simulator cost)

    # ---- the world model's attributes the planners read (the LatentWorldModel protocol) -----------------
    @property
    def latent_dim(self) -> int:
        return int(self.world_model.latent_dim)

    @property
    def history(self) -> int:
        return int(self.world_model.history)

    @property
    def action_dim(self) -> int:
        return int(self.world_model.action_dim)

    @property
    def image_size(self) -> int:
        return int(self.world_model.image_size)

    def encode(self, pixels: Tensor) -> Tensor:
        """The world model's encoder (the planner encodes the current frame and the goal with it)."""
        return self.world_model.encode(pixels)

    # ---- start states ---------------------------------------------------------------------------------
    def set_start(self, state: Tensor | np.ndarray, goal_state: Tensor | np.ndarray | None = None) -> None:
        """The B rows' full simulator states ``[B, S]`` and (``"outcome"`` mode) success targets ``[B, G]``."""
        s = np.asarray(_numpy(state), dtype=np.float64)
        if s.ndim != 2:
            raise ValueError(f"state must be [B, S], got {s.shape}")
        g = None
        if goal_state is not None:
            g = np.asarray(_numpy(goal_state), dtype=np.float64)
            if g.ndim != 2 or g.shape[0] != s.shape[0]:
                raise ValueError(f"goal_state must be [B, G] with B = {s.shape[0]}, got {g.shape}")
        elif self.mode == "outcome":
            raise ValueError("'outcome' mode scores against each row's success target: pass goal_state [B, G]")
        self._start, self._goal = s, g

    def prepare_plan(self, tensordict: TensorDictBase) -> None:
        """Read the start states (and targets) of the flat rows a planner is about to plan for.

        :meth:`LatentMPCPlanner._latents <aniso_rl.planners.mpc.LatentMPCPlanner>` calls it with exactly
        those rows (all envs, or the ones replanning), before the plan.
        """
        state = tensordict.get(self.state_key, None)
        if state is None:
            raise KeyError(f"SimulatorRollout needs the full simulator state under {self.state_key!r} (the planning "
                           f"env's observation); found keys {list(tensordict.keys(True, True))}")
        goal = tensordict.get(self.goal_state_key, None)
        self.set_start(state.reshape(-1, state.shape[-1]), None if goal is None else goal.reshape(-1, goal.shape[-1]))

    # ---- the rollout ----------------------------------------------------------------------------------
    def raw_actions(self, blocks: Tensor) -> np.ndarray:
        """Normalised blocks ``[.., H, A]`` -> raw actions float64 ``[.., H * F, R]`` (what the env steps)."""
        raw = denormalize_blocks(blocks.detach().float().cpu(), self.action_mean, self.action_std, self.frameskip)
        return raw.flatten(-3, -2).double().numpy()

    def run(self, start: np.ndarray, raw_actions: np.ndarray) -> np.ndarray:
        """Restore ``start`` [S], step ``raw_actions`` [T, R]; returns the end state [S] (the env stays there)."""
        env = self.env
        env.set_state(start)
        for a in raw_actions:
            env.step(a)
        self.env_steps += len(raw_actions)
        return env.get_state()

    def rollout(self, embeddings: Tensor, actions: Tensor, context_actions: Tensor | None = None,
                **kwargs) -> Tensor:
        """Run every candidate from its row's start state: ``[B, N, H, A]`` -> ``[B, N, 1, 1 | D]``.

        ``embeddings`` gives only the batch size, device and dtype (``context_actions`` and ``kwargs``,
        e.g. ``compute_dtype``, do not apply to a simulator).
        """
        if self._start is None:
            raise RuntimeError("SimulatorRollout: no start states (set_start, or plan through a planner's "
                               "TensorDict API with the env's 'state')")
        if actions.requires_grad:
            raise TypeError("SimulatorRollout is not differentiable (the env steps numpy actions): plan on it with a "
                            "sampling planner (LatentCEMPlanner, LatentICEMPlanner, LatentMPPIPlanner), "
                            "not a gradient one")
        squeeze = actions.ndim == 3
        cand = actions.unsqueeze(1) if squeeze else actions
        if cand.ndim != 4:
            raise ValueError(f"actions must be [B, N, H, A] or [B, H, A], got {tuple(actions.shape)}")
        b, n = cand.shape[:2]
        if b != self._start.shape[0]:
            raise ValueError(f"{b} rows of candidates for {self._start.shape[0]} start states")
        raw = self.raw_actions(cand)  # [B, N, H * F, R]
        env = self.env
        if self.mode == "outcome":
            out = np.empty((b, n), dtype=np.float64)
            for i in range(b):
                for j in range(n):
                    end = self.run(self._start[i], raw[i, j])
                    out[i, j] = float(env.compute_outcome(env.goal_state_from_state(end), self._goal[i]))
            pred = torch.as_tensor(out).view(b, n, 1, 1)
        else:
            frames = np.empty((b, n, self.resolution, self.resolution, 3), dtype=np.uint8)
            for i in range(b):
                for j in range(n):
                    self.run(self._start[i], raw[i, j])
                    frames[i, j] = env.render()
            pred = self.encode_frames(torch.from_numpy(frames).to(embeddings.device)).unsqueeze(2)
        pred = pred.to(device=embeddings.device, dtype=embeddings.dtype)
        return pred[:, 0] if squeeze else pred

    def encode_frames(self, frames: Tensor) -> Tensor:
        """uint8 frames ``[..., H, W, 3]`` -> latents ``[..., D]`` (the planning env's pixel path, then ``encode``)."""
        lead = frames.shape[:-3]
        x = to_model_pixels(frames.reshape(-1, *frames.shape[-3:]), size=self.image_size)
        with torch.inference_mode():
            z = self.world_model.encode(x)
        return z.reshape(*lead, z.shape[-1])

    def close(self) -> None:
        self.env.close()


def _numpy(x) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, Tensor) else np.asarray(x)


def _stat(stat, raw: int, block: int, fill: float) -> Tensor:
    if stat is None:
        return torch.full((raw,), fill)
    t = torch.as_tensor(stat, dtype=torch.float32).flatten()
    if t.numel() not in (raw, block):
        raise ValueError(f"action statistics must have {raw} or {block} entries, got {t.numel()}")
    return t.clone()
