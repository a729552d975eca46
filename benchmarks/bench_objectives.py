"""Benchmark: Lambda-Reg vs SIGReg overhead, and one LeWM training step (images/s) per preset.

Writes benchmarks/results/objectives.json and prints a table. Baselines are measured in the same run:
SIGReg for Lambda-Reg's overhead (target ratio <= 1.05), and LeWM's own complex-exponential SIGReg
formulation for our cos/sin one.

    python benchmarks/bench_objectives.py [--threads 2] [--repeats 30] [--quick]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.objectives import LambdaReg, LeWMLoss, SIGReg
from aniso_rl.training import make_optimizer

RESULTS = Path(__file__).parent / "results"


def lewm_reference_sigreg(z: torch.Tensor, step: int, num_proj: int = 1024) -> torch.Tensor:
    """LeWM's formulation (complex exponential, torch.trapz on the windowed error, doubled)."""
    g = torch.Generator().manual_seed(step)
    a = torch.randn(z.shape[-1], num_proj, generator=g)
    a = a / a.norm(p=2, dim=0)
    t = torch.linspace(0, 3, 17)
    phi = torch.exp(-0.5 * t**2)
    x_t = (z @ a).unsqueeze(-1) * t  # [T, N, M, K]
    ecf = torch.exp(1j * x_t).mean(-3)
    err = (ecf - phi).abs().square().mul(phi)
    return (2 * torch.trapz(err, t, dim=-1) * z.shape[-2]).mean()


def _time(fn, repeats: int, warmup: int = 2) -> list[float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return times


def bench_regularizers(repeats: int) -> dict:
    n, d, t = 128, 192, 4
    z0 = torch.randn(t, n, d)
    sig, lam = SIGReg(), LambdaReg(d, kappa=2.0)
    lam.target.alpha.data.uniform_(-0.3, 0.3)

    def run(reg):
        def f():
            z = z0.clone().requires_grad_(True)
            reg(z, step=0).backward()
        return f

    def ref():
        z = z0.clone().requires_grad_(True)
        lewm_reference_sigreg(z, 0).backward()

    # Interleave the measurements so machine noise hits all of them alike.
    res = {"sigreg": [], "lambdareg": [], "lewm_reference": []}
    for _ in range(repeats):
        res["sigreg"] += _time(run(sig), 1, warmup=0 if res["sigreg"] else 2)
        res["lambdareg"] += _time(run(lam), 1, warmup=0 if res["lambdareg"] else 2)
        res["lewm_reference"] += _time(ref, 1, warmup=0 if res["lewm_reference"] else 2)
    med = {k: statistics.median(v) for k, v in res.items()}
    check = float(sig(z0, step=0)), float(lewm_reference_sigreg(z0, 0))
    return {
        "shape": {"T": t, "N": n, "D": d, "directions": 1024, "knots": 17},
        "median_seconds_fwd_bwd": med,
        "lambdareg_over_sigreg": med["lambdareg"] / med["sigreg"],
        "target_ratio": 1.05,
        "meets_target": med["lambdareg"] / med["sigreg"] <= 1.05,
        "lewm_reference_over_ours": med["lewm_reference"] / med["sigreg"],
        "value_ours_vs_reference": check,
    }


def bench_train_step(preset: str, batch: int, repeats: int) -> dict:
    cfg = world_model_config(preset)
    model = LeWorldModel(cfg)
    loss = LeWMLoss(model, LambdaReg(cfg.latent_dim, kappa=2.0))
    opt = make_optimizer(loss.model_parameters(), loss.target_parameters(), clip_modules=(loss,))
    td = TensorDict(
        {"pixels": torch.randn(batch, 4, 3, cfg.image_size, cfg.image_size), "action": torch.randn(batch, 4, cfg.action_dim)},
        [batch, 4],
    )

    def step():
        out = loss(td)
        opt.zero_grad()
        (out["loss_prediction"] + out["loss_lambdareg"]).backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()

    times = _time(step, repeats, warmup=1)
    sec = statistics.median(times)
    return {
        "preset": preset, "clips_per_batch": batch, "images_per_batch": 4 * batch,
        "median_seconds_per_step": sec, "images_per_second": 4 * batch / sec,
        "parameters": model.parameter_counts()["total"],
    }


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--quick", action="store_true", help="fewer repeats, smaller batches (a smoke run)")
    p.add_argument("--out", type=Path, default=RESULTS / "objectives.json")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    reps = 5 if args.quick else args.repeats
    result = {
        "machine": {"threads": args.threads, "torch": torch.__version__, "processor": platform.processor()},
        "regularizer": bench_regularizers(reps),
        "train_step": [
            bench_train_step("cpu", 16 if args.quick else 64, 2 if args.quick else 4),
            bench_train_step("paper", 2 if args.quick else 8, 1 if args.quick else 2),
        ],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    r = result["regularizer"]
    print(f"SIGReg fwd+bwd (T=4, N=128, D=192): {r['median_seconds_fwd_bwd']['sigreg'] * 1e3:.1f} ms; "
          f"Lambda-Reg {r['median_seconds_fwd_bwd']['lambdareg'] * 1e3:.1f} ms; ratio {r['lambdareg_over_sigreg']:.3f} "
          f"(target <= 1.05); LeWM complex formulation {r['median_seconds_fwd_bwd']['lewm_reference'] * 1e3:.1f} ms")
    for s in result["train_step"]:
        print(f"train step {s['preset']:>5}: {s['images_per_second']:.1f} images/s "
              f"({s['clips_per_batch']} clips, {s['median_seconds_per_step']:.2f} s/step)")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
