"""The explicit finite-horizon separation construction (Theorem "Explicit finite-horizon construction").

Shape letters: D state dim, H horizon.

Paper Appendix "Separation in every dimension and at every finite horizon" (Eqs. ``ag:transition``,
``ag:construction``, ``ag:explicit-gap``, ``ag:two-level``), for any D >= 2, H >= 1, alpha in (0, 1),
u_bar > 0 and nonscalar Sigma:

    F_eta = (alpha^2 I - eta Sigma^(-1))^(1/2),  Gamma = (1 - alpha^2) Sigma,  xi ~ N(0, eta I),
    x' = F_eta x + a + xi  (stationary covariance Sigma);  x_0 = 0,  ||a_t|| <= u_bar.

As eta -> 0 the reachable terminal means form the ball of radius r_H = u_bar sum_{j<H} alpha^j. For a goal
||y|| > r_H the task planner picks the Euclidean projection r_H y / ||y||; the isotropic-target latent
planner (metric q Sigma^(-1)) picks v_B = (I + nu Sigma)^(-1) y with ||v_B|| = r_H, nu > 0 unique, so its
regret tends to

    Delta_H = ||v_B - y||^2 - (||y|| - r_H)^2 > 0   (when Sigma^(-1) y is not parallel to y).

With the two-level Sigma = s [I + (c - 1) P] and kappa = c, the learned target selects L -> Sigma and
the regret tends to 0.

Example:
    >>> import torch
    >>> sigma = torch.diag(torch.tensor([2.0, 0.5], dtype=torch.float64))
    >>> r = reachable_radius(1.0, 0.5, 3)  # 1 + 0.5 + 0.25
    >>> v, nu = metric_projection(torch.tensor([3.0, 3.0]).double(), r, torch.linalg.inv(sigma))
    >>> round(float(v.norm()), 6), nu > 0
    (1.75, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from .linear_gaussian import sym_sqrt

__all__ = [
    "reachable_radius",
    "euclidean_projection",
    "metric_projection",
    "latent_terminal",
    "metric_regret",
    "separation_gap",
    "two_level_covariance",
    "separating_goal",
    "FiniteHorizonConstruction",
]


def _f64(x) -> Tensor:
    return torch.as_tensor(x, dtype=torch.float64)


def reachable_radius(action_bound: float, alpha: float, horizon: int) -> float:
    """r_H = u_bar sum_{j=0}^{H-1} alpha^j: the limiting reachable ball's radius."""
    if horizon < 1 or action_bound <= 0 or not 0 < alpha < 1:
        raise ValueError("need H >= 1, u_bar > 0 and 0 < alpha < 1")
    return action_bound * sum(alpha**j for j in range(horizon))


def euclidean_projection(goal: Tensor, radius: float) -> Tensor:
    """argmin_{||v|| <= r} ||v - y||^2 = r y / ||y|| (or y inside the ball)."""
    goal = _f64(goal)
    norm = float(goal.norm())
    return goal.clone() if norm <= radius else radius * goal / norm


def metric_projection(goal: Tensor, radius: float, metric: Tensor, *, tol: float = 1e-15) -> tuple[Tensor, float]:
    """argmin_{||v|| <= r} (v - y)^T M (v - y) for M positive definite, and its multiplier nu >= 0.

    KKT: M (v - y) + nu v = 0, i.e. v = (M + nu I)^(-1) M y, with ||v|| = r when ||y|| > r. ||v(nu)||
    decreases strictly from ||y|| to 0, so nu is unique; found by bisection on log nu. For M = Sigma^(-1)
    this is v_B = (I + nu Sigma)^(-1) y of Eq. ``ag:explicit-gap``.
    """
    goal, metric = _f64(goal), _f64(metric)
    if float(goal.norm()) <= radius:
        return goal.clone(), 0.0
    evals, evecs = torch.linalg.eigh(metric)
    if bool((evals <= 0).any()):
        raise ValueError("metric must be positive definite")
    y = evecs.T @ goal

    def norm_at(nu: float) -> float:
        return float((evals * y / (evals + nu)).norm())

    lo, hi = 0.0, 1.0
    while norm_at(hi) > radius:
        hi *= 2.0
    for _ in range(400):
        mid = 0.5 * (lo + hi)
        if norm_at(mid) > radius:
            lo = mid
        else:
            hi = mid
        if hi - lo <= tol * max(hi, 1e-300):
            break
    nu = 0.5 * (lo + hi)
    v = evecs @ (evals * y / (evals + nu))
    return radius * v / v.norm(), nu  # renormalise: exactly on the sphere


def latent_terminal(sigma: Tensor, goal: Tensor, radius: float) -> tuple[Tensor, float]:
    """v_B = (I + nu Sigma)^(-1) y with ||v_B|| = r_H: the isotropic-target planner's terminal mean."""
    return metric_projection(goal, radius, torch.linalg.inv(_f64(sigma)))


def metric_regret(metric: Tensor, goal: Tensor, radius: float) -> float:
    """||v_M - y||^2 - min_{||v|| <= r} ||v - y||^2: the limiting regret of a planner with metric M
    (Lemma ``ag:regret-convergence``, Eq. ``ag:regret-limit``, limiting ball reachable set)."""
    goal = _f64(goal)
    v, _ = metric_projection(goal, radius, metric)
    best = euclidean_projection(goal, radius)
    return float((v - goal).square().sum() - (best - goal).square().sum())


def separation_gap(sigma: Tensor, goal: Tensor, radius: float) -> float:
    """Delta_H = ||v_B - y||^2 - (||y|| - r_H)^2 (Eq. ``ag:explicit-gap``), any D, Sigma, goal, radius.

    Example:
        >>> separation_gap(torch.eye(2).double(), torch.tensor([3.0, 1.0]).double(), 1.0)  # scalar Sigma: 0
        0.0
    """
    goal = _f64(goal)
    v, _ = latent_terminal(sigma, goal, radius)
    gap = float((v - goal).square().sum()) - (float(goal.norm()) - radius) ** 2
    # Round-off of the bisection (~1e-16 relative) is reported as an exact zero.
    return 0.0 if abs(gap) < 1e-12 * float(goal.square().sum()) else gap


def two_level_covariance(dim: int, c: float, rank: int | None = None, *, projector: Tensor | None = None) -> Tensor:
    """Sigma = s [I + (c - 1) P], s = D / (D + r (c - 1)) (Eq. ``ag:two-level``): trace D, cond c.

    ``projector`` P (symmetric idempotent, rank r) defaults to the first ``rank`` coordinates.
    """
    if c <= 1:
        raise ValueError(f"c must be > 1, got {c}")
    if projector is None:
        if rank is None or not 1 <= rank < dim:
            raise ValueError("pass rank in [1, D - 1] or a projector")
        projector = torch.diag(torch.tensor([1.0] * rank + [0.0] * (dim - rank), dtype=torch.float64))
    projector = _f64(projector)
    r = round(float(torch.trace(projector)))
    if not torch.allclose(projector @ projector, projector, atol=1e-10) or not 1 <= r < dim:
        raise ValueError("projector must be a symmetric idempotent of rank in [1, D - 1]")
    s = dim / (dim + r * (c - 1))
    return s * (torch.eye(dim, dtype=torch.float64) + (c - 1) * projector)


def separating_goal(sigma: Tensor, radius: float, scale: float = 2.0) -> Tensor:
    """A goal ||y|| = scale * r_H with equal components on the top and bottom eigenvectors of Sigma, so
    Sigma^(-1) y is not parallel to y (exists for every nonscalar Sigma; the theorem's proof)."""
    if scale <= 1:
        raise ValueError("scale must be > 1 (the goal must lie outside the reachable ball)")
    evals, evecs = torch.linalg.eigh(_f64(sigma))
    if float(evals[-1] - evals[0]) <= 1e-12 * float(evals[-1]):
        raise ValueError("Sigma is scalar: no separating goal exists")
    direction = (evecs[:, 0] + evecs[:, -1]) / math.sqrt(2.0)
    return scale * radius * direction


@dataclass(frozen=True)
class FiniteHorizonConstruction:
    """The fully actuated family of Theorem ``ag:separation``.

    Args:
        sigma: the stationary covariance Sigma [D, D] (nonscalar, positive definite).
        alpha: the limiting contraction F_0 = alpha I, alpha in (0, 1).
        action_bound: u_bar, per-step bound ||a_t|| <= u_bar.
        horizon: H.

    Example:
        >>> fh = FiniteHorizonConstruction(torch.diag(torch.tensor([2.0, 0.5])).double(), 0.8, 1.0, 2)
        >>> F, G = fh.transition(1e-3), fh.action_cov()
        >>> bool(torch.allclose(F @ fh.sigma @ F.T + G + 1e-3 * torch.eye(2).double(), fh.sigma))
        True
    """

    sigma: Tensor
    alpha: float
    action_bound: float
    horizon: int

    def __post_init__(self):
        object.__setattr__(self, "sigma", _f64(self.sigma))
        if not 0 < self.alpha < 1:
            raise ValueError(f"alpha must lie in (0, 1), got {self.alpha}")
        if self.horizon < 1 or self.action_bound <= 0:
            raise ValueError("need H >= 1 and u_bar > 0")
        if bool((torch.linalg.eigvalsh(self.sigma) <= 0).any()):
            raise ValueError("sigma must be positive definite")

    @property
    def dim(self) -> int:
        return self.sigma.shape[-1]

    @property
    def radius(self) -> float:
        return reachable_radius(self.action_bound, self.alpha, self.horizon)

    def max_noise(self) -> float:
        """The construction is valid for 0 < eta < alpha^2 lambda_min(Sigma)."""
        return self.alpha**2 * float(torch.linalg.eigvalsh(self.sigma).min())

    def transition(self, eta: float) -> Tensor:
        """F_eta = (alpha^2 I - eta Sigma^(-1))^(1/2) (Eq. ``ag:transition``)."""
        if not 0 <= eta < self.max_noise():
            raise ValueError(f"eta must lie in [0, {self.max_noise():.4g}), got {eta}")
        eye = torch.eye(self.dim, dtype=torch.float64)
        return sym_sqrt(self.alpha**2 * eye - eta * torch.linalg.inv(self.sigma))

    def action_cov(self) -> Tensor:
        """Gamma = (1 - alpha^2) Sigma: the training action covariance."""
        return (1 - self.alpha**2) * self.sigma

    def noise_shape(self) -> Tensor:
        """R = Sigma^(-1/2) W Sigma^(-1/2) = Sigma^(-1) (W = I)."""
        return torch.linalg.inv(self.sigma)

    def terminal_mean(self, actions: Tensor, eta: float, x0: Tensor | None = None) -> Tensor:
        """mu_{eta,H}(U) = F^H x_0 + sum_t F^(H-1-t) a_t (Eq. ``ag:terminal-mean``); actions [..., H, D]."""
        f = self.transition(eta)
        actions = _f64(actions)
        x = torch.zeros(actions.shape[:-2] + (self.dim,), dtype=torch.float64) if x0 is None else _f64(x0)
        for t in range(self.horizon):
            x = x @ f.T + actions[..., t, :]
        return x

    def terminal_noise_cov(self, eta: float) -> Tensor:
        """Omega_{eta,H} = eta sum_j F^j (F^j)^T (Eq. ``ag:terminal-covariance``)."""
        f = self.transition(eta)
        out, fj = torch.zeros_like(f), torch.eye(self.dim, dtype=torch.float64)
        for _ in range(self.horizon):
            out = out + eta * fj @ fj.T
            fj = f @ fj
        return out

    def constant_sequence(self, terminal: Tensor) -> Tensor:
        """a_t = v / sum_j alpha^j for all t: reaches terminal v at eta = 0 (the reverse inclusion)."""
        scale = sum(self.alpha**j for j in range(self.horizon))
        return _f64(terminal).expand(self.horizon, self.dim) / scale

    def plan(self, metric: Tensor, goal: Tensor, eta: float, *, iters: int = 3000) -> Tensor:
        """argmin_U (mu(U) - y)^T M (mu(U) - y) over ||a_t|| <= u_bar, by accelerated projected gradient.

        The exact (convex) open-loop planner at noise eta, for any metric M (the learned A^T A, or the
        task metric I). Returns U [H, D].
        """
        metric, goal = _f64(metric), _f64(goal)
        f = self.transition(eta)
        powers = [torch.linalg.matrix_power(f, self.horizon - 1 - t) for t in range(self.horizon)]
        lin = torch.cat(powers, dim=1)  # mu = lin @ vec(U) [D, H D]
        hess = lin.T @ metric @ lin
        step = 1.0 / float(torch.linalg.eigvalsh(hess).max())
        u = torch.zeros(self.horizon * self.dim, dtype=torch.float64)
        y, t_prev = u.clone(), 1.0
        for _ in range(iters):
            grad = lin.T @ (metric @ (lin @ y - goal))
            u_new = (y - step * grad).view(self.horizon, self.dim)
            norms = u_new.norm(dim=1, keepdim=True).clamp_min(1e-300)
            u_new = (u_new * torch.clamp(self.action_bound / norms, max=1.0)).reshape(-1)
            t_new = 0.5 * (1 + math.sqrt(1 + 4 * t_prev**2))
            y = u_new + (t_prev - 1) / t_new * (u_new - u)
            u, t_prev = u_new, t_new
        return u.view(self.horizon, self.dim)

    def regret(self, actions: Tensor, goal: Tensor, eta: float, *, iters: int = 3000) -> float:
        """Regret_{eta,H}(U) = J(U) - min_V J(V) (the common noise term tr Omega cancels)."""
        goal = _f64(goal)
        eye = torch.eye(self.dim, dtype=torch.float64)
        best = self.plan(eye, goal, eta, iters=iters)
        j = (self.terminal_mean(actions, eta) - goal).square().sum()
        j_best = (self.terminal_mean(best, eta) - goal).square().sum()
        return float(j - j_best)
