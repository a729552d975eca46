"""Smoke: local_cost_geometry.py on PushT with two (untrained) smoke checkpoints."""

import json
import os
import subprocess
import sys
from pathlib import Path

import torch

from aniso_rl.data import collect_dataset
from aniso_rl.training import make_world_model
from aniso_rl.training.checkpoints import save_checkpoint

ROOT = Path(__file__).resolve().parents[2]


def test_local_cost_geometry_pusht(tmp_path):
    ds = collect_dataset("pusht", tmp_path / "data", episodes=6, resolution=32, workers=1, seed=0, progress=False,
                         backend="gymnasium")
    paths = {}
    for name, seed in (("LeWM", 1), ("AnisoWM", 2)):
        torch.manual_seed(seed)
        model = make_world_model("smoke", action_dim=2)
        paths[name] = save_checkpoint({**model.checkpoint(), "action_mean": ds.action_mean,
                                       "action_std": ds.action_std, "frameskip": 5}, tmp_path / f"{name}.pt")
    out = tmp_path / "out"
    ckpts = "{" + ", ".join(f"{k}: {v}" for k, v in paths.items()) + "}"
    cmd = [sys.executable, str(ROOT / "recipes" / "local_cost_geometry.py"), "preset=smoke", f"data_dir={tmp_path / 'data'}",
           f"+checkpoints={ckpts}", "points=7", f"out_dir={out}"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads((out / "local_cost.json").read_text())
    assert set(result["grids"]) == {"LeWM", "AnisoWM"}
    for g in result["grids"].values():
        assert -1.0 <= g["spearman"] <= 1.0 and 0.0 <= g["iou"] <= 1.0
    assert (out / "local_cost.png").stat().st_size > 0
