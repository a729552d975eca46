"""The angle-addition recurrence of the characteristic sums equals the direct cos / sin (values, gradients)."""

import pytest
import torch

from aniso_rl.objectives import SIGReg
from aniso_rl.objectives.functional import (Quadrature, characteristic_sums, epps_pulley_statistic,
                                            lewm_quadrature, sample_directions)


def _direct(x, t):
    tx = x.unsqueeze(-1) * t
    return tx.cos().sum(1), tx.sin().sum(1)


@pytest.mark.parametrize("dtype, rtol", [
    # float32: the recurrence adds ~1 ulp of rotation error per knot (16 steps: ~2e-6 relative of the
    # largest term); sums of N = 128 terms of size <= 1 then differ by <= 128 x 2e-6 x ... -> atol 1e-3.
    (torch.float32, 1e-4),
    # float64: 16 steps x 1e-16.
    (torch.float64, 1e-11),
])
def test_recurrence_equals_direct_values_and_gradients(dtype, rtol):
    g = torch.Generator().manual_seed(0)
    q = lewm_quadrature(dtype=dtype)
    x = (2.0 * torch.randn(4, 128, 256, generator=g, dtype=dtype)).requires_grad_()
    wc, ws = torch.randn(2, 4, 256, 17, generator=g, dtype=dtype)
    c1, s1 = _direct(x, q.knots)
    c2, s2 = characteristic_sums(x, q.knots, q.spacing)
    atol = 128 * rtol  # a sum of N = 128 terms of magnitude <= 1
    torch.testing.assert_close(c2, c1, rtol=rtol, atol=atol)
    torch.testing.assert_close(s2, s1, rtol=rtol, atol=atol)
    g1, = torch.autograd.grad((c1 * wc).sum() + (s1 * ws).sum(), x)
    g2, = torch.autograd.grad((c2 * wc).sum() + (s2 * ws).sum(), x)
    # each gradient entry is sum_k t_k (...) over 17 knots with |t_k| <= 3 and |w| ~ 1: scale 17 x 3
    torch.testing.assert_close(g2, g1, rtol=rtol, atol=51 * rtol)


def test_statistic_and_sigreg_gradient_match_the_direct_formula():
    g = torch.Generator().manual_seed(1)
    z = torch.randn(4, 128, 64, generator=g).requires_grad_()
    q = lewm_quadrature()
    a = sample_directions(64, 1024, seed=3)
    fast = epps_pulley_statistic(z, a, q)
    slow = epps_pulley_statistic(z, a, Quadrature(q.knots, q.weights))  # no spacing: the direct path
    # the statistic is N x sum_k w_k err_k with err_k = (mean - e^{-t^2/2})^2: a 1e-6 relative error of
    # the means moves it by ~2e-6 relative
    torch.testing.assert_close(fast, slow, rtol=1e-5, atol=1e-6)
    gf, = torch.autograd.grad(fast, z)
    gs, = torch.autograd.grad(slow, z)
    torch.testing.assert_close(gf, gs, rtol=1e-4, atol=1e-6 * float(gs.abs().max()))


def test_sigreg_uses_the_recurrence(monkeypatch):
    from aniso_rl.objectives import functional

    calls = []
    original = functional._EquispacedCharacteristicSums.apply
    monkeypatch.setattr(functional._EquispacedCharacteristicSums, "apply",
                        lambda *a: calls.append(a[1:]) or original(*a))
    reg = SIGReg(num_directions=16)
    reg(torch.randn(4, 32, 8))
    assert calls == [(pytest.approx(3 / 16), 17)]
