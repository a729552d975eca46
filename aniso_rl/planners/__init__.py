"""Planners: LeWM's latent CEM (a TorchRL MPC planner), its costs, and the module that resets the latent env
from pixels (to put before TorchRL's stock ``CEMPlanner`` / ``MPPIPlanner``).

``LatentWorldModelEnv`` lives in :mod:`aniso_rl.envs.model_based` (beside TorchRL's
``torchrl.envs.model_based``); it is re-exported here because the planners are built on it.
"""

from ..envs.model_based import LatentWorldModelEnv
from .cem import LatentCEMPlanner
from .costs import CumulativeGoalCost, GoalCost, TerminalGoalCost
from .latent_reset import LatentStateFromPixels

__all__ = [
    "LatentCEMPlanner",
    "GoalCost", "TerminalGoalCost", "CumulativeGoalCost",
    "LatentWorldModelEnv", "LatentStateFromPixels",
]
