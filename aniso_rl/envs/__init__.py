"""TorchRL-side glue for the environments: env factory, pixel conversion, the planning transforms and the
world model's latent rollout as a TorchRL env (:mod:`aniso_rl.envs.model_based`)."""

# MUJOCO_GL (read by mujoco, which `import torchrl.envs` imports) is defaulted by aniso_envs, which
# aniso_rl/__init__.py imports before this package runs.
from aniso_rl.envs.factory import (
    INFO_KEYS,
    GoalInfoReader,
    GymGoalEnv,
    info_spec,
    make_env,
    resolve_env_id,
    short_env_name,
)
from aniso_rl.envs.model_based import LatentWorldModelEnv
from aniso_rl.envs.pixels import from_model_pixels, resize_uint8_pixels, to_model_pixels
from aniso_rl.envs.transforms import (
    ActionBlockExpander,
    GoalInjector,
    ModelPixels,
    denormalize_blocks,
    make_planning_env,
    normalize_blocks,
)

__all__ = [
    "GoalInfoReader",
    "GymGoalEnv",
    "INFO_KEYS",
    "info_spec",
    "make_env",
    "resolve_env_id",
    "short_env_name",
    "to_model_pixels",
    "from_model_pixels",
    "resize_uint8_pixels",
    "ModelPixels",
    "GoalInjector",
    "ActionBlockExpander",
    "denormalize_blocks",
    "normalize_blocks",
    "make_planning_env",
    "LatentWorldModelEnv",
]
