"""An evaluation left by an earlier run is moved aside whole and summarised, never deleted."""

import json

from aniso_rl.eval.tables import retire_evaluation, write_json


def test_retire_moves_the_whole_folder_and_summarises(tmp_path):
    ev_dir = tmp_path / "eval"
    write_json({"success_rate": 0.25, "success_ci": [0.05, 0.7], "num_pairs": 4,
                "config": {"model_path": "out/model.pt"}}, ev_dir / "evaluation.json")
    (ev_dir / "rollouts.pt").write_bytes(b"x")
    prev = retire_evaluation(ev_dir, reason="earlier run")
    assert not ev_dir.exists()
    moved = tmp_path / prev["path"].split("/")[-2]
    assert moved.name.startswith("eval.stale-") and (moved / "rollouts.pt").read_bytes() == b"x"
    assert json.loads((moved / "evaluation.json").read_text())["success_rate"] == 0.25
    assert prev["success_rate"] == 0.25 and prev["num_pairs"] == 4 and prev["model_path"] == "out/model.pt"
    assert prev["reason"] == "earlier run" and prev["written_at"]


def test_nothing_to_retire_and_name_clashes(tmp_path):
    assert retire_evaluation(tmp_path / "eval", reason="-") is None  # no folder
    (tmp_path / "eval").mkdir()
    assert retire_evaluation(tmp_path / "eval", reason="-") is None  # empty folder: left alone
    names = set()
    for _ in range(2):  # two retirements within one second get distinct names
        (tmp_path / "eval" / "episodes.png").parent.mkdir(exist_ok=True)
        (tmp_path / "eval" / "episodes.png").write_bytes(b"png")  # a killed evaluation: media, no json
        prev = retire_evaluation(tmp_path / "eval", reason="-")
        assert prev["path"] is None and "success_rate" not in prev
        names |= {p.name for p in tmp_path.glob("eval.stale-*")}
    assert len(names) == 2
