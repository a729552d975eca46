"""Smoke: kappa_sweep.py trains kappa 1 and 2 on a tiny dataset; rank_diagnostic.py compares them."""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def test_kappa_sweep_then_rank_diagnostic(tmp_path, smoke_data):
    sweep, data = tmp_path / "sweep", smoke_data  # the session's smoke dataset (read-only)
    cmd = [sys.executable, str(ROOT / "recipes" / "kappa_sweep.py"), "preset=smoke", "kappas=[1,2]",
           f"out_dir={sweep}", f"data_dir={data}", "train_overrides=['workers=1']"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=400, env=ENV)
    assert run.returncode == 0, run.stderr[-3000:]
    rows = json.loads((sweep / "sweep.json").read_text())["runs"]
    assert [r["kappa"] for r in rows] == [1.0, 2.0]
    assert rows[0]["condition_number"] == 1.0 and 1.0 < rows[1]["condition_number"] <= 2.0 + 1e-5
    for name in ("success_vs_kappa.png", "condition_traces.png", "target_spectra.png", "prediction_vs_success.png",
                 "sweep.md"):
        assert (sweep / name).stat().st_size > 0
    # Rerunning skips finished runs (resumable sweep).
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=ENV)
    assert again.returncode == 0 and "[kappa_sweep]" not in again.stdout

    out = tmp_path / "rank"
    cmd = [sys.executable, str(ROOT / "recipes" / "rank_diagnostic.py"), "preset=smoke", "num_pairs=4",
           f"baseline={sweep / 'kappa1_seed3072' / 'model.pt'}", f"treatment={sweep / 'kappa2_seed3072' / 'model.pt'}",
           f"data_dir={data}", f"out_dir={out}", "dataset_candidates=9"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=ENV)
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads((out / "ranking.json").read_text())
    assert sum(result["discarded"].values()) == 4
    assert (out / "ranking_scatter.png").stat().st_size > 0
    assert "| tworoom |" in (out / "ranking.md").read_text()
