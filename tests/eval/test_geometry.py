"""Geometry diagnostics against known answers (paper Apps. "Learned target allocation", "Realized
representation geometry", "Additional local cost geometry")."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats
import torch

from aniso_rl.eval import (
    RunSummary,
    condition_number_trace,
    effective_rank,
    feature_spectrum,
    final_scalar,
    local_cost_grid,
    prediction_vs_success,
    read_scalar_log,
    render_via_set_state,
    spearman_rho,
    target_spectrum,
    target_spectrum_evolution,
)
from aniso_rl.objectives import LambdaReg
from aniso_rl.training.checkpoints import save_checkpoint

from ._synthetic import PointEnv, position_pixels


# ---- Spearman --------------------------------------------------------------------------------------------
def test_spearman_of_a_monotone_map_is_one_and_of_its_reverse_minus_one():
    x = np.random.default_rng(0).normal(size=300)
    assert spearman_rho(x, np.exp(3 * x)) == pytest.approx(1.0, abs=1e-12)  # scipy's rounding: 1 - 1e-16
    assert spearman_rho(x, -np.tanh(x)) == pytest.approx(-1.0, abs=1e-12)


def test_spearman_matches_scipy_with_ties_and_constant_is_nan():
    rng = np.random.default_rng(1)
    x, y = rng.integers(0, 6, 200), rng.integers(0, 6, 200) + rng.integers(0, 6, 200)
    assert spearman_rho(x, y) == pytest.approx(scipy.stats.spearmanr(x, y).statistic, abs=1e-12)  # 200 terms: 4e-14
    assert math.isnan(spearman_rho(x, np.ones(200)))
    with pytest.raises(ValueError, match="differ"):
        spearman_rho(x, y[:-1])


def test_spearman_of_a_constant_input_is_nan_without_a_warning():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert math.isnan(spearman_rho(np.arange(5.0), np.zeros(5)))


# ---- effective rank and the feature spectrum ----------------------------------------------------------------
def test_effective_rank_of_known_spectra():
    assert effective_rank(np.full(192, 0.37)) == pytest.approx(192.0, rel=1e-12)  # 192-term entropy: <= 2.2e-13
    assert effective_rank(np.eye(16)[3]) == 1.0
    # geometric spectrum r^j, j = 0..D-1: p_j = r^j (1 - r) / (1 - r^D), closed-form entropy
    r, d = 0.9, 64
    z = (1 - r**d) / (1 - r)
    mean_j = r / (1 - r) - d * r**d / (1 - r**d)
    entropy = math.log(z) - math.log(r) * mean_j
    assert effective_rank(r ** np.arange(d)) == pytest.approx(math.exp(entropy), rel=1e-10)  # 64 terms: ~1e-14
    assert 1 < math.exp(entropy) < d
    with pytest.raises(ValueError):
        effective_rank(np.zeros(4))


def _embeddings_with_covariance(eigs, n=500, seed=0):
    """Embeddings [n, D] whose centred sample covariance is exactly Q diag(eigs) Q^T (plus a shift)."""
    rng = np.random.default_rng(seed)
    d = len(eigs)
    u = rng.normal(size=(n, d))
    u -= u.mean(0)
    u, _ = np.linalg.qr(u)  # orthonormal, centred columns
    q, _ = np.linalg.qr(rng.normal(size=(d, d)))
    return u * np.sqrt(np.asarray(eigs) * (n - 1)) @ q.T + rng.normal(size=d) * 10


def test_feature_spectrum_recovers_a_known_covariance():
    eigs = np.array([8.0, 4.0, 2.0, 1.0, 0.5, 0.25, 0.0, 0.0])
    fs = feature_spectrum(torch.tensor(_embeddings_with_covariance(eigs)))
    # float64 covariance of 500 rows offset by ~10: ~eps x 30^2 x sqrt(500) = 1e-12 in each eigenvalue
    np.testing.assert_allclose(fs.eigenvalues, eigs, atol=1e-9)
    np.testing.assert_allclose(fs.normalized, eigs / eigs.mean(), atol=1e-9)
    assert fs.effective_rank == pytest.approx(effective_rank(eigs), rel=1e-8)
    assert np.all(np.diff(fs.eigenvalues) <= 1e-12)  # decreasing (sorted: exactly)


def test_feature_spectrum_flattens_leading_dims_and_rejects_collapse():
    z = torch.randn(4, 50, 6)
    assert feature_spectrum(z).eigenvalues.shape == (6,)
    with pytest.raises(ValueError, match="constant"):
        feature_spectrum(torch.ones(10, 4))


# ---- the learned target --------------------------------------------------------------------------------------
def test_count_above_mean_and_condition_number_of_a_known_alpha():
    # exp(alpha) = e, 1.105 x3, 0.368: mean 1.280, so ONE coordinate is above the mean (4 have alpha > 0)
    alpha = torch.tensor([1.0, 0.1, 0.1, 0.1, -1.0])
    s = target_spectrum(alpha)
    v = 5 * np.exp(alpha.numpy().astype(np.float64)) / np.exp(alpha.numpy().astype(np.float64)).sum()
    np.testing.assert_allclose(s.variances, np.sort(v)[::-1], rtol=1e-12)  # both float64 from float32 alpha: ~4 eps
    assert s.variances.sum() == pytest.approx(5.0)
    assert s.count_above_mean == 1
    assert s.condition_number == pytest.approx(math.e**2, rel=1e-6)  # alpha +-1 exact in float32


def test_isotropic_target_has_nothing_above_the_mean():
    s = target_spectrum(LambdaReg(192, kappa=2.0))
    assert s.count_above_mean == 0 and s.condition_number == pytest.approx(1.0)


def test_target_spectrum_from_module_state_dict_and_checkpoint_agree(tmp_path):
    reg = LambdaReg(8, kappa=2.0, num_directions=4)
    b = 0.5 * math.log(2.0)
    with torch.no_grad():
        reg.target.alpha.copy_(torch.tensor([b, b, b, -b, -b, -b, -b, -b]))
    loss_state = {"world_model.x": torch.zeros(1), **{f"regularizer.{k}": v for k, v in reg.state_dict().items()}}
    path = save_checkpoint({"step": 1234, "loss_module": loss_state, "config": {}}, tmp_path / "ck.pt")
    from_module, from_state, from_file = target_spectrum(reg), target_spectrum(loss_state), target_spectrum(path)
    for s in (from_module, from_state, from_file):
        assert s.count_above_mean == 3
        assert s.condition_number == pytest.approx(2.0, rel=1e-6)  # at the bound; float32 b: exp(2 b) to 3e-8
    np.testing.assert_allclose(from_file.variances, from_module.variances, rtol=1e-6)
    assert from_file.step == 1234 and from_state.step is None
    with pytest.raises(KeyError):
        target_spectrum({"a.target.alpha": torch.zeros(3), "b.target.alpha": torch.zeros(3)})
    assert target_spectrum({"a.target.alpha": torch.zeros(3), "b.target.alpha": torch.ones(3)},
                           key="a.target.alpha").condition_number == pytest.approx(1.0)


def _ck(step, a):
    return {"step": step, "loss_module": {"regularizer.target.alpha": torch.tensor([a, 0.0, -a])}}


def test_spectrum_evolution_is_sorted_by_step():
    ev = target_spectrum_evolution([_ck(30, 0.3), _ck(10, 0.1), _ck(20, 0.2)])
    assert ev.steps.tolist() == [10, 20, 30]
    np.testing.assert_allclose(ev.condition_numbers, np.exp([0.2, 0.4, 0.6]), rtol=1e-6)  # float32 alpha: 6e-8
    assert ev.variances.shape == (3, 3)
    with pytest.raises(ValueError, match="step"):
        target_spectrum_evolution([{"regularizer.target.alpha": torch.zeros(3)}])


def test_condition_trace_from_a_torchrl_csv_log(tmp_path):
    from torchrl.record.loggers import CSVLogger

    logger = CSVLogger(exp_name="run", log_dir=str(tmp_path))
    values = [1.0, 1.5, 1.9, 2.0, 2.0]
    for step, v in zip([10, 20, 30, 40, 50], values):
        logger.log_scalar("target_condition_number", v, step=step)
        logger.log_scalar("loss_prediction", 1.0 / step, step=step)
    steps, vals = read_scalar_log(tmp_path, "target_condition_number")
    assert steps.tolist() == [10, 20, 30, 40, 50] and vals.tolist() == values
    tr = condition_number_trace(tmp_path, kappa=2.0)
    assert tr.reached_bound and tr.first_step_at_bound == 40
    tr16 = condition_number_trace(tmp_path, kappa=16.0)  # like the paper's kappa = 16 run at 11.3
    assert tr16.reached_bound is False and tr16.first_step_at_bound is None
    assert final_scalar(tmp_path, "loss_prediction", last=2) == pytest.approx((1 / 40 + 1 / 50) / 2)


def test_scalar_log_with_a_header_row(tmp_path):
    f = tmp_path / "metrics.csv"
    f.write_text("step,loss_prediction,target_condition_number\n2,0.5,1.2\n1,0.7,\n3,0.4,1.3\n")
    steps, vals = read_scalar_log(f, "target_condition_number")
    assert steps.tolist() == [2, 3] and vals.tolist() == [1.2, 1.3]
    with pytest.raises(FileNotFoundError):
        read_scalar_log(tmp_path / "nothing", "x")


def test_condition_trace_from_checkpoints():
    tr = condition_number_trace([_ck(1, 0.1), _ck(2, 0.5 * math.log(2))], kappa=2.0)  # exp(2a) = 2
    assert tr.reached_bound and tr.first_step_at_bound == 2


# ---- local cost geometry --------------------------------------------------------------------------------------
def _render(state):
    """state = [agent x, agent y, object x, object y]: pixels encode the object (channels 0-1)."""
    return torch.tensor(position_pixels(state[2:4]))


def _set_position(state, xy):
    s = np.array(state, dtype=np.float64)
    s[2:4] = xy
    return s


def _linear_encoder(weight):
    w = torch.as_tensor(weight, dtype=torch.float32)
    return lambda px: px[:, :2].mean((-1, -2)) @ w.T


def test_isotropic_linear_latent_gives_rho_one_and_matches_the_circle():
    center = np.array([100.0, 60.0])
    goal = np.array([0.0, 0.0, *center])
    base = np.array([7.0, 7.0, 0.0, 0.0])
    # rotation by 90 degrees times 2: isotropic, exact in float
    grid = local_cost_grid(_linear_encoder([[0.0, -2.0], [2.0, 0.0]]), _render, base, goal, _set_position,
                           np.arange(-10.0, 11.0, 2.0), center=center, batch_size=16)
    assert grid.latent_cost.shape == (11, 11)
    d2 = (grid.positions - center) ** 2
    np.testing.assert_allclose(grid.latent_cost, 4 * d2.sum(-1))  # integer positions: exact in float32
    assert grid.spearman == pytest.approx(1.0, abs=1e-12)
    assert grid.iou == 1.0 and grid.inside_circle == 1.0
    assert grid.latent_low.sum() >= math.ceil(0.1 * 121)
    assert grid.radius == pytest.approx(np.sort(grid.physical_distance.ravel())[12])


def test_anisotropic_latent_has_lower_rho_and_an_elongated_low_region():
    center = np.zeros(2)
    grid = local_cost_grid(_linear_encoder(np.diag([1.0, 0.1])), _render, np.zeros(4), np.zeros(4), _set_position,
                           np.linspace(-5, 5, 21), center=center)
    dx, dy = grid.positions[..., 0], grid.positions[..., 1]
    # float32 encoder: 0.1f^2 = 0.01 (1 + 3e-8), rounding ~eps32 -> rtol 1e-5; the centre cell is exactly 0
    np.testing.assert_allclose(grid.latent_cost, dx**2 + 0.01 * dy**2, rtol=1e-5, atol=1e-9)
    assert grid.spearman < 0.9
    assert grid.iou < 0.6 and grid.inside_circle < 0.8
    assert np.abs(dy[grid.latent_low]).max() > 2 * grid.radius  # stretched along the ignored axis


def test_local_cost_grid_moves_only_the_object_from_the_base_state():
    seen = []

    def render(state):
        seen.append(np.array(state))
        return _render(state)

    offsets = np.stack(np.meshgrid([-1.0, 1.0], [0.0, 2.0, 4.0], indexing="xy"), axis=-1)  # [3, 2, 2]
    base, goal = np.array([5.0, 6.0, 0.0, 0.0]), np.array([1.0, 1.0, 3.0, 3.0])
    grid = local_cost_grid(_linear_encoder(np.eye(2)), render, base, goal, _set_position, offsets,
                           center=goal[2:], low_fraction=0.5, batch_size=4)
    assert grid.positions.shape == (3, 2, 2)
    grid_states = np.array(seen[1:])  # the first render is the goal
    np.testing.assert_array_equal(grid_states[:, :2], np.tile(base[:2], (6, 1)))
    np.testing.assert_array_equal(grid_states[:, 2:], (goal[2:] + offsets).reshape(-1, 2))
    # ceil(0.5 * 6) = 3 lowest, but costs are 1, 1, 5, 5, 17, 17: the tie at the threshold is kept
    assert grid.latent_low.sum() == 4 and grid.latent_low[:2].all()


def test_render_via_set_state_uses_the_env():
    env = PointEnv()
    render = render_via_set_state(env)
    np.testing.assert_array_equal(render(np.array([0.5, -1.0])), position_pixels([0.5, -1.0]))
    np.testing.assert_array_equal(env.p, [0.5, -1.0])


# ---- prediction loss vs success ----------------------------------------------------------------------------
def test_prediction_vs_success_marks_best_and_lowest_runs():
    runs = [RunSummary("k2", 2, 0.30, 0.96), RunSummary("k4", 4, 0.10, 0.92), RunSummary("k8", 8, 0.20, 0.90)]
    d = prediction_vs_success(runs)
    assert d["best_planning"] == 0 and d["lowest_loss"] == 1 and not d["same_run"]
    assert d["spearman"] == pytest.approx(0.5)  # ranks (3, 1, 2) vs (3, 2, 1)
    one = prediction_vs_success([RunSummary("a", 2, 0.1, 0.9), RunSummary("b", 2, 0.2, 0.8)])
    assert one["same_run"] and one["spearman"] == pytest.approx(-1.0, abs=1e-12)
