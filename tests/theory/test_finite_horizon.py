"""Theorem "Explicit finite-horizon construction": r_H, v_B, Delta_H, compensation, any D, H, Sigma, goal."""

import math

import pytest
import torch

from aniso_rl.theory import finite_horizon as fh
from aniso_rl.theory.spectrum import selected_target


def _rand_spd(dim, seed):
    gen = torch.Generator().manual_seed(seed)
    a = torch.randn(dim, dim, generator=gen, dtype=torch.float64)
    return a @ a.T + 0.2 * torch.eye(dim, dtype=torch.float64)


def test_reachable_radius_and_constant_sequence():
    assert fh.reachable_radius(0.5, 0.8, 3) == pytest.approx(0.5 * (1 + 0.8 + 0.64))
    con = fh.FiniteHorizonConstruction(_rand_spd(3, 0), alpha=0.8, action_bound=0.5, horizon=3)
    v = torch.tensor([0.3, -0.9, 0.5], dtype=torch.float64)
    v = v / v.norm() * con.radius  # on the sphere of radius r_H
    u = con.constant_sequence(v)
    assert float(u.norm(dim=1).max()) == pytest.approx(con.action_bound)  # feasible, on the bound
    assert torch.allclose(con.terminal_mean(u, 0.0), v, atol=1e-14)  # eta = 0: F = alpha I (3 steps: 6e-17)


def test_construction_is_stationary():
    sigma = _rand_spd(4, 1)
    con = fh.FiniteHorizonConstruction(sigma, alpha=0.7, action_bound=1.0, horizon=2)
    eta = 0.5 * con.max_noise()
    f = con.transition(eta)
    cov = f @ sigma @ f.T + con.action_cov() + eta * torch.eye(4, dtype=torch.float64)
    # eigh square root of a 4 x 4, cond 17, |Sigma| 3.3: ~eps x cond x |Sigma| = 1e-14 (measured 1.3e-15)
    assert torch.allclose(cov, sigma, atol=1e-12)
    assert torch.allclose(f @ sigma, sigma @ f, atol=1e-12)  # commutes with Sigma
    assert torch.allclose(con.noise_shape(), torch.linalg.inv(sigma))
    with pytest.raises(ValueError):
        con.transition(2 * con.max_noise())


@pytest.mark.parametrize("dim", [2, 3, 5])
def test_latent_terminal_state_and_gap(dim):
    sigma = _rand_spd(dim, dim)
    r = fh.reachable_radius(1.0, 0.6, 4)
    y = fh.separating_goal(sigma, r, scale=1.8)
    v_b, nu = fh.latent_terminal(sigma, y, r)
    assert float(v_b.norm()) == pytest.approx(r, rel=1e-12)  # ||v_B|| = r_H: renormalised, exact to eps
    assert nu > 0
    eye = torch.eye(dim, dtype=torch.float64)
    # bisection on nu to rel 1e-15, solve with cond <= 10: ~1e-15 (measured 7e-16)
    assert torch.allclose(v_b, torch.linalg.solve(eye + nu * sigma, y), atol=1e-9)  # v_B = (I + nu Sigma)^-1 y
    gap = fh.separation_gap(sigma, y, r)
    closed = float((v_b - y).square().sum()) - (float(y.norm()) - r) ** 2
    assert gap == pytest.approx(closed) and gap > 0
    # v_B minimises the Sigma^-1 distance on the ball: random points of the ball never beat it
    gen = torch.Generator().manual_seed(0)
    pts = torch.randn(20000, dim, generator=gen, dtype=torch.float64)
    pts = pts / pts.norm(dim=1, keepdim=True) * r * torch.rand(20000, 1, generator=gen, dtype=torch.float64) ** (1 / dim)
    sinv = torch.linalg.inv(sigma)
    cost = lambda v: ((v - y) @ sinv * (v - y)).sum(-1)  # noqa: E731
    # the nearest random point is >= 0.016 worse; cost's rounding ~eps x 4 = 1e-15
    assert float(cost(pts).min()) >= float(cost(v_b[None])[0]) - 1e-12


def test_gap_vanishes_exactly_when_sigma_inv_y_parallel_y():
    r = 1.0
    assert fh.separation_gap(2.0 * torch.eye(3, dtype=torch.float64), torch.tensor([3.0, 1.0, 2.0]), r) == 0.0
    sigma = torch.diag(torch.tensor([2.0, 0.5], dtype=torch.float64))
    assert fh.separation_gap(sigma, torch.tensor([3.0, 0.0]), r) == 0.0  # goal on an eigenvector
    assert fh.separation_gap(sigma, torch.tensor([3.0, 0.1]), r) > 0
    with pytest.raises(ValueError):
        fh.separating_goal(torch.eye(2, dtype=torch.float64), r)


def test_2d_gap_against_dense_circle_search():
    sigma = torch.diag(torch.tensor([1.6, 0.4], dtype=torch.float64))
    y = torch.tensor([1.0, 1.0], dtype=torch.float64) / math.sqrt(2)
    r = 0.5
    th = torch.linspace(0, 2 * math.pi, 200001, dtype=torch.float64)
    circle = r * torch.stack([th.cos(), th.sin()], -1)
    sinv = torch.linalg.inv(sigma)
    v_dense = circle[((circle - y) @ sinv * (circle - y)).sum(-1).argmin()]
    v_b, _ = fh.latent_terminal(sigma, y, r)
    assert torch.allclose(v_b, v_dense, atol=1e-4)  # grid step 2 pi r / 2e5 = 1.6e-5 (measured 6e-6)
    # the toy system's reference: normalised gap 0.2271 (aniso_rl.theory.toy_system); 4-decimal reference
    # (rounding <= 5e-5; measured 4.1e-5)
    assert fh.separation_gap(sigma, y, r) / (1 - r) ** 2 == pytest.approx(0.2271, abs=1e-4)


@pytest.mark.parametrize("dim,horizon", [(2, 1), (3, 3), (4, 2)])
def test_finite_noise_planner_regret_tends_to_gap(dim, horizon):
    # Eq. ag:positive-regret: the exact planner with the limiting metric q Sigma^-1 has regret -> Delta_H.
    sigma = _rand_spd(dim, 10 + dim)
    con = fh.FiniteHorizonConstruction(sigma, alpha=0.8, action_bound=0.5, horizon=horizon)
    y = fh.separating_goal(sigma, con.radius, scale=2.0)
    gap = fh.separation_gap(sigma, y, con.radius)
    regrets = []
    for eta in (1e-2 * con.max_noise(), 1e-4 * con.max_noise()):
        u_b = con.plan(torch.linalg.inv(sigma), y, eta, iters=1500)
        assert float(u_b.norm(dim=1).max()) <= con.action_bound + 1e-12  # projected: norm <= bound (1 + eps)
        regrets.append(con.regret(u_b, y, eta, iters=1500))
    # FISTA at 1500 iterations equals 30000 iterations to 2e-16 (measured), so the error is the O(eta)
    # finite-noise offset: measured <= 2.6e-5 relative at eta = 1e-4 eta_max -> rel 2e-3
    assert regrets[-1] == pytest.approx(gap, rel=2e-3, abs=1e-6)
    assert abs(regrets[-1] - gap) <= abs(regrets[0] - gap) + 1e-6
    u_t = con.plan(torch.eye(dim, dtype=torch.float64), y, 1e-4 * con.max_noise(), iters=1500)
    # the task planner against itself (regret's reference is the same plan): 0 up to rounding (measured 0)
    assert con.regret(u_t, y, 1e-4 * con.max_noise(), iters=1500) == pytest.approx(0.0, abs=1e-7)


def test_two_level_compensation():
    # Eq. ag:two-level with kappa = c: the selected target is L = Sigma, so A^T A -> q I and the regret -> 0.
    for dim, rank, c in ((2, 1, 4.0), (4, 1, 3.0), (5, 3, 2.0)):
        sigma = fh.two_level_covariance(dim, c, rank)
        assert float(torch.trace(sigma)) == pytest.approx(dim)
        assert float(torch.linalg.cond(sigma)) == pytest.approx(c)
        l_star = selected_target(torch.linalg.inv(sigma), c)  # R = Sigma^-1 (W = I)
        # eigh of an O(1) matrix, cond <= 4: a few eps (measured 0 .. 2e-16 here and below)
        assert torch.allclose(l_star, sigma, atol=1e-12)
        metric = torch.linalg.inv(sigma).sqrt() @ l_star @ torch.linalg.inv(sigma).sqrt()
        assert torch.allclose(metric, torch.eye(dim, dtype=torch.float64), atol=1e-12)
        y = fh.separating_goal(sigma, 1.0, scale=2.0)
        assert fh.metric_regret(metric, y, 1.0) == pytest.approx(0.0, abs=1e-12)
        assert fh.separation_gap(sigma, y, 1.0) > 0
    # an arbitrary rotated projector works too
    o, _ = torch.linalg.qr(_rand_spd(3, 5))
    p = o[:, :1] @ o[:, :1].T
    sig = fh.two_level_covariance(3, 2.5, projector=p)
    assert torch.allclose(selected_target(torch.linalg.inv(sig), 2.5), sig, atol=1e-10)
