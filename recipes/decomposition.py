"""Where planning fails: the same search on the simulator, the simulator with the latent cost, the latent rollout.

    python recipes/decomposition.py 'envs=[pusht]'              # both kappas of one env (resumable by chunks)
    python recipes/decomposition.py aggregate_only=true         # summary.md and decomposition.png from results/

Three CEM planners that differ in one part each (``aniso_rl.eval.DECOMPOSITION_PLANNERS``), at one budget
(``budget``, per env ``budgets.<env>``), on the comparison's checkpoints (``checkpoint``: compare.py's ``seed``
run; ``checkpoints``: explicit paths) and pairs (``num_pairs``, ``pair_seed``, the checkpoint's split):

* (i) ``simulator_outcome``: CEM on the true simulator scored with the env's own goal distance: the ceiling of
  search, horizon and protocol. It does not use the model (its settings hold no checkpoint): one record per env,
  shared by both kappas;
* (ii) ``simulator_latent``: CEM on the true simulator scored with the latent cost (each candidate's end frame
  encoded, squared distance to the goal latent): the learned cost geometry alone;
* (iii) ``latent``: CEM on the model's latent rollout with the same cost and budget.

(i) -> (ii) is what the learned cost loses, (ii) -> (iii) what the learned dynamics lose. Each planner's run is
planned in chunks of ``chunk_pairs`` pairs by ``workers`` processes (``aniso_rl.eval.decompose_checkpoint``; an
interrupted run resumes from its chunk files in ``out_dir``), then written as one record
``results_dir/<env>[_kappa<k>]_<planner>_<hash>.json`` (hash: the first 8 hex digits of the SHA-256 of the
settings); a rerun skips a recorded run and refuses a record of other settings under the same name.
"""

from __future__ import annotations

import importlib.util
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
    DECOMPOSITION_PLANNERS,
    EvaluationConfig,
    decompose_checkpoint,
    evaluation_setup,
    report,
    start_outcomes,
    tables,
    wilson_interval,
)
from aniso_rl.eval.comparison import mcnemar_exact
from aniso_rl.planners import CEMBudget
from aniso_rl.training.model_file import dataset_identity
from aniso_rl.validation import check_booleans

log = logging.getLogger("decomposition")
RECIPES = Path(__file__).parent
PART = {"simulator_outcome": "(i) simulator, env distance", "simulator_latent": "(ii) simulator, latent cost",
        "latent": "(iii) latent rollout"}
RECORD_KEYS = ("env", "kappa", "planner", "label", "settings_sha256", "success", "success_rate", "success_ci",
               "solved_at_start", "unsolved_at_start", "num_pairs", "pairs")


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


sweep = _load("planner_sweep_recipe", RECIPES / "planner_sweep.py")  # checkpoints, datasets, digests, records


def env_budget(cfg: DictConfig, env: str) -> CEMBudget:
    """The decomposition's CEM budget of ``env``: ``budget`` with ``budgets.<env>``'s fields."""
    extra = (cfg.budgets or {}).get(env) or {}
    fields = {**OmegaConf.to_container(cfg.budget),
              **(OmegaConf.to_container(extra) if OmegaConf.is_config(extra) else dict(extra))}
    unknown = sorted(set(fields) - set(CEMBudget.__dataclass_fields__))
    if unknown:
        raise ValueError(f"budget fields {unknown} are not CEMBudget's ({sorted(CEMBudget.__dataclass_fields__)})")
    return CEMBudget(**fields)


def run_label(env: str, kappa: float | None, planner: str) -> str:
    return f"{env}_{planner}" if kappa is None else f"{env}_kappa{kappa:g}_{planner}"


def _stat(x) -> list[float]:
    return [float(v) for v in torch.as_tensor(x).flatten()]


def planned_runs(cfg: DictConfig, env: str) -> list[dict]:
    """Every run of an env: (i) once (with the first kappa's checkpoint: it does not use the model), (ii) and
    (iii) per kappa; each with its settings, digest and stored record (``None``: to run)."""
    env_cfg, preset = sweep.env_settings(cfg, env)
    data = sweep.data_dir(cfg, env, preset)
    if not (data / "meta.json").is_file():
        raise FileNotFoundError(f"{data}: no dataset (compare.py's runs collect it; or pass data_dirs.{env}=<dir>)")
    cem = env_budget(cfg, env)
    dataset = dataset_identity(load_dataset(data, verify=False).meta)
    runs = []
    for i, kappa in enumerate(float(k) for k in cfg.kappas):
        ckpt = sweep.checkpoint_path(cfg, env, kappa)
        ev_cfg = EvaluationConfig.from_preset(preset, env_cfg, split_seed=cfg.split_seed, random_baseline=False,
                                              media_episodes=0, num_pairs=int(cfg.num_pairs), seed=int(cfg.pair_seed))
        setup = evaluation_setup(ckpt, data, ev_cfg, env_name=env, device="cpu")
        pairs = torch.stack([setup.pairs.start_rows, setup.pairs.goal_rows], 1).tolist()
        outcome, solved = start_outcomes(env, setup.pairs.start_state, setup.pairs.goal_full_state)
        common = {"env": env, "dataset": dataset, "pairs": pairs,
                  "split_seed": int(setup.split_seed), "val_fraction": float(setup.val_fraction),
                  "goal_offset": ev_cfg.goal_offset, "budget": ev_cfg.budget, "frameskip": int(setup.record.frameskip),
                  "action_mean": _stat(setup.record.action_mean), "action_std": _stat(setup.record.action_std),
                  "cem": cem.as_kwargs(), "planner_seed": int(cfg.planner_seed), "chunk_pairs": int(cfg.chunk_pairs)}
        checkpoint = {"path": str(ckpt), "sha256": sweep.file_digest(ckpt)}
        for name in cfg.planners:
            if name not in DECOMPOSITION_PLANNERS:
                raise ValueError(f"planners names {name!r}: one of {DECOMPOSITION_PLANNERS}")
            model_free = name == "simulator_outcome"
            if model_free and i:
                continue  # (i) of this env is the first kappa's run
            settings = {**common, "planner": name, "kappa": None if model_free else kappa,
                        "checkpoint_sha256": None if model_free else checkpoint["sha256"]}
            digest = sweep.settings_hash(settings)
            label = run_label(env, None if model_free else kappa, name)
            runs.append({"label": label, "name": f"{label}_{digest[:8]}", "digest": digest, "settings": settings,
                         "planner": name, "kappa": None if model_free else kappa, "checkpoint": checkpoint,
                         "data": data, "config": ev_cfg, "cem": cem, "solved": solved, "start_outcome": outcome,
                         "stored": existing(Path(cfg.results_dir), label, digest)})
    return runs


def existing(results: Path, label: str, digest: str) -> dict | None:
    """The stored record of this run (same label and settings); one of the same label and other settings is refused."""
    for path in sorted(Path(results).glob(f"{label}_*.json")):
        if not re.fullmatch(re.escape(label) + r"_[0-9a-f]{8}", path.stem):
            continue
        record = report.read_record(path, RECORD_KEYS)
        if record["settings_sha256"] != digest:
            raise RuntimeError(f"{path} records {label} with other settings ({record['settings_sha256'][:8]} vs "
                               f"{digest[:8]}): move it aside to rerun it")
        return record
    return None


def run(cfg: DictConfig, spec: dict, cpu: dict) -> dict:
    name = spec["name"]
    log.info("%s: planning (%s)", name, PART[spec["planner"]])
    out = decompose_checkpoint(spec["checkpoint"]["path"], spec["data"], spec["config"], env_name=spec["settings"]["env"],
                               planner=spec["planner"], cem=spec["cem"], chunk_dir=Path(cfg.out_dir) / name,
                               settings_sha256=spec["digest"], chunk_pairs=int(cfg.chunk_pairs),
                               workers=int(cfg.workers), seed=int(cfg.planner_seed), device=cfg.device)
    if out["pairs"] != spec["settings"]["pairs"]:
        raise RuntimeError(f"{name}: planned other pairs than its settings name")  # evaluation_setup is deterministic
    success = out["success"].numpy().astype(bool)
    solved = np.asarray(spec["solved"], dtype=bool)
    n, hits = len(success), int(success.sum())
    cem = spec["cem"]
    plans = n * max(1, spec["settings"]["budget"] // (spec["settings"]["frameskip"] * cem.replan_every))
    record = {
        "env": spec["settings"]["env"], "kappa": spec["kappa"], "planner": spec["planner"], "part": PART[spec["planner"]],
        "label": spec["label"], "settings_sha256": spec["digest"], "settings": spec["settings"],
        "checkpoint": spec["checkpoint"], "dataset": {"path": str(spec["data"]), **spec["settings"]["dataset"]},
        "preset": str(cfg.preset.name), "cem": cem.as_kwargs(), "num_pairs": n, "pairs": out["pairs"],
        "success_rate": hits / n, "success_ci": list(wilson_interval(hits, n)),
        "unsolved_at_start": sweep.unsolved_block(success, solved),
        "solved_at_start": solved.astype(int).tolist(), "start_outcome": [float(x) for x in spec["start_outcome"]],
        "success": success.astype(int).tolist(), "first_success_step": out["first_success_step"].tolist(),
        "min_outcome": out["min_outcome"].tolist(), "simulator_steps": out["simulator_steps"],
        "simulator_steps_per_plan": out["simulator_steps"] / plans, "seconds": out["seconds"],
        "seconds_per_plan": out["seconds"] / plans, "workers": int(cfg.workers), "cpu": cpu,
    }
    tables.write_json(record, Path(cfg.results_dir) / f"{name}.json")
    log.info("%s: %.1f %% of %d pairs", name, 100 * record["success_rate"], n)
    return record


# ---------------------------------------------------------------- aggregate

def decomposition_rows(records: list[dict]) -> list[dict]:
    """One row per (env, kappa) with a (ii) or (iii) record: the three parts' records (``None`` where missing;
    (i) is the env's model-free record) and the paired steps (i) -> (ii) and (ii) -> (iii)."""
    by = {}
    for r in records:
        by[(r["env"], r["kappa"], r["planner"])] = r
    rows = []
    for env, kappa in sorted({(r["env"], r["kappa"]) for r in records if r["kappa"] is not None}):
        parts = {"simulator_outcome": by.get((env, None, "simulator_outcome")),
                 "simulator_latent": by.get((env, kappa, "simulator_latent")), "latent": by.get((env, kappa, "latent"))}
        steps = {}
        for a, b, what in (("simulator_outcome", "simulator_latent", "cost"), ("simulator_latent", "latent", "dynamics")):
            ra, rb = parts[a], parts[b]
            if ra is None or rb is None:
                continue
            if ra["pairs"] != rb["pairs"]:
                raise RuntimeError(f"{ra['label']} and {rb['label']} planned other pairs: not a paired comparison")
            sa, sb = np.asarray(ra["success"], bool), np.asarray(rb["success"], bool)
            only_a, only_b, p = mcnemar_exact(sa, sb)
            steps[what] = {"loss": float(sa.mean() - sb.mean()), "only_first": only_a, "only_second": only_b,
                           "mcnemar_p": p}
        rows.append({"env": env, "kappa": kappa, "parts": parts, "steps": steps})
    return rows


def _cell(r: dict | None, key: str | None = None) -> str:
    if r is None:
        return ""
    block = r if key is None else r[key]
    if block["success_rate"] is None:
        return ""
    lo, hi = block["success_ci"]
    return f"{100 * block['success_rate']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def _step(s: dict | None) -> str:
    return "" if s is None else f"{100 * s['loss']:+.1f} ({s['only_first']} / {s['only_second']}, p {s['mcnemar_p']:.2g})"


def tuned_baselines(sweep_dir) -> dict[tuple[str, float], dict]:
    """The planner sweep's tuned-CEM baseline records (``<env>_kappa<k>_cem_tuned_replan<H>_<hash>.json``), by
    (env, kappa): today's latent planner at its full budget, beside (iii) at the decomposition's."""
    out = {}
    for path in sorted(Path(sweep_dir).glob("*_cem_tuned_replan*_*.json")):
        r = report.read_record(path, sweep.RECORD_KEYS)
        if r.get("baseline") and r.get("planner_seed") is None:  # the draw the decomposition's pairs were planned with
            out[(r["env"], float(r["kappa"]))] = r
    return out


def summary_table(records: list[dict], tuned: dict | None = None) -> str:
    """The decomposition table; ``tuned``: :func:`tuned_baselines` (a column of today's planner at its full
    budget, on the same pairs where they agree)."""
    tuned = tuned or {}
    rows = decomposition_rows(records)
    table = []
    for row in rows:
        p = row["parts"]
        t = tuned.get((row["env"], row["kappa"]))
        any_part = next((p[n] for n in DECOMPOSITION_PLANNERS if p[n] is not None), None)
        if t is not None and any_part is not None and t["pairs"] != any_part["pairs"]:
            t = None  # another checkpoint's split or other pairs: not comparable
        table.append([row["env"], f"{row['kappa']:g}", *(_cell(p[n]) for n in DECOMPOSITION_PLANNERS),
                      *(_cell(p[n], "unsolved_at_start") for n in DECOMPOSITION_PLANNERS),
                      _step(row["steps"].get("cost")), _step(row["steps"].get("dynamics")),
                      "" if t is None else f"{_cell(t)}; {_cell(t, 'unsolved_at_start')}"])
    headers = ["env", "kappa", "(i) sim + env distance %", "(ii) sim + latent cost %", "(iii) latent rollout %",
               "(i) not solved at start %", "(ii) not solved at start %", "(iii) not solved at start %",
               "cost: (i) - (ii) pp (only i / only ii, McNemar)", "dynamics: (ii) - (iii) pp (only ii / only iii, McNemar)",
               "tuned latent CEM %; not solved at start %"]
    budgets = sorted({", ".join(f"{k} {v}" for k, v in r["cem"].items()) for r in records})
    cpus = sorted({r["cpu"]["model"] for r in records})
    spp = {r["label"]: r["seconds_per_plan"] for r in records}
    times = "; ".join(f"{k} {v:.2f}" for k, v in sorted(spp.items()))
    return ("# Where planning fails: simulator vs latent cost vs latent rollout\n\n"
            f"Pairs per run: {sorted({r['num_pairs'] for r in records})}; CEM: {'; '.join(budgets)}; CPU: {', '.join(cpus)}. "
            "Success % with Wilson 95 % intervals; (i) does not use the model (one run per env, both kappas' rows). "
            "The last column: the planner sweep's tuned latent CEM (its full budget) on the same pairs.\n\n"
            + tables.markdown_table(headers, table)
            + f"\n\nSeconds per plan (the episode's wall time over its plans, simulator steps included): {times}\n")


def plot_decomposition(records: list[dict], path, *, dpi: int = 120):
    """Grouped bars: per (env, kappa) the three parts' success (all pairs, and hatched: the pairs not solved at the
    start), Wilson intervals as error bars."""
    from aniso_rl.eval import plots

    rows = decomposition_rows(records)
    fig = plots._figure(max(5.0, 1.6 * len(rows) + 1.5), 3.8)
    ax = fig.add_subplot()
    colours = dict(zip(DECOMPOSITION_PLANNERS, ["tab:green", "tab:orange", "tab:blue"]))
    width = 0.13
    for x, row in enumerate(rows):
        for j, name in enumerate(DECOMPOSITION_PLANNERS):
            r = row["parts"][name]
            if r is None:
                continue
            for k, (block, hatch) in enumerate(((r, None), (r["unsolved_at_start"], "//"))):
                if block["success_rate"] is None:
                    continue
                rate, (lo, hi) = 100 * block["success_rate"], block["success_ci"]
                pos = x + (2 * j + k - 2.5) * width
                ax.bar(pos, rate, width, color=colours[name], hatch=hatch, edgecolor="black", linewidth=0.4,
                       label=(PART[name] if k == 0 else f"{PART[name]}, not solved at start") if x == 0 else None,
                       yerr=[[rate - 100 * lo], [100 * hi - rate]], capsize=2)
    ax.set_xticks(range(len(rows)), [f"{r['env']}\nkappa {r['kappa']:g}" for r in rows])
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=6, ncols=2, loc="upper right")
    ax.set_title("one CEM search: simulator (env distance, latent cost) vs latent rollout",
                 fontsize=8)
    return plots._save(fig, path, dpi)


def aggregate(cfg: DictConfig) -> None:
    results = Path(cfg.results_dir)
    records = [report.read_record(p, RECORD_KEYS) for p in sorted(results.glob("*.json"))]
    if not records:
        log.warning("%s: no records to aggregate", results)
        return
    tables.write_markdown(summary_table(records, tuned_baselines(cfg.sweep_dir)), results / "summary.md")
    if decomposition_rows(records):
        plot_decomposition(records, results / "decomposition.png")


@hydra.main(config_path="configs", config_name="decomposition", version_base=None)
def main(cfg: DictConfig) -> None:
    check_booleans(cfg, ["aggregate_only"])
    if not cfg.aggregate_only:
        for env in cfg.envs:  # a bad budget or a missing checkpoint: refused before any planning
            env_budget(cfg, env)
            for kappa in cfg.kappas:
                sweep.checkpoint_path(cfg, env, float(kappa))
        specs = [spec for env in cfg.envs for spec in planned_runs(cfg, env)]
        cpu = machine.cpu_description()
        for spec in specs:
            if spec["stored"] is not None:
                log.info("%s: recorded, skipped", spec["name"])
                continue
            run(cfg, spec, cpu)
    aggregate(cfg)


if __name__ == "__main__":
    main()
