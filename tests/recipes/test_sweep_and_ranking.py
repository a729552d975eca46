"""Smoke: kappa_sweep.py trains kappa 1 and 2 on a tiny dataset and records them; rank_diagnostic.py compares them."""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def test_kappa_sweep_then_rank_diagnostic(tmp_path, smoke_data):
    # Both kappas trained here (no comparison records at the smoke preset): kappa 1 is the baseline of the
    # paired statistics and its model.pt the reference of the ordering gaps.
    sweep, results, data = tmp_path / "sweep", tmp_path / "results", smoke_data  # the session's smoke dataset (read-only)
    cmd = [sys.executable, str(ROOT / "recipes" / "kappa_sweep.py"), "preset=smoke", "envs=[tworoom]", "kappas=[2]",
           "record_kappas=[]", "record_checkpoints=null", f"comparison_dir={tmp_path / 'none'}", f"out_dir={sweep}",
           f"results_dir={results}", f"+data_dirs.tworoom={data}", "num_pairs=4", "ranking.num_pairs=4",
           "ranking.dataset_candidates=9", "bootstrap_samples=500", "ranking.bootstrap_samples=200",
           "confirm_seeds=[]", "train_overrides=['workers=1']"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=400, env=ENV)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.count("[kappa_sweep] train_lewm.py env=tworoom preset=smoke") == 2  # both kappas trained
    r1, r2 = (json.loads((results / f"tworoom_kappa{k}_seed3072.json").read_text()) for k in (1, 2))
    assert r1["condition_number"] == 1.0 and 1.0 < r2["condition_number"] <= 2.0 + 1e-5
    assert r2["pairs"] == r1["pairs"] and r2["num_pairs"] == 4
    assert r2["not_solved_at_start"]["num_pairs"] <= 4  # the pair record made from the kappa-1 run
    gap = r2["ordering_gap"]
    assert set(gap) >= {"enc", "pred"} and gap["pred"]["this"] == r2["ordering"]["mean"]["pred"]
    assert r1["ordering_gap"]["pred"]["gap"] == 0.0
    summary = json.loads((results / "summary.json").read_text())["envs"]["tworoom"]
    assert [r["kappa"] for r in summary["records"]] == [1.0, 2.0]
    for name in ("tworoom.png", "summary.md", "tworoom_cases.json"):
        assert (results / name).stat().st_size > 0
    # Rerunning trains nothing and scores no checkpoint again (resumable sweep).
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=ENV)
    assert again.returncode == 0, again.stderr[-3000:]
    for work in ("[kappa_sweep] train_lewm.py", "building the ordering cases", "J_enc / J_pred ordering of"):
        assert work in run.stdout and work not in again.stdout, work
    sweep = sweep / "tworoom_smoke"

    out = tmp_path / "rank"
    cmd = [sys.executable, str(ROOT / "recipes" / "rank_diagnostic.py"), "preset=smoke", "num_pairs=4",
           f"baseline={sweep / 'kappa1_seed3072' / 'model.pt'}", f"treatment={sweep / 'kappa2_seed3072' / 'model.pt'}",
           f"data_dir={data}", f"out_dir={out}", "dataset_candidates=9", "split_seed=0"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=ENV)
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads((out / "ranking.json").read_text())
    assert sum(result["discarded"].values()) == 4
    assert (out / "ranking_scatter.png").stat().st_size > 0
    assert "| tworoom |" in (out / "ranking.md").read_text()
