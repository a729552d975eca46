"""The latent CEM planner's named budgets: those of the presets (``paper``, ``cpu``, ``smoke``) and of the
per-env tuned settings (``<env>_<preset>``), so a library user plans with the recipes' numbers by name.

The recipes' yaml holds the same numbers (the ``planning:`` section of ``recipes/configs/preset/<preset>.yaml``,
overridden per env by ``recipes/configs/tuned/<env>_<preset>.yaml``, which ``planner=cem`` plans with: the
default at the paper and smoke presets; the cpu preset's default is iCEM, :mod:`aniso_rl.planners.defaults`):
the library never reads the yaml, and ``tests/planners/test_budgets.py`` checks that every composed
recipe config and this table agree exactly. Other planners by name: :mod:`aniso_rl.planners.registry`.

    name            N candidates  K elites  iterations  H blocks  replan every
    paper           300           30        30          5         5   (LeWM's planner)
    cpu             300           30        10          5         5
    smoke           16            4         2           5         5
    pusht_cpu,
    reacher_cpu,
    cube_cpu        300           30        30          5         5   (cpu, with the paper's 30 iterations)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

__all__ = ["CEMBudget", "CEM_BUDGETS", "cem_budget"]


@dataclass(frozen=True)
class CEMBudget:
    """A latent CEM planning budget (the keyword arguments of :class:`~aniso_rl.planners.LatentCEMPlanner`).

    Attributes:
        num_candidates: N sampled plans per iteration. top_k: K elites, ``2 <= K <= N``.
        optim_steps: CEM iterations per plan. planning_horizon: H action blocks per plan.
        replan_every: blocks executed before replanning, in ``[1, H]``.

    Example:
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> from aniso_rl.planners import CEM_BUDGETS, LatentCEMPlanner, cem_budget
        >>> CEM_BUDGETS["paper"]
        CEMBudget(num_candidates=300, top_k=30, optim_steps=30, planning_horizon=5, replan_every=5)
        >>> cem_budget("cpu", env="pusht").optim_steps, cem_budget("cpu", env="tworoom").optim_steps
        (30, 10)
        >>> model = LeWorldModel(world_model_config("smoke")).eval()
        >>> planner = LatentCEMPlanner.from_world_model(model, **CEM_BUDGETS["smoke"].as_kwargs(), seed=0)
        >>> planner.num_candidates, planner.top_k, planner.optim_steps
        (16, 4, 2)
    """

    num_candidates: int = 300
    top_k: int = 30
    optim_steps: int = 30
    planning_horizon: int = 5
    replan_every: int = 5

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"CEMBudget.{f.name} must be an integer >= 1, got {value!r}")
        if not 2 <= self.top_k <= self.num_candidates:
            raise ValueError(f"CEMBudget needs 2 <= top_k <= num_candidates (the std of 1 elite is undefined), "
                             f"got top_k={self.top_k}, num_candidates={self.num_candidates}")
        if self.replan_every > self.planning_horizon:
            raise ValueError(f"CEMBudget.replan_every ({self.replan_every}) must be <= planning_horizon "
                             f"({self.planning_horizon})")

    def as_kwargs(self) -> dict[str, int]:
        """``{"num_candidates": N, "top_k": K, "optim_steps": ..., "planning_horizon": H, "replan_every": ...}``."""
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> CEMBudget:
        """A copy with some fields changed (validated), e.g. ``CEM_BUDGETS["cpu"].replace(optim_steps=30)``."""
        return dataclasses.replace(self, **changes)


_PAPER = CEMBudget(num_candidates=300, top_k=30, optim_steps=30, planning_horizon=5, replan_every=5)
_CPU = CEMBudget(num_candidates=300, top_k=30, optim_steps=10, planning_horizon=5, replan_every=5)
_SMOKE = CEMBudget(num_candidates=16, top_k=4, optim_steps=2, planning_horizon=5, replan_every=5)

# Read-only: a user changing an entry would silently change every later lookup by name.
CEM_BUDGETS: MappingProxyType[str, CEMBudget] = MappingProxyType({
    "paper": _PAPER,
    "cpu": _CPU,
    "smoke": _SMOKE,
    # recipes/configs/tuned/<env>_cpu.yaml: the cpu budget with the paper's 30 iterations
    "pusht_cpu": _CPU.replace(optim_steps=30),
    "reacher_cpu": _CPU.replace(optim_steps=30),
    "cube_cpu": _CPU.replace(optim_steps=30),
})


def cem_budget(preset: str, env: str | None = None) -> CEMBudget:
    """The budget a recipe run with ``preset`` (and ``env``, a short name) plans with.

    ``<env>_<preset>`` when that env has a tuned budget, else the preset's. An unknown preset raises
    ``KeyError`` naming the known ones.
    """
    if preset not in CEM_BUDGETS or "_" in preset:
        presets = sorted(k for k in CEM_BUDGETS if "_" not in k)
        raise KeyError(f"no CEM budget for preset {preset!r}; presets: {presets}")
    if env is not None:
        return CEM_BUDGETS.get(f"{env.lower()}_{preset}", CEM_BUDGETS[preset])
    return CEM_BUDGETS[preset]
