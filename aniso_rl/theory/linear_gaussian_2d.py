"""Closed forms of the two-dimensional specialisation (Theorems "obstruction", "bounded", Prop. "path").

Paper Appendix "Two-dimensional closed-form specialization" and "Closed-Form Analysis of the Learnable
Gaussian Target": Sigma = diag(1 + delta, 1 - delta), R_0 = diag(rho_1, rho_2), g = (1, 1), d = (1, -1),
goal 0, u in [-1, 1], so Regret(u) = 2 u^2 (Eq. ``task``). With

    c = cond(Sigma) = (1 + delta) / (1 - delta),     b = (kappa - 1) / (kappa + 1),

as eta -> 0 (fixed lambda > 0):

* isotropic target (Thm ``obstruction``): K -> q I, M = A^T A -> q Sigma^(-1), u_B -> delta,
  Regret(u_B) -> 2 delta^2;
* learned target (Thm ``bounded``, rho_1 < rho_2): K -> q diag(1 + b, 1 - b),
  u_T -> (c - kappa) / (c + kappa); reverse ordering rho_1 > rho_2 (App. ``scope``):
  K -> q diag(1 - b, 1 + b), u_T -> (c kappa - 1) / (c kappa + 1);
* improvement Delta_imp(c, kappa) = 2((c-1)/(c+1))^2 - 2((c-kappa)/(c+kappa))^2
  = 8 c (c^2 - kappa)(kappa - 1) / ((c + 1)^2 (c + kappa)^2) (Eq. ``gain``): positive iff 1 < kappa < c^2,
  zero regret at kappa = c;
* rescaling path (Prop. ``path``): u_h = (u_B - h) / (1 - u_B h), Regret = 2 u_h^2, and the prediction-loss
  change (eta h / 2)(c_1 rho_1 - c_2 rho_2).

Scalars in, scalars out (Python floats, or :class:`fractions.Fraction` for exact arithmetic where the
formula is rational).

Example:
    >>> c = condition_number(0.5)  # 3.0
    >>> target_action_limit(c, kappa=c), baseline_regret_limit(0.5)
    (0.0, 0.5)
"""

from __future__ import annotations

import torch

from .linear_gaussian import LinearGaussianModel

__all__ = [
    "specialization",
    "condition_number",
    "target_bound",
    "baseline_gram_limit",
    "baseline_beta_first_order",
    "baseline_action",
    "baseline_action_limit",
    "baseline_regret_limit",
    "target_gram_limit",
    "target_action_limit",
    "target_regret_limit",
    "improvement",
    "improvement_factored",
    "improvement_sign",
    "path_action",
    "path_regret",
    "path_prediction_change",
    "path_regret_threshold",
    "residual_actions",
    "residual_regret",
    "weighted_task_kappa",
]


def specialization(delta: float, rho1: float, rho2: float, tau2: float = 0.1) -> LinearGaussianModel:
    """The model of Eq. ``world``: Sigma = diag(1 +- delta), R_0 = diag(rho), g = (1, 1), d = (1, -1).

    Needs 0 < delta < 1, rho_i > 0 and 0 < tau^2 < (1 - delta^2) / 2.

    Example:
        >>> specialization(0.5, 1.0, 2.0).dim
        2
    """
    if not 0 < delta < 1:
        raise ValueError(f"delta must lie in (0, 1), got {delta}")
    if rho1 <= 0 or rho2 <= 0:
        raise ValueError("rho_1, rho_2 must be positive")
    if not 0 < tau2 < (1 - delta**2) / 2:
        raise ValueError(f"tau^2 must lie in (0, (1 - delta^2)/2 = {(1 - delta**2) / 2}), got {tau2}")
    return LinearGaussianModel(
        sigma=torch.diag(torch.tensor([1 + delta, 1 - delta], dtype=torch.float64)),
        noise_shape=torch.diag(torch.tensor([rho1, rho2], dtype=torch.float64)),
        control=torch.tensor([1.0, 1.0], dtype=torch.float64),
        action_var=tau2,
        residual=torch.tensor([1.0, -1.0], dtype=torch.float64),
        action_bound=1.0,
    )


def condition_number(delta):
    """c = cond(Sigma) = (1 + delta) / (1 - delta)."""
    return (1 + delta) / (1 - delta)


def target_bound(kappa):
    """b = (kappa - 1) / (kappa + 1): admissible 2-D targets are diag(1 +- s) with |s| <= b (Eq. ``disk``)."""
    if kappa < 1:
        raise ValueError(f"kappa must be >= 1, got {kappa}")
    return (kappa - 1) / (kappa + 1)


def baseline_gram_limit(q: float) -> torch.Tensor:
    """lim K_eta = q I (Thm ``obstruction``)."""
    return q * torch.eye(2, dtype=torch.float64)


def baseline_beta_first_order(eta, lam, q, c_n, rho1, rho2):
    """beta_eta = (c_1 - c_2) / (c_1 + c_2) = eta (rho_2 - rho_1) / (lam q c_N) + O(eta^2) (Eq. ``betaexp``)."""
    return eta * (rho2 - rho1) / (lam * q * c_n)


def baseline_action(delta, beta):
    """u_B = (m_2 - m_1) / (m_1 + m_2) = (delta - beta) / (1 - delta beta) for K = diag(c_1, c_2)."""
    return (delta - beta) / (1 - delta * beta)


def baseline_action_limit(delta):
    """lim u_B = delta (Eq. ``obstruction``)."""
    return delta


def baseline_regret_limit(delta):
    """lim Regret(u_B) = 2 delta^2 (Eq. ``obstruction``)."""
    return 2 * delta**2


def _ordering(rho1, rho2) -> int:
    if rho1 == rho2:
        raise ValueError("rho_1 = rho_2: all target orientations tie, the limit is not unique (App. scope)")
    return 1 if rho1 < rho2 else -1


def target_gram_limit(q: float, kappa: float, rho1: float, rho2: float) -> torch.Tensor:
    """lim K_{eta,T} = q diag(1 + b, 1 - b) (rho_1 < rho_2) or q diag(1 - b, 1 + b) (rho_1 > rho_2)."""
    b = target_bound(kappa) * _ordering(rho1, rho2)
    return q * torch.diag(torch.tensor([1 + b, 1 - b], dtype=torch.float64))


def target_action_limit(c, kappa, rho1: float = 1.0, rho2: float = 2.0):
    """lim u_T = (c - kappa)/(c + kappa) (rho_1 < rho_2, Eq. ``targetlimit``) or (c kappa - 1)/(c kappa + 1).

    Equal to (delta - b)/(1 - delta b), resp. (delta + b)/(1 + delta b).
    """
    if _ordering(rho1, rho2) > 0:
        return (c - kappa) / (c + kappa)
    return (c * kappa - 1) / (c * kappa + 1)


def target_regret_limit(c, kappa, rho1: float = 1.0, rho2: float = 2.0):
    """lim Regret(u_T) = 2 u_T^2 (Eq. ``targetlimit``)."""
    return 2 * target_action_limit(c, kappa, rho1, rho2) ** 2


def improvement(c, kappa):
    """Delta_imp(c, kappa) = 2((c - 1)/(c + 1))^2 - 2((c - kappa)/(c + kappa))^2 (Eq. ``gain``, first line)."""
    return 2 * ((c - 1) / (c + 1)) ** 2 - 2 * ((c - kappa) / (c + kappa)) ** 2


def improvement_factored(c, kappa):
    """Delta_imp = 8 c (c^2 - kappa)(kappa - 1) / ((c + 1)^2 (c + kappa)^2) (Eq. ``gain``, second line)."""
    return 8 * c * (c**2 - kappa) * (kappa - 1) / ((c + 1) ** 2 * (c + kappa) ** 2)


def improvement_sign(c, kappa) -> int:
    """The sign rule of Thm ``bounded``: +1 iff 1 < kappa < c^2, 0 at kappa = c^2 (or kappa = 1), else -1.

    Example:
        >>> [improvement_sign(3, k) for k in (2, 9, 10)]
        [1, 0, -1]
    """
    if c <= 1 or kappa < 1:
        raise ValueError("the sign rule needs c > 1 and kappa >= 1")
    if kappa == 1 or kappa == c**2:
        return 0
    return 1 if kappa < c**2 else -1


def path_action(u_b, h):
    """u_h = (u_B - h) / (1 - u_B h) along the target-coupled rescaling path (Prop. ``path``)."""
    if not 0 <= h < 1:
        raise ValueError(f"h must lie in [0, 1), got {h}")
    return (u_b - h) / (1 - u_b * h)


def path_regret(u_b, h):
    """Regret(u_h) = 2 ((u_B - h) / (1 - u_B h))^2 (Eq. ``pathregret``)."""
    return 2 * path_action(u_b, h) ** 2


def path_prediction_change(eta, h, c1, c2, rho1, rho2):
    """L_pred(A_h, p_h) - L_pred(A_B, p_B) = (eta h / 2)(c_1 rho_1 - c_2 rho_2) (Eq. ``pathpred``)."""
    return eta * h / 2 * (c1 * rho1 - c2 * rho2)


def path_regret_threshold(u_b):
    """The path's regret exceeds the baseline's for h > 2 u_B / (1 + u_B^2) (Prop. ``path``)."""
    return 2 * u_b / (1 + u_b**2)


def residual_actions(d1, d2, m1, m2):
    """Unconstrained task and latent optima for residual (d_1, d_2), g = (1, 1), M = diag(m_1, m_2).

    u_*^0 = -(d_1 + d_2)/2, u_z^0 = -(m_1 d_1 + m_2 d_2)/(m_1 + m_2) (App. "General residuals").
    """
    return -(d1 + d2) / 2, -(m1 * d1 + m2 * d2) / (m1 + m2)


def residual_regret(d1, d2, m1, m2, bound: float = 1.0):
    """Exact regret of the latent planner 2[(Pi(u_z^0) - u_*^0)^2 - (Pi(u_*^0) - u_*^0)^2].

    Example (the paper's tie example): M = diag(1, 2), d = (2, 3): both optima project to -1, regret 0.
        >>> residual_regret(2, 3, 1, 2)
        0.0
    """
    u_star, u_z = residual_actions(d1, d2, m1, m2)

    def proj(t):
        return min(bound, max(-bound, t))

    return 2 * ((proj(u_z) - u_star) ** 2 - (proj(u_star) - u_star) ** 2)


def weighted_task_kappa(c, gamma1, gamma2):
    """kappa_Q = c gamma_1 / gamma_2: the bound giving zero regret for the task metric diag(gamma) (App. scope)."""
    return c * gamma1 / gamma2
