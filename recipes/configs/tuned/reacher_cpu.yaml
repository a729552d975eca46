# @package _global_
# Reacher at the cpu preset: merged by every recipe run with env=reacher preset=cpu (docs/reproduction.md).
preset:
  resolution: 96           # 64 px: LeWM 43.8 % over 3 seeds; 96 px: 52.7 % on the same 200 pairs (McNemar p 0.0013):
                           # the success test (joints within 0.05 rad) is ~1 px of finger motion at 64 px
  data:                    # the comparison's Reacher datasets were collected with the unsalted generator: with
    policy: aniso_envs.policies:make_unsalted_policy   # data_seed 3072 a fresh machine collects their rows
  train:
    steps: 4000            # at 96 px 4,000 steps fit better than 8,000 at 64 px (loss 0.024 vs 0.027) in ~34 min here
  planning:                # planner=cem: aniso_rl.planners.CEM_BUDGETS["reacher_cpu"] (tests/planners/test_budgets.py)
    optim_steps: 30        # the paper's 30 iterations (10: the cpu preset)
  icem_planning:           # the default planner (iCEM): aniso_rl.planners.ICEM_BUDGETS["reacher_cpu"], a fifth of the
    num_candidates: 220    # tuned CEM's FLOPs (0.197x): the population shrinks 1.25x per iteration to 2K = 32
    top_k: 16
    optim_steps: 30
