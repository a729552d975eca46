# recipes/kappa_sweep.py: the kappa sweep on the comparison's protocol (recipes/compare.py's data, split,
# tuned settings and 200 pairs), each run paired with the comparison's kappa = 1 run of its seed (issue 31).
defaults:
  - env: pusht         # composed as in every recipe (the tuned file below); the sweep's envs are `envs` (env= is refused)
  - preset: cpu
  - optional tuned: ${env}_${preset}   # per-env settings of the preset (configs/tuned/); each run composes its own
  - _self_

envs: [pusht, reacher]
kappas: [1.25, 2.0, 4.0, 8.0, 16.0]   # training order; kappa 1 (the baseline) is always included
seeds: [3072]
train: true            # false: only aggregate what exists (missing runs are listed, not trained)
# The rule: a kappa with McNemar p < alpha against kappa 1 needs these seeds before it is a finding; with
# train=true they are trained (kappa 1 at them: the comparison's records). []: never.
confirm_seeds: [1234, 42]
alpha: 0.05

# The comparison's protocol (recipes/configs/compare.yaml): a record of other settings is refused
data_seed: 3072
split_seed: 0
pair_seed: 0
num_pairs: 200
data_dirs: {}          # env -> dataset directory (default: train_lewm.py's data/<env>_<px>px_<episodes>ep)
train_overrides: []    # extra train_lewm.py overrides for every run; non-empty: the comparison's records
                       # (trained without) are refused, so set record_kappas=[] to train kappa 1 and 2 too
comparison_dir: results/compare_${preset.name}  # runs/<env>_kappa<k>_seed<s>.json, pairs/<env>.json
record_kappas: [1.0, 2.0]   # taken from the comparison's records, never trained here
# model.pt of recorded runs whose own checkpoints are gone (the J_enc / J_pred gaps need them; the kappa-1
# one of an (env, seed) is the reference of every gap there): run name -> file. An env without its kappa-1
# file records the gaps as missing, with the reason.
record_checkpoints:
  pusht_kappa1_seed3072: results/planners/checkpoints/pusht_kappa1_seed3072.pt
  pusht_kappa2_seed3072: results/planners/checkpoints/pusht_kappa2_seed3072.pt
  reacher_kappa1_seed3072: results/planners/checkpoints/reacher_kappa1_seed3072.pt
  reacher_kappa2_seed3072: results/planners/checkpoints/reacher_kappa2_seed3072.pt
bootstrap_samples: 10000
ranking:               # the ordering cases (recipes/rank_diagnostic.py's defaults, dataset candidates only)
  num_pairs: 50        # evaluation starts (sampled as the runs' pairs are)
  dataset_candidates: 16
  seed: 0
  bootstrap_samples: 10000
device: cpu            # the ordering diagnostic's
paper:                 # the paper's kappa sweep (single runs, 50 pairs, success %)
  kappas: [1.25, 2, 4, 8, 16]
  pairs: 50
  success:
    tworoom: [90, 90, 92, 92, 94]
    reacher: [90, 90, 84, 84, 86]
    pusht: [94, 98, 92, 92, 92]
    cube: [82, 78, 78, 78, 78]
out_dir: outputs/kappa_sweep           # run directories out_dir/<env>_<preset>/kappa<k>_seed<s> (not committed)
results_dir: results/kappa_sweep       # one JSON record per run, summary.md / .json, <env>.png (committed)

hydra:
  run:
    dir: ${out_dir}/hydra/${now:%Y-%m-%d_%H-%M-%S}  # one folder per invocation: a rerun keeps the first .hydra/overrides.yaml
  sweep:  # -m: multirun.yaml here, each job's record in <job number>/ (hydra's default: ./multirun/)
    dir: outputs/kappa_sweep/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
