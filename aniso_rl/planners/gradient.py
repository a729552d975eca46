"""Gradient planners through the latent world model's differentiable rollout (subclasses of
:class:`~aniso_rl.planners.mpc.LatentMPCPlanner`).

Shape letters: B environments, R restarts, H planning horizon (action blocks), A action-block dim, K elites.

* :class:`LatentGradientPlanner`: Adam on R action sequences at once (restart 0 the warm start, the others
  ``mean + std * N(0, 1)``), the cost's gradient through ``world_model.rollout``, each step projected back
  into the action box; the plan is the best sequence evaluated (over restarts and steps).
* :class:`LatentCEMGradPlanner`: CEM (:class:`~aniso_rl.planners.LatentCEMPlanner`), then the same descent
  started from its final mean and its best elites.

The rollout runs with autograd on (``torch.enable_grad``, outside inference mode, even inside a caller's
``no_grad``): there the predictor takes its training kernels (its fused inference kernels apply only
without autograd), measured equal to the training kernels' gradient to 7.5e-7 at gradients up to 1 on the
smoke model (test_planners). Gradients are taken with ``torch.autograd.grad`` w.r.t. the actions only: nothing is
accumulated in the world model's ``.grad``. Every step is ONE rollout call for the ``B x R`` sequences,
plus one final evaluation: ``optim_steps + 1`` calls.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor

from ..envs.model_based import LatentWorldModelEnv
from ..validation import as_int, as_real
from .cem import LatentCEMPlanner
from .mpc import LatentMPCPlanner, PlanProblem

__all__ = ["LatentGradientPlanner", "LatentCEMGradPlanner", "descend"]


def descend(problem: PlanProblem, start: Tensor, steps: int, lr: float) -> tuple[Tensor, Tensor]:
    """Adam from ``start`` ``[B, R, H, A]`` for ``steps`` steps; the best sequence seen per env and its cost.

    Returns ``(plan [B, H, A], cost [B])``: the lowest cost evaluated over the R sequences and the
    ``steps + 1`` iterates of each (the starts included, so it never ends above the best start).
    """
    with torch.inference_mode(False), torch.enable_grad():
        # inference tensors (latents encoded under inference_mode) cannot be saved for backward: copies
        ctx = problem.context_actions
        p = dataclasses.replace(problem, embeddings=problem.embeddings.clone(), goal=problem.goal.clone(),
                                context_actions=None if ctx is None else ctx.clone())
        u = p.clamp(start.clone()).requires_grad_(True)
        opt = torch.optim.Adam([u], lr=lr)
        best_cost = torch.full(u.shape[:2], float("inf"), device=u.device, dtype=u.dtype)  # [B, R]
        best_u = u.detach().clone()
        for step in range(steps + 1):
            cost = p.cost(u)  # [B, R], one rollout call
            with torch.no_grad():
                better = cost < best_cost
                best_cost = torch.where(better, cost, best_cost)
                best_u = torch.where(better[:, :, None, None], u, best_u)
            if step == steps:
                break
            # each sequence's cost depends on its own actions only: the sum's gradient is each one's
            (u.grad,) = torch.autograd.grad(cost.sum(), u)
            opt.step()
            with torch.no_grad():
                u.copy_(p.clamp(u))
    cost, idx = best_cost.min(1)
    plan = best_u[torch.arange(best_u.shape[0], device=idx.device), idx]
    return plan.detach(), cost.detach()


class LatentGradientPlanner(LatentMPCPlanner):
    """Gradient descent (Adam) on the action sequence through the differentiable rollout, with restarts.

    Args:
        env: the :class:`~aniso_rl.envs.LatentWorldModelEnv` (:meth:`from_world_model` builds it).
        planning_horizon: H blocks (5). optim_steps: Adam steps (50). num_restarts: R sequences
            descended at once (8; restart 0 is the warm start). lr: Adam's step size (0.1, normalised
            action units).
        **kwargs: those of :class:`~aniso_rl.planners.mpc.LatentMPCPlanner` (``init_std`` is the spread of
            restarts 1..R-1 around the warm start).

    Returns, per plan: the best sequence ``[B, H, A]``, the starting std ``[B, H, A]`` (a descent has no
    distribution to report) and the best cost ``[B]``.

    Example:
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> model = LeWorldModel(world_model_config("smoke")).eval()
        >>> planner = LatentGradientPlanner.from_world_model(model, planning_horizon=3, optim_steps=2,
        ...                                                  num_restarts=2)
        >>> mean, std, cost = planner.plan(torch.randn(2, 32), torch.randn(2, 32))
        >>> mean.shape, cost.shape, any(p.grad is not None for p in model.parameters())
        (torch.Size([2, 3, 10]), torch.Size([2]), False)
    """

    def __init__(
        self,
        env: LatentWorldModelEnv,
        planning_horizon: int = 5,
        optim_steps: int = 50,
        num_restarts: int = 8,
        *,
        lr: float = 0.1,
        **kwargs,
    ):
        self.optim_steps = as_int("optim_steps", optim_steps, low=1)
        self.num_restarts = as_int("num_restarts", num_restarts, low=1)
        self.lr = as_real("lr", lr, low=0.0, low_inclusive=False)
        super().__init__(env, planning_horizon, **kwargs)

    def _optimise(self, problem: PlanProblem, mean: Tensor, std: Tensor, carry, fresh):
        start = torch.addcmul(mean.unsqueeze(1), std.unsqueeze(1), problem.randn(self.num_restarts))
        start[:, 0] = mean  # [B, R, H, A]
        plan, cost = descend(problem, start, self.optim_steps, self.lr)
        return plan, std, cost, carry


class LatentCEMGradPlanner(LatentCEMPlanner):
    """CEM, then Adam through the differentiable rollout from CEM's final mean and its best elites.

    Args:
        env, planning_horizon, optim_steps, num_candidates, top_k, **kwargs: those of
            :class:`~aniso_rl.planners.LatentCEMPlanner` (the CEM phase, unchanged).
        grad_steps: Adam steps after the CEM (10). grad_restarts: R sequences descended, CEM's mean and
            its R - 1 best elites of the last iteration (4, at most ``top_k + 1``). lr: Adam's step (0.05).

    Returns, per plan: the best sequence after the descent ``[B, H, A]`` (never costlier than CEM's best
    elite: it is one of the starts), CEM's std and the best cost ``[B]``.

    Example:
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> model = LeWorldModel(world_model_config("smoke")).eval()
        >>> planner = LatentCEMGradPlanner.from_world_model(model, planning_horizon=3, optim_steps=2,
        ...                                                 num_candidates=8, top_k=3, grad_steps=2)
        >>> mean, std, cost = planner.plan(torch.randn(2, 32), torch.randn(2, 32))
        >>> mean.shape, cost.shape
        (torch.Size([2, 3, 10]), torch.Size([2]))
    """

    def __init__(self, env: LatentWorldModelEnv, planning_horizon: int = 5, optim_steps: int = 30,
                 num_candidates: int = 300, top_k: int = 30, *, grad_steps: int = 10, grad_restarts: int = 4,
                 lr: float = 0.05, **kwargs):
        self.grad_steps = as_int("grad_steps", grad_steps, low=1)
        self.grad_restarts = as_int("grad_restarts", grad_restarts, low=1)
        self.lr = as_real("lr", lr, low=0.0, low_inclusive=False)
        top = as_int("top_k", top_k)
        if self.grad_restarts > top + 1:
            raise ValueError(f"grad_restarts must be <= top_k + 1 = {top + 1} (CEM's mean and its elites), got "
                             f"{self.grad_restarts}")
        super().__init__(env, planning_horizon, optim_steps, num_candidates, top_k, **kwargs)

    def _optimise(self, problem: PlanProblem, mean: Tensor, std: Tensor, carry, fresh):
        mean, std, _, elites = self._cem(problem, mean, std)
        start = torch.cat([mean.unsqueeze(1), elites[:, : self.grad_restarts - 1]], dim=1)  # [B, R, H, A]
        plan, cost = descend(problem, start, self.grad_steps, self.lr)
        return plan, std, cost, carry
