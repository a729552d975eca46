"""recipes/planner_sweep.py end to end on the smoke checkpoint: records, the baseline, resuming, refusals, figures."""

from __future__ import annotations

import json

import numpy as np
import pytest

# 2 planners x 2 tiny budgets at replan_every 1, plus the tuned (smoke) CEM baseline at H: 5 evaluations of 4 pairs
GRID = ["run_planners=[cem, grad]", "planners.cem.budgets=[{optim_steps: 1}, {optim_steps: 2}]",
        "planners.grad.options.num_restarts=2", "planners.grad.budgets=[{optim_steps: 1}, {optim_steps: 2}]",
        "replan_every=[1]"]


def overrides(smoke_data, smoke_checkpoint, tmp_path, grid=GRID):
    return ["preset=smoke", "envs=[tworoom]", "kappas=[2]", f"+checkpoints.tworoom_kappa2={smoke_checkpoint}",
            f"+data_dirs.tworoom={smoke_data}", "num_pairs=4", f"results_dir={tmp_path / 'results'}",
            f"out_dir={tmp_path / 'out'}", *grid]


@pytest.fixture(scope="module")
def swept(recipes, smoke_data, smoke_checkpoint, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("planner_sweep")
    args = overrides(smoke_data, smoke_checkpoint, tmp)
    recipes.main("planner_sweep", args)
    records = {p.name: json.loads(p.read_text()) for p in sorted((tmp / "results").glob("*.json")) if p.name != "pooled.json"}
    return tmp, args, records


def test_records(swept, smoke_checkpoint):
    tmp, _, records = swept
    labels = sorted(r["label"] for r in records.values())
    assert labels == ["tworoom_kappa2_cem_optim_steps1_replan1", "tworoom_kappa2_cem_optim_steps2_replan1",
                      "tworoom_kappa2_cem_tuned_replan5", "tworoom_kappa2_grad_num_restarts2_optim_steps1_replan1",
                      "tworoom_kappa2_grad_num_restarts2_optim_steps2_replan1"]  # the entry's options, then its budget
    for name, r in records.items():
        assert name == f"{r['label']}_{r['settings_sha256'][:8]}.json"
        assert (r["env"], r["kappa"], r["seed"], r["num_pairs"], r["preset"]) == ("tworoom", 2.0, 3072, 4, "smoke")
        assert r["checkpoint"]["path"] == str(smoke_checkpoint) and len(r["checkpoint"]["sha256"]) == 64
        assert r["dataset"]["content"] and r["dataset"]["seed"] == 3072
        assert len(r["success"]) == len(r["pairs"]) == len(r["solved_at_start"]) == 4
        assert r["success_rate"] == sum(r["success"]) / 4
        lo, hi = r["success_ci"]
        assert 0 <= lo <= r["success_rate"] <= hi <= 1
        u = r["unsolved_at_start"]
        assert u["num_pairs"] == 4 - sum(r["solved_at_start"])
        if u["num_pairs"]:
            kept = [s for s, solved in zip(r["success"], r["solved_at_start"]) if not solved]
            assert u["success_rate"] == sum(kept) / len(kept)
        assert r["seconds_per_plan"] > 0 and r["search_seconds"] > 0 and r["flops_per_plan"] > 0 and r["cpu"]["model"]
        b = r["vs_baseline"]
        base = [x for x in records.values() if x["baseline"]][0]
        only_base = sum(x and not y for x, y in zip(base["success"], r["success"]))
        only_this = sum(y and not x for x, y in zip(base["success"], r["success"]))
        assert (b["only_baseline"], b["only_this"]) == (only_base, only_this)
        assert b["difference"] == pytest.approx(r["success_rate"] - base["success_rate"])
    pairs = {json.dumps(r["pairs"]) for r in records.values()}
    assert len(pairs) == 1  # every run planned the same pairs


def test_baseline(swept):
    _, _, records = swept
    (base,) = [r for r in records.values() if r["baseline"]]
    assert base["planner"]["name"] == "cem" and base["planner"]["replan_every"] == base["planner"]["planning_horizon"]
    assert (base["planner"]["num_candidates"], base["planner"]["optim_steps"]) == (16, 2)  # CEM_BUDGETS["smoke"]
    b = base["vs_baseline"]
    assert (b["only_baseline"], b["only_this"], b["mcnemar_p"], b["difference"]) == (0, 0, 1.0, 0.0)


def test_flops(swept, recipes, smoke_checkpoint):
    from aniso_rl.eval import load_world_model
    from aniso_rl.planners import PlannerConfig

    _, _, records = swept
    by = {r["label"]: r["flops_per_plan"] for r in records.values()}
    # one CEM iteration of 16 candidates costs half of two (the rollouts' matmuls); Adam steps likewise add up
    assert by["tworoom_kappa2_cem_optim_steps2_replan1"] == 2 * by["tworoom_kappa2_cem_optim_steps1_replan1"]
    grad = "tworoom_kappa2_grad_num_restarts2_optim_steps{}_replan1"
    assert by[grad.format(2)] > by[grad.format(1)]
    model, _ = load_world_model(smoke_checkpoint)
    for r in records.values():  # equal settings, equal FLOPs: counted again from the record's planner
        again, _ = recipes.module("planner_sweep").plan_cost(model, PlannerConfig.from_dict(r["planner"]), "fp32", 1)
        assert again == r["flops_per_plan"]


def test_rerun_skips_and_changed_entry_refused(swept, recipes, smoke_data, smoke_checkpoint):
    tmp, args, records = swept
    paths = sorted(p for p in (tmp / "results").glob("*.json") if p.name != "pooled.json")
    before = {p: p.stat().st_mtime_ns for p in paths}
    evaluations = sorted((tmp / "out").iterdir())
    recipes.main("planner_sweep", args)
    assert {p: p.stat().st_mtime_ns for p in paths} == before
    assert sorted((tmp / "out").iterdir()) == evaluations  # no evaluation ran
    # the same labels on other pairs (pair_seed): refused before any evaluation, the new budget's included
    changed = ["run_planners=[cem]", "planners.cem.budgets=[{optim_steps: 3}, {optim_steps: 1}]", "replan_every=[1]",
               "pair_seed=1"]
    with pytest.raises(RuntimeError, match="cem_tuned_replan5 with other settings"):
        recipes.main("planner_sweep", overrides(smoke_data, smoke_checkpoint, tmp, changed))
    assert sorted((tmp / "out").iterdir()) == evaluations  # refused before optim_steps 3 (no record) ran


def test_summary_and_figure(swept, recipes):
    tmp, args, records = swept
    summary, pooled = (tmp / "results" / "summary.md").read_text().split("## Pooled over kappas")
    assert summary.count("| tworoom |") == len(records)
    assert pooled.count("| tworoom |") == len(records) - 1  # every setting but the baseline, against it
    rows = json.loads((tmp / "results" / "pooled.json").read_text())["rows"]
    assert len(rows) == len(records) - 1 and all(r["episodes"] == 4 for r in rows)
    png = tmp / "results" / "tworoom.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    png.unlink()
    recipes.main("planner_sweep", [*args, "aggregate_only=true"])
    assert png.is_file()


def test_refusals(recipes, smoke_data, smoke_checkpoint, tmp_path):
    with pytest.raises(TypeError, match="aggregate_only='no'"):
        recipes.main("planner_sweep", [*overrides(smoke_data, smoke_checkpoint, tmp_path), "aggregate_only=no"])
    missing = [a for a in overrides(smoke_data, smoke_checkpoint, tmp_path) if not a.startswith("+checkpoints.")]
    with pytest.raises(FileNotFoundError, match="recipes/compare.py preset=smoke 'envs=\\[tworoom\\]'"):
        recipes.main("planner_sweep", missing)
    with pytest.raises(ValueError, match="replan_every entries"):
        recipes.main("planner_sweep", [*overrides(smoke_data, smoke_checkpoint, tmp_path), "replan_every=[9]"])
    assert not (tmp_path / "results").exists() or not list((tmp_path / "results").glob("*.json"))


def test_docstring_examples(recipes):
    import doctest

    result = doctest.testmod(recipes.module("planner_sweep"), report=False)
    assert result.failed == 0 and result.attempted >= 1


def test_default_grid(recipes):
    """The cpu grid of PushT: the tuned CEM (300 x 30, H 5, replan every 5) first, each planner at 3 budgets and
    replan_every 1 and H; CEM at 30 iterations and H is the baseline itself, not a second run."""
    sweep = recipes.module("planner_sweep")
    runs = sweep.grid(recipes.compose("planner_sweep"), "pusht")
    assert runs[0][:2] == ("cem", "tuned") and runs[0][2].options["optim_steps"] == 30
    assert len(runs) == 1 + 5 * 3 * 2 - 1
    assert len({planner for _, _, planner in runs}) == len(runs)
    assert ("cem", "optim_steps30") not in [(n, b) for n, b, p in runs if p.options["replan_every"] == 5]
    assert {p.options["replan_every"] for _, _, p in runs} == {1, 5}
    grad = [(b, p) for n, b, p in runs if n == "grad"]
    assert {p.options["num_restarts"] for _, p in grad} == {32}
    assert {b for b, _ in grad} == {"num_restarts32_optim_steps10", "num_restarts32_optim_steps30",
                                    "num_restarts32_optim_steps100"}


def test_an_entrys_options_are_in_its_label(recipes):
    """iCEM x 30 with a constant population is another setting than iCEM x 30: its label (and so its record
    name and its pooled row) says so; an entry without options keeps the budget's label."""
    sweep = recipes.module("planner_sweep")
    cfg = recipes.compose("planner_sweep", ["run_planners=[icem, cem]", "+planners.icem.options.population_decay=1.0",
                                            "planners.icem.budgets=[{optim_steps: 30}]",
                                            "planners.cem.budgets=[{optim_steps: 6}]", "replan_every=[H]"])
    runs = sweep.grid(cfg, "pusht")
    assert [(n, b) for n, b, _ in runs] == [("cem", "tuned"), ("icem", "population_decay1.0_optim_steps30"),
                                           ("cem", "optim_steps6")]
    assert runs[1][2].options["population_decay"] == 1.0 and runs[1][2].options["optim_steps"] == 30


def test_another_cost_runs_beside_the_terminal_cost_baseline(swept, recipes, smoke_data, smoke_checkpoint):
    """cost=cumulative: every run but the baseline plans with it (so the tuned CEM budget is a run of its own),
    named in its label and settings; the stored terminal-cost records keep their names and hashes."""
    tmp, _, records = swept
    before = {p: p.stat().st_mtime_ns for p in sorted((tmp / "results").glob("*.json")) if p.name != "pooled.json"}
    grid = ["run_planners=[cem]", "planners.cem.budgets=[{optim_steps: 2}]", "replan_every=[5]", "cost=cumulative"]
    recipes.main("planner_sweep", overrides(smoke_data, smoke_checkpoint, tmp, grid))
    after = sorted(p for p in (tmp / "results").glob("*.json") if p.name != "pooled.json")
    assert all(p.stat().st_mtime_ns == before[p] for p in before)  # the baseline was not rerun
    (new,) = [p for p in after if p not in before]
    r = json.loads(new.read_text())
    assert r["label"] == "tworoom_kappa2_cem_optim_steps2_replan5_cost-cumulative-gamma1"
    assert r["cost"] == r["settings"]["cost"] == {"name": "cumulative", "gamma": 1.0}
    assert r["planner"] == [x for x in records.values() if x["baseline"]][0]["planner"]  # the tuned budget itself
    assert r["vs_baseline"]["record"].startswith("tworoom_kappa2_cem_tuned_replan5_")
    assert all("cost" not in x["settings"] for x in records.values())
    # the cost as a lever: paired with the terminal-cost run of the same settings (here the tuned baseline)
    (lever_path,) = sorted((tmp / "levers").glob("*.json"))
    lever = json.loads(lever_path.read_text())
    base = [x for x in records.values() if x["baseline"]][0]
    assert lever_path.name.startswith("tworoom_cost-cumulative-gamma1_cem_") and lever_path.name.endswith("_kappa2_seed3072.json")
    assert lever["lever"]["baseline"] == f"{base['label']}_{base['settings_sha256'][:8]}" and lever["lever"]["paired"]
    assert lever["lever"]["setting"] == {"cost": {"name": "cumulative", "gamma": 1.0}}
    a, b = base["success"], r["success"]
    assert lever["difference"] == pytest.approx(sum(b) / len(b) - sum(a) / len(a))
    assert (lever["only_baseline"], lever["only_lever"]) == (sum(x and not y for x, y in zip(a, b)),
                                                              sum(y and not x for x, y in zip(a, b)))
    assert lever["unsolved_at_start"]["num_pairs"] == len(a) - sum(base["solved_at_start"])


def test_the_target_metric_runs_as_a_cost_lever(recipes, smoke_data, smoke_checkpoint, tmp_path):
    """cost_metric=target: the tuned budget plans again in the learned target's metric (the smoke checkpoint is
    kappa 2: model.pt records its target), named in label, settings and table, and paired as a lever with the
    Euclidean baseline."""
    grid = ["run_planners=[cem]", "planners.cem.budgets=[{optim_steps: 2}]", "replan_every=[5]", "cost_metric=target"]
    recipes.main("planner_sweep", overrides(smoke_data, smoke_checkpoint, tmp_path, grid))
    records = [json.loads(p.read_text()) for p in sorted((tmp_path / "results").glob("*.json")) if p.name != "pooled.json"]
    (base,) = [r for r in records if r["baseline"]]
    (r,) = [r for r in records if not r["baseline"]]
    assert "cost" not in base["settings"] and base["cost"] == {"name": "terminal"}
    assert r["label"] == "tworoom_kappa2_cem_optim_steps2_replan5_cost-terminal-target"
    assert r["cost"] == r["settings"]["cost"] == {"name": "terminal", "metric": "target"}
    assert r["planner"] == base["planner"]
    (lever_path,) = sorted((tmp_path / "levers").glob("*.json"))
    lever = json.loads(lever_path.read_text())
    assert lever_path.name.startswith("tworoom_cost-terminal-target_cem_")
    assert lever["lever"]["setting"] == {"cost": {"name": "terminal", "metric": "target"}}
    assert lever["lever"]["baseline"] == f"{base['label']}_{base['settings_sha256'][:8]}"
    assert "terminal cost, target metric" in (tmp_path / "results" / "summary.md").read_text()


def test_pooled_rows_pair_each_setting_with_its_baseline(recipes):
    """Two kappas pooled: the difference over the 2 x P episodes, its interval, the not-solved pairs alone, and the
    time ratio, from records alone."""
    sweep = recipes.module("planner_sweep")

    def record(kappa, budget, success, seconds):
        return {"env": "pusht", "kappa": kappa, "baseline": budget == "tuned", "budget": budget, "label": f"{kappa}{budget}",
                "planner": {"name": "cem", "replan_every": 5}, "pairs": [[0, 25], [1, 26], [2, 27], [3, 28]],
                "success": success, "solved_at_start": [1, 0, 0, 0], "search_seconds": seconds, "flops_per_plan": seconds}

    records = [record(1.0, "tuned", [1, 1, 0, 0], 10.0), record(2.0, "tuned", [1, 0, 1, 0], 10.0),
               record(1.0, "optim_steps3", [1, 1, 1, 0], 1.0), record(2.0, "optim_steps3", [1, 0, 1, 1], 2.0)]
    (row,) = sweep.pooled_rows(records, num_samples=2000)
    assert (row["episodes"], row["kappas"], row["unsolved_episodes"]) == (8, [1.0, 2.0], 6)
    assert row["difference"] == pytest.approx(2 / 8) and row["unsolved_difference"] == pytest.approx(2 / 6)
    lo, hi = row["difference_ci"]
    assert 0 <= lo <= row["difference"] <= hi <= 1  # only gains (2 episodes, none lost): no draw below 0
    assert row["time_ratio"] == pytest.approx(0.15) and row["non_inferior"]
    records[2]["pairs"] = records[2]["pairs"][::-1]
    with pytest.raises(RuntimeError, match="other pairs than its baseline"):
        sweep.pooled_rows(records)


def test_pooled_interval_resamples_pairs_not_episodes(recipes):
    """A second draw that repeats the first one's outcomes on the same pairs adds episodes but no information: the
    pooled interval stays the one-draw interval (a bootstrap over episodes would shrink it by sqrt(2)); runs that
    planned other pairs than each other are refused."""
    sweep = recipes.module("planner_sweep")
    rng = np.random.default_rng(0)
    pairs = [[i, i + 25] for i in range(120)]
    base_success = rng.random(120) < 0.4
    this_success = np.where(rng.random(120) < 0.15, ~base_success, base_success)

    def record(seed, budget, success):
        return {"env": "reacher", "kappa": 1.0, "baseline": budget == "tuned", "budget": budget, "planner_seed": seed,
                "planner": {"name": "mppi", "replan_every": 5}, "pairs": pairs, "label": f"{seed}{budget}",
                "success": success.tolist(), "solved_at_start": [False] * 120, "search_seconds": 1.0,
                "flops_per_plan": 1.0}

    one = [record(None, "tuned", base_success), record(None, "six", this_success)]
    two = one + [record(1, "tuned", base_success), record(1, "six", this_success)]
    (row_one,) = sweep.pooled_rows(one, num_samples=3000)
    (row_two,) = sweep.pooled_rows(two, num_samples=3000)
    assert row_two["episodes"] == 2 * row_one["episodes"] == 240
    assert row_two["difference_ci"] == row_one["difference_ci"]
    assert row_two["unsolved_difference_ci"] == row_one["unsolved_difference_ci"]
    assert row_two["unsolved_episodes"] == 240
    two[2]["pairs"] = two[3]["pairs"] = pairs[::-1]
    with pytest.raises(RuntimeError, match="cannot be pooled"):
        sweep.pooled_rows(two)


@pytest.mark.parametrize("env", ["pusht", "tworoom", "reacher", "cube"])
def test_every_env_settings_compose_with_its_tuned_file(recipes, env):
    """The tuned file may add keys the preset does not declare (reacher_cpu's preset.data.policy): the sweep and
    the decomposition read them instead of failing on hydra's struct config."""
    sweep = recipes.module("planner_sweep")
    _, preset = sweep.env_settings(recipes.compose("planner_sweep"), env)
    tuned = {"reacher": (96, "aniso_envs.policies:make_unsalted_policy")}
    resolution, policy = tuned.get(env, (64, None))
    assert preset.resolution == resolution
    assert preset.data.get("policy") == policy
    assert preset.planning.optim_steps == (10 if env == "tworoom" else 30)


def test_another_planner_seed_draws_again_beside_its_own_baseline(swept, recipes, smoke_data, smoke_checkpoint, tmp_path):
    """planner_seed=1: the tuned CEM and each run plan again on the same pairs (records *_pseed1, the seed in their
    settings and evaluation config), each paired with the seed-1 baseline; the pooled row pools both draws."""
    import shutil

    tmp, _, records = swept
    shutil.copytree(tmp / "results", tmp_path / "results")
    grid = ["run_planners=[cem]", "planners.cem.budgets=[{optim_steps: 1}]", "replan_every=[1]", "planner_seed=1"]
    recipes.main("planner_sweep", overrides(smoke_data, smoke_checkpoint, tmp_path, grid))
    new = {p.name: json.loads(p.read_text()) for p in (tmp_path / "results").glob("*_pseed1_*.json")}
    assert sorted(r["label"] for r in new.values()) == ["tworoom_kappa2_cem_optim_steps1_replan1_pseed1",
                                                       "tworoom_kappa2_cem_tuned_replan5_pseed1"]
    for name, r in new.items():
        assert r["planner_seed"] == 1 and r["settings"]["planner_seed"] == 1
        assert r["vs_baseline"]["record"].startswith("tworoom_kappa2_cem_tuned_replan5_pseed1_")
        ev = json.loads((tmp_path / "out" / name.removesuffix(".json") / "evaluation.json").read_text())
        assert ev["config"]["planner_seed"] == 1 and ev["config"]["seed"] == 0  # same pairs, another draw
        assert r["pairs"] == next(iter(records.values()))["pairs"]
    assert all(r.get("planner_seed") is None for r in records.values())  # the default draw's records: unchanged
    rows = json.loads((tmp_path / "results" / "pooled.json").read_text())["rows"]
    (row,) = [r for r in rows if (r["planner"], r["budget"]) == ("cem", "optim_steps1")]
    assert (row["episodes"], row["planner_seeds"]) == (8, [0, 1])
    assert "x planner seeds 0, 1" in (tmp_path / "results" / "summary.md").read_text()


def test_pooled_rows_pair_each_planner_seed_with_its_own_baseline(recipes):
    sweep = recipes.module("planner_sweep")

    def record(seed, budget, success):
        return {"env": "pusht", "kappa": 1.0, "baseline": budget == "tuned", "budget": budget, "planner_seed": seed,
                "planner": {"name": "cem", "replan_every": 5}, "pairs": [[0, 25], [1, 26]], "label": f"{seed}{budget}",
                "success": success, "solved_at_start": [0, 0], "search_seconds": 1.0, "flops_per_plan": 1.0}

    # seed None's run equals its baseline, seed 1's gains one pair over its own (not over seed None's)
    records = [record(None, "tuned", [1, 0]), record(None, "six", [1, 0]),
               record(1, "tuned", [0, 0]), record(1, "six", [0, 1])]
    (row,) = sweep.pooled_rows(records, num_samples=500)
    assert (row["episodes"], row["planner_seeds"], row["kappas"]) == (4, [0, 1], [1.0])
    assert row["difference"] == pytest.approx(1 / 4)
