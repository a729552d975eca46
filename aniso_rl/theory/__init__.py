"""The paper's analysis as code: expected SIGReg, closed-form linear-Gaussian results, spectrum selection,
the finite-horizon separation construction, and the toy prediction-planning experiment.

Modules (one concept each):

* :mod:`.expected` - r_N, q, c_N, Reg(C) over uniform directions (with error estimates), Lemma 1's Hessian.
* :mod:`.linear_gaussian` - the covariance-preserving reset model, its closed-form prediction loss, planner.
* :mod:`.linear_gaussian_2d` - Theorems "obstruction" / "bounded", Prop. "path", Delta_imp and its sign rule.
* :mod:`.spectrum` - Corollary "boundaries", the phi_m / psi_m selector, the two 3-D training distributions.
* :mod:`.finite_horizon` - Theorem "Explicit finite-horizon construction": r_H, v_B, Delta_H.
* :mod:`.optimisation` - fit linear encoder / predictor / target to the expected objective by gradient methods.
* :mod:`.toy_system` / :mod:`.toy_experiment` - the 2-D toy system and its MLP world-model experiment.
"""

from .expected import (
    RegularizerEstimate,
    SphereRule,
    batch_threshold,
    curvature,
    estimate_regularizer,
    expected_regularizer,
    expected_statistic,
    expected_statistic_derivative,
    expected_statistic_minimizer,
    expected_statistic_second_derivative,
    hessian_form,
    hessian_operator,
    min_batch_size,
    sphere_rule,
)
from .finite_horizon import (
    FiniteHorizonConstruction,
    euclidean_projection,
    latent_terminal,
    metric_projection,
    metric_regret,
    reachable_radius,
    separating_goal,
    separation_gap,
    two_level_covariance,
)
from .linear_gaussian import LinearGaussianModel, isotropic_gram_first_order, sym_inv_sqrt, sym_sqrt
from .linear_gaussian_2d import (
    baseline_action,
    baseline_action_limit,
    baseline_beta_first_order,
    baseline_gram_limit,
    baseline_regret_limit,
    condition_number,
    improvement,
    improvement_factored,
    improvement_sign,
    path_action,
    path_prediction_change,
    path_regret,
    path_regret_threshold,
    residual_actions,
    residual_regret,
    specialization,
    target_action_limit,
    target_bound,
    target_gram_limit,
    target_regret_limit,
    weighted_task_kappa,
)
from .optimisation import LinearFit, expected_objective, fit_linear_model
from .spectrum import (
    RankSelection,
    aligned_target,
    effective_dimension,
    effective_dimension_bound,
    is_admissible,
    phi,
    psi,
    select_rank,
    selected_target,
    spectrum_vertices,
    trace_cost,
    two_level_spectrum,
    two_spectrum_models,
    variance_bounds,
)
from .toy_experiment import (
    ToyTrainConfig,
    ToyWorldModel,
    conditional_mean_error,
    metric_agreement,
    plan_exhaustive,
    pullback_metric,
    run_toy,
    t_interval,
    train_toy_world_model,
)
from .toy_system import ToySystem

__all__ = [
    # expected statistic
    "expected_statistic", "expected_statistic_derivative", "expected_statistic_second_derivative",
    "expected_statistic_minimizer", "curvature", "batch_threshold", "min_batch_size", "SphereRule", "sphere_rule",
    "expected_regularizer", "RegularizerEstimate", "estimate_regularizer", "hessian_form", "hessian_operator",
    # linear Gaussian model
    "LinearGaussianModel", "isotropic_gram_first_order", "sym_sqrt", "sym_inv_sqrt",
    # 2-D closed forms
    "specialization", "condition_number", "target_bound", "baseline_gram_limit", "baseline_beta_first_order",
    "baseline_action", "baseline_action_limit", "baseline_regret_limit", "target_gram_limit", "target_action_limit",
    "target_regret_limit", "improvement", "improvement_factored", "improvement_sign", "path_action", "path_regret",
    "path_prediction_change", "path_regret_threshold", "residual_actions", "residual_regret", "weighted_task_kappa",
    # spectra
    "variance_bounds", "effective_dimension", "effective_dimension_bound", "is_admissible", "two_level_spectrum",
    "spectrum_vertices", "trace_cost", "phi", "psi", "RankSelection", "select_rank", "selected_target",
    "aligned_target", "two_spectrum_models",
    # finite horizon
    "reachable_radius", "euclidean_projection", "metric_projection", "latent_terminal", "metric_regret",
    "separation_gap", "two_level_covariance", "separating_goal", "FiniteHorizonConstruction",
    # optimisation
    "LinearFit", "expected_objective", "fit_linear_model",
    # toy
    "ToySystem", "ToyTrainConfig", "ToyWorldModel", "train_toy_world_model", "conditional_mean_error",
    "plan_exhaustive", "pullback_metric", "metric_agreement", "run_toy", "t_interval",
]
