"""Evaluation: planning success, the latent-cost ordering diagnostic, geometry diagnostics, plots, tables.

One concept per module:

* planning: :mod:`.evaluate` (a checkpoint end to end), :mod:`.planning`, :mod:`.protocol` (pairs, CI),
  :mod:`.decomposition` (the same search on the simulator, with the true or the latent cost, and on the model);
* latent-cost ordering: :mod:`.ranking_cases` (candidates executed in the env), :mod:`.ranking_costs`
  (their J_enc / J_pred under a model), :mod:`.ranking_accuracy` (ordering accuracy, two checkpoints
  compared, paired bootstrap);
* geometry: :mod:`.target_spectra` (the learned target), :mod:`.feature_spectra` (measured features),
  :mod:`.local_cost` (latent cost around a goal), :mod:`.loss_vs_success` (across runs), with
  :mod:`.scalar_logs` reading training logs back;
* fit: :mod:`.prediction_loss` (teacher-forced loss on training vs held-out clips, eval mode).
"""

from ..training.model_file import load_world_model
from .evaluate import (COST_METRICS, CEMConfig, EvaluationConfig, EvaluationSetup, check_planner_overrides,
                       cost_metric_weights, evaluate_checkpoint, evaluation_setup, make_planner, random_policy_success,
                       recorded_planner)
from .decomposition import DECOMPOSITION_PLANNERS, decompose_checkpoint, decomposition_planner, planning_decomposition
from .feature_spectra import (
    FeatureSpectrum,
    effective_rank,
    encode_probe,
    feature_spectrum,
)
from .local_cost import (
    LocalCostGrid,
    local_cost_grid,
    render_via_set_state,
    spearman_rho,
)
from .loss_vs_success import RunSummary, prediction_vs_success
from .prediction_loss import teacher_forced_loss
from .planning import (
    PairLabel,
    RandomBlockPolicy,
    evaluate_planning,
    goal_states_for_pairs,
    start_outcomes,
    write_episode_media,
)
from .protocol import EvalPairs, sample_eval_pairs, wilson_interval
from .ranking_accuracy import (
    OrderingComparison,
    compare_checkpoints,
    ordering_accuracies,
    paired_bootstrap_gap,
    pairwise_ordering_accuracy,
)
from .ranking_cases import (
    DIAGNOSTIC_HORIZONS,
    MIN_CANDIDATES,
    Candidate,
    RankingCase,
    build_case,
    build_cases,
    candidate_from_rollout,
    dataset_windows,
    execute_candidate,
)
from .ranking_costs import (
    action_blocks,
    encoded_costs,
    predicted_costs,
    squared_distance,
    terminal_cost,
)
from .scalar_logs import final_scalar, read_scalar_log
from .target_spectra import (
    ConditionTrace,
    SpectrumEvolution,
    TargetSpectrum,
    condition_number_trace,
    spectrum_evolution_from_log,
    target_spectrum,
    target_spectrum_evolution,
)

__all__ = [
    # planning evaluation
    "evaluate_checkpoint", "random_policy_success", "EvaluationConfig", "EvaluationSetup", "evaluation_setup",
    "CEMConfig", "make_planner", "COST_METRICS", "cost_metric_weights",
    "recorded_planner", "check_planner_overrides", "load_world_model", "RandomBlockPolicy",
    "teacher_forced_loss",
    "PairLabel", "evaluate_planning", "goal_states_for_pairs", "start_outcomes",
    "DECOMPOSITION_PLANNERS", "decompose_checkpoint", "decomposition_planner", "planning_decomposition",
    "write_episode_media", "EvalPairs", "sample_eval_pairs", "wilson_interval",
    # ranking
    "DIAGNOSTIC_HORIZONS", "MIN_CANDIDATES", "Candidate", "OrderingComparison", "RankingCase",
    "action_blocks", "build_case", "build_cases", "candidate_from_rollout", "compare_checkpoints", "dataset_windows",
    "encoded_costs", "execute_candidate", "ordering_accuracies", "paired_bootstrap_gap",
    "pairwise_ordering_accuracy", "predicted_costs", "squared_distance", "terminal_cost",
    # geometry
    "ConditionTrace", "FeatureSpectrum", "LocalCostGrid", "RunSummary", "SpectrumEvolution", "TargetSpectrum",
    "condition_number_trace", "effective_rank", "encode_probe", "feature_spectrum", "final_scalar",
    "local_cost_grid", "prediction_vs_success", "read_scalar_log", "render_via_set_state", "spearman_rho",
    "spectrum_evolution_from_log", "target_spectrum", "target_spectrum_evolution",
]
# plots and tables import matplotlib / write files: import them as aniso_rl.eval.plots / .tables.
