"""SIGReg / Lambda-Reg modules and the learnable target: equivalences, constraints, bad input."""

import math

import pytest
import torch

from aniso_rl.objectives import GaussianTarget, LambdaReg, SIGReg


def test_lambdareg_equals_sigreg_on_standardised_embeddings():
    reg = LambdaReg(16, kappa=4.0, num_directions=128)
    with torch.no_grad():
        reg.target.alpha.uniform_(-0.6, 0.6)
        reg.target.clip_()
    z = torch.randn(4, 64, 16) * torch.linspace(0.5, 2.0, 16)
    v = reg.target.variances().detach()
    expected = SIGReg(num_directions=128)(z / v.sqrt(), step=7)
    # z / sqrt(v) here vs z * rsqrt(v) in LambdaReg: 1 float32 ulp per element, amplified by the statistic's
    # squared small differences; measured <= 2.0e-7 relative over 200 draws -> rtol 1e-5 (~80 eps32)
    assert torch.allclose(reg(z, step=7), expected, rtol=1e-5, atol=1e-7)
    assert not torch.allclose(reg(z, step=7), SIGReg(num_directions=128)(z, step=7))


def test_kappa_one_is_sigreg_bit_for_bit():
    sig, lam = SIGReg(num_directions=256), LambdaReg(32, kappa=1.0, num_directions=256)
    z = torch.randn(4, 128, 32)
    for _ in range(3):  # also the step counters advance identically
        assert torch.equal(sig(z), lam(z))  # kappa = 1 skips the scaling: the same ops on the same z
    assert int(sig.step) == int(lam.step) == 3


def test_directions_follow_the_step_counter():
    reg = SIGReg(num_directions=64, seed=10)
    z = torch.randn(2, 32, 8)
    first = reg(z)
    assert int(reg.step) == 1
    assert not torch.equal(first, reg(z))  # fresh directions every call, like LeWM
    assert torch.equal(first, reg(z, step=0))  # but reproducible
    assert torch.equal(reg.directions(8, 0), SIGReg(num_directions=64, seed=10).directions(8, 0))
    reg.eval()
    before = int(reg.step)
    reg(z)
    assert int(reg.step) == before  # evaluation does not consume steps
    assert "step" in reg.state_dict()  # a resumed run draws the same directions


def test_unseeded_mode_uses_global_rng():
    reg = SIGReg(num_directions=32, seed=None)
    z = torch.randn(2, 16, 4)
    torch.manual_seed(1)
    a = reg(z)
    torch.manual_seed(1)
    assert torch.equal(a, reg(z))


def test_clip_keeps_trace_and_condition_bound_after_random_steps():
    kappa, d = 3.0, 24
    target = GaussianTarget(d, kappa)
    opt = torch.optim.Adam(target.parameters(), lr=0.5)
    gen = torch.Generator().manual_seed(0)
    for _ in range(300):
        opt.zero_grad()
        w = torch.randn(d, generator=gen)
        (target.variances() * w).sum().backward()
        opt.step()
        target.clip_()  # the projection (LambdaRegLoss.attach calls it after every step)
        v = target.variances().detach()
        # float32 softmax: the sum of 24 terms is exact to 24 eps32 = 3e-6 relative, the max/min ratio
        # exp(2 b) to a few eps32
        assert float(v.sum()) == pytest.approx(d, rel=1e-5)
        assert float(target.condition_number()) <= kappa * (1 + 1e-5)
    assert float(target.condition_number()) > 1.5  # the steps did move the target
    assert float(target.alpha.abs().max()) <= 0.5 * math.log(kappa) + 1e-7  # clamp to the float32 bound: 3e-8


def test_target_starts_isotropic():
    target = GaussianTarget(10, 2.0)
    assert torch.equal(target.alpha, torch.zeros(10))
    assert torch.allclose(target.variances(), torch.ones(10))  # softmax of zeros: exact


def test_statistic_computed_in_float32_under_autocast():
    reg = SIGReg(num_directions=64)
    z = torch.randn(2, 64, 8)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = reg(z.bfloat16(), step=0)
    assert low.dtype == torch.float32
    assert torch.allclose(low, reg(z.bfloat16().float(), step=0))  # the same float32 ops (measured equal)


@pytest.mark.parametrize("kappa", [0.5, 0.0, -1.0, float("nan"), float("inf")])
def test_bad_kappa(kappa):
    with pytest.raises(ValueError, match="kappa"):
        LambdaReg(8, kappa=kappa)


def test_bad_embeddings():
    reg = LambdaReg(8, kappa=2.0, num_directions=16)
    with pytest.raises(ValueError, match="NaN or inf"):
        reg(torch.full((2, 16, 8), float("nan")))
    with pytest.raises(ValueError, match="NaN or inf"):
        reg(torch.tensor([[float("inf")] * 8] * 4))
    with pytest.raises(ValueError, match=r"\[T, N, D\]"):
        reg(torch.randn(8))
    with pytest.raises(ValueError, match="at least N = 2"):
        reg(torch.randn(4, 1, 8))
    with pytest.raises(ValueError, match="D = 7"):
        reg(torch.randn(4, 16, 7))


# ---- the collapse warning -----------------------------------------------------------------------------
def test_point_mass_statistic_is_the_closed_form_r_n_of_zero():
    from aniso_rl.objectives import expected_statistic, lewm_quadrature

    q = lewm_quadrature(dtype=torch.float64)
    per_sample = float((q.weights * (1 - torch.exp(-0.5 * q.knots**2)) ** 2).sum())
    for n in (8, 64, 128):
        # the same float64 sums in two groupings: 1e-15 relative
        assert SIGReg().point_mass_statistic(n) == pytest.approx(n * per_sample, rel=1e-12)
        assert SIGReg().point_mass_statistic(n) == pytest.approx(float(expected_statistic(0.0, n)), rel=1e-12)
    assert SIGReg().point_mass_statistic(128) == pytest.approx(51.462, abs=1e-3)


def _quiet(reg, z, **kwargs):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning fails the test
        return reg(z, step=0, **kwargs)


def test_collapse_warns_once_at_the_point_mass_and_not_for_spread_batches():
    gen = torch.Generator().manual_seed(0)
    reg = SIGReg(num_directions=256)
    _quiet(reg, torch.randn(4, 128, 32, generator=gen))  # the target: statistic ~1
    # too spread (variance 16): the statistic is past r_N(0) as well, but this is no collapse
    wide = _quiet(reg, 4 * torch.randn(4, 128, 32, generator=gen))
    assert float(wide) >= 0.99 * reg.point_mass_statistic(128)
    # offset from 0 with a std of 0.09 (variance 0.0081 > 0.0025): above r_N(0), still spread
    offset = _quiet(reg, 0.7 + 0.09 * torch.randn(4, 128, 32, generator=gen))
    assert float(offset) >= reg.point_mass_statistic(128)
    # the report's embeddings: std 0.004 around 0
    near = 0.004 * torch.randn(4, 128, 32, generator=gen)
    with pytest.warns(RuntimeWarning, match=r"collapsed: the statistic 51.46 is at its value for a point mass, "
                                            r"r_N\(0\) = 51.46 \(N = 128\).*MLPProjector"):
        reg(near, step=0)
    _quiet(reg, near)  # once per regulariser
    # a point away from 0 (above r_N(0)) is a collapse too; LambdaReg warns on its standardised embeddings
    with pytest.warns(RuntimeWarning, match="LambdaReg: the embeddings have collapsed"):
        LambdaReg(32, kappa=2.0, num_directions=256)(torch.full((4, 128, 32), 0.7), step=0)
    _quiet(SIGReg(num_directions=256, warn_collapse=False), near)


def test_collapse_warning_uses_the_valid_counts_of_a_mask():
    z = torch.zeros(2, 64, 16)
    mask = torch.ones(2, 64, dtype=torch.bool)
    mask[1, 32:] = False
    z[~mask] = float("nan")
    # the mean over slices of N_t r_1(0): N = (64 + 32) / 2 = 48
    with pytest.warns(RuntimeWarning, match=r"r_N\(0\) = 19.3 \(N = 48\)"):
        SIGReg(num_directions=64)(z, step=0, mask=mask)
    with pytest.raises(TypeError, match="warn_collapse"):
        SIGReg(warn_collapse="yes")
