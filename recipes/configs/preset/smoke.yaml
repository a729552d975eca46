# Seconds: CI smoke runs of the whole pipeline on a tiny dataset.
precision: fp32              # auto | fp32 | bf16 (training and planning): the same numbers on every machine (tests)
name: smoke
# The world model: the smallest that runs the pipeline. Every WorldModelConfig field (aniso_rl/modules/
# world_model.py) is listed, so any can be overridden on the command line (preset.model.latent_dim=64);
# action_dim and history come from the env. `name` picks the world model (aniso_rl.modules.WORLD_MODELS):
# lewm, or frozen_encoder (the same architecture, its encoder backbone frozen at a random draw; its seed:
# +preset.model.encoder_seed=N, default 0).
model:
  name: lewm                    # lewm | frozen_encoder
  image_size: ${..resolution}   # input side in px: the data's resolution
  encoder: cnn                  # vit | cnn
  patch_size: 14                # vit
  encoder_dim: 192              # backbone output (ViT width)
  encoder_depth: 12             # vit layers
  encoder_heads: 3              # vit
  encoder_mlp_dim: 768          # vit
  cnn_width: 8                  # cnn
  cnn_depth: 3                  # cnn layers (stride 2 each)
  latent_dim: 32                # D
  projector_hidden: 64          # projector and pred_proj hidden width
  predictor_depth: 1            # AdaLN transformer blocks
  predictor_heads: 2
  predictor_dim_head: 16
  predictor_mlp_dim: 64
  dropout: 0.0                  # predictor
  action_hidden: 32             # action encoder MLP width
  action_conv_dim: 10           # action encoder Conv1d channels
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
  fit_clips: 512          # train_lewm.py's fit measurement: 2 x 512 clips (the dataset holds ~700), not 2 x 4,096
# The planning budget every planner of configs/planner/ takes its budget fields from (planner=cem: exactly
# aniso_rl.planners.CEM_BUDGETS["smoke"]; tests/planners/test_budgets.py checks they agree)
planning:
  num_candidates: 16
  top_k: 4
  optim_steps: 2
  planning_horizon: 5
  replan_every: 5
