"""recipes/decomposition.py end to end on the smoke checkpoint: the three parts' records, (i) once per env, resuming
from chunk files, refusals, the summary and figure."""

from __future__ import annotations

import json

import pytest

BUDGET = ["budget.num_candidates=8", "budget.top_k=2", "budget.optim_steps=2"]


def overrides(smoke_data, smoke_checkpoint, tmp_path, *extra):
    return ["preset=smoke", "envs=[tworoom]", "kappas=[2]", f"+checkpoints.tworoom_kappa2={smoke_checkpoint}",
            f"+data_dirs.tworoom={smoke_data}", "num_pairs=4", "chunk_pairs=2", "workers=1",
            f"results_dir={tmp_path / 'results'}", f"out_dir={tmp_path / 'out'}", f"sweep_dir={tmp_path / 'sweep'}",
            *BUDGET, *extra]


@pytest.fixture(scope="module")
def decomposed(recipes, smoke_data, smoke_checkpoint, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("decomposition")
    args = overrides(smoke_data, smoke_checkpoint, tmp)
    recipes.main("decomposition", args)
    records = {p.name: json.loads(p.read_text()) for p in sorted((tmp / "results").glob("*.json"))}
    return tmp, args, records


def test_records(decomposed, smoke_checkpoint):
    _, _, records = decomposed
    by = {r["label"]: r for r in records.values()}
    assert sorted(by) == ["tworoom_kappa2_latent", "tworoom_kappa2_simulator_latent", "tworoom_simulator_outcome"]
    assert by["tworoom_simulator_outcome"]["kappa"] is None  # model-free: one record per env
    assert by["tworoom_simulator_outcome"]["settings"]["checkpoint_sha256"] is None
    assert by["tworoom_kappa2_latent"]["settings"]["checkpoint_sha256"] == by["tworoom_kappa2_latent"]["checkpoint"]["sha256"]
    for name, r in records.items():
        assert name == f"{r['label']}_{r['settings_sha256'][:8]}.json"
        assert r["num_pairs"] == len(r["success"]) == len(r["pairs"]) == len(r["solved_at_start"]) == 4
        assert r["cem"]["num_candidates"] == 8 and r["cem"]["optim_steps"] == 2
        assert r["success_rate"] == sum(r["success"]) / 4
        assert all((m < 1.0) == bool(s) for m, s in zip(r["min_outcome"], r["success"]))
        lo, hi = r["success_ci"]
        assert 0 <= lo <= r["success_rate"] <= hi <= 1
        u = r["unsolved_at_start"]
        assert u["num_pairs"] == 4 - sum(r["solved_at_start"])
    assert len({json.dumps(r["pairs"]) for r in records.values()}) == 1  # the same pairs in every part
    # the simulator parts ran H x F raw steps per candidate: 8 x 2 x 5 x 5 = 400 per plan; the latent one none
    assert by["tworoom_simulator_outcome"]["simulator_steps_per_plan"] == 400
    assert by["tworoom_kappa2_simulator_latent"]["simulator_steps_per_plan"] == 400
    assert by["tworoom_kappa2_latent"]["simulator_steps"] == 0


def test_rerun_skips_and_a_lost_chunk_is_replanned_alone(decomposed, recipes, smoke_data, smoke_checkpoint):
    tmp, args, records = decomposed
    paths = sorted((tmp / "results").glob("*.json"))
    before = {p: p.stat().st_mtime_ns for p in paths}
    recipes.main("decomposition", args)
    assert {p: p.stat().st_mtime_ns for p in sorted((tmp / "results").glob("*.json"))} == before
    # an interrupted run: its record not written, one of its two chunks lost
    (name,) = [n for n, r in records.items() if r["planner"] == "simulator_latent"]
    (tmp / "results" / name).unlink()
    chunks = sorted((tmp / "out" / name.removesuffix(".json")).glob("chunk_*.json"))
    assert len(chunks) == 2
    kept = chunks[0].stat().st_mtime_ns
    chunks[1].unlink()
    recipes.main("decomposition", args)
    assert chunks[0].stat().st_mtime_ns == kept and chunks[1].is_file()
    again = json.loads((tmp / "results" / name).read_text())
    for key in ("success", "first_success_step", "min_outcome", "pairs", "simulator_steps"):
        assert again[key] == records[name][key], key  # each chunk starts a fresh planner from planner_seed


def test_workers_plan_the_same_outcomes(decomposed, recipes, smoke_data, smoke_checkpoint, tmp_path):
    _, _, records = decomposed
    recipes.main("decomposition", [*overrides(smoke_data, smoke_checkpoint, tmp_path), "workers=2",
                                   "planners=[simulator_outcome]"])
    (path,) = (tmp_path / "results").glob("tworoom_simulator_outcome_*.json")
    two = json.loads(path.read_text())
    (one,) = [r for r in records.values() if r["planner"] == "simulator_outcome"]
    assert two["settings_sha256"] == one["settings_sha256"]  # workers is not a setting: it changes nothing
    assert (two["success"], two["min_outcome"]) == (one["success"], one["min_outcome"])


def test_summary_and_figure(decomposed, recipes):
    tmp, args, records = decomposed
    summary = (tmp / "results" / "summary.md").read_text()
    assert summary.count("| tworoom | 2 |") == 1
    png = tmp / "results" / "decomposition.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    png.unlink()
    recipes.main("decomposition", [*args, "aggregate_only=true"])
    assert png.is_file()
    rows = recipes.module("decomposition").decomposition_rows(list(records.values()))
    (row,) = rows
    a = row["parts"]["simulator_outcome"]["success"]
    b = row["parts"]["simulator_latent"]["success"]
    assert row["steps"]["cost"]["loss"] == pytest.approx((sum(a) - sum(b)) / 4)


def test_the_sweeps_tuned_cem_is_the_last_column_on_the_same_pairs(decomposed, recipes):
    tmp, args, records = decomposed
    (latent,) = [r for r in records.values() if r["planner"] == "latent"]
    tuned = {"env": "tworoom", "kappa": 2.0, "label": "tworoom_kappa2_cem_tuned_replan5", "settings_sha256": "0" * 64,
             "planner": {"name": "cem"}, "success": [1, 1, 1, 0], "success_rate": 0.75, "success_ci": [0.3, 0.95],
             "seconds_per_plan": 1.0, "search_seconds": 1.0, "flops_per_plan": 1, "num_pairs": 4, "baseline": True,
             "pairs": latent["pairs"], "unsolved_at_start": {"num_pairs": 2, "success_rate": 0.5, "success_ci": [0.1, 0.9]}}
    (tmp / "sweep").mkdir(exist_ok=True)
    (tmp / "sweep" / "tworoom_kappa2_cem_tuned_replan5_00000000.json").write_text(json.dumps(tuned))
    recipes.main("decomposition", [*args, "aggregate_only=true"])
    row = [line for line in (tmp / "results" / "summary.md").read_text().splitlines() if line.startswith("| tworoom | 2 |")]
    assert row[0].rstrip(" |").endswith("75.0 [30.0, 95.0]; 50.0 [10.0, 90.0]")
    tuned["pairs"] = tuned["pairs"][::-1]  # other pairs: not comparable, left out
    (tmp / "sweep" / "tworoom_kappa2_cem_tuned_replan5_00000000.json").write_text(json.dumps(tuned))
    recipes.main("decomposition", [*args, "aggregate_only=true"])
    row = [line for line in (tmp / "results" / "summary.md").read_text().splitlines() if line.startswith("| tworoom | 2 |")]
    assert "75.0 [30.0" not in row[0]


def test_refusals(decomposed, recipes, smoke_data, smoke_checkpoint, tmp_path):
    tmp, args, records = decomposed
    with pytest.raises(RuntimeError, match="tworoom_simulator_outcome with other settings"):
        recipes.main("decomposition", [*args, "planner_seed=1"])
    with pytest.raises(ValueError, match="not CEMBudget's"):
        recipes.main("decomposition", [*overrides(smoke_data, smoke_checkpoint, tmp_path), "+budgets.tworoom.samples=3"])
    with pytest.raises(ValueError, match="top_k"):
        recipes.main("decomposition", [*overrides(smoke_data, smoke_checkpoint, tmp_path), "budget.top_k=1"])
    missing = [a for a in overrides(smoke_data, smoke_checkpoint, tmp_path) if not a.startswith("+checkpoints.")]
    with pytest.raises(FileNotFoundError, match="no checkpoint of tworoom kappa 2"):
        recipes.main("decomposition", missing)
    assert not (tmp_path / "results").exists()
