"""Benchmark: evaluation throughput (pairs per second) of LeWM's planning protocol vs batch layout.

Today's layout (``num_envs=2`` in a ``ParallelEnv``: two envs step in worker processes and the planner
plans 2 envs per call) is the baseline; the batched layouts run E envs in one ``SerialEnv`` so one
planner call plans E pairs at once (one cached rollout of E x N candidates). The same pairs, the same
trained checkpoint and the same planner seed in every layout, measured in one run; success rates are
reported too (the layout must not change them beyond the planner's per-env noise draw).

    python benchmarks/bench_evaluation.py --checkpoint outputs/.../model.pt --data data/tworoom_64px_2000ep \
        [--env tworoom] [--pairs 50] [--layouts 2p 10s 25s 50s] [--precision fp32] [--threads 2]

A layout may name its own planner precision: ``--layouts 2p:fp32 10s:bf16`` times the former default
(2 parallel envs, fp32) against 10 envs per call with the bf16 planner in the same run. A trailing
``:ref`` runs that layout with the reference kernels (``aniso_rl.modules.onednn.reference_kernels``:
no inference fast path, the computation before any of them): ``2p:fp32:ref`` is the former default
with the former kernels, a baseline that later speed-ups of the fp32 kernels do not move.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from pathlib import Path

import torch

from aniso_rl.eval.planning import evaluate_planning
from aniso_rl.modules.onednn import reference_kernels
from aniso_rl.planners import LatentCEMPlanner
from aniso_rl.precision import PRECISIONS

from machine import machine_record, print_machine
from presets import cem_budget
from trained import trained_model_and_pairs

RESULTS = Path(__file__).parent / "results"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--env", default="tworoom")
    p.add_argument("--pairs", type=int, default=50)
    p.add_argument("--layouts", nargs="+", default=["2p", "10s", "25s", "50s"],
                   help="E followed by p (ParallelEnv) or s (SerialEnv), optionally :fp32 / :bf16 / :auto")
    p.add_argument("--precision", default="fp32")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, default=RESULTS / "evaluation.json")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    machine = machine_record(args.threads)
    model, record, pairs = trained_model_and_pairs(args.checkpoint, args.data, args.pairs)
    budget = cem_budget("cpu")
    rows = {}
    for layout in args.layouts:
        shape, *rest = layout.split(":")
        reference = rest[-1:] == ["ref"]
        rest = rest[:-1] if reference else rest
        precision = rest[0] if rest else args.precision
        if (not shape[:-1].isdigit() or shape[-1] not in "ps" or precision not in PRECISIONS or len(rest) > 1):
            p.error(f"layout {layout!r}: expected E followed by p or s, optionally :{' / :'.join(PRECISIONS)}, "
                    "optionally :ref")
        envs, parallel = int(shape[:-1]), shape[-1] == "p"
        planner = LatentCEMPlanner.from_world_model(model, **budget, seed=0, precision=precision)
        t0 = time.perf_counter()
        with reference_kernels() if reference else contextlib.nullcontext():
            result = evaluate_planning(planner, pairs, primer=planner.make_primer(), env_name=args.env,
                                       resolution=record.resolution, image_size=model.config.image_size,
                                       action_mean=record.action_mean, action_std=record.action_std,
                                       frameskip=record.frameskip, num_envs=envs, parallel=parallel, progress=False)
        seconds = time.perf_counter() - t0
        rows[layout] = {"envs": envs, "parallel": parallel, "precision": precision, "reference_kernels": reference,
                        "seconds": seconds,
                        "pairs_per_second": args.pairs / seconds,
                        "success_rate": float(torch.as_tensor(result["success"], dtype=torch.float64).mean())}
        print(f"{layout:>9}: {seconds:6.1f} s, {args.pairs / seconds:5.2f} pairs/s, success {100 * rows[layout]['success_rate']:.0f} %")
    base = rows[args.layouts[0]]["pairs_per_second"]
    for r in rows.values():
        r["speedup_vs_first"] = r["pairs_per_second"] / base
    report = {"machine": machine, "checkpoint": str(args.checkpoint), "env": args.env, "pairs": args.pairs,
              "cem": budget, "precision": args.precision, "layouts": rows, "target_speedup": 3.0}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print_machine(machine)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
