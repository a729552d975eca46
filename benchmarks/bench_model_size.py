"""Benchmark: what a larger world model costs per training step at the cpu preset (the model-size lever).

PushT, Reacher and Cube plan far below the paper at the cpu preset, and a larger model is the lever the
comparison has not tried (docs/reproduction.md). Before spending a run on it, this measures its price:
one LeWM training step (forward, backward, clip, AdamW; ``benchmarks/train_step.py``) of the cpu preset's
width-16 CNN (the baseline, measured in the same run, interleaved round-robin with the variants) and of
each larger variant, at the preset's batch (64 clips of 4 frames, 64 px, PushT's 10-D action blocks), in
the precision ``auto`` resolves to here (bf16 with bf16 matrix hardware, else fp32). The projected
training minutes are the step time x the steps (8,000: PushT's and Cube's tuned setting), data loading
excluded, against the comparison's 45-minute budget for a whole run.

    python benchmarks/bench_model_size.py [--threads 2] [--repeats 5] [--steps 8000] [--quick]

Writes benchmarks/results/model_size.json (with the CPU model and flags, benchmarks/machine.py).
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import torch

from aniso_rl.modules import world_model_config
from aniso_rl.precision import resolve_precision

from machine import machine_record, print_machine
from train_step import time_calls, train_step

RESULTS = Path(__file__).parent / "results"

# name -> WorldModelConfig overrides of the cpu preset (recipes/configs/preset/cpu.yaml `model:`)
VARIANTS: dict[str, dict] = {
    "cpu preset: CNN width 16": {},
    "CNN width 32": {"cnn_width": 32},
    "predictor 6 blocks": {"predictor_depth": 6},
    "ViT/8 at 64 px, 4 layers": {"encoder": "vit", "patch_size": 8, "encoder_depth": 4},
    "ViT-Tiny/8 at 64 px (12 layers)": {"encoder": "vit", "patch_size": 8},
}
BASELINE = "cpu preset: CNN width 16"


def bench(batch: int, repeats: int, steps: int, variants: dict[str, dict]) -> dict:
    dtype = resolve_precision("auto", "cpu")
    fns, params = {}, {}
    for name, overrides in variants.items():
        step, model = train_step(world_model_config("cpu", **overrides), batch)
        fns[name], params[name] = step(dtype), model.parameter_counts()
    times = {name: time_calls(f, 0, warmup=1) for name, f in fns.items()}  # one untimed call each
    order = list(fns)
    for i in range(repeats):  # round-robin, rotated each round: drift in the machine's speed is shared
        for name in order[i % len(order):] + order[: i % len(order)]:
            times[name] += time_calls(fns[name], 1, warmup=0)
    sec = {name: statistics.median(t) for name, t in times.items()}
    rows = [{"name": name, "overrides": variants[name], "parameters": params[name],
             "seconds_per_step": times[name], "median_seconds_per_step": sec[name],
             "cost_vs_baseline": sec[name] / sec[BASELINE],
             "projected_training_minutes": sec[name] * steps / 60} for name in variants]
    return {"precision": "auto", "dtype": str(dtype).removeprefix("torch."), "clips_per_batch": batch,
            "frames_per_clip": 4, "image_size": 64, "steps": steps, "baseline": BASELINE, "variants": rows}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--steps", type=int, default=8000, help="training steps the projected minutes assume")
    p.add_argument("--quick", action="store_true", help="batch 4, 1 repeat (a smoke run)")
    p.add_argument("--out", type=Path, default=RESULTS / "model_size.json")
    args = p.parse_args()
    if args.repeats < 1 or args.steps < 1:
        p.error("--repeats and --steps must be positive")
    torch.set_num_threads(args.threads)
    result = {"machine": machine_record(args.threads)}
    result.update(bench(4 if args.quick else 64, 1 if args.quick else args.repeats, args.steps, VARIANTS))
    result["machine_end"] = machine_record(args.threads)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=2))
    tmp.replace(args.out)
    print_machine(result["machine"])
    print(f"{result['clips_per_batch']} clips x 4 frames at 64 px, {result['dtype']}:")
    for r in result["variants"]:
        print(f"  {r['name']:<34} {r['parameters']['total'] / 1e6:5.2f} M params  {r['median_seconds_per_step']:6.3f} s/step "
              f"({r['cost_vs_baseline']:4.2f}x)  {result['steps']} steps ~ {r['projected_training_minutes']:6.1f} min")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
