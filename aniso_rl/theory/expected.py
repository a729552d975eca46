"""The expected finite-batch SIGReg statistic: r_N, q, c_N and the expected regulariser Reg(C).

Shape letters: D latent dim, M sphere directions, K quadrature knots.

Paper Appendix "Expected finite-batch SIGReg" (Eq. ``r``): for z ~ N(0, C) and uniform directions v,

    Reg(C) = E_v r_N(v^T C v),
    r_N(s) = sum_k w_k [1 + (N - 1) exp(-t_k^2 s) - 2 N exp(-t_k^2 (s + 1) / 2) + N exp(-t_k^2)].

r_N and its derivatives come from :mod:`aniso_rl.objectives.functional` (re-exported here). This module
adds what the analysis uses on top of them:

* ``curvature`` c_N = r_N''(q) > 0 (Lemma ``finite``),
* ``batch_threshold`` / ``min_batch_size``: r_N'(0) = S_0 - N S_1 is affine in N, so r_N'(0) < 0 exactly
  when N > S_0 / S_1 (the paper only proves the sufficient condition N >= 58 for LeWM's quadrature),
* ``sphere_rule`` and ``expected_regularizer``: Reg(C) by a deterministic rule on the sphere (D = 2:
  trapezoid in the angle; D = 3: Gauss-Legendre x trapezoid) or by Monte Carlo (any D), differentiable
  in C, and ``estimate_regularizer`` with an error estimate,
* ``hessian_form``: the Hessian of Lemma ``finite``, Eq. ``hessian``.

Example:
    >>> import torch
    >>> q = expected_statistic_minimizer(128)
    >>> reg = expected_regularizer(q * torch.eye(2, dtype=torch.float64), 128)
    >>> bool(torch.isclose(reg, expected_statistic(q, 128)))
    True
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from ..objectives.functional import (
    Quadrature,
    expected_statistic,
    expected_statistic_derivative,
    expected_statistic_minimizer,
    expected_statistic_second_derivative,
    lewm_quadrature,
)

__all__ = [
    "Quadrature",
    "lewm_quadrature",
    "expected_statistic",
    "expected_statistic_derivative",
    "expected_statistic_second_derivative",
    "expected_statistic_minimizer",
    "curvature",
    "batch_threshold",
    "min_batch_size",
    "SphereRule",
    "sphere_rule",
    "expected_regularizer",
    "RegularizerEstimate",
    "estimate_regularizer",
    "hessian_form",
    "hessian_operator",
]


def _quad64(quadrature: Quadrature | None) -> Quadrature:
    if quadrature is None:
        return lewm_quadrature(dtype=torch.float64)
    return Quadrature(quadrature.knots.to(torch.float64), quadrature.weights.to(torch.float64), quadrature.spacing)


def curvature(n: int, quadrature: Quadrature | None = None) -> float:
    """c_N = r_N''(q) at the minimiser q (Lemma ``finite``); positive whenever q exists.

    Example:
        >>> round(curvature(128), 4)
        31.6032
    """
    quadrature = _quad64(quadrature)
    q = expected_statistic_minimizer(n, quadrature)
    return float(expected_statistic_second_derivative(q, n, quadrature))


def batch_threshold(quadrature: Quadrature | None = None) -> float:
    """S_0 / S_1 such that r_N'(0) < 0 iff N > S_0 / S_1.

    From Lemma ``finite``'s derivative at s = 0 with a_k = t_k^2:
    r_N'(0) = sum_k w_k a_k [1 - N (1 - exp(-a_k / 2))] = S_0 - N S_1, S_0 = sum w a,
    S_1 = sum w a (1 - exp(-a/2)) > 0 (at least one positive-weight knot is positive).

    Example:
        >>> round(batch_threshold(), 4)  # LeWM's quadrature: already N = 2 satisfies r_N'(0) < 0
        1.573
    """
    quadrature = _quad64(quadrature)
    a, w = quadrature.knots**2, quadrature.weights
    s0 = float((w * a).sum())
    s1 = float((w * a * (1 - torch.exp(-a / 2))).sum())
    if s1 <= 0:
        raise ValueError("the quadrature has no positive-weight positive knot: r_N'(0) = S_0 >= 0 for all N")
    return s0 / s1


def min_batch_size(quadrature: Quadrature | None = None) -> int:
    """The smallest integer N >= 1 with r_N'(0) < 0 (not yet Lemma ``finite``'s N > 2 requirement).

    Example:
        >>> min_batch_size()
        2
    """
    return int(math.floor(batch_threshold(quadrature))) + 1


class SphereRule(NamedTuple):
    """Directions ``v`` [M, D] (unit rows) and weights [M] (summing to 1) for E_v over S^{D-1}."""

    directions: Tensor
    weights: Tensor


def sphere_rule(
    dim: int,
    order: int = 64,
    *,
    method: str = "auto",
    seed: int = 0,
    dtype: torch.dtype = torch.float64,
    device: torch.device | str | None = None,
) -> SphereRule:
    """A rule for the uniform expectation over the unit sphere S^{D-1}.

    Args:
        dim: D.
        order: D = 2: M = order angles; D = 3: order Gauss-Legendre nodes in cos(theta) times
            2 * order azimuths; Monte Carlo: M = order directions.
        method: ``"auto"`` (deterministic for D <= 3, Monte Carlo otherwise), ``"deterministic"`` or
            ``"monte_carlo"``.
        seed: seed of the Monte Carlo directions.

    The integrands here are even in v (they depend on v^T C v), so D = 2 uses the half circle:
    theta_j = pi (j + 1/2) / M, which integrates trigonometric polynomials in 2 theta of degree < M
    exactly (spectral accuracy for the smooth r_N(v^T C v)).

    Example:
        >>> rule = sphere_rule(3, 8)
        >>> rule.directions.shape, round(float(rule.weights.sum()), 12)
        (torch.Size([128, 3]), 1.0)
    """
    if dim < 1:
        raise ValueError(f"dim must be >= 1, got {dim}")
    if order < 1:
        raise ValueError(f"order must be >= 1, got {order}")
    if method == "auto":
        method = "deterministic" if dim <= 3 else "monte_carlo"
    if method == "deterministic":
        if dim == 1:
            v, w = np.ones((1, 1)), np.ones(1)
        elif dim == 2:
            theta = np.pi * (np.arange(order) + 0.5) / order
            v = np.stack([np.cos(theta), np.sin(theta)], axis=1)
            w = np.full(order, 1.0 / order)
        elif dim == 3:
            z, wz = np.polynomial.legendre.leggauss(order)  # nodes in cos(theta), weights sum to 2
            phi = 2 * np.pi * np.arange(2 * order) / (2 * order)
            zz, pp = np.meshgrid(z, phi, indexing="ij")
            rho = np.sqrt(1 - zz**2)
            v = np.stack([rho * np.cos(pp), rho * np.sin(pp), zz], axis=-1).reshape(-1, 3)
            w = (np.repeat(wz / 2, 2 * order) / (2 * order)).reshape(-1)
        else:
            raise ValueError(f"no deterministic sphere rule for D = {dim} > 3: use method='monte_carlo'")
        return SphereRule(torch.as_tensor(v, dtype=dtype, device=device),
                          torch.as_tensor(w, dtype=dtype, device=device))
    if method == "monte_carlo":
        gen = torch.Generator().manual_seed(int(seed))
        g = torch.randn(order, dim, generator=gen, dtype=torch.float64)
        v = g / g.norm(dim=1, keepdim=True)
        return SphereRule(v.to(dtype=dtype, device=device),
                          torch.full((order,), 1.0 / order, dtype=dtype, device=device))
    raise ValueError(f"method must be 'auto', 'deterministic' or 'monte_carlo', got {method!r}")


def _check_cov(cov: Tensor) -> Tensor:
    cov = torch.as_tensor(cov)
    if cov.ndim < 2 or cov.shape[-1] != cov.shape[-2]:
        raise ValueError(f"covariance must be [..., D, D], got shape {tuple(cov.shape)}")
    return cov


def expected_regularizer(
    cov: Tensor,
    n: int,
    quadrature: Quadrature | None = None,
    *,
    rule: SphereRule | None = None,
    order: int = 64,
) -> Tensor:
    """Reg(C) = E_v r_N(v^T C v) (paper Eq. ``r``), differentiable in ``cov``.

    Args:
        cov: covariance C [..., D, D] (symmetric PSD; any leading batch shape).
        n: batch size N of the statistic.
        quadrature: the statistic's knots and weights (default: LeWM's, in float64).
        rule: the sphere rule (default: ``sphere_rule(D, order)``, deterministic for D <= 3).

    Returns:
        Reg(C) [...], float64.

    Example:
        >>> c = torch.diag(torch.tensor([1.5, 0.5], dtype=torch.float64))
        >>> float(expected_regularizer(c, 128)) > float(expected_regularizer(torch.eye(2).double(), 128))
        True
    """
    cov = _check_cov(cov).to(torch.float64)
    rule = rule or sphere_rule(cov.shape[-1], order, dtype=torch.float64, device=cov.device)
    v = rule.directions.to(cov)
    s = torch.einsum("md,...de,me->...m", v, cov, v)  # projected variances v^T C v [..., M]
    return expected_statistic(s, n, _quad64(quadrature)) @ rule.weights.to(cov)


class RegularizerEstimate(NamedTuple):
    """Reg(C) and an estimate of its absolute error (rule refinement or Monte Carlo standard error)."""

    value: float
    error: float
    num_directions: int
    method: str


def estimate_regularizer(
    cov: Tensor,
    n: int,
    quadrature: Quadrature | None = None,
    *,
    method: str = "auto",
    order: int | None = None,
    seed: int = 0,
) -> RegularizerEstimate:
    """Reg(C) with an error estimate.

    Deterministic rules (D <= 3): the error estimate is |Reg_order - Reg_(order/2)| (a conservative
    estimate for the rapidly converging rules). Monte Carlo (any D): the standard error of the mean over
    ``order`` directions (default 100 000).

    Example:
        >>> est = estimate_regularizer(torch.eye(4).double() * 0.9, 128)  # Monte Carlo for D = 4
        >>> est.method, est.error < 1e-2
        ('monte_carlo', True)
    """
    cov = _check_cov(cov).to(torch.float64)
    if cov.ndim != 2:
        raise ValueError("estimate_regularizer takes one [D, D] covariance")
    dim = cov.shape[-1]
    if method == "auto":
        method = "deterministic" if dim <= 3 else "monte_carlo"
    if method == "deterministic":
        order = order or (64 if dim == 2 else 32)
        fine = expected_regularizer(cov, n, quadrature, rule=sphere_rule(dim, order, method=method))
        coarse = expected_regularizer(cov, n, quadrature, rule=sphere_rule(dim, max(order // 2, 1), method=method))
        m = order if dim == 2 else 2 * order * order
        return RegularizerEstimate(float(fine), float((fine - coarse).abs()), m, method)
    if method == "monte_carlo":
        order = order or 100_000
        rule = sphere_rule(dim, order, method=method, seed=seed)
        s = torch.einsum("md,de,me->m", rule.directions, cov, rule.directions)
        vals = expected_statistic(s, n, _quad64(quadrature))
        return RegularizerEstimate(float(vals.mean()), float(vals.std() / math.sqrt(order)), order, method)
    raise ValueError(f"method must be 'auto', 'deterministic' or 'monte_carlo', got {method!r}")


def hessian_form(sym: Tensor, c_n: float) -> Tensor:
    """D^2 Reg(q I)[E, E] = c_N / (D (D + 2)) [(tr E)^2 + 2 tr(E^2)] (Lemma ``finite``, Eq. ``hessian``).

    Example:
        >>> float(hessian_form(torch.eye(2).double(), 8.0))  # 8 / 8 * (4 + 4)
        8.0
    """
    sym = torch.as_tensor(sym, dtype=torch.float64)
    d = sym.shape[-1]
    tr = torch.diagonal(sym, dim1=-2, dim2=-1).sum(-1)
    tr2 = (sym * sym.transpose(-1, -2)).sum((-2, -1))
    return c_n / (d * (d + 2)) * (tr**2 + 2 * tr2)


def hessian_operator(sym: Tensor, c_n: float) -> Tensor:
    """The Hessian as an operator: E -> c_N / (D (D + 2)) [tr(E) I + 2 E] (D = 2: c_N / 8 [...])."""
    sym = torch.as_tensor(sym, dtype=torch.float64)
    d = sym.shape[-1]
    tr = torch.diagonal(sym, dim1=-2, dim2=-1).sum(-1)[..., None, None]
    return c_n / (d * (d + 2)) * (tr * torch.eye(d, dtype=sym.dtype, device=sym.device) + 2 * sym)
