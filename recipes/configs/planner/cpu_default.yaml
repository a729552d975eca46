# The cpu preset's default planner (train_lewm.py, evaluate.py without planner=; aniso_rl.planners.default_planner):
# iCEM on the preset's icem_planning budget (per env from configs/tuned/), a fifth of the tuned CEM's FLOPs,
# non-inferior to it in every env (docs/planning.md). Any option can be set for one run (planner.optim_steps=10);
# planner=cem plans LeWM's CEM on preset.planning, planner=icem iCEM on that same CEM budget.
defaults:
  - icem
  - _self_
num_candidates: ${preset.icem_planning.num_candidates}
top_k: ${preset.icem_planning.top_k}
optim_steps: ${preset.icem_planning.optim_steps}
