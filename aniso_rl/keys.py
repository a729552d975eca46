"""The default TensorDict keys of aniso-rl, in one place (batch-major ``[B, T, ...]``).

Every module and loss takes its keys as arguments (``in_keys`` / ``out_keys`` / ``set_keys``); these
constants are only the defaults, so a user's pipeline can rename anything.
"""

PIXELS = "pixels"  # uint8 [.., H, W, 3] in storage; float [.., 3, H, W] normalised in the model path
ACTION = "action"  # raw action [.., A]; after blocking [.., frameskip * A]
STATE = "state"  # simulator state, for success tests and restoring; never fed to the model
PROPRIO = "proprio"
GOAL_STATE = "goal_state"  # success target as the env reports it
EPISODE = "episode"  # trajectory id (SliceSampler traj_key)
STEP = "step"
EMBEDDING = "embedding"  # encoder latent z [.., D]
ACTION_EMBEDDING = "action_embedding"
NEXT_EMBEDDING = ("next", "embedding")
PREDICTED_EMBEDDING = ("next", "predicted_embedding")
GOAL_PIXELS = ("goal", "pixels")
GOAL_EMBEDDING = ("goal", "embedding")
GOAL = "goal"
PLANNER_MEAN = ("planner", "mean")
PLANNER_STD = ("planner", "std")
LOSS_PREDICTION = "loss_prediction"
LOSS_LAMBDAREG = "loss_lambdareg"

# ImageNet statistics: LeWM normalises uint8 RGB -> float with these (docs/lewm.md, Model).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
