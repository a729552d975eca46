# recipes/rank_diagnostic.py: latent-cost ordering (paper App. "Latent-cost ordering diagnostic") of
# two checkpoints (LeWM vs AnisoWM) on identical candidate sets.
defaults:
  - env: tworoom
  - preset: cpu
  - optional tuned: ${env}_${preset}   # per-env settings of the preset (configs/tuned/)
  - _self_

baseline: ???              # model.pt of the LeWM run (kappa = 1)
treatment: ???             # model.pt of the AnisoWM run
data_dir: ???              # the dataset the pairs and dataset candidates come from
rollouts: []               # rollouts.pt of OTHER runs' evaluations on the same pairs (candidate sources)
split_seed: 3072           # the training runs' seed (episode-level split)
num_pairs: 50
dataset_candidates: 16     # dataset action windows replayed from each start state (the recorded
                           # continuation is always one of them)
seed: 0
device: cpu
out_dir: outputs/rank_diagnostic/${env.name}

hydra:
  run:
    dir: ${out_dir}/hydra/${now:%Y-%m-%d_%H-%M-%S}  # one folder per invocation: a rerun keeps the first .hydra/overrides.yaml
  sweep:  # -m: multirun.yaml here, each job's record in <job number>/ (hydra's default: ./multirun/)
    dir: outputs/rank_diagnostic/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
