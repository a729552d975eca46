"""The latent rollout of a world model as a TorchRL env, so TorchRL's stock planners can run on it.

The counterpart of ``torchrl.envs.model_based`` (where TorchRL keeps ``ModelBasedEnvBase``).

Shape letters: B batch (any leading dims, e.g. [envs, candidates]), h predictor history, D latent dim,
A action-block dim (frameskip x raw action dim, normalised action space), H planning horizon.

:class:`LatentWorldModelEnv` is a stateless, batch-unlocked ``ModelBasedEnvBase``: its state is the
predictor window (the last ``h`` latents, right-aligned, and the ``h - 1`` executed blocks between them),
one step feeds that window plus the new block to ``world_model.rollout`` (one step, ``c = length``
context frames) and appends the predicted latent. Stepping it H times from one real latent gives
exactly ``world_model.rollout(z0, actions)`` (the same windows of at most ``h`` tokens).

Reward: ``r_t = -w_t(H) * ||z_hat_{t+1} - z_g||^2`` with the cost's step weights
(:class:`~aniso_rl.goal_costs.GoalCost`); with :class:`~aniso_rl.goal_costs.TerminalGoalCost`
that is ``-J`` at the H-th step and 0 before, so the H-step return of TorchRL's ``CEMPlanner`` /
``MPPIPlanner`` is exactly ``-J``, the objective :class:`~aniso_rl.planners.LatentCEMPlanner` minimises.
(A per-step negative goal distance would optimise a different, cumulative objective.) The env never
reports ``done``.

Mode: every step runs the world model in eval mode (BatchNorm projectors on their running statistics;
a train-mode BatchNorm fails on one env's single latent, and would update its statistics on imagined
latents), then restores the caller's mode, as :class:`~aniso_rl.planners.LatentCEMPlanner` does.

Pickling: a torchrl ``Collector`` registers itself (a weakref, not picklable) in the env of a planner it
runs; the env's pickled state leaves that reference out (an unpickled copy belongs to no collector).

The stock planners roll out with ``auto_reset=False`` from the TensorDict they are called on: on a real
env's observations, put :class:`~aniso_rl.planners.LatentStateFromPixels` before them (it encodes the
frame and the goal and writes this env's reset state), e.g. as the policy of a ``Collector``.

``WorldModelEnv`` is not used: in torchrl 0.15 it mis-expands action specs over an unbatched base env.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import Tensor, nn
from torchrl.data import Composite, TensorSpec, Unbounded
from torchrl.envs.model_based import ModelBasedEnvBase

from .. import keys
from ..goal_costs import GoalCost, TerminalGoalCost
from ..keys import LATENT_ACTIONS, LATENT_EMBEDDINGS, LATENT_LENGTH, LATENT_STEP
from ..modules.protocol import LatentWorldModel, check_latent_world_model
from ..modules.utils import eval_mode, module_device

# eval_mode and module_device live in aniso_rl.modules.utils; re-exported here for the code importing them from here.
__all__ = ["LatentWorldModelEnv", "eval_mode", "module_device"]


class _LatentStep(nn.Module):
    """One latent step: window + block -> next window, predicted latent and reward (see the env)."""

    def __init__(self, world_model: LatentWorldModel, cost: GoalCost, planning_horizon: int):
        super().__init__()
        self.world_model, self.cost = world_model, cost
        self.planning_horizon = int(planning_horizon)

    def forward(self, window: Tensor, window_actions: Tensor | None, length: Tensor, step: Tensor,
                goal: Tensor, action: Tensor):
        """[M, h, D], [M, h-1, A] | None, [M, 1], [M, 1], [M, D], [M, A] -> next window, ..., reward [M, 1]."""
        h = window.shape[1]
        z_new = window.new_empty(window.shape[0], window.shape[2])
        lengths = torch.unique(length)  # one value when planning (every row started from one reset)
        for ell in lengths.tolist():
            rows = None if lengths.numel() == 1 else (length.view(-1) == ell).nonzero().squeeze(-1)
            pick = (lambda t: t) if rows is None else (lambda t: t.index_select(0, rows))
            emb = pick(window)[:, h - ell:]
            ctx = pick(window_actions)[:, h - ell:] if ell > 1 else None
            out = self.world_model.rollout(emb, pick(action).unsqueeze(1), context_actions=ctx)[:, 0]
            if rows is None:
                z_new = out
            else:
                z_new.index_copy_(0, rows, out)
        weights = self.cost.step_weights(step, self.planning_horizon).to(z_new.dtype)  # [M, 1]
        reward = -weights * self.cost.distance(z_new, goal).unsqueeze(-1)
        next_window = torch.cat([window[:, 1:], z_new.unsqueeze(1)], dim=1)
        next_actions = None if window_actions is None else torch.cat([window_actions[:, 1:], action.unsqueeze(1)], 1)
        return z_new, next_window, next_actions, (length + 1).clamp_max(h), step + 1, reward


class LatentWorldModelEnv(ModelBasedEnvBase):
    """A world model's latent rollout as a TorchRL env (state = predictor window, action = one block).

    Args:
        world_model: a :class:`~aniso_rl.modules.LatentWorldModel` (:class:`~aniso_rl.modules.LeWorldModel`,
            or any object with its ``rollout``, ``encode``, ``latent_dim``, ``history``, ``action_dim`` and
            ``image_size``; anything else is a ``TypeError``). Steps run an ``nn.Module`` in eval mode
            (restored afterwards).
        cost: a :class:`~aniso_rl.goal_costs.GoalCost` (default
            :class:`~aniso_rl.goal_costs.TerminalGoalCost`).
        planning_horizon: H, the step whose prediction the terminal cost scores (reward at step H).
        action_spec: unbatched spec of one normalised action block ``[A]`` (e.g. the real env's
            ``action_spec_unbatched`` after :class:`~aniso_rl.envs.transforms.ActionBlockExpander`);
            default unbounded. Planners project their actions into it.
        embedding_key, goal_embedding_key, action_key: keys of the latest latent ``[.., D]`` (an
            observation; at reset the real start latent, ``[.., D]`` or a context ``[.., c, D]``), of the
            goal latent ``[.., D]`` and of the action block ``[.., A]``.
        device: defaults to the world model's device.

    State / observation keys: ``embedding_key``, ``goal_embedding_key`` and ``("latent", ...)``:
    ``embeddings`` [h, D], ``actions`` [h - 1, A] (absent when h = 1), ``length`` and ``step`` int64 [1].
    From pixels (a real env's frames), :class:`~aniso_rl.planners.LatentStateFromPixels` writes them.

    Example:
        >>> from torchrl.modules import CEMPlanner
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> model = LeWorldModel(world_model_config("smoke")).eval()
        >>> env = LatentWorldModelEnv(model, planning_horizon=5)
        >>> latents = {"embedding": torch.randn(2, 32), ("goal", "embedding"): torch.randn(2, 32)}
        >>> start = env.reset(TensorDict(latents, [2]))
        >>> planner = CEMPlanner(env, planning_horizon=5, optim_steps=2, num_candidates=8, top_k=3)
        >>> planner(start)["action"].shape
        torch.Size([2, 10])
    """

    def __init__(
        self,
        world_model: LatentWorldModel,
        cost: GoalCost | None = None,
        *,
        planning_horizon: int = 5,
        action_spec: TensorSpec | None = None,
        embedding_key: NestedKey = keys.EMBEDDING,
        goal_embedding_key: NestedKey = keys.GOAL_EMBEDDING,
        action_key: NestedKey = keys.ACTION,
        device: torch.device | str | None = None,
    ):
        check_latent_world_model(world_model, "LatentWorldModelEnv")
        if planning_horizon < 1:
            raise ValueError(f"planning_horizon must be >= 1, got {planning_horizon}")
        if cost is None:
            cost = TerminalGoalCost()
        device = module_device(world_model) if device is None else torch.device(device)
        d, h, a = int(world_model.latent_dim), int(world_model.history), int(world_model.action_dim)
        step_module = _LatentStep(world_model, cost, planning_horizon)
        window_keys = [LATENT_EMBEDDINGS] + ([LATENT_ACTIONS] if h > 1 else [])
        td_step = TensorDictModule(
            _TensorDictStep(step_module, h),
            in_keys=window_keys + [LATENT_LENGTH, LATENT_STEP, goal_embedding_key, action_key],
            out_keys=[embedding_key] + window_keys + [LATENT_LENGTH, LATENT_STEP, "reward"],
        )
        super().__init__(td_step, device=device, batch_size=torch.Size([]))
        self.latent_model, self.cost = world_model, cost
        self.planning_horizon = int(planning_horizon)
        self.latent_dim, self.history, self.action_dim = d, h, a
        self.embedding_key, self.goal_embedding_key, self._action_key = embedding_key, goal_embedding_key, action_key

        obs = Composite(device=device)
        obs[embedding_key] = Unbounded((d,), device=device)
        obs[goal_embedding_key] = Unbounded((d,), device=device)
        obs[LATENT_EMBEDDINGS] = Unbounded((h, d), device=device)
        if h > 1:
            obs[LATENT_ACTIONS] = Unbounded((h - 1, a), device=device)
        obs[LATENT_LENGTH] = Unbounded((1,), dtype=torch.int64, device=device)
        obs[LATENT_STEP] = Unbounded((1,), dtype=torch.int64, device=device)
        self.observation_spec = obs
        self.state_spec = obs.clone()
        if action_spec is None:
            action_spec = Unbounded((a,), device=device)
        if tuple(action_spec.shape) != (a,):
            raise ValueError(f"action_spec must be one unbatched block of shape ({a},), got {tuple(action_spec.shape)}")
        self.full_action_spec = Composite({action_key: action_spec.to(device)}, device=device)
        self.reward_spec = Unbounded((1,), device=device)

    # ---- state construction -----------------------------------------------------------------------
    def initial_state(self, embeddings: Tensor, goal: Tensor, context_actions: Tensor | None = None) -> TensorDict:
        """The state after a reset on real latents.

        Args:
            embeddings: the start latent ``[*B, D]`` or the last c real latents ``[*B, c, D]``.
            goal: goal latents ``[*B, D]``.
            context_actions: executed blocks between the c context latents ``[*B, c - 1, A]``.

        Returns:
            a TensorDict of batch ``*B`` with the state / observation keys.
        """
        d, h, a = self.latent_dim, self.history, self.action_dim
        if embeddings.shape[-1] != d:
            raise ValueError(f"embeddings must end with D = {d}, got {tuple(embeddings.shape)}")
        lead = goal.shape[:-1]
        if embeddings.ndim == goal.ndim:
            embeddings = embeddings.unsqueeze(-2)
        c = embeddings.shape[-2]
        if c > 1 and (context_actions is None or context_actions.shape[-2] != c - 1):
            raise ValueError(f"{c} context latents need context_actions [.., {c - 1}, {a}]")
        keep = min(c, h)
        window = embeddings.new_zeros(*lead, h, d)
        window[..., h - keep:, :] = embeddings[..., c - keep:, :]
        td = TensorDict(batch_size=lead, device=self.device)
        td.set(self.embedding_key, embeddings[..., -1, :])
        td.set(self.goal_embedding_key, goal)
        td.set(LATENT_EMBEDDINGS, window)
        if h > 1:
            acts = embeddings.new_zeros(*lead, h - 1, a)
            if keep > 1:
                acts[..., h - keep:, :] = context_actions[..., c - keep:, :]
            td.set(LATENT_ACTIONS, acts)
        td.set(LATENT_LENGTH, torch.full((*lead, 1), keep, dtype=torch.int64, device=self.device))
        td.set(LATENT_STEP, torch.zeros((*lead, 1), dtype=torch.int64, device=self.device))
        return td

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        """Reset on ``embedding_key`` / ``goal_embedding_key`` of ``tensordict`` (zeros where missing)."""
        batch = tensordict.batch_size if tensordict is not None else self.batch_size
        zeros = torch.zeros(*batch, self.latent_dim, device=self.device)
        z0 = zeros if tensordict is None else tensordict.get(self.embedding_key, zeros)
        goal = zeros if tensordict is None else tensordict.get(self.goal_embedding_key, zeros)
        out = self.initial_state(z0, goal)
        out.update(self.full_done_spec.zero(batch))
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        with eval_mode(self.latent_model):
            out = self.world_model(tensordict.select(*self.world_model.in_keys).clone(recurse=False))
        out = out.select(*self.world_model.out_keys)
        out.set(self.goal_embedding_key, tensordict.get(self.goal_embedding_key))
        out.update(self.full_done_spec.zero(tensordict.batch_size))
        return out

    def _set_seed(self, seed: int | None) -> None:
        """Deterministic: nothing to seed."""

    def __getstate__(self) -> dict[str, Any]:
        # torchrl's Collector.register_collector leaves a weakref here (through the planner's attribute
        # forwarding): weakrefs do not pickle, and a copy belongs to no collector anyway.
        state = super().__getstate__()
        state.pop("_collector", None)
        return state


class _TensorDictStep(nn.Module):
    """Tensor wrapper of :class:`_LatentStep` with flattened batch dims (any leading shape)."""

    def __init__(self, step: _LatentStep, history: int):
        super().__init__()
        self.step, self.history = step, history

    def forward(self, *tensors: Tensor):
        if self.history > 1:
            window, window_actions, length, step, goal, action = tensors
        else:
            (window, length, step, goal, action), window_actions = tensors, None
        lead = goal.shape[:-1]

        def flat(t, keep):
            return None if t is None else t.reshape(-1, *t.shape[t.ndim - keep:])

        outs = self.step(flat(window, 2), flat(window_actions, 2), flat(length, 1), flat(step, 1),
                         flat(goal, 1), flat(action, 1))
        outs = [None if t is None else t.reshape(*lead, *t.shape[1:]) for t in outs]
        z_new, next_window, next_actions, next_length, next_step, reward = outs
        if self.history > 1:
            return z_new, next_window, next_actions, next_length, next_step, reward
        return z_new, next_window, next_length, next_step, reward
