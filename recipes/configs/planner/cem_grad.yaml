# CEM, then Adam from its final mean and best elites (aniso_rl.planners.LatentCEMGradPlanner). The CEM phase's
# budget from the preset's planning: section (configs/planner/cem.yaml).
name: cem_grad
planning_horizon: ${preset.planning.planning_horizon}   # H action blocks per plan
replan_every: ${preset.planning.replan_every}           # blocks executed before replanning, in [1, H]
optim_steps: ${preset.planning.optim_steps}             # CEM iterations per plan
num_candidates: ${preset.planning.num_candidates}       # N plans sampled per iteration
top_k: ${preset.planning.top_k}                         # K elites, 2 <= K <= N
grad_steps: 10                                          # Adam steps after the CEM
grad_restarts: 4                                        # sequences descended: CEM's mean and its best elites, <= K + 1
lr: 0.05                                                # Adam's step size (normalised action units)
keep_mean: true                                         # the current mean is candidate 0 of every CEM iteration
init_std: 1.0                                           # std of a fresh plan (normalised action space)
clamp_candidates: true                                  # candidates clipped into the env's action box
