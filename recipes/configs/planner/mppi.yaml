# MPPI (aniso_rl.planners.LatentMPPIPlanner): the mean moves to the softmax(-cost / temperature)-weighted average
# of N plans per iteration. Budget fields from the preset's planning: section (configs/planner/cem.yaml; no elites).
name: mppi
planning_horizon: ${preset.planning.planning_horizon}   # H action blocks per plan
replan_every: ${preset.planning.replan_every}           # blocks executed before replanning, in [1, H]
optim_steps: ${preset.planning.optim_steps}             # iterations per plan
num_candidates: ${preset.planning.num_candidates}       # N plans sampled per iteration
temperature: 1.0                                        # lambda of the weights, in the cost's units (> 0)
keep_mean: true                                         # the current mean is candidate 0 of every iteration
update_std: true                                        # refit the std to the weighted std of the candidates
init_std: 1.0                                           # std of a fresh plan (normalised action space)
clamp_candidates: true                                  # candidates clipped into the env's action box
