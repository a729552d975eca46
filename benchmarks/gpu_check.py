"""GPU check: the device, a paper-preset training step and a paper-budget CEM plan on one CUDA GPU.

Run by ``benchmarks/gpu_check.sh`` (which first runs ``pytest -m cuda tests/cuda``); writes
``benchmarks/results/gpu_<UTC timestamp>.json`` with the device (name, capability, memory, driver), torch and
CUDA versions, the TF32 settings, and:

* ``train``: one training step of the paper preset (ViT-Tiny/14 at 224 px, LeWM's predictor, Lambda-Reg
  kappa 2, AdamW, gradient clipping) at the paper's batch of 128 clips x 4 frames of synthetic frames under
  bf16 autocast (``--precision auto``: bf16 on CUDA), ``--warmup`` untimed steps then ``--steps`` timed ones
  (200), each waited for with ``torch.cuda.synchronize``: seconds per step, images per second and the peak
  memory ``torch.cuda.max_memory_allocated``;
* ``plan``: seconds per CEM plan at the paper budget (300 candidates, 30 elites, 30 iterations, horizon 5)
  with the paper predictor (random weights: the time does not depend on them), one env, ``--plans`` timed
  plans after one warm-up, for the ``fp32`` planner and the ``bf16`` one (bf16 predictor blocks); the
  candidates, elites and costs are fp32 in both (``cost_dtype``).

    bash benchmarks/gpu_check.sh                                   # on a GPU machine: tests, then this
    python benchmarks/gpu_check.py                                 # this part alone (needs CUDA)
    python benchmarks/gpu_check.py --device cpu --steps 2 --quick --out /tmp/gpu.json   # the code path on a CPU

Without a CUDA GPU ``--device cuda`` (the default) exits at once with code 1 and says so. ``--quick`` keeps the
paper architecture but trains on 2 clips and plans 32 candidates / 4 elites / 2 iterations: a smoke run of the
code path (tests/test_benchmarks.py runs it on the CPU), not a measurement.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

from aniso_rl.modules import world_model_config
from aniso_rl.planners import LatentCEMPlanner
from aniso_rl.precision import resolve_precision

from bench_planner import _model as random_weight_model
from machine import cpu_description
from presets import cem_budget, load_preset
from train_step import synchronize, time_calls, train_step

RESULTS = Path(__file__).parent / "results"

# --quick: the same architecture, smoke-run sizes
QUICK_BATCH = 2
QUICK_PLAN = {"num_candidates": 32, "top_k": 4, "optim_steps": 2}


def no_cuda_message() -> str:
    """Why this check cannot run here: torch sees no CUDA GPU."""
    return (f"gpu_check: no CUDA GPU visible to torch (torch.cuda.is_available() is False; torch {torch.__version__}, "
            f"built for CUDA {torch.version.cuda}, CUDA_VISIBLE_DEVICES={os.environ.get('CUDA_VISIBLE_DEVICES')!r}). "
            "This check times the GPU path and needs one; `--device cpu --quick` runs its code path on the CPU.")


def check_device(name: str) -> torch.device:
    """``name`` as a device this machine has; exits with :func:`no_cuda_message` for CUDA without a GPU."""
    device = torch.device(name)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            sys.exit(no_cuda_message())
        if device.index is None:
            device = torch.device("cuda", torch.cuda.current_device())
    elif device.type != "cpu":
        sys.exit(f"gpu_check: --device {name!r}: only cuda or cpu")
    return device


def nvidia_smi() -> str | None:
    """``nvidia-smi``'s name, driver, memory and compute capability of each GPU (None without nvidia-smi)."""
    try:
        run = subprocess.run(["nvidia-smi", "--query-gpu=name,driver_version,memory.total,compute_cap",
                              "--format=csv,noheader"], capture_output=True, text=True, timeout=30, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return run.stdout.strip() if run.returncode == 0 else None


def device_record(device: torch.device) -> dict:
    """The device and software a result was measured with."""
    record = {"type": device.type, "torch": torch.__version__, "cuda": torch.version.cuda,
              "cpu": cpu_description(), "threads": torch.get_num_threads()}
    if device.type == "cuda":
        props = torch.cuda.get_device_properties(device)
        record.update({
            "name": torch.cuda.get_device_name(device), "capability": list(torch.cuda.get_device_capability(device)),
            "total_memory_gib": props.total_memory / 2**30, "multiprocessors": props.multi_processor_count,
            "cudnn": torch.backends.cudnn.version(), "nvidia_smi": nvidia_smi(),
            # torch's defaults: float32 matmuls in fp32, cuDNN convolutions allowed TF32
            "tf32": {"matmul": torch.backends.cuda.matmul.allow_tf32, "cudnn": torch.backends.cudnn.allow_tf32},
        })
    else:
        record["name"] = record["cpu"]["model"]
    return record


def bench_train(device: torch.device, *, batch: int, steps: int, warmup: int, precision: str) -> dict:
    """Seconds per paper-preset training step at ``batch`` clips of 4 synthetic frames, images / s, peak memory."""
    cfg = world_model_config("paper")
    dtype = resolve_precision(precision, device)
    step, model = train_step(cfg, batch, device=device)
    fn = step(dtype)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    t0 = time.perf_counter()
    times = time_calls(fn, steps, warmup=warmup, device=device)
    total = time.perf_counter() - t0
    median = statistics.median(times)
    images = batch * 4
    return {
        "preset": "paper", "image_size": cfg.image_size, "encoder": f"{cfg.encoder} patch {cfg.patch_size}",
        "parameters": sum(p.numel() for p in model.parameters()), "batch_clips": batch, "frames_per_clip": 4,
        "images_per_step": images, "precision": precision, "dtype": str(dtype).removeprefix("torch."),
        "steps": steps, "warmup": warmup, "seconds_per_step": {"median": median, "mean": statistics.fmean(times),
                                                               "min": min(times), "max": max(times)},
        "images_per_second": images / median, "wall_seconds": total,
        "peak_memory_gib": torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else None,
    }


def bench_plan(device: torch.device, *, plans: int, quick: bool) -> dict:
    """Seconds per paper-budget CEM plan (one env), fp32 and bf16 predictor blocks; costs fp32 in both."""
    budget = {k: v for k, v in cem_budget("paper").items() if k != "replan_every"}  # plan() executes nothing
    if quick:
        budget.update(QUICK_PLAN)
    model = random_weight_model("paper").to(device)
    gen = torch.Generator().manual_seed(1)
    z0 = torch.randn(1, model.latent_dim, generator=gen).to(device)
    goal = torch.randn(1, model.latent_dim, generator=gen).to(device)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    out = {"budget": budget, "envs": 1, "plans": plans, "predictor": "paper (random weights)"}
    for name, precision in (("fp32", "fp32"), ("bf16", "bf16")):
        if precision == "bf16" and device.type == "cpu" and resolve_precision("auto", device) != torch.bfloat16:
            out[name] = None  # emulated bf16 on this CPU: hours, and a measure of the emulation
            continue
        planner = LatentCEMPlanner.from_world_model(model, **budget, seed=0, precision=precision)
        _, _, best = planner.plan(z0, goal)  # the warm-up (allocator, kernel selection, the bf16 block copy)
        times = time_calls(lambda planner=planner: planner.plan(z0, goal), plans, warmup=0, device=device)
        out[name] = {"precision": precision, "seconds_per_plan": times, "median_seconds_per_plan": statistics.median(times),
                     "cost_dtype": str(best.dtype).removeprefix("torch."), "best_cost": float(best[0])}
    out["peak_memory_gib"] = torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else None
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda", help="cuda (default), cuda:N, or cpu (the code path only)")
    parser.add_argument("--steps", type=int, default=200, help="timed training steps")
    parser.add_argument("--warmup", type=int, default=10, help="untimed training steps first")
    parser.add_argument("--batch", type=int, default=None, help="clips per step (default: the paper's 128)")
    parser.add_argument("--plans", type=int, default=5, help="timed plans per planner")
    parser.add_argument("--precision", default="auto", help="training precision: auto (bf16 on CUDA), bf16 or fp32")
    parser.add_argument("--quick", action="store_true", help="a smoke run: 2 clips, 32 / 4 / 2 CEM, 1 warm-up step")
    parser.add_argument("--device-only", action="store_true", help="print the device and exit (1 without CUDA)")
    parser.add_argument("--pytest-rc", type=int, default=None, help="exit status of pytest -m cuda (gpu_check.sh)")
    parser.add_argument("--pytest-summary", default=None, help="its summary line (gpu_check.sh)")
    parser.add_argument("--out", type=Path, default=None, help="default: results/gpu_<UTC timestamp>.json")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.warmup < 0 or args.plans < 1:
        parser.error("--steps and --plans must be >= 1, --warmup >= 0")
    device = check_device(args.device)
    info = device_record(device)
    print(f"device: {info['name']}" + (f", capability {info['capability'][0]}.{info['capability'][1]}, "
                                       f"{info['total_memory_gib']:.1f} GiB" if device.type == "cuda" else "")
          + f"; torch {info['torch']}, CUDA {info['cuda']}")
    if args.device_only:
        return {"device": info}
    batch = args.batch or (QUICK_BATCH if args.quick else int(load_preset("paper").train.batch_size))
    warmup = 1 if args.quick else args.warmup
    report = {"device": info, "quick": args.quick, "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
              "pytest_cuda": None if args.pytest_rc is None else {"rc": args.pytest_rc, "summary": args.pytest_summary}}
    report["train"] = bench_train(device, batch=batch, steps=args.steps, warmup=warmup, precision=args.precision)
    tr = report["train"]
    print(f"train: paper preset, {tr['images_per_step']} images/step ({tr['dtype']}): "
          f"{tr['seconds_per_step']['median'] * 1e3:.1f} ms/step, {tr['images_per_second']:.0f} images/s"
          + (f", peak {tr['peak_memory_gib']:.2f} GiB" if tr["peak_memory_gib"] is not None else ""))
    synchronize(device)
    report["plan"] = bench_plan(device, plans=args.plans, quick=args.quick)
    pl = report["plan"]
    b = pl["budget"]
    for name in ("fp32", "bf16"):
        if pl[name] is not None:
            print(f"plan ({name} blocks, {pl[name]['cost_dtype']} costs): {b['num_candidates']} candidates / {b['top_k']} "
                  f"elites / {b['optim_steps']} iterations, horizon {b['planning_horizon']}: "
                  f"{pl[name]['median_seconds_per_plan']:.3f} s/plan")
    out = args.out or RESULTS / f"gpu_{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    print(f"wrote {out}")
    return report


if __name__ == "__main__":
    main()
