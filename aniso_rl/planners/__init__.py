"""Planners: the latent MPC planner base (:mod:`aniso_rl.planners.mpc`, the extension point: a planner is its
optimiser), LeWM's latent CEM (a TorchRL MPC planner), iCEM, MPPI, gradient descent and CEM + gradient on the
same batched rollout, the planners by name (:data:`PLANNERS`, :class:`PlannerConfig`,
:func:`make_latent_planner`: :mod:`aniso_rl.planners.registry`), the costs, the simulator stand-in for the
world model (:mod:`aniso_rl.planners.simulator`: search on the true env), the named CEM budgets (those of the
recipes' presets, :mod:`aniso_rl.planners.budgets`), each preset's default planner
(:mod:`aniso_rl.planners.defaults`), and the module that resets the latent env from pixels (to put before
TorchRL's stock ``CEMPlanner`` / ``MPPIPlanner``).

``LatentWorldModelEnv`` lives in :mod:`aniso_rl.envs.model_based` (beside TorchRL's
``torchrl.envs.model_based``); it is re-exported here because the planners are built on it.
"""

from ..envs.model_based import LatentWorldModelEnv
from .budgets import CEM_BUDGETS, CEMBudget, cem_budget
from .cem import LatentCEMPlanner
from .defaults import DEFAULT_PLANNER_NAMES, ICEM_BUDGETS, default_planner
from .gradient import LatentCEMGradPlanner, LatentGradientPlanner
from .icem import LatentICEMPlanner, colored_noise
from .costs import (GOAL_COSTS, CumulativeGoalCost, GoalCost, TerminalGoalCost, make_goal_cost, squared_distance,
                    target_metric)
from .latent_reset import LatentStateFromPixels
from .mpc import LatentMPCPlanner, PlanProblem
from .mppi import LatentMPPIPlanner
from .registry import PLANNERS, PlannerConfig, make_latent_planner, planner_class, planner_options
from .simulator import SIMULATOR_MODES, SimulatorOutcomeCost, SimulatorRollout

__all__ = [
    "LatentMPCPlanner", "PlanProblem", "LatentCEMPlanner",
    "LatentICEMPlanner", "colored_noise", "LatentMPPIPlanner", "LatentGradientPlanner", "LatentCEMGradPlanner",
    "PLANNERS", "PlannerConfig", "make_latent_planner", "planner_class", "planner_options",
    "CEMBudget", "CEM_BUDGETS", "cem_budget", "DEFAULT_PLANNER_NAMES", "ICEM_BUDGETS", "default_planner",
    "GoalCost", "TerminalGoalCost", "CumulativeGoalCost", "GOAL_COSTS", "make_goal_cost", "target_metric",
    "squared_distance",
    "LatentWorldModelEnv", "LatentStateFromPixels",
    "SimulatorRollout", "SimulatorOutcomeCost", "SIMULATOR_MODES",
]
