"""recipes/compare.py with arms beyond LeWM vs AnisoWM, on synthetic records (no training): record names, one
summary row per arm against the baseline, what an arm may change and what it may not, and refusals before
any run (``_python`` replaced by a stub that fails)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from aniso_rl.eval import report

FROZEN = ["kappa=1", "preset.model.name=frozen_encoder"]


class Trained(Exception):
    """Raised by the stub of ``_python``: the recipe was about to start a training run."""


def _no_training(*args):
    raise Trained(args)


@pytest.fixture
def compare(recipes, monkeypatch):
    module = recipes.module("compare")
    monkeypatch.setattr(module, "_python", _no_training)
    return module


def _record(kappa, seed=1, success=(1, 0, 1, 0), arm=None, model=None, steps=6) -> dict:
    n = len(success)
    record = {"env": "tworoom", "kappa": kappa, "seed": seed, "split_seed": 0, "pair_seed": 0, "num_pairs": n,
              "success": list(success), "success_rate": sum(success) / n, "success_ci": [0.0, 1.0],
              "random_success_rate": 0.25, "pairs": [[i, i + 5] for i in range(n)], "steps": steps,
              "train_seconds": 60.0, "prediction_loss": 0.02, "train_overrides": [],
              "preset": {"name": "smoke", "resolution": 32, "model": model or {"name": "lewm", "latent_dim": 32},
                         "train": {"steps": steps}}}
    if arm is not None:
        record["arm"] = {"name": arm, "overrides": FROZEN}
    return record


def _write(results: Path, *records: dict) -> list[Path]:
    """The records under their names (an arm of kappa alone: ``<env>_kappa<k>_seed<s>``, another its name)."""
    (results / "runs").mkdir(parents=True, exist_ok=True)
    paths = [results / "runs" / f"{report.run_name(r['env'], report.record_arm(r), r['seed'])}.json" for r in records]
    for path, r in zip(paths, records):
        path.write_text(json.dumps(r))
    return paths


# one env and seed, no diagnostics; the summary's order is this invocation's (no cpu-preset envs and seeds)
COMMON = ["preset=smoke", "envs=[tworoom]", "seeds=[1]", "num_pairs=4", "diagnostics.local_cost_envs=[]",
          "diagnostics.ranking=false", "random_repeats=0", "readme=null", "summary_order.envs=[tworoom]",
          "summary_order.seeds=[1]"]


def _args(tmp_path, *extra) -> list[str]:
    return [*COMMON, f"out_dir={tmp_path / 'out'}", f"results_dir={tmp_path / 'results'}", *extra]


FROZEN_ARM = '+arms.frozen=["kappa=1","preset.model.name=frozen_encoder"]'


def test_arms_of_kappa_alone_keep_the_record_names_others_are_named():
    lewm, aniso, frozen = report.parse_arms({"lewm": ["kappa=1"], "anisowm": ["kappa=2.0"], "frozen": FROZEN})
    assert [report.run_name("pusht", a, 42) for a in (lewm, aniso, frozen)] == [
        "pusht_kappa1_seed42", "pusht_kappa2_seed42", "pusht_frozen_seed42"]
    assert report.run_name("pusht", 2.0, 42) == "pusht_kappa2_seed42"  # a kappa: the arm of that kappa alone
    assert frozen.all_overrides == ["kappa=1.0", "preset.model.name=frozen_encoder"]
    # a record names its arm only where it is more than a kappa (the records before arms: none)
    assert report.record_arm(_record(2.0)).id == "kappa2"
    assert report.record_arm(_record(1.0, arm="frozen")) == report.Arm("frozen", 1.0, ("preset.model.name=frozen_encoder",))
    with pytest.raises(ValueError, match="a name of the form kappa<k>"):
        report.parse_arms({"kappa3": ["kappa=1", "preset.train.lr=1e-2"]})
    with pytest.raises(ValueError, match="names record files"):
        report.parse_arms({"a b": ["kappa=1"]})


def test_three_arms_give_one_row_per_arm_against_the_baseline(tmp_path, recipes, compare):
    results = tmp_path / "results"
    # the frozen arm's model differs from the baseline's (its arm sets it): one comparison all the same
    _write(results, _record(1.0, success=(1, 0, 0, 0)), _record(2.0, success=(1, 1, 0, 0)),
           _record(1.0, success=(1, 1, 1, 0), arm="frozen", model={"name": "frozen_encoder", "latent_dim": 32}))
    recipes.main("compare", _args(tmp_path, FROZEN_ARM, "aggregate_only=true"))
    summary = json.loads((results / "summary.json").read_text())
    assert [a["id"] for a in summary["arms"]] == ["kappa1", "kappa2", "frozen"]
    rows = {r["arm"]: r for r in summary["rows"]}
    assert list(rows) == ["kappa2", "frozen"] and summary["runs_done"] == 3 and summary["runs_planned"] == 3
    assert rows["kappa2"]["comparison"]["difference"] == pytest.approx(0.25)
    assert rows["frozen"]["comparison"]["difference"] == pytest.approx(0.5)
    assert rows["frozen"]["prediction_loss"] == {"1.0": [0.02], "frozen": [0.02]}
    md = (results / "summary.md").read_text()
    assert "| env | arm | seeds | LeWM (k=1) [95 % CI] | arm [95 % CI] | arm - LeWM [95 % CI] |" in md
    assert "| tworoom | frozen (k=1) | 1 |" in md and "| tworoom | AnisoWM (k=2) | 1 |" in md
    assert {p.name for p in results.glob("summary*.png")} == {"summary_kappa2.png", "summary_frozen.png"}

    # another baseline: the frozen arm; LeWM and AnisoWM are compared with it
    recipes.main("compare", _args(tmp_path, FROZEN_ARM, "baseline=frozen", "aggregate_only=true"))
    rows = {r["arm"]: r for r in json.loads((results / "summary.json").read_text())["rows"]}
    assert rows["kappa1"]["comparison"]["difference"] == pytest.approx(-0.5)
    assert "| env | arm | seeds | frozen (k=1) [95 % CI] |" in (results / "summary.md").read_text()


def test_an_arm_found_only_in_the_records_is_planned_where_it_was_run(tmp_path, recipes, compare):
    # LeWM and AnisoWM on two seeds, a frozen-encoder control on one; aggregated without the control configured
    results = tmp_path / "results"
    frozen_model = {"name": "frozen_encoder", "latent_dim": 32}
    _write(results, _record(1.0, seed=1), _record(2.0, seed=1), _record(1.0, seed=2), _record(2.0, seed=2),
           _record(1.0, seed=1, arm="frozen", model=frozen_model))
    recipes.main("compare", _args(tmp_path, "aggregate_only=true"))
    summary = json.loads((results / "summary.json").read_text())
    assert (summary["runs_done"], summary["runs_planned"]) == (5, 5)
    assert "5 of 5 runs done" in (results / "summary.md").read_text()
    # configured, the control is planned on every seed: one run is still to do
    recipes.main("compare", _args(tmp_path, FROZEN_ARM, "aggregate_only=true"))
    summary = json.loads((results / "summary.json").read_text())
    assert (summary["runs_done"], summary["runs_planned"]) == (5, 6)


def test_two_arms_one_named_keep_the_two_column_table(tmp_path, recipes, compare):
    results = tmp_path / "results"
    _write(results, _record(1.0, success=(1, 0, 0, 0)),
           _record(1.0, success=(1, 1, 0, 0), arm="frozen", model={"name": "frozen_encoder", "latent_dim": 32}))
    recipes.main("compare", _args(tmp_path, "~arms.anisowm", FROZEN_ARM, "aggregate_only=true"))  # LeWM vs frozen
    summary = json.loads((results / "summary.json").read_text())
    assert [r["env"] for r in summary["rows"]] == ["tworoom"] and "arm" not in summary["rows"][0]
    md = (results / "summary.md").read_text()
    assert "| env | seeds | LeWM (k=1) [95 % CI] | frozen (k=1) [95 % CI] | frozen - LeWM [95 % CI] | " \
           "discordant (LeWM only / frozen only) |" in md
    assert (results / "summary.png").stat().st_size > 10_000


def test_what_an_arm_does_not_set_must_agree(tmp_path, recipes, compare):
    results = tmp_path / "results"
    a, _, c = _write(results, _record(1.0), _record(2.0),
                     _record(1.0, arm="frozen", steps=30, model={"name": "frozen_encoder", "latent_dim": 32}))
    with pytest.raises(RuntimeError, match=re.escape(f"{c} and {a} differ in steps (30 vs 6)")):
        recipes.main("compare", _args(tmp_path, FROZEN_ARM, "aggregate_only=true"))


def test_a_record_of_a_named_arm_with_other_overrides_is_not_reused(tmp_path, recipes, compare):
    results = tmp_path / "results"
    _, _, frozen = _write(results, _record(1.0), _record(2.0),
                          _record(1.0, arm="frozen", model={"name": "frozen_encoder", "latent_dim": 32}))
    other = '+arms.frozen=["kappa=1","preset.model.name=frozen_encoder","+preset.model.encoder_seed=3"]'
    with pytest.raises(RuntimeError, match=re.escape(f"{frozen} is a run of arm frozen (kappa=1.0 "
                                                     "preset.model.name=frozen_encoder), but this invocation's arms")):
        recipes.main("compare", _args(tmp_path, other))
    # the same arm: reused, and nothing is left to train
    recipes.main("compare", _args(tmp_path, FROZEN_ARM))
    assert json.loads((results / "summary.json").read_text())["runs_done"] == 3


def test_a_missing_arm_is_trained_with_its_overrides_last(tmp_path, recipes, compare):
    _write(tmp_path / "results", _record(1.0), _record(2.0))
    with pytest.raises(Trained) as trained:
        recipes.main("compare", _args(tmp_path, FROZEN_ARM))
    recipe, args = trained.value.args[0]
    assert recipe == "train_lewm.py" and args[5] == "kappa=1.0" and args[-1] == "preset.model.name=frozen_encoder"
    assert f"out_dir={tmp_path / 'out' / 'tworoom_frozen_seed1'}" in args


def test_a_ranking_record_named_before_arms_is_found_for_its_two_runs():
    base, arm = report.Arm("lewm", 1.0), report.Arm("anisowm", 2.0)
    legacy = {"config": {"baseline": "out/pusht_kappa1_seed3072/model.pt",
                         "treatment": "out/pusht_kappa2_seed3072/model.pt"}}
    assert report.find_ranking({"pusht_seed3072": legacy}, "pusht", base, arm, 3072) is legacy
    assert report.find_ranking({"pusht_seed3072": legacy}, "pusht", base, report.Arm("k4", 4.0), 3072) is None
    new = {"config": {}}
    assert report.find_ranking({"pusht_kappa2_seed3072": new}, "pusht", base, arm, 3072) is new
