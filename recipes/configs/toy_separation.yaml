# recipes/toy_separation.py: the toy prediction-planning separation (paper Fig. "toy"; issue 5, section 3).
# Run: python recipes/toy_separation.py [sweep=quick] [out_dir=...] [overwrite=true] [any key below=...]
# sweep=quick (configs/sweep/quick.yaml): the smoke configuration of the tests, 2 noise scales, 2 seeds,
# 200 steps, about 20 s on one core. The configuration lives here only: the recipe reads nothing else.
out_dir: outputs/toy_separation
overwrite: false        # discard results from a different configuration instead of refusing to resume
workers: 1              # processes (one thread each); 2 halves the wall time on a 2-core machine
noise_scales: [0.3, 0.1, 0.03, 0.01]   # process-noise std sigma: spans 30x
seeds: 10
# methods: SIGReg, and Lambda-Reg at kappa = cond(Sigma) and one larger kappa ("cond", "cond^2" or numbers)
lambdareg_kappas: [cond, "cond^2"]
system:                 # aniso_rl.theory.toy_system.ToySystem: Sigma = diag(1.6, 0.4), cond 4
  contraction: [0.8660254037844386, 0.0]
  innovation_var: 0.4
  action_bound: 0.5
  goal_distance: 1.0
  goal_angles_deg: [45.0, 135.0, 225.0, 315.0]
train:                  # aniso_rl.theory.toy_experiment.ToyTrainConfig
  steps: 1000
  batch_size: 128       # N per statistic slice (LeWM: 128); slices: f(x) and f(x')
  num_train: 16384
  num_heldout: 2048
  hidden: 64
  depth: 2
  lr: 0.003
  target_lr: 0.03
  lam: 0.1
  num_directions: 32
  num_noise_samples: 64
  grid_radii: 40
  grid_angles: 720

defaults:
  - _self_
  - sweep: full           # the paper's sweep as above; sweep=quick for the smoke configuration
  - override hydra/job_logging: stdout
  - override hydra/hydra_logging: disabled

hydra:
  run:
    dir: .
  output_subdir: null
  sweep:  # -m: multirun.yaml here (hydra's default: ./multirun/); no per-job record (output_subdir: null)
    dir: outputs/toy_separation/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: .
  job:
    chdir: false
