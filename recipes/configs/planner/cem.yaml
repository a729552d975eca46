# LeWM's latent CEM (aniso_rl.planners.LatentCEMPlanner; the default of the paper and smoke presets,
# configs/planner/<preset>_default.yaml). The budget fields come from
# the preset's planning: section (per env from configs/tuned/); any option can be set for one run
# (planner.optim_steps=30). The other planners: planner=icem | mppi | grad | cem_grad.
name: cem
planning_horizon: ${preset.planning.planning_horizon}   # H action blocks per plan
replan_every: ${preset.planning.replan_every}           # blocks executed before replanning, in [1, H]
optim_steps: ${preset.planning.optim_steps}             # CEM iterations per plan
num_candidates: ${preset.planning.num_candidates}       # N plans sampled per iteration
top_k: ${preset.planning.top_k}                         # K elites the mean / std are refit to, 2 <= K <= N
keep_mean: true                                         # the current mean is candidate 0 of every iteration
init_std: 1.0                                           # std of a fresh plan (normalised action space)
clamp_candidates: true                                  # candidates clipped into the env's action box
