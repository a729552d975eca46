"""The presets' settings for the benchmarks, read from recipes/configs/preset/<name>.yaml (their only home).

A benchmark that plans "at the cpu budget" uses exactly what ``recipes/train_lewm.py preset=cpu`` plans with.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

PRESETS = Path(__file__).resolve().parents[1] / "recipes" / "configs" / "preset"


def load_preset(name: str) -> DictConfig:
    """``recipes/configs/preset/<name>.yaml`` (``paper``, ``cpu``, ``smoke``) as an OmegaConf config."""
    path = PRESETS / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(p.stem for p in PRESETS.glob('*.yaml'))}")
    return OmegaConf.load(path)


def cem_budget(name: str) -> dict[str, int]:
    """The preset's named CEM budget (``aniso_rl.planners.CEM_BUDGETS[name]``: ``planning_horizon``,
    ``optim_steps``, ``num_candidates``, ``top_k``, ``replan_every``; equal to the preset's ``planning:``
    section, checked by the test suite): keyword arguments of ``LatentCEMPlanner``."""
    from aniso_rl.planners import CEM_BUDGETS

    if name not in CEM_BUDGETS:
        raise ValueError(f"no CEM budget named {name!r}; named budgets: {sorted(CEM_BUDGETS)}")
    return CEM_BUDGETS[name].as_kwargs()
