"""Does bf16 planning plan as well as fp32 on a trained checkpoint? Ranking agreement and success.

1. Ranking: for ``--rank-pairs`` held-out start / goal pairs, the terminal latent costs of the same 300
   random candidate plans (CEM's first iteration: N(0, 1) in normalised action space) from the fp32
   rollout and from the bf16 rollout (``LatentCEMPlanner(precision="bf16")``'s computation): Spearman
   rho and the overlap of the 30 elites, per pair.
2. Success: LeWM's protocol on the same ``--pairs`` held-out pairs with the planner in fp32 and in bf16
   (same seed), success with Wilson 95 % intervals and the discordant pairs (exact McNemar p).

    python benchmarks/bench_precision_quality.py --checkpoint outputs/.../model.pt --data data/... \
        [--env tworoom] [--pairs 100] [--envs 50]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from scipy.stats import binomtest

from aniso_rl.envs.pixels import to_model_pixels
from aniso_rl.eval import wilson_interval
from aniso_rl.eval import spearman_rho
from aniso_rl.eval.planning import evaluate_planning
from aniso_rl.planners import LatentCEMPlanner

from machine import machine_record, print_machine
from presets import cem_budget
from trained import trained_model_and_pairs

RESULTS = Path(__file__).parent / "results"


def ranking(model, pairs, count: int, num_candidates: int, top_k: int, horizon: int) -> dict:
    gen = torch.Generator().manual_seed(0)
    rhos, overlaps, spreads = [], [], []
    with torch.inference_mode():
        z0 = model.encode(to_model_pixels(pairs.start_pixels[:count], size=model.config.image_size))
        zg = model.encode(to_model_pixels(pairs.goal_pixels[:count], size=model.config.image_size))
        for i in range(count):
            cand = torch.randn(1, num_candidates, horizon, model.config.action_dim, generator=gen)
            costs = {}
            for name, dtype in (("fp32", None), ("bf16", torch.bfloat16)):
                kw = {} if dtype is None else {"compute_dtype": dtype}
                pred = model.rollout(z0[i:i + 1, None], cand, **kw)[0, :, -1]  # [N, D]
                costs[name] = (pred - zg[i]).square().sum(-1).double()
            c32, c16 = costs["fp32"], costs["bf16"]
            rhos.append(spearman_rho(c32.numpy(), c16.numpy()))
            e32 = set(c32.topk(top_k, largest=False).indices.tolist())
            e16 = set(c16.topk(top_k, largest=False).indices.tolist())
            overlaps.append(len(e32 & e16))
            spreads.append(float((c32.max() - c32.min()) / c32.mean()))
    return {"pairs": count, "spearman_median": float(np.median(rhos)), "spearman_min": float(np.min(rhos)),
            "top_k": top_k, "elite_overlap_median": float(np.median(overlaps)), "elite_overlap_min": int(np.min(overlaps)),
            "cost_spread_relative_median": float(np.median(spreads))}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--env", default="tworoom")
    p.add_argument("--pairs", type=int, default=100)
    p.add_argument("--rank-pairs", type=int, default=20)
    p.add_argument("--envs", type=int, default=50, help="envs planned in one batch (SerialEnv)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, default=RESULTS / "precision_quality.json")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    machine = machine_record(args.threads)
    model, record, pairs = trained_model_and_pairs(args.checkpoint, args.data, args.pairs)
    budget = cem_budget("cpu")
    rank = ranking(model, pairs, min(args.rank_pairs, args.pairs), budget["num_candidates"], budget["top_k"],
                   budget["planning_horizon"])
    print(f"ranking bf16 vs fp32 over {rank['pairs']} pairs: Spearman median {rank['spearman_median']:.4f} "
          f"(min {rank['spearman_min']:.4f}), elite overlap median {rank['elite_overlap_median']:.0f}/{budget['top_k']} "
          f"(min {rank['elite_overlap_min']}), relative cost spread {rank['cost_spread_relative_median']:.3f}")
    success, seconds = {}, {}
    for precision in ("fp32", "bf16"):
        planner = LatentCEMPlanner.from_world_model(model, **budget, seed=0, precision=precision)
        t0 = time.perf_counter()
        res = evaluate_planning(planner, pairs, primer=planner.make_primer(), env_name=args.env,
                                resolution=record.resolution, image_size=model.config.image_size,
                                action_mean=record.action_mean, action_std=record.action_std,
                                frameskip=record.frameskip, num_envs=args.envs, parallel=False, progress=False)
        seconds[precision] = time.perf_counter() - t0
        success[precision] = [bool(s) for s in res["success"]]
        k = sum(success[precision])
        lo, hi = wilson_interval(k, args.pairs)
        print(f"{precision}: success {100 * k / args.pairs:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] in {seconds[precision]:.0f} s")
    only32 = sum(a and not b for a, b in zip(success["fp32"], success["bf16"]))
    only16 = sum(b and not a for a, b in zip(success["fp32"], success["bf16"]))
    p_mcnemar = binomtest(only32, only32 + only16, 0.5).pvalue if only32 + only16 else 1.0
    print(f"discordant pairs: fp32 only {only32}, bf16 only {only16}, exact McNemar p = {p_mcnemar:.3f}")
    report = {"machine": machine, "checkpoint": str(args.checkpoint), "env": args.env, "cem": budget,
              "ranking": rank,
              "success": {k: {"rate": sum(v) / len(v), "ci95": list(wilson_interval(sum(v), len(v))),
                              "seconds": seconds[k]} for k, v in success.items()},
              "discordant": {"fp32_only": only32, "bf16_only": only16, "mcnemar_p": p_mcnemar}}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print_machine(machine)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
