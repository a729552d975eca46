"""Smoke: recipes/train_lewm.py trains, checkpoints and evaluates from the command line (on the session's
smoke dataset); a rerun with ``evaluate=false`` (in this process) keeps the first run's records apart from
its own."""

import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from aniso_rl.eval import load_world_model
from aniso_rl.training.loggers import read_metrics

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def _overrides(out, data, *extra):
    return ["preset=smoke", "workers=1", "kappa=2.0", f"data_dir={data}", f"out_dir={out}", "logger=csv", *extra]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory, smoke_data):
    """One command-line run (the CLI end to end, hydra's run-dir record included)."""
    out = tmp_path_factory.mktemp("train_lewm") / "out"
    cmd = [sys.executable, str(ROOT / "recipes" / "train_lewm.py"), *_overrides(out, smoke_data)]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=ENV, check=False)
    assert run.returncode == 0, run.stderr[-3000:]
    return out, smoke_data, run


def test_smoke_train_checkpoint_evaluate(smoke_run, recipes):
    out, _, run = smoke_run
    assert "planning success (tworoom, kappa=2.0)" in run.stdout
    result = json.loads((out / "result.json").read_text())
    assert result["steps"] == 6
    # the saved model's eval-mode prediction loss on training and held-out clips (the same clips every run)
    fit = result["prediction_loss"]
    assert fit["clips"] == 512 and 0 < fit["train"] < 10 and 0 < fit["val"] < 10  # the smoke preset's fit_clips
    assert recipes.compose("train_lewm", ["preset=cpu"]).fit_clips == 4096  # the other presets': 4,096
    assert recipes.compose("train_lewm", ["preset=smoke", "fit_clips=64"]).fit_clips == 64
    assert fit["val_over_train"] == pytest.approx(fit["val"] / fit["train"])
    # what the run computed on (the smoke preset's fp32 on this machine's CPU)
    assert result["compute"]["device"] == "cpu" and result["compute"]["dtype"] == "float32"
    assert result["compute"]["precision"] == "fp32" and isinstance(result["compute"]["bf16_matmul"], bool)
    ev = json.loads((out / "eval" / "evaluation.json").read_text())
    assert ev["num_pairs"] == 4 and len(ev["per_pair"]) == 4 and "random" in ev
    assert 0.0 <= ev["success_ci"][0] <= ev["success_rate"] <= ev["success_ci"][1] <= 1.0
    assert (out / "eval" / "episodes.png").stat().st_size > 0 and (out / "eval" / "episodes.mp4").stat().st_size > 0
    # The evaluation ran on this run's split with the default planner, CEM on the smoke preset's budget.
    assert ev["config"]["split_seed"] == 3072 and ev["config"]["val_fraction"] == 0.2
    preset = recipes.compose("train_lewm", ["preset=smoke"]).preset
    assert ev["config"]["planner"] == {"name": "cem", **preset.planning, "keep_mean": True, "init_std": 1.0,
                                       "clamp_candidates": True, "precision": preset.precision}
    # The model checkpoint is state_dict + config, loadable with weights_only=True.
    model, record = load_world_model(out / "model.pt")
    assert record.kappa == 2.0 and record.frameskip == 5 and record.env == "tworoom" and model.config.image_size == 32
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
    # the resolved configuration (the checkpoint's, with world_size) next to metrics.csv: MetricsLogger.log_hparams
    hparams = json.loads((out / "hparams.json").read_text())
    assert hparams == json.loads(json.dumps(train_ckpt["config"]))
    assert hparams["kappa"] == 2.0 and hparams["preset"]["name"] == "smoke" and hparams["out_dir"] == str(out)
    assert hparams["preset"]["train"]["steps"] == 6 and hparams["world_size"] == 1


def test_rerun_without_evaluation_keeps_the_first_runs_records(smoke_run, recipes):
    out, data, _ = smoke_run
    first_steps = read_metrics(out / "metrics.csv")["step"].tolist()
    first_overrides = next((out / "hydra").iterdir()) / ".hydra" / "overrides.yaml"
    first_text = first_overrides.read_text()
    first_ev = json.loads((out / "eval" / "evaluation.json").read_text())
    with (out / "metrics.csv").open("a") as f:  # rows a killed run wrote after its last checkpoint (step 6)
        f.write("7,0.5,,,,,,,,,,\n8,0.4,,,,,,,,,,\n")

    with contextlib.redirect_stdout(io.StringIO()) as stdout:
        recipes.main("train_lewm", _overrides(out, data, "evaluate=false"))
    assert "trained 6 steps" in stdout.getvalue() and "planning success" not in stdout.getvalue()
    # metrics.csv: the rows after the resumed checkpoint are gone, nothing is duplicated
    assert read_metrics(out / "metrics.csv")["step"].tolist() == first_steps
    # result.json does not pass the earlier evaluation off as this model's; eval/ was moved aside whole
    result = json.loads((out / "result.json").read_text())
    assert "evaluation" not in result
    assert result["resumed_at_step"] == 6  # its train_seconds timed no training: compare.py reports none
    prev = result["previous_evaluation"]
    assert prev["success_rate"] == first_ev["success_rate"] and "evaluate=false" in prev["reason"]
    assert not (out / "eval").exists()
    assert Path(prev["path"]).is_file() and Path(prev["path"]).parent.name.startswith("eval.stale-")
    assert (Path(prev["path"]).parent / "rollouts.pt").is_file()
    # the first run's hydra record is untouched (a command-line rerun gets its own timestamped run dir:
    # tests/recipes/test_run_dirs.py checks every recipe's hydra.run.dir)
    assert first_overrides.read_text() == first_text and "evaluate=false" not in first_text


def test_a_missing_dataset_is_collected_with_data_seed_not_the_training_seed(tmp_path, recipes):
    """Every training seed of an env trains on the same data: the collection seed is ``data_seed``."""
    data = tmp_path / "data"
    with contextlib.redirect_stdout(io.StringIO()):
        recipes.main("train_lewm", _overrides(tmp_path / "out", data, "seed=5", "data_seed=11", "evaluate=false"))
    meta = json.loads((data / "meta.json").read_text())
    assert meta["seed"] == 11 and meta["num_episodes"] == 12
    # a later run (another seed and data_seed) uses the dataset on disk as it is, and resumes ignore data_seed
    with contextlib.redirect_stdout(io.StringIO()):
        recipes.main("train_lewm", _overrides(tmp_path / "out", data, "seed=5", "data_seed=12", "evaluate=false"))
    assert json.loads((data / "meta.json").read_text()) == meta
    with pytest.raises(ValueError, match="fit_clips must be an integer >= 0"):  # before any training
        recipes.main("train_lewm", _overrides(tmp_path / "badfit", data, "fit_clips=-1", "evaluate=false"))
    assert not (tmp_path / "badfit" / "checkpoint.pt").exists()
    # ... unless require_data_seed (recipes/compare.py sets it): refused before any training
    with pytest.raises(RuntimeError, match="collected with seed 11, not data_seed=12"):
        recipes.main("train_lewm", _overrides(tmp_path / "strict", data, "seed=5", "data_seed=12",
                                              "require_data_seed=true", "evaluate=false"))
    assert not (tmp_path / "strict" / "checkpoint.pt").exists() and not (tmp_path / "strict" / "model.pt").exists()
    with contextlib.redirect_stdout(io.StringIO()):  # the matching seed passes
        recipes.main("train_lewm", _overrides(tmp_path / "out", data, "seed=5", "data_seed=11",
                                              "require_data_seed=true", "evaluate=false"))


def test_multirun_jobs_train_in_their_own_run_dirs(tmp_path, smoke_data, recipes):
    """``-m preset.model.latent_dim=32,64``: two run directories (one made job 2 resume job 1's checkpoint:
    ConfigMismatchError), each job's overrides in its name; hydra's records under outputs/train_lewm/multirun/."""
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "tworoom_32px_12ep").symlink_to(smoke_data)  # the smoke preset's default data_dir
    cmd = [sys.executable, str(ROOT / "recipes" / "train_lewm.py"), "-m", "preset=smoke", "preset.model.latent_dim=32,64",
           "workers=1", "evaluate=false", "fit_clips=0", "logger=csv"]
    run = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300, env=ENV, check=False)
    assert run.returncode == 0, run.stderr[-3000:]
    base = tmp_path / "outputs" / "train_lewm" / "tworoom_smoke_kappa2.0_seed3072"
    assert sorted(p.name for p in base.iterdir()) == ["preset.model.latent_dim=32", "preset.model.latent_dim=64"]
    for dim in (32, 64):
        out = base / f"preset.model.latent_dim={dim}"
        model, record = load_world_model(out / "model.pt")
        assert model.config.latent_dim == dim and record.run_config["out_dir"] == str(out.relative_to(tmp_path))
        assert json.loads((out / "result.json").read_text())["steps"] == 6
    (sweep,) = (tmp_path / "outputs" / "train_lewm" / "multirun").iterdir()
    assert (sweep / "multirun.yaml").is_file()
    assert [(sweep / str(j) / ".hydra" / "overrides.yaml").read_text().count(f"latent_dim={d}") for j, d in
            ((0, 32), (1, 64))] == [1, 1]
    assert not (tmp_path / "multirun").exists()  # hydra's default sweep dir


def test_multirun_subdir_names_the_overrides_that_change_training(recipes):
    import doctest

    mod = recipes.module("train_lewm")
    assert doctest.testmod(mod, report=False).failed == 0
    sub = mod.multirun_subdir
    # sorted; the keys that do not change training (a resume may differ in them) and their sub-keys dropped
    assert sub(["seed=1", "coeff=0.5", "preset.train.lr=0.01", "workers=4", "logger=none", "evaluate=false",
                "preset.planning.optim_steps=30", "planner=icem", "planner.top_k=8", "fit_clips=0",
                "out_dir=/x"]) == "coeff=0.5,preset.train.lr=0.01"
    # distinct training overrides, distinct directories; a path value stays one directory level
    assert sub(["preset.model.latent_dim=32"]) != sub(["preset.model.latent_dim=64"])
    assert sub(["data_dir=/data/a", "+extra=1"]) == "+extra=1,data_dir=_data_a"
    # the default out_dir names env, preset, kappa and seed; a given out_dir does not
    assert sub(["env=pusht", "kappa=1", "seed=5", "preset=cpu"]) == ""
    assert sub(["kappa=1", "seed=5"], named_in_out_dir=False) == "kappa=1,seed=5"
    # a single run (or a config composed outside hydra.main) keeps its out_dir: a resume finds it
    cfg = recipes.compose("train_lewm", ["preset=smoke"])
    mod.resolve_out_dir(cfg)
    assert cfg.out_dir == "outputs/train_lewm/tworoom_smoke_kappa2.0_seed3072"


def test_the_open_loop_term_trains_on_longer_clips_and_reports_lewms_terms(tmp_path, smoke_data, recipes):
    """``+preset.train.open_loop_steps=5 preset.train.num_frames=6``: 6-frame clips, the rollout term logged
    beside LeWM's two, the fit measured on LeWM's 4-frame window; too short clips are refused before data."""
    train = recipes.module("train_lewm").train
    with pytest.raises(ValueError, match="num_frames=6"):
        train(recipes.compose("train_lewm", _overrides(tmp_path / "short", tmp_path / "no_data",
                                                        "+preset.train.open_loop_steps=5")))
    with pytest.raises(ValueError, match="open_loop_stop_gradient must be true or false"):
        train(recipes.compose("train_lewm", _overrides(tmp_path / "bad", tmp_path / "no_data",
                                                        "+preset.train.open_loop_steps=5", "preset.train.num_frames=6",
                                                        "+preset.train.open_loop_stop_gradient=maybe")))
    out = tmp_path / "open_loop"
    result = train(recipes.compose("train_lewm", _overrides(
        out, smoke_data, "evaluate=false", "fit_clips=64", "+preset.train.open_loop_steps=5",
        "+preset.train.open_loop_coeff=0.5", "preset.train.num_frames=6")))
    metrics = read_metrics(out / "metrics.csv")
    logged = metrics["loss_open_loop"][~np.isnan(metrics["loss_open_loop"])]
    assert logged.size and (logged > 0).all()
    assert not np.isnan(metrics["loss_prediction"]).all() and not np.isnan(metrics["loss_lambdareg"]).all()
    fit = result["prediction_loss"]
    assert result["steps"] == 6 and fit["train"] > 0 and fit["val"] > 0
