"""The planners' goal costs (defined in :mod:`aniso_rl.goal_costs`, below the envs and the planners)."""

from ..goal_costs import (GOAL_COSTS, CumulativeGoalCost, GoalCost, TerminalGoalCost, make_goal_cost, squared_distance,
                          target_metric)

__all__ = ["GoalCost", "TerminalGoalCost", "CumulativeGoalCost", "GOAL_COSTS", "make_goal_cost", "target_metric",
           "squared_distance"]
