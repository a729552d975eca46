"""The trained-checkpoint setup the evaluation benchmarks share: the model, its data record, held-out pairs."""

from __future__ import annotations

from pathlib import Path

from aniso_rl.data import load_dataset
from aniso_rl.eval import sample_eval_pairs
from aniso_rl.training import load_world_model


def trained_model_and_pairs(checkpoint: Path, data_dir: Path, num_pairs: int, goal_offset: int = 25):
    """``(model, its ModelRecord, EvalPairs)``: LeWM-protocol pairs from the held-out episodes of the
    training split recorded in ``model.pt`` (pair seed 0)."""
    model, record = load_world_model(checkpoint)
    pairs = sample_eval_pairs(load_dataset(data_dir), num_pairs, goal_offset, seed=0, split="val",
                              val_fraction=record.val_fraction, split_seed=record.split_seed)
    return model, record, pairs
