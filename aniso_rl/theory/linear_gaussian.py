"""The linear Gaussian reset model of the analysis, with its prediction loss and planner in closed form.

Shape letters: D state / latent dim. One scalar action (as in the paper's specialisations).

Paper Appendix "Transition construction and prediction reduction" (Eqs. ``world``,
``transition_construction``, ``predictionbound``) and Appendix "Two training distributions"::

    x' = F_eta x + g u + xi,   x ~ N(0, Sigma),  u ~ N(0, tau^2),  xi ~ N(0, W_eta),
    W_eta = eta Sigma^(1/2) R Sigma^(1/2),   F_eta = (Sigma - tau^2 g g^T - W_eta)^(1/2) Sigma^(-1/2),

so that x' ~ N(0, Sigma) again. R is the state-whitened noise shape. Evaluation: x_0 = F_eta^(-1) d, goal
0, u in [-u_bar, u_bar]; the terminal conditional mean is d + g u and the task cost is Euclidean.

Everything is float64 and differentiable in the encoder / predictor parameters, so the expected
objective can be minimised by gradient methods (see :mod:`aniso_rl.theory.optimisation`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = [
    "sym_sqrt",
    "sym_inv_sqrt",
    "LinearGaussianModel",
    "isotropic_gram_first_order",
]


def sym_sqrt(mat: Tensor) -> Tensor:
    """The symmetric PSD square root of a symmetric PSD matrix [..., D, D] (eigenvalues clamped at 0)."""
    evals, evecs = torch.linalg.eigh(mat)
    return (evecs * evals.clamp_min(0).sqrt().unsqueeze(-2)) @ evecs.transpose(-1, -2)


def sym_inv_sqrt(mat: Tensor) -> Tensor:
    """The inverse symmetric square root of a symmetric positive-definite matrix [..., D, D]."""
    evals, evecs = torch.linalg.eigh(mat)
    if bool((evals <= 0).any()):
        raise ValueError("matrix is not positive definite")
    return (evecs * evals.rsqrt().unsqueeze(-2)) @ evecs.transpose(-1, -2)


def _f64(x) -> Tensor:
    return torch.as_tensor(x, dtype=torch.float64)


@dataclass(frozen=True)
class LinearGaussianModel:
    """The reset model x' = F_eta x + g u + xi with a covariance-preserving transition.

    Args:
        sigma: state covariance Sigma [D, D] (positive definite).
        noise_shape: state-whitened noise covariance R [D, D] (positive definite).
        control: g [D].
        action_var: training action variance tau^2; needs tau^2 g^T Sigma^(-1) g < 1.
        residual: d [D], the terminal conditional mean at u = 0 from the evaluation state.
        action_bound: u_bar, planning actions lie in [-u_bar, u_bar].

    Example:
        >>> m = LinearGaussianModel(torch.diag(torch.tensor([1.5, 0.5])), torch.diag(torch.tensor([1., 2.])),
        ...                         torch.tensor([1., 1.]), 0.1, torch.tensor([1., -1.]))
        >>> F = m.transition(0.01)
        >>> cov = F @ m.sigma @ F.T + m.action_var * torch.outer(m.control, m.control) + m.noise_cov(0.01)
        >>> bool(torch.allclose(cov, m.sigma))
        True
    """

    sigma: Tensor
    noise_shape: Tensor
    control: Tensor
    action_var: float
    residual: Tensor
    action_bound: float = 1.0

    def __post_init__(self):
        for name in ("sigma", "noise_shape", "control", "residual"):
            object.__setattr__(self, name, _f64(getattr(self, name)))
        d = self.sigma.shape[-1]
        if self.sigma.shape != (d, d) or self.noise_shape.shape != (d, d):
            raise ValueError("sigma and noise_shape must be [D, D]")
        if self.control.shape != (d,) or self.residual.shape != (d,):
            raise ValueError("control and residual must be [D]")
        if (bool((torch.linalg.eigvalsh(self.sigma) <= 0).any())
                or bool((torch.linalg.eigvalsh(self.noise_shape) <= 0).any())):
            raise ValueError("sigma and noise_shape must be positive definite")
        gsg = float(self.control @ torch.linalg.solve(self.sigma, self.control))
        if not 0 < self.action_var * gsg < 1:
            raise ValueError(f"need 0 < tau^2 g^T Sigma^-1 g < 1, got {self.action_var * gsg}")

    @property
    def dim(self) -> int:
        return self.sigma.shape[-1]

    @property
    def sigma_sqrt(self) -> Tensor:
        return sym_sqrt(self.sigma)

    def noise_cov(self, eta: float) -> Tensor:
        """W_eta = eta Sigma^(1/2) R Sigma^(1/2) [D, D]."""
        s = self.sigma_sqrt
        return eta * s @ self.noise_shape @ s

    def max_noise(self) -> float:
        """sup eta for which Sigma - tau^2 g g^T - W_eta stays positive definite."""
        si = sym_inv_sqrt(self.sigma)
        ghat = si @ self.control
        base = torch.eye(self.dim, dtype=torch.float64) - self.action_var * torch.outer(ghat, ghat)
        ri = sym_inv_sqrt(self.noise_shape)
        return float(torch.linalg.eigvalsh(ri @ base @ ri).min())

    def transition(self, eta: float) -> Tensor:
        """F_eta = (Sigma - tau^2 g g^T - W_eta)^(1/2) Sigma^(-1/2) (Eq. ``transition_construction``)."""
        if not 0 <= eta < self.max_noise():
            raise ValueError(f"eta must lie in [0, {self.max_noise():.4g}), got {eta}")
        inner = self.sigma - self.action_var * torch.outer(self.control, self.control) - self.noise_cov(eta)
        return sym_sqrt(inner) @ sym_inv_sqrt(self.sigma)

    def evaluation_state(self, eta: float) -> Tensor:
        """x_0 = F_eta^(-1) d [D], so that F_eta x_0 = d."""
        return torch.linalg.solve(self.transition(eta), self.residual)

    # --- training objective pieces -------------------------------------------------------------------
    def gram(self, encoder: Tensor) -> Tensor:
        """K = (A Sigma^(1/2))^T (A Sigma^(1/2)) [D, D]: the encoder Gram in state-whitened coordinates."""
        b = encoder @ self.sigma_sqrt
        return b.transpose(-1, -2) @ b

    def feature_covariance(self, encoder: Tensor) -> Tensor:
        """A Sigma A^T [D, D]: the covariance of the features z = A x."""
        return encoder @ self.sigma @ encoder.transpose(-1, -2)

    def prediction_loss(
        self,
        encoder: Tensor,
        pred_state: Tensor,
        pred_action: Tensor,
        eta: float,
        *,
        transition: Tensor | None = None,
        noise_cov: Tensor | None = None,
    ) -> Tensor:
        """L_pred = 1/2 E||P A x + h u - A x'||^2 in closed form (Eq. ``predictionbound``).

        = 1/2 tr((P A - A F) Sigma (P A - A F)^T) + tau^2/2 ||h - A g||^2 + 1/2 tr(A W_eta A^T),
        for a predictor p(z, u) = P z + h u. Its minimum over (P, h) is (eta / 2) tr(K R).
        ``transition`` / ``noise_cov`` may pass precomputed F_eta / W_eta (inside optimisation loops).
        """
        f = self.transition(eta) if transition is None else transition
        w = self.noise_cov(eta) if noise_cov is None else noise_cov
        e = pred_state @ encoder - encoder @ f
        act = pred_action - encoder @ self.control
        noise = encoder @ w @ encoder.transpose(-1, -2)
        return 0.5 * (e @ self.sigma * e).sum() + 0.5 * self.action_var * act.square().sum() + 0.5 * torch.trace(noise)

    def exact_predictor(self, encoder: Tensor, eta: float) -> tuple[Tensor, Tensor]:
        """The encoded conditional-mean predictor P = A F A^(-1), h = A g (Eq. ``bayes``)."""
        f = self.transition(eta)
        return encoder @ f @ torch.linalg.inv(encoder), encoder @ self.control

    # --- planning and regret -------------------------------------------------------------------------
    def project(self, u: Tensor | float) -> Tensor:
        """Pi: the projection onto [-u_bar, u_bar]."""
        return _f64(u).clamp(-self.action_bound, self.action_bound)

    def metric_action(self, metric: Tensor) -> Tensor:
        """argmin_u (d + g u)^T M (d + g u) over [-u_bar, u_bar] = Pi(-g^T M d / g^T M g)."""
        metric = _f64(metric)
        return self.project(-(self.control @ metric @ self.residual) / (self.control @ metric @ self.control))

    def planned_action(self, encoder: Tensor, pred_state: Tensor, pred_action: Tensor, eta: float) -> Tensor:
        """argmin_u ||p(A x_0, u) - A x_g||^2 with x_g = 0 for the given linear predictor p = (P, h)."""
        z0 = pred_state @ encoder @ self.evaluation_state(eta)
        return self.project(-(pred_action @ z0) / (pred_action @ pred_action))

    def task_regret(self, u: Tensor | float) -> Tensor:
        """J_*(u) - min J_* for J_*(u) = ||d + g u||^2 + const (Eq. ``task``; 2 u^2 when g^T d = 0, |g|^2 = 2).

        = |g|^2 [(u - u_0)^2 - (Pi(u_0) - u_0)^2] with u_0 = -g^T d / |g|^2.
        """
        gg = self.control @ self.control
        u0 = -(self.control @ self.residual) / gg
        return gg * ((_f64(u) - u0) ** 2 - (self.project(u0) - u0) ** 2)


def isotropic_gram_first_order(noise_shape: Tensor, eta: float, lam: float, q: float, c_n: float) -> Tensor:
    """K_eta = q I - eta D / (4 lam c_N) [(D + 2) R - tr(R) I] + O(eta^2).

    The implicit-function expansion of the isotropic reduced optimum (eta/2) tr(K R) + lam Reg(K):
    stationarity (eta/2) R + lam H[K - q I] = 0 with Lemma ``finite``'s Hessian operator
    H[E] = c_N / (D (D + 2)) [tr(E) I + 2 E]. For D = 2 this is Eq. ``Kexp``:
    q I - eta / (lam c_N) (2 R_0 - tr(R_0) I / 2).

    Example:
        >>> K = isotropic_gram_first_order(torch.diag(torch.tensor([1., 2.])), 0.01, 1.0, 0.98, 31.6)
        >>> bool(0.98 > K[0, 0] > K[1, 1])  # shrinks, most along the noisier whitened direction
        True
    """
    r = _f64(noise_shape)
    d = r.shape[-1]
    eye = torch.eye(d, dtype=torch.float64)
    return q * eye - eta * d / (4 * lam * c_n) * ((d + 2) * r - torch.trace(r) * eye)
