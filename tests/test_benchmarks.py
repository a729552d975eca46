"""The benchmarks' helpers read the presets' budgets the recipes plan with (a renamed config key must not break them)."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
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


def test_compare_against_a_baseline(bench):
    """Ratios are to ``baseline``'s plan; a repeated plan is kept as a second copy, not dropped."""
    _, bench_planner = bench
    out = bench_planner.bench_against_cem("smoke", [("cem", {}), ("icem", {"optim_steps": 1}), ("cem", {})], repeats=1,
                                          envs=2, quick=True, baseline=("cem", {"optim_steps": 1}))
    assert out["baseline"] == "cem:optim_steps=1" and out["envs"] == 2
    assert list(out["ratio_to_cem"]) == ["cem:optim_steps=1", "cem", "icem:optim_steps=1", "cem'"]
    assert out["ratio_to_cem"]["cem:optim_steps=1"] == 1.0
    # --quick plans 2 iterations; the baseline 1 of the same population: twice its FLOPs (less a per-plan term)
    assert out["flops_ratio_to_cem"]["cem"] == pytest.approx(2.0, rel=0.01) == out["flops_ratio_to_cem"]["cem'"]
    assert out["planners"]["icem:optim_steps=1"]["name"] == "icem"


@pytest.fixture(scope="module")
def gpu_check():
    sys.path.insert(0, str(BENCHMARKS))
    try:
        yield importlib.import_module("gpu_check")
    finally:
        sys.path.remove(str(BENCHMARKS))


def test_gpu_check_refuses_to_run_without_cuda(gpu_check, monkeypatch):
    monkeypatch.setattr(gpu_check.torch.cuda, "is_available", lambda: False)  # as CUDA_VISIBLE_DEVICES= does
    for argv in ([], ["--device-only"], ["--device", "cuda:0", "--quick"]):
        with pytest.raises(SystemExit, match="no CUDA GPU visible to torch") as exc:
            gpu_check.main(argv)
        assert exc.value.code != 0


def test_gpu_check_sh_fails_at_once_without_a_gpu():
    env = {**os.environ, "CUDA_VISIBLE_DEVICES": "", "PYTHON": sys.executable, "OMP_NUM_THREADS": "1"}
    run = subprocess.run(["bash", str(BENCHMARKS / "gpu_check.sh")], capture_output=True, text=True, timeout=120, env=env,
                         check=False)
    assert run.returncode == 1
    assert "no CUDA GPU visible to torch" in run.stderr and "== pytest" not in run.stdout  # stopped before the tests


def test_gpu_check_code_path_on_the_cpu(gpu_check, tmp_path):
    """``--device cpu --quick``: the paper architecture at smoke sizes, through the same JSON writing."""
    out = tmp_path / "gpu.json"
    gpu_check.main(["--device", "cpu", "--steps", "2", "--quick", "--plans", "1", "--out", str(out)])
    report = json.loads(out.read_text())
    assert report["device"]["type"] == "cpu" and report["device"]["torch"] == gpu_check.torch.__version__
    train, plan = report["train"], report["plan"]
    assert (train["image_size"], train["encoder"], train["steps"], train["images_per_step"]) == (224, "vit patch 14", 2, 8)
    assert train["images_per_second"] > 0 and train["peak_memory_gib"] is None
    assert plan["budget"] == {"planning_horizon": 5, **gpu_check.QUICK_PLAN}
    assert plan["fp32"]["cost_dtype"] == "float32" and len(plan["fp32"]["seconds_per_plan"]) == 1
