# @package _global_
# toy_separation.py sweep=quick: the smoke configuration of the tests (8 runs, about 20 s on one core).
# Later command-line overrides still apply (sweep=quick seeds=3).
noise_scales: [0.3, 0.03]
seeds: 2
lambdareg_kappas: [cond]
train:
  steps: 200
  num_train: 2048
  num_heldout: 512
  hidden: 32
  num_noise_samples: 16
  grid_radii: 10
  grid_angles: 180
