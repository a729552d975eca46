"""MPPI on the latent world model's batched rollout (a :class:`~aniso_rl.planners.mpc.LatentMPCPlanner`).

Shape letters: B environments, N candidates, H planning horizon (action blocks), A action-block dim.

Per iteration: sample N plans around the mean (the mean itself as candidate 0), roll all ``B x N`` out with
ONE ``world_model.rollout`` call, weigh them ``w = softmax(-cost / lambda)`` over the N candidates of each
env and move the mean to the weighted average ``sum_n w_n u_n`` (and, with ``update_std``, the std to the
weighted std). ``lambda -> 0`` keeps only the best candidate, ``lambda -> inf`` averages them all.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..envs.model_based import LatentWorldModelEnv
from ..validation import as_int, as_real
from .mpc import LatentMPCPlanner, PlanProblem

__all__ = ["LatentMPPIPlanner"]


class LatentMPPIPlanner(LatentMPCPlanner):
    """Model-predictive path integral control (exponentially weighted plans) on the latent rollout.

    Args:
        env: the :class:`~aniso_rl.envs.LatentWorldModelEnv` (:meth:`from_world_model` builds it).
        planning_horizon: H blocks (5). optim_steps: iterations (30). num_candidates: N (300).
        temperature: lambda of the weights ``softmax(-cost / lambda)``, in the cost's units (> 0).
        keep_mean: evaluate the current mean as candidate 0 of every iteration.
        update_std: refit the std to the weighted std of the candidates (else the std stays the starting one).
        **kwargs: those of :class:`~aniso_rl.planners.mpc.LatentMPCPlanner` (``replan_every``, ``seed``, ...).

    Returns, per plan: the weighted mean ``[B, H, A]``, the std and the best candidate's cost ``[B]`` of the
    last iteration.

    Example:
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> model = LeWorldModel(world_model_config("smoke")).eval()
        >>> planner = LatentMPPIPlanner.from_world_model(model, planning_horizon=3, optim_steps=2,
        ...                                              num_candidates=8, temperature=0.5)
        >>> mean, std, cost = planner.plan(torch.randn(2, 32), torch.randn(2, 32))
        >>> mean.shape, std.shape, cost.shape
        (torch.Size([2, 3, 10]), torch.Size([2, 3, 10]), torch.Size([2]))
    """

    def __init__(
        self,
        env: LatentWorldModelEnv,
        planning_horizon: int = 5,
        optim_steps: int = 30,
        num_candidates: int = 300,
        *,
        temperature: float = 1.0,
        keep_mean: bool = True,
        update_std: bool = True,
        **kwargs,
    ):
        self.optim_steps = as_int("optim_steps", optim_steps, low=1)
        self.num_candidates = as_int("num_candidates", num_candidates, low=2)
        self.temperature = as_real("temperature", temperature, low=0.0, low_inclusive=False)
        self.keep_mean, self.update_std = bool(keep_mean), bool(update_std)
        super().__init__(env, planning_horizon, **kwargs)

    def _optimise(self, problem: PlanProblem, mean: Tensor, std: Tensor, carry, fresh):
        with torch.inference_mode():
            for _ in range(self.optim_steps):
                cand = torch.addcmul(mean.unsqueeze(1), std.unsqueeze(1), problem.randn(self.num_candidates))
                if self.keep_mean:
                    cand[:, 0] = mean
                cand = problem.clamp(cand)
                cost = problem.cost(cand)  # [B, N], one rollout call
                # softmax subtracts the max: no overflow at costs >> lambda (exp(-cost / lambda) would be 0 / 0)
                weights = torch.softmax(-cost / self.temperature, dim=1)[:, :, None, None]  # [B, N, 1, 1]
                mean = (weights * cand).sum(1)
                if self.update_std:
                    std = (weights * (cand - mean.unsqueeze(1)).pow(2)).sum(1).sqrt()
            best = cost.min(1).values
        return mean, std, best, carry
