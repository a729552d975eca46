"""Evaluate a trained checkpoint: LeWM's planning protocol, a random baseline, JSON + PNG + MP4.

Used by ``recipes/train_lewm.py`` (after training) and ``recipes/evaluate.py`` (any checkpoint).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import torch

from ..data import check_dataset_compatible
from ..data.storage import load_dataset
from ..envs.factory import resolve_env_id, short_env_name
from ..planners import LatentCEMPlanner
from ..training.model_file import load_world_model
from .planning import RandomBlockPolicy, evaluate_planning, rollouts_tensordict, summarize, write_episode_media
from .tables import write_json
from .protocol import sample_eval_pairs

__all__ = ["evaluate_checkpoint", "load_world_model"]

log = logging.getLogger(__name__)


def evaluate_checkpoint(
    model_path: str | Path,
    dataset_path: str | Path,
    *,
    env_name: str,
    out_dir: str | Path,
    num_pairs: int = 50,
    goal_offset: int = 25,
    budget: int = 50,
    seed: int = 0,
    split: str = "val",
    val_fraction: float | None = None,
    split_seed: int | None = None,
    num_envs: int = 2,
    num_candidates: int = 300,
    top_k: int = 30,
    optim_steps: int = 30,
    planning_horizon: int = 5,
    replan_every: int = 5,
    resolution: int | None = None,
    device: str | torch.device = "cpu",
    with_random_baseline: bool = True,
    media_episodes: int = 3,
    parallel: bool = True,
    precision: str = "fp32",
) -> dict[str, Any]:
    """Plan from ``num_pairs`` start/goal pairs of the dataset and report success (and a random policy's).

    Writes ``out_dir/evaluation.json`` (success rate with a Wilson 95 % interval, per-pair outcomes,
    seconds per plan, config), ``episodes.png`` / ``episodes.mp4`` and ``rollouts.pt`` (executed raw
    actions and outcomes, for the latent-cost ordering diagnostic). Returns the JSON dict.
    """
    out_dir = Path(out_dir)
    dataset = load_dataset(dataset_path)
    resolution = int(resolution or dataset.meta.get("resolution", 0))
    check_dataset_compatible(dataset, env_name=resolve_env_id(env_name), resolution=resolution)
    # Refuses a model of another env / resolution, and a split other than the training one on its own
    # dataset (the "held-out" pairs would come from training episodes).
    model, ckpt = load_world_model(model_path, device, env=short_env_name(resolve_env_id(env_name)),
                                   resolution=resolution, dataset_meta=dataset.meta, split_seed=split_seed,
                                   val_fraction=val_fraction)
    data = ckpt["data"]
    split_seed = data["split_seed"] if split_seed is None else split_seed
    val_fraction = data["val_fraction"] if val_fraction is None else val_fraction
    frameskip = int(data["frameskip"])
    mean, std = ckpt["action_mean"], ckpt["action_std"]
    pairs = sample_eval_pairs(dataset, num_pairs, goal_offset, seed=seed, split=split, val_fraction=val_fraction,
                              split_seed=split_seed)
    planner = LatentCEMPlanner.from_world_model(
        model, planning_horizon=planning_horizon, optim_steps=optim_steps, num_candidates=num_candidates,
        top_k=top_k, replan_every=replan_every, seed=seed, precision=precision,
    )
    common = dict(env_name=env_name, resolution=resolution, image_size=model.config.image_size, action_mean=mean,
                  action_std=std, frameskip=frameskip, budget=budget, num_envs=num_envs, parallel=parallel,
                  device=device)
    plans = max(1, budget // (frameskip * replan_every))
    result = evaluate_planning(planner, pairs, primer=planner.make_primer(), plans_per_episode=plans, **common)
    summary = summarize(result, pairs)
    summary["media"] = [str(p) for p in write_episode_media(result, pairs, out_dir, media_episodes)]
    torch.save(rollouts_tensordict(result).to_dict(), out_dir / "rollouts.pt")
    summary["config"] = {
        "model_path": str(model_path), "dataset_path": str(dataset_path), "env": env_name, "num_pairs": num_pairs,
        "goal_offset": goal_offset, "budget": budget, "seed": seed, "split": split, "num_envs": num_envs,
        "cem": {"num_candidates": num_candidates, "top_k": top_k, "optim_steps": optim_steps,
                "planning_horizon": planning_horizon, "replan_every": replan_every, "precision": precision},
        "resolution": resolution, "frameskip": frameskip, "kappa": ckpt.get("kappa"), "split_seed": split_seed,
        "val_fraction": val_fraction,
    }
    if with_random_baseline:
        random_policy = RandomBlockPolicy(seed=seed)  # the block spec: set by the collector from the env
        rnd = evaluate_planning(random_policy, pairs, **common)
        summary["random"] = summarize(rnd, pairs)
        summary["random"].pop("per_pair")
        summary["random"]["per_pair_success"] = [bool(s) for s in rnd["success"]]
    write_json(summary, out_dir / "evaluation.json")
    log.info("success %.1f %% over %d pairs (%s)", 100 * summary["success_rate"], len(pairs), out_dir)
    return summary
