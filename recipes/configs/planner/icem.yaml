# iCEM (aniso_rl.planners.LatentICEMPlanner): colored noise, a decaying population, elites kept across
# iterations and replans, momentum. Budget fields from the preset's planning: section (configs/planner/cem.yaml).
name: icem
planning_horizon: ${preset.planning.planning_horizon}   # H action blocks per plan
replan_every: ${preset.planning.replan_every}           # blocks executed before replanning, in [1, H]
optim_steps: ${preset.planning.optim_steps}             # iterations per plan
num_candidates: ${preset.planning.num_candidates}       # N: the first iteration's population
top_k: ${preset.planning.top_k}                         # K elites, 2 <= K, 2 K <= N
noise_beta: 2.0                                         # colored noise exponent beta (0: CEM's white noise)
population_decay: 1.25                                  # gamma of N_i = max(int(N gamma^-i), 2 K) (1: constant N)
keep_elites: 0.3                                        # fraction of the K elites kept (next iteration, next replan)
momentum: 0.1                                           # alpha of the mean / std updates, in [0, 1)
keep_mean: true                                         # the current mean is candidate 0 of every iteration
init_std: 1.0                                           # std of a fresh plan (normalised action space)
clamp_candidates: true                                  # candidates clipped into the env's action box
