"""recipes/compare.py and recipes/lever.py on synthetic records: a summary is what its records say (labels,
counts), records that cannot be one comparison are refused naming the files and the field, a resumed sweep
never reuses a record of other settings, the README block is rewritten only from the comparison it shows,
and every refusal comes before the first training run (``_python`` is replaced by a stub that fails)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from aniso_rl.eval import report


class Trained(Exception):
    """Raised by the stub of ``_python``: the recipe was about to start a training run."""


def _no_training(*args):
    raise Trained(args)


def _run(env="tworoom", kappa=1.0, seed=1, *, success=(1, 0, 1, 0), steps=6, preset="smoke", train_overrides=(),
         **extra) -> dict:
    """A run record as record_run writes it (the fields the summary reads)."""
    n = len(success)
    return {"env": env, "kappa": kappa, "seed": seed, "split_seed": 0, "pair_seed": 0, "num_pairs": n,
            "success": list(success), "success_rate": sum(success) / n, "success_ci": [0.0, 1.0],
            "random_success_rate": 0.25, "pairs": [[i, i + 5] for i in range(n)], "steps": steps,
            "train_seconds": 60.0, "prediction_loss": 0.02,
            "preset": {"name": preset, "resolution": 32, "precision": "fp32", "data": {"episodes": 12},
                       "train": {"steps": steps, "lr": 1e-3, "log_every": 2, "checkpoint_every": 3}},
            "train_overrides": None if train_overrides is None else list(train_overrides), **extra}


def _write(results: Path, *records: dict, kind: str = "runs") -> list[Path]:
    paths = []
    for r in records:
        path = results / kind / f"{r['env']}_kappa{r['kappa']:g}_seed{r['seed']}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(r))
        paths.append(path)
    return paths


def _args(tmp_path, *extra) -> list[str]:
    return ["preset=smoke", "envs=[tworoom]", "seeds=[1]", "num_pairs=4", "diagnostics.local_cost_envs=[]",
            "diagnostics.ranking=false", "random_repeats=0", f"out_dir={tmp_path / 'out'}",
            f"results_dir={tmp_path / 'results'}", "readme=null", *extra]


@pytest.fixture
def compare(recipes, monkeypatch):
    module = recipes.module("compare")
    monkeypatch.setattr(module, "_python", _no_training)
    return module


# ---- resume: a record of other settings is refused, not reused ---------------------------------------------

def test_a_resumed_sweep_with_other_train_overrides_is_refused_before_any_run(tmp_path, recipes, compare):
    # kappa 1 recorded at 6 steps; resumed with 30: reusing it would pair 6 steps against 30
    path, = _write(tmp_path / "results", _run(kappa=1.0, train_overrides=["preset.train.steps=6"]))
    with pytest.raises(RuntimeError, match=re.escape(f"{path} was recorded with train_overrides "
                                                     "['preset.train.steps=6'], but this invocation's train_overrides "
                                                     "is ['preset.train.steps=30']")):
        recipes.main("compare", _args(tmp_path, "train_overrides=['preset.train.steps=30']"))
    # the same overrides: the record is reused and the other kappa trains
    with pytest.raises(Trained):
        recipes.main("compare", _args(tmp_path, "train_overrides=['preset.train.steps=6']"))


@pytest.mark.parametrize("override, message", [
    ("num_pairs=6", "was recorded with num_pairs 4, but this invocation's num_pairs is 6"),
    ("preset=cpu", "was recorded with preset 'smoke', but this invocation's preset is 'cpu'"),
    ('arms.anisowm=["kappa=3"]', "is a kappa 2 run, but this invocation's arms are lewm (kappa=1.0), anisowm "
                                 "(kappa=3.0)"),
])
def test_a_record_of_other_settings_is_not_reused(tmp_path, recipes, compare, override, message):
    _write(tmp_path / "results", _run(kappa=1.0), _run(kappa=2.0))
    with pytest.raises(RuntimeError, match=re.escape(message)):
        recipes.main("compare", _args(tmp_path, override))


def test_train_overrides_of_the_recipes_own_arguments_are_refused(tmp_path, recipes, compare):
    with pytest.raises(ValueError, match=re.escape("train_overrides sets kappa ('kappa=2'), which the recipe sets "
                                                   "for every run: set arms instead")):
        recipes.main("compare", _args(tmp_path, "train_overrides=['kappa=2']"))
    with pytest.raises(ValueError, match="train_overrides sets out_dir"):
        recipes.main("compare", _args(tmp_path, "train_overrides=['+out_dir=/tmp/x']"))


def test_two_arms_must_be_different_runs(tmp_path, recipes, compare):
    with pytest.raises(ValueError, match=re.escape("arms lewm and anisowm are the same run (kappa=1.0)")):
        recipes.main("compare", _args(tmp_path, 'arms.anisowm=["kappa=1"]', "aggregate_only=true"))


def test_a_finished_run_directory_of_other_arguments_is_not_recorded(tmp_path, compare):
    run = tmp_path / "tworoom_kappa1_seed1"
    (run / "hydra" / "2026-01-01_00-00-00" / ".hydra").mkdir(parents=True)
    (run / "hydra" / "2026-01-01_00-00-00" / ".hydra" / "overrides.yaml").write_text(
        "- kappa=1.0\n- out_dir=elsewhere\n- preset.train.steps=6\n")
    report.check_run_arguments(run, ["kappa=1.0", f"out_dir={run}", "preset.train.steps=6"])  # paths aside: the same
    with pytest.raises(RuntimeError, match=re.escape(f"{run} holds a finished run of other arguments (kappa=1.0 "
                                                     "preset.train.steps=6) than this invocation's (kappa=1.0 "
                                                     "preset.train.steps=30)")):
        report.check_run_arguments(run, ["kappa=1.0", f"out_dir={run}", "preset.train.steps=30"])
    # a run that chose no planner planned with CEM, every preset's default when it ran: planner=cem matches it
    report.check_run_arguments(run, ["kappa=1.0", "planner=cem", f"out_dir={run}", "preset.train.steps=6"])
    with pytest.raises(RuntimeError, match="other arguments"):
        report.check_run_arguments(run, ["kappa=1.0", "planner=icem", f"out_dir={run}", "preset.train.steps=6"])
    (run / "hydra" / "2026-01-02_00-00-00" / ".hydra").mkdir(parents=True)
    (run / "hydra" / "2026-01-02_00-00-00" / ".hydra" / "overrides.yaml").write_text("- kappa=1.0\n- planner=cem\n")
    with pytest.raises(RuntimeError, match="other arguments"):  # a run that named CEM is not a default run
        report.check_run_arguments(run, ["kappa=1.0"])


def test_the_comparisons_runs_plan_with_cem_whatever_the_presets_default(recipes):
    """compare.py / kappa_sweep.py / lever.py runs and their re-evaluations name LeWM's CEM unless an override
    chooses a planner; the cpu preset's default (iCEM) never enters the comparison."""
    args = report.train_arguments("pusht", preset="cpu", split_seed=0, num_pairs=200, pair_seed=0, kappa=1.0,
                                  seed=42, out_dir="o", data_seed=3072, train_overrides=["preset.train.steps=6"])
    assert args.count("planner=cem") == 1 and args[-1] == "preset.train.steps=6"
    assert recipes.compose("train_lewm", [a for a in args if not a.startswith("out_dir=")]).planner.name == "cem"
    assert recipes.compose("train_lewm", ["env=pusht", "preset=cpu"]).planner.name == "icem"  # the default
    chosen = report.train_arguments("pusht", preset="cpu", split_seed=0, num_pairs=200, pair_seed=0, kappa=1.0,
                                    seed=42, out_dir="o", data_seed=3072, extra=["planner=mppi"])
    assert "planner=cem" not in chosen and chosen[-1] == "planner=mppi"
    assert report.evaluation_overrides(["preset.train.steps=6"]) == ["planner=cem"]


# ---- aggregation: labels and counts from the records, mixed records refused --------------------------------

def test_the_summary_is_labelled_by_its_records_not_by_the_invocation(tmp_path, recipes, compare):
    results = tmp_path / "results"
    _write(results, _run(kappa=1.0, success=(1, 0, 0, 0)), _run(kappa=3.0, success=(1, 1, 0, 0)))
    harder = {"variant": "offset 50, budget 100", "random_success_rate": 0.0}  # a record before offset / budget fields
    _write(results, _run(kappa=1.0, **harder), _run(kappa=3.0, **harder), kind="harder")
    # another preset, pair count, kappa pair and harder offset than the records': the records label the summary
    recipes.main("compare", _args(tmp_path, "preset=cpu", "num_pairs=6", "harder.tworoom.offset=10", "aggregate_only=true"))
    summary = json.loads((results / "summary.json").read_text())
    assert (summary["preset"], summary["num_pairs"], summary["kappas"]) == ("smoke", 4, [1.0, 3.0])
    assert [r["env"] for r in summary["rows"]] == ["tworoom", "tworoom (50-step goal)"]
    assert summary["rows"][0]["comparison"]["difference"] == pytest.approx(0.25)
    assert (summary["runs_done"], summary["runs_planned"]) == (2, 2)
    md = (results / "summary.md").read_text()
    assert md.startswith("Preset `smoke`, 4 held-out pairs per run") and "2 of 2 runs done" in md
    assert "| LeWM (k=1) [95 % CI] | AnisoWM (k=3) [95 % CI] |" in md


def test_runs_of_one_env_on_other_training_settings_are_refused_naming_both(tmp_path, recipes, compare):
    results = tmp_path / "results"
    # records written before train_overrides were recorded: the steps they hold still tell them apart
    a, b = _write(results, _run(kappa=1.0, steps=6, train_overrides=None), _run(kappa=2.0, steps=30, train_overrides=None))
    with pytest.raises(RuntimeError, match=re.escape(f"{a} and {b} differ in steps (6 vs 30)")):
        recipes.main("compare", _args(tmp_path, "aggregate_only=true"))


def test_runs_of_one_env_with_other_planners_are_refused_and_an_older_cem_block_is_the_same_cem(
        tmp_path, recipes, compare):
    results = tmp_path / "results"
    budget = {"num_candidates": 16, "top_k": 4, "optim_steps": 2, "planning_horizon": 5, "replan_every": 5}
    cem = {"name": "cem", **budget, "keep_mean": True, "init_std": 1.0, "clamp_candidates": True, "precision": "fp32"}
    # a record written before planners had names (its `cem` budget) and one of the same CEM: one comparison
    _write(results, _run(kappa=1.0, cem={**budget, "precision": "fp32"}), _run(kappa=2.0, planner=cem))
    recipes.main("compare", _args(tmp_path, "aggregate_only=true"))
    assert report.run_settings(_run(cem=budget))["planner"] == report.run_settings(_run(planner=cem))["planner"]
    # another planner (or another option of the same one) is another evaluation: refused, both files named
    a, b = _write(results, _run(kappa=1.0, cem=budget), _run(kappa=2.0, planner={**cem, "name": "icem"}))
    with pytest.raises(RuntimeError, match=re.escape(f"{a} and {b} differ in planner")):
        recipes.main("compare", _args(tmp_path, "aggregate_only=true"))
    _write(results, _run(kappa=2.0, planner={**cem, "keep_mean": False}))
    with pytest.raises(RuntimeError, match="differ in planner .*keep_mean"):
        recipes.main("compare", _args(tmp_path, "aggregate_only=true"))


def test_the_harder_variant_plans_with_the_runs_planner_and_preset_cem_is_refused(tmp_path, recipes, compare):
    assert report.evaluation_overrides(["planner=mppi", "planner.temperature=0.5", "preset.planning.top_k=8",
                                         "preset.train.steps=6", "+preset.planningx=1"]) == [
        "planner=mppi", "planner.temperature=0.5", "preset.planning.top_k=8"]
    with pytest.raises(ValueError, match="preset.cem is no setting"):
        recipes.main("compare", _args(tmp_path, "train_overrides=['preset.cem.optim_steps=30']"))


def test_one_summary_is_one_preset_and_pair_count_and_a_run_of_another_arm_is_not_reused(tmp_path, recipes, compare):
    results = tmp_path / "results"
    a, _ = _write(results, _run(kappa=1.0), _run(kappa=2.0))
    b, = _write(results, _run(env="pusht", kappa=1.0, success=(1, 0, 1, 0, 1, 0)))
    with pytest.raises(RuntimeError, match=re.escape(f"{b} and {a} differ in num_pairs (6 vs 4)")):
        recipes.main("compare", _args(tmp_path, "aggregate_only=true"))
    b.unlink()
    # Before arms one summary held one AnisoWM kappa; now each recorded arm is compared with the baseline,
    # and a run of an arm the invocation does not name is still refused, not reused beside its arms
    c, = _write(results, _run(env="pusht", kappa=3.0))
    with pytest.raises(RuntimeError, match=re.escape(f"{c} is a kappa 3 run, but this invocation's arms are lewm "
                                                     "(kappa=1.0), anisowm (kappa=2.0)")):
        recipes.main("compare", _args(tmp_path, "envs=[pusht]"))
    recipes.main("compare", _args(tmp_path, "aggregate_only=true"))
    summary = json.loads((results / "summary.json").read_text())
    assert [a["id"] for a in summary["arms"]] == ["kappa1", "kappa2", "kappa3"] and summary["kappas"] == [1.0, 2.0, 3.0]
    assert [(r["env"], r["arm"]) for r in summary["rows"]] == [("tworoom", "kappa2")]  # pusht: no baseline run


def test_a_duplicated_record_is_refused_not_counted(tmp_path, recipes, compare):
    results = tmp_path / "results"
    a, _ = _write(results, _run(kappa=1.0), _run(kappa=2.0))
    copy = a.with_name("a copy of tworoom_kappa1_seed1.json")
    copy.write_text(a.read_text())
    with pytest.raises(RuntimeError, match=re.escape(f"{copy} and {a} both record tworoom kappa 1 seed 1: a duplicate")):
        recipes.main("compare", _args(tmp_path, "aggregate_only=true"))
    a.unlink()  # alone under another name: found under its name, or it would be rerun beside it
    with pytest.raises(RuntimeError, match=re.escape(f"{copy} records tworoom kappa 1 seed 1, whose record is "
                                                     "tworoom_kappa1_seed1.json")):
        recipes.main("compare", _args(tmp_path, "aggregate_only=true"))


@pytest.mark.parametrize("kind, text", [(kind, text) for kind in ("runs", "pairs", "harder")
                                        for text in ("", '{"env": "tworoom", "kap', "[1, 2]")]
                         + [("runs", '{"env": "tworoom"}')])  # empty, truncated, not an object, not a run record
def test_an_unreadable_record_is_named(tmp_path, recipes, compare, kind, text):
    results = tmp_path / "results"
    _write(results, _run(kappa=1.0), _run(kappa=2.0))
    bad = results / kind / ("tworoom.json" if kind == "pairs" else "tworoom_kappa1_seed7.json")
    bad.parent.mkdir(parents=True, exist_ok=True)
    bad.write_text(text)
    with pytest.raises(RuntimeError, match=re.escape(str(bad))):
        recipes.main("compare", _args(tmp_path, "aggregate_only=true"))


# ---- the README block --------------------------------------------------------------------------------------

README = "# title\n\n<!-- compare:begin -->\ncommitted table\n<!-- compare:end -->\n"


def test_a_smoke_summary_never_rewrites_the_readme(tmp_path, recipes, compare, caplog):
    readme = tmp_path / "README.md"
    readme.write_text(README)
    _write(tmp_path / "results", _run(kappa=1.0), _run(kappa=2.0))
    args = _args(tmp_path, "aggregate_only=true", f"readme={readme}")
    recipes.main("compare", args)  # readme_table: the cpu preset, 200 pairs
    assert readme.read_text() == README
    assert "the records are preset 'smoke' with 4 pairs per run, the README's table preset 'cpu' with 200" in caplog.text
    table = ["readme_table.preset=smoke", "readme_table.num_pairs=4"]
    recipes.main("compare", [*args, *table])  # not every env and seed of summary_order
    assert readme.read_text() == README and "missing: pusht seed 3072" in caplog.text
    recipes.main("compare", [*args, *table, "summary_order.envs=[tworoom]", "summary_order.seeds=[1]"])
    assert "committed table" not in readme.read_text() and "| tworoom | 1 |" in readme.read_text()


def test_a_missing_readme_is_refused_before_any_run(tmp_path, recipes, compare):
    with pytest.raises(FileNotFoundError, match=re.escape(f"readme={tmp_path / 'README.md'}: no such file")):
        recipes.main("compare", _args(tmp_path, f"readme={tmp_path / 'README.md'}"))


# ---- lever.py ----------------------------------------------------------------------------------------------

def _lever_args(tmp_path, *extra) -> list[str]:
    return ["preset=smoke", "lever_env=tworoom", "seed=1", "num_pairs=4", f"out_dir={tmp_path / 'out'}",
            f"results_dir={tmp_path / 'results'}", f"levers_dir={tmp_path / 'levers'}", *extra]


def _lever_record(overrides, kappa=1.0) -> dict:
    return {**_run(kappa=kappa), "lever": {"overrides": list(overrides), "baseline": "b.json", "paired": False,
                                           "why": "no baseline record"}}


@pytest.fixture
def lever(recipes, monkeypatch):
    module = recipes.module("lever")
    monkeypatch.setattr(module, "_python", _no_training)
    return module


def test_lever_names_tell_apart_what_their_readable_part_does_not(lever):
    name = lambda *o: lever.lever_name("pusht", list(o), 1.0, 3072)
    assert name("preset.train.lr=1e+2") != name("preset.train.lr=1e-2")
    assert name("preset.train.steps=16000") != name("steps=16000")
    assert re.fullmatch(r"pusht_steps16000_[0-9a-f]{8}_kappa1_seed3072", name("preset.train.steps=16000"))


def test_a_stored_lever_is_reused_only_for_its_exact_overrides(tmp_path, recipes, lever):
    levers = tmp_path / "levers"
    levers.mkdir()
    # A record under the name before the hash (lr=1e-2): reused for its overrides, not for 1e+2 (which reads the same)
    (levers / "tworoom_lr1e-2_kappa1_seed1.json").write_text(json.dumps(_lever_record(["preset.train.lr=1e-2"])))
    assert recipes.main("lever", _lever_args(tmp_path, "overrides=['preset.train.lr=1e-2']"))["lever"]["overrides"] == \
        ["preset.train.lr=1e-2"]
    with pytest.raises(Trained):
        recipes.main("lever", _lever_args(tmp_path, "overrides=['preset.train.lr=1e+2']"))
    # An explicit name recorded for another lever, or another kappa: refused, not returned
    (levers / "mine.json").write_text(json.dumps(_lever_record(["preset.train.steps=8"])))
    with pytest.raises(RuntimeError, match=re.escape(f"{levers / 'mine.json'} records the overrides "
                                                     "['preset.train.steps=8'], not ['preset.train.steps=9']")):
        recipes.main("lever", _lever_args(tmp_path, "name=mine", "overrides=['preset.train.steps=9']"))
    with pytest.raises(RuntimeError, match=re.escape(f"{levers / 'mine.json'} records kappa 1.0, not 2.0")):
        recipes.main("lever", _lever_args(tmp_path, "name=mine", "kappa=2.0", "overrides=['preset.train.steps=8']"))


@pytest.mark.parametrize("override, setting", [("kappa=2.0", "set kappa instead"), ("seed=5", "set seed instead"),
                                               ("out_dir=/tmp/elsewhere", "set out_dir"), ("env=cube", "set lever_env")])
def test_lever_overrides_of_its_own_arguments_are_refused_before_training(tmp_path, recipes, lever, override, setting):
    key = override.split("=")[0]
    with pytest.raises(ValueError, match=re.escape(f"overrides sets {key} ('{override}'), which the recipe sets for "
                                                   f"every run: {setting}")):
        recipes.main("lever", _lever_args(tmp_path, f"overrides=['{override}']"))
