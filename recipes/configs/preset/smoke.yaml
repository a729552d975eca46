# Seconds: CI smoke runs of the whole pipeline on a tiny dataset.
name: smoke
model: smoke
resolution: 32
data:
  episodes: 12
train:
  epochs: null
  steps: 6
  schedule_epochs: null
  batch_size: 8
  lr: 1.0e-3
  weight_decay: 1.0e-3
  adam_eps: 1.0e-8         # AdamW eps (torch's default, LeWM's)
  warmup_fraction: 0.2
  grad_clip: 1.0
  num_frames: 4
  val_fraction: 0.2
  log_every: 2
  checkpoint_every: 3
eval:
  num_pairs: 4
  num_envs: 2
  parallel: false         # SerialEnv: worker start-up would dominate a 4-pair run
  split: val
  seed: 0
cem:
  num_candidates: 16
  top_k: 4
  optim_steps: 2
  planning_horizon: 5
  replan_every: 5
