"""The extension point of the latent planners: receding-horizon MPC on a world model's batched rollout.

Shape letters: B environments, N candidates, H planning horizon (action blocks), D latent dim,
A action-block dim (frameskip x raw action dim) in normalised (z-scored) action space, K elites.

:class:`LatentMPCPlanner` holds everything the planners share; a planner is a subclass that implements
only its optimiser, :meth:`LatentMPCPlanner._optimise`, on a :class:`PlanProblem` (B problems: their
latents, goals, the action box, the planner's generator) and a starting ``[B, H, A]`` mean / std:

.. code-block:: python

    class MyPlanner(LatentMPCPlanner):
        def _optimise(self, problem, mean, std, carry, fresh):
            with torch.inference_mode():
                cand = problem.clamp(mean.unsqueeze(1) + std.unsqueeze(1) * problem.randn(8))  # [B, 8, H, A]
                cost = problem.cost(cand)                                    # [B, 8]: ONE rollout call
            best = cost.argmin(1)
            plan = cand[torch.arange(problem.batch), best]
            return plan, std, cost.min(1).values, carry

The base does the rest, identically for every planner:

* the tensor API :meth:`~LatentMPCPlanner.plan` (B envs per call): input shapes named when wrong, finite
  latents required, a non-finite cost (a NaN rollout) refused instead of returned as a plan, outputs that
  are plain tensors (not inference tensors), the world model in eval mode for the call (modes restored);
* the planner's own seeded ``torch.Generator`` (the global RNG is never touched) and the precision of the
  predictor's blocks (``problem.cost`` passes ``compute_dtype`` to the rollout);
* the action spec: ``problem.clamp`` clips candidates into a ``Bounded`` spec (``clamp_candidates``),
  the executed block is projected into it;
* TorchRL's actor contract (``MPCPlannerBase``): :meth:`~LatentMPCPlanner.planning` (stateless, one
  plan, the first block) and :meth:`~LatentMPCPlanner.forward`, receding-horizon MPC: block ``k`` of the
  current plan goes to ``"action"``, a replan happens after ``replan_every`` blocks or where ``"is_init"``
  is True, warm-started from the unexecuted tail of the previous plan (shifted by ``replan_every``,
  padded with 0); the state lives in the TensorDict (``("planner", "mean" | "std" | "remaining")``,
  declared and reset by :meth:`~LatentMPCPlanner.make_primer`), so the envs of a Collector replan
  independently.

A planner with more state than its plan (iCEM's kept elites) names it in :meth:`carry_specs`; the base
declares it in the primer and the output spec, carries it between steps, hands the replanned rows' values
to ``_optimise`` as ``carry`` (shifted by :meth:`_shift_carry`), with ``fresh`` [B] bool True where there is
no previous plan (first call, ``is_init``), and stores what ``_optimise`` returns.

The world model is any :class:`~aniso_rl.modules.LatentWorldModel` (the planners call its ``encode`` and
``rollout``, nothing else; an object without the protocol's members is a ``TypeError`` in
:meth:`~LatentMPCPlanner.from_world_model` and :class:`LatentWorldModelEnv`). One with a
``prepare_plan(tensordict)`` method is handed the flat rows of every TensorDict plan (all envs, or those
replanning) before their latents are read: :class:`~aniso_rl.planners.simulator.SimulatorRollout` takes
their simulator states from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict import NestedKey, TensorDictBase
from torch import Tensor
from torchrl.data import Bounded, Composite, TensorSpec, Unbounded
from torchrl.envs import TensorDictPrimer
from torchrl.modules.planners import MPCPlannerBase

from .. import keys
from ..envs.model_based import LatentWorldModelEnv
from ..goal_costs import GoalCost
from ..modules.protocol import LatentWorldModel, check_latent_world_model
from ..modules.utils import eval_mode
from ..precision import resolve_precision
from ..validation import as_int, as_real

__all__ = ["LatentMPCPlanner", "PlanProblem"]


@dataclass
class PlanProblem:
    """B planning problems as an optimiser sees them (built by :meth:`LatentMPCPlanner.plan`).

    Attributes:
        embeddings: context latents ``[B, c, D]``. goal: goal latents ``[B, D]``.
        context_actions: ``[B, c - 1, A]`` or None. horizon, action_dim: H and A.
        low, high: the action box ``[A]`` candidates are clipped into, or None (no clipping).
        generator: the planner's generator (on the latents' device).
        model, cost_fn: the world model (:class:`~aniso_rl.modules.LatentWorldModel`) and the goal cost.
            rollout_kwargs: extra rollout arguments
            (``compute_dtype`` at low precision).
    """

    embeddings: Tensor
    goal: Tensor
    context_actions: Tensor | None
    horizon: int
    action_dim: int
    low: Tensor | None
    high: Tensor | None
    generator: torch.Generator
    model: LatentWorldModel
    cost_fn: GoalCost
    rollout_kwargs: dict = field(default_factory=dict)

    @property
    def batch(self) -> int:
        return self.embeddings.shape[0]

    def randn(self, n: int) -> Tensor:
        """Standard normal ``[B, n, H, A]`` from the planner's generator."""
        e = self.embeddings
        return torch.randn((self.batch, n, self.horizon, self.action_dim), generator=self.generator,
                           device=e.device, dtype=e.dtype)

    def clamp(self, candidates: Tensor) -> Tensor:
        """``candidates`` ``[B, N, H, A]`` clipped into the action box (unchanged without one)."""
        if self.low is None:
            return candidates
        return torch.maximum(torch.minimum(candidates, self.high), self.low)

    def cost(self, candidates: Tensor) -> Tensor:
        """Costs ``[B, N]`` of candidates ``[B, N, H, A]``: ONE ``world_model.rollout`` call for all of them."""
        pred = self.model.rollout(self.embeddings, candidates, context_actions=self.context_actions,
                                  **self.rollout_kwargs)
        return self.cost_fn(pred, self.goal)


class LatentMPCPlanner(MPCPlannerBase):
    """Base of the latent MPC planners (see the module docstring): subclasses implement :meth:`_optimise`.

    Args:
        env: the :class:`LatentWorldModelEnv` holding the world model, the cost and the action spec
            (:meth:`from_world_model` builds it).
        planning_horizon: H blocks (5).
        replan_every: blocks executed before replanning, in ``[1, H]`` (default H: the whole plan, as LeWM).
        init_std: initial std of every plan entry (1, normalised action space).
        clamp_candidates: clip candidates into a ``Bounded`` action spec (as TorchRL's planners do).
        seed: seed of the planner's own ``torch.Generator``.
        precision: ``"fp32"``, ``"bf16"`` or ``"auto"`` (:mod:`aniso_rl.precision`): the dtype of the
            predictor's transformer blocks in the rollout.
        pixels_key, goal_pixels_key: float, normalised ``[.., 3, H, W]`` frames, encoded when the latents
            below are absent. embedding_key, goal_embedding_key: latents ``[.., D]`` (default: the env's keys).
        is_init_key, action_key, mean_key, std_key, remaining_key, cost_key: TensorDict keys.

    Inputs (batch ``[*B]``): pixels or latents of the current frame and of the goal, optionally the planner
    state and ``is_init``. Outputs: ``action_key`` ``[*B, A]`` (projected into the action spec), ``mean_key``
    ``[*B, H, A]`` (the plan), ``std_key`` ``[*B, H, A]``, ``remaining_key`` int64 ``[*B, 1]``, ``cost_key``
    ``[*B, 1]`` and the keys of :meth:`carry_specs`. Nothing else is written.

    Example:
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> class Zero(LatentMPCPlanner):  # plans nothing: the plan is its starting mean
        ...     def _optimise(self, problem, mean, std, carry, fresh):
        ...         with torch.inference_mode():
        ...             cost = problem.cost(mean.unsqueeze(1))[:, 0]
        ...         return mean, std, cost, carry
        >>> planner = Zero.from_world_model(LeWorldModel(world_model_config("smoke")).eval(), planning_horizon=3)
        >>> mean, std, cost = planner.plan(torch.randn(2, 32), torch.randn(2, 32))
        >>> mean.shape, bool(mean.eq(0).all()), cost.shape
        (torch.Size([2, 3, 10]), True, torch.Size([2]))
    """

    def __init__(
        self,
        env: LatentWorldModelEnv,
        planning_horizon: int = 5,
        *,
        replan_every: int | None = None,
        init_std: float = 1.0,
        clamp_candidates: bool = True,
        seed: int = 0,
        precision: str = "fp32",
        pixels_key: NestedKey = keys.PIXELS,
        goal_pixels_key: NestedKey = keys.GOAL_PIXELS,
        embedding_key: NestedKey | None = None,
        goal_embedding_key: NestedKey | None = None,
        is_init_key: NestedKey = "is_init",
        action_key: NestedKey = keys.ACTION,
        mean_key: NestedKey = keys.PLANNER_MEAN,
        std_key: NestedKey = keys.PLANNER_STD,
        remaining_key: NestedKey = keys.PLANNER_REMAINING,
        cost_key: NestedKey = keys.PLANNER_COST,
    ):
        if not isinstance(env, LatentWorldModelEnv):
            raise TypeError(f"env must be a LatentWorldModelEnv (see from_world_model), got {type(env).__name__}")
        planning_horizon = as_int("planning_horizon", planning_horizon, low=1)
        seed = as_int("seed", seed)
        replan_every = planning_horizon if replan_every is None else as_int("replan_every", replan_every)
        if not 1 <= replan_every <= planning_horizon:
            raise ValueError(f"replan_every must be in [1, {planning_horizon}], got {replan_every}")
        init_std = as_real("init_std", init_std, low=0.0, low_inclusive=False)  # NaN is refused: `nan <= 0` is False
        resolve_precision(precision)  # validates the name
        self.precision = precision
        super().__init__(env=env, action_key=action_key)
        self.planning_horizon, self.replan_every = int(planning_horizon), int(replan_every)
        self.init_std = float(init_std)
        self.clamp_candidates, self.seed = bool(clamp_candidates), int(seed)
        self.pixels_key, self.goal_pixels_key = pixels_key, goal_pixels_key
        self.embedding_key = env.embedding_key if embedding_key is None else embedding_key
        self.goal_embedding_key = env.goal_embedding_key if goal_embedding_key is None else goal_embedding_key
        self.is_init_key, self.action_key = is_init_key, action_key
        self.mean_key, self.std_key, self.remaining_key, self.cost_key = mean_key, std_key, remaining_key, cost_key
        self._generator: torch.Generator | None = None
        carry = list(self.carry_specs())
        self.in_keys = [pixels_key, goal_pixels_key, self.embedding_key, self.goal_embedding_key,
                        mean_key, std_key, remaining_key, is_init_key, *carry]
        self.out_keys = [action_key, mean_key, std_key, remaining_key, cost_key, *carry]
        # A complete output spec: a Collector then pre-allocates these keys instead of running one
        # (expensive) plan to discover them.
        self.register_spec(safe=False, spec=self._output_spec())

    @classmethod
    def from_world_model(
        cls,
        world_model: LatentWorldModel,
        cost: GoalCost | None = None,
        action_spec: TensorSpec | None = None,
        **kwargs,
    ) -> "LatentMPCPlanner":
        """Build the :class:`LatentWorldModelEnv` (same horizon) and the planner in one go; ``world_model`` is a
        :class:`~aniso_rl.modules.LatentWorldModel` (anything else: ``TypeError`` naming what it lacks)."""
        check_latent_world_model(world_model, f"{cls.__name__}.from_world_model")
        horizon = kwargs.get("planning_horizon", 5)
        env_kwargs = {k: kwargs[k] for k in ("embedding_key", "goal_embedding_key") if kwargs.get(k) is not None}
        env = LatentWorldModelEnv(world_model, cost, planning_horizon=horizon, action_spec=action_spec,
                                  action_key=kwargs.get("action_key", keys.ACTION), **env_kwargs)
        return cls(env, **kwargs)

    # ---- what a subclass implements ------------------------------------------------------------------
    def _optimise(self, problem: PlanProblem, mean: Tensor, std: Tensor, carry: dict[NestedKey, Tensor],
                  fresh: Tensor) -> tuple[Tensor, Tensor, Tensor, dict[NestedKey, Tensor]]:
        """The optimiser: B plans from their starting distribution.

        Args:
            problem: the B problems (:class:`PlanProblem`: ``problem.cost(candidates)`` rolls out and scores).
            mean, std: the starting ``[B, H, A]`` mean (the warm start) and std.
            carry: the planner's extra state of these rows (keys of :meth:`carry_specs`, ``[B, *shape]``).
            fresh: ``[B]`` bool, True where there is no previous plan (``carry`` holds defaults there).

        Returns:
            the plan ``[B, H, A]``, its std ``[B, H, A]``, the best cost ``[B]`` and the new ``carry``.
            The world model is in eval mode; the method picks its own grad mode (``inference_mode`` for
            sampling planners, ``enable_grad`` for gradient ones).
        """
        raise NotImplementedError(f"{type(self).__name__} must implement _optimise")

    def carry_specs(self) -> dict[NestedKey, tuple[int, ...]]:
        """Extra per-env state ``{key: shape}`` carried between steps (float, reset to 0); none by default."""
        return {}

    def _shift_carry(self, carry: dict[NestedKey, Tensor], shift: int) -> dict[NestedKey, Tensor]:
        """The carried state of a replan, ``shift`` blocks after the plan it came with (unchanged by default)."""
        return carry

    # ---- properties ---------------------------------------------------------------------------------
    @property
    def world_model(self) -> LatentWorldModel:
        return self.env.latent_model

    @property
    def cost(self) -> GoalCost:
        return self.env.cost

    @property
    def action_dim(self) -> int:
        return self.env.action_dim

    def _output_spec(self) -> Composite:
        h, a = self.planning_horizon, self.action_dim
        spec = Composite()
        spec[self.action_key] = self.action_spec.clone()
        spec[self.mean_key] = Unbounded((h, a))
        spec[self.std_key] = Unbounded((h, a))
        spec[self.remaining_key] = Unbounded((1,), dtype=torch.int64)
        spec[self.cost_key] = Unbounded((1,))
        for key, shape in self.carry_specs().items():
            spec[key] = Unbounded(shape)
        return spec

    def make_primer(self) -> TensorDictPrimer:
        """A ``TensorDictPrimer`` for the planner state (append it to the env, with an ``InitTracker``).

        It declares the state (plan mean, std, blocks remaining, the :meth:`carry_specs`) in the env's
        specs, so collectors allocate and carry it from one step to the next, and resets it to "no plan"
        (remaining 0, mean 0, std ``init_std``, carry 0) at every reset. The cost is an output, not state
        (a reset replans, and a replan overwrites it): left out of the env's specs, it is declared by the
        planner's own spec. That matters for speed: a torchrl 0.15 ``Collector`` whose env already declares
        every key of the policy's spec runs the policy once at construction to discover its outputs, i.e.
        one whole wasted plan per collector (a tenth of a 50-pair evaluation's planning at the cpu preset).
        """
        h, a = self.planning_horizon, self.action_dim
        specs = Composite()
        specs[self.mean_key] = Unbounded((h, a))
        specs[self.std_key] = Unbounded((h, a))
        specs[self.remaining_key] = Unbounded((1,), dtype=torch.int64)
        defaults = {self.mean_key: 0.0, self.std_key: self.init_std, self.remaining_key: 0}
        for key, shape in self.carry_specs().items():
            specs[key] = Unbounded(shape)
            defaults[key] = 0.0
        return TensorDictPrimer(specs, default_value=defaults, expand_specs=True)

    # ---- randomness ---------------------------------------------------------------------------------
    def generator(self, device: torch.device) -> torch.Generator:
        """The planner's own generator (created on first use on the model's device, seeded with ``seed``)."""
        if self._generator is None or self._generator.device != device:
            self._generator = torch.Generator(device=device)
            self._generator.manual_seed(self.seed)
        return self._generator

    def reset_generator(self, seed: int | None = None) -> None:
        """Reseed the generator (``seed`` defaults to the constructor's)."""
        if seed is not None:
            self.seed = int(seed)
        self._generator = None

    # ---- tensor API -----------------------------------------------------------------------------------
    def plan(
        self,
        embeddings: Tensor,
        goal: Tensor,
        init_mean: Tensor | None = None,
        init_std: Tensor | None = None,
        context_actions: Tensor | None = None,
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Plan for B environments at once (from scratch: no carried state).

        Args:
            embeddings: the current latent ``[B, D]`` (or the last c latents ``[B, c, D]``).
            goal: goal latents ``[B, D]``.
            init_mean, init_std: ``[B, H, A]`` starting distribution (default 0 / ``init_std``).
            context_actions: ``[B, c - 1, A]`` executed blocks between c > 1 context latents.

        Returns:
            ``mean`` ``[B, H, A]`` (the plan), ``std`` ``[B, H, A]`` and the best cost ``[B]`` (see the
            subclass). Plain tensors (not inference tensors), on the model's device.
        """
        mean, std, best, _ = self._plan(embeddings, goal, init_mean, init_std, context_actions)
        return mean, std, best

    def _plan(self, embeddings, goal, init_mean=None, init_std=None, context_actions=None, carry=None, fresh=None):
        name = type(self).__name__
        _check_plan_shapes(embeddings, goal, init_mean, init_std, context_actions, self.planning_horizon,
                           self.action_dim)
        if embeddings.ndim == 2:
            embeddings = embeddings.unsqueeze(1)
        # One host sync per plan (not per iteration): NaN frames would yield plausible-looking actions.
        if not bool(torch.isfinite(embeddings).all() & torch.isfinite(goal).all()):
            raise ValueError(f"{name}: the current or goal latent is NaN / inf (non-finite pixels, or a "
                             "model with non-finite weights): refusing to plan from it")
        b, h, a = embeddings.shape[0], self.planning_horizon, self.action_dim
        device, dtype = embeddings.device, embeddings.dtype
        mean = embeddings.new_zeros(b, h, a) if init_mean is None else init_mean.to(device, dtype)
        std = torch.full_like(mean, self.init_std) if init_std is None else init_std.to(device, dtype)
        if carry is None:
            carry = {k: embeddings.new_zeros(b, *s) for k, s in self.carry_specs().items()}
        if fresh is None:
            fresh = torch.ones(b, dtype=torch.bool, device=device)
        low = high = None
        if self.clamp_candidates and isinstance(self.action_spec, Bounded):
            low = self.action_spec.space.low.to(device, dtype)
            high = self.action_spec.space.high.to(device, dtype)
        compute = resolve_precision(self.precision, device)
        # only a low-precision rollout passes the argument: any module with rollout(z, u) can be planned on
        extra = {} if compute == torch.float32 else {"compute_dtype": compute}
        problem = PlanProblem(embeddings, goal, context_actions, h, a, low, high, self.generator(device),
                              self.world_model, self.cost, extra)
        with eval_mode(self.world_model):  # BatchNorm projectors on running statistics
            mean, std, best, carry = self._optimise(problem, mean, std, carry, fresh)
        # The second host sync per plan: finite latents can still roll out to NaN (a NaN weight in the
        # predictor, an overflow), and topk ranks NaN costs as if they were numbers: finite-looking actions.
        finite = torch.isfinite(best) & torch.isfinite(mean).flatten(1).all(1)
        if not bool(finite.all()):
            bad = (~finite).nonzero().flatten().tolist()
            raise ValueError(f"{name}: the planning cost is NaN / inf for env(s) {bad[:10]} of {b} (the "
                             "world model's rollout is non-finite: non-finite weights, or an overflow): refusing to "
                             "return a plan")
        # Leave inference mode behind: callers may update these in place (collectors do).
        return mean.clone(), std.clone(), best.clone(), {k: v.clone() for k, v in carry.items()}

    # ---- TensorDict API -----------------------------------------------------------------------------
    def _latents(self, td: TensorDictBase) -> tuple[Tensor, Tensor]:
        """Current and goal latents ``[M, D]`` of a flat TensorDict (encoded from pixels if needed)."""
        model = self.world_model
        prepare = getattr(model, "prepare_plan", None)
        if callable(prepare):  # a model that needs more of the rows than their latents (SimulatorRollout: states)
            prepare(td)
        z = td.get(self.embedding_key, None)
        g = td.get(self.goal_embedding_key, None)
        with eval_mode(self.world_model), torch.inference_mode():
            if z is None:
                z = model.encode(_required(td, self.pixels_key, "frame", type(self).__name__))
            if g is None:
                g = model.encode(_required(td, self.goal_pixels_key, "goal", type(self).__name__))
        return z, g

    def planning(self, tensordict: TensorDictBase) -> Tensor:
        """One MPC step (TorchRL's contract): plan from scratch, return the first block ``[*B, A]``.

        Stateless: reads only the current frame and goal, ignores and does not write the planner state.
        """
        flat = tensordict.reshape(-1)
        z, g = self._latents(flat)
        mean, _, _ = self.plan(z, g)
        return mean[:, 0].reshape(*tensordict.batch_size, self.action_dim)

    def forward(self, tensordict: TensorDictBase, tensordict_out: TensorDictBase | None = None, **kwargs):
        """Receding-horizon actor step: replan where needed, write the next block and the plan state."""
        if "params" in kwargs or "vmap" in kwargs:
            raise ValueError(f"{type(self).__name__} does not support functional calls")
        batch = tensordict.batch_size
        flat = tensordict.reshape(-1)
        m, h, a, r = flat.shape[0], self.planning_horizon, self.action_dim, self.replan_every
        device = self.env.device
        mean = flat.get(self.mean_key, None)
        has_state = mean is not None
        if not has_state:
            mean = torch.zeros(m, h, a, device=device)
        std = flat.get(self.std_key, None)
        std = torch.full((m, h, a), self.init_std, device=device) if std is None else std
        remaining = flat.get(self.remaining_key, None)
        remaining = torch.zeros(m, 1, dtype=torch.int64, device=device) if remaining is None else remaining
        last_cost = flat.get(self.cost_key, None)
        last_cost = torch.zeros(m, 1, device=device) if last_cost is None else last_cost
        carry = {}
        for key, shape in self.carry_specs().items():
            value = flat.get(key, None)
            carry[key] = torch.zeros(m, *shape, device=device) if value is None else value
        is_init = flat.get(self.is_init_key, None)
        is_init = torch.full((m, 1), not has_state, device=device) if is_init is None else is_init.reshape(m, 1)
        need = (is_init | (remaining <= 0)).view(-1)
        if bool(need.any()):  # one host sync per env step, outside the optimiser
            rows = None if bool(need.all()) else need.nonzero().squeeze(-1)
            sub = flat if rows is None else flat[rows]
            sel = (lambda t: t) if rows is None else (lambda t: t.index_select(0, rows))
            # Warm start: the unexecuted tail of the previous plan, shifted by r blocks, padded with 0.
            warm = torch.cat([sel(mean)[:, r:], mean.new_zeros(sub.shape[0], r, a)], dim=1)
            fresh = sel(is_init).view(-1)
            if not has_state:
                fresh = torch.ones_like(fresh)
            warm = torch.where(fresh.view(-1, 1, 1), torch.zeros_like(warm), warm)
            sub_carry = self._shift_carry({k: sel(v) for k, v in carry.items()}, r)
            z, g = self._latents(sub)
            if carry:
                new_mean, new_std, best, new_carry = self._plan(z, g, init_mean=warm, carry=sub_carry, fresh=fresh)
            else:  # the plain tensor API (the planners' tests patch it to see the warm starts)
                (new_mean, new_std, best), new_carry = self.plan(z, g, init_mean=warm), {}
            fresh_remaining = torch.full_like(remaining, r)
            if rows is None:
                mean, std, remaining, last_cost = new_mean, new_std, fresh_remaining, best.unsqueeze(-1)
                carry = new_carry
            else:
                mean = mean.index_copy(0, rows, new_mean)
                std = std.index_copy(0, rows, new_std)
                remaining = torch.where(need.view(-1, 1), fresh_remaining, remaining)
                last_cost = last_cost.index_copy(0, rows, best.unsqueeze(-1).to(last_cost.dtype))
                carry = {k: carry[k].index_copy(0, rows, new_carry[k].to(carry[k].dtype)) for k in carry}
        executed = (r - remaining).clamp(0, h - 1)  # index of the block to execute now [M, 1]
        action = mean.gather(1, executed[:, :, None].expand(m, 1, a)).squeeze(1)
        action = self.action_spec.project(action)
        out = tensordict if tensordict_out is None else tensordict_out
        out.set(self.action_key, action.reshape(*batch, a))
        out.set(self.mean_key, mean.reshape(*batch, h, a))
        out.set(self.std_key, std.reshape(*batch, h, a))
        out.set(self.remaining_key, (remaining - 1).reshape(*batch, 1))
        out.set(self.cost_key, last_cost.reshape(*batch, 1))
        for key, value in carry.items():
            out.set(key, value.reshape(*batch, *value.shape[1:]))
        return out


def _required(td: TensorDictBase, key: NestedKey, what: str, planner: str = "LatentMPCPlanner") -> Tensor:
    value = td.get(key, None)
    if value is None:
        raise KeyError(f"{planner} needs the {what} latent or its pixels under {key!r}; "
                       f"found keys {list(td.keys(True, True))}")
    if value.dtype == torch.uint8:
        raise TypeError(f"{key!r} holds uint8 frames: convert them with aniso_rl.envs.transforms.ModelPixels "
                        "(float, normalised [.., 3, H, W]) before planning")
    return value


def _check_plan_shapes(embeddings: Tensor, goal: Tensor, init_mean, init_std, context_actions, horizon: int,
                       action_dim: int) -> None:
    """``plan``'s input shapes, refused with a message naming them (a wrong goal shape raised raw index errors)."""
    if not isinstance(embeddings, Tensor) or embeddings.ndim not in (2, 3):
        raise ValueError(f"embeddings must be [B, D] or [B, c, D], got {_shape(embeddings)}")
    b, d = embeddings.shape[0], embeddings.shape[-1]
    if not isinstance(goal, Tensor) or tuple(goal.shape) != (b, d):
        raise ValueError(f"goal must be [B, D] = [{b}, {d}] like the embeddings {tuple(embeddings.shape)}, got "
                         f"{_shape(goal)}")
    for name, value in (("init_mean", init_mean), ("init_std", init_std)):
        if value is not None and tuple(value.shape) != (b, horizon, action_dim):
            raise ValueError(f"{name} must be [B, H, A] = [{b}, {horizon}, {action_dim}], got {_shape(value)}")
    c = embeddings.shape[1] if embeddings.ndim == 3 else 1
    if context_actions is not None and tuple(context_actions.shape) != (b, c - 1, action_dim):
        raise ValueError(f"context_actions must be [B, c - 1, A] = [{b}, {c - 1}, {action_dim}] for {c} context "
                         f"latents, got {_shape(context_actions)}")


def _shape(x) -> str:
    return str(tuple(x.shape)) if isinstance(x, Tensor) else type(x).__name__
