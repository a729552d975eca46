"""TorchRL-side glue for the environments: env factory and pixel conversion."""

from aniso_rl.envs.factory import GoalInfoReader, make_env, resolve_env_id, short_env_name
from aniso_rl.envs.pixels import from_model_pixels, resize_uint8_pixels, to_model_pixels

__all__ = [
    "GoalInfoReader",
    "make_env",
    "resolve_env_id",
    "short_env_name",
    "to_model_pixels",
    "from_model_pixels",
    "resize_uint8_pixels",
]
