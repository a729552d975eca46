# @package _global_
# PushT at the cpu preset: merged by every recipe run with env=pusht preset=cpu (docs/reproduction.md).
preset:
  train:
    steps: 8000            # 2,000 steps: 21 % of 100 held-out pairs, the prediction loss still falling
  planning:                # planner=cem: aniso_rl.planners.CEM_BUDGETS["pusht_cpu"] (tests/planners/test_budgets.py)
    optim_steps: 30        # the paper's 30 iterations (10: the cpu preset)
  icem_planning:           # the default planner (iCEM): aniso_rl.planners.ICEM_BUDGETS["pusht_cpu"], a fifth of the
    num_candidates: 220    # tuned CEM's FLOPs (0.197x): the population shrinks 1.25x per iteration to 2K = 32
    top_k: 16
    optim_steps: 30
