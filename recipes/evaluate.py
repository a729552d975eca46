"""Evaluate planning of a trained checkpoint with the LeWM protocol (and a random policy on the same pairs).

    python recipes/evaluate.py checkpoint=outputs/.../model.pt data_dir=data/tworoom_64px_2000ep env=tworoom
    python recipes/evaluate.py checkpoint=... data_dir=... env=tworoom planner=mppi planner.temperature=0.5

50 start/goal pairs from held-out episodes (goal = the recorded frame 25 steps later), 50 env steps,
success if the success test held at any step; the planner of the ``planner`` group (default ``cem``; ``icem``,
``mppi``, ``grad``, ``cem_grad``: configs/planner/) on the preset's planning budget. Writes evaluation.json
(success rate + Wilson 95 % interval, per-pair outcomes, seconds per plan, the planner and its options),
episodes.png / .mp4 and rollouts.pt into out_dir.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from aniso_rl.eval import EvaluationConfig, evaluate_checkpoint


def evaluation_config(cfg: DictConfig) -> EvaluationConfig:
    """The preset's protocol and the ``planner`` group's planner; the split is model.pt's unless ``split_seed``
    is given."""
    return EvaluationConfig.from_preset(cfg.preset, cfg.env, planner=cfg.planner, split_seed=cfg.split_seed,
                                        random_baseline=bool(cfg.random_baseline), cost=str(cfg.cost),
                                        cost_gamma=None if cfg.cost_gamma is None else float(cfg.cost_gamma),
                                        cost_metric=str(cfg.cost_metric))


@hydra.main(config_path="configs", config_name="evaluate", version_base=None)
def main(cfg: DictConfig) -> None:
    ev = evaluate_checkpoint(cfg.checkpoint, cfg.data_dir, evaluation_config(cfg), env_name=cfg.env.name,
                             out_dir=cfg.out_dir, device=cfg.device)
    lo, hi = ev["success_ci"]
    print(f"{cfg.env.name}: success {100 * ev['success_rate']:.1f} % [95 % CI {100 * lo:.1f}, {100 * hi:.1f}] "
          f"over {ev['num_pairs']} pairs, {ev['seconds_per_plan']:.2f} s per plan")
    if "random" in ev:
        print(f"random policy on the same pairs: {100 * ev['random']['success_rate']:.1f} %")
    print(f"wrote {cfg.out_dir}/evaluation.json")


if __name__ == "__main__":
    from aniso_rl.eval import check_planner_overrides

    try:  # preset.cem.*: say where it went (hydra alone: "not in struct")
        check_planner_overrides(sys.argv[1:])
    except ValueError as e:
        sys.exit(f"evaluate.py: {e}")
    main()
