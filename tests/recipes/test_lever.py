"""recipes/lever.py at the smoke preset: a lever run on the comparison's data and pairs, recorded against
the comparison's run of the same env, kappa and seed (paired where the pairs agree), never rerun."""

import json
from pathlib import Path

import numpy as np
import pytest

from aniso_rl.eval import report


def _overrides(tmp_path, smoke_data, *extra):
    return ["preset=smoke", "lever_env=tworoom", "seed=1", "num_pairs=6", f"+data_dirs.tworoom={smoke_data}",
            "train_overrides=['workers=1','logger=csv']", f"out_dir={tmp_path / 'out'}",
            f"results_dir={tmp_path / 'results'}", f"levers_dir={tmp_path / 'levers'}", *extra]


def test_lever_name_is_the_overrides_last_keys_and_values_and_their_hash(recipes):
    import hashlib

    module = recipes.module("lever")
    digest = lambda o: hashlib.sha256(json.dumps(o).encode()).hexdigest()[:8]
    assert module.lever_name("pusht", ["preset.train.steps=16000"], 1.0, 3072) == \
        f"pusht_steps16000_{digest(['preset.train.steps=16000'])}_kappa1_seed3072"
    two = ["preset.resolution=96", "preset.model.cnn_width=32"]
    assert module.lever_name("cube", two, 2.0, 42) == f"cube_resolution96_cnn_width32_{digest(two)}_kappa2_seed42"
    # the names of records before the hash (the committed ones), looked up too
    assert module.legacy_lever_name("pusht", ["preset.train.steps=16000"], 1.0, 3072) == "pusht_steps16000_kappa1_seed3072"
    with pytest.raises(ValueError, match="not key=value"):
        module.lever_name("cube", ["preset.resolution"], 1.0, 1)


def test_a_lever_without_overrides_is_refused(tmp_path, smoke_data, recipes):
    with pytest.raises(ValueError, match="overrides is empty"):
        recipes.main("lever", _overrides(tmp_path, smoke_data))


def test_lever_records_against_its_baseline_paired_and_is_not_rerun(tmp_path, smoke_data, recipes, monkeypatch):
    module = recipes.module("lever")
    lever = ["overrides=['preset.train.steps=8']"]
    path = tmp_path / "levers" / f"{module.lever_name('tworoom', ['preset.train.steps=8'], 1.0, 1)}.json"

    # No comparison run of (tworoom, kappa 1, seed 1) yet: recorded, unpaired, with the reason.
    record = recipes.main("lever", _overrides(tmp_path, smoke_data, *lever))
    assert path.is_file() and json.loads(path.read_text())["lever"]["why"] == "no baseline record"
    assert record["steps"] == 8 and len(record["success"]) == 6 and record["num_pairs"] == 6
    assert record["lever"]["overrides"] == ["preset.train.steps=8"] and record["lever"]["paired"] is False
    assert record["compute"]["dtype"] == "float32"

    # A baseline on the same data and pairs (its successes differ on known pairs): re-recorded from the
    # run directory without training again, paired.
    baseline = {**record, "success": [1 - s if i < 3 else s for i, s in enumerate(record["success"])]}
    baseline["success_rate"] = float(np.mean(baseline["success"]))
    del baseline["lever"]
    runs = tmp_path / "results" / "runs"
    runs.mkdir(parents=True)
    (runs / "tworoom_kappa1_seed1.json").write_text(json.dumps(baseline))
    path.unlink()
    monkeypatch.setattr(module, "_python", lambda *a: pytest.fail(f"retrained {a}"))
    block = recipes.main("lever", _overrides(tmp_path, smoke_data, *lever))["lever"]
    flips = np.asarray(record["success"][:3])
    assert block["paired"] is True
    assert block["only_baseline"] == int((flips == 0).sum()) and block["only_lever"] == int((flips == 1).sum())
    assert block["difference"] == pytest.approx(record["success_rate"] - baseline["success_rate"])
    assert block["difference_ci"][0] <= block["difference"] <= block["difference_ci"][1]
    assert 0 < block["mcnemar_p"] <= 1

    # Recorded: a rerun reads the record (the baseline changing afterwards does not rewrite it).
    (runs / "tworoom_kappa1_seed1.json").write_text(json.dumps({**baseline, "pairs": baseline["pairs"][::-1]}))
    assert recipes.main("lever", _overrides(tmp_path, smoke_data, *lever))["lever"] == block
    # Re-recorded against a baseline of other pairs: unpaired, and says why.
    path.unlink()
    block = recipes.main("lever", _overrides(tmp_path, smoke_data, *lever))["lever"]
    assert block["paired"] is False and "other evaluation pairs" in block["why"]


def test_the_baseline_is_named_relative_to_its_checkout(tmp_path, monkeypatch):
    checkout = tmp_path / "checkout"
    (checkout / ".git").mkdir(parents=True)
    runs = checkout / "results" / "compare_cpu" / "runs"
    runs.mkdir(parents=True)
    baseline = runs / "pusht_kappa1_seed3072.json"
    # Absolute (a run from another worktree), or relative to the working directory: the same name.
    assert report.repository_path(baseline) == "results/compare_cpu/runs/pusht_kappa1_seed3072.json"
    monkeypatch.chdir(checkout / "results")
    assert report.repository_path(Path("compare_cpu/runs/pusht_kappa1_seed3072.json")) == \
        "results/compare_cpu/runs/pusht_kappa1_seed3072.json"
    # A worktree's .git is a file.
    (checkout / ".git").rmdir()
    (checkout / ".git").write_text("gitdir: /elsewhere\n")
    assert report.repository_path(baseline) == "results/compare_cpu/runs/pusht_kappa1_seed3072.json"
    block = report.lever_block({}, None, baseline, ["preset.train.steps=8"], None)
    assert block == {"overrides": ["preset.train.steps=8"], "baseline": "results/compare_cpu/runs/pusht_kappa1_seed3072.json",
                     "paired": False, "why": "no baseline record"}


def test_another_rendering_of_the_same_episodes_is_paired_other_states_are_not(smoke_data):
    # A 96 px lever plans the rows of another dataset (its own pixels): the same tasks only where that
    # dataset holds the baseline's states at the pairs' rows, which the env's pair record tells.
    from aniso_rl.data.storage import load_dataset
    from aniso_rl.eval import start_outcomes

    state = load_dataset(smoke_data, verify=False).rows["state"].numpy()
    rows = np.array([[0, 5], [20, 25], [40, 45], [60, 65]])
    outcome, solved = start_outcomes("tworoom", state[rows[:, 0]], state[rows[:, 1]])
    pair_record = {"env": "tworoom", "dataset": {"seed": 3072, "sha256": "64px"}, "pairs": rows.tolist(),
                   "start_outcome": outcome.tolist(), "solved_at_start": solved.astype(int).tolist(),
                   "random_success": [0, 0, 0, 0]}
    baseline = {"pairs": rows.tolist(), "dataset": {"seed": 3072, "sha256": "64px"}, "success": [0, 0, 1, 1],
                "success_rate": 0.5, "success_ci": [0.15, 0.85]}
    lever = {"pairs": rows.tolist(), "dataset": {"seed": 3072, "sha256": "96px"}, "success": [1, 0, 1, 1]}
    block = report.lever_block(lever, baseline, Path("b.json"), ["preset.resolution=96"], pair_record, smoke_data)
    assert block["paired"] is True and block["pairing"].startswith("the same states")
    assert block["only_lever"] == 1 and block["only_baseline"] == 0 and block["difference"] == pytest.approx(0.25)
    # Other states at the same rows (another collection seed): unpaired, and says why.
    moved = {**pair_record, "start_outcome": (outcome * (1 + 1e-6)).tolist()}
    block = report.lever_block(lever, baseline, Path("b.json"), ["preset.resolution=96"], moved, smoke_data)
    assert block["paired"] is False and "other states" in block["why"]
    # No pair record of the baseline's data: cannot tell, unpaired.
    block = report.lever_block(lever, baseline, Path("b.json"), ["preset.resolution=96"], None, smoke_data)
    assert block["paired"] is False and "no pair record" in block["why"]
    # The same dataset as the baseline's: paired without looking at the states.
    same = {**lever, "dataset": baseline["dataset"]}
    assert report.lever_block(same, baseline, Path("b.json"), [], pair_record, None)["pairing"] == "the same dataset"


def test_a_committed_lever_named_before_the_hash_is_reused_for_its_command(tmp_path, recipes, monkeypatch):
    import shutil

    committed = Path(__file__).resolve().parents[2] / "results" / "levers"
    if not (committed / "pusht_steps16000_kappa1_seed3072.json").is_file():
        pytest.skip("no committed lever records")
    module = recipes.module("lever")
    shutil.copytree(committed, tmp_path / "levers")
    monkeypatch.setattr(module, "_python", lambda *a: pytest.fail(f"retrained {a}"))
    common = [f"levers_dir={tmp_path / 'levers'}", f"out_dir={tmp_path / 'out'}", "lever_env=pusht"]
    record = recipes.main("lever", [*common, "overrides=['preset.train.steps=16000']"])
    assert record == json.loads((committed / "pusht_steps16000_kappa1_seed3072.json").read_text())
    # another lever whose readable name is the same (steps=16000 of another config key): not that record
    monkeypatch.setattr(module, "_python", lambda *a: (_ for _ in ()).throw(RuntimeError("trains")))
    with pytest.raises(RuntimeError, match="trains"):
        recipes.main("lever", [*common, "overrides=['+steps=16000']"])
