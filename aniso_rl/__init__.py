"""aniso-rl: LeWorldModel and AnisoWM's Lambda-Reg on TorchRL.

Subpackages: ``objectives`` (SIGReg / Lambda-Reg and the losses), ``modules`` (encoders, predictor,
world model), ``planners`` (latent CEM), ``data`` (datasets, clip replay), ``envs`` (TorchRL glue),
``eval`` (planning evaluation and diagnostics), ``theory`` (closed forms), ``training`` (the loop).
"""

import os

# torchrl.envs imports mujoco, which picks its GL backend at import time; headless only EGL works.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
