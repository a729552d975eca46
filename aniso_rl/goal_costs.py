"""Planning costs in latent space: swappable modules scoring predicted trajectories against a goal latent.

They sit below both their users, :class:`~aniso_rl.envs.LatentWorldModelEnv` (which turns a cost into a
reward) and the planners (which minimise it), and import neither; :mod:`aniso_rl.planners.costs` and
:mod:`aniso_rl.planners` re-export them.

Shape letters: B environments, N candidates, H horizon (action blocks), D latent dim.

A cost is a per-step weighted goal distance ``J = sum_t w_t(H) * d(z_hat_t, z_g)`` with
``t = 0 .. H-1`` indexing the predicted latents ``z_hat_1 .. z_hat_H``. Writing it per step is what lets
:class:`~aniso_rl.envs.LatentWorldModelEnv` hand TorchRL's planners the *same* objective as a reward
(``r_t = -w_t(H) * d(z_hat_{t+1}, z_g)``, so the return of an H-step rollout is exactly ``-J``).

* :class:`TerminalGoalCost` (LeWM): ``J = ||z_hat_H - z_g||^2`` summed over the D dims.
* :class:`CumulativeGoalCost`: ``J = sum_t gamma^(H-1-t) ||z_hat_{t+1} - z_g||^2`` (``gamma = 0`` is the
  terminal cost; ``gamma = 1`` weighs every step equally), a denser alternative for long horizons.

Either takes ``metric``: positive weights ``m`` [D] of a diagonal metric, ``d = sum_i m_i (z_i - g_i)^2``
instead of the Euclidean one. ``metric = 1 / v`` with ``v`` the learned Lambda-Reg target's variances is the
Mahalanobis distance of the target ``N(0, diag(v))`` (the latent's own scale: a coordinate the target
gives half the variance counts twice); :func:`target_metric` builds it, and ``v = 1`` (LeWM's isotropic
target) is the Euclidean cost.

:data:`GOAL_COSTS` names them (``"terminal"``, ``"cumulative"``) for the evaluation's and the recipes'
``cost`` setting; :func:`make_goal_cost` builds one by name.
"""

from __future__ import annotations

import abc
from types import MappingProxyType

import torch
from torch import Tensor, nn

__all__ = ["GoalCost", "TerminalGoalCost", "CumulativeGoalCost", "GOAL_COSTS", "make_goal_cost", "target_metric",
           "squared_distance"]


def squared_distance(z: Tensor, goal: Tensor) -> Tensor:
    """LeWM's latent distance, the squared Euclidean one summed over the last dim: ``[..., D]`` x ``[..., D]``
    -> ``[...]``.

    Example:
        >>> float(squared_distance(torch.zeros(3), torch.ones(3)))
        3.0
    """
    return (z - goal).pow(2).sum(-1)


class GoalCost(nn.Module, metaclass=abc.ABCMeta):
    """Base class: ``J = sum_t step_weights(t, H) * distance(z_hat_{t+1}, z_g)``.

    Subclasses define :meth:`step_weights`; :meth:`distance` is the squared Euclidean distance summed
    over the latent dims (LeWM's planning cost), or with ``metric`` (positive finite weights [D], a buffer:
    it follows the cost's device) the diagonal-metric one ``sum_i metric_i (z_i - g_i)^2``.
    """

    def __init__(self, metric: Tensor | None = None):
        super().__init__()
        if metric is not None:
            metric = torch.as_tensor(metric, dtype=torch.float32)
            if metric.dim() != 1 or metric.numel() == 0:
                raise ValueError(f"metric must be a 1-D tensor of D weights, got shape {tuple(metric.shape)}")
            if not bool(torch.isfinite(metric).all()) or not bool((metric > 0).all()):
                raise ValueError("metric must hold positive finite weights (a diagonal metric)")
            metric = metric.detach().clone()
        self.register_buffer("metric", metric)

    def distance(self, z: Tensor, goal: Tensor) -> Tensor:
        """Squared distance summed over the last dim: ``[..., D]`` x ``[..., D]`` -> ``[...]``."""
        if self.metric is None:
            return squared_distance(z, goal)
        diff = (z - goal).pow(2)
        if self.metric.shape[0] != diff.shape[-1]:
            raise ValueError(f"the cost's metric has {self.metric.shape[0]} weights, the latents {diff.shape[-1]} dims")
        return (diff * self.metric.to(diff.dtype)).sum(-1)

    @abc.abstractmethod
    def step_weights(self, step: Tensor, horizon: int) -> Tensor:
        """Weight of the prediction made at rollout step ``step`` (0-based, int tensor) in an H-step plan."""

    def forward(self, predicted: Tensor, goal: Tensor) -> Tensor:
        """Cost of each candidate trajectory.

        Args:
            predicted: predicted latents ``z_hat_1 .. z_hat_H``: ``[B, N, H, D]``.
            goal: goal latents ``[B, D]``.

        Returns:
            ``[B, N]`` costs (lower is better).
        """
        horizon = predicted.shape[-2]
        steps = torch.arange(horizon, device=predicted.device)
        weights = self.step_weights(steps, horizon).to(predicted.dtype)  # [H]
        dist = self.distance(predicted, goal[:, None, None, :])  # [B, N, H]
        return (dist * weights).sum(-1)


class TerminalGoalCost(GoalCost):
    """LeWM's planning cost ``||z_hat_H - z_g||^2`` (sum over the D dims).

    Example:
        >>> cost = TerminalGoalCost()
        >>> pred = torch.zeros(2, 4, 5, 3)  # B=2 envs, N=4 candidates, H=5, D=3
        >>> cost(pred, torch.ones(2, 3)).shape
        torch.Size([2, 4])
        >>> float(cost(pred, torch.ones(2, 3))[0, 0])
        3.0
        >>> float(TerminalGoalCost(metric=torch.tensor([1.0, 2.0, 0.5]))(pred, torch.ones(2, 3))[0, 0])
        3.5
    """

    def step_weights(self, step: Tensor, horizon: int) -> Tensor:
        return (step == horizon - 1).float()

    def forward(self, predicted: Tensor, goal: Tensor) -> Tensor:
        # Only the terminal latent matters: skip the H-1 other distances (and the weights).
        return self.distance(predicted[..., -1, :], goal[:, None, :])


class CumulativeGoalCost(GoalCost):
    """``sum_t gamma^(H-1-t) ||z_hat_{t+1} - z_g||^2``: every predicted step counts, the last one most.

    Args:
        gamma: geometric weight towards the start of the plan, in [0, 1] (0 = terminal only).
        metric: diagonal metric weights [D] (:class:`GoalCost`); ``None``: Euclidean.

    Example:
        >>> cost = CumulativeGoalCost(gamma=0.5)
        >>> float(cost(torch.zeros(1, 1, 3, 1), torch.ones(1, 1))[0, 0])  # 0.25 + 0.5 + 1
        1.75
    """

    def __init__(self, gamma: float = 1.0, metric: Tensor | None = None):
        super().__init__(metric)
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        self.gamma = float(gamma)

    def step_weights(self, step: Tensor, horizon: int) -> Tensor:
        # 0 ** 0 = 1 keeps the terminal step at weight 1 when gamma = 0; steps past the plan weigh 0.
        w = torch.pow(torch.full_like(step, self.gamma, dtype=torch.float32), (horizon - 1 - step).clamp_min(0).float())
        return w * (step < horizon)


# Read-only: a name means one cost everywhere (evaluation records store the name).
GOAL_COSTS: MappingProxyType[str, type[GoalCost]] = MappingProxyType({
    "terminal": TerminalGoalCost,
    "cumulative": CumulativeGoalCost,
})


def target_metric(variances: Tensor) -> Tensor:
    """The metric weights ``1 / v`` [D] of a Gaussian target ``N(0, diag(v))`` (the Mahalanobis distance's).

    Example:
        >>> target_metric(torch.tensor([2.0, 1.0, 0.5]))
        tensor([0.5000, 1.0000, 2.0000])
    """
    v = torch.as_tensor(variances, dtype=torch.float32)
    if v.dim() != 1 or not bool(torch.isfinite(v).all()) or not bool((v > 0).all()):
        raise ValueError("target variances must be a 1-D tensor of positive finite values")
    return 1.0 / v


def make_goal_cost(name: str = "terminal", gamma: float | None = None, metric: Tensor | None = None) -> GoalCost:
    """The goal cost ``name`` of :data:`GOAL_COSTS`; ``gamma``: :class:`CumulativeGoalCost`'s (default 1: every
    step weighs the same), refused for the terminal cost (it has no such option); ``metric``: diagonal metric
    weights [D] (:class:`GoalCost`; ``None``: Euclidean).

    Example:
        >>> type(make_goal_cost("cumulative", gamma=0.5)).__name__, make_goal_cost("cumulative").gamma
        ('CumulativeGoalCost', 1.0)
        >>> make_goal_cost("terminal", gamma=0.5)
        Traceback (most recent call last):
        ...
        ValueError: the terminal cost has no gamma (only 'cumulative' does)
    """
    if not isinstance(name, str) or name not in GOAL_COSTS:
        raise ValueError(f"unknown goal cost {name!r}; goal costs: {list(GOAL_COSTS)}")
    if name == "terminal":
        if gamma is not None:
            raise ValueError("the terminal cost has no gamma (only 'cumulative' does)")
        return TerminalGoalCost(metric)
    if gamma is None:
        return CumulativeGoalCost(metric=metric)
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)):
        raise TypeError(f"gamma must be a number in [0, 1], got {gamma!r}")
    return CumulativeGoalCost(float(gamma), metric)
