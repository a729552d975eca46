"""Smoke: local_cost_geometry.py on PushT with two (untrained) smoke checkpoints, run in this process."""

import contextlib
import io
import json

import torch

from aniso_rl.data import collect_dataset
from aniso_rl.training import make_world_model, save_world_model


def test_local_cost_geometry_pusht(tmp_path, recipes):
    ds = collect_dataset("pusht", tmp_path / "data", episodes=6, resolution=32, workers=1, seed=0, progress=False,
                         backend="gymnasium")
    paths = {}
    for name, seed in (("LeWM", 1), ("AnisoWM", 2)):
        torch.manual_seed(seed)
        model = make_world_model("smoke", action_dim=2)
        paths[name] = save_world_model(tmp_path / f"{name}.pt", model, action_mean=ds.action_mean,
                                       action_std=ds.action_std, env="pusht", env_id=ds.meta["env_id"], resolution=32,
                                       action_dim=2, frameskip=5, split_seed=3072, val_fraction=0.2,
                                       dataset=ds.path, dataset_meta=ds.meta)
    out = tmp_path / "out"
    ckpts = "{" + ", ".join(f"{k}: {v}" for k, v in paths.items()) + "}"
    with contextlib.redirect_stdout(io.StringIO()) as stdout:
        recipes.main("local_cost_geometry", ["preset=smoke", f"data_dir={tmp_path / 'data'}", f"+checkpoints={ckpts}",
                                             "points=7", f"out_dir={out}"])
    assert "Spearman rho" in stdout.getvalue()
    result = json.loads((out / "local_cost.json").read_text())
    assert set(result["grids"]) == {"LeWM", "AnisoWM"}
    for g in result["grids"].values():
        assert -1.0 <= g["spearman"] <= 1.0 and 0.0 <= g["iou"] <= 1.0
    assert (out / "local_cost.png").stat().st_size > 0
