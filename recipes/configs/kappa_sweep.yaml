# recipes/kappa_sweep.py: train + evaluate one run per (kappa, seed) with recipes/train_lewm.py, then
# a table and plots of success vs kappa and of the realised target condition number vs its bound.
defaults:
  - env: tworoom
  - preset: cpu
  - optional tuned: ${env}_${preset}   # per-env settings of the preset (configs/tuned/)
  - _self_

kappas: [1.0, 1.25, 2.0, 4.0, 8.0, 16.0]
seeds: [3072]
out_dir: outputs/kappa_sweep/${env.name}_${preset.name}
data_dir: null          # null: train_lewm's default for the env/preset (shared by all runs)
train_overrides: []     # extra hydra overrides for every run, e.g. ["preset.train.steps=500"]

hydra:
  run:
    dir: ${out_dir}/hydra/${now:%Y-%m-%d_%H-%M-%S}  # one folder per invocation: a rerun keeps the first .hydra/overrides.yaml
  sweep:  # -m: multirun.yaml here, each job's record in <job number>/ (hydra's default: ./multirun/)
    dir: outputs/kappa_sweep/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
