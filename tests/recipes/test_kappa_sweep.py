"""recipes/kappa_sweep.py on fabricated comparison records and run directories (no training, no dataset):
the run command is the comparison's, the paired statistics are the hand-computed ones, unpaired runs are
refused, a rerun does no work twice, and the figure and summary are written."""

import json
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from aniso_rl.eval import wilson_interval

ROOT = Path(__file__).resolve().parents[2]
P = 20  # pairs
PAIRS = [[100 * i, 100 * i + 25] for i in range(P)]
SOLVED = [1] + [0] * (P - 1)  # pair 0 is solved before any action
BASE = [1] * 10 + [0] * 10  # kappa 1: pairs 0-9
KAPPA2 = [1] * 9 + [0, 1] + [0] * 9  # 9 -> 0, 10 -> 1: one discordant pair each way
KAPPA4 = [1] * 9 + [0] + [1] * 8 + [0, 0]  # loses pair 9, gains 10-17: 1 / 8 discordant
ACCURACY = {"k1.pt": 0.60, "k2.pt": 0.65, "model.pt": 0.70}  # fabricated per-case ordering accuracy of each checkpoint


@pytest.fixture(scope="module")
def ks(recipes):
    return recipes.module("kappa_sweep")


def _comparison_record(kappa, success):
    record = {"env": "pusht", "kappa": kappa, "seed": 3072, "split_seed": 0, "pair_seed": 0, "num_pairs": P,
              "success": success, "success_rate": float(np.mean(success)),
              "success_ci": list(wilson_interval(sum(success), P)), "pairs": PAIRS, "steps": 8000,
              "train_seconds": 600.0, "eval_seconds": 120.0, "prediction_loss": 0.02,
              "fit": {"clips": 4096, "train": 0.015, "val": 0.016}, "preset": {"name": "cpu"},
              "dataset": {"seed": 3072, "sha256": "abc"},
              "compute": {"name": "AMD EPYC", "threads": 2, "dtype": "float32"}}
    if kappa > 1:
        record["spectrum"] = {"variances": [1.5, 1.5, 0.5, 0.5], "count_above_mean": 2, "condition_number": 2.0}
    return record


def fake_run(run_dir: Path, success, pairs=PAIRS):
    """What train_lewm.py leaves in a finished run directory (kappa 4)."""
    (run_dir / "eval").mkdir(parents=True, exist_ok=True)
    per_pair = [{"pair": i, "start_row": p[0], "goal_row": p[1], "success": bool(s), "first_success_step": 3 if s else -1}
                for i, (p, s) in enumerate(zip(pairs, success))]
    (run_dir / "eval" / "evaluation.json").write_text(json.dumps({"per_pair": per_pair, "seconds": 90.0}))
    (run_dir / "result.json").write_text(json.dumps({
        "steps": 8000, "train_seconds": 1200.0, "resumed_at_step": 0, "dataset": str(run_dir / "no_dataset"),
        "prediction_loss": {"clips": 4096, "train": 0.012, "val": 0.013},
        "compute": {"name": "AMD EPYC", "threads": 2, "dtype": "float32"}}))
    # variances 4 softmax([log 3, log 3, 0, 0]) = [1.5, 1.5, 0.5, 0.5]: condition number 3, 2 above the mean
    alpha = torch.tensor([np.log(3.0), np.log(3.0), 0.0, 0.0], dtype=torch.float32)
    torch.save({"loss_module": {"regularizer.target.alpha": alpha}, "step": 8000}, run_dir / "checkpoint.pt")
    (run_dir / "metrics.csv").write_text("step,loss_prediction,target_condition_number\n10,0.5,2.0\n20,0.25,3.0\n")
    (run_dir / "model.pt").write_bytes(b"kappa 4 model")


@pytest.fixture
def setup(tmp_path, recipes, ks, monkeypatch):
    """A comparison dir with PushT's kappa 1 / 2 records and pair record, their checkpoints, and fakes for
    the ordering diagnostic (counting its calls)."""
    comp = tmp_path / "compare"
    (comp / "runs").mkdir(parents=True)
    (comp / "pairs").mkdir()
    for kappa, success in ((1, BASE), (2, KAPPA2)):
        (comp / "runs" / f"pusht_kappa{kappa}_seed3072.json").write_text(json.dumps(_comparison_record(float(kappa), success)))
    (comp / "pairs" / "pusht.json").write_text(json.dumps({"env": "pusht", "dataset": {"seed": 3072, "sha256": "abc"},
                                                           "pairs": PAIRS, "solved_at_start": SOLVED}))
    for name in ("k1.pt", "k2.pt"):
        (tmp_path / name).write_bytes(name.encode())
    calls = {"train": [], "cases": 0, "accuracy": []}
    cases = [SimpleNamespace(case_id=str(i), outcomes=np.arange(8.0) + i) for i in range(5)]

    def build(env, settings):
        calls["cases"] += 1
        return cases, {"ok": 5, "too_few_candidates": 0, "single_outcome": 0}

    def accuracies(cases, checkpoint, env, settings, device="cpu"):
        calls["accuracy"].append(Path(checkpoint).name)
        a = ACCURACY[Path(checkpoint).name]
        return {"enc": [a] * len(cases), "pred": [a - 0.1] * len(cases)}

    def train(cmd):
        calls["train"].append(cmd)
        out = Path(next(a for a in cmd if a.startswith("out_dir=")).split("=", 1)[1])
        fake_run(out, KAPPA4)

    monkeypatch.setattr(ks, "ranking_settings", lambda cfg, env: {"num_pairs": 5, "dataset_candidates": 8, "fake": True})
    monkeypatch.setattr(ks, "build_ranking_cases", build)
    monkeypatch.setattr(ks, "checkpoint_accuracies", accuracies)
    monkeypatch.setattr(ks, "_train", train)
    overrides = ["envs=[pusht]", f"comparison_dir={comp}", f"out_dir={tmp_path / 'out'}",
                 f"results_dir={tmp_path / 'results'}", f"num_pairs={P}", "bootstrap_samples=2000",
                 "ranking.bootstrap_samples=500",
                 (f"record_checkpoints={{pusht_kappa1_seed3072: '{tmp_path / 'k1.pt'}', "
                  f"pusht_kappa2_seed3072: '{tmp_path / 'k2.pt'}'}}")]
    return SimpleNamespace(tmp=tmp_path, calls=calls, results=tmp_path / "results", out=tmp_path / "out",
                           cfg=lambda *more, kappas="[2,4]": recipes.compose("kappa_sweep", [*overrides, f"kappas={kappas}", *more]))


def test_run_one_builds_the_comparisons_command(recipes, ks, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # no run directory of the real sweep here: run_one must train
    seen = []
    monkeypatch.setattr(ks, "_train", seen.append)
    cfg = recipes.compose("kappa_sweep", [])
    assert ks.run_one(cfg, "pusht", 4.0, 3072) == Path("outputs/kappa_sweep/pusht_cpu/kappa4_seed3072")
    command = ("env=pusht preset=cpu split_seed=0 preset.eval.num_pairs=200 preset.eval.seed=0 kappa=4 seed=3072 "
               "out_dir=outputs/kappa_sweep/pusht_cpu/kappa4_seed3072 data_seed=3072 require_data_seed=true "
               "evaluate=true planner=cem")  # the lead's command line, verbatim, with the comparison's planner named
    expected = command.split(" ")
    assert seen == [[sys.executable, str(ROOT / "recipes" / "train_lewm.py"), *expected]]
    assert ks.train_arguments(cfg, "pusht", 1.25, 3072)[5:8] == [
        "kappa=1.25", "seed=3072", "out_dir=outputs/kappa_sweep/pusht_cpu/kappa1.25_seed3072"]


def test_the_records_hold_the_hand_computed_paired_statistics(setup, ks):
    fake_run(setup.out / "pusht_cpu" / "kappa4_seed3072", KAPPA4)
    summary = ks.sweep(setup.cfg("train=false", kappas="[2,4,8]"))
    r4 = json.loads((setup.results / "pusht_kappa4_seed3072.json").read_text())
    assert r4["success_rate"] == 0.85 and r4["success_ci"] == pytest.approx(wilson_interval(17, 20))
    assert r4["difference"] == pytest.approx(0.35)
    lo, hi = r4["difference_ci"]
    assert lo < 0.35 < hi
    # 1 pair only kappa 1 solves, 8 only kappa 4: p = 2 P(X <= 1), X ~ Bin(9, 1/2) = 2 * 10 / 512
    assert (r4["only_kappa1"], r4["only_this"]) == (1, 8) and r4["mcnemar_p"] == pytest.approx(20 / 512)
    ns = r4["not_solved_at_start"]  # pair 0 left out: 16 of the other 19
    assert ns["num_pairs"] == 19 and ns["success_rate"] == pytest.approx(16 / 19)
    assert ns["success_ci"] == pytest.approx(wilson_interval(16, 19))
    assert r4["condition_number"] == pytest.approx(3.0) and r4["count_above_mean"] == 2
    assert r4["prediction_loss"] == {"final": 0.375, "train": 0.012, "held_out": 0.013, "clips": 4096}
    assert r4["train_minutes"] == 20 and r4["eval_minutes"] == 1.5 and r4["compute"]["name"] == "AMD EPYC"
    gap = r4["ordering_gap"]
    assert gap["enc"]["gap"] == pytest.approx(0.10) and gap["pred"]["gap"] == pytest.approx(0.10)
    assert gap["enc"]["gap_ci"] == pytest.approx([0.10, 0.10])
    r2 = json.loads((setup.results / "pusht_kappa2_seed3072.json").read_text())
    assert (r2["only_kappa1"], r2["only_this"], r2["mcnemar_p"], r2["difference"]) == (1, 1, 1.0, 0.0)
    assert r2["condition_number"] == 2.0 and r2["ordering_gap"]["enc"]["gap"] == pytest.approx(0.05)
    r1 = json.loads((setup.results / "pusht_kappa1_seed3072.json").read_text())
    assert r1["condition_number"] == 1.0 and r1["count_above_mean"] == 0 and r1["mcnemar_p"] == 1.0
    # kappa 4's p < 0.05: the rule asks for the confirmation seeds, whose kappa-1 records are not here
    env = summary["envs"]["pusht"]
    assert list(env["confirmation"]) == ["4.0"]
    assert env["confirmation"]["4.0"]["verdict"] == "needs seeds 1234 and 42 before it is a finding"
    assert env["best"]["kappa"] == 4.0 and "best kappa 4" in env["readme_line"]
    md = (setup.results / "summary.md").read_text()
    assert "needs seeds 1234 and 42 before it is a finding" in md and "kappa 8 seed 3072: not trained yet" in md
    assert "| 4 | 3072 | 85.0 [" in md and "| +35.0 [" in md
    assert (setup.results / "pusht.png").stat().st_size > 10_000
    assert (setup.results / "pusht_condition.png").stat().st_size > 0  # kappa 4's trace (the records have none)
    assert json.loads((setup.results / "summary.json").read_text())["envs"]["pusht"]["records"][0]["kappa"] == 1.0


def test_a_run_on_other_pairs_is_refused(setup, ks):
    other = [list(p) for p in PAIRS]
    other[3][1] += 1
    fake_run(setup.out / "pusht_cpu" / "kappa4_seed3072", KAPPA4, pairs=other)
    with pytest.raises(RuntimeError, match="other pairs than the kappa-1 run"):
        ks.sweep(setup.cfg("train=false"))


def test_a_rerun_trains_and_ranks_nothing_again(setup, ks):
    ks.sweep(setup.cfg())
    assert len(setup.calls["train"]) == 1 and "kappa=4" in setup.calls["train"][0]
    assert setup.calls["cases"] == 1 and sorted(setup.calls["accuracy"]) == ["k1.pt", "k2.pt", "model.pt"]
    first = (setup.results / "pusht_kappa4_seed3072.json").read_text()
    ks.sweep(setup.cfg())
    assert len(setup.calls["train"]) == 1 and setup.calls["cases"] == 1 and len(setup.calls["accuracy"]) == 3
    assert (setup.results / "pusht_kappa4_seed3072.json").read_text() == first


def test_a_subset_invocation_keeps_every_recorded_kappa_and_a_fresh_clone_keeps_the_records(setup, ks):
    """kappas=[4] after [2, 4, 8]-style work: the summary still lists kappa 2 and 4 (an invocation of one kappa
    once wrote a summary of that kappa alone); with the run directory gone (a fresh clone), kappa 4's stored
    record is summarised as it is, and nothing is trained for it."""
    fake_run(setup.out / "pusht_cpu" / "kappa4_seed3072", KAPPA4)
    ks.sweep(setup.cfg("train=false", kappas="[2,4]"))
    record4 = (setup.results / "pusht_kappa4_seed3072.json").read_text()
    summary = ks.sweep(setup.cfg("train=false", kappas="[2]"))
    assert [r["kappa"] for r in summary["envs"]["pusht"]["records"]] == [1.0, 2.0, 4.0]
    import shutil

    shutil.rmtree(setup.out / "pusht_cpu" / "kappa4_seed3072")
    summary = ks.sweep(setup.cfg(kappas="[2]"))  # train=true: kappa 4 is not in this invocation's kappas
    assert setup.calls["train"] == []
    assert [r["kappa"] for r in summary["envs"]["pusht"]["records"]] == [1.0, 2.0, 4.0]
    assert (setup.results / "pusht_kappa4_seed3072.json").read_text() == record4
    assert "| 4 | 3072 |" in (setup.results / "summary.md").read_text()
    other = setup.cfg("train=false", kappas="[2]")
    other.envs = ["reacher"]  # another env's invocation (no Reacher records here): PushT stays in the summary
    summary = ks.sweep(other)
    assert [r["kappa"] for r in summary["envs"]["pusht"]["records"]] == [1.0, 2.0, 4.0]
    assert summary["envs"]["reacher"]["records"] == [] and "| 4 | 3072 |" in (setup.results / "summary.md").read_text()


def test_an_env_without_a_kappa1_checkpoint_records_the_gaps_as_missing(setup, ks):
    fake_run(setup.out / "pusht_cpu" / "kappa4_seed3072", KAPPA4)
    ks.sweep(setup.cfg("train=false", "record_checkpoints=null"))
    r4 = json.loads((setup.results / "pusht_kappa4_seed3072.json").read_text())
    assert "no kappa-1 checkpoint of pusht" in r4["ordering_gap"]["missing"]
    assert setup.calls["accuracy"] == [] and setup.calls["cases"] == 0
    assert (setup.results / "pusht.png").is_file()


def test_confirmation_pools_the_seeds(ks):
    recs = [{"kappa": k, "seed": s, "success": succ, "difference": float(np.mean(succ)) - 0.5}
            for s in (3072, 1234, 42) for k, succ in ((1.0, BASE), (4.0, KAPPA4))]
    conf = ks.confirmation(recs, 4.0, [3072, 1234, 42], samples=500, alpha=0.05)
    assert conf["complete"] and (conf["only_kappa1"], conf["only_this"]) == (3, 24)
    assert conf["verdict"].startswith("holds over seeds 3072, 1234, 42")
