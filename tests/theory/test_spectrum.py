"""Corollary ``boundaries``, Proposition ``target_spectrum`` (phi_m / psi_m) and the two 3-D models."""

from fractions import Fraction as Fr

import pytest
import torch

from aniso_rl.objectives.regularizers import GaussianTarget
from aniso_rl.theory import spectrum as sp
from aniso_rl.theory.expected import expected_statistic_minimizer
from aniso_rl.theory.optimisation import fit_linear_model


def test_three_dimensional_trace_table_exact():
    # App. "Two training distributions": tr(L R_j) at the triangle's vertices (1,1,1), (3/2,3/4,3/4), (6/5,6/5,3/5).
    verts = sp.spectrum_vertices(3, Fr(2))
    assert verts == [[1, 1, 1], [Fr(3, 2), Fr(3, 4), Fr(3, 4)], [Fr(6, 5), Fr(6, 5), Fr(3, 5)]]
    r1, r2 = [Fr(1), Fr(10), Fr(11)], [Fr(1), Fr(2), Fr(10)]
    assert [sp.trace_cost(v, r1) for v in verts] == [22, Fr(69, 4), Fr(99, 5)]
    assert [sp.trace_cost(v, r2) for v in verts] == [13, Fr(21, 2), Fr(48, 5)]
    # phi_m is the trace cost of the two-level vertex with the upper value on the m lowest-noise directions
    for r in (r1, r2):
        assert [sp.phi(r, Fr(2), m) for m in (1, 2)] == [sp.trace_cost(v, r) for v in verts[1:]]


def test_selected_spectra_of_the_two_models():
    s1 = sp.select_rank([1, 10, 11], 2)
    s2 = sp.select_rank([1, 2, 10], 2)
    assert (s1.rank, s2.rank) == (1, 2)
    assert s1.spectrum == (Fr(3, 2), Fr(3, 4), Fr(3, 4)) and s2.spectrum == (Fr(6, 5), Fr(6, 5), Fr(3, 5))
    assert s1.unique_limit and s2.unique_limit
    m1, m2 = sp.two_spectrum_models()
    for m, sel in ((m1, s1), (m2, s2)):
        assert torch.allclose(torch.diagonal(m.sigma), torch.tensor([float(x) for x in sel.spectrum], dtype=torch.float64))
        assert torch.allclose(sp.selected_target(m.noise_shape, 2.0), m.sigma)
        gsg = float(m.control @ torch.linalg.solve(m.sigma, m.control))
    assert float(m1.control @ torch.linalg.solve(m1.sigma, m1.control)) == pytest.approx(2.0)
    assert gsg == pytest.approx(2.5)


def test_tie_break_example():
    r, kappa = [Fr(1), Fr(2), Fr(4)], Fr(2)
    assert sp.phi(r, kappa, 1) == sp.phi(r, kappa, 2) == 6
    assert sp.psi(r, kappa, 1) == Fr(27, 2) and sp.psi(r, kappa, 2) == Fr(324, 25)
    sel = sp.select_rank(r, kappa)
    assert sel.phi_ties == (1, 2) and sel.rank == 1
    assert sp.select_rank([1.0, 2.0, 4.0], 2.0).rank == 1  # the float path detects the tie too
    # psi_m = tr((L R)^2) for the aligned two-level L
    for m in (1, 2):
        lr = torch.diag(torch.tensor([float(v) for v in sp.two_level_spectrum(3, 2, m)], dtype=torch.float64)) @ torch.diag(
            torch.tensor([1.0, 2.0, 4.0], dtype=torch.float64)
        )
        assert float(torch.trace(lr @ lr)) == pytest.approx(float(sp.psi(r, kappa, m)))


def test_equal_noise_ties_phi_and_has_no_unique_limit():
    # R = I: phi_m = D for every m (all tie), psi_m = a_m^2 (kappa^2 m + D - m) picks m = 1, but r_1 = r_2 leaves the
    # upper eigenspace's orientation free: no unique limit (Prop. target_spectrum needs r_m < r_{m+1}).
    sel = sp.select_rank([Fr(1)] * 4, Fr(3))
    assert sel.phi == (4, 4, 4) and sel.phi_ties == (1, 2, 3)
    assert sel.psi == (Fr(16, 3), Fr(5), Fr(112, 25)) and sel.rank == 1
    assert not sel.unique_limit
    with pytest.raises(ValueError):
        sp.selected_target(torch.eye(4, dtype=torch.float64), 3.0)
    with pytest.raises(ValueError):
        sp.phi([2, 1, 3], 2, 1)  # eigenvalues must be sorted ascending


def test_effective_dimension_bound():
    for dim in (2, 3, 5, 9):
        assert sp.effective_dimension_bound(dim, 2) == pytest.approx(8 * dim / 9)
    # attained iff D / (kappa + 1) is an integer, by the two-level spectrum with that many upper values
    assert sp.effective_dimension(sp.two_level_spectrum(3, 2.0, 1)) == pytest.approx(8 * 3 / 9)
    assert sp.effective_dimension(sp.two_level_spectrum(6, 2.0, 2)) == pytest.approx(8 * 6 / 9)
    gen = torch.Generator().manual_seed(0)
    for dim, kappa in ((3, 2.0), (5, 4.0), (8, 1.5)):
        t = GaussianTarget(dim, kappa).double()
        lo, hi = sp.variance_bounds(dim, kappa)
        for _ in range(200):
            with torch.no_grad():
                t.alpha.uniform_(-t.bound, t.bound, generator=gen)
            v = t.variances().detach()
            assert sp.is_admissible(v, kappa)
            # float64 softmax of <= 8 logits: rounding ~8 eps = 2e-15 at the vertices, where equality holds
            assert sp.effective_dimension(v) >= sp.effective_dimension_bound(dim, kappa) - 1e-12
            assert float(v.min()) >= lo - 1e-12 and float(v.max()) <= hi + 1e-12


def test_variance_bounds_are_attained():
    for dim in (2, 3, 6):
        for kappa in (2, 5):
            lo, hi = sp.variance_bounds(dim, kappa)
            assert lo == pytest.approx(dim / (1 + (dim - 1) * kappa)) and hi == pytest.approx(dim * kappa / (kappa + dim - 1))
            assert min(sp.two_level_spectrum(dim, kappa, dim - 1)) == pytest.approx(lo)  # m = D - 1 upper values
            assert max(sp.two_level_spectrum(dim, kappa, 1)) == pytest.approx(hi)  # m = 1
    assert sp.variance_bounds(2, 3) == (0.5, 1.5)  # 2-D floor 2 / (kappa + 1)


def test_logit_parameterisation_covers_the_family():
    # App. target_parameterization: alpha_i = log v_i - (log v_max + log v_min)/2 lies in the box and gives v.
    for v in ([1.5, 0.75, 0.75], [1.2, 1.2, 0.6], [1.1, 1.0, 0.9]):
        v = torch.tensor(v, dtype=torch.float64)
        t = GaussianTarget(3, 2.0).double()
        with torch.no_grad():
            t.alpha.copy_(v.log() - (v.max().log() + v.min().log()) / 2)
        assert float(t.alpha.detach().abs().max()) <= t.bound + 1e-12  # logs of O(1) values: a few eps
        assert torch.allclose(t.variances(), v)


def test_selector_is_the_trace_minimiser_against_random_search():
    gen = torch.Generator().manual_seed(1)
    dim, kappa = 4, 3.0
    a = torch.randn(dim, dim, generator=gen, dtype=torch.float64)
    r_mat = a @ a.T + 0.1 * torch.eye(dim, dtype=torch.float64)
    l_star = sp.selected_target(r_mat, kappa)
    best = float(torch.trace(l_star @ r_mat))
    evals = torch.linalg.eigvalsh(r_mat).tolist()
    assert best == pytest.approx(min(sp.select_rank(evals, kappa).phi))
    assert torch.trace(l_star) == pytest.approx(dim)
    assert float(torch.linalg.cond(l_star)) == pytest.approx(kappa)
    t = GaussianTarget(dim, kappa).double()
    for _ in range(2000):  # random admissible L = O diag(v) O^T never beats the selector
        with torch.no_grad():
            t.alpha.uniform_(-t.bound, t.bound, generator=gen)
        o, _ = torch.linalg.qr(torch.randn(dim, dim, generator=gen, dtype=torch.float64))
        L = o @ torch.diag(t.variances().detach()) @ o.T
        assert float(torch.trace(L @ r_mat)) >= best - 1e-10  # 4 x 4 trace, |R| ~ 10: rounding ~1e-14


def test_aligned_target():
    sigma = torch.diag(torch.tensor([2.0, 0.5, 0.5], dtype=torch.float64))
    assert torch.allclose(sp.aligned_target(sigma), 3 * sigma / 3.0)
    q_mat = torch.diag(torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64))
    lq = sp.aligned_target(sigma, q_mat)
    assert float(torch.trace(lq)) == pytest.approx(3.0)
    metric = torch.diag(torch.diagonal(lq) / torch.diagonal(sigma))  # Sigma^(-1/2) L_Q Sigma^(-1/2), all diagonal
    ratio = torch.diagonal(metric) / torch.diagonal(q_mat)
    assert torch.allclose(ratio, ratio[0].expand(3))  # Sigma^(-1/2) L_Q Sigma^(-1/2) proportional to Q


@pytest.mark.parametrize("index", [0, 1])
def test_three_dimensional_fit_selects_the_spectrum(index):
    # Prop. adaptive_spectrum by optimisation: at eta = 1e-3 the fitted target has the selected spectrum,
    # the state-whitened target L -> Sigma_j and the metric A^T A -> q I (tolerance 3 eta).
    eta = 1e-3
    model = sp.two_spectrum_models()[index]
    q = expected_statistic_minimizer(128)
    fit = fit_linear_model(model, eta, lam=1.0, kappa=2.0)
    # every alpha ends on its box bound (L-BFGS-B projects exactly; an interior alpha would leave an O(eta)
    # projected gradient): the spectrum is a vertex to float rounding (measured <= 2.2e-16)
    assert sorted(fit.variances.tolist(), reverse=True) == pytest.approx(sorted(torch.diagonal(model.sigma).tolist(), reverse=True), abs=1e-8)
    # O(eta) limits (measured: L 8e-5 eta, A^T A / q 0.58 eta, u 0.36 eta, regret 0.26 eta^2, base u 0.48 eta);
    # the fits stall at |grad| <= 4e-8, which moves them by < 1e-6
    assert torch.allclose(fit.target_geometry(model), model.sigma, atol=3 * eta)
    assert torch.allclose(fit.metric() / q, torch.eye(3, dtype=torch.float64), atol=3 * eta)
    u_t = float(fit.action(model))
    assert abs(u_t) < 3 * eta and float(model.task_regret(u_t)) < 10 * eta**2
    base = fit_linear_model(model, eta, lam=1.0, kappa=1.0)
    assert float(base.action(model)) == pytest.approx(1 / 3, abs=3 * eta)  # isotropic: -g'S^-1 d / g'S^-1 g
