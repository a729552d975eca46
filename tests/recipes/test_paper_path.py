"""The paper preset end to end on the CPU at a tiny size: ``recipes/train_lewm.py preset=paper`` with only sizes
overridden (4 episodes at 224 px, 2 training steps of ViT-Tiny/14 at batch 2, 2 evaluation pairs planned with 1
CEM iteration of 8 candidates), so a change that breaks the paper architecture or its configuration fails here
rather than on the first GPU run."""

import contextlib
import io
import json
import math

from aniso_rl.eval import load_world_model

# Sizes only: the architecture (ViT-Tiny/14 at 224 px, LeWM's predictor), the optimiser, the schedule, the
# precision and the protocol are the paper preset's.
SIZES = ["preset.data.episodes=4", "preset.train.steps=2", "preset.train.batch_size=2", "fit_clips=2",
         "preset.eval.num_pairs=2", "preset.eval.num_envs=1", "preset.planning.optim_steps=1",
         "preset.planning.num_candidates=8", "preset.planning.top_k=2"]


def test_paper_preset_end_to_end_at_a_tiny_size(tmp_path, recipes):
    out = tmp_path / "out"
    overrides = ["preset=paper", "workers=1", f"data_dir={tmp_path / 'data'}", f"out_dir={out}", *SIZES]
    cfg = recipes.compose("train_lewm", overrides)
    assert (cfg.preset.model.encoder, cfg.preset.model.patch_size, cfg.preset.resolution) == ("vit", 14, 224)
    with contextlib.redirect_stdout(io.StringIO()) as stdout:
        recipes.main("train_lewm", overrides)
    assert "planning success (tworoom, kappa=2.0)" in stdout.getvalue()
    result = json.loads((out / "result.json").read_text())
    assert result["steps"] == 2 and result["compute"]["precision"] == "auto"
    assert all(math.isfinite(v) for k, v in result["final_metrics"].items() if k.startswith("loss_"))
    model, record = load_world_model(out / "model.pt")
    c = model.config
    assert (c.encoder, c.patch_size, c.image_size, c.encoder_dim, c.encoder_depth, c.latent_dim) == ("vit", 14, 224, 192, 12, 192)
    assert (c.predictor_depth, c.predictor_heads, c.predictor_mlp_dim) == (6, 16, 2048)
    assert record.resolution == 224 and record.kappa == 2.0
    ev = json.loads((out / "eval" / "evaluation.json").read_text())
    assert ev["num_pairs"] == 2 and len(ev["per_pair"]) == 2 and "random" in ev
    assert ev["config"]["planner"]["optim_steps"] == 1 and ev["config"]["planner"]["num_candidates"] == 8
