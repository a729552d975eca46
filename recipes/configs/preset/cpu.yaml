# What runs end to end on 2 CPU cores in <= 30 minutes (data, training, evaluation).
# Chosen by measurement (see CHANGELOG / issue notes): 64 px, CNN encoder, 3-layer predictor.
name: cpu
model: cpu
resolution: 64
data:
  episodes: 2000
train:
  epochs: null
  steps: 2000
  schedule_epochs: null   # null: the schedule spans the steps
  batch_size: 64
  lr: 1.0e-3
  weight_decay: 1.0e-3
  adam_eps: 1.0e-8         # AdamW eps (torch's default, LeWM's)
  warmup_fraction: 0.01
  grad_clip: 1.0
  num_frames: 4
  val_fraction: 0.05
  log_every: 25
  checkpoint_every: 250
eval:
  num_pairs: 50
  num_envs: 2
  parallel: true          # ParallelEnv workers (false: SerialEnv in this process)
  split: val
  seed: 0
cem:
  num_candidates: 300
  top_k: 30
  optim_steps: 10
  planning_horizon: 5
  replan_every: 5
