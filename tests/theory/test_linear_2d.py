"""The 2-D specialisation: Theorems "obstruction" and "bounded", Proposition "path", Eq. "gain"."""

from fractions import Fraction as Fr

import pytest
import torch

from aniso_rl.theory import expected as ex
from aniso_rl.theory import linear_gaussian_2d as lg2
from aniso_rl.theory.linear_gaussian import LinearGaussianModel, isotropic_gram_first_order
from aniso_rl.theory.optimisation import fit_linear_model

DELTA, RHO = 0.5, (1.0, 2.0)
Q = ex.expected_statistic_minimizer(128)
C_N = ex.curvature(128)


@pytest.fixture(scope="module")
def model():
    return lg2.specialization(DELTA, *RHO, tau2=0.1)


def test_regret_limits_closed_forms():
    for delta in (0.1, 0.5, 0.8):
        # closed form vs closed form (a few float ops, error ~1e-16): pytest.approx's default rel 1e-6 is ample
        assert lg2.baseline_regret_limit(delta) == pytest.approx(2 * delta**2)
        c = lg2.condition_number(delta)
        for kappa in (1.5, 2.0, c, c**2, 20.0):
            u = lg2.target_action_limit(c, kappa)
            b = lg2.target_bound(kappa)
            assert u == pytest.approx((delta - b) / (1 - delta * b))  # two forms of u_T (rho_1 < rho_2)
            assert lg2.target_regret_limit(c, kappa) == pytest.approx(2 * ((c - kappa) / (c + kappa)) ** 2)
            ur = lg2.target_action_limit(c, kappa, 2.0, 1.0)
            assert ur == pytest.approx((delta + b) / (1 + delta * b))  # reverse ordering, App. scope
            assert ur == pytest.approx((c * kappa - 1) / (c * kappa + 1))
            assert lg2.target_regret_limit(c, kappa, 2.0, 1.0) > lg2.baseline_regret_limit(delta)  # always worse
        assert lg2.target_regret_limit(c, c) == 0.0  # zero regret at kappa = c
    with pytest.raises(ValueError):
        lg2.target_action_limit(3.0, 2.0, 1.0, 1.0)  # rho_1 = rho_2: orientations tie


def test_improvement_two_forms_exact_and_sign_change_at_c_squared():
    for c in (Fr(3, 2), Fr(3), Fr(5)):
        for kappa in (Fr(1), Fr(11, 10), c, c**2 - Fr(1, 100), c**2, c**2 + Fr(1, 100), 3 * c**2):
            assert lg2.improvement(c, kappa) == lg2.improvement_factored(c, kappa)  # Eq. gain, exactly
        assert lg2.improvement(c, c**2) == 0
        assert lg2.improvement(c, c**2 - Fr(1, 10**6)) > 0 > lg2.improvement(c, c**2 + Fr(1, 10**6))
        assert lg2.improvement(c, Fr(1)) == 0
        # the best improvement is at kappa = c: the whole baseline regret 2((c-1)/(c+1))^2 is removed
        assert lg2.improvement(c, c) == 2 * ((c - 1) / (c + 1)) ** 2
        assert [lg2.improvement_sign(c, k) for k in (c, c**2, 2 * c**2)] == [1, 0, -1]
    # symmetric about kappa = c on the log scale (the regret depends on |log kappa - log c|)
    assert lg2.target_regret_limit(3.0, 3.0 * 2.5) == pytest.approx(lg2.target_regret_limit(3.0, 3.0 / 2.5))


def test_rescaling_path():
    m1, m2 = 0.9 / 1.5, 1.0 / 0.5
    u_b = (m2 - m1) / (m1 + m2)
    for h in (0.0, 0.2, u_b, 0.7, 0.95):
        metric = torch.diag(torch.tensor([(1 + h) * m1, (1 - h) * m2], dtype=torch.float64))
        u = -(metric[0, 0] - metric[1, 1]) / (metric[0, 0] + metric[1, 1])  # argmin (d + g u)^T M (d + g u)
        assert float(u) == pytest.approx(lg2.path_action(u_b, h), abs=1e-14)  # ~5 float ops on O(1) values: ~1e-16
        assert lg2.path_regret(u_b, h) == pytest.approx(2 * float(u) ** 2)
    hs = torch.linspace(0, u_b, 50).tolist()
    regrets = [lg2.path_regret(u_b, h) for h in hs]
    assert all(a > b for a, b in zip(regrets, regrets[1:]))  # strictly decreasing on [0, u_B]
    assert lg2.path_regret(u_b, u_b) == 0.0
    thr = lg2.path_regret_threshold(u_b)
    assert lg2.path_regret(u_b, thr) == pytest.approx(lg2.path_regret(u_b, 0.0))
    assert lg2.path_regret(u_b, thr + 0.01) > lg2.path_regret(u_b, 0.0) > lg2.path_regret(u_b, thr - 0.01)
    assert lg2.path_prediction_change(0.01, 0.5, 0.99, 0.98, 1.0, 2.0) < 0


def test_general_residuals():
    # App. "General residuals": the tie example, and the interior regret formula.
    assert lg2.residual_actions(2, 3, 1, 2) == (-2.5, -8 / 3)
    assert lg2.residual_regret(2, 3, 1, 2) == 0.0
    d1, d2, m1, m2 = 0.3, -0.5, 1.0, 3.0
    closed = (d1 - d2) ** 2 / 2 * ((m2 - m1) / (m1 + m2)) ** 2
    assert lg2.residual_regret(d1, d2, m1, m2) == pytest.approx(closed)
    assert lg2.weighted_task_kappa(3.0, 1.0, 1.0) == 3.0


def test_model_is_covariance_preserving_and_prediction_bound(model):
    eta = 0.02
    f = model.transition(eta)
    cov = f @ model.sigma @ f.T + model.action_var * torch.outer(model.control, model.control) + model.noise_cov(eta)
    # eigh-based square roots of 2 x 2 O(1) matrices: error ~ few eps (measured 1e-15); allclose adds rtol 1e-5
    assert torch.allclose(cov, model.sigma, atol=1e-13)
    assert torch.allclose(f @ model.evaluation_state(eta), model.residual, atol=1e-13)
    gen = torch.Generator().manual_seed(0)
    a = torch.randn(2, 2, generator=gen, dtype=torch.float64)
    k = model.gram(a)
    p, h = model.exact_predictor(a, eta)
    bound = 0.5 * eta * float(torch.trace(k @ model.noise_shape))
    # Eq. predictionbound: at the exact predictor the loss is tr(A W A^T)/2 = (eta/2) tr(K R), the same sum
    # in another order (2 x 2: ~10 float ops, measured rel 2e-16) -> rel 1e-12
    assert float(model.prediction_loss(a, p, h, eta)) == pytest.approx(bound, rel=1e-12)
    for _ in range(5):
        p2 = p + 0.1 * torch.randn(2, 2, generator=gen, dtype=torch.float64)
        h2 = h + 0.1 * torch.randn(2, generator=gen, dtype=torch.float64)
        assert float(model.prediction_loss(a, p2, h2, eta)) > bound
    # the closed form matches a Monte Carlo estimate of 1/2 E||p(Ax, u) - A x'||^2
    n = 200_000
    x = torch.randn(n, 2, generator=gen, dtype=torch.float64) @ torch.linalg.cholesky(model.sigma).T
    u = torch.randn(n, generator=gen, dtype=torch.float64) * model.action_var**0.5
    xi = torch.randn(n, 2, generator=gen, dtype=torch.float64) @ torch.linalg.cholesky(model.noise_cov(eta)).T
    xn = x @ f.T + u[:, None] * model.control + xi
    p2 = p + 0.2
    mc = 0.5 * ((x @ a.T) @ p2.T + u[:, None] * h - xn @ a.T).square().sum(-1).mean()
    # Monte Carlo over 200k seeded draws: SE = 0.27 % of the value (measured), so rel 2e-2 is 7.5 SE
    assert float(mc) == pytest.approx(float(model.prediction_loss(a, p2, h, eta)), rel=2e-2)
    with pytest.raises(ValueError):
        model.transition(10.0)
    with pytest.raises(ValueError):
        lg2.specialization(0.5, 1.0, 2.0, tau2=0.5)  # tau^2 >= (1 - delta^2) / 2


def test_task_regret_is_two_u_squared(model):
    for u in (-0.7, 0.0, 0.3, 1.0):
        assert float(model.task_regret(u)) == pytest.approx(2 * u * u)
    assert float(model.metric_action(torch.linalg.inv(model.sigma))) == pytest.approx(DELTA)  # M = Sigma^-1 -> delta
    m = LinearGaussianModel(model.sigma, model.noise_shape, model.control, 0.1, torch.tensor([3.0, 3.0]))
    assert float(m.metric_action(torch.eye(2))) == -1.0  # projected onto [-1, 1]
    assert float(m.task_regret(-1.0)) == pytest.approx(0.0)


# --- small optimisation runs: converge to the closed forms within stated tolerances -------------------


@pytest.mark.parametrize("eta", [1e-2, 1e-3])
def test_isotropic_fit_converges(model, eta):
    fit = fit_linear_model(model, eta, lam=1.0, kappa=1.0)
    k = fit.gram(model)
    # The fit's stopping rule (optimisation.py): projected gradient < 1e-10, or L-BFGS-B stalls where f's
    # float noise (~1e-13) hides further descent; stalls measured at 5e-12 .. 5e-8 (eta = 1e-2: 1.7e-8).
    # First-order sensitivities |dQ/dx . H^+| at the fit: K 0.09, beta 0.07, u 5.1, so at |grad| < 1e-6
    # K moves < 1e-7 and u < 5e-6: far inside every O(eta) / O(eta^2) (>= 2e-5) tolerance below.
    assert fit.grad_norm < 1e-6
    # Eq. Kexp: the O(eta) expansion is accurate to O(eta^2) (measured 0.007 eta^2 at eta = 1e-2 and 1e-3)
    k1 = isotropic_gram_first_order(model.noise_shape, eta, 1.0, Q, C_N)
    assert float((k - k1).abs().max()) < 20 * eta**2
    assert float((k - Q * torch.eye(2, dtype=torch.float64)).abs().max()) < 2 * eta  # -> q I (measured 0.08 eta)
    u = float(fit.action(model))
    assert abs(u - DELTA) < eta  # u_B -> delta at rate eta (measured ~0.024 eta)
    assert float(model.task_regret(u)) == pytest.approx(2 * DELTA**2, abs=10 * eta)  # measured 0.05 eta
    beta = float((k[0, 0] - k[1, 1]) / (k[0, 0] + k[1, 1]))
    # Eq. betaexp: the O(eta^2) remainder (measured 0.002 eta^2)
    assert beta == pytest.approx(lg2.baseline_beta_first_order(eta, 1.0, Q, C_N, *RHO), abs=20 * eta**2)
    # u = u_B(beta) holds exactly only at the stationary point (exact predictor, diagonal K). At the fit
    # it is off by grad(u - u_B(beta)) . H^+ . grad f: |grad(u - u_B)| = 1.49 and the smallest non-gauge
    # Hessian eigenvalue is 0.099 (tau^2 = 0.1), so |u - u_B(beta)| <= 15 |grad f| (measured 5.1 |grad f|;
    # -1.0e-8 at eta = 1e-2 where the fit stalls at |grad f| = 1.7e-8), + 1e-12 for the float evaluation.
    assert u == pytest.approx(lg2.baseline_action(DELTA, beta), abs=15 * fit.grad_norm + 1e-12)


@pytest.mark.parametrize("kappa", [2.0, 3.0, 12.0])
def test_learned_target_fit_converges(model, kappa):
    eta = 1e-3
    c = lg2.condition_number(DELTA)
    fit = fit_linear_model(model, eta, lam=1.0, kappa=kappa)
    b = lg2.target_bound(kappa)
    k = fit.gram(model)
    # O(eta) limits (measured: K 0.06-0.16 eta, u <= 0.03 eta, regret <= 0.08 eta); the fits stall at
    # |grad| 1.5e-9 .. 5.3e-8, which moves these by < 1e-6 (sensitivities as in the isotropic test)
    assert torch.allclose(k / Q, lg2.target_gram_limit(1.0, kappa, *RHO), atol=3 * eta)  # q diag(1 + b, 1 - b)
    # alpha ends on its box bound, which L-BFGS-B honours exactly (an interior alpha would leave an O(eta)
    # projected gradient): v = D softmax(+-b) to float rounding (measured <= 1.1e-16)
    assert sorted(fit.variances.tolist()) == pytest.approx([1 - b, 1 + b], abs=1e-9)  # cond = kappa exactly
    u = float(fit.action(model))
    assert u == pytest.approx(lg2.target_action_limit(c, kappa), abs=3 * eta)
    assert float(model.task_regret(u)) == pytest.approx(lg2.target_regret_limit(c, kappa), abs=10 * eta)


def test_reverse_ordering_fit(model):
    eta, kappa = 1e-3, 2.0
    rev = lg2.specialization(DELTA, 2.0, 1.0, tau2=0.1)
    fit = fit_linear_model(rev, eta, lam=1.0, kappa=kappa)
    # O(eta) limits (measured: K 0.06 eta, u 4e-6 eta)
    assert torch.allclose(fit.gram(rev) / Q, lg2.target_gram_limit(1.0, kappa, 2.0, 1.0), atol=3 * eta)
    c = lg2.condition_number(DELTA)
    assert float(fit.action(rev)) == pytest.approx((c * kappa - 1) / (c * kappa + 1), abs=3 * eta)
