"""The toy prediction-planning separation (paper Fig. "toy"; issue 5, section 3).

On the 2-D system of :mod:`aniso_rl.theory.toy_system` (isotropic training actions and process noise,
anisotropic stationary covariance Sigma = diag(1.6, 0.4); goals outside the one-step reachable disk):
for each process-noise scale, seed and method (SIGReg; Lambda-Reg at kappa = cond(Sigma) and at a larger
kappa), train an MLP encoder and an action-conditioned MLP predictor with prediction + the real
finite-batch statistic, plan by exhaustive search over a polar grid of the action disk, and record the
held-out conditional-mean prediction error, the normalised physical regret and the pullback metric.

Outputs in out_dir: results.json (one entry per run, written atomically after every run: an interrupted
run resumes where it stopped), summary.json (means and 95 % t intervals over seeds next to the analytic
references), toy_separation.png (two panels as in the paper), and a printed table.

Run:   python recipes/toy_separation.py                  (120 runs, about 15 minutes on one core)
       python recipes/toy_separation.py workers=2        (two processes: about half the wall time)
       python recipes/toy_separation.py quick=true out_dir=/tmp/toy
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path

import torch

from aniso_rl.theory.toy_experiment import ToyTrainConfig, run_toy, t_interval
from aniso_rl.theory.toy_system import ToySystem

DEFAULTS = {
    "out_dir": "outputs/toy_separation",
    "quick": False,
    "overwrite": False,
    "workers": 1,
    "noise_scales": [0.3, 0.1, 0.03, 0.01],
    "seeds": 10,
    "lambdareg_kappas": ["cond", "cond^2"],
    "system": {
        "contraction": [math.sqrt(3.0) / 2.0, 0.0],
        "innovation_var": 0.4,
        "action_bound": 0.5,
        "goal_distance": 1.0,
        "goal_angles_deg": [45.0, 135.0, 225.0, 315.0],
    },
    "train": {},  # ToyTrainConfig defaults
}
QUICK = {  # the smoke configuration (tests): ~20 s on one core
    "noise_scales": [0.3, 0.03],
    "seeds": 2,
    "lambdareg_kappas": ["cond"],
    "train": {"steps": 200, "num_train": 2048, "num_heldout": 512, "hidden": 32, "num_noise_samples": 16,
              "grid_radii": 10, "grid_angles": 180},
}


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in (over or {}).items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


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


def atomic_write_json(path: Path, payload) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=1))
    os.replace(tmp, path)  # atomic on POSIX: a crash leaves either the old or the new file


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


def plot(cfg: dict, summary: dict, runs: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    noise0 = min(cfg["noise_scales"])
    system = make_system(cfg, noise0)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.6))
    # (a) the reachable disk, one goal, the task and the latent choices, and the metric level sets
    ub = system.action_bound
    ax.add_patch(Circle((0, 0), ub, fill=True, alpha=0.12, color="tab:gray", label="reachable set"))
    goal = system.goals()[0]
    task = system.task_choice()[0]
    ref = system.metric_choice(torch.linalg.inv(system.stationary_covariance()))[0]
    ax.plot(*goal.tolist(), "k*", ms=12, label="goal")
    theta = torch.linspace(0, 2 * math.pi, 400, dtype=torch.float64)
    circ = torch.stack([theta.cos(), theta.sin()])

    def level_set(metric, through):
        # {x : (x - y)^T M (x - y) = (p - y)^T M (p - y)}: the metric's level set through the chosen point
        d = through - goal
        level = float(d @ metric @ d)
        evals, evecs = torch.linalg.eigh(metric)
        pts = evecs @ (circ / evals.sqrt()[:, None]) * math.sqrt(level)
        return (pts + goal[:, None]).numpy()

    eye = torch.eye(2, dtype=torch.float64)
    ax.plot(*level_set(eye, task), color="tab:green", lw=1.2, label="Euclidean task cost")
    ax.plot(*level_set(torch.linalg.inv(system.stationary_covariance()), ref), "--", color="tab:red", lw=1.2, label=r"$\Sigma^{-1}$ reference cost")
    ax.plot(*task.tolist(), "o", color="tab:green", ms=8, label="task optimum")
    ax.plot(*ref.tolist(), "s", color="tab:red", ms=8, mfc="none", label=r"$\Sigma^{-1}$ optimum")
    sig = [r for k, r in runs.items() if k.startswith("sigreg/") and r["noise_std"] == noise0]
    if sig:
        metric = torch.tensor([r["metric"] for r in sig], dtype=torch.float64).mean(0)
        chosen = torch.tensor([r["chosen_actions"][0] for r in sig], dtype=torch.float64)
        ax.plot(*level_set(metric, chosen.mean(0)), ":", color="tab:blue", lw=1.5, label="learned SIGReg latent cost")
        ax.plot(chosen[:, 0], chosen[:, 1], "x", color="tab:blue", ms=7, label=f"SIGReg choices ({len(sig)} seeds)")
    lam = [r for k, r in runs.items() if k.startswith("lambdareg_") and r["noise_std"] == max(cfg["noise_scales"]) and abs(r["kappa"] - system.condition_number()) < 1e-9]
    if lam:
        chosen = torch.tensor([r["chosen_actions"][0] for r in lam], dtype=torch.float64)
        ax.plot(chosen[:, 0], chosen[:, 1], "+", color="tab:purple", ms=8, label=rf"$\Lambda$Reg $\kappa$=c choices ($\sigma$={max(cfg['noise_scales']):g})")
    ax.set_aspect("equal")
    ax.set_xlim(-0.65, 1.35)
    ax.set_ylim(-0.65, 1.35)
    ax.set_xlabel("$x_1$ (high variance)")
    ax.set_ylabel("$x_2$ (low variance)")
    ax.set_title(rf"(a) selected outcomes, $\sigma$={noise0:g}")
    ax.legend(fontsize=6.5, loc="lower right")
    # (b) prediction error and regret vs noise
    colors = {"sigreg": "tab:blue"}
    palette = iter(["tab:purple", "tab:orange", "tab:brown"])
    cx = bx.twinx()
    for label in dict.fromkeys(r["label"] for r in summary["rows"]):
        rows = [r for r in summary["rows"] if r["label"] == label]
        color = colors.get(label) or colors.setdefault(label, next(palette))
        xs = [r["noise_std"] for r in rows]
        err = [r["conditional_mean_error"] for r in rows]
        reg = [r["normalized_regret"] for r in rows]
        name = "SIGReg" if label == "sigreg" else rf"$\Lambda$Reg $\kappa$={rows[0]['kappa']:g}"
        if label == "sigreg":
            bx.errorbar(xs, [e["mean"] for e in err], yerr=[e["half_width"] for e in err], fmt="o-", color="tab:gray", capsize=3, label="SIGReg pred. error")
        cx.errorbar(xs, [g["mean"] for g in reg], yerr=[g["half_width"] for g in reg], fmt="s-", color=color, capsize=3, label=f"{name} regret")
        cx.axhline(rows[0]["reference_regret"], color=color, ls=(0, (4, 2 + 2 * len(colors))), lw=0.9)
    bx.set_xscale("log")
    bx.set_yscale("log")
    bx.set_xticks(cfg["noise_scales"])
    bx.set_xticklabels([f"{x:g}" for x in cfg["noise_scales"]])
    bx.minorticks_off()
    bx.set_xlabel(r"process-noise std $\sigma$")
    bx.set_ylabel("held-out cond.-mean prediction error (normalised)")
    cx.set_ylabel("normalised physical regret (dashed: analytic reference)")
    top = max(r["normalized_regret"]["mean"] for r in summary["rows"])
    cx.set_ylim(-0.02, max(0.45, 1.3 * top))  # with few seeds the t intervals can be far wider: clipped
    h1, l1 = bx.get_legend_handles_labels()
    h2, l2 = cx.get_legend_handles_labels()
    bx.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left")
    bx.set_title(f"(b) noise sweep: mean and 95% t CI over {cfg['seeds']} seeds")
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=130)
    plt.close(fig)
    os.replace(tmp, path)


def _one_run(job) -> tuple[str, dict]:
    """One (method, noise, seed) run; every run seeds itself, so results do not depend on the worker."""
    cfg, train, label, method, kappa, noise, seed = job
    torch.set_num_threads(1)
    res = run_toy(make_system(cfg, noise), ToyTrainConfig(**train), seed=seed, method=method, kappa=kappa)
    res.pop("config", None)
    return run_key(label, noise, seed), res


def run(overrides: dict | None = None) -> dict:
    """Run (or resume) the sweep with DEFAULTS updated by ``overrides``; returns the summary."""
    cfg = _merge(DEFAULTS, overrides or {})
    if cfg["quick"]:  # the smoke configuration replaces the sweep (its train keys override the rest)
        cfg = _merge(cfg, QUICK)
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    cfg["train"] = {**vars(ToyTrainConfig(**cfg["train"]))}  # validated, every field spelled out
    out = Path(cfg["out_dir"])
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / "results.json"
    data = load_results(results_path, fingerprint(cfg), cfg["overwrite"])
    cond = make_system(cfg, cfg["noise_scales"][0]).condition_number()
    todo = [(label, method, kappa, noise, seed) for label, method, kappa in make_methods(cfg, cond)
            for noise in cfg["noise_scales"] for seed in range(cfg["seeds"])]
    t0 = time.perf_counter()
    done_before = sum(run_key(l, n, s) in data["runs"] for l, _, _, n, s in todo)
    pending = [(cfg, cfg["train"], *job) for job in todo if run_key(job[0], job[3], job[4]) not in data["runs"]]
    if int(cfg["workers"]) > 1 and len(pending) > 1:
        import multiprocessing as mp

        pool = mp.get_context("spawn").Pool(int(cfg["workers"]))
        results = pool.imap_unordered(_one_run, pending)
    else:
        pool, results = None, map(_one_run, pending)
    try:
        for i, (key, res) in enumerate(results):
            data["runs"][key] = res  # only this process writes: one atomic write per finished run
            atomic_write_json(results_path, data)
            print(f"[{done_before + i + 1}/{len(todo)}] {key}: regret {res['normalized_regret']:.4f}, cond.-mean error "
                  f"{res['conditional_mean_error']:.2e}, {res['train_seconds']:.1f} s", flush=True)
    finally:
        if pool is not None:
            pool.terminate()
    runtime = time.perf_counter() - t0
    if len(todo) > done_before:  # wall time of the sweep, accumulated over interrupted and resumed invocations
        data["wall_seconds"] = data.get("wall_seconds", 0.0) + runtime
        atomic_write_json(results_path, data)
    summary = summarize(cfg, data["runs"])
    summary.update(config=cfg, runtime_s=runtime, sweep_wall_seconds=data.get("wall_seconds"),
                   runs_resumed=done_before, runs_total=len(todo))
    atomic_write_json(out / "summary.json", summary)
    plot(cfg, summary, data["runs"], out / "toy_separation.png")
    table = format_table(summary)
    (out / "summary.md").write_text(table + "\n")
    print(table)
    print(f"{len(todo) - done_before} runs in {runtime:.1f} s ({done_before} resumed); wrote {out}/results.json, summary.json, toy_separation.png")
    return summary


def main() -> None:
    try:
        import hydra
        from omegaconf import OmegaConf
    except ImportError:
        run({k: json.loads(v) if v[:1] in "[{0123456789-tf" else v for k, v in (a.split("=", 1) for a in sys.argv[1:])})
        return

    @hydra.main(config_path="configs", config_name="toy_separation", version_base="1.3")
    def _main(cfg) -> None:
        data = OmegaConf.to_container(cfg, resolve=True)
        data.pop("hydra", None)
        run(data)

    _main()


if __name__ == "__main__":
    main()
