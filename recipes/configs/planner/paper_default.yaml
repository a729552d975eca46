# The paper preset's default planner (train_lewm.py, evaluate.py without planner=; aniso_rl.planners.default_planner):
# LeWM's CEM on the preset's planning budget (configs/planner/cem.yaml).
defaults:
  - cem
  - _self_
