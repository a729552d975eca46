"""Smoke: recipes/train_lewm.py collects a tiny dataset, trains, checkpoints, evaluates (< 2 minutes)."""

import json
import subprocess
import sys
from pathlib import Path

import torch

from aniso_rl.eval import load_world_model

ROOT = Path(__file__).resolve().parents[2]


def test_smoke_train_checkpoint_evaluate(tmp_path):
    out, data = tmp_path / "out", tmp_path / "data"
    cmd = [sys.executable, str(ROOT / "recipes" / "train_lewm.py"), "preset=smoke", "workers=1", "kappa=2.0",
           f"data_dir={data}", f"out_dir={out}", "logger=csv"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env={"OMP_NUM_THREADS": "1", **__import__("os").environ})
    assert run.returncode == 0, run.stderr[-3000:]
    assert "planning success (tworoom, kappa=2.0)" in run.stdout
    result = json.loads((out / "result.json").read_text())
    assert result["steps"] == 6
    ev = json.loads((out / "eval" / "evaluation.json").read_text())
    assert ev["num_pairs"] == 4 and len(ev["per_pair"]) == 4 and "random" in ev
    assert 0.0 <= ev["success_ci"][0] <= ev["success_rate"] <= ev["success_ci"][1] <= 1.0
    assert (out / "eval" / "episodes.png").stat().st_size > 0 and (out / "eval" / "episodes.mp4").stat().st_size > 0
    # The model checkpoint is state_dict + config, loadable with weights_only=True.
    model, ckpt = load_world_model(out / "model.pt")
    assert ckpt["kappa"] == 2.0 and ckpt["data"]["frameskip"] == 5 and ckpt["data"]["env"] == "tworoom" and model.config.image_size == 32
    train_ckpt = torch.load(out / "checkpoint.pt", weights_only=True)
    assert train_ckpt["step"] == 6
    assert (out / "target_spectrum.jsonl").read_text().count("\n") >= 3
    # The CSV logger wrote the loss terms and the target's condition number.
    csv_files = {p.name for p in out.rglob("*.csv")}
    assert {"loss_prediction.csv", "loss_lambdareg.csv", "target_condition_number.csv"} <= csv_files
