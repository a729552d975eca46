"""Planners: LeWM's latent CEM (a TorchRL MPC planner), its costs, the latent rollout as a TorchRL env, and the
module that resets it from pixels (to put before TorchRL's stock ``CEMPlanner`` / ``MPPIPlanner``)."""

from .cem import CEM_BUDGETS, PLANNER_COST, PLANNER_REMAINING, LatentCEMPlanner, cem_budget
from .costs import CumulativeGoalCost, GoalCost, TerminalGoalCost
from .latent_env import LATENT_ACTIONS, LATENT_EMBEDDINGS, LATENT_LENGTH, LATENT_STEP, LatentWorldModelEnv
from .latent_reset import LatentStateFromPixels

__all__ = [
    "LatentCEMPlanner", "CEM_BUDGETS", "cem_budget", "PLANNER_REMAINING", "PLANNER_COST",
    "GoalCost", "TerminalGoalCost", "CumulativeGoalCost",
    "LatentWorldModelEnv", "LatentStateFromPixels", "LATENT_EMBEDDINGS", "LATENT_ACTIONS", "LATENT_LENGTH", "LATENT_STEP",
]
