"""Local cost geometry: latent cost ||z(o) - z_g||^2 vs physical distance around a goal, two checkpoints.

    python recipes/local_cost_geometry.py env=pusht data_dir=data/pusht_64px_2000ep \
        '+checkpoints={LeWM: .../kappa1/model.pt, AnisoWM: .../kappa2/model.pt}'

The goal is an evaluation pair's goal row, at rest (``env.resting_state``); every grid state moves only
the env's movable object (``env.object_xy``, the state slice of its xy: PushT's block, Cube's cube;
``env.with_object_xy``) and keeps everything else; frames are rendered through set_state. The grid's
default half-width is ``env.object_half_width``.
Writes local_cost.png (heatmaps with the lowest-10 % latent-cost region against the physical
neighbourhood circle, Spearman rho in the titles) and local_cost.json.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import hydra
import numpy as np
import torch
from omegaconf import DictConfig

import aniso_envs  # noqa: F401
from aniso_envs.spec import ENV_SPECS, find_env_spec
from aniso_rl.data import load_dataset
from aniso_rl.envs.factory import resolve_env_id
from aniso_rl.envs.pixels import to_model_pixels
from aniso_rl.eval import load_world_model, local_cost_grid, render_via_set_state, sample_eval_pairs
from aniso_rl.eval import plots, tables


def check_movable_object(env, name: str) -> None:
    """Refuse an env without the movable-object API (``object_xy`` / ``with_object_xy`` / ``resting_state``)."""
    if getattr(env, "object_xy", None) is None:
        usable = " or ".join(n for n, spec in ENV_SPECS.items() if spec.local_cost_geometry is not None)
        raise ValueError(f"local cost geometry moves the env's object (its object_xy state slice); "
                         f"{name!r} ({type(env).__name__}) has none: use {usable}")


def invert_y(name: str) -> bool:
    """Whether the heatmaps of ``name`` are drawn with y down (its spec's ``local_cost_geometry`` hook;
    ``False`` for an env without a spec or hook)."""
    spec = find_env_spec(name)
    return bool(spec is not None and spec.local_cost_geometry is not None and spec.local_cost_geometry.invert_y)


@hydra.main(config_path="configs", config_name="local_cost_geometry", version_base=None)
def main(cfg: DictConfig) -> None:
    dataset = load_dataset(cfg.data_dir)
    res = int(dataset.meta.get("resolution", cfg.preset.resolution))
    env = gym.make(resolve_env_id(cfg.env.name), resolution=res).unwrapped
    check_movable_object(env, cfg.env.name)
    pairs = sample_eval_pairs(dataset, max(cfg.pair + 1, 1), cfg.env.eval_offset, seed=cfg.preset.eval.seed,
                              split=cfg.preset.eval.split, val_fraction=cfg.preset.train.val_fraction,
                              split_seed=cfg.split_seed)
    # at rest: the frames show a still configuration, and only the object moves across the grid
    goal = env.resting_state(pairs.goal_full_state[cfg.pair].numpy().astype(np.float64))
    half = float(cfg.half_width or env.object_half_width)
    offsets = np.linspace(-half, half, int(cfg.points))
    grids = {}
    for name, path in cfg.checkpoints.items():
        model, _ = load_world_model(path, cfg.device)
        size = model.image_size
        with torch.inference_mode():
            grids[name] = local_cost_grid(
                model.encode, render_via_set_state(env), goal, goal, env.with_object_xy, offsets,
                center=goal[env.object_xy], preprocess=lambda px, size=size: to_model_pixels(torch.as_tensor(np.asarray(px)), size=size),
                device=cfg.device,
            )
    env.close()
    out = Path(cfg.out_dir)
    plots.plot_local_cost_geometry(grids, out / "local_cost.png", invert_y=invert_y(cfg.env.name))
    summary = {name: {"spearman": g.spearman, "iou": g.iou} for name, g in grids.items()}
    tables.write_json({"env": cfg.env.name, "goal_state": goal, "half_width": half, "grids": summary},
                      out / "local_cost.json")
    for name, s in summary.items():
        print(f"{name}: Spearman rho(latent cost, physical distance) = {s['spearman']:.3f}, "
              f"IoU(lowest 10 %, neighbourhood) = {s['iou']:.3f}")
    print(f"wrote {out}/local_cost.png")


if __name__ == "__main__":
    main()
