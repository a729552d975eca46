"""The expected finite-batch statistic: r_N, q, c_N, Reg(C) and Lemma ``finite``'s Hessian."""

import math

import pytest
import torch

from aniso_rl.objectives.functional import epps_pulley_statistic, sample_directions
from aniso_rl.theory import expected as ex

Q64 = ex.lewm_quadrature(dtype=torch.float64)


def test_paper_sufficient_condition_n_ge_58():
    # App. "Expected finite-batch SIGReg": 1 - exp(-t_k^2/2) >= 9/521 at every positive knot, and 58 * 9 > 521,
    # so every nonzero summand of r_N'(0) is negative for N >= 58.
    t = Q64.knots[1:]
    assert bool((1 - torch.exp(-(t**2) / 2) >= 9 / 521).all())
    assert 58 * 9 > 521 and 57 * 9 < 521
    vals = torch.stack([ex.expected_statistic_derivative(0.0, n, Q64) for n in range(58, 3000, 11)])
    assert bool((vals < 0).all())


def test_smallest_batch_with_negative_slope_is_two():
    # r_N'(0) = S0 - N S1 is affine in N: the sufficient N >= 58 is far from sharp for LeWM's quadrature.
    thr = ex.batch_threshold(Q64)
    assert 1.0 < thr < 2.0
    assert ex.min_batch_size(Q64) == 2
    assert float(ex.expected_statistic_derivative(0.0, 1, Q64)) > 0
    assert float(ex.expected_statistic_derivative(0.0, 2, Q64)) < 0
    # affine in N: the slope check from three points
    r = [float(ex.expected_statistic_derivative(0.0, n, Q64)) for n in (10, 20, 30)]
    # 17-term float64 sums of size |r| <= 44 differenced to 15.5: ~17 eps x 3 = 1e-14 (measured 0) -> rel 1e-12
    assert r[2] - r[1] == pytest.approx(r[1] - r[0], rel=1e-12)
    slope = (r[1] - r[0]) / 10
    # the root of the affine map is S0/S1; float error ~ eps |r| = 3e-15 (measured 1.8e-15) -> abs 1e-9
    assert r[0] + (thr - 10) * slope == pytest.approx(0.0, abs=1e-9)


def test_q_and_curvature_n128():
    q = ex.expected_statistic_minimizer(128, Q64)
    assert 0 < q < 1
    # the reference has 7 decimals (rounding <= 5e-8; measured 3.9e-8); bisection tol 1e-14
    assert q == pytest.approx(0.9844347, abs=1e-6)
    # r'(q) = c_N (q - q*) + float noise: c_N x bisection tol 1e-14 = 3e-13, noise ~ eps x sum|terms| ~ 1e-13
    # (measured 4.3e-14)
    assert abs(float(ex.expected_statistic_derivative(q, 128, Q64))) < 1e-9
    c = ex.curvature(128, Q64)
    assert c > 0 and c == pytest.approx(float(ex.expected_statistic_second_derivative(q, 128, Q64)))  # same formula
    # q is the global minimiser of r_N on [0, inf); r's float noise ~ eps x sum|terms| (~640) = 1.4e-13 < 1e-12
    s = torch.linspace(0, 5, 2001, dtype=torch.float64)
    assert float(ex.expected_statistic(s, 128, Q64).min()) >= float(ex.expected_statistic(q, 128, Q64)) - 1e-12


def test_derivatives_match_finite_differences():
    # central differences, h = 1e-5: truncation h^2 r'''/6 and rounding eps |r| / h, both ~1e-10 relative
    # (measured 2.9e-10, 1.5e-10) -> rel 1e-7
    s, h = 0.7, 1e-5
    r = lambda x: float(ex.expected_statistic(x, 64, Q64))  # noqa: E731
    assert float(ex.expected_statistic_derivative(s, 64, Q64)) == pytest.approx((r(s + h) - r(s - h)) / (2 * h), rel=1e-7)
    d = lambda x: float(ex.expected_statistic_derivative(x, 64, Q64))  # noqa: E731
    assert float(ex.expected_statistic_second_derivative(s, 64, Q64)) == pytest.approx((d(s + h) - d(s - h)) / (2 * h), rel=1e-7)


@pytest.mark.parametrize("dim", [2, 3])
def test_hessian_formula_lemma1(dim):
    # Eq. hessian: D^2 Reg(qI)[E, E] = c_N / (D (D + 2)) [(tr E)^2 + 2 tr(E^2)], by a central second difference.
    n = 128
    q, c = ex.expected_statistic_minimizer(n, Q64), ex.curvature(n, Q64)
    gen = torch.Generator().manual_seed(dim)
    rule = ex.sphere_rule(dim, 64 if dim == 2 else 24)
    eye = torch.eye(dim, dtype=torch.float64)
    for _ in range(3):
        e = torch.randn(dim, dim, generator=gen, dtype=torch.float64)
        e = e + e.T
        f = lambda s: float(ex.expected_regularizer(q * eye + s * e, n, Q64, rule=rule))  # noqa: E731
        h = 1e-3
        numeric = (f(h) - 2 * f(0.0) + f(-h)) / h**2
        # second difference: truncation h^2 f''''/12 (measured 0.9-3.2e-6 relative), rounding 4 eps |f| / h^2
        # = 1e-9, sphere-rule error <= 8e-14 (vs a rule of twice the order) -> rel 1e-5
        assert numeric == pytest.approx(float(ex.hessian_form(e, c)), rel=1e-5)
    # the gradient vanishes at q I (q I is the minimiser): r'(q) ~ 1e-13 (bisection tol 1e-14 x c_N and
    # float noise; measured 2.5e-14)
    cov = (q * eye).requires_grad_(True)
    (g,) = torch.autograd.grad(ex.expected_regularizer(cov, n, Q64, rule=rule), cov)
    assert float(g.abs().max()) < 1e-10


def test_hessian_monte_carlo_dim5():
    # D = 5 has no deterministic rule: E_v r''(q)(v^T E v)^2 by Monte Carlo, within 4 standard errors.
    n, dim = 128, 5
    q, c = ex.expected_statistic_minimizer(n, Q64), ex.curvature(n, Q64)
    gen = torch.Generator().manual_seed(0)
    e = torch.randn(dim, dim, generator=gen, dtype=torch.float64)
    e = e + e.T
    rule = ex.sphere_rule(dim, 200_000, method="monte_carlo", seed=1)
    vals = c * torch.einsum("md,de,me->m", rule.directions, e, rule.directions) ** 2
    se = float(vals.std() / math.sqrt(vals.numel()))
    assert abs(float(vals.mean()) - float(ex.hessian_form(e, c))) < 4 * se  # seeded draws, 4 standard errors
    assert ex.hessian_operator(e, c).shape == (dim, dim)
    # the operator is the Hessian's matrix: <E, H E> = D^2 Reg[E, E]; two 25-term sums: ~25 eps = 3e-15
    assert float((e * ex.hessian_operator(e, c)).sum()) == pytest.approx(float(ex.hessian_form(e, c)), rel=1e-12)


def test_regularizer_minimised_only_at_q_identity():
    n = 128
    q = ex.expected_statistic_minimizer(n, Q64)
    base = float(ex.expected_regularizer(q * torch.eye(3, dtype=torch.float64), n, Q64))
    # the default 3-D rule has 64 x 128 = 8192 directions: the weighted sum's worst-case rounding is
    # 8192 eps = 9e-13 relative (measured 3e-15), so rel 1e-11, not 1e-13
    assert base == pytest.approx(float(ex.expected_statistic(q, n, Q64)), rel=1e-11)
    gen = torch.Generator().manual_seed(3)
    for _ in range(20):
        a = torch.randn(3, 3, generator=gen, dtype=torch.float64)
        assert float(ex.expected_regularizer(a @ a.T, n, Q64)) > base
    # singular covariances included
    assert float(ex.expected_regularizer(torch.diag(torch.tensor([q, q, 0.0], dtype=torch.float64)), n, Q64)) > base


def test_regularizer_orthogonal_invariance_and_batch_shape():
    gen = torch.Generator().manual_seed(4)
    a = torch.randn(3, 3, generator=gen, dtype=torch.float64)
    cov = a @ a.T
    o, _ = torch.linalg.qr(torch.randn(3, 3, generator=gen, dtype=torch.float64))
    r1 = float(ex.expected_regularizer(cov, 128, Q64))
    r2 = float(ex.expected_regularizer(o @ cov @ o.T, 128, Q64))
    # two 8192-direction weighted sums (worst case 9e-13 relative each, measured 9e-16); the rule's own
    # rotation dependence is below its refinement error (order 32 vs 64: 7e-13) -> rel 1e-11
    assert r1 == pytest.approx(r2, rel=1e-11)
    batch = torch.stack([cov, o @ cov @ o.T, torch.eye(3, dtype=torch.float64)])
    assert ex.expected_regularizer(batch, 128, Q64).shape == (3,)


def test_estimates_agree_and_errors_are_honest():
    cov = torch.diag(torch.tensor([1.4, 0.9, 0.5], dtype=torch.float64))
    det = ex.estimate_regularizer(cov, 128, Q64)
    assert det.method == "deterministic" and det.error < 1e-10  # refinement error (measured 2.2e-13)
    mc = ex.estimate_regularizer(cov, 128, Q64, method="monte_carlo", order=50_000, seed=2)
    assert abs(mc.value - det.value) < 4 * mc.error  # 4 standard errors (measured 0.09 SE)
    assert 0 < mc.error < 0.05 * det.value  # measured SE 0.28 % of the value
    # the D = 2 rule converges spectrally: |Reg_64 - Reg_32| is rounding only, <= 64 eps |Reg| = 8e-14
    c2 = torch.diag(torch.tensor([1.8, 0.3], dtype=torch.float64))
    assert ex.estimate_regularizer(c2, 128, Q64).error < 1e-12


def test_expected_statistic_matches_real_finite_batch_statistic():
    # Eq. r is the expectation of the real statistic (functional.epps_pulley_statistic) over batches and
    # directions: average 300 batches of N = 128 samples from N(0, C), 256 directions each.
    cov = torch.diag(torch.tensor([1.6, 0.4], dtype=torch.float64))
    gen = torch.Generator().manual_seed(5)
    z = torch.randn(300, 128, 2, generator=gen, dtype=torch.float64) * cov.diagonal().sqrt()
    dirs = sample_directions(2, 256, seed=6, dtype=torch.float64)
    stats = epps_pulley_statistic(z, dirs, Q64, reduction="slice")  # [300]
    se = float(stats.std() / math.sqrt(stats.numel()))
    # Over batches (directions fixed) E[statistic] is Reg of the rule made of these 256 directions exactly;
    # the batch SE (0.067) is the only error: 5 SE (measured 0.98 SE).
    fixed = ex.SphereRule(dirs.T, torch.full((256,), 1 / 256, dtype=torch.float64))
    expected_fixed = float(ex.expected_regularizer(cov, 128, Q64, rule=fixed))
    assert abs(float(stats.mean()) - expected_fixed) < 5 * se
    # and those 256 random directions estimate the uniform-direction Reg within 5 of their standard error
    # (std over directions / 16 = 0.18, i.e. 4 % of Reg: the former 2 % slack was below one SE; measured 0.74 SE)
    expected = float(ex.expected_regularizer(cov, 128, Q64))
    per_direction = ex.expected_statistic(torch.einsum("dm,de,em->m", dirs, cov, dirs), 128, Q64)
    se_dirs = float(per_direction.std() / math.sqrt(per_direction.numel()))
    assert abs(expected_fixed - expected) < 5 * se_dirs


def test_bad_inputs():
    with pytest.raises(ValueError):
        ex.sphere_rule(4, 10, method="deterministic")
    with pytest.raises(ValueError):
        ex.expected_regularizer(torch.zeros(3), 128)
    with pytest.raises(ValueError):
        ex.sphere_rule(2, 8, method="bogus")


def test_any_quadrature():
    # Everything takes the quadrature as an argument: another rule has its own q, c_N, threshold.
    quad = ex.lewm_quadrature(5, 2.0, dtype=torch.float64)  # coarse and narrow: a different statistic
    q = ex.expected_statistic_minimizer(256, quad)
    assert 0 < q < 1 and abs(q - ex.expected_statistic_minimizer(256, Q64)) > 1e-4  # 3.0e-4 apart; bisection 1e-14
    c = ex.curvature(256, quad)
    n_min = ex.min_batch_size(quad)
    assert float(ex.expected_statistic_derivative(0.0, n_min, quad)) < 0 <= float(ex.expected_statistic_derivative(0.0, n_min - 1, quad))
    e = torch.tensor([[0.3, 0.1], [0.1, -0.2]], dtype=torch.float64)
    rule = ex.sphere_rule(2, 64)
    f = lambda s: float(ex.expected_regularizer(q * torch.eye(2, dtype=torch.float64) + s * e, 256, quad, rule=rule))  # noqa: E731
    h = 1e-3
    # second difference as above: truncation + rounding, measured 2e-8 relative
    assert (f(h) - 2 * f(0.0) + f(-h)) / h**2 == pytest.approx(float(ex.hessian_form(e, c)), rel=1e-5)
