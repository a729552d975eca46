# recipes/planner_sweep.py: success per unit compute, every planner at several budgets, on the comparison's checkpoints.
defaults:
  - preset: cpu
  - _self_

envs: [pusht, tworoom, reacher, cube]
kappas: [1.0, 2.0]
seed: 3072              # the comparison's first training seed: one checkpoint per env and kappa
checkpoint: outputs/compare/${preset.name}/{env}_kappa{kappa:g}_seed{seed}/model.pt   # compare.py's run dirs
checkpoints: {}         # "<env>_kappa<k>" -> a model.pt (overrides the pattern, e.g. tworoom_kappa2: path/model.pt)
data_dirs: {}           # env -> dataset directory (default: data/<env>_<px>px_<episodes>ep, the preset's with its tuned file)
num_pairs: 200          # compare.py's pairs: the same pair seed and the checkpoint's split
pair_seed: 0
planner_seed: null      # the searches' seed (null: pair_seed); another value draws every run again on the same pairs,
                        # with its own tuned-CEM baseline (records *_pseed<N>); the pooled rows pool over the draws
split_seed: null        # null: the checkpoint's split (recorded in model.pt; compare.py's split_seed 0)
device: cpu
# The grid. Every planner entry runs each of its budgets at every replan_every (an int, or H: the whole plan,
# warm-started from the tail of the previous one). A run's options: the env's tuned CEM budget
# (aniso_rl.planners.cem_budget(preset, env); the fields the planner takes), then `options`, then the budget.
# The tuned CEM budget at replan_every H is the baseline, run first, always; every record is compared with it.
# Budgets: the tuned CEM of pusht / reacher / cube is 300 x 30 iterations, so 3 / 10 / 30 iterations span
# 1/10x to 1x of its plan time (tworoom's is 10 iterations: 0.3x to 3x); the gradient planner's Adam step is one
# rollout + backward of R plans (~3 x R candidate rollouts), so R = 32 at 10 / 30 / 100 steps spans ~0.1x to 1x.
run_planners: [cem, icem, mppi, grad, cem_grad]   # the entries of `planners` this invocation runs
planners:
  cem:
    options: {}
    budgets: [{optim_steps: 3}, {optim_steps: 10}, {optim_steps: 30}]
  icem:
    options: {}
    budgets: [{optim_steps: 3}, {optim_steps: 10}, {optim_steps: 30}]
  mppi:
    options: {}
    budgets: [{optim_steps: 3}, {optim_steps: 10}, {optim_steps: 30}]
  grad:
    options: {num_restarts: 32}
    budgets: [{optim_steps: 10}, {optim_steps: 30}, {optim_steps: 100}]
  cem_grad:
    options: {grad_steps: 10, grad_restarts: 4}
    budgets: [{optim_steps: 3}, {optim_steps: 10}, {optim_steps: 25}]
replan_every: [1, H]
cost: terminal           # every run's goal cost: terminal (LeWM) | cumulative; a record names it when not terminal
cost_gamma: null         # cumulative: weight gamma^(H-1-t) of step t (null: 1)
cost_metric: euclidean   # the cost's latent distance: euclidean (LeWM) | target (the learned target's Mahalanobis
                         # distance, weights 1 / v of model.pt's target_variances; kappa 1: euclidean)
media_episodes: 0        # episodes.png / .mp4 per evaluation (0: none; the sweep needs the outcomes only)
results_dir: results/planners                      # one JSON record per run, summary.md, <env>.png (committed)
levers_dir: ${results_dir}/../levers   # a run with another cost is also a lever record there (results/levers), against its terminal-cost twin (null: none)
out_dir: outputs/planner_sweep/${preset.name}       # the evaluation folders (not committed)
aggregate_only: false    # true: only rebuild summary.md and the figures from results_dir

hydra:
  run:
    dir: ${out_dir}/hydra/${now:%Y-%m-%d_%H-%M-%S}
  sweep:  # -m: multirun.yaml here, each job's record in <job number>/ (hydra's default: ./multirun/)
    dir: outputs/planner_sweep/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
