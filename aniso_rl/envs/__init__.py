"""TorchRL-side glue for the environments: env factory and pixel conversion."""

import os

# `import torchrl.envs` imports mujoco, which picks its GL backend at import time; headless only EGL
# works (docs/environments.md). Set it before any torchrl import of this package (the user's choice wins).
os.environ.setdefault("MUJOCO_GL", "egl")

from aniso_rl.envs.factory import INFO_KEYS, GoalInfoReader, info_spec, make_env, resolve_env_id, short_env_name
from aniso_rl.envs.pixels import from_model_pixels, resize_uint8_pixels, to_model_pixels

__all__ = [
    "GoalInfoReader",
    "INFO_KEYS",
    "info_spec",
    "make_env",
    "resolve_env_id",
    "short_env_name",
    "to_model_pixels",
    "from_model_pixels",
    "resize_uint8_pixels",
]
