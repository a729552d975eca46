"""Benchmark: seconds per CEM plan, LatentCEMPlanner vs TorchRL's CEMPlanner over LatentWorldModelEnv.

Same model, same budget, same start / goal latents, measured in the same run: a plan is ``optim_steps``
identical CEM iterations, so one-iteration plans of the two planners are timed alternately and each
plan's time is the sum of its iterations (load changes on a shared machine hit both alike; TorchRL's
per-plan set-up, a TensorDict expand + clone of milliseconds, is then counted once per iteration). Planning only runs the predictor after encoding the start and goal frames, so
the encoder is skipped (random latents). FLOPs of one plan are counted with
``torch.utils.flop_counter`` (matmuls and attention; element-wise ops are not counted) and compared with
a fp32 matmul peak measured in the same run.

Presets: ``paper`` (LeWM: 300 candidates / 30 elites / 30 iterations, horizon 5, history 3, the paper
predictor) and ``cpu`` (the cpu predictor with ``cem_budget("cpu")``). Writes
benchmarks/results/planner.json and prints a table.

    python benchmarks/bench_planner.py [--threads 2] [--presets paper cpu] [--repeats 1] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from torch.utils.flop_counter import FlopCounterMode
from torchrl.modules import CEMPlanner

from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.planners import LatentCEMPlanner, LatentWorldModelEnv, cem_budget

RESULTS = Path(__file__).parent / "results"
TARGET_SPEEDUP = 3.0  # issue 4, section 6: >= 3x TorchRL's CEMPlanner at the paper budget, 2 threads


def matmul_peak_gflops(n: int = 2048, repeats: int = 5) -> float:
    """Best fp32 GEMM throughput (n x n x n) at the current thread count."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return 2 * n**3 / best / 1e9


def _model(preset: str) -> LeWorldModel:
    model = LeWorldModel(world_model_config(preset))
    # AdaLN-zero would leave the predictor an identity in every block: small random weights instead
    # (same FLOPs either way, but realistic activations).
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in model.parameters():
            if p.ndim > 1:
                p.copy_(torch.randn(p.shape, generator=gen) * 0.02)
    return model.eval()


def _flops(fn) -> int:
    with FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


def bench_preset(preset: str, repeats: int, envs: int, quick: bool) -> dict:
    budget = cem_budget(preset)
    if quick:
        budget["optim_steps"] = 2
    model = _model(preset)
    env = LatentWorldModelEnv(model, planning_horizon=budget["planning_horizon"])
    gen = torch.Generator().manual_seed(1)
    z0 = torch.randn(envs, model.latent_dim, generator=gen)
    goal = torch.randn(envs, model.latent_dim, generator=gen)
    start = env.reset(TensorDict({"embedding": z0, ("goal", "embedding"): goal}, [envs]))

    # A plan is optim_steps identical CEM iterations. We time one-iteration plans of the two planners
    # alternately (order swapped every round), optim_steps of them per plan: each plan's time is the sum
    # of its iterations, and load changes on this shared machine hit both planners alike (a first run
    # that timed whole plans back to back saw the load average go from 2.7 to 5.9 in between).
    one = dict(budget, optim_steps=1)
    ours = LatentCEMPlanner(env, **one, seed=0)
    theirs = CEMPlanner(env, **one)

    def run_ours():
        ours.plan(z0, goal)

    def run_theirs():
        with torch.inference_mode():  # equal footing: no autograd graph for the baseline either
            theirs.planning(start.clone())

    flops = {"ours": _flops(run_ours) * budget["optim_steps"], "torchrl": _flops(run_theirs) * budget["optim_steps"]}
    run_ours(), run_theirs()  # warm-up (allocator, MKL / oneDNN kernel selection)
    iters = {"ours": [], "torchrl": []}
    for i in range(budget["optim_steps"] * repeats):
        pair = (("ours", run_ours), ("torchrl", run_theirs))
        for name, fn in pair if i % 2 == 0 else pair[::-1]:
            t0 = time.perf_counter()
            fn()
            iters[name].append(time.perf_counter() - t0)
    k = budget["optim_steps"]
    times = {name: [sum(v[j * k:(j + 1) * k]) for j in range(repeats)] for name, v in iters.items()}
    med = {name: statistics.median(v) for name, v in times.items()}
    med_iter = {name: statistics.median(v) for name, v in iters.items()}
    return {
        "budget": budget,
        "envs": envs,
        "latent_dim": model.latent_dim,
        "history": model.history,
        "predictor_parameters": model.parameter_counts()["predictor"],
        "seconds_per_plan": times,
        "median_seconds_per_plan": med,
        "speedup_vs_torchrl": med["torchrl"] / med["ours"],
        "median_seconds_per_iteration": med_iter,
        "speedup_median_iteration": med_iter["torchrl"] / med_iter["ours"],
        "flops_per_plan": flops,
        "flops_ratio_torchrl_over_ours": flops["torchrl"] / flops["ours"],
        "achieved_gflops": {name: flops[name] / med[name] / 1e9 for name in med},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--presets", nargs="+", default=["paper", "cpu"])
    parser.add_argument("--repeats", type=int, default=None, help="timed plans per planner (paper 1, cpu 3)")
    parser.add_argument("--envs", type=int, default=1, help="environments planned in one batch")
    parser.add_argument("--quick", action="store_true", help="2 CEM iterations only (smoke run)")
    parser.add_argument("--out", type=Path, default=RESULTS / "planner.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    load_start = os.getloadavg()
    peak = matmul_peak_gflops()
    results = {}
    for preset in args.presets:
        repeats = args.repeats or (1 if preset == "paper" else 3)
        results[preset] = bench_preset(preset, repeats, args.envs, args.quick)
    peak_end = matmul_peak_gflops()
    best_peak = max(peak, peak_end)  # the less loaded of the two measurements: do not flatter the ratio
    for r in results.values():
        r["fraction_of_peak"] = {k: v / best_peak for k, v in r["achieved_gflops"].items()}
    report = {
        "machine": {"processor": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
                    "torch": torch.__version__, "threads": args.threads,
                    "load_average_start": load_start, "load_average_end": os.getloadavg()},
        "matmul_peak_gflops": {"start": peak, "end": peak_end, "reference": best_peak,
                               "shape": "2048 x 2048 x 2048 fp32"},
        "quick": args.quick,
        "presets": results,
        "target": {"speedup_paper": TARGET_SPEEDUP,
                   "met": bool(results.get("paper", {}).get("speedup_vs_torchrl", 0.0) >= TARGET_SPEEDUP)},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))

    print(f"threads {args.threads}, matmul peak {peak:.1f} GFLOP/s (end of run {peak_end:.1f}), "
          f"load average {load_start[0]:.2f} -> {os.getloadavg()[0]:.2f}")
    header = f"{'preset':<7} {'budget N/K/iters':<17} {'ours s/plan':>11} {'TorchRL s/plan':>14} {'speedup':>8} " \
             f"{'(median iter)':>13} {'GFLOP ours/TRL':>15} {'GFLOP/s ours/TRL':>17} {'% peak ours':>11}"
    print(header)
    for preset, r in results.items():
        b, med, fl, gf = r["budget"], r["median_seconds_per_plan"], r["flops_per_plan"], r["achieved_gflops"]
        print(f"{preset:<7} {b['num_candidates']}/{b['top_k']}/{b['optim_steps']:<10} {med['ours']:>11.2f} "
              f"{med['torchrl']:>14.2f} {r['speedup_vs_torchrl']:>7.2f}x {r['speedup_median_iteration']:>12.2f}x "
              f"{fl['ours'] / 1e9:>7.0f}/{fl['torchrl'] / 1e9:<7.0f} {gf['ours']:>8.1f}/{gf['torchrl']:<8.1f} "
              f"{100 * r['fraction_of_peak']['ours']:>10.0f}%")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
