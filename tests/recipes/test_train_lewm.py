"""Smoke: recipes/train_lewm.py collects a tiny dataset, trains, checkpoints, evaluates (< 2 minutes);
a rerun with ``evaluate=false`` keeps the first run's records apart from its own."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from aniso_rl.eval import load_world_model
from aniso_rl.training.loggers import read_metrics

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def _train(out, data, *extra, timeout=300):
    cmd = [sys.executable, str(ROOT / "recipes" / "train_lewm.py"), "preset=smoke", "workers=1", "kappa=2.0",
           f"data_dir={data}", f"out_dir={out}", "logger=csv", *extra]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=ENV)
    assert run.returncode == 0, run.stderr[-3000:]
    return run


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("train_lewm")
    out, data = tmp / "out", tmp / "data"
    return out, data, _train(out, data)


def test_smoke_train_checkpoint_evaluate(smoke_run):
    out, _, run = smoke_run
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
    # One metrics.csv with a header (step + every scalar: the loss terms, the target's condition number,
    # the lr), one row per logging step; no per-metric files; curves.png drawn from it.
    assert {p.name for p in out.rglob("*.csv")} == {"metrics.csv"}
    header = (out / "metrics.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "step"
    assert {"loss_prediction", "loss_lambdareg", "target_condition_number", "loss_total", "lr"} <= set(header)
    m = read_metrics(out / "metrics.csv")
    assert m["step"][-1] == 6 and len(set(m["step"].tolist())) == len(m["step"])
    assert (out / "curves.png").read_bytes()[:4] == b"\x89PNG"
    # hydra's run dir is per invocation
    runs = sorted((out / "hydra").iterdir())
    assert len(runs) == 1 and (runs[0] / ".hydra" / "overrides.yaml").is_file()


def test_rerun_without_evaluation_keeps_the_first_runs_records(smoke_run):
    out, data, _ = smoke_run
    first_steps = read_metrics(out / "metrics.csv")["step"].tolist()
    first_overrides = next((out / "hydra").iterdir()) / ".hydra" / "overrides.yaml"
    first_text = first_overrides.read_text()
    first_ev = json.loads((out / "eval" / "evaluation.json").read_text())
    with (out / "metrics.csv").open("a") as f:  # rows a killed run wrote after its last checkpoint (step 6)
        f.write("7,0.5,,,,,,,,,,\n8,0.4,,,,,,,,,,\n")

    _train(out, data, "evaluate=false")
    # metrics.csv: the rows after the resumed checkpoint are gone, nothing is duplicated
    assert read_metrics(out / "metrics.csv")["step"].tolist() == first_steps
    # result.json does not pass the earlier evaluation off as this model's; eval/ was moved aside whole
    result = json.loads((out / "result.json").read_text())
    assert "evaluation" not in result
    prev = result["previous_evaluation"]
    assert prev["success_rate"] == first_ev["success_rate"] and "evaluate=false" in prev["reason"]
    assert not (out / "eval").exists()
    assert Path(prev["path"]).is_file() and Path(prev["path"]).parent.name.startswith("eval.stale-")
    assert (Path(prev["path"]).parent / "rollouts.pt").is_file()
    # a second hydra run dir; the first run's overrides are untouched
    runs = sorted((out / "hydra").iterdir())
    assert len(runs) == 2 and first_overrides.read_text() == first_text and "evaluate=false" not in first_text
    assert "evaluate=false" in (runs[1] / ".hydra" / "overrides.yaml").read_text()
