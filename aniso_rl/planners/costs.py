"""The planners' goal costs (defined in :mod:`aniso_rl.goal_costs`, below the envs and the planners)."""

from ..goal_costs import CumulativeGoalCost, GoalCost, TerminalGoalCost

__all__ = ["GoalCost", "TerminalGoalCost", "CumulativeGoalCost"]
