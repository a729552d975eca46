"""The ``model.pt`` schema: a trained world model plus everything needed to plan with it correctly.

``model.pt`` (written by ``recipes/train_lewm.py``, read by evaluation and the diagnostics) holds::

    config, state_dict          LeWorldModel architecture and weights
    action_mean, action_std     [A] raw-action statistics of the training data (the planner's z-scoring)
    data                        what the model was trained on: env (recipe name), env_id, resolution,
                                action_dim (raw), frameskip, history, split_seed, val_fraction,
                                dataset (path) and dataset_fingerprint (env id, seed, episodes, frames)
    kappa, run_config           the regulariser's bound and the whole recipe configuration
    format                      MODEL_FORMAT

:func:`load_world_model` verifies the file (digest, finite parameters) and, when told what it is about
to be used with, refuses a mismatch (``ModelMismatchError`` listing every differing field): a TwoRoom
model evaluated on PushT, a model trained at 64 px fed 32 px frames, or evaluation pairs drawn with a
split seed other than the training one (they would come from training episodes).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from ..modules import LeWorldModel
from .checkpoints import check_finite_state, load_checkpoint, save_checkpoint

__all__ = ["MODEL_FORMAT", "ModelMismatchError", "save_world_model", "load_world_model", "dataset_fingerprint",
           "check_model_matches"]

MODEL_FORMAT = 2


class ModelMismatchError(ValueError):
    """A model file used with an env, dataset or split it was not trained for."""


def dataset_fingerprint(meta: dict[str, Any]) -> dict[str, Any]:
    """What identifies a dataset without reading its rows (from its ``meta.json``)."""
    return {k: meta.get(k) for k in ("env_id", "seed", "num_episodes", "num_frames", "resolution")}


def save_world_model(
    path: str | os.PathLike,
    model: LeWorldModel,
    *,
    action_mean: torch.Tensor,
    action_std: torch.Tensor,
    env: str,
    env_id: str | None,
    resolution: int,
    action_dim: int,
    frameskip: int,
    split_seed: int,
    val_fraction: float,
    dataset: str | os.PathLike | None = None,
    dataset_meta: dict[str, Any] | None = None,
    kappa: float | None = None,
    run_config: dict[str, Any] | None = None,
) -> Path:
    """Atomically write ``model.pt`` (see the module docstring for the schema)."""
    data = {
        "env": str(env), "env_id": env_id, "resolution": int(resolution), "action_dim": int(action_dim),
        "frameskip": int(frameskip), "history": int(model.config.history), "split_seed": int(split_seed),
        "val_fraction": float(val_fraction), "dataset": None if dataset is None else str(dataset),
        "dataset_fingerprint": None if dataset_meta is None else dataset_fingerprint(dataset_meta),
    }
    payload = {
        "format": MODEL_FORMAT, **model.checkpoint(),
        "action_mean": torch.as_tensor(action_mean, dtype=torch.float32).detach().cpu().clone(),
        "action_std": torch.as_tensor(action_std, dtype=torch.float32).detach().cpu().clone(),
        "data": data, "kappa": None if kappa is None else float(kappa), "run_config": run_config or {},
    }
    return save_checkpoint(payload, path)


def check_model_matches(
    ckpt: dict[str, Any],
    *,
    env: str | None = None,
    resolution: int | None = None,
    action_dim: int | None = None,
    frameskip: int | None = None,
    dataset_meta: dict[str, Any] | None = None,
    split_seed: int | None = None,
    val_fraction: float | None = None,
    source: str = "model",
) -> None:
    """Raise :class:`ModelMismatchError` listing every field where ``ckpt`` disagrees with its use.

    ``split_seed`` / ``val_fraction`` are compared only when ``dataset_meta`` is the training dataset
    (same fingerprint): on another dataset every episode is unseen anyway.
    """
    data = ckpt.get("data") or {}
    wanted = {"env": env, "resolution": resolution, "action_dim": action_dim, "frameskip": frameskip}
    problems = [f"{k}: the model was trained with {data.get(k)!r}, used with {v!r}"
                for k, v in wanted.items() if v is not None and data.get(k) != v]
    if dataset_meta is not None:
        if data.get("env_id") and dataset_meta.get("env_id") and data["env_id"] != dataset_meta["env_id"]:
            problems.append(f"env_id: the model was trained on {data['env_id']!r}, the dataset is "
                            f"{dataset_meta['env_id']!r}")
        same_data = data.get("dataset_fingerprint") == dataset_fingerprint(dataset_meta)
        if same_data:
            if split_seed is not None and split_seed != data.get("split_seed"):
                problems.append(f"split_seed: the training split used {data.get('split_seed')!r}, the evaluation "
                                f"{split_seed!r} (its 'held-out' pairs would come from training episodes)")
            if val_fraction is not None and abs(float(val_fraction) - float(data.get("val_fraction", -1))) > 1e-12:
                problems.append(f"val_fraction: the training split used {data.get('val_fraction')!r}, the "
                                f"evaluation {val_fraction!r} (its held-out set would overlap the training episodes)")
    if problems:
        raise ModelMismatchError(f"{source} does not match its use:\n  " + "\n  ".join(problems))


def load_world_model(
    path: str | os.PathLike, device: str | torch.device = "cpu", **expect
) -> tuple[LeWorldModel, dict[str, Any]]:
    """The world model of a ``model.pt`` in eval mode, and the file's dict.

    Verifies the digest and that every parameter is finite; ``expect`` (``env``, ``resolution``,
    ``action_dim``, ``frameskip``, ``dataset_meta``, ``split_seed``, ``val_fraction``) is checked with
    :func:`check_model_matches`.
    """
    ckpt = load_checkpoint(path, map_location=device)
    if "config" not in ckpt or "state_dict" not in ckpt:
        raise ValueError(f"{path} is not a world-model file (no 'config' / 'state_dict')")
    check_finite_state(ckpt["state_dict"], str(path))
    if expect:
        if "data" not in ckpt:
            raise ModelMismatchError(f"{path} was written before model files recorded their env and data "
                                     "(format < 2): retrain, or load it without expectations")
        check_model_matches(ckpt, source=str(path), **expect)
    return LeWorldModel.from_checkpoint(ckpt).to(device).eval(), ckpt
