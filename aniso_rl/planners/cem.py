"""LeWM's latent CEM planner as a TorchRL MPC planner (usable as the policy of ``env.rollout`` / a Collector).

Shape letters: B environments, N candidates, H planning horizon (action blocks), D latent dim,
A action-block dim (frameskip x raw action dim) in normalised (z-scored) action space, K elites.

Per plan (LeWM / docs/lewm.md "Training and planning"): encode the current frame and the goal
image, start from mean 0 / std 1 over the ``[H, A]`` plan, and for ``optim_steps`` iterations sample N
plans, keep the current mean as candidate 0, roll all ``B x N`` candidates out with ONE
``world_model.rollout`` call (KV cache, shared context computed once per env), score them with the cost
module (default ``||z_hat_H - z_g||^2``), and refit mean / std to the K best. The plan is the final mean.

As an actor (:meth:`LatentCEMPlanner.forward`) it is receding-horizon MPC over env steps that each take
one block (see :class:`~aniso_rl.envs.transforms.ActionBlockExpander`): it writes block ``k`` of the
current plan into ``"action"`` and replans only after ``replan_every`` blocks (default all H, as
LeWM: 2 plans per 50-step episode) or where ``"is_init"`` is True. The plan and its state live in the
TensorDict (``("planner", "mean")`` = the plan ``[H, A]``, ``("planner", "std")``,
``("planner", "remaining")`` blocks left before replanning, ``("planner", "cost")``), carried between
steps by :meth:`LatentCEMPlanner.make_primer`, so several envs of a Collector plan and replan
independently. A replan warm-starts from the unexecuted tail of the previous plan (shifted, padded with
0; nothing is left of it with the default ``replan_every = H``).

The budgets of the presets (``planning_horizon``, ``optim_steps``, ``num_candidates``, ``top_k``,
``replan_every``) are named in :mod:`aniso_rl.planners.budgets` (``CEM_BUDGETS["paper"]``, ``"cpu"``,
``"smoke"``, and the per-env tuned ones, the same numbers as the recipes' yaml):
``LatentCEMPlanner(env, **CEM_BUDGETS["paper"].as_kwargs())``.

A train-mode world model is planned with in eval mode (BatchNorm on running statistics) and left in the
mode it was in, here and in :class:`~aniso_rl.envs.model_based.LatentWorldModelEnv`'s steps. A planner that
a ``Collector`` ran stays picklable (the env drops the collector's weakref from its pickled state).
"""

from __future__ import annotations

import torch
from tensordict import NestedKey, TensorDictBase
from torch import Tensor, nn
from torchrl.data import Bounded, Composite, TensorSpec, Unbounded
from torchrl.envs import TensorDictPrimer
from torchrl.modules.planners import MPCPlannerBase

from .. import keys
from ..envs.model_based import LatentWorldModelEnv, eval_mode
from ..precision import resolve_precision
from ..validation import as_int, as_real
from .costs import GoalCost

__all__ = ["LatentCEMPlanner"]


class LatentCEMPlanner(MPCPlannerBase):
    """Latent CEM MPC planner (LeWM) with TorchRL's ``MPCPlannerBase`` contract.

    Args:
        env: the :class:`LatentWorldModelEnv` holding the world model, the cost and the action spec (the
            same object TorchRL's ``CEMPlanner`` would plan on; build both from one env to compare them).
            :meth:`from_world_model` builds it for you.
        planning_horizon: H blocks (5). optim_steps: CEM iterations (30). num_candidates: N (300).
        top_k: K elites (30).
        replan_every: blocks executed before replanning, in ``[1, H]`` (default H: the whole plan, as LeWM).
        init_std: initial std of every plan entry (1, normalised action space).
        keep_mean: evaluate the current mean as candidate 0 of every iteration (LeWM: True).
        clamp_candidates: clip sampled plans into a ``Bounded`` action spec (as TorchRL's planners do).
        seed: seed of the planner's own ``torch.Generator`` (the global RNG is never touched).
        precision: ``"fp32"``, ``"bf16"`` or ``"auto"`` (:mod:`aniso_rl.precision`): the dtype of the
            predictor's transformer blocks in the rollout. Candidates, elites, the final LayerNorm,
            ``pred_proj`` and the cost stay fp32 in every mode.
        pixels_key, goal_pixels_key: float, normalised ``[.., 3, H, W]`` frames (see
            :class:`~aniso_rl.envs.transforms.ModelPixels`), encoded when the latents below are absent.
        embedding_key, goal_embedding_key: latents ``[.., D]`` used instead of pixels when present
            (default: the env's keys).
        is_init_key, action_key, mean_key, std_key, remaining_key, cost_key: TensorDict keys.

    Inputs (batch ``[*B]``, any number of dims): pixels or latents of the current frame and of the goal,
    optionally the planner state and ``is_init``. Outputs: ``action_key`` ``[*B, A]`` (the block to execute,
    projected into the action spec), ``mean_key`` ``[*B, H, A]`` (the whole plan), ``std_key``
    ``[*B, H, A]``, ``remaining_key`` int64 ``[*B, 1]``, ``cost_key`` ``[*B, 1]``. Nothing else is written.

    Example:
        >>> from tensordict import TensorDict
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> from aniso_rl.planners import CEM_BUDGETS
        >>> model = LeWorldModel(world_model_config("smoke")).eval()
        >>> planner = LatentCEMPlanner.from_world_model(
        ...     model, planning_horizon=5, optim_steps=2, num_candidates=16, top_k=4, seed=0)
        >>> td = TensorDict({"pixels": torch.randn(2, 3, 32, 32), ("goal", "pixels"): torch.randn(2, 3, 32, 32)}, [2])
        >>> out = planner(td)
        >>> out["action"].shape, out["planner", "mean"].shape, out["planner", "remaining"].tolist()
        (torch.Size([2, 10]), torch.Size([2, 5, 10]), [[4], [4]])

        A preset's budget by name (the smoke preset's: 16 candidates, 4 elites, 2 iterations):

        >>> planner = LatentCEMPlanner(planner.env, **CEM_BUDGETS["smoke"].as_kwargs(), seed=0)
        >>> planner.num_candidates, planner.optim_steps, planner.replan_every
        (16, 2, 5)
    """

    def __init__(
        self,
        env: LatentWorldModelEnv,
        planning_horizon: int = 5,
        optim_steps: int = 30,
        num_candidates: int = 300,
        top_k: int = 30,
        *,
        replan_every: int | None = None,
        init_std: float = 1.0,
        keep_mean: bool = True,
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
        # integers only: planning_horizon=2.5 or num_candidates=2.5 used to be truncated without a word
        planning_horizon = as_int("planning_horizon", planning_horizon, low=1)
        optim_steps = as_int("optim_steps", optim_steps, low=1)
        num_candidates = as_int("num_candidates", num_candidates, low=2)
        top_k = as_int("top_k", top_k)
        seed = as_int("seed", seed)
        replan_every = planning_horizon if replan_every is None else as_int("replan_every", replan_every)
        if not 2 <= top_k <= num_candidates:
            raise ValueError(f"need 2 <= top_k <= num_candidates (the std of 1 elite is undefined), got "
                             f"top_k={top_k}, num_candidates={num_candidates}")
        if not 1 <= replan_every <= planning_horizon:
            raise ValueError(f"replan_every must be in [1, {planning_horizon}], got {replan_every}")
        init_std = as_real("init_std", init_std, low=0.0, low_inclusive=False)  # nan passed `<= 0` before
        resolve_precision(precision)  # validates the name
        self.precision = precision
        super().__init__(env=env, action_key=action_key)
        self.planning_horizon, self.optim_steps = int(planning_horizon), int(optim_steps)
        self.num_candidates, self.top_k = int(num_candidates), int(top_k)
        self.replan_every, self.init_std = int(replan_every), float(init_std)
        self.keep_mean, self.clamp_candidates, self.seed = bool(keep_mean), bool(clamp_candidates), int(seed)
        self.pixels_key, self.goal_pixels_key = pixels_key, goal_pixels_key
        self.embedding_key = env.embedding_key if embedding_key is None else embedding_key
        self.goal_embedding_key = env.goal_embedding_key if goal_embedding_key is None else goal_embedding_key
        self.is_init_key, self.action_key = is_init_key, action_key
        self.mean_key, self.std_key, self.remaining_key, self.cost_key = mean_key, std_key, remaining_key, cost_key
        self._generator: torch.Generator | None = None
        self.in_keys = [pixels_key, goal_pixels_key, self.embedding_key, self.goal_embedding_key,
                        mean_key, std_key, remaining_key, is_init_key]
        self.out_keys = [action_key, mean_key, std_key, remaining_key, cost_key]
        # A complete output spec: a Collector then pre-allocates these keys instead of running one
        # (expensive) plan to discover them.
        self.register_spec(safe=False, spec=self._output_spec())

    @classmethod
    def from_world_model(
        cls,
        world_model: nn.Module,
        cost: GoalCost | None = None,
        action_spec: TensorSpec | None = None,
        **kwargs,
    ) -> "LatentCEMPlanner":
        """Build the :class:`LatentWorldModelEnv` (same horizon) and the planner in one go."""
        horizon = kwargs.get("planning_horizon", 5)
        env_kwargs = {k: kwargs[k] for k in ("embedding_key", "goal_embedding_key") if kwargs.get(k) is not None}
        env = LatentWorldModelEnv(world_model, cost, planning_horizon=horizon, action_spec=action_spec,
                                  action_key=kwargs.get("action_key", keys.ACTION), **env_kwargs)
        return cls(env, **kwargs)

    # ---- properties ---------------------------------------------------------------------------------
    @property
    def world_model(self) -> nn.Module:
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
        return spec

    def make_primer(self) -> TensorDictPrimer:
        """A ``TensorDictPrimer`` for the planner state (append it to the env, with an ``InitTracker``).

        It declares the state (plan mean, std, blocks remaining) in the env's specs, so collectors
        allocate and carry it from one step to the next, and resets it to "no plan" (remaining 0, mean 0,
        std ``init_std``) at every reset. The cost is an output, not state (a reset replans, and a
        replan overwrites it): left out of the env's specs, it is declared by the planner's own spec.
        That matters for speed: a torchrl 0.15 ``Collector`` whose env already declares every key of
        the policy's spec runs the policy once at construction to discover its outputs, i.e. one whole
        wasted plan per collector (a tenth of a 50-pair evaluation's planning at the cpu preset).
        """
        h, a = self.planning_horizon, self.action_dim
        specs = Composite()
        specs[self.mean_key] = Unbounded((h, a))
        specs[self.std_key] = Unbounded((h, a))
        specs[self.remaining_key] = Unbounded((1,), dtype=torch.int64)
        defaults = {self.mean_key: 0.0, self.std_key: self.init_std, self.remaining_key: 0}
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

    # ---- the CEM itself (tensor API) ----------------------------------------------------------------
    def _eval_mode(self):
        """BatchNorm projectors must use running statistics while planning (modes restored afterwards)."""
        return eval_mode(self.world_model)

    def plan(
        self,
        embeddings: Tensor,
        goal: Tensor,
        init_mean: Tensor | None = None,
        init_std: Tensor | None = None,
        context_actions: Tensor | None = None,
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Run the CEM for B environments at once.

        Args:
            embeddings: the current latent ``[B, D]`` (or the last c latents ``[B, c, D]``).
            goal: goal latents ``[B, D]``.
            init_mean, init_std: ``[B, H, A]`` starting distribution (default 0 / ``init_std``).
            context_actions: ``[B, c - 1, A]`` executed blocks between c > 1 context latents.

        Returns:
            ``mean`` ``[B, H, A]`` (the plan), ``std`` ``[B, H, A]`` and the best cost ``[B]`` of the last
            iteration. Plain tensors (not inference tensors), on the model's device.
        """
        _check_plan_shapes(embeddings, goal, init_mean, init_std, context_actions, self.planning_horizon,
                           self.action_dim)
        if embeddings.ndim == 2:
            embeddings = embeddings.unsqueeze(1)
        # One host sync per plan (not per iteration): NaN frames used to yield plausible-looking actions.
        if not bool(torch.isfinite(embeddings).all() & torch.isfinite(goal).all()):
            raise ValueError("LatentCEMPlanner: the current or goal latent is NaN / inf (non-finite pixels, or a "
                             "model with non-finite weights): refusing to plan from it")
        b, h, a, n, k = embeddings.shape[0], self.planning_horizon, self.action_dim, self.num_candidates, self.top_k
        device, dtype = embeddings.device, embeddings.dtype
        mean = embeddings.new_zeros(b, h, a) if init_mean is None else init_mean.to(device, dtype)
        std = torch.full_like(mean, self.init_std) if init_std is None else init_std.to(device, dtype)
        low = high = None
        if self.clamp_candidates and isinstance(self.action_spec, Bounded):
            low = self.action_spec.space.low.to(device, dtype)
            high = self.action_spec.space.high.to(device, dtype)
        gen = self.generator(device)
        model, cost_fn = self.world_model, self.cost
        compute = resolve_precision(self.precision, device)
        # only a low-precision rollout passes the argument: any module with rollout(z, u) can be planned on
        extra = {} if compute == torch.float32 else {"compute_dtype": compute}
        with self._eval_mode(), torch.inference_mode():
            for _ in range(self.optim_steps):
                noise = torch.randn((b, n, h, a), generator=gen, device=device, dtype=dtype)
                cand = torch.addcmul(mean.unsqueeze(1), std.unsqueeze(1), noise)  # [B, N, H, A]
                if self.keep_mean:
                    cand[:, 0] = mean
                if low is not None:
                    cand = torch.maximum(torch.minimum(cand, high), low)
                # All candidates of all envs in one rollout call: [B, N, H, D].
                pred = model.rollout(embeddings, cand, context_actions=context_actions, **extra)
                cost = cost_fn(pred, goal)  # [B, N]
                top_cost, top_idx = cost.topk(k, dim=1, largest=False)
                elites = cand.gather(1, top_idx[:, :, None, None].expand(b, k, h, a))  # [B, K, H, A]
                mean, std = elites.mean(1), elites.std(1)
            best = top_cost[:, 0]
        # The second host sync per plan: finite latents can still roll out to NaN (a NaN weight in the
        # predictor, an overflow), and topk ranks NaN costs as if they were numbers: finite-looking actions.
        finite = torch.isfinite(best) & torch.isfinite(mean).flatten(1).all(1)
        if not bool(finite.all()):
            bad = (~finite).nonzero().flatten().tolist()
            raise ValueError(f"LatentCEMPlanner: the planning cost is NaN / inf for env(s) {bad[:10]} of {b} (the "
                             "world model's rollout is non-finite: non-finite weights, or an overflow): refusing to "
                             "return a plan")
        # Leave inference mode behind: callers may update these in place (collectors do).
        return mean.clone(), std.clone(), best.clone()

    # ---- TensorDict API -----------------------------------------------------------------------------
    def _latents(self, td: TensorDictBase) -> tuple[Tensor, Tensor]:
        """Current and goal latents ``[M, D]`` of a flat TensorDict (encoded from pixels if needed)."""
        model = self.world_model
        z = td.get(self.embedding_key, None)
        g = td.get(self.goal_embedding_key, None)
        with self._eval_mode(), torch.inference_mode():
            if z is None:
                z = model.encode(_required(td, self.pixels_key, "frame"))
            if g is None:
                g = model.encode(_required(td, self.goal_pixels_key, "goal"))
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
            raise ValueError("LatentCEMPlanner does not support functional calls")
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
        is_init = flat.get(self.is_init_key, None)
        is_init = torch.full((m, 1), not has_state, device=device) if is_init is None else is_init.reshape(m, 1)
        need = (is_init | (remaining <= 0)).view(-1)
        if bool(need.any()):  # one host sync per env step, outside the CEM loop
            rows = None if bool(need.all()) else need.nonzero().squeeze(-1)
            sub = flat if rows is None else flat[rows]
            sel = (lambda t: t) if rows is None else (lambda t: t.index_select(0, rows))
            # Warm start: the unexecuted tail of the previous plan, shifted by r blocks, padded with 0.
            warm = torch.cat([sel(mean)[:, r:], mean.new_zeros(sub.shape[0], r, a)], dim=1)
            warm = torch.where(sel(is_init).view(-1, 1, 1), torch.zeros_like(warm), warm)
            z, g = self._latents(sub)
            new_mean, new_std, best = self.plan(z, g, init_mean=warm)
            fresh = torch.full_like(remaining, r)
            if rows is None:
                mean, std, remaining, last_cost = new_mean, new_std, fresh, best.unsqueeze(-1)
            else:
                mean = mean.index_copy(0, rows, new_mean)
                std = std.index_copy(0, rows, new_std)
                remaining = torch.where(need.view(-1, 1), fresh, remaining)
                last_cost = last_cost.index_copy(0, rows, best.unsqueeze(-1).to(last_cost.dtype))
        executed = (r - remaining).clamp(0, h - 1)  # index of the block to execute now [M, 1]
        action = mean.gather(1, executed[:, :, None].expand(m, 1, a)).squeeze(1)
        action = self.action_spec.project(action)
        out = tensordict if tensordict_out is None else tensordict_out
        out.set(self.action_key, action.reshape(*batch, a))
        out.set(self.mean_key, mean.reshape(*batch, h, a))
        out.set(self.std_key, std.reshape(*batch, h, a))
        out.set(self.remaining_key, (remaining - 1).reshape(*batch, 1))
        out.set(self.cost_key, last_cost.reshape(*batch, 1))
        return out


def _required(td: TensorDictBase, key: NestedKey, what: str) -> Tensor:
    value = td.get(key, None)
    if value is None:
        raise KeyError(f"LatentCEMPlanner needs the {what} latent or its pixels under {key!r}; "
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
