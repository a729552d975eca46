"""The toy prediction-planning separation (paper Fig. "toy"; issue 5, section 3).

On the 2-D system of :mod:`aniso_rl.theory.toy_system` (isotropic training actions and process noise,
anisotropic stationary covariance Sigma = diag(1.6, 0.4); goals outside the one-step reachable disk):
for each process-noise scale, seed and method (SIGReg; Lambda-Reg at kappa = cond(Sigma) and at a larger
kappa), train an MLP encoder and an action-conditioned MLP predictor with prediction + the real
finite-batch statistic, plan by exhaustive search over a polar grid of the action disk, and record the
held-out conditional-mean prediction error, the normalised physical regret and the pullback metric.

Outputs in out_dir: results.json (one entry per run, written atomically after every run: an interrupted
run resumes where it stopped), summary.json (means and 95 % t intervals over seeds next to the analytic
references), toy_separation.png (two panels as in the paper; panel (b)'s bars are the 95 % t intervals
with 3 seeds or more, else the per-seed min-max range), and a printed table.

Configuration: recipes/configs/toy_separation.yaml (every key is a hydra override, e.g. ``seeds=3``,
``system.action_bound=0.45``, ``train.steps=500``); ``sweep=quick`` (recipes/configs/sweep/quick.yaml) is
the smoke configuration of the tests.

Run:   python recipes/toy_separation.py                  (120 runs, about 15 minutes on one core)
       python recipes/toy_separation.py workers=2        (two processes: about half the wall time)
       python recipes/toy_separation.py sweep=quick out_dir=/tmp/toy
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from aniso_rl.eval.plots import plot_toy_separation
from aniso_rl.files import atomic_write_json, atomic_write_text
from aniso_rl.theory.toy_experiment import ToyTrainConfig, run_toy, t_interval
from aniso_rl.theory.toy_system import ToySystem
from aniso_rl.validation import check_booleans


def make_system(cfg: dict, noise: float) -> ToySystem:
    s = cfg["system"]
    return ToySystem(
        noise_std=float(noise), contraction=tuple(s["contraction"]), innovation_var=s["innovation_var"],
        action_bound=s["action_bound"], goal_distance=s["goal_distance"], goal_angles_deg=tuple(s["goal_angles_deg"]),
    )


def make_methods(cfg: dict, cond: float) -> list[tuple[str, str, float]]:
    """[(label, method, kappa)]: SIGReg first, then Lambda-Reg at each configured kappa."""
    out = [("sigreg", "sigreg", 1.0)]
    for k in cfg["lambdareg_kappas"]:
        kappa = {"cond": cond, "cond^2": cond**2}.get(str(k).replace(" ", ""), None)
        kappa = float(k) if kappa is None else kappa
        out.append((f"lambdareg_k{kappa:g}", "lambdareg", kappa))
    return out


def fingerprint(cfg: dict) -> str:
    keep = {k: cfg[k] for k in ("system", "train")}
    return hashlib.sha256(json.dumps(keep, sort_keys=True).encode()).hexdigest()[:16]


def load_results(path: Path, fp: str, overwrite: bool) -> dict:
    if not path.exists():
        return {"fingerprint": fp, "runs": {}}
    data = json.loads(path.read_text())
    if data.get("fingerprint") != fp:
        if not overwrite:
            raise SystemExit(f"{path} holds results of a different configuration; pass overwrite=true or another out_dir")
        return {"fingerprint": fp, "runs": {}}
    return data


def run_key(label: str, noise: float, seed: int) -> str:
    return f"{label}/noise={noise:g}/seed={seed}"


def summarize(cfg: dict, runs: dict) -> dict:
    cond = make_system(cfg, cfg["noise_scales"][0]).condition_number()
    rows = []
    for label, method, kappa in make_methods(cfg, cond):
        for noise in cfg["noise_scales"]:
            system = make_system(cfg, noise)
            rs = [runs[k] for s in range(cfg["seeds"]) if (k := run_key(label, noise, s)) in runs]
            if not rs:
                continue
            ref_metric = system.target_metric(kappa if method == "lambdareg" else 1.0)
            rows.append({
                "label": label, "method": method, "kappa": kappa, "noise_std": noise, "seeds": len(rs),
                "conditional_mean_error": t_interval([r["conditional_mean_error"] for r in rs]),
                "prediction_mse": t_interval([r["prediction_mse"] for r in rs]),
                "normalized_regret": t_interval([r["normalized_regret"] for r in rs]),
                "reference_regret": system.reference_regret(ref_metric),
                "sigma_inv_reference_regret": system.reference_regret(),
                "metric_distance_to_reference": t_interval([r["metric_vs_reference"]["relative_distance"] for r in rs]),
                "metric_distance_to_sigma_inv": t_interval([r["metric_vs_sigma_inv"]["relative_distance"] for r in rs]),
                "metric_condition": t_interval([r["metric_vs_sigma_inv"]["condition"] for r in rs]),
                "target_condition": t_interval([max(r["target_variances"]) / min(r["target_variances"]) for r in rs]),
                "train_seconds": t_interval([r["train_seconds"] for r in rs]),
            })
    return {"condition_number": cond, "rows": rows}


def format_table(summary: dict) -> str:
    lines = [
        "| method | noise std | cond.-mean pred. error (norm.) | normalised regret | analytic reference | pullback metric vs reference (rel. dist.) | metric cond. | target cond. |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in summary["rows"]:
        e, g, m = r["conditional_mean_error"], r["normalized_regret"], r["metric_distance_to_reference"]
        lines.append(
            f"| {r['label']} | {r['noise_std']:g} | {e['mean']:.2e} ± {e['half_width']:.1e} | {g['mean']:.4f} ± {g['half_width']:.4f} | "
            f"{r['reference_regret']:.4f} | {m['mean']:.3f} ± {m['half_width']:.3f} | {r['metric_condition']['mean']:.2f} | {r['target_condition']['mean']:.2f} |"
        )
    return "\n".join(lines)


def _one_run(job) -> tuple[str, dict]:
    """One (method, noise, seed) run; every run seeds itself, so results do not depend on the worker."""
    cfg, train, label, method, kappa, noise, seed = job
    torch.set_num_threads(1)
    res = run_toy(make_system(cfg, noise), ToyTrainConfig(**train), seed=seed, method=method, kappa=kappa)
    res.pop("config", None)
    return run_key(label, noise, seed), res


@hydra.main(config_path="configs", config_name="toy_separation", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    """Run (or resume) the sweep of recipes/configs/toy_separation.yaml; returns the summary."""
    cfg = OmegaConf.to_container(cfg, resolve=True)
    check_booleans(cfg, ["overwrite"])  # overwrite=no is the string "no": true in Python
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    cfg["train"] = {**vars(ToyTrainConfig(**cfg["train"]))}  # validated, every field spelled out
    out = Path(cfg["out_dir"])
    out.mkdir(parents=True, exist_ok=True)

    # ---- resume: the finished runs of this configuration are kept ----
    results_path = out / "results.json"
    data = load_results(results_path, fingerprint(cfg), cfg["overwrite"])
    cond = make_system(cfg, cfg["noise_scales"][0]).condition_number()
    todo = [(label, method, kappa, noise, seed) for label, method, kappa in make_methods(cfg, cond)
            for noise in cfg["noise_scales"] for seed in range(cfg["seeds"])]
    t0 = time.perf_counter()
    done_before = sum(run_key(l, n, s) in data["runs"] for l, _, _, n, s in todo)
    pending = [(cfg, cfg["train"], *job) for job in todo if run_key(job[0], job[3], job[4]) not in data["runs"]]

    # ---- the sweep: one atomic write of results.json per finished run ----
    if int(cfg["workers"]) > 1 and len(pending) > 1:
        import multiprocessing as mp

        pool = mp.get_context("spawn").Pool(int(cfg["workers"]))
        results = pool.imap_unordered(_one_run, pending)
    else:
        pool, results = None, map(_one_run, pending)
    try:
        for i, (key, res) in enumerate(results):
            data["runs"][key] = res  # only this process writes
            atomic_write_json(results_path, data, indent=1)
            print(f"[{done_before + i + 1}/{len(todo)}] {key}: regret {res['normalized_regret']:.4f}, cond.-mean error "
                  f"{res['conditional_mean_error']:.2e}, {res['train_seconds']:.1f} s", flush=True)
    finally:
        if pool is not None:
            pool.terminate()
    runtime = time.perf_counter() - t0
    if len(todo) > done_before:  # wall time of the sweep, accumulated over interrupted and resumed invocations
        data["wall_seconds"] = data.get("wall_seconds", 0.0) + runtime
        atomic_write_json(results_path, data, indent=1)

    # ---- summary, figure, table ----
    summary = summarize(cfg, data["runs"])
    summary.update(config=cfg, runtime_s=runtime, sweep_wall_seconds=data.get("wall_seconds"),
                   runs_resumed=done_before, runs_total=len(todo))
    atomic_write_json(out / "summary.json", summary, indent=1)
    plot_toy_separation(make_system(cfg, min(cfg["noise_scales"])), summary["rows"], data["runs"],
                        out / "toy_separation.png", noise_scales=cfg["noise_scales"], seeds=cfg["seeds"])
    table = format_table(summary)
    atomic_write_text(out / "summary.md", table + "\n")
    print(table)
    print(f"{len(todo) - done_before} runs in {runtime:.1f} s ({done_before} resumed); wrote {out}/results.json, summary.json, toy_separation.png")
    return summary


if __name__ == "__main__":
    main()
