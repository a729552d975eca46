"""The benchmarks' helpers read the presets' budgets the recipes plan with (a renamed config key must not break them)."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, str(BENCHMARKS))
    try:
        yield importlib.import_module("presets"), importlib.import_module("bench_planner")
    finally:
        sys.path.remove(str(BENCHMARKS))


@pytest.mark.parametrize("preset", ["paper", "cpu", "smoke"])
def test_cem_budget_is_the_presets_planning_budget(bench, preset):
    presets, _ = bench
    budget = presets.cem_budget(preset)
    planning = OmegaConf.to_container(presets.load_preset(preset).planning, resolve=True)
    assert budget == {k: int(planning[k]) for k in budget}
    with pytest.raises(ValueError, match="no CEM budget named"):
        presets.cem_budget("tiny")


def test_compare_option_parsing(bench):
    _, bench_planner = bench
    assert bench_planner.parse_planner("icem:optim_steps=3,noise_beta=2.5") == ("icem", {"optim_steps": 3, "noise_beta": 2.5})
    assert bench_planner.parse_planner("cem") == ("cem", {})
    with pytest.raises(ValueError, match="key=value"):
        bench_planner.parse_planner("cem:optim_steps")
