"""Benchmark: SIGReg / Lambda-Reg fwd+bwd, and one LeWM training step (images/s) per preset, fp32 vs bf16.

Writes benchmarks/results/objectives.json and prints a table. Baselines are measured in the same run,
interleaved: SIGReg for Lambda-Reg's overhead (target ratio <= 1.05); the direct cos/sin of all 17 knots
(the pre-0.2 implementation, ``Quadrature`` without ``spacing``) for the angle-addition recurrence
(target <= 0.5x, same value); LeWM's own complex-exponential formulation; and, per training preset, the
fp32 step for the bf16-autocast step (``aniso_rl.precision``; target >= 2x on CPUs with AMX-BF16). The
CPU model and flags are recorded (benchmarks/machine.py), and each training step's FLOPs (convolutions,
matmuls and their backward) give its achieved GFLOP/s against the matmul peak of the same run. Without bf16
matrix hardware the bf16 steps are left out (``bf16_skipped`` says why; ``--emulated-bf16`` runs them) and
the default output is ``objectives_no_bf16_hardware.json``.

    python benchmarks/bench_objectives.py [--threads 2] [--repeats 30] [--quick] [--emulated-bf16]
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import torch

from aniso_rl.modules import world_model_config
from aniso_rl.objectives import LambdaReg, SIGReg

from machine import bf16_skip_reason, count_flops, machine_record, print_machine
from train_step import time_calls, train_step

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


class _DirectSIGReg(SIGReg):
    """SIGReg with the direct cos / sin of every knot (the pre-0.2 computation): the recurrence's baseline."""

    def statistic(self, z, step=None):
        spacing, self.spacing = self.spacing, None
        try:
            return super().statistic(z, step)
        finally:
            self.spacing = spacing


def bench_regularizers(repeats: int) -> dict:
    n, d, t = 128, 192, 4
    z0 = torch.randn(t, n, d)
    sig, lam, direct = SIGReg(), LambdaReg(d, kappa=2.0), _DirectSIGReg()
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
    fns = {"sigreg": run(sig), "lambdareg": run(lam), "sigreg_direct": run(direct), "lewm_reference": ref}
    res = {k: [] for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            res[k] += time_calls(f, 1, warmup=0 if res[k] else 2)
    med = {k: statistics.median(v) for k, v in res.items()}
    check = float(sig(z0, step=0)), float(direct(z0, step=0)), float(lewm_reference_sigreg(z0, 0))
    return {
        "shape": {"T": t, "N": n, "D": d, "directions": 1024, "knots": 17},
        "median_seconds_fwd_bwd": med,
        "lambdareg_over_sigreg": med["lambdareg"] / med["sigreg"],
        "target_ratio": 1.05,
        "meets_target": med["lambdareg"] / med["sigreg"] <= 1.05,
        "recurrence_over_direct": med["sigreg"] / med["sigreg_direct"],
        "recurrence_target": 0.5,
        "lewm_reference_over_ours": med["lewm_reference"] / med["sigreg"],
        "value_ours_direct_reference": check,
    }


def bench_train_step(name: str, preset: str, batch: int, repeats: int, bf16: bool = True, **overrides) -> dict:
    """One LeWM step (forward, backward, clip, AdamW) in fp32 and under bf16 autocast, interleaved
    (``bf16=False``: fp32 only)."""
    cfg = world_model_config(preset, **overrides)
    step, model = train_step(cfg, batch)

    fns = {"fp32": step(torch.float32), "bf16": step(torch.bfloat16)}
    if not bf16:
        del fns["bf16"]
    flops = count_flops(fns["fp32"])  # the same FLOPs under autocast
    times = {k: [] for k in fns}
    for i in range(repeats):
        for k, f in (fns.items() if i % 2 == 0 else list(fns.items())[::-1]):
            times[k] += time_calls(f, 1, warmup=1 if i == 0 else 0)
    sec = {k: statistics.median(v) for k, v in times.items()}
    return {
        "name": name, "preset": preset, "overrides": overrides, "clips_per_batch": batch,
        "images_per_batch": 4 * batch, "median_seconds_per_step": sec,
        "images_per_second": {k: 4 * batch / v for k, v in sec.items()},
        "bf16_speedup": sec["fp32"] / sec["bf16"] if bf16 else None, "parameters": model.parameter_counts()["total"],
        "flops_per_step": flops, "achieved_gflops": {k: flops / v / 1e9 for k, v in sec.items()},
    }


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--quick", action="store_true", help="fewer repeats, smaller batches (a smoke run)")
    p.add_argument("--emulated-bf16", action="store_true",
                   help="time the bf16 steps even without bf16 matrix hardware (the emulation: very slow)")
    p.add_argument("--out", type=Path, default=None,
                   help="default: results/objectives.json, or objectives_no_bf16_hardware.json without bf16 hardware")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    reps = 5 if args.quick else args.repeats
    q = args.quick
    machine = machine_record(args.threads)
    skipped = bf16_skip_reason(machine, emulated=args.emulated_bf16)
    if skipped:
        print(f"bf16 training steps left out: {skipped}")
    bf16 = skipped is None
    result = {
        "machine": machine,
        "bf16_skipped": skipped,
        "regularizer": bench_regularizers(reps),
        "train_step": [
            bench_train_step("cpu preset (CNN, 64 px)", "cpu", 16 if q else 64, 2 if q else 6, bf16),
            bench_train_step("ViT-Tiny/8 at 64 px", "paper", 4 if q else 32, 2 if q else 4, bf16, image_size=64, patch_size=8),
            bench_train_step("paper preset (ViT-Tiny/14, 224 px)", "paper", 2 if q else 8, 2 if q else 3, bf16),
        ],
    }
    peak = machine["matmul_peak_gflops"]
    for st in result["train_step"]:
        st["fraction_of_matmul_peak"] = {k: v / peak[k] for k, v in st["achieved_gflops"].items()}
    out = args.out or RESULTS / ("objectives.json" if bf16 else "objectives_no_bf16_hardware.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print_machine(result["machine"])
    r = result["regularizer"]
    ms = {k: v * 1e3 for k, v in r["median_seconds_fwd_bwd"].items()}
    print(f"SIGReg fwd+bwd (T=4, N=128, D=192): {ms['sigreg']:.1f} ms (recurrence) vs {ms['sigreg_direct']:.1f} ms "
          f"direct ({r['recurrence_over_direct']:.2f}x, target <= 0.5); Lambda-Reg {ms['lambdareg']:.1f} ms "
          f"(ratio {r['lambdareg_over_sigreg']:.3f}, target <= 1.05); LeWM complex {ms['lewm_reference']:.1f} ms")
    for st in result["train_step"]:
        ips, frac = st["images_per_second"], st["fraction_of_matmul_peak"]
        line = (f"train step {st['name']:<36}: fp32 {ips['fp32']:7.1f} images/s "
                f"({100 * frac['fp32']:.0f} % of the fp32 matmul peak)")
        if bf16:
            line += (f", bf16 {ips['bf16']:7.1f} images/s ({100 * frac['bf16']:.0f} % of the bf16 peak), "
                     f"{st['bf16_speedup']:.2f}x")
        print(line + f"; {st['clips_per_batch']} clips")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
