"""Admissible target spectra and the prediction-driven spectrum selector.

Paper Corollary ``boundaries`` (spectral bounds of T_{D,kappa}), Proposition ``target_spectrum`` and
Eqs. ``rank_selector`` / ``second_order_selector`` (phi_m / psi_m with the tie-break), and Appendix
"Two training distributions with different selected spectra" (the two 3-D models).

For R with eigenvalues r_1 <= ... <= r_D and kappa > 1, the limiting target in state-whitened coordinates
is two-level, L = a_m [I + (kappa - 1) P], rank P = m, with the upper variance kappa a_m on the m
lowest-noise directions, where

    a_m = D / (D + m (kappa - 1)),
    phi_m = a_m [tr R + (kappa - 1) sum_{i<=m} r_i]              (= tr(L R), minimised),
    psi_m = a_m^2 [kappa^2 sum_{i<=m} r_i^2 + sum_{i>m} r_i^2]    (= tr((L R)^2), maximised among ties).

The scalar functions accept Python numbers or :class:`fractions.Fraction` (exact arithmetic).

Example:
    >>> from fractions import Fraction as Fr
    >>> r = [Fr(1), Fr(2), Fr(4)]
    >>> [phi(r, Fr(2), m) for m in (1, 2)], [psi(r, Fr(2), m) for m in (1, 2)]
    ([Fraction(6, 1), Fraction(6, 1)], [Fraction(27, 2), Fraction(324, 25)])
    >>> select_rank(r, Fr(2)).rank
    1
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import torch
from torch import Tensor

from .linear_gaussian import LinearGaussianModel, sym_sqrt

__all__ = [
    "variance_bounds",
    "effective_dimension",
    "effective_dimension_bound",
    "is_admissible",
    "two_level_spectrum",
    "spectrum_vertices",
    "trace_cost",
    "phi",
    "psi",
    "RankSelection",
    "select_rank",
    "selected_target",
    "aligned_target",
    "two_spectrum_models",
]


def variance_bounds(dim: int, kappa):
    """D / (1 + (D - 1) kappa) <= v_i <= D kappa / (kappa + D - 1) on T_{D,kappa} (Eq. ``dim``).

    Example:
        >>> variance_bounds(2, 3)  # 2-D: the floor is 2 / (kappa + 1)
        (0.5, 1.5)
    """
    if dim < 1 or kappa < 1:
        raise ValueError("need D >= 1 and kappa >= 1")
    return dim / (1 + (dim - 1) * kappa), dim * kappa / (kappa + dim - 1)


def effective_dimension(variances) -> float:
    """d_eff = (tr Lambda)^2 / tr(Lambda^2) for Lambda = diag(variances)."""
    v = torch.as_tensor(variances, dtype=torch.float64)
    return float(v.sum() ** 2 / v.square().sum())


def effective_dimension_bound(dim: int, kappa):
    """d_eff >= 4 kappa D / (kappa + 1)^2 on T_{D,kappa} (Eq. ``dim``); 8 D / 9 at kappa = 2.

    Equality iff D / (kappa + 1) is an integer and the spectrum is two-level with that many upper values.
    """
    return 4 * kappa * dim / (kappa + 1) ** 2


def is_admissible(variances, kappa, *, tol: float = 1e-9) -> bool:
    """Lambda = diag(v) in T_{D,kappa}: v > 0, sum v = D, max v / min v <= kappa (Eq. ``family``)."""
    v = torch.as_tensor(variances, dtype=torch.float64)
    if bool((v <= 0).any()):
        return False
    return abs(float(v.sum()) - v.numel()) <= tol * v.numel() and float(v.max() / v.min()) <= kappa * (1 + tol)


def two_level_spectrum(dim: int, kappa, m: int) -> list:
    """The two-level spectrum (kappa a_m [m times], a_m [D - m times]), a_m = D / (D + m (kappa - 1))."""
    if not 1 <= m < dim:
        raise ValueError(f"m must lie in [1, D - 1], got m = {m}, D = {dim}")
    a = _lower(dim, kappa, m, _exact(kappa))
    return [kappa * a] * m + [a] * (dim - m)


def spectrum_vertices(dim: int, kappa) -> list[list]:
    """Vertices of the sorted-spectrum polytope {v_1 >= ... >= v_D, sum v = D, v_1 <= kappa v_D}.

    They are (1, ..., 1) and the D - 1 two-level spectra; for D = 3, kappa = 2: (1,1,1), (3/2,3/4,3/4),
    (6/5,6/5,3/5) (App. "Two training distributions").
    """
    one = Fraction(1) if _exact(kappa) else 1.0
    return [[one] * dim] + [two_level_spectrum(dim, kappa, m) for m in range(1, dim)]


def trace_cost(spectrum, noise_eigenvalues):
    """tr(L R) for L and R diagonal in the same basis: sum_i v_i r_i (pair the lists in order)."""
    if len(spectrum) != len(noise_eigenvalues):
        raise ValueError("spectrum and noise eigenvalues must have the same length")
    return sum(v * r for v, r in zip(spectrum, noise_eigenvalues))


def _exact(*xs) -> bool:
    return all(isinstance(x, (int, Fraction)) and not isinstance(x, bool) for x in xs)


def _lower(dim: int, kappa, m: int, exact: bool):
    """a_m = D / (D + m (kappa - 1)), as a Fraction when the inputs are exact."""
    return Fraction(dim) / (dim + m * (kappa - 1)) if exact else dim / (dim + m * (kappa - 1))


def _check(r, kappa, m):
    if not kappa > 1:
        raise ValueError(f"the selector needs kappa > 1, got {kappa}")
    if not 1 <= m < len(r):
        raise ValueError(f"m must lie in [1, D - 1], got {m} for D = {len(r)}")
    if any(r[i] > r[i + 1] for i in range(len(r) - 1)):
        raise ValueError("noise eigenvalues must be sorted ascending (r_1 <= ... <= r_D)")


def phi(r, kappa, m: int):
    """phi_m = a_m [tr R + (kappa - 1) sum_{i<=m} r_i] (Eq. ``rank_selector``), r sorted ascending."""
    _check(r, kappa, m)
    dim = len(r)
    a = _lower(dim, kappa, m, _exact(kappa, *r))
    return a * (sum(r) + (kappa - 1) * sum(r[:m]))


def psi(r, kappa, m: int):
    """psi_m = a_m^2 [kappa^2 sum_{i<=m} r_i^2 + sum_{i>m} r_i^2] (Eq. ``second_order_selector``)."""
    _check(r, kappa, m)
    dim = len(r)
    a = _lower(dim, kappa, m, _exact(kappa, *r))
    return a**2 * (kappa**2 * sum(x * x for x in r[:m]) + sum(x * x for x in r[m:]))


@dataclass(frozen=True)
class RankSelection:
    """The selected multiplicity of the larger target variance.

    Attributes:
        rank: the selected m (``None`` when phi and psi both tie: higher-order terms decide).
        phi: phi_1 .. phi_{D-1}; psi: psi_1 .. psi_{D-1}.
        phi_ties: the indices minimising phi (more than one: the psi tie-break was used).
        spectrum: the selected two-level spectrum, upper values first (aligned with r ascending).
        unique_limit: a unique minimiser and r_m < r_{m+1} (Prop. ``target_spectrum``: the target
            geometry then converges).
    """

    rank: int | None
    phi: tuple
    psi: tuple
    phi_ties: tuple
    spectrum: tuple | None
    unique_limit: bool


def select_rank(r, kappa, *, rel_tol: float = 1e-12) -> RankSelection:
    """Prop. ``target_spectrum``: minimise phi_m; among ties maximise psi_m.

    Args:
        r: the eigenvalues of R, sorted ascending (numbers or Fractions; Fractions compare exactly).
        kappa: the anisotropy bound (> 1).
        rel_tol: float ties within this relative tolerance count as ties (ignored for Fractions).

    Example (App. "Two training distributions"):
        >>> select_rank([1, 10, 11], 2).rank, select_rank([1, 2, 10], 2).rank
        (1, 2)
    """
    r = list(r)
    ms = range(1, len(r))
    phis = [phi(r, kappa, m) for m in ms]
    psis = [psi(r, kappa, m) for m in ms]
    exact = _exact(kappa, *r)

    def close(x, y):
        return x == y if exact else abs(x - y) <= rel_tol * max(abs(x), abs(y), 1e-300)

    best = min(phis)
    ties = [m for m, p in zip(ms, phis) if close(p, best)]
    if len(ties) == 1:
        rank = ties[0]
    else:
        best_psi = max(psis[m - 1] for m in ties)
        psi_ties = [m for m in ties if close(psis[m - 1], best_psi)]
        rank = psi_ties[0] if len(psi_ties) == 1 else None
    unique = rank is not None and r[rank - 1] < r[rank]
    spectrum = tuple(two_level_spectrum(len(r), kappa, rank)) if rank is not None else None
    return RankSelection(rank, tuple(phis), tuple(psis), tuple(ties), spectrum, unique)


def selected_target(noise_shape: Tensor, kappa: float) -> Tensor:
    """The limiting target geometry L_* [D, D] for a symmetric R: kappa a_m on the m lowest-noise
    eigendirections of R, a_m elsewhere (Prop. ``target_spectrum``; raises if the limit is not unique).

    Example:
        >>> L = selected_target(torch.diag(torch.tensor([1., 10., 11.])), 2.0)
        >>> torch.diagonal(L).tolist()
        [1.5, 0.75, 0.75]
    """
    r_mat = torch.as_tensor(noise_shape, dtype=torch.float64)
    evals, evecs = torch.linalg.eigh(r_mat)  # ascending
    sel = select_rank(evals.tolist(), float(kappa))
    if not sel.unique_limit:
        raise ValueError(f"the selected target is not unique for R eigenvalues {evals.tolist()} (ties: {sel})")
    spec = torch.tensor(sel.spectrum, dtype=torch.float64)
    return (evecs * spec) @ evecs.T


def aligned_target(sigma: Tensor, task_metric: Tensor | None = None) -> Tensor:
    """L_Q = D Sigma^(1/2) Q Sigma^(1/2) / tr(Sigma Q) (Eq. ``target_alignment``); Q = I: D Sigma / tr Sigma.

    The target geometry whose limiting metric q Sigma^(-1/2) L Sigma^(-1/2) is proportional to Q.
    """
    sigma = torch.as_tensor(sigma, dtype=torch.float64)
    q_mat = (torch.eye(sigma.shape[-1], dtype=torch.float64) if task_metric is None
             else torch.as_tensor(task_metric, dtype=torch.float64))
    s = sym_sqrt(sigma)
    return sigma.shape[-1] * s @ q_mat @ s / torch.trace(sigma @ q_mat)


def two_spectrum_models(tau2: float = 0.1) -> tuple[LinearGaussianModel, LinearGaussianModel]:
    """The two 3-D training distributions of App. "Two training distributions" (Eq. ``two_models``).

    Model 1: R = diag(1, 10, 11), Sigma = diag(3/2, 3/4, 3/4), g = (1, 1, 0), d = (1, -1, 0).
    Model 2: R = diag(1, 2, 10),  Sigma = diag(6/5, 6/5, 3/5), g = (0, 1, 1), d = (0, 1, -1).
    At kappa = 2 the selected targets are L_j = Sigma_j (one upper direction, resp. two), so the learned
    metric tends to q I and the limiting regret is 0 (Prop. ``adaptive_spectrum``).

    Example:
        >>> m1, m2 = two_spectrum_models()
        >>> torch.diagonal(m2.sigma).tolist()
        [1.2, 1.2, 0.6]
    """

    def diag(*x):
        return torch.diag(torch.tensor(x, dtype=torch.float64))

    def vec(*x):
        return torch.tensor(x, dtype=torch.float64)

    m1 = LinearGaussianModel(diag(1.5, 0.75, 0.75), diag(1.0, 10.0, 11.0), vec(1, 1, 0), tau2, vec(1, -1, 0))
    m2 = LinearGaussianModel(diag(1.2, 1.2, 0.6), diag(1.0, 2.0, 10.0), vec(0, 1, 1), tau2, vec(0, 1, -1))
    return m1, m2
