"""recipes/train_lewm.py as a hydra multirun: the joblib launcher runs 2 jobs at once (2 envs x 2 seeds x
kappa 1, 2 at the smoke preset), each job writes its run record to the sweep directory, the two jobs that
start together on one env's missing dataset collect it once (with the collection's worker processes, which a
joblib worker starts), and recipes/compare.py aggregates the records into the comparison's summary. The submitit launcher (SLURM) is checked as configuration only."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from aniso_rl.eval import report

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def test_a_joblib_multirun_writes_the_records_compare_aggregates(tmp_path, recipes):
    sweep, data = tmp_path / "sweep", tmp_path / "data"
    cmd = [sys.executable, str(ROOT / "recipes" / "train_lewm.py"), "-m", "env=tworoom,pusht", "seed=1,2", "kappa=1,2",
           "preset=smoke", "split_seed=0", "fit_clips=0", f"data_dir={data}/${{env.name}}",  # workers: 2 (collection)
           f"out_dir={tmp_path / 'out'}", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={sweep}"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=ENV, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    names = sorted(p.stem for p in (sweep / "runs").glob("*.json"))
    assert names == sorted(f"{e}_kappa{k}_seed{s}" for e in ("tworoom", "pusht") for k in (1, 2) for s in (1, 2))
    # jobs 0 and 1 (TwoRoom, seed 1, both kappas) started together: one collected, the other waited for it
    out = run.stdout + run.stderr
    assert out.count("collecting 12 tworoom episodes") == 1 and "another job of the sweep collects it" in out
    record = json.loads((sweep / "runs" / "pusht_kappa2_seed2.json").read_text())
    assert (record["kappa"], record["seed"], record["split_seed"], record["num_pairs"]) == (2.0, 2, 0, 4)
    assert record["train_overrides"] == ["fit_clips=0"] and record["preset"]["name"] == "smoke"
    assert (Path(record["run_dir"]) / "model.pt").is_file() and "spectrum" in record
    # the four jobs of an env planned the same pairs (split seed 0): paired across kappas and seeds
    pairs = {json.dumps(json.loads(p.read_text())["pairs"]) for p in (sweep / "runs").glob("tworoom_*.json")}
    assert len(pairs) == 1

    # The same multirun again: every job finds its finished run (result.json of the same configuration) and
    # is skipped, neither trained nor evaluated again; the records it rewrites are the same.
    records = {p.name: p.read_text() for p in (sweep / "runs").glob("*.json")}
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=ENV, cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-3000:]
    out = again.stdout + again.stderr
    assert out.count("holds a finished run of this configuration (result.json): skipped") == 8, out[-3000:]
    assert "evaluate " not in out and "collecting" not in out
    assert {p.name: p.read_text() for p in (sweep / "runs").glob("*.json")} == records

    common = [f"results_dir={sweep}", "readme=null", "aggregate_only=true", f"out_dir={tmp_path / 'none'}"]
    recipes.main("compare", common)
    summary = json.loads((sweep / "summary.json").read_text())
    assert (summary["preset"], summary["num_pairs"], summary["kappas"], summary["runs_done"]) == ("smoke", 4, [1.0, 2.0], 8)
    rows = {r["env"]: r for r in summary["rows"]}
    assert list(rows) == ["pusht", "tworoom"] and all(r["seeds"] == [1, 2] for r in rows.values())
    runs = {p.stem: json.loads(p.read_text()) for p in (sweep / "runs").glob("*.json")}
    for env, row in rows.items():
        rate = lambda k: sum(sum(runs[f"{env}_kappa{k}_seed{s}"]["success"]) for s in (1, 2)) / 8
        assert row["comparison"]["difference"] == pytest.approx(rate(2) - rate(1))
        assert row["unsolved_at_start"] is not None  # the pair record, made from a job's run directory
    assert (sweep / "pairs" / "tworoom.json").is_file() and (sweep / "summary.png").stat().st_size > 10_000
    before = (sweep / "summary.json").read_text()
    recipes.main("compare", common)  # from the records alone: the same summary
    assert (sweep / "summary.json").read_text() == before


def test_a_multirun_jobs_arm_is_what_the_sweep_varies(tmp_path):
    spec = importlib.util.spec_from_file_location("sweep_callbacks", ROOT / "recipes" / "sweep_callbacks.py")
    callbacks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(callbacks)
    OmegaConf.save({"hydra": {"overrides": {"task": ["env=tworoom,pusht", "seed=1,2", "workers=1",
                                                     "preset.model.name=lewm,frozen_encoder"]},
                              "sweeper": {"params": {"kappa": "1,2"}}}}, tmp_path / "multirun.yaml")
    assert callbacks.swept_keys(tmp_path) == {"env", "seed", "kappa", "preset.model.name"}
    arm = report.multirun_arm(1.0, ["preset.model.name=frozen_encoder"])
    assert arm.id.startswith("kappa1_namefrozen_encoder_") and arm.overrides == ("preset.model.name=frozen_encoder",)
    assert arm.id != report.multirun_arm(2.0, ["preset.model.name=frozen_encoder"]).id
    assert report.record_arm({"kappa": 1.0, "arm": {"name": arm.id, "overrides": arm.all_overrides}}) == arm


def test_the_slurm_launcher_composes(recipes):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "recipes" / "configs"), version_base=None):
        cfg = compose("train_lewm", ["hydra/launcher=submitit_slurm", "hydra.launcher.partition=gpu",
                                     "hydra.launcher.timeout_min=240", "hydra.launcher.gpus_per_node=1",
                                     "hydra.launcher.cpus_per_task=16", "env=pusht", "preset=paper", "device=cuda"],
                      return_hydra_config=True)
    launcher = cfg.hydra.launcher
    assert launcher._target_ == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    assert (launcher.partition, launcher.timeout_min, launcher.gpus_per_node, launcher.cpus_per_task) == ("gpu", 240, 1, 16)
    assert cfg.hydra.callbacks.run_records._target_ == "sweep_callbacks.RunRecords"
    assert launcher.submitit_folder.startswith("outputs/train_lewm/multirun/")  # the jobs' logs in the sweep dir
