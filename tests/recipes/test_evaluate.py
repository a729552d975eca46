"""recipes/evaluate.py on the session's smoke checkpoint (in this process): evaluation.json keeps the fields
the run comparisons read, the split comes from model.pt, the rollouts are written for the ranking diagnostic."""

import contextlib
import io
import json

import torch

from aniso_rl.data import load_dataset
from aniso_rl.eval import sample_eval_pairs


def test_evaluate_recipe_writes_the_protocols_records(recipes, smoke_checkpoint, smoke_data, tmp_path):
    out = tmp_path / "eval"
    with contextlib.redirect_stdout(io.StringIO()) as stdout:
        recipes.main("evaluate", [f"checkpoint={smoke_checkpoint}", f"data_dir={smoke_data}", "preset=smoke",
                                  f"out_dir={out}"])
    printed = stdout.getvalue()
    assert "tworoom: success" in printed and "over 4 pairs" in printed and "random policy on the same pairs" in printed
    ev = json.loads((out / "evaluation.json").read_text())
    # what kappa_sweep, retire_evaluation and the ranking diagnostic read
    assert ev["num_pairs"] == 4 and ev["successes"] == sum(p["success"] for p in ev["per_pair"])
    assert ev["success_rate"] == ev["successes"] / 4
    assert ev["success_ci"][0] <= ev["success_rate"] <= ev["success_ci"][1]
    assert ev["seconds_per_plan"] > 0 and ev["config"]["model_path"] == str(smoke_checkpoint)
    assert set(ev["random"]) >= {"success_rate", "success_ci", "per_pair_success"}
    assert len(ev["random"]["per_pair_success"]) == 4
    assert [set(p) for p in ev["per_pair"]] == [{"pair", "episode", "start_row", "goal_row", "success",
                                                 "first_success_step", "final_outcome", "min_outcome"}] * 4
    # split_seed=null: the training split recorded in model.pt, so the pairs are its held-out episodes'
    assert (ev["config"]["split_seed"], ev["config"]["val_fraction"], ev["config"]["kappa"]) == (3072, 0.2, 2.0)
    pairs = sample_eval_pairs(load_dataset(smoke_data), 4, 25, seed=0, split="val", val_fraction=0.2, split_seed=3072)
    assert [p["start_row"] for p in ev["per_pair"]] == pairs.start_rows.tolist()
    rollouts = torch.load(out / "rollouts.pt", weights_only=True)
    assert rollouts["raw_actions"].shape == (4, 50, 2)
    assert rollouts["success"].tolist() == [p["success"] for p in ev["per_pair"]]
    assert (out / "episodes.png").stat().st_size > 0 and (out / "episodes.mp4").stat().st_size > 0
