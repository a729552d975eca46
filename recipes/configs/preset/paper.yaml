# The paper / LeWM configuration, exactly (needs a GPU): ViT-Tiny/14 at 224 px, batch 128,
# AdamW 5e-5 (wd 1e-3; 0 for the target logits), warmup over 1 % of a 100-epoch budget then cosine,
# stepped per batch, stopped after 15 epochs (AnisoWM; LeWM stops after 10), CEM 300 / 30 / 30.
precision: auto              # auto | fp32 | bf16 (training and planning): bf16 on GPUs (LeWM trains in bf16) and AMX CPUs
name: paper
# The world model: LeWM's architecture exactly (18.03 M parameters). Every WorldModelConfig field (aniso_rl/modules/
# world_model.py) is listed, so any can be overridden on the command line (preset.model.latent_dim=64);
# action_dim and history come from the env. `name` picks the world model (aniso_rl.modules.WORLD_MODELS):
# lewm, or frozen_encoder (the same architecture, its encoder backbone frozen at a random draw; its seed:
# +preset.model.encoder_seed=N, default 0).
model:
  name: lewm                    # lewm | frozen_encoder
  image_size: ${..resolution}   # input side in px: the data's resolution
  encoder: vit                  # vit | cnn
  patch_size: 14                # vit
  encoder_dim: 192              # backbone output (ViT width)
  encoder_depth: 12             # vit layers
  encoder_heads: 3              # vit
  encoder_mlp_dim: 768          # vit
  cnn_width: 32                 # cnn
  cnn_depth: 4                  # cnn layers (stride 2 each)
  latent_dim: 192               # D
  projector_hidden: 2048        # projector and pred_proj hidden width
  predictor_depth: 6            # AdaLN transformer blocks
  predictor_heads: 16
  predictor_dim_head: 64
  predictor_mlp_dim: 2048
  dropout: 0.1                  # predictor
  action_hidden: 768            # action encoder MLP width
  action_conv_dim: 10           # action encoder Conv1d channels
resolution: 224
data:
  episodes: 10000
train:
  epochs: 15
  steps: null             # null: epochs x (clips / batch_size)
  schedule_epochs: 100    # the scheduler's horizon (LeWM: a 100-epoch budget)
  batch_size: 128
  lr: 5.0e-5
  weight_decay: 1.0e-3
  adam_eps: 1.0e-8         # AdamW eps (torch's default, LeWM's)
  warmup_fraction: 0.01
  grad_clip: 1.0
  num_frames: 4
  val_fraction: 0.05
  log_every: 50
  checkpoint_every: 1000
eval:
  num_pairs: 50
  num_envs: 4
  parallel: true          # ParallelEnv workers (false: SerialEnv in this process)
  split: val              # held-out episodes; "train" = LeWM's behaviour
  seed: 0
# The planning budget every planner of configs/planner/ takes its budget fields from (planner=cem: exactly
# aniso_rl.planners.CEM_BUDGETS["paper"]; tests/planners/test_budgets.py checks they agree)
planning:
  num_candidates: 300
  top_k: 30
  optim_steps: 30
  planning_horizon: 5
  replan_every: 5         # execute all 5 blocks before replanning
