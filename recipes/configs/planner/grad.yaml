# Gradient planning (aniso_rl.planners.LatentGradientPlanner): Adam on R action sequences through the
# differentiable rollout. Horizon, replanning and steps from the preset's planning: section (configs/planner/cem.yaml).
name: grad
planning_horizon: ${preset.planning.planning_horizon}   # H action blocks per plan
replan_every: ${preset.planning.replan_every}           # blocks executed before replanning, in [1, H]
optim_steps: ${preset.planning.optim_steps}             # Adam steps per plan (each: one rollout + backward of R plans)
num_restarts: 8                                         # R sequences descended at once (sequence 0: the warm start)
lr: 0.1                                                 # Adam's step size (normalised action units)
init_std: 1.0                                           # spread of restarts 1..R-1 around the warm start
clamp_candidates: true                                  # each step projected into the env's action box
