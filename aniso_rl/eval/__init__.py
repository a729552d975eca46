"""Evaluation diagnostics: latent-cost ordering, geometry (target / feature spectra, local cost), plots, tables."""

from .geometry import (
    ConditionTrace,
    FeatureSpectrum,
    LocalCostGrid,
    RunSummary,
    SpectrumEvolution,
    TargetSpectrum,
    condition_number_trace,
    effective_rank,
    encode_probe,
    feature_spectrum,
    final_scalar,
    local_cost_grid,
    prediction_vs_success,
    read_scalar_log,
    render_via_set_state,
    spearman_rho,
    spectrum_evolution_from_log,
    target_spectrum,
    target_spectrum_evolution,
)
from ..training.model_file import load_world_model
from .evaluate import evaluate_checkpoint
from .planning import RandomBlockPolicy, evaluate_planning, goal_states_for_pairs, write_episode_media
from .protocol import EvalPairs, sample_eval_pairs, wilson_interval
from .ranking import (
    DIAGNOSTIC_HORIZONS,
    MIN_CANDIDATES,
    Candidate,
    OrderingComparison,
    RankingCase,
    action_blocks,
    build_case,
    build_cases,
    candidate_from_rollout,
    compare_checkpoints,
    encoded_costs,
    execute_candidate,
    ordering_accuracies,
    paired_bootstrap_gap,
    pairwise_ordering_accuracy,
    predicted_costs,
    squared_distance,
    terminal_cost,
)

__all__ = [
    # planning evaluation
    "evaluate_checkpoint", "load_world_model", "RandomBlockPolicy", "evaluate_planning", "goal_states_for_pairs",
    "write_episode_media", "EvalPairs", "sample_eval_pairs", "wilson_interval",
    # ranking
    "DIAGNOSTIC_HORIZONS", "MIN_CANDIDATES", "Candidate", "OrderingComparison", "RankingCase",
    "action_blocks", "build_case", "build_cases", "candidate_from_rollout", "compare_checkpoints",
    "encoded_costs", "execute_candidate", "ordering_accuracies", "paired_bootstrap_gap",
    "pairwise_ordering_accuracy", "predicted_costs", "squared_distance", "terminal_cost",
    # geometry
    "ConditionTrace", "FeatureSpectrum", "LocalCostGrid", "RunSummary", "SpectrumEvolution", "TargetSpectrum",
    "condition_number_trace", "effective_rank", "encode_probe", "feature_spectrum", "final_scalar",
    "local_cost_grid", "prediction_vs_success", "read_scalar_log", "render_via_set_state", "spearman_rho", "spectrum_evolution_from_log",
    "target_spectrum", "target_spectrum_evolution",
]
# plots and tables import matplotlib / write files: import them as aniso_rl.eval.plots / .tables.
