"""The Epps-Pulley statistic against LeWM's formula and against its closed-form expectation r_N."""

import math

import pytest
import torch

from aniso_rl.objectives import (
    epps_pulley_statistic,
    expected_statistic,
    expected_statistic_derivative,
    expected_statistic_minimizer,
    expected_statistic_second_derivative,
    lewm_quadrature,
    sample_directions,
)


def _reference_lewm(z, a):
    """LeWM's computation written with complex numbers: err = |ecf - phi|^2, N sum_k w_k err_k."""
    t = torch.linspace(0, 3, 17, dtype=torch.float64)
    phi = torch.exp(-0.5 * t**2)
    c = torch.full((17,), 2.0, dtype=torch.float64)
    c[0] = c[-1] = 1.0
    w = c * (3 / 16) * phi
    x = (z.double() @ a.double()).unsqueeze(-1) * t  # [N, M, K]
    ecf = torch.exp(1j * x).mean(0)
    err = (ecf - phi).abs() ** 2
    return (err @ w.to(err.dtype)).real.mean() * z.shape[0]


def test_quadrature_is_doubled_trapezoid_times_window():
    q = lewm_quadrature(dtype=torch.float64)
    assert q.knots.shape == (17,)
    assert torch.allclose(q.knots, torch.arange(17, dtype=torch.float64) * 3 / 16)  # two float64 forms: ~eps
    # Doubled trapezoid of the window over [0, 3] ~ integral over [-3, 3] of exp(-t^2/2) * 1.
    window = torch.exp(-0.5 * q.knots**2)
    integral = (q.weights / window * window).sum()
    # trapezoid error h^2/12 (f'(3) - f'(-3)) = 2e-4 for h = 3/16 (measured 1.9e-4)
    assert abs(float(integral) - math.sqrt(2 * math.pi) * math.erf(3 / math.sqrt(2))) < 5e-3
    assert float(q.weights[0]) == pytest.approx(3 / 16)
    assert float(q.weights[1]) == pytest.approx(2 * 3 / 16 * math.exp(-0.5 * (3 / 16) ** 2))


def test_statistic_matches_lewm_complex_formula():
    z = torch.randn(128, 24, dtype=torch.float64) * 1.3 + 0.2
    a = sample_directions(24, 256, seed=5, dtype=torch.float64)
    ours = epps_pulley_statistic(z, a, lewm_quadrature(dtype=torch.float64))
    # float64, cos/sin vs complex exp over 128 x 256 x 17 terms: ~1e-14 (measured 0) -> rel 1e-10
    assert float(ours) == pytest.approx(float(_reference_lewm(z, a)), rel=1e-10)


def test_time_slices_are_averaged():
    z = torch.randn(3, 64, 8)
    a = sample_directions(8, 32, seed=1)
    q = lewm_quadrature()
    per_slice = torch.stack([epps_pulley_statistic(z[i], a, q) for i in range(3)])
    # batched vs per-slice float32 (another matmul / reduction path): the statistic squares small differences
    # |ecf - phi| ~ N^-1/2, amplifying eps32 = 1.2e-7 by ~8; measured <= 2.3e-7 over 400 draws -> rtol 1e-5
    assert torch.allclose(epps_pulley_statistic(z, a, q), per_slice.mean(), rtol=1e-5)
    assert torch.allclose(epps_pulley_statistic(z, a, q, reduction="slice"), per_slice, rtol=1e-5)
    assert epps_pulley_statistic(z, a, q, reduction="none").shape == (3, 32)


def test_directions_are_unit_and_seeded():
    a1, a2 = sample_directions(16, 100, seed=3), sample_directions(16, 100, seed=3)
    assert torch.equal(a1, a2)  # the same seeded draw twice: bit-equal
    assert not torch.equal(a1, sample_directions(16, 100, seed=4))
    assert torch.allclose(a1.norm(dim=0), torch.ones(100), atol=1e-6)  # float32 norm of 16 terms: ~4 eps32


@pytest.mark.parametrize("n", [128])
def test_monte_carlo_mean_equals_expected_statistic(n):
    """E[statistic] for z ~ N(0, s I) equals r_N(s), within 5 standard errors, at several s."""
    q = expected_statistic_minimizer(n)
    quad = lewm_quadrature()
    gen = torch.Generator().manual_seed(0)
    for s in [0.3, q, 1.0, 2.0]:
        batches = 300
        z = torch.randn(batches, n, 8, generator=gen) * math.sqrt(s)
        a = sample_directions(8, 64, seed=11)
        per_batch = epps_pulley_statistic(z, a, quad, reduction="slice").double()  # [batches]
        mean, se = per_batch.mean(), per_batch.std() / math.sqrt(batches)
        expected = float(expected_statistic(s, n))
        # r_N(s) is exact for any unit direction (isotropic z), so the batch SE is the only error; 4 values
        # of s at 3 SE would fail 1 % of seeds: 5 SE (measured |z-score| <= 1.6)
        assert abs(float(mean) - expected) < 5 * float(se), (s, float(mean), expected, float(se))


def test_expected_statistic_minimised_at_q():
    n = 128
    q = expected_statistic_minimizer(n)
    assert 0 < q < 1
    # bisection tol 1e-14 x c_N 31.6 + float noise ~1e-13 (measured 4.3e-14)
    assert abs(float(expected_statistic_derivative(q, n))) < 1e-8
    assert float(expected_statistic_second_derivative(q, n)) > 0
    grid = torch.linspace(0.0, 3.0, 30001, dtype=torch.float64)
    r = expected_statistic(grid, n)
    assert abs(float(grid[r.argmin()]) - q) < 2e-4  # half the grid step 1e-4 (measured 3.5e-5)
    # The statistic is biased: even the true N(0, I) (s = 1) scores above the minimum at q < 1.
    assert float(expected_statistic(1.0, n)) > float(expected_statistic(q, n))


def test_derivatives_match_finite_differences():
    n, h = 64, 1e-5
    for s in [0.1, 0.7, 1.5]:
        fd1 = (expected_statistic(s + h, n) - expected_statistic(s - h, n)) / (2 * h)
        fd2 = (expected_statistic_derivative(s + h, n) - expected_statistic_derivative(s - h, n)) / (2 * h)
        # h = 1e-5: truncation h^2 r'''/6 + rounding eps |r| / h, ~3e-10 relative (measured <= 3.5e-10)
        assert float(fd1) == pytest.approx(float(expected_statistic_derivative(s, n)), rel=1e-6)
        assert float(fd2) == pytest.approx(float(expected_statistic_second_derivative(s, n)), rel=1e-6)


def test_bad_input():
    q = lewm_quadrature()
    with pytest.raises(ValueError, match="at least N = 2"):
        epps_pulley_statistic(torch.randn(1, 8), sample_directions(8, 4, seed=0), q)
    with pytest.raises(ValueError, match="T, N, D"):
        epps_pulley_statistic(torch.randn(2, 3, 4, 8), sample_directions(8, 4, seed=0), q)
    with pytest.raises(ValueError, match="directions"):
        epps_pulley_statistic(torch.randn(4, 8), sample_directions(7, 4, seed=0), q)
    with pytest.raises(ValueError, match="reduction"):
        epps_pulley_statistic(torch.randn(4, 8), sample_directions(8, 4, seed=0), q, reduction="sum")
    with pytest.raises(ValueError, match="N > 2"):
        expected_statistic_minimizer(2)
    with pytest.raises(ValueError):
        sample_directions(4, 4, seed=0, generator=torch.Generator())
