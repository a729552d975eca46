# recipes/local_cost_geometry.py: latent cost around a goal on a grid of object positions (PushT block,
# Cube cube), everything else fixed, for two checkpoints side by side (paper Figs. "cost-main/additional").
defaults:
  - env: pusht
  - preset: cpu
  - optional tuned: ${env}_${preset}   # per-env settings of the preset (configs/tuned/)
  - _self_

checkpoints: ???          # {LeWM: .../model.pt, AnisoWM: .../model.pt}
data_dir: ???             # the goal configurations are dataset rows
split_seed: 3072
pair: 0                   # which evaluation pair's goal row to use
half_width: null          # grid half-width in the env's position units (default: 60 px PushT, 0.08 m Cube)
points: 21                # grid points per axis
device: cpu
out_dir: outputs/local_cost_geometry/${env.name}

hydra:
  run:
    dir: ${out_dir}/hydra/${now:%Y-%m-%d_%H-%M-%S}  # one folder per invocation: a rerun keeps the first .hydra/overrides.yaml
  sweep:  # -m: multirun.yaml here, each job's record in <job number>/ (hydra's default: ./multirun/)
    dir: outputs/local_cost_geometry/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
