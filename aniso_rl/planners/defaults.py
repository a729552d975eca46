"""The planner each preset plans with by default: LeWM's CEM at ``paper`` and ``smoke``, iCEM at ``cpu``.

At the cpu preset iCEM is non-inferior to the tuned CEM in all four envs at a fifth of its FLOPs. The paired
difference over both kappas, in points [95 % CI] (docs/planning.md):

* PushT +3.8 [+1.3, +6.3] (better, 1,200 episodes), Reacher +1.2 [-2.1, +4.4] (1,600), Cube -0.7 [-2.3, +0.9]
  (1,200), all at 220 x 30 with 16 elites;
* TwoRoom -0.9 [-2.9, +1.3] (1,200) at 130 x 8 with 10 elites.

Planning the cpu preset's 10 envs per call, its plans take 0.157-0.163x (220 x 30) and 0.144-0.166x (130 x 8)
of the tuned CEM's time at one and two threads. The per-env budget is a fifth of that env's tuned CEM budget
(``cem_budget``):

    preset  env                  planner  N candidates  K elites  iterations  FLOPs / tuned CEM's
    paper   every env            cem      300           30        30          1
    smoke   every env            cem      16            4         2           1
    cpu     pusht, reacher, cube icem     220           16        30          0.197 (tuned CEM 300 x 30)
    cpu     every other env      icem     130           10        8           0.188 (tuned CEM 300 x 10)

iCEM's other options are its defaults: colored noise beta 2, population decay 1.25 down to 2K, 30 % of the
elites kept, momentum 0.1. The recipes' yaml holds the same numbers and the library never reads it. The
defaults are ``recipes/configs/planner/<preset>_default.yaml``; iCEM's budget is the preset's
``icem_planning:`` section, set per env by the tuned files. ``tests/planners/test_budgets.py`` composes every
preset x env config and checks that it equals :func:`default_planner`.
"""

from __future__ import annotations

from types import MappingProxyType

from .budgets import CEMBudget, cem_budget
from .registry import PlannerConfig

__all__ = ["DEFAULT_PLANNER_NAMES", "ICEM_BUDGETS", "default_planner"]

# Read-only, as CEM_BUDGETS: a changed entry would change every later lookup.
DEFAULT_PLANNER_NAMES: MappingProxyType[str, str] = MappingProxyType({"paper": "cem", "cpu": "icem", "smoke": "cem"})

_ICEM_CPU = CEMBudget(num_candidates=130, top_k=10, optim_steps=8, planning_horizon=5, replan_every=5)
ICEM_BUDGETS: MappingProxyType[str, CEMBudget] = MappingProxyType({
    "cpu": _ICEM_CPU,  # a fifth of CEM_BUDGETS["cpu"] (300 x 10)
    # the envs whose tuned CEM is 300 x 30 (recipes/configs/tuned/<env>_cpu.yaml)
    "pusht_cpu": _ICEM_CPU.replace(num_candidates=220, top_k=16, optim_steps=30),
    "reacher_cpu": _ICEM_CPU.replace(num_candidates=220, top_k=16, optim_steps=30),
    "cube_cpu": _ICEM_CPU.replace(num_candidates=220, top_k=16, optim_steps=30),
})


def default_planner(preset: str, env: str | None = None) -> PlannerConfig:
    """The planner ``recipes/train_lewm.py`` and ``recipes/evaluate.py`` run with ``preset`` (and ``env``, a
    short name) when no ``planner=`` is given.

    An unknown preset raises ``KeyError`` naming the known ones.

    Example:
        >>> default_planner("paper").name, default_planner("paper").options["optim_steps"]
        ('cem', 30)
        >>> p = default_planner("cpu", env="pusht")
        >>> p.name, p.options["num_candidates"], p.options["top_k"], p.options["optim_steps"]
        ('icem', 220, 16, 30)
        >>> [default_planner("cpu", env="tworoom").options[k] for k in ("num_candidates", "top_k", "optim_steps")]
        [130, 10, 8]
    """
    if preset not in DEFAULT_PLANNER_NAMES:
        raise KeyError(f"no default planner for preset {preset!r}; presets: {sorted(DEFAULT_PLANNER_NAMES)}")
    name = DEFAULT_PLANNER_NAMES[preset]
    if name == "cem":
        return PlannerConfig.from_budget(cem_budget(preset, env=env))
    key = f"{env.lower()}_{preset}" if env is not None else preset
    budget = ICEM_BUDGETS.get(key, ICEM_BUDGETS[preset])
    return PlannerConfig(name, budget.as_kwargs())

