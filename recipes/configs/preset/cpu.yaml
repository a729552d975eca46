# What runs end to end on 2 CPU cores in <= 30 minutes (data, training, evaluation).
# Chosen by measurement (see CHANGELOG / issue notes): 64 px, CNN encoder, 3-layer predictor.
precision: auto              # auto | fp32 | bf16 (training and planning): bf16 on CPUs with AMX / AVX512-BF16, fp32
                             # elsewhere; trains and plans as well as fp32 (TwoRoom, PushT: docs/performance.md)
name: cpu
# The world model: a width-16 CNN at 64 px, 3-block predictor. Every WorldModelConfig field (aniso_rl/modules/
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
  cnn_width: 16                 # cnn
  cnn_depth: 4                  # cnn layers (stride 2 each)
  latent_dim: 128               # D
  projector_hidden: 512         # projector and pred_proj hidden width
  predictor_depth: 3            # AdaLN transformer blocks
  predictor_heads: 4
  predictor_dim_head: 32
  predictor_mlp_dim: 512
  dropout: 0.1                  # predictor
  action_hidden: 256            # action encoder MLP width
  action_conv_dim: 10           # action encoder Conv1d channels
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
  num_envs: 10            # 10 envs planned per call in one SerialEnv: 1.09 pairs/s vs 0.63 with 2 in a
  parallel: false         # ParallelEnv (TwoRoom, trained cpu model; 25 envs 0.84, 50 envs 0.54: docs/performance.md)
  split: val
  seed: 0
# The planning budget every planner of configs/planner/ takes its budget fields from (planner=cem: exactly
# aniso_rl.planners.CEM_BUDGETS["cpu"]; tests/planners/test_budgets.py checks they agree)
planning:
  num_candidates: 300
  top_k: 30
  optim_steps: 10
  planning_horizon: 5
  replan_every: 5
# The default planner's budget (configs/planner/cpu_default.yaml: iCEM, a fifth of the tuned CEM's FLOPs and
# plan time, non-inferior in every env: docs/planning.md; exactly aniso_rl.planners.ICEM_BUDGETS["cpu"]).
# planner=cem plans LeWM's CEM on `planning:` instead; the tuned files set both per env.
icem_planning:
  num_candidates: 130
  top_k: 10
  optim_steps: 8
