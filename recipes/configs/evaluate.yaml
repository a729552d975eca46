# recipes/evaluate.py checkpoint=... env=... : LeWM's planning protocol on a trained model.pt.
defaults:
  - env: tworoom
  - preset: cpu
  - planner: ${preset}_default        # the preset's default planner (configs/planner/<preset>_default.yaml; cpu: iCEM,
                                       # paper / smoke: CEM); planner=cem|icem|mppi|grad|cem_grad picks another
  - optional tuned: ${env}_${preset}   # per-env settings of the preset (configs/tuned/)
  - _self_

checkpoint: ???       # a model.pt written by recipes/train_lewm.py
data_dir: ???         # the dataset the pairs are drawn from (the training dataset: same split seed)
split_seed: null      # null: the training run's split (recorded in model.pt); another value is refused on that dataset
device: cpu
random_baseline: true
cost: terminal        # the planner's goal cost: terminal (LeWM: the last predicted latent) | cumulative (every step)
cost_gamma: null      # cumulative: weight gamma^(H-1-t) of step t (null: 1, every step alike)
cost_metric: euclidean  # the cost's latent distance: euclidean (LeWM) | target (the learned target's Mahalanobis
                        # distance, weights 1 / v of model.pt's target_variances; a kappa-1 model: euclidean)
out_dir: outputs/evaluate/${env.name}_${preset.name}

hydra:
  run:
    dir: ${out_dir}/hydra/${now:%Y-%m-%d_%H-%M-%S}  # one folder per invocation: a rerun keeps the first .hydra/overrides.yaml
  sweep:  # -m: multirun.yaml here, each job's record in <job number>/ (hydra's default: ./multirun/)
    dir: outputs/evaluate/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
