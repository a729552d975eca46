# @package _global_
# Cube at the cpu preset: merged by every recipe run with env=cube preset=cpu (docs/reproduction.md).
preset:
  train:
    steps: 8000            # as PushT (2,000 steps planned 42 % Reacher, 36 % Cube on 50 pairs)
  planning:                # planner=cem: aniso_rl.planners.CEM_BUDGETS["cube_cpu"] (tests/planners/test_budgets.py)
    optim_steps: 30        # the paper's 30 iterations (10: the cpu preset)
  icem_planning:           # the default planner (iCEM): aniso_rl.planners.ICEM_BUDGETS["cube_cpu"], a fifth of the
    num_candidates: 220    # tuned CEM's FLOPs (0.197x): the population shrinks 1.25x per iteration to 2K = 32
    top_k: 16
    optim_steps: 30
