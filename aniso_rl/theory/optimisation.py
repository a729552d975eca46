"""Minimise the expected joint objective of a linear encoder and predictor by gradient methods.

Shape letters: D state / latent dim.

The objective of Eqs. ``baseline`` / ``targetobjective`` / ``three_dimensional_objective``::

    L(A, P, h, Lambda) = L_pred(A, P, h) + lam Reg(Lambda^(-1/2) A Sigma A^T Lambda^(-1/2)),

with the prediction loss in closed form (:meth:`LinearGaussianModel.prediction_loss`) and Reg the
expected statistic over uniform directions (:func:`aniso_rl.theory.expected.expected_regularizer`, a
deterministic sphere rule: exact to ~1e-15 in D <= 3). Lambda = diag(v), v = D softmax(alpha), is the
:class:`aniso_rl.objectives.regularizers.GaussianTarget` parameterisation with its box constraint on
alpha (kappa = 1: the isotropic target, alpha pinned at 0).

Two optimisers: ``"lbfgsb"`` (scipy's L-BFGS-B, a projected quasi-Newton gradient method that honours
the alpha box exactly; float64 to gradient norm ~1e-10, the default because the target allocation is
selected by an O(eta) term and needs that precision as eta -> 0) and ``"adam"`` (projected Adam with
``GaussianTarget.clip_`` after every step, a cosine learning-rate decay).

Nothing here assumes the closed forms: the fits start from a random encoder and Lambda = I.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ..objectives.functional import Quadrature, lewm_quadrature
from ..objectives.regularizers import GaussianTarget
from .expected import SphereRule, expected_regularizer, sphere_rule
from .linear_gaussian import LinearGaussianModel, sym_sqrt

__all__ = ["LinearFit", "expected_objective", "fit_linear_model"]

log = logging.getLogger(__name__)


@dataclass
class LinearFit:
    """A fitted linear world model of the expected objective.

    Attributes:
        encoder: A [D, D]; pred_state: P [D, D]; pred_action: h [D] (predictor p(z, u) = P z + h u).
        variances: the target diagonal v [D] (ones for the isotropic target).
        objective, prediction_loss, regularizer: values at the fit (regularizer unweighted).
        iterations: optimiser iterations; grad_norm: final (projected) gradient norm.
    """

    encoder: Tensor
    pred_state: Tensor
    pred_action: Tensor
    variances: Tensor
    objective: float
    prediction_loss: float
    regularizer: float
    iterations: int
    grad_norm: float
    eta: float
    kappa: float

    def gram(self, model: LinearGaussianModel) -> Tensor:
        """K = (A Sigma^(1/2))^T (A Sigma^(1/2))."""
        return model.gram(self.encoder)

    def metric(self) -> Tensor:
        """M = A^T A, the state metric of Euclidean latent planning."""
        return self.encoder.T @ self.encoder

    def target_geometry(self, model: LinearGaussianModel) -> Tensor:
        """L = O^T Lambda O with A Sigma^(1/2) = O K^(1/2) (polar decomposition): the target in
        state-whitened coordinates (Section "Effect on planning geometry")."""
        b = self.encoder @ model.sigma_sqrt
        k_half = sym_sqrt(b.T @ b)
        o = b @ torch.linalg.inv(k_half)
        return o.T @ torch.diag(self.variances) @ o

    def action(self, model: LinearGaussianModel) -> Tensor:
        """The latent planner's action with the fitted predictor, from x_0 = F^(-1) d to goal 0."""
        return model.planned_action(self.encoder, self.pred_state, self.pred_action, self.eta)


def expected_objective(
    model: LinearGaussianModel,
    encoder: Tensor,
    pred_state: Tensor,
    pred_action: Tensor,
    variances: Tensor | None,
    *,
    eta: float,
    lam: float,
    n: int = 128,
    quadrature: Quadrature | None = None,
    rule: SphereRule | None = None,
    transition: Tensor | None = None,
    noise_cov: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """(total, prediction loss, Reg) of the expected objective; ``variances`` None = isotropic target.

    ``transition`` / ``noise_cov``: optional precomputed F_eta / W_eta.
    """
    pred = model.prediction_loss(encoder, pred_state, pred_action, eta, transition=transition, noise_cov=noise_cov)
    cov = model.feature_covariance(encoder)
    if variances is not None:
        s = variances.rsqrt()
        cov = s[:, None] * cov * s[None, :]
    reg = expected_regularizer(cov, n, quadrature, rule=rule)
    return pred + lam * reg, pred, reg


def fit_linear_model(
    model: LinearGaussianModel,
    eta: float,
    *,
    lam: float = 1.0,
    kappa: float = 1.0,
    n: int = 128,
    quadrature: Quadrature | None = None,
    rule_order: int | None = None,
    optimizer: str = "lbfgsb",
    max_iter: int = 20_000,
    lr: float = 1e-2,
    seed: int = 0,
) -> LinearFit:
    """Fit (A, P, h, alpha) to the expected objective at noise ``eta`` from a random start.

    Args:
        model: the training distribution.
        eta: the process-noise scale (0 < eta < ``model.max_noise()``).
        lam: the regularisation weight lambda_B / lambda_T.
        kappa: the target's condition bound (1: isotropic SIGReg target).
        n: the statistic's batch size N; quadrature: its knots (LeWM's by default).
        rule_order: the sphere rule's order (default 64 in 2-D, 24 in 3-D).
        optimizer: ``"lbfgsb"`` or ``"adam"``; max_iter: iterations; lr: Adam's peak learning rate.
        seed: the random initial encoder / predictor.

    Example:
        >>> from aniso_rl.theory.linear_gaussian_2d import specialization
        >>> fit = fit_linear_model(specialization(0.5, 1.0, 2.0), 1e-2, max_iter=2000)
        >>> bool(abs(float(fit.action(specialization(0.5, 1.0, 2.0))) - 0.5) < 0.05)  # u_B ~ delta
        True
    """
    d = model.dim
    quadrature = quadrature or lewm_quadrature(dtype=torch.float64)
    rule = sphere_rule(d, rule_order or (64 if d == 2 else 24))
    f_eta, w_eta = model.transition(eta), model.noise_cov(eta)
    gen = torch.Generator().manual_seed(int(seed))
    a0 = torch.eye(d, dtype=torch.float64) * 0.8 + 0.2 * torch.randn(d, d, generator=gen, dtype=torch.float64)
    p0 = 0.5 * torch.eye(d, dtype=torch.float64) + 0.1 * torch.randn(d, d, generator=gen, dtype=torch.float64)
    h0 = 0.1 * torch.randn(d, generator=gen, dtype=torch.float64)
    target = GaussianTarget(d, kappa).double()
    learn_target = not target.is_isotropic
    sizes = [d * d, d * d, d] + ([d] if learn_target else [])

    def unpack(x: Tensor):
        parts = torch.split(x, sizes)
        a, p, h = parts[0].view(d, d), parts[1].view(d, d), parts[2]
        v = d * torch.softmax(parts[3], 0) if learn_target else None
        return a, p, h, v

    def objective(x: Tensor):
        a, p, h, v = unpack(x)
        return expected_objective(
            model, a, p, h, v, eta=eta, lam=lam, n=n, quadrature=quadrature, rule=rule, transition=f_eta,
            noise_cov=w_eta
        )

    x0 = torch.cat([a0.reshape(-1), p0.reshape(-1), h0] + ([target.alpha.detach().clone()] if learn_target else []))
    bound = target.bound
    if optimizer == "lbfgsb":
        from scipy.optimize import minimize

        def fun(xn: np.ndarray):
            x = torch.tensor(xn, dtype=torch.float64, requires_grad=True)
            total = objective(x)[0]
            (g,) = torch.autograd.grad(total, x)
            return float(total.detach()), g.numpy().astype(np.float64)

        bounds = [(None, None)] * (2 * d * d + d) + ([(-bound, bound)] * d if learn_target else [])
        # L-BFGS-B can stop early on a line-search failure (ABNORMAL_TERMINATION_IN_LNSRCH) whose
        # occurrence depends on float summation order (BLAS threads): restart from where it stopped,
        # with a fresh curvature memory, until it converges or stops moving.
        x_cur, iterations = x0.numpy(), 0
        for _ in range(10):
            res = minimize(
                fun, x_cur, jac=True, method="L-BFGS-B", bounds=bounds,
                options={"maxiter": max_iter - iterations, "maxfun": 4 * max_iter, "ftol": 1e-16, "gtol": 1e-12,
                         "maxcor": 50},
            )
            iterations += int(res.nit)
            moved = float(np.abs(res.x - x_cur).max())
            x_cur = res.x
            log.debug("L-BFGS-B eta=%g kappa=%g: %s after %d iterations", eta, kappa, res.message, res.nit)
            # "Converged" can also mean a stall (relative reduction of f below machine precision on
            # this flat, O(eta) target direction): continue while the projected gradient is large.
            xg_np, gx = res.x, fun(res.x)[1]
            lo = np.array([b[0] if b[0] is not None else -np.inf for b in bounds])
            hi = np.array([b[1] if b[1] is not None else np.inf for b in bounds])
            pg = np.where(((xg_np <= lo + 1e-12) & (gx > 0)) | ((xg_np >= hi - 1e-12) & (gx < 0)), 0.0, gx)
            if np.abs(pg).max() < 1e-10 or moved < 1e-13 or iterations >= max_iter:
                break
        x_final = torch.tensor(x_cur, dtype=torch.float64)
    elif optimizer == "adam":
        x = x0.clone().requires_grad_(True)
        opt = torch.optim.Adam([x], lr=lr)
        sched = torch.optim.lr_scheduler.LambdaLR(
            opt, lambda i: 0.001 + 0.999 * 0.5 * (1 + math.cos(math.pi * i / max_iter))
        )
        for _ in range(max_iter):
            opt.zero_grad()
            objective(x)[0].backward()
            opt.step()
            sched.step()
            if learn_target:  # GaussianTarget.clip_: project alpha into the box after every update
                with torch.no_grad():
                    x[-d:].clamp_(-bound, bound)
        x_final = x.detach()
        iterations = max_iter
    else:
        raise ValueError(f"optimizer must be 'lbfgsb' or 'adam', got {optimizer!r}")

    xg = x_final.clone().requires_grad_(True)
    total, pred, reg = objective(xg)
    (g,) = torch.autograd.grad(total, xg)
    if learn_target:  # the projected gradient: zero the components pushing out of an active bound
        alpha, ga = x_final[-d:], g[-d:].clone()
        ga[(alpha >= bound - 1e-12) & (ga < 0)] = 0
        ga[(alpha <= -bound + 1e-12) & (ga > 0)] = 0
        g = torch.cat([g[:-d], ga])
    a, p, h, v = unpack(x_final)
    return LinearFit(
        encoder=a, pred_state=p, pred_action=h,
        variances=v if v is not None else torch.ones(d, dtype=torch.float64),
        objective=float(total.detach()), prediction_loss=float(pred.detach()), regularizer=float(reg.detach()),
        iterations=iterations, grad_norm=float(g.norm()), eta=eta, kappa=kappa,
    )
