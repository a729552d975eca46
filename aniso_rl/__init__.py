"""aniso-rl: LeWorldModel and AnisoWM's Lambda-Reg on TorchRL.

Subpackages: ``objectives`` (SIGReg / Lambda-Reg and the losses), ``modules`` (encoders, predictor,
world model), ``planners`` (latent MPC: CEM, iCEM, MPPI, gradient), ``data`` (datasets, clip replay),
``envs`` (TorchRL glue), ``eval`` (planning evaluation and diagnostics), ``theory`` (closed forms),
``training`` (the loop).
"""

# First, before any subpackage imports torchrl.envs (which imports mujoco, and mujoco picks its GL backend
# once, at import): aniso_envs defaults MUJOCO_GL=egl, the one backend that renders without a display.
import aniso_envs  # noqa: F401

__version__ = "0.1.0"
