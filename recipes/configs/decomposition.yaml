# recipes/decomposition.py: where planning fails. The same CEM search on (i) the true simulator with the env's own goal
# distance, (ii) the true simulator with the latent cost, (iii) the latent rollout, on the comparison's checkpoints and pairs.
defaults:
  - preset: cpu
  - _self_

envs: [pusht, tworoom, reacher, cube]
kappas: [1.0, 2.0]
seed: 3072              # the comparison's first training seed: one checkpoint per env and kappa
checkpoint: outputs/compare/${preset.name}/{env}_kappa{kappa:g}_seed{seed}/model.pt   # compare.py's run dirs
checkpoints: {}         # "<env>_kappa<k>" -> a model.pt (overrides the pattern)
data_dirs: {}           # env -> dataset directory (default: data/<env>_<px>px_<episodes>ep, the preset's with its tuned file)
num_pairs: 200          # compare.py's pairs: the same pair seed and the checkpoint's split
pair_seed: 0
split_seed: null        # null: the checkpoint's split (recorded in model.pt)
device: cpu
planners: [simulator_outcome, simulator_latent, latent]   # (i), (ii), (iii); (i) does not use the model: one record per env
# The CEM budget of all three (the simulator runs each candidate: 100 x 6 candidates per plan is ~4-8 s on PushT,
# ~1.6 s on Reacher and ~1.3 s on TwoRoom (AMD EPYC Zen 5), ~8 s on Cube (13 ms per candidate on a Zen 3);
# the tuned latent CEM is 300 x 30). `budgets.<env>` overrides fields per env.
budget: {num_candidates: 100, top_k: 10, optim_steps: 6, planning_horizon: 5, replan_every: 5}
budgets: {}
planner_seed: 0
chunk_pairs: 20         # pairs per resumable chunk (each chunk a fresh planner with planner_seed)
workers: 2              # processes planning chunks side by side (one torch thread each)
sweep_dir: results/planners  # the planner sweep's records: its tuned-CEM baselines are the summary's last column
results_dir: results/planners/decomposition   # one JSON record per (env, kappa, planner), summary.md, decomposition.png
out_dir: outputs/decomposition/${preset.name} # the chunk files (not committed)
aggregate_only: false   # true: only rebuild summary.md and the figure from results_dir

hydra:
  run:
    dir: ${out_dir}/hydra/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/decomposition/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
