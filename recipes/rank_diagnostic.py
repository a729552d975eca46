"""Latent-cost ordering diagnostic: does the latent cost order candidate action sequences like their
physical outcomes? (paper App. "Latent-cost ordering diagnostic", Table "action_ranking").

    python recipes/rank_diagnostic.py env=tworoom baseline=.../kappa1/model.pt \
        treatment=.../kappa2/model.pt data_dir=data/tworoom_64px_2000ep \
        'rollouts=[.../kappa4_seed3072/eval/rollouts.pt]'

Per initial-goal pair (the evaluation pairs): candidates are dataset action windows replayed from the
start state (the recorded continuation and random windows of other episodes) and the executed actions of
stored evaluation rollouts of *other* runs (never of the two compared checkpoints); the outcome scalar is
read at the env's horizon H. Cases with < 8 candidates or a single outcome value are discarded. Pairwise
ordering accuracy under J_enc (encode the reached frame) and J_pred (the planner's predicted terminal
cost), per case, averaged over cases. Writes ranking.json, ranking.md and ranking_scatter.png.
"""

from __future__ import annotations

from pathlib import Path

import aniso_envs  # noqa: F401  (registers the env ids)
import gymnasium as gym
import hydra
import numpy as np
import torch
from omegaconf import DictConfig

from aniso_rl.data import load_dataset
from aniso_rl.envs.factory import resolve_env_id
from aniso_rl.envs.pixels import to_model_pixels
from aniso_rl.eval import (
    DIAGNOSTIC_HORIZONS,
    action_blocks,
    build_cases,
    compare_checkpoints,
    dataset_windows,
    execute_candidate,
    goal_states_for_pairs,
    load_world_model,
    plots,
    sample_eval_pairs,
    tables,
)
from aniso_rl.planners import TerminalGoalCost


@hydra.main(config_path="configs", config_name="rank_diagnostic", version_base=None)
def main(cfg: DictConfig) -> None:
    env_name, horizon = cfg.env.name, DIAGNOSTIC_HORIZONS[cfg.env.name]
    dataset = load_dataset(cfg.data_dir)
    res = int(dataset.meta.get("resolution", cfg.preset.resolution))
    pairs = sample_eval_pairs(dataset, cfg.num_pairs, cfg.env.eval_offset, seed=cfg.preset.eval.seed,
                              split=cfg.preset.eval.split, val_fraction=cfg.preset.train.val_fraction,
                              split_seed=cfg.split_seed)
    goal_states = goal_states_for_pairs(env_name, pairs).numpy()
    stored = [(Path(p).parent.parent.name, torch.load(p, weights_only=True)) for p in cfg.rollouts]
    env = gym.make(resolve_env_id(env_name), resolution=res).unwrapped
    gen = np.random.default_rng(cfg.seed)
    case_inputs = []
    for i in range(len(pairs)):
        start = pairs.start_state[i].numpy().astype(np.float64)
        cands = [execute_candidate(env, start, goal_states[i], w, horizon=horizon, source="dataset")
                 for w in dataset_windows(dataset, horizon, cfg.dataset_candidates, int(pairs.start_rows[i]), gen)]
        for tag, ro in stored:
            if ro["raw_actions"].shape[0] != len(pairs):
                raise ValueError(f"rollouts of {tag} were recorded on {ro['raw_actions'].shape[0]} pairs, not {len(pairs)}")
            cands.append(execute_candidate(env, start, goal_states[i], ro["raw_actions"][i].numpy(),
                                           horizon=horizon, source=f"eval/{tag}"))
        case_inputs.append({"case_id": str(i), "start_pixels": pairs.start_pixels[i].numpy(),
                            "goal_pixels": pairs.goal_pixels[i].numpy(), "candidates": cands})
    env.close()
    compared = {"LeWM": cfg.baseline, "AnisoWM": cfg.treatment}
    tags = {f"eval/{Path(p).parent.name}" for p in compared.values()}
    cases, counts = build_cases(case_inputs, exclude_sources=tags)
    models, transforms = {}, {}
    for name, path in compared.items():
        model, record = load_world_model(path, cfg.device)
        models[name] = model
        mean, std, k = record.action_mean, record.action_std, record.frameskip
        transforms[name] = lambda u, mean=mean, std=std, k=k: action_blocks(u, k, mean, std)
    size = models["LeWM"].image_size
    comparison = compare_checkpoints(
        cases, models, env=env_name, generated_sources=tags, action_transform=transforms,
        preprocess=lambda px: to_model_pixels(torch.as_tensor(np.asarray(px)), size=size),
        planner_cost=TerminalGoalCost(), device=cfg.device, discarded=counts,
    )
    out = Path(cfg.out_dir)
    md = tables.ranking_table([comparison])
    tables.write_markdown(md, out / "ranking.md")
    tables.write_json({"comparison": comparison.to_dict(), "discarded": counts, "horizon": horizon,
                       "config": {"baseline": cfg.baseline, "treatment": cfg.treatment, "rollouts": list(cfg.rollouts)}},
                      out / "ranking.json")
    plots.plot_ranking_scatter([comparison], out / "ranking_scatter.png")
    print(md)
    print(f"cases kept / discarded: {counts}; wrote {out}")


if __name__ == "__main__":
    main()
