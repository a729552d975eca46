"""recipes/compare.py end to end at the smoke preset: paired runs, diagnostics, summary, README, resume."""

import json
import shutil

import numpy as np
import pytest

from aniso_rl.data.storage import load_dataset
from aniso_rl.eval import EvaluationConfig, random_policy_success, report


def _overrides(tmp_path, smoke_data, readme):
    # readme_table / summary_order: this smoke comparison is the one the test README's block shows
    return ["preset=smoke", "envs=[tworoom]", "seeds=[1]", "num_pairs=6", "diagnostics.local_cost_envs=[]",
            "harder.tworoom.offset=10", "harder.tworoom.budget=20", f"+data_dirs.tworoom={smoke_data}", "random_repeats=2",
            "train_overrides=['workers=1','logger=csv']", f"out_dir={tmp_path / 'out'}",
            f"results_dir={tmp_path / 'results'}", f"readme={readme}", "readme_table.preset=smoke",
            "readme_table.num_pairs=6", "readme_table.train_overrides=['workers=1','logger=csv']",
            "summary_order.envs=[tworoom]", "summary_order.seeds=[1]"]


def test_compare_runs_both_kappas_on_the_same_pairs_and_regenerates_the_readme(tmp_path, smoke_data, recipes,
                                                                               monkeypatch):
    readme = tmp_path / "README.md"
    readme.write_text("# title\n\n<!-- compare:begin -->\nold table\n<!-- compare:end -->\n\nafter\n")
    recipes.main("compare", _overrides(tmp_path, smoke_data, readme))
    results = tmp_path / "results"
    runs = {k: json.loads((results / "runs" / f"tworoom_kappa{k}_seed1.json").read_text()) for k in (1, 2)}
    assert runs[1]["pairs"] == runs[2]["pairs"] and len(runs[1]["pairs"]) == 6  # paired: the same start/goal rows
    assert all(len(r["success"]) == 6 and set(r["success"]) <= {0, 1} for r in runs.values())
    assert "spectrum" in runs[2] and runs[2]["spectrum"]["condition_number"] <= 2.0 + 1e-4
    assert all(r["compute"]["dtype"] == "float32" for r in runs.values())  # provenance: what `precision` became
    assert all(r["train_overrides"] == ["workers=1", "logger=csv"] and r["preset"]["name"] == "smoke" and r["steps"] == 6
               for r in runs.values())  # the settings that define the run
    harder = json.loads((results / "harder" / "tworoom_kappa2_seed1.json").read_text())
    assert (harder["offset"], harder["budget"], harder["variant"]) == (10, 20, "offset 10, budget 20")
    summary = json.loads((results / "summary.json").read_text())
    row = next(r for r in summary["rows"] if r["env"] == "tworoom")
    a, b = (sum(runs[k]["success"]) / 6 for k in (1, 2))
    assert row["comparison"]["difference"] == pytest.approx(b - a)
    assert set(row["ranking"]) >= {"enc", "pred", "cases"}
    assert any(r["env"].startswith("tworoom (10-step goal)") for r in summary["rows"])

    # The pair record: each pair's outcome before any action, recomputed here from the dataset's states
    # (TwoRoom: agent-to-agent distance between start and goal rows / 16 px).
    record = json.loads((results / "pairs" / "tworoom.json").read_text())
    assert record["pairs"] == runs[1]["pairs"]
    state = load_dataset(smoke_data, verify=False).rows["state"].numpy()
    rows = np.asarray(record["pairs"])
    expected = np.linalg.norm(state[rows[:, 0], :2] - state[rows[:, 1], :2], axis=1) / 16.0
    np.testing.assert_allclose(record["start_outcome"], expected, rtol=1e-12)
    assert record["solved_at_start"] == (expected < 1).astype(int).tolist()
    assert len(record["random_success"]) == 6 and (results / "pairs" / "tworoom_offset10.json").is_file()
    keep = expected >= 1
    unsolved = row["unsolved_at_start"]
    assert unsolved["num_pairs"] == keep.sum() and unsolved["solved_at_start"] == pytest.approx(1 - keep.mean())
    if keep.any():
        assert unsolved["LeWM"]["rate"] == pytest.approx(np.asarray(runs[1]["success"])[keep].mean())
        assert unsolved["AnisoWM"]["rate"] == pytest.approx(np.asarray(runs[2]["success"])[keep].mean())
        # the random policy pooled over the evaluation's seed (0) and the repeats' (1, 2)
        pooled = np.concatenate([np.asarray(x)[keep] for x in [record["random_success"], *record["random_repeats"]["success"]]])
        assert unsolved["random"]["rate"] == pytest.approx(pooled.mean()) and unsolved["random"]["seeds"] == 3
    # Success by difficulty: the thirds of the pairs' start outcomes, each kappa's rate on its pairs
    bins = row["by_difficulty"]
    assert len(bins) == 3 and sum(b["pairs"] for b in bins) == 6
    edges = np.quantile(expected, [1 / 3, 2 / 3])
    which = np.searchsorted(edges, expected, side="right")
    for i, b in enumerate(bins):
        assert b["rates"]["LeWM"]["rate"] == pytest.approx(np.asarray(runs[1]["success"])[which == i].mean())
        assert b["rates"]["AnisoWM"]["rate"] == pytest.approx(np.asarray(runs[2]["success"])[which == i].mean())
    assert "Success by how far each start is from its goal" in (results / "summary.md").read_text()
    assert record["random_repeats"]["seeds"] == [1, 2] and all(len(x) == 6 for x in record["random_repeats"]["success"])
    # random_policy_success with the evaluation's own seed replays its random baseline exactly, on its pairs
    run = tmp_path / "out" / "tworoom_kappa1_seed1"
    ev = json.loads((run / "eval" / "evaluation.json").read_text())
    c = ev["config"]
    config = EvaluationConfig.from_record(ev, parallel=False)
    again = random_policy_success(run / "model.pt", c["dataset_path"], config, env_name=c["env"], seeds=[c["seed"]])
    assert again["pairs"] == record["pairs"] and again["success"][0] == ev["random"]["per_pair_success"]
    with pytest.raises(ValueError, match="distinct"):
        random_policy_success(run / "model.pt", c["dataset_path"], config, env_name=c["env"], seeds=[1, 1])
    assert (results / "summary.png").stat().st_size > 10_000
    text = readme.read_text()
    assert "old table" not in text and "| tworoom | 1 |" in text and text.endswith("after\n")
    assert "[results/summary.md](results/summary.md)" in text and "Success by how far" not in text

    # A rerun finds every result and starts nothing.
    module = recipes.module("compare")
    monkeypatch.setattr(module, "_python", lambda *a: pytest.fail(f"rerun started {a}"))
    before = (results / "summary.json").read_text()
    recipes.main("compare", _overrides(tmp_path, smoke_data, readme))
    assert (results / "summary.json").read_text() == before

    # Every record names its dataset; a run, a pair record or a comparison on other data is refused or left out.
    assert runs[1]["dataset"] == runs[2]["dataset"] == record["dataset"] and runs[1]["dataset"]["seed"] == 3072
    pair_path, run_path = results / "pairs" / "tworoom.json", results / "runs" / "tworoom_kappa1_seed1.json"
    legacy = {k: v for k, v in record.items() if k != "dataset"}  # a record written before records named it
    pair_path.write_text(json.dumps(legacy))
    recipes.main("compare", _overrides(tmp_path, smoke_data, readme))
    assert json.loads(pair_path.read_text())["dataset"] == record["dataset"]  # checked against the data, upgraded
    pair_path.write_text(json.dumps({**record, "dataset": {"seed": 3072, "sha256": "0" * 64}}))
    with pytest.raises(RuntimeError, match="another dataset"):
        recipes.main("compare", _overrides(tmp_path, smoke_data, readme))
    pair_path.write_text(json.dumps(record))
    saved = run_path.read_text()
    run_path.unlink()
    with pytest.raises(RuntimeError, match="was recorded with data_seed 3072, but this invocation's data_seed is 7"):
        recipes.main("compare", [*_overrides(tmp_path, smoke_data, readme), "data_seed=7"])  # before any run
    run_path.write_text(json.dumps({**runs[1], "dataset": {"seed": 3072, "sha256": "0" * 64}}))
    recipes.main("compare", [*_overrides(tmp_path, smoke_data, readme), "aggregate_only=true"])
    assert not any(r["env"] == "tworoom" for r in json.loads((results / "summary.json").read_text())["rows"])
    run_path.write_text(saved)
    recipes.main("compare", _overrides(tmp_path, smoke_data, readme))
    assert (results / "summary.json").read_text() == before

    # On a machine without the checkpoints (a fresh clone: only results/ is committed) the recorded runs are
    # not retrained either, and the summary is rebuilt from the committed JSON alone.
    shutil.rmtree(tmp_path / "out")
    recipes.main("compare", _overrides(tmp_path, smoke_data, readme))
    assert (results / "summary.json").read_text() == before

    # An invocation for a subset (another env and seed) keeps every recorded row in the summary and README.
    subset = [{"envs=[tworoom]": "envs=[pusht]", "seeds=[1]": "seeds=[7]"}.get(o, o)
              for o in _overrides(tmp_path, smoke_data, readme)]
    recipes.main("compare", [*subset, "aggregate_only=true"])
    after = json.loads((results / "summary.json").read_text())
    assert after["rows"] == summary["rows"] and after["runs_done"] == 2
    assert "| tworoom | 1 |" in readme.read_text()


def test_compare_refuses_a_baseline_that_is_no_arm_and_an_arm_without_kappa(tmp_path, recipes, monkeypatch):
    # arms replaced kappas=[1, k] (LeWM first): any arm may be the baseline, but it must be one of the arms
    monkeypatch.setattr(recipes.module("compare"), "_python", lambda *a: pytest.fail(f"started {a}"))
    common = [f"out_dir={tmp_path}", f"results_dir={tmp_path}", "readme=null"]
    with pytest.raises(ValueError, match="baseline 'frozen' is not an arm"):
        recipes.main("compare", [*common, "baseline=frozen"])
    with pytest.raises(ValueError, match="an arm sets kappa once"):
        recipes.main("compare", [*common, '+arms.frozen=["preset.model.name=frozen_encoder"]'])
    with pytest.raises(ValueError, match="arm frozen sets seed"):
        recipes.main("compare", [*common, '+arms.frozen=["kappa=1","seed=4"]'])


def test_spectrum_evolution_panel_is_the_first_configured_seed_not_the_first_file():
    module = report
    evo = lambda step: {"variances": [1.0], "evolution": {"steps": [step]}}
    runs = [{"env": "tworoom", "seed": 1234, "spectrum": evo(1)},   # file order: seed1234 < seed3072 < seed42
            {"env": "tworoom", "seed": 3072, "spectrum": evo(2)},
            {"env": "tworoom", "seed": 42, "spectrum": evo(3)},
            {"env": "pusht", "seed": 3072, "spectrum": evo(4)},
            {"env": "tworoom", "seed": 7, "spectrum": {"variances": [1.0]}}]  # LeWM-like: no evolution logged
    assert module.spectrum_evolution_run(runs, "tworoom", [3072, 1234, 42]) == ("tworoom seed 3072", {"steps": [2]})
    assert module.spectrum_evolution_run(runs, "tworoom", [42, 3072]) == ("tworoom seed 42", {"steps": [3]})
    # seeds not configured: the lowest recorded one, not the first in file order
    assert module.spectrum_evolution_run(runs, "tworoom", [5]) == ("tworoom seed 42", {"steps": [3]})
    assert module.spectrum_evolution_run(runs, "cube", [3072]) is None


def test_local_cost_record_without_its_seed_is_labelled_unrecorded():
    module = report
    grids = {"LeWM": {"spearman": 0.5, "iou": 0.25}, "AnisoWM": {"spearman": 0.75, "iou": 0.5}}
    summary = {"preset": "cpu", "num_pairs": 200, "runs_done": 0, "runs_planned": 2, "rows": [], "paper": {},
               "local_cost": {"pusht": {"seed": None, "grids": grids}, "cube": {"seed": 3072, "grids": grids}}}
    md = module.summary_markdown(summary)
    assert "Local cost geometry (pusht, seed not recorded;" in md
    assert "Local cost geometry (cube, seed 3072;" in md
    assert "LeWM Spearman rho 0.50, IoU 0.25, AnisoWM Spearman rho 0.75, IoU 0.50" in md


def test_a_subset_invocation_neither_reorders_nor_redraws_the_summary(tmp_path, recipes):
    # The committed cpu-preset results: rebuilt by an invocation naming one env and seed, the summary must be
    # the one of the full invocation (row order, seed order, hence the same paired-bootstrap intervals).
    from pathlib import Path

    committed = Path(__file__).resolve().parents[2] / "results" / "compare_cpu"
    if not (committed / "runs").is_dir():
        pytest.skip("no committed comparison results")
    results = tmp_path / "results"
    shutil.copytree(committed, results)
    common = [f"out_dir={tmp_path / 'out'}", f"results_dir={results}", "readme=null", "aggregate_only=true"]
    recipes.main("compare", common)
    full = json.loads((results / "summary.json").read_text())
    recipes.main("compare", [*common, "envs=[cube]", "seeds=[1234]"])
    subset = json.loads((results / "summary.json").read_text())
    assert [r["env"] for r in subset["rows"]] == [r["env"] for r in full["rows"]]
    assert subset["rows"] == full["rows"]
