"""Helpers of the fault tests: the train recipe run in-process (hydra compose) or as a subprocess (for
kills), and the parameters of a finished run. The smoke dataset ``smoke_data`` (and ``smoke_checkpoint``)
are the session fixtures of tests/conftest.py, shared with the other test folders."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[2]
RECIPE = ROOT / "recipes" / "train_lewm.py"
SUBPROCESS_ENV = {**os.environ, "OMP_NUM_THREADS": "1"}  # MUJOCO_GL: the recipes import aniso_envs


def train_recipe():
    """recipes/train_lewm.py imported as a module (its ``train`` runs in this process)."""
    spec = importlib.util.spec_from_file_location("train_lewm_recipe", RECIPE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def compose(overrides: list[str]):
    """The train recipe's hydra config with ``overrides`` (as on the command line)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "recipes" / "configs"), version_base=None):
        return hydra_compose(config_name="train_lewm", overrides=overrides)


def smoke_overrides(data: Path, out: Path, *extra: str) -> list[str]:
    return ["preset=smoke", "workers=1", "evaluate=false", "logger=none", f"data_dir={data}", f"out_dir={out}",
            *extra]


def run_recipe(args: list[str], timeout: float = 240, launcher: list[str] | None = None):
    """Run the train recipe in a subprocess; returns the CompletedProcess (never raises on rc != 0)."""
    cmd = [*(launcher or [sys.executable]), str(RECIPE), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=SUBPROCESS_ENV, cwd=ROOT)


def model_tensors(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, weights_only=True)["state_dict"]
