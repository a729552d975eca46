"""recipes/train_lewm.py trains and evaluates another world model with one override: the frozen-encoder baseline
(``preset.model.name=frozen_encoder``) at the smoke preset, end to end on the session's smoke dataset (in this
process: train, save model.pt, evaluate planning through evaluate_checkpoint)."""

from __future__ import annotations

import json

import torch

from aniso_rl.eval import load_world_model
from aniso_rl.modules import FrozenEncoderWorldModel


def test_frozen_encoder_trains_plans_and_evaluates(recipes, smoke_data, tmp_path):
    out = tmp_path / "frozen"
    recipes.main("train_lewm", ["preset=smoke", "workers=1", "logger=none", "fit_clips=64", f"data_dir={smoke_data}",
                                f"out_dir={out}", "preset.model.name=frozen_encoder", "+preset.model.encoder_seed=5"])
    result = json.loads((out / "result.json").read_text())
    assert result["steps"] == 6 and result["prediction_loss"]["clips"] == 64
    model, record = load_world_model(out / "model.pt", env="tworoom", resolution=32)
    assert type(model) is FrozenEncoderWorldModel and record.model_class == "frozen_encoder"
    assert record.config.encoder_seed == 5 and record.run_config["preset"]["model"]["name"] == "frozen_encoder"
    # trained 6 steps, yet the backbone is the seed's draw bit for bit
    fresh = FrozenEncoderWorldModel(record.config)
    assert all(torch.equal(a, b) for a, b in zip(model.backbone.state_dict().values(),
                                                 fresh.backbone.state_dict().values(), strict=True))
    ev = json.loads((out / "eval" / "evaluation.json").read_text())
    assert ev["num_pairs"] == 4 and len(ev["per_pair"]) == 4 and "random" in ev
    assert result["evaluation"]["num_pairs"] == 4
    assert 0.0 <= ev["success_ci"][0] <= ev["success_rate"] <= ev["success_ci"][1] <= 1.0
