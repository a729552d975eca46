"""The two-dimensional controlled system of the toy prediction-planning experiment (paper Fig. "toy").

Shape letters: B batch, G goals, C candidate actions.

Paper Section "Illustrating the Prediction-Planning Gap" asks for a 2-D system whose training actions and
process noise are isotropic but whose stationary state covariance is anisotropic, with goals outside the
one-step reachable set. The paper does not give its system; this is ours, chosen so that every reference
quantity is exact:

    x_{t+1} = F x_t + a_t + sigma xi_t,   F = diag(f_1, f_2),   xi_t ~ N(0, I),
    training actions a_t ~ N(0, tau^2 I),  tau^2 = eps^2 - sigma^2  (isotropic),
    stationary covariance Sigma = diag(eps^2 / (1 - f_1^2), eps^2 / (1 - f_2^2))  (anisotropic).

The total innovation variance eps^2 = tau^2 + sigma^2 is held fixed, so Sigma (hence the reference regret)
does not depend on the noise scale sigma: lowering sigma only makes the next state more predictable.
Defaults: f = (sqrt(3)/2, 0), eps^2 = 0.4, so Sigma = diag(1.6, 0.4) (trace 2, cond c = 4).

Evaluation: from x_0 = 0 (the stationary mean, where the pullback metric is measured), planning actions
lie in the disk ||a|| <= u_bar, so the one-step reachable set of conditional means is the disk of radius
u_bar around F x_0 = 0. Goals lie on the circle of radius rho > u_bar at 45, 135, 225, 315 degrees, where
the Euclidean task cost and a Sigma^(-1)-weighted cost choose different boundary points.

Physical cost of an action: J(a) = ||F x_0 + a - y||^2 (the expected cost minus the action-independent
noise term 2 sigma^2). The normalised regret of a chosen action is (J(a) - J_min) / J_min: the relative
excess terminal cost (J_min = (rho - u_bar)^2 for the exact optimum).

Example:
    >>> sys = ToySystem(noise_std=0.1)
    >>> [round(v, 9) for v in torch.diagonal(sys.stationary_covariance()).tolist()], round(sys.action_std, 4)
    ([1.6, 0.4], 0.6245)
    >>> round(sys.reference_regret(), 4)  # the Sigma^(-1) (isotropic SIGReg) reference
    0.2271
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from .finite_horizon import euclidean_projection, metric_projection

__all__ = ["ToySystem"]


@dataclass(frozen=True)
class ToySystem:
    """The documented 2-D linear-Gaussian controlled system (see the module docstring).

    Args:
        noise_std: process-noise scale sigma (must satisfy sigma^2 < eps^2).
        contraction: (f_1, f_2), |f_i| < 1.
        innovation_var: eps^2 = tau^2 + sigma^2.
        action_bound: u_bar, the planning-action disk radius.
        goal_distance: rho > u_bar, the goals' distance from F x_0.
        goal_angles_deg: the goals' polar angles.
    """

    noise_std: float = 0.1
    contraction: tuple[float, float] = (math.sqrt(3.0) / 2.0, 0.0)
    innovation_var: float = 0.4
    action_bound: float = 0.5
    goal_distance: float = 1.0
    goal_angles_deg: tuple[float, ...] = (45.0, 135.0, 225.0, 315.0)

    def __post_init__(self):
        if not 0 <= self.noise_std**2 < self.innovation_var:
            raise ValueError(f"need 0 <= sigma^2 < eps^2 = {self.innovation_var}, got sigma = {self.noise_std}")
        if any(abs(f) >= 1 for f in self.contraction):
            raise ValueError("contraction entries must satisfy |f_i| < 1")
        if self.goal_distance <= self.action_bound:
            raise ValueError("goals must lie outside the one-step reachable disk (rho > u_bar)")

    # --- the system ----------------------------------------------------------------------------------
    @property
    def action_std(self) -> float:
        """tau = sqrt(eps^2 - sigma^2): the isotropic training-action standard deviation."""
        return math.sqrt(self.innovation_var - self.noise_std**2)

    def transition(self) -> Tensor:
        """F = diag(f_1, f_2) [2, 2]."""
        return torch.diag(torch.tensor(self.contraction, dtype=torch.float64))

    def stationary_covariance(self) -> Tensor:
        """Sigma = diag(eps^2 / (1 - f_i^2)) [2, 2], the solution of Sigma = F Sigma F^T + eps^2 I."""
        f = torch.tensor(self.contraction, dtype=torch.float64)
        return torch.diag(self.innovation_var / (1 - f**2))

    def condition_number(self) -> float:
        s = torch.diagonal(self.stationary_covariance())
        return float(s.max() / s.min())

    def conditional_mean(self, state: Tensor, action: Tensor) -> Tensor:
        """E[x' | x, a] = F x + a, for [..., 2] inputs."""
        f = torch.tensor(self.contraction, dtype=state.dtype, device=state.device)
        return state * f + action

    def step(self, state: Tensor, action: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """One noisy transition x' = F x + a + sigma xi."""
        noise = torch.randn(state.shape, generator=generator, dtype=state.dtype, device=state.device)
        return self.conditional_mean(state, action) + self.noise_std * noise

    def sample_transitions(
        self, num: int, generator: torch.Generator | None = None, dtype: torch.dtype = torch.float32
    ) -> tuple[Tensor, Tensor, Tensor]:
        """``num`` independent stationary tuples (x, a, x'), each [num, 2]: x ~ N(0, Sigma), a ~ N(0, tau^2 I).

        x' has covariance Sigma again (the reset construction; equivalent per time slice to stationary
        trajectories, paper App. "Transition construction").
        """
        std = torch.diagonal(self.stationary_covariance()).sqrt().to(dtype)
        x = torch.randn(num, 2, generator=generator, dtype=dtype) * std
        a = self.action_std * torch.randn(num, 2, generator=generator, dtype=dtype)
        return x, a, self.step(x, a, generator)

    # --- evaluation ----------------------------------------------------------------------------------
    def evaluation_state(self) -> Tensor:
        """x_0 = 0 [2]."""
        return torch.zeros(2, dtype=torch.float64)

    def goals(self) -> Tensor:
        """The goals [G, 2]: rho (cos theta, sin theta) around F x_0 = 0."""
        th = torch.tensor(self.goal_angles_deg, dtype=torch.float64) * math.pi / 180.0
        return self.goal_distance * torch.stack([th.cos(), th.sin()], dim=-1)

    def action_grid(self, num_radii: int = 40, num_angles: int = 720) -> Tensor:
        """The exhaustive-search candidates [C, 2]: a polar grid of the disk (origin, ``num_radii`` rings
        up to and including the boundary, ``num_angles`` angles each; the optima lie on the boundary)."""
        r = self.action_bound * torch.arange(1, num_radii + 1, dtype=torch.float64) / num_radii
        th = 2 * math.pi * torch.arange(num_angles, dtype=torch.float64) / num_angles
        ring = torch.stack([th.cos(), th.sin()], dim=-1)  # [A, 2]
        pts = (r[:, None, None] * ring[None]).reshape(-1, 2)
        return torch.cat([torch.zeros(1, 2, dtype=torch.float64), pts])

    def physical_cost(self, actions: Tensor, goals: Tensor) -> Tensor:
        """J(a) = ||F x_0 + a - y||^2 for actions [C, 2] and goals [G, 2]: [G, C]."""
        mean = self.conditional_mean(self.evaluation_state().to(actions), actions)  # [C, 2]
        return torch.cdist(goals.to(actions), mean).square()

    def normalized_regret(self, chosen: Tensor, goals: Tensor, candidates: Tensor | None = None) -> Tensor:
        """(J(a_g) - J_min) / J_min per goal for chosen actions [G, 2]; J_min over ``candidates`` (the
        same grid the planner searched) or, with None, the exact optimum (rho - u_bar)^2. Returns [G]."""
        goals = goals.to(torch.float64)
        mean = self.conditional_mean(self.evaluation_state(), chosen.to(torch.float64))
        j = (mean - goals).square().sum(-1)
        if candidates is None:
            j_min = (goals.norm(dim=-1) - self.action_bound).square()
        else:
            j_min = self.physical_cost(candidates.to(torch.float64), goals).min(dim=-1).values
        return (j - j_min) / j_min

    def metric_choice(self, metric: Tensor) -> Tensor:
        """The exact outcome of planning with state metric M on the reachable disk: [G, 2] actions."""
        center = self.conditional_mean(self.evaluation_state(), torch.zeros(2, dtype=torch.float64))
        out = [metric_projection(y - center, self.action_bound, metric)[0] for y in self.goals()]
        return torch.stack(out)

    def task_choice(self) -> Tensor:
        """The Euclidean task-optimal actions [G, 2] (projections of the goals onto the disk)."""
        center = self.conditional_mean(self.evaluation_state(), torch.zeros(2, dtype=torch.float64))
        return torch.stack([euclidean_projection(y - center, self.action_bound) for y in self.goals()])

    def reference_regret(self, metric: Tensor | None = None) -> float:
        """The analytic normalised regret of a planner with state metric M (mean over goals); default
        M = Sigma^(-1), the metric isotropic SIGReg selects (Prop. ``isotropic_joint_metric``)."""
        metric = (torch.linalg.inv(self.stationary_covariance()) if metric is None
                  else torch.as_tensor(metric, dtype=torch.float64))
        value = float(self.normalized_regret(self.metric_choice(metric), self.goals()).mean())
        return max(value, 0.0)  # exact optimum vs itself: round-off (~1e-16) can be negative

    def target_metric(self, kappa: float) -> Tensor:
        """The limiting Lambda-Reg metric Sigma^(-1/2) L Sigma^(-1/2) (up to scale) with L the selected
        target for the state-whitened noise R = sigma^2 Sigma^(-1) (Prop. ``target_spectrum``: the upper
        variance kappa a on the lowest-noise, i.e. highest-variance, state direction)."""
        s = torch.diagonal(self.stationary_covariance())
        if kappa == 1:
            return torch.diag(1 / s)
        a = 2 / (1 + kappa)
        upper = int(torch.argmax(s))
        v = torch.full((2,), a, dtype=torch.float64)
        v[upper] = kappa * a
        return torch.diag(v / s)
