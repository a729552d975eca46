"""Success per unit compute: every planner at several budgets on the comparison's checkpoints, the same pairs.

    python recipes/planner_sweep.py                                  # cpu preset, the four envs, kappas 1 and 2
    python recipes/planner_sweep.py 'envs=[pusht]' 'kappas=[1]'      # a subset
    python recipes/planner_sweep.py aggregate_only=true              # summary.md and the figures from results/

One trained checkpoint per env and kappa (``checkpoint``: compare.py's ``seed`` run, by default
``outputs/compare/<preset>/<env>_kappa<k>_seed3072/model.pt``; ``checkpoints``: explicit paths), evaluated
with ``aniso_rl.eval.evaluate_checkpoint`` on compare.py's pairs (``num_pairs``, ``pair_seed``, the
checkpoint's split) by every planner entry of ``planners`` at each of its budgets and every ``replan_every``
(``H``: the whole plan, warm-started). The env's tuned CEM budget (``aniso_rl.planners.cem_budget``) at
``replan_every = H`` is the baseline: it runs first, and every record holds the paired McNemar test and the
paired difference against it.

Each run's record ``results_dir/<env>_kappa<k>_<planner>_<budget>_replan<r>_<hash>.json`` (the readable
name, then the first 8 hex digits of the SHA-256 of the exact settings: env, kappa, seed, checkpoint and
dataset digests, planner options, precision, pairs, split and protocol) holds success with its Wilson 95 %
interval, success on the pairs not solved at the start, seconds per plan, FLOPs per plan, the CPU, the
comparison with the baseline and the per-pair outcomes. A record of the same settings is skipped on rerun;
a record of other settings under the same readable name is refused (move it aside, or rename the entry).
After the runs, ``summary.md`` and one figure per env (``<env>.png``: success vs seconds per plan, log x,
both kappas) are rebuilt from the records alone.
"""

from __future__ import annotations

import hashlib
import json
import logging
import re
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from aniso_rl import machine
from aniso_rl.data.storage import load_dataset
from aniso_rl.eval import (
    EvaluationConfig,
    evaluate_checkpoint,
    load_world_model,
    report,
    tables,
    wilson_interval,
)
from aniso_rl.eval.comparison import mcnemar_exact
from aniso_rl.eval.evaluate import cost_metric_weights, cost_record
from aniso_rl.planners import PlannerConfig, cem_budget, make_goal_cost
from aniso_rl.planners.registry import planner_options
from aniso_rl.training.model_file import dataset_identity
from aniso_rl.validation import check_booleans

log = logging.getLogger("planner_sweep")
RECIPES = Path(__file__).parent
BASELINE = "tuned"  # the budget label of the tuned CEM baseline


# ---------------------------------------------------------------- the grid

def budget_label(budget: dict) -> str:
    """``optim_steps3`` for ``{"optim_steps": 3}``: each option and its value (readable, not one-to-one).

    Example:
        >>> budget_label({"optim_steps": 3, "num_restarts": 32})
        'optim_steps3_num_restarts32'
    """
    return "_".join(re.sub(r"[^A-Za-z0-9._]+", "-", f"{k}{v}") for k, v in budget.items()) or "default"


def run_label(env: str, kappa: float, planner: str, budget: str, replan_every: int) -> str:
    """The readable name of a run (its record's name before the settings hash)."""
    return f"{env}_kappa{kappa:g}_{planner}_{budget}_replan{replan_every}"


def _replan(value, horizon: int) -> int:
    if value == "H":
        return horizon
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= horizon:
        raise ValueError(f"replan_every entries must be integers in [1, H = {horizon}] or H, got {value!r}")
    return value


def grid(cfg: DictConfig, env: str) -> list[tuple[str, str, PlannerConfig]]:
    """(planner name, budget label, planner) of every run of an env, the tuned CEM baseline first (validated:
    a bad option is refused before any evaluation)."""
    tuned = cem_budget(str(cfg.preset.name), env)
    runs = [("cem", BASELINE, PlannerConfig.from_budget(tuned))]
    # the baseline plans with LeWM's terminal Euclidean cost: with another `cost` / `cost_metric`, the tuned CEM
    # budget is a run of its own
    seen = {runs[0][2]} if str(cfg.cost) == "terminal" and str(cfg.cost_metric) == "euclidean" else set()
    for name in cfg.run_planners:
        if name not in cfg.planners:
            raise ValueError(f"run_planners names {name!r}, which planners has no entry for: {list(cfg.planners)}")
        entry = cfg.planners[name]
        known = planner_options(name)
        base = {k: v for k, v in tuned.as_kwargs().items() if k in known}
        budgets = list(entry.get("budgets") or [])
        if not budgets:
            raise ValueError(f"planners.{name}: no budgets (a list of option mappings)")
        for budget in budgets:
            budget = dict(OmegaConf.to_container(budget) if OmegaConf.is_config(budget) else budget)
            entry_options = dict(OmegaConf.to_container(entry.options) if OmegaConf.is_config(entry.get("options"))
                                 else entry.get("options") or {})
            options = {**base, **entry_options, **budget}
            horizon = int(options["planning_horizon"])
            # the label names the entry's options too: iCEM x 30 with population_decay 1 is not iCEM x 30
            label = budget_label({**entry_options, **budget})
            for r in cfg.replan_every:
                planner = PlannerConfig(name, {**options, "replan_every": _replan(r, horizon)})
                if planner not in seen:  # e.g. CEM at the tuned budget: the baseline's run, not a second one
                    seen.add(planner)
                    runs.append((name, label, planner))
    return runs


# ---------------------------------------------------------------- inputs

def checkpoint_path(cfg: DictConfig, env: str, kappa: float) -> Path:
    """The env's checkpoint of ``kappa``: ``checkpoints[<env>_kappa<k>]``, else the ``checkpoint`` pattern;
    a missing one is refused with the command that trains it."""
    key = f"{env}_kappa{kappa:g}"
    given = (cfg.checkpoints or {}).get(key)
    path = Path(str(given) if given is not None else str(cfg.checkpoint).format(env=env, kappa=kappa, seed=int(cfg.seed)))
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no checkpoint of {env} kappa {kappa:g} seed {cfg.seed}. Train it with "
            f"`python recipes/compare.py preset={cfg.preset.name} 'envs=[{env}]' 'seeds=[{cfg.seed}]'` (both kappas), "
            f"or `python recipes/train_lewm.py env={env} preset={cfg.preset.name} kappa={kappa:g} seed={cfg.seed} "
            f"split_seed=0 out_dir={path.parent}`, or pass +checkpoints.{key}=<model.pt>")
    return path


def env_settings(cfg: DictConfig, env: str) -> tuple[DictConfig, DictConfig]:
    """The env's config (configs/env/) and the preset with its tuned file (configs/tuned/<env>_<preset>.yaml)."""
    env_cfg = OmegaConf.load(RECIPES / "configs" / "env" / f"{env}.yaml")
    tuned = RECIPES / "configs" / "tuned" / f"{env}_{cfg.preset.name}.yaml"
    if not tuned.is_file():
        return env_cfg, cfg.preset
    # a tuned file may add keys the preset does not declare (reacher_cpu: preset.data.policy), which a merge into
    # the struct-mode preset refuses: merge into an unstructured copy
    preset = OmegaConf.create(OmegaConf.to_container(cfg.preset, resolve=False))
    return env_cfg, OmegaConf.merge(preset, OmegaConf.load(tuned).get("preset", {}))


def data_dir(cfg: DictConfig, env: str, preset: DictConfig) -> Path:
    if env in (cfg.data_dirs or {}):
        return Path(str(cfg.data_dirs[env]))
    return Path(f"data/{env}_{preset.resolution}px_{preset.data.episodes}ep")


def file_digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def plan_cost(model, planner: PlannerConfig, precision: str, repeats: int = 3, cost=None) -> tuple[int, float]:
    """FLOPs and wall seconds of one plan for one env (B = 1), the search from fixed latents.

    FLOPs: ``torch.utils.flop_counter`` (matmuls, convolutions, attention and their backward; the observation's
    encoding and element-wise work not counted), on a second call: the first does one-off work (6,400 more
    FLOPs on the smoke model). The same settings count the same FLOPs: the shapes, not the values, set them.
    Seconds: the median of ``repeats`` timed calls (the search alone; the evaluation's ``seconds_per_plan``
    also holds its env steps and rendering, spread over its plans), on the model's device (on a GPU the
    queued kernels are waited for before the clock is read)."""
    import time

    from aniso_rl.modules import module_device

    built = planner.build(model, cost, seed=0, precision=precision)
    d = int(model.latent_dim)
    device = module_device(model)
    g = torch.Generator().manual_seed(0)
    z = torch.randn(1, d, generator=g).to(device)
    goal = torch.randn(1, d, generator=g).to(device)
    built.plan(z, goal)
    flops = machine.count_flops(lambda: built.plan(z, goal))
    times = []
    for _ in range(repeats):
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        t0 = time.perf_counter()
        built.plan(z, goal)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        times.append(time.perf_counter() - t0)
    return flops, float(np.median(times))


# ---------------------------------------------------------------- records

RECORD_KEYS = ("env", "kappa", "label", "settings_sha256", "planner", "success", "success_rate", "success_ci",
               "seconds_per_plan", "search_seconds", "flops_per_plan", "num_pairs")


POOLED = "pooled.json"  # the aggregate's pooled comparisons, beside the records (not a record)


def read_records(results: Path) -> list[tuple[Path, dict]]:
    return [(p, report.read_record(p, RECORD_KEYS)) for p in sorted(Path(results).glob("*.json")) if p.name != POOLED]


def settings_hash(settings: dict) -> str:
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()


def existing(results: Path, label: str, digest: str) -> dict | None:
    """The stored record of this run (same label and settings), ``None`` if there is none; a record of the same
    label and other settings is refused."""
    for path in sorted(Path(results).glob(f"{label}_*.json")):
        if not re.fullmatch(re.escape(label) + r"_[0-9a-f]{8}", path.stem):
            continue  # another label that starts with this one
        record = report.read_record(path, RECORD_KEYS)
        if record["settings_sha256"] != digest:
            raise RuntimeError(
                f"{path} records {label} with other settings ({record['settings_sha256'][:8]} vs {digest[:8]}: e.g. "
                f"planner {record['planner']}): move it aside to rerun it, or give the changed grid entry other budgets")
        return record
    return None


def unsolved_block(success: np.ndarray, solved: np.ndarray) -> dict:
    keep = ~solved
    hits = success[keep]
    n = int(keep.sum())
    return {"num_pairs": n, "success_rate": float(hits.mean()) if n else None,
            "success_ci": list(wilson_interval(int(hits.sum()), n)) if n else None}


def baseline_block(success: np.ndarray, baseline: dict, baseline_name: str) -> dict:
    """The paired comparison with the baseline record: McNemar (only the baseline / only this run solved) and
    the difference of rates (this run - baseline)."""
    base = np.asarray(baseline["success"], dtype=bool)
    only_a, only_b, p = mcnemar_exact(base, success)
    return {"record": baseline_name, "only_baseline": only_a, "only_this": only_b, "mcnemar_p": p,
            "difference": float(success.mean() - base.mean())}


def planned_runs(cfg: DictConfig, env: str, kappa: float) -> dict:
    """Every run of an env and kappa with its settings, digest, record name and stored record (``None``: to run),
    the baseline first; a stored record of the same label and other settings is refused here, before any
    evaluation."""
    env_cfg, preset = env_settings(cfg, env)
    ckpt = checkpoint_path(cfg, env, kappa)
    data = data_dir(cfg, env, preset)
    if not (data / "meta.json").is_file():
        raise FileNotFoundError(f"{data}: no dataset (compare.py's runs collect it; or pass data_dirs.{env}=<dir>)")
    dataset = dataset_identity(load_dataset(data, verify=False).meta)
    checkpoint = {"path": str(ckpt), "sha256": file_digest(ckpt)}
    runs = []
    planner_seed = None if cfg.get("planner_seed") is None else int(cfg.planner_seed)
    for planner_name, budget, planner in grid(cfg, env):
        cost = {"cost": "terminal"} if budget == BASELINE else {
            "cost": str(cfg.cost), "cost_gamma": None if cfg.cost_gamma is None else float(cfg.cost_gamma),
            "cost_metric": str(cfg.cost_metric)}
        ev_cfg = EvaluationConfig.from_preset(
            preset, env_cfg, planner=planner, split_seed=cfg.split_seed, random_baseline=False,
            media_episodes=int(cfg.media_episodes), num_pairs=int(cfg.num_pairs), seed=int(cfg.pair_seed),
            planner_seed=planner_seed, **cost)
        settings = {"env": env, "kappa": kappa, "seed": int(cfg.seed), "checkpoint_sha256": checkpoint["sha256"],
                    "dataset": dataset, "planner": planner.as_dict(), "precision": ev_cfg.precision,
                    "num_pairs": ev_cfg.num_pairs, "pair_seed": ev_cfg.seed, "split": ev_cfg.split,
                    "split_seed": ev_cfg.split_seed, "goal_offset": ev_cfg.goal_offset, "budget": ev_cfg.budget,
                    "num_envs": ev_cfg.num_envs}
        label = run_label(env, kappa, planner_name, budget, planner.options["replan_every"])
        if planner_seed is not None:  # another draw of every search on the same pairs: its own baseline, its own
            settings["planner_seed"] = planner_seed  # records (the default's keep their names and hashes)
            label += f"_pseed{planner_seed}"
        if not is_lewm_cost(cost_record(ev_cfg)):  # LeWM's cost is not named: its runs' records keep their hash
            settings["cost"] = cost_record(ev_cfg)
            label += "_cost-" + "-".join(f"{k}{v:g}" if k == "gamma" else str(v) for k, v in settings["cost"].items())
        digest = settings_hash(settings)
        runs.append({"label": label, "name": f"{label}_{digest[:8]}", "digest": digest, "settings": settings,
                     "budget": budget, "planner": planner, "config": ev_cfg,
                     "stored": existing(Path(cfg.results_dir), label, digest)})
    return {"env": env, "kappa": kappa, "checkpoint": checkpoint, "data": data, "dataset": dataset, "runs": runs,
            "planner_seed": planner_seed}


def sweep_env(cfg: DictConfig, plan: dict, cpu: dict) -> None:
    """The runs of ``plan`` (:func:`planned_runs`) without a stored record, each written as it finishes."""
    results = Path(cfg.results_dir)
    env, kappa, checkpoint, data = plan["env"], plan["kappa"], plan["checkpoint"], plan["data"]
    planner_seed = plan["planner_seed"]
    ckpt = Path(checkpoint["path"])
    model = None
    baseline, baseline_name, solved = None, None, None
    for run in plan["runs"]:
        name, label, budget, planner, ev_cfg = run["name"], run["label"], run["budget"], run["planner"], run["config"]
        record = run["stored"]
        if record is None:
            out = Path(cfg.out_dir) / name
            log.info("%s: evaluating", name)
            ev = evaluate_checkpoint(ckpt, data, ev_cfg, env_name=env, out_dir=out, device=cfg.device)
            per_pair = sorted(ev["per_pair"], key=lambda r: r["pair"])
            success = np.array([bool(r["success"]) for r in per_pair])
            if solved is None:  # the pairs are the same in every run of (env, kappa): compare.py's pair record
                pairs = report.pair_record(env, out / "evaluation.json", data)
                solved = np.asarray(pairs["solved_at_start"], dtype=bool)
            if model is None:
                model, model_record = load_world_model(ckpt, cfg.device)  # search_seconds: where the evaluation planned
            metric = cost_metric_weights(ev_cfg, model_record)
            flops, search_seconds = plan_cost(model, planner, ev_cfg.precision,
                                              cost=make_goal_cost(ev_cfg.cost, ev_cfg.cost_gamma, metric))
            record = {
                "env": env, "kappa": kappa, "seed": int(cfg.seed), "label": label, "settings_sha256": run["digest"],
                "settings": run["settings"], "checkpoint": checkpoint, "dataset": {"path": str(data), **plan["dataset"]},
                "preset": str(cfg.preset.name), "planner": planner.as_dict(), "cost": cost_record(ev_cfg), "budget": budget,
                "baseline": budget == BASELINE, "planner_seed": planner_seed, "num_pairs": ev["num_pairs"], "split_seed": ev["config"]["split_seed"],
                "success_rate": ev["success_rate"], "success_ci": list(ev["success_ci"]),
                "unsolved_at_start": unsolved_block(success, solved),
                "seconds_per_plan": ev["seconds_per_plan"],  # episode wall time / plans (env steps included)
                "search_seconds": search_seconds, "flops_per_plan": flops,
                "cpu": cpu, "threads": torch.get_num_threads(),
                "pairs": [[int(r["start_row"]), int(r["goal_row"])] for r in per_pair],
                "solved_at_start": solved.astype(int).tolist(),
                "success": success.astype(int).tolist(),
                "first_success_step": [int(r["first_success_step"]) for r in per_pair],
            }
            if baseline is None and budget != BASELINE:
                raise RuntimeError("the baseline record must come first")  # grid() puts it first
            record["vs_baseline"] = baseline_block(success, baseline or record, baseline_name or name)
            tables.write_json(record, results / f"{name}.json")
        else:
            log.info("%s: recorded, skipped", name)
            if solved is None:
                solved = np.asarray(record["solved_at_start"], dtype=bool)
        if budget == BASELINE:
            baseline, baseline_name = record, name


# ---------------------------------------------------------------- aggregate

def _pct(x) -> str:
    return "" if x is None else f"{100 * x:.1f}"


def _ci(rate, ci) -> str:
    return "" if rate is None else f"{100 * rate:.1f} [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def summary_table(records: list[dict]) -> str:
    rows = []
    for r in sorted(records, key=lambda r: (r["env"], r["kappa"], not r["baseline"], r["planner"]["name"],
                                            r["search_seconds"])):
        u, b = r["unsolved_at_start"], r["vs_baseline"]
        cost = r.get("cost") or {"name": "terminal"}
        budget = r["budget"] if is_lewm_cost(cost) else f"{r['budget']}, {cost_label(cost)}"
        if r.get("planner_seed") is not None:
            budget += f", planner seed {r['planner_seed']}"
        rows.append([r["env"], f"{r['kappa']:g}", r["planner"]["name"], budget, r["planner"]["replan_every"],
                     _ci(r["success_rate"], r["success_ci"]), _ci(u["success_rate"], u["success_ci"]),
                     f"{r['search_seconds']:.3g}", f"{r['seconds_per_plan']:.3g}", f"{r['flops_per_plan']:.3g}",
                     f"{100 * b['difference']:+.1f}", f"{b['only_baseline']} / {b['only_this']}", f"{b['mcnemar_p']:.3g}"])
    headers = ["env", "kappa", "planner", "budget", "replan every", "success % [95 % CI]",
               "not solved at start % [CI]", "s / search", "s / plan (episodes)", "FLOPs / plan", "vs tuned CEM (pp)",
               "only CEM / only this", "McNemar p"]
    cpus = sorted({r["cpu"]["model"] for r in records})
    return ("# Planner sweep: success per unit compute\n\n"
            f"Pairs per run: {sorted({r['num_pairs'] for r in records})}; CPU: {', '.join(cpus)}. The baseline of "
            "each env and kappa is the tuned CEM budget at replan every H (budget `tuned`).\n\n"
            + tables.markdown_table(headers, rows) + "\n")


NONINFERIORITY_MARGIN = 0.03  # a setting is non-inferior to the tuned CEM if the lower 95 % bound of its paired
                              # difference over both kappas' episodes is above -3 points


def setting_key(r: dict) -> tuple:
    """What a run is apart from its kappa: env, planner, budget label, replan_every and cost."""
    cost = r.get("cost") or {"name": "terminal"}
    return (r["env"], r["planner"]["name"], r["budget"], int(r["planner"]["replan_every"]),
            tuple(sorted(cost.items())))


def pooled_rows(records: list[dict], *, num_samples: int = 10_000) -> list[dict]:
    """Each setting against the tuned CEM over the episodes of every kappa (and planner seed) it ran, each run paired
    with the baseline of its own kappa and draw: the difference of success rates with a 95 % interval from a
    bootstrap over the pairs (a drawn pair brings its episodes of every run: the runs plan the same pairs, and a
    hard pair is hard in each of them, so its episodes are not independent), the same on the pairs not solved at
    the start, and the ratios of plan time (``search_seconds``) and FLOPs to the baseline's (mean over runs).
    ``non_inferior``: the interval's lower bound above -:data:`NONINFERIORITY_MARGIN`."""
    from aniso_rl.eval.comparison import paired_bootstrap_difference

    def draw(r: dict) -> tuple:  # a run is paired with the baseline of its env, kappa and planner seed
        return r["env"], r["kappa"], r.get("planner_seed")

    base = {draw(r): r for r in records if r["baseline"]}
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        if not r["baseline"] and draw(r) in base:
            groups.setdefault(setting_key(r), []).append(r)
    rows = []
    for key, runs in sorted(groups.items(), key=lambda kv: str(kv[0])):
        runs = sorted(runs, key=lambda r: (r["kappa"], r.get("planner_seed") or 0))
        bases = [base[draw(r)] for r in runs]
        for r, b in zip(runs, bases):
            if r["pairs"] != b["pairs"]:
                raise RuntimeError(f"{r['label']} planned other pairs than its baseline {b['label']}")
            if r["pairs"] != runs[0]["pairs"] or b["solved_at_start"] != bases[0]["solved_at_start"]:
                raise RuntimeError(f"{r['label']} and {runs[0]['label']} planned other pairs: they cannot be pooled")
        this = np.stack([np.asarray(r["success"], bool) for r in runs])  # [R, P]: runs x the shared pairs
        that = np.stack([np.asarray(b["success"], bool) for b in bases])
        open_ = ~np.asarray(bases[0]["solved_at_start"], bool)  # [P]
        lo, hi = paired_bootstrap_difference(that, this, num_samples=num_samples, resample_seeds=False)
        ulo, uhi = paired_bootstrap_difference(that[:, open_], this[:, open_], num_samples=num_samples,
                                               resample_seeds=False)
        rows.append({
            "env": key[0], "planner": key[1], "budget": key[2], "replan_every": key[3], "cost": dict(key[4]),
            "kappas": sorted({r["kappa"] for r in runs}), "planner_seeds": sorted({r.get("planner_seed") or 0 for r in runs}),
            "episodes": int(this.size),
            "success_rate": float(this.mean()), "baseline_success_rate": float(that.mean()),
            "difference": float(this.mean() - that.mean()), "difference_ci": [lo, hi],
            "unsolved_episodes": int(open_.sum()) * len(runs), "unsolved_success_rate": float(this[:, open_].mean()),
            "unsolved_baseline_success_rate": float(that[:, open_].mean()),
            "unsolved_difference": float(this[:, open_].mean() - that[:, open_].mean()), "unsolved_difference_ci": [ulo, uhi],
            "time_ratio": float(np.mean([r["search_seconds"] / b["search_seconds"] for r, b in zip(runs, bases)])),
            "flops_ratio": float(np.mean([r["flops_per_plan"] / b["flops_per_plan"] for r, b in zip(runs, bases)])),
            "non_inferior": bool(lo > -NONINFERIORITY_MARGIN),
        })
    return rows


def pooled_table(rows: list[dict]) -> str:
    table = []
    for r in rows:
        cost = "" if is_lewm_cost(r["cost"]) else f", {cost_label(r['cost'])}"
        lo, hi = r["difference_ci"]
        ulo, uhi = r["unsolved_difference_ci"]
        table.append([r["env"], r["planner"], f"{r['budget']}{cost}", r["replan_every"],
                      ", ".join(f"{k:g}" for k in r["kappas"]) + (
                          "" if r["planner_seeds"] == [0] else f" x planner seeds {', '.join(map(str, r['planner_seeds']))}"),
                      r["episodes"],
                      f"{100 * r['success_rate']:.1f} vs {100 * r['baseline_success_rate']:.1f}",
                      f"{100 * r['difference']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}]",
                      "yes" if r["non_inferior"] else "no",
                      f"{100 * r['unsolved_success_rate']:.1f} vs {100 * r['unsolved_baseline_success_rate']:.1f}",
                      f"{100 * r['unsolved_difference']:+.1f} [{100 * ulo:+.1f}, {100 * uhi:+.1f}]",
                      f"{r['time_ratio']:.3f}", f"{r['flops_ratio']:.3f}"])
    headers = ["env", "planner", "budget", "replan every", "kappas", "episodes", "success % (vs tuned CEM)",
               "difference pp [95 % CI]", "non-inferior (-3 pp)", "not solved at start %", "difference pp [CI]",
               "plan time / CEM's", "FLOPs / CEM's"]
    return ("\n## Pooled over kappas (and planner seeds): each setting against the tuned CEM on the same episodes\n\n"
            "Paired bootstrap over the pairs, each drawn pair with its episodes of every run (10,000 draws); non-inferior: the interval's lower bound above "
            f"-{100 * NONINFERIORITY_MARGIN:.0f} points. Plan time: the search's seconds per plan over the baseline's "
            "(mean over kappas; a setting that replans every block plans H times as often per episode).\n\n"
            + tables.markdown_table(headers, table) + "\n")


def plot_success_vs_time(records: list[dict], path, *, dpi: int = 120) -> Path:
    """Success vs seconds per plan (the search, ``search_seconds``; log x) of one env: one marker per run (shape: planner, filled: replan
    every H, hollow: every block), colour per kappa, the tuned-CEM baseline ringed."""
    from aniso_rl.eval import plots

    fig = plots._figure(6.0, 4.0)
    ax = fig.add_subplot()
    markers = dict(zip(["cem", "icem", "mppi", "grad", "cem_grad"], "osD^v"))
    colours = {k: c for k, c in zip(sorted({r["kappa"] for r in records}), ["tab:blue", "tab:red", "tab:green"])}
    seen = set()
    for r in records:
        name, k = r["planner"]["name"], r["kappa"]
        whole = r["planner"]["replan_every"] == r["planner"]["planning_horizon"]
        label = f"{name}, kappa {k:g}" if (name, k) not in seen else None
        seen.add((name, k))
        ax.plot([r["search_seconds"]], [100 * r["success_rate"]], linestyle="none", marker=markers.get(name, "x"),
                color=colours[k], markerfacecolor=colours[k] if whole else "none", label=label)
        if r["baseline"]:
            ax.plot([r["search_seconds"]], [100 * r["success_rate"]], linestyle="none", marker="o", markersize=14,
                    markerfacecolor="none", color="black")
    ax.set_xscale("log")
    ax.set_xlabel("seconds per plan (the search, one env; log)")
    ax.set_ylabel("success (%)")
    ax.set_ylim(-2, 102)
    ax.set_title(f"{records[0]['env']}: filled replan every H, hollow every block, ringed the tuned CEM", fontsize=9)
    ax.legend(fontsize=7)
    return plots._save(fig, path, dpi)


def is_lewm_cost(cost: dict | None) -> bool:
    """Whether a record's cost block is LeWM's (the terminal latent, Euclidean; records without one planned so)."""
    return cost is None or cost == {"name": "terminal"}


def cost_label(cost: dict) -> str:
    """``"cumulative cost"``, ``"terminal cost, target metric"``: a cost block in a table."""
    return f"{cost['name']} cost" + (f", {cost['metric']} metric" if cost.get("metric", "euclidean") != "euclidean" else "")


def cost_levers(records: list[dict], *, num_samples: int = 10_000) -> dict[str, dict]:
    """A lever record (``results/levers/``) per run with another goal cost than LeWM's terminal one, against
    the run of the same env, kappa, checkpoint, planner, budget and pairs with the terminal cost: the paired
    difference with its bootstrap interval, the discordant pairs and the exact McNemar p, overall and on the
    pairs not solved at the start. Name -> record; a run without its terminal-cost twin has none."""
    from aniso_rl.eval.comparison import compare_paired

    def twin_key(r: dict) -> tuple:
        settings = {k: v for k, v in r["settings"].items() if k != "cost"}
        return json.dumps(settings, sort_keys=True), json.dumps(r["pairs"])

    terminal = {twin_key(r): r for r in records if is_lewm_cost(r.get("cost"))}
    out = {}
    for r in records:
        cost = r.get("cost") or {"name": "terminal"}
        base = terminal.get(twin_key(r))
        if is_lewm_cost(cost) or base is None:
            continue
        a, b = np.asarray([base["success"]], dtype=bool), np.asarray([r["success"]], dtype=bool)
        keep = ~np.asarray(r["solved_at_start"], dtype=bool)
        blocks = {}
        for part, mask in (("all", np.ones_like(keep)), ("unsolved_at_start", keep)):
            c = compare_paired(a[:, mask], b[:, mask], num_samples=num_samples, seed=0)
            blocks[part] = {"num_pairs": int(mask.sum()), "baseline_success_rate": c.success_a,
                            "lever_success_rate": c.success_b, "difference": c.difference,
                            "difference_ci": list(c.difference_ci), "only_baseline": c.only_a, "only_lever": c.only_b,
                            "mcnemar_p": c.mcnemar_p}
        costname = "-".join(f"{k}{v:g}" if k == "gamma" else str(v) for k, v in cost.items())
        name = f"{r['env']}_cost-{costname}_{r['planner']['name']}_{r['budget']}_replan{r['planner']['replan_every']}" \
               f"_kappa{r['kappa']:g}_seed{r['seed']}"
        out[name] = {"env": r["env"], "kappa": r["kappa"], "seed": r["seed"],
                     "lever": {"kind": "planning", "setting": {"cost": cost}, "record": r["label"] + "_" + r["settings_sha256"][:8],
                               "baseline": base["label"] + "_" + base["settings_sha256"][:8], "paired": True,
                               "planner": r["planner"], "budget": r["budget"], "checkpoint": r["checkpoint"]},
                     **blocks["all"], "unsolved_at_start": blocks["unsolved_at_start"], "cpu": r["cpu"]}
    return out


def aggregate(cfg: DictConfig) -> None:
    results = Path(cfg.results_dir)
    records = [r for _, r in read_records(results)]
    if not records:
        log.warning("%s: no records to aggregate", results)
        return
    if cfg.get("levers_dir"):
        for name, lever in cost_levers(records).items():
            tables.write_json(lever, Path(cfg.levers_dir) / f"{name}.json")
    rows = pooled_rows(records)
    tables.write_markdown(summary_table(records) + (pooled_table(rows) if rows else ""), results / "summary.md")
    tables.write_json({"margin": NONINFERIORITY_MARGIN, "rows": rows}, results / POOLED)
    for env in sorted({r["env"] for r in records}):
        plot_success_vs_time([r for r in records if r["env"] == env], results / f"{env}.png")


@hydra.main(config_path="configs", config_name="planner_sweep", version_base=None)
def main(cfg: DictConfig) -> None:
    check_booleans(cfg, ["aggregate_only"])  # "no" is a true string
    if not cfg.aggregate_only:
        for env in cfg.envs:  # a bad grid or a missing checkpoint: refused before any checkpoint is read
            grid(cfg, env)
            for kappa in cfg.kappas:
                checkpoint_path(cfg, env, float(kappa))
        # every run's settings and stored record: a record of other settings is refused before the first evaluation
        plans = [planned_runs(cfg, env, float(kappa)) for env in cfg.envs for kappa in cfg.kappas]
        cpu = machine.cpu_description()
        for plan in plans:
            sweep_env(cfg, plan, cpu)
    aggregate(cfg)


if __name__ == "__main__":
    main()
