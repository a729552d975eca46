"""Benchmark: seconds per CEM plan: ours in bf16 and fp32, the pre-0.2 kernels, TorchRL's CEMPlanner.

Same model, same budget, same start / goal latents, measured in the same run: a plan is ``optim_steps``
identical CEM iterations, so one-iteration plans of the four variants are timed round-robin and each
plan's time is the sum of its iterations (load changes on a shared machine hit all alike).
``reference_fp32`` is our planner with the training kernels (SDPA attention, separate GELU): the
baseline the speed-ups are stated against. Planning only runs the predictor after encoding the start
and goal frames, so the encoder is skipped (random latents). FLOPs of one plan are counted with
``torch.utils.flop_counter`` (matmuls and attention) and compared with the fp32 and bf16 matmul peaks
measured in the same run; the CPU model and flags are recorded (benchmarks/machine.py).

Without bf16 matrix hardware (``benchmarks/machine.py``: no AMX / AVX512-BF16, no CUDA) the bf16 planner is
left out, with the reason in ``bf16_skipped``, and the default output is ``planner_no_bf16_hardware.json``
(``--emulated-bf16`` times it anyway). The fp32 rows then give the achieved fraction of the fp32 peak.

Presets: ``paper`` (LeWM: 300 candidates / 30 elites / 30 iterations, horizon 5, history 3, the paper
predictor) and ``cpu`` (the cpu predictor with the ``cem:`` budget of recipes/configs/preset/cpu.yaml). Writes
benchmarks/results/planner.json and prints a table.

    python benchmarks/bench_planner.py [--threads 2] [--presets paper cpu] [--repeats 1] [--quick]

``--compare NAME:OPTION=VALUE,...`` (repeatable) also times other planners of ``aniso_rl.planners.PLANNERS``
against our fp32 CEM at each preset's budget (the listed options on top of it, e.g. ``cem:optim_steps=6`` or
``icem:optim_steps=3``): whole plans, alternated with the CEM's plans (order swapped every round), the ratio of
median seconds per plan and the FLOPs of each (``compare`` in the JSON). ``--baseline NAME:OPTION=VALUE,...``
sets the plan the ratios are to (default ``cem``: the preset's CEM budget; ``cem:optim_steps=30`` the tuned
CEM of PushT, Reacher and Cube at the cpu preset). ``--envs E`` plans E environments per call, as the
evaluation does (the cpu preset's ``eval.num_envs`` is 10): seconds are per call, so per plan of all E envs.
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
from torchrl.modules import CEMPlanner

from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.modules.predictors import reference_kernels
from aniso_rl.envs import LatentWorldModelEnv
from aniso_rl.planners import LatentCEMPlanner

from machine import bf16_skip_reason, count_flops, machine_record, print_machine
from presets import cem_budget

RESULTS = Path(__file__).parent / "results"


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


def bench_preset(preset: str, repeats: int, envs: int, quick: bool, bf16: bool = True) -> dict:
    """Seconds per plan of each variant at ``preset``'s budget; ``bf16=False`` leaves out the bf16 planner
    (and its ranking agreement): on a CPU without bf16 hardware it would time the emulation."""
    # plan() only: no block is executed, so replan_every plays no part (and TorchRL's CEMPlanner has none)
    budget = {k: v for k, v in cem_budget(preset).items() if k != "replan_every"}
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
    fp32 = LatentCEMPlanner(env, **one, seed=0)
    bf16_planner = LatentCEMPlanner(env, **one, seed=0, precision="bf16")
    theirs = CEMPlanner(env, **one)

    def run_reference():  # the pre-0.2 computation: SDPA and separate GELU kernels, fp32
        with reference_kernels():
            fp32.plan(z0, goal)

    def run_theirs():
        with torch.inference_mode():  # equal footing: no autograd graph for the baseline either
            theirs.planning(start.clone())

    runs = {"reference_fp32": run_reference, "ours_fp32": lambda: fp32.plan(z0, goal),
            "ours_bf16": lambda: bf16_planner.plan(z0, goal), "torchrl": run_theirs}
    if not bf16:
        del runs["ours_bf16"]
    flops = {name: count_flops(fn) * budget["optim_steps"] for name, fn in runs.items()}
    for fn in runs.values():  # warm-up (allocator, oneDNN kernel selection, the bf16 weight copy)
        fn()
    iters = {name: [] for name in runs}
    order = list(runs.items())
    for i in range(budget["optim_steps"] * repeats):
        for name, fn in order if i % 2 == 0 else order[::-1]:
            t0 = time.perf_counter()
            fn()
            iters[name].append(time.perf_counter() - t0)
    k = budget["optim_steps"]
    times = {name: [sum(v[j * k:(j + 1) * k]) for j in range(repeats)] for name, v in iters.items()}
    med = {name: statistics.median(v) for name, v in times.items()}
    # Ranking agreement of the bf16 costs with fp32 costs on the same candidates (the elite choice).
    agreement = ranking_agreement(model, z0, goal, budget, top_k=budget["top_k"]) if bf16 else None
    return {
        "budget": budget,
        "envs": envs,
        "latent_dim": model.latent_dim,
        "history": model.history,
        "predictor_parameters": model.parameter_counts()["predictor"],
        "seconds_per_plan": times,
        "median_seconds_per_plan": med,
        "speedup_vs_reference_fp32": {name: med["reference_fp32"] / v for name, v in med.items()},
        "speedup_vs_torchrl": med["torchrl"] / med["ours_fp32"],
        "flops_per_plan": flops,
        "achieved_gflops": {name: flops[name] / med[name] / 1e9 for name in med},
        "bf16_ranking_vs_fp32_random_weights": agreement,
    }


def parse_planner(text: str) -> tuple[str, dict]:
    """``"icem:optim_steps=3,noise_beta=2.5"`` -> ``("icem", {"optim_steps": 3, "noise_beta": 2.5})`` (values as YAML)."""
    import yaml

    name, _, rest = text.partition(":")
    options = {}
    for item in filter(None, rest.split(",")):
        key, eq, value = item.partition("=")
        if not eq or not key:
            raise ValueError(f"--compare {text!r}: options are key=value pairs separated by commas")
        options[key.strip()] = yaml.safe_load(value)
    return name.strip(), options


def bench_against_cem(preset: str, planners: list[tuple[str, dict]], repeats: int, envs: int, quick: bool,
                      baseline: tuple[str, dict] = ("cem", {})) -> dict:
    """Seconds and FLOPs per plan of each planner in ``planners`` and of ``baseline`` (each: its options on top of
    ``preset``'s CEM budget; default the fp32 CEM at that budget), whole plans alternated in the same run, all in
    fp32; ratios to the baseline's median (``ratio_to_cem``, ``flops_ratio_to_cem``; ``baseline``: its label)."""
    from aniso_rl.planners import PlannerConfig, planner_options

    budget = cem_budget(preset)
    if quick:
        budget["optim_steps"] = 2
    model = _model(preset)
    gen = torch.Generator().manual_seed(1)
    z0 = torch.randn(envs, model.latent_dim, generator=gen)
    goal = torch.randn(envs, model.latent_dim, generator=gen)

    def label_of(name: str, options: dict) -> str:
        return name if not options else f"{name}:" + ",".join(f"{k}={v}" for k, v in options.items())

    configs = {}
    for name, options in [baseline, *planners]:
        known = planner_options(name)
        label = label_of(name, options)
        while label in configs:  # a second copy of a plan (the timing noise between equal plans)
            label += "'"
        configs[label] = PlannerConfig(name, {**{k: v for k, v in budget.items() if k in known},
                                                                **options})
    base = label_of(*baseline)
    built = {label: c.build(model, seed=0) for label, c in configs.items()}
    runs = {label: (lambda p=p: p.plan(z0, goal)) for label, p in built.items()}
    flops = {label: count_flops(fn) for label, fn in runs.items()}
    for fn in runs.values():  # warm-up
        fn()
    times = {label: [] for label in runs}
    order = list(runs.items())
    for i in range(repeats):
        for label, fn in order if i % 2 == 0 else order[::-1]:
            t0 = time.perf_counter()
            fn()
            times[label].append(time.perf_counter() - t0)
    med = {label: statistics.median(v) for label, v in times.items()}
    return {"budget": budget, "envs": envs, "baseline": base,
            "planners": {label: c.as_dict() for label, c in configs.items()},
            "seconds_per_plan": times, "median_seconds_per_plan": med,
            "ratio_to_cem": {label: med[label] / med[base] for label in med},
            "flops_per_plan": flops, "flops_ratio_to_cem": {label: flops[label] / flops[base] for label in flops}}


def ranking_agreement(model, z0, goal, budget, top_k: int) -> dict:
    """Spearman rho and top-k overlap of bf16 vs fp32 terminal costs of the same candidates (random weights:
    the hardest case, costs nearly equal; trained checkpoints: docs/performance.md)."""
    from aniso_rl.eval import spearman_rho

    gen = torch.Generator().manual_seed(2)
    cand = torch.randn(1, budget["num_candidates"], budget["planning_horizon"], model.config.action_dim, generator=gen)
    with torch.inference_mode():
        c32 = (model.rollout(z0[:1, None], cand)[:, :, -1] - goal[:1, None]).square().sum(-1)[0]
        c16 = (model.rollout(z0[:1, None], cand, compute_dtype=torch.bfloat16)[:, :, -1]
               - goal[:1, None]).square().sum(-1)[0]
    top32, top16 = set(c32.topk(top_k, largest=False).indices.tolist()), set(c16.topk(top_k, largest=False).indices.tolist())
    return {"spearman": float(spearman_rho(c32.double().numpy(), c16.double().numpy())), "top_k_overlap": len(top32 & top16),
            "top_k": top_k, "cost_spread_relative": float((c32.max() - c32.min()) / c32.mean())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--presets", nargs="+", default=["paper", "cpu"])
    parser.add_argument("--repeats", type=int, default=None, help="timed plans per planner (paper 1, cpu 3)")
    parser.add_argument("--envs", type=int, default=1, help="environments planned in one batch")
    parser.add_argument("--quick", action="store_true", help="2 CEM iterations only (smoke run)")
    parser.add_argument("--emulated-bf16", action="store_true",
                        help="time the bf16 planner even without bf16 matrix hardware (hours: the emulation)")
    parser.add_argument("--compare", action="append", default=[], metavar="NAME:OPTION=VALUE,...",
                        help="also time this planner against our fp32 CEM (whole plans, same run); repeatable")
    parser.add_argument("--baseline", default="cem", metavar="NAME:OPTION=VALUE,...",
                        help="the plan --compare's ratios are to (default: the preset's CEM budget)")
    parser.add_argument("--compare-only", action="store_true", help="only the --compare timings (not the kernels')")
    parser.add_argument("--out", type=Path, default=None,
                        help="default: results/planner.json, or planner_no_bf16_hardware.json without bf16 hardware")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    machine = machine_record(args.threads)
    skipped = bf16_skip_reason(machine, emulated=args.emulated_bf16)
    if skipped:
        print(f"bf16 planner left out: {skipped}")
    out = args.out or RESULTS / ("planner.json" if skipped is None else "planner_no_bf16_hardware.json")
    compare = [parse_planner(t) for t in args.compare]
    if args.compare_only and not compare:
        parser.error("--compare-only needs at least one --compare")
    results, compared = {}, {}
    for preset in args.presets:
        repeats = args.repeats or (1 if preset == "paper" else 3)
        if not args.compare_only:
            results[preset] = bench_preset(preset, repeats, args.envs, args.quick, bf16=skipped is None)
        if compare:
            compared[preset] = bench_against_cem(preset, compare, max(3, repeats), args.envs, args.quick,
                                                 baseline=parse_planner(args.baseline))
    machine_end = machine_record(args.threads)
    # the less loaded of the two peak measurements: do not flatter the fractions
    peak = {k: max(machine["matmul_peak_gflops"][k], machine_end["matmul_peak_gflops"][k]) for k in ("fp32", "bf16")}
    for r in results.values():
        gf = r["achieved_gflops"]
        r["fraction_of_matmul_peak"] = {"ours_fp32_of_fp32": gf["ours_fp32"] / peak["fp32"],
                                        "reference_fp32_of_fp32": gf["reference_fp32"] / peak["fp32"]}
        if "ours_bf16" in gf:
            r["fraction_of_matmul_peak"]["ours_bf16_of_bf16"] = gf["ours_bf16"] / peak["bf16"]
    report = {"machine": machine, "machine_end": machine_end, "matmul_peak_gflops": peak, "quick": args.quick,
              "bf16_skipped": skipped,
              "presets": results, "compare": compared,
              "target": {"bf16_speedup_vs_reference_paper": 5.0, "fraction_of_bf16_peak": 0.35}}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))

    print_machine(machine)
    for preset, c in compared.items():
        for label, ratio in c["ratio_to_cem"].items():
            print(f"{preset:<7} {label:<40} {c['median_seconds_per_plan'][label]:>9.3f} s/plan  {ratio:>6.3f}x of {c['baseline']} "
                  f"({c['flops_ratio_to_cem'][label]:.3f}x its FLOPs)")
    if not results:
        print(f"wrote {out}")
        return
    print(f"{'preset':<7} {'budget':<11} " + " ".join(f"{n + ' s/plan':>21}" for n in results[args.presets[0]]["median_seconds_per_plan"])
          + (f" {'bf16 speedup':>12} {'% bf16 peak':>11} {'rank rho/top-k':>15}" if skipped is None
             else f" {'% fp32 peak':>11}"))
    for preset, r in results.items():
        b, med = r["budget"], r["median_seconds_per_plan"]
        ag, frac = r["bf16_ranking_vs_fp32_random_weights"], r["fraction_of_matmul_peak"]
        line = f"{preset:<7} {b['num_candidates']}/{b['top_k']}/{b['optim_steps']:<5} " + " ".join(f"{v:>21.2f}" for v in med.values())
        if ag is None:
            line += f" {100 * frac['ours_fp32_of_fp32']:>10.0f}%"
        else:
            line += (f" {r['speedup_vs_reference_fp32']['ours_bf16']:>11.2f}x {100 * frac['ours_bf16_of_bf16']:>10.0f}%"
                     f" {ag['spearman']:>7.3f}/{ag['top_k_overlap']}")
        print(line)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
