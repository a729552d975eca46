"""The default TensorDict keys of aniso-rl, in one place (batch-major ``[B, T, ...]``).

Every module and loss takes its keys as arguments (``in_keys`` / ``out_keys`` / ``set_keys``); these
constants are only the defaults, so a user's pipeline can rename anything.
"""

PIXELS = "pixels"  # uint8 [.., H, W, 3] in storage; float [.., 3, H, W] normalised in the model path
ACTION = "action"  # raw action [.., A]; after blocking [.., frameskip * A]
STATE = "state"  # simulator state, for success tests and restoring; never fed to the model
PROPRIO = "proprio"
# [.., G] success target: what the env reports (set by reset options={"goal_state": ...}), what GoalInjector
# writes for the injected goal, and the dataset column; the one goal-state key
GOAL_STATE = "goal_state"
EPISODE = "episode"  # trajectory id (SliceSampler traj_key)
STEP = "step"
EMBEDDING = "embedding"  # encoder latent z [.., D]
ACTION_EMBEDDING = "action_embedding"
PREDICTED_EMBEDDING = ("next", "predicted_embedding")
GOAL_PIXELS = ("goal", "pixels")
GOAL_EMBEDDING = ("goal", "embedding")
GOAL = "goal"
PLANNER_MEAN = ("planner", "mean")
PLANNER_STD = ("planner", "std")
PLANNER_REMAINING = ("planner", "remaining")  # int64 [.., 1]: blocks of the plan left before replanning
PLANNER_COST = ("planner", "cost")  # [.., 1]: the best cost of the last plan (per planner: its docstring)
PLANNER_ELITES = ("planner", "elites")  # [.., E, H, A]: iCEM's kept elites, shifted into the next replan

# LatentWorldModelEnv's state (aniso_rl.envs.model_based): the predictor window of h latents, A block dim.
LATENT_EMBEDDINGS = ("latent", "embeddings")  # [.., h, D] window, right-aligned (zeros before)
LATENT_ACTIONS = ("latent", "actions")  # [.., h - 1, A] executed blocks between window latents
LATENT_LENGTH = ("latent", "length")  # int64 [.., 1] valid latents in the window (1 .. h)
LATENT_STEP = ("latent", "step")  # int64 [.., 1] steps since reset (indexes the cost's step weights)

# ActionBlockExpander (aniso_rl.envs.transforms): one env step runs one block of F raw steps.
BLOCK_STEPS = "block_steps"  # int64 [.., 1]: raw env steps the last block actually ran (< F after a done)
SUBSTEPS = "substeps"  # ("substeps", key): [.., F, ...] values after each raw step of the block

# Planning evaluation (aniso_rl.eval.planning): what it reads from each block, and which pair an episode runs.
SUBSTEP_OUTCOME = ("substeps", "outcome")  # [.., F] the env's outcome scalar after each raw step (< 1: success)
SUBSTEP_PIXELS = ("substeps", "pixels")  # uint8 [.., F, H, W, 3] the frame after each raw step
EVAL_PAIR = "eval_pair"  # int64 [.., 1]: index of the evaluation pair the episode runs (written at reset)

LOSS_PREDICTION = "loss_prediction"
LOSS_LAMBDAREG = "loss_lambdareg"
LOSS_OPEN_LOOP = "loss_open_loop"  # LeWMLoss with open_loop_steps > 0: the multi-step rollout term

# ImageNet statistics: LeWM normalises uint8 RGB -> float with these (docs/lewm.md, Model).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

# Loss diagnostics (detached scalars next to the loss_* terms; metrics.csv columns). One vocabulary for
# LambdaRegLoss and LeWMLoss: at kappa = 1 Lambda-Reg is SIGReg, so a LeWM run's loss_lambdareg and
# lambdareg_statistic are SIGReg's term and statistic.
LAMBDAREG_STATISTIC = "lambdareg_statistic"  # the statistic before the coeff (mean over time slices)
LEGACY_REGULARIZER_STATISTIC = "regularizer_statistic"  # the column of lambdareg_statistic in older metrics.csv files
TARGET_CONDITION_NUMBER = "target_condition_number"  # max v / min v of the learned target (<= kappa)
TARGET_VARIANCE_MIN = "target_variance_min"
TARGET_VARIANCE_MAX = "target_variance_max"
EMBEDDING_STD = "embedding_std"  # mean per-dim std of z over the batch: a collapse monitor
