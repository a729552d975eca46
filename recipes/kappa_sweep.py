"""The kappa sweep on the comparison's protocol: success, paired statistics against kappa = 1, the learned
target and the latent-cost ordering gap, one record per run (issue 31).

    python recipes/kappa_sweep.py                                     # PushT and Reacher, kappa 1.25 ... 16
    python recipes/kappa_sweep.py 'envs=[pusht]' train=false          # only aggregate what exists
    python recipes/kappa_sweep.py 'envs=[pusht]' 'kappas=[4,16,1.25,8]'   # train in this order

Every run is ``recipes/train_lewm.py`` with the comparison's arguments (``recipes/compare.py``: its preset and
tuned file, ``data_seed``, ``split_seed``, ``pair_seed`` and ``num_pairs``), so each point plans the same 200
held-out pairs as the comparison's kappa = 1 and kappa = 2 runs of the same seed and is *paired* with them.
The kappas of ``record_kappas`` (1 and 2) are not trained: their per-pair outcomes are the comparison's
records (``comparison_dir/runs/<env>_kappa<k>_seed<s>.json``). The others train in
``out_dir/<env>_<preset>/kappa<k>_seed<s>`` (a finished run, one with result.json, is skipped; an
interrupted one resumes from its checkpoint, which refuses a changed config).

Per run, ``results_dir/<env>_kappa<k>_seed<s>.json`` (atomic) holds: success with its Wilson interval,
success on the pairs not solved at the start (the comparison's pair record), the paired difference to
kappa = 1 with its bootstrap interval, the discordant pairs and the exact McNemar p, the realised target
condition number and coordinates above the mean variance, J_enc / J_pred ordering accuracies on one fixed
set of cases per env (dataset action windows replayed from ``ranking.num_pairs`` evaluation starts;
``results_dir/<env>_cases.json`` identifies them and a rebuild is checked against it) and their gaps to the
kappa-1 checkpoint (``record_checkpoints``; none: the gaps are missing, with the reason), the final and
held-out prediction loss, steps, minutes and the machine. The ordering work is skipped for a record that
already holds it for the same checkpoint and cases. Then ``summary.md`` / ``summary.json`` (one table per
env beside the paper's sweep), ``<env>.png`` (success vs kappa beside the J_pred gap vs kappa) and
``<env>_condition.png`` (the trained runs' target condition number over training vs its bound).

A kappa whose McNemar p against kappa = 1 is below ``alpha`` is flagged "needs seeds ... before it is a
finding"; with ``train=true`` it is then trained with ``confirm_seeds`` (their kappa-1 runs are the
comparison's records) and the summary pools its difference over all seeds.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import logging
import subprocess
import sys
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf

from aniso_rl.eval import (
    check_planner_overrides,
    condition_number_trace,
    final_scalar,
    paired_bootstrap_gap,
    plots,
    tables,
    target_spectrum,
    wilson_interval,
)
from aniso_rl.eval.comparison import compare_paired
from aniso_rl.validation import check_booleans

log = logging.getLogger("kappa_sweep")
RECIPES = Path(__file__).parent
RECIPE = RECIPES / "train_lewm.py"


def _load_recipe(name: str):
    spec = importlib.util.spec_from_file_location(f"{name}_recipe", RECIPES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


compare = _load_recipe("compare")  # the comparison's protocol and records, not a copy of them

# train_lewm.py arguments this recipe sets for every run, and the setting to use instead
OWN_ARGUMENTS = {**compare.OWN_ARGUMENTS, "env": "envs", "kappa": "kappas", "seed": "seeds / confirm_seeds",
                 "out_dir": "out_dir (runs go to out_dir/<env>_<preset>/kappa<k>_seed<s>)"}


# ---- runs ------------------------------------------------------------------------------------------------
def run_dir(cfg: DictConfig, env: str, kappa: float, seed: int) -> Path:
    return Path(cfg.out_dir) / f"{env}_{cfg.preset.name}" / f"kappa{kappa:g}_seed{seed}"


def train_arguments(cfg: DictConfig, env: str, kappa: float, seed: int) -> list[str]:
    """The train_lewm.py arguments of one run: the comparison's (``compare.train_arguments``'s order)."""
    data = [f"data_dir={cfg.data_dirs[env]}"] if env in cfg.data_dirs else []
    return [f"env={env}", f"preset={cfg.preset.name}", f"split_seed={cfg.split_seed}",
            f"preset.eval.num_pairs={cfg.num_pairs}", f"preset.eval.seed={cfg.pair_seed}", f"kappa={kappa:g}",
            f"seed={seed}", f"out_dir={run_dir(cfg, env, kappa, seed)}", f"data_seed={cfg.data_seed}",
            "require_data_seed=true", "evaluate=true", *data, *(str(o) for o in cfg.train_overrides)]


def _train(cmd: list[str]) -> None:
    print(f"[kappa_sweep] {Path(cmd[1]).name} {' '.join(cmd[2:])}", flush=True)
    subprocess.run(cmd, check=True)


def run_one(cfg: DictConfig, env: str, kappa: float, seed: int) -> Path:
    """Train and evaluate one run (resumes if interrupted; a finished one is checked and skipped)."""
    out, args = run_dir(cfg, env, kappa, seed), train_arguments(cfg, env, kappa, seed)
    if (out / "result.json").is_file():
        compare.check_run_arguments(out, args)  # a finished run of other arguments is refused
        return out
    _train([sys.executable, str(RECIPE), *args])
    return out


def protocol(cfg: DictConfig) -> dict:
    return {"preset": str(cfg.preset.name), "train_overrides": [str(o) for o in cfg.train_overrides],
            "num_pairs": int(cfg.num_pairs), "split_seed": int(cfg.split_seed), "pair_seed": int(cfg.pair_seed),
            "data_seed": int(cfg.data_seed)}


def _fit(fit: dict | None, final) -> dict:
    fit = fit or {}
    return {"final": final, "train": fit.get("train"), "held_out": fit.get("val"), "clips": fit.get("clips")}


def _minutes(seconds) -> float | None:
    return None if seconds is None else float(seconds) / 60


def comparison_run(cfg: DictConfig, env: str, kappa: float, seed: int) -> dict | None:
    """A run of ``record_kappas`` from the comparison's record (``None``: no record); a record of other
    settings than this sweep's protocol is refused."""
    name = compare.run_name(env, kappa, seed)
    path = Path(cfg.comparison_dir) / "runs" / f"{name}.json"
    if not path.is_file():
        return None
    r = compare.read_record(path, compare.RUN_KEYS)
    if why := compare.settings_mismatch(r, OmegaConf.create({**protocol(cfg), "preset": {"name": cfg.preset.name}})):
        raise RuntimeError(f"{path} {why}: it cannot be paired with this sweep's runs")
    spec = r.get("spectrum") or {}
    checkpoint = (cfg.record_checkpoints or {}).get(name)
    return {"source": str(path), "success": [int(x) for x in r["success"]], "pairs": r["pairs"],
            "dataset": r.get("dataset"), "steps": r.get("steps"), "train_minutes": _minutes(r.get("train_seconds")),
            "train_note": r.get("train_note"), "eval_minutes": _minutes(r.get("eval_seconds")),
            "prediction_loss": _fit(r.get("fit"), r.get("prediction_loss")), "compute": r.get("compute"),
            "condition_number": 1.0 if kappa == 1 else spec.get("condition_number"),
            "count_above_mean": 0 if kappa == 1 else spec.get("count_above_mean"),
            "latent_dim": len(spec["variances"]) if spec.get("variances") else None,
            "checkpoint": None if checkpoint is None else str(checkpoint),
            "checkpoint_note": None if checkpoint is None else
            f"J_enc / J_pred of {checkpoint}, retrained with the record's recipe (the comparison's own checkpoint is "
            "gone); success, spectrum and losses from the comparison's record"}


def trained_run(cfg: DictConfig, env: str, kappa: float, seed: int) -> dict | None:
    """A run trained here, from its run directory (``None``: not finished)."""
    d = run_dir(cfg, env, kappa, seed)
    if not (d / "result.json").is_file():
        return None
    result = json.loads((d / "result.json").read_text())
    ev_path = d / "eval" / "evaluation.json"
    ev = json.loads(ev_path.read_text()) if ev_path.is_file() else result.get("evaluation")
    if not ev or "per_pair" not in ev:
        raise RuntimeError(f"{d} holds no evaluation (eval/evaluation.json): rerun it with evaluate=true")
    per_pair = sorted(ev["per_pair"], key=lambda p: p["pair"])
    dataset = compare.dataset_identity(result["dataset"]) if (Path(result["dataset"]) / "meta.json").is_file() else None
    if dataset is not None and dataset["seed"] != int(cfg.data_seed):
        raise RuntimeError(f"{d} trained on {result['dataset']}, collected with seed {dataset['seed']}, not data_seed "
                           f"{cfg.data_seed}: it cannot be paired with the comparison's runs")
    if kappa > 1:
        spec = target_spectrum(d / "checkpoint.pt")
        cond, above, dim = spec.condition_number, spec.count_above_mean, spec.dim
    else:
        cond, above, dim = 1.0, 0, None
    try:
        final = final_scalar(d / "metrics.csv", "loss_prediction", last=10)
    except (FileNotFoundError, ValueError):
        final = None
    resumed = result.get("resumed_at_step") or 0
    return {"source": str(d), "success": [int(p["success"]) for p in per_pair],
            "pairs": [[int(p["start_row"]), int(p["goal_row"])] for p in per_pair], "dataset": dataset,
            "steps": result.get("steps"),
            # a resumed run's process timed only its own steps
            "train_minutes": None if resumed else _minutes(result.get("train_seconds")),
            "train_note": (f"resumed at step {resumed}: {result['steps'] - resumed} steps trained in "
                           f"{result['train_seconds'] / 60:.1f} min in its last process") if resumed else None,
            "eval_minutes": _minutes(ev.get("seconds")), "prediction_loss": _fit(result.get("prediction_loss"), final),
            "compute": result.get("compute"), "condition_number": cond, "count_above_mean": above, "latent_dim": dim,
            "checkpoint": str(d / "model.pt") if (d / "model.pt").is_file() else None, "checkpoint_note": None}


def get_run(cfg: DictConfig, env: str, kappa: float, seed: int, *, train: bool) -> tuple[dict | None, str | None]:
    """(run, None) or (None, why it is missing); trains a missing non-record run when ``train``."""
    if kappa in _floats(cfg.record_kappas):
        run = comparison_run(cfg, env, kappa, seed)
        missing = f"no comparison record {Path(cfg.comparison_dir) / 'runs' / compare.run_name(env, kappa, seed)}.json"
        return (run, None) if run is not None else (None, missing)
    if train:
        run_one(cfg, env, kappa, seed)
    elif (run_dir(cfg, env, kappa, seed) / "result.json").is_file():
        compare.check_run_arguments(run_dir(cfg, env, kappa, seed), train_arguments(cfg, env, kappa, seed))
    run = trained_run(cfg, env, kappa, seed)
    return (run, None) if run is not None else (None, f"not trained yet ({run_dir(cfg, env, kappa, seed)})")


# ---- paired statistics -----------------------------------------------------------------------------------
def pair_record(cfg: DictConfig, env: str, base: dict) -> tuple[dict | None, str | None]:
    """The env's pair record (solved-at-start per pair): the comparison's, or one made from a kappa-1 run
    trained here (``results_dir/<env>_pairs.json``). Refused when its pairs are not the runs'."""
    path = Path(cfg.comparison_dir) / "pairs" / f"{env}.json"
    if not path.is_file():
        path = Path(cfg.results_dir) / f"{env}_pairs.json"
        d = Path(base["source"])
        if not path.is_file() and (d / "eval" / "evaluation.json").is_file():
            data = json.loads((d / "result.json").read_text())["dataset"]
            tables.write_json(compare.pair_record(env, d / "eval" / "evaluation.json", data), path)
    if not path.is_file():
        return None, f"no pair record ({Path(cfg.comparison_dir) / 'pairs' / env}.json)"
    record = compare.read_record(path, ("pairs", "solved_at_start"))
    if record["pairs"] != base["pairs"]:
        raise RuntimeError(f"{path}: its pairs are not the kappa-1 run's ({base['source']})")
    if not compare.same_data(record, base):
        raise RuntimeError(f"{path} was made from another dataset than the kappa-1 run's ({base['source']})")
    return record, None


def paired_statistics(base: dict, run: dict, solved: list | None, *, samples: int) -> dict:
    """Success [Wilson], success on the pairs not solved at the start, and the paired comparison with kappa 1
    (bootstrap interval of the difference over pairs, discordant pairs, exact McNemar p)."""
    if run["pairs"] != base["pairs"]:
        raise RuntimeError(f"{run['source']} planned other pairs than the kappa-1 run {base['source']}: not paired "
                           "(another split, pair seed or pair count)")
    if not compare.same_data(run, base):
        raise RuntimeError(f"{run['source']} trained on another dataset than the kappa-1 run {base['source']}")
    a, b = np.asarray(base["success"], dtype=bool), np.asarray(run["success"], dtype=bool)
    c = compare_paired(a, b, num_samples=samples, seed=0)
    out = {"success_rate": c.success_b, "success_ci": list(c.success_b_ci), "num_pairs": c.pairs,
           "difference": c.difference, "difference_ci": list(c.difference_ci), "only_kappa1": c.only_a,
           "only_this": c.only_b, "mcnemar_p": c.mcnemar_p, "not_solved_at_start": None}
    if solved is not None:
        keep = ~np.asarray(solved, dtype=bool)
        hits = b[keep]
        out["not_solved_at_start"] = {"num_pairs": int(keep.sum()),
                                      "success_rate": float(hits.mean()) if hits.size else None,
                                      "success_ci": list(wilson_interval(int(hits.sum()), int(hits.size))) if hits.size else None}
    return out


# ---- latent-cost ordering (J_enc, J_pred) ----------------------------------------------------------------
def _compose_train(args: list[str]) -> DictConfig:
    """train_lewm.py's config of one run (its preset, tuned file and env), as the run composes it."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        return compose(config_name="train_lewm", overrides=args)
    with initialize_config_dir(config_dir=str(RECIPES / "configs"), version_base=None):
        return compose(config_name="train_lewm", overrides=args)


def ranking_settings(cfg: DictConfig, env: str) -> dict:
    """What defines an env's ordering cases (its runs' data, split and pairs, the candidate draw)."""
    run = _compose_train(train_arguments(cfg, env, 1.0, int(cfg.seeds[0])))
    from aniso_rl.eval import DIAGNOSTIC_HORIZONS

    return {"data_dir": str(run.data_dir), "num_pairs": int(cfg.ranking.num_pairs),
            "dataset_candidates": int(cfg.ranking.dataset_candidates), "seed": int(cfg.ranking.seed),
            "horizon": DIAGNOSTIC_HORIZONS[env], "goal_offset": int(run.env.eval_offset),
            "pair_seed": int(run.preset.eval.seed), "split": str(run.preset.eval.split),
            "val_fraction": float(run.preset.train.val_fraction), "split_seed": int(run.split_seed),
            "resolution": int(run.preset.resolution)}


def build_ranking_cases(env: str, settings: dict) -> tuple[list, dict]:
    """The ordering cases of ``recipes/rank_diagnostic.py`` with dataset candidates only: per evaluation start
    (``num_pairs`` of them), its recorded continuation and ``dataset_candidates - 1`` random dataset windows
    replayed in the env; deterministic in ``settings``. Returns (cases, discard counts)."""
    import aniso_envs  # noqa: F401  (registers the env ids)
    import gymnasium as gym

    from aniso_rl.data import load_dataset
    from aniso_rl.envs.factory import resolve_env_id
    from aniso_rl.eval import (
        build_cases,
        execute_candidate,
        goal_states_for_pairs,
        sample_eval_pairs,
    )

    rank = _load_recipe("rank_diagnostic")
    s = settings
    dataset = load_dataset(s["data_dir"], verify=False)
    pairs = sample_eval_pairs(dataset, s["num_pairs"], s["goal_offset"], seed=s["pair_seed"], split=s["split"],
                              val_fraction=s["val_fraction"], split_seed=s["split_seed"])
    goals = goal_states_for_pairs(env, pairs).numpy()
    sim = gym.make(resolve_env_id(env), resolution=int(dataset.meta.get("resolution", s["resolution"]))).unwrapped
    gen = np.random.default_rng(s["seed"])
    inputs = []
    for i in range(len(pairs)):
        start = pairs.start_state[i].numpy().astype(np.float64)
        windows = rank.dataset_windows(dataset, s["horizon"], s["dataset_candidates"], int(pairs.start_rows[i]), gen)
        inputs.append({"case_id": f"{int(pairs.start_rows[i])}_{int(pairs.goal_rows[i])}",
                       "start_pixels": pairs.start_pixels[i].numpy(), "goal_pixels": pairs.goal_pixels[i].numpy(),
                       "candidates": [execute_candidate(sim, start, goals[i], w, horizon=s["horizon"], source="dataset")
                                      for w in windows]})
    sim.close()
    return build_cases(inputs)


def cases_record(env: str, settings: dict, cases: list, counts: dict) -> dict:
    """What identifies the cases (JSON; their pixels are rebuilt deterministically): ids and outcomes."""
    items = [{"case_id": c.case_id, "outcomes": c.outcomes.tolist()} for c in cases]
    digest = hashlib.sha256(json.dumps(items).encode()).hexdigest()
    return {"env": env, "settings": settings, "discarded": counts, "sha256": digest, "cases": items}


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def checkpoint_accuracies(cases: list, checkpoint, env: str, settings: dict, device: str = "cpu") -> dict:
    """Per-case pairwise ordering accuracy of one model.pt under J_enc and J_pred (rank_diagnostic's costs)."""
    import torch

    from aniso_rl.envs.pixels import to_model_pixels
    from aniso_rl.eval import (
        action_blocks,
        encoded_costs,
        load_world_model,
        ordering_accuracies,
        predicted_costs,
    )
    from aniso_rl.planners import TerminalGoalCost

    model, record = load_world_model(checkpoint, device, env=env, resolution=settings["resolution"])
    size = model.config.image_size
    pre = lambda px: to_model_pixels(torch.as_tensor(np.asarray(px)), size=size)
    blocks = lambda u: action_blocks(u, record.frameskip, record.action_mean, record.action_std)
    enc = ordering_accuracies(cases, lambda c: encoded_costs(model, c, preprocess=pre, device=device))
    pred = ordering_accuracies(cases, lambda c: predicted_costs(model, c, action_transform=blocks, preprocess=pre,
                                                                planner_cost=TerminalGoalCost(), device=device))
    return {"enc": enc.tolist(), "pred": pred.tolist()}


class EnvCases:
    """An env's ordering cases: built once per invocation when a run needs them, checked against (or
    written to) ``results_dir/<env>_cases.json``."""

    def __init__(self, cfg: DictConfig, env: str):
        self.cfg, self.env, self.path = cfg, env, Path(cfg.results_dir) / f"{env}_cases.json"
        self._cases = None

    def record(self) -> dict | None:
        return compare.read_record(self.path, ("sha256", "settings", "cases")) if self.path.is_file() else None

    def settings(self) -> dict:
        return ranking_settings(self.cfg, self.env)

    def cases(self) -> list:
        if self._cases is None:
            settings, known = self.settings(), self.record()
            if known is not None and known["settings"] != settings:
                raise RuntimeError(f"{self.path} was built with {known['settings']}, this invocation's cases are "
                                   f"{settings}: move it aside (and rerun every record's ordering with it)")
            print(f"[kappa_sweep] {self.env}: building the ordering cases ({settings['num_pairs']} starts x "
                  f"{settings['dataset_candidates']} dataset windows)", flush=True)
            cases, counts = build_ranking_cases(self.env, settings)
            record = cases_record(self.env, settings, cases, counts)
            if known is not None and record["sha256"] != known["sha256"]:
                raise RuntimeError(f"{self.path}: the rebuilt cases differ from the recorded ones (other outcomes): "
                                   "the env or the dataset changed; move it aside to rebuild the ordering of every run")
            if known is None:
                tables.write_json(record, self.path)
            self._cases = cases
        return self._cases

    def sha256(self) -> str:
        known = self.record()
        if known is None:
            self.cases()
            known = self.record()
        return known["sha256"]


def ordering(cfg: DictConfig, env: str, run: dict, reference: str | None, cases: EnvCases, old: dict | None) -> dict:
    """The run's ordering accuracies (``old``: its record's block, reused for the same checkpoint and cases),
    or ``{"missing": why}``."""
    if reference is None:
        return {"missing": f"no kappa-1 checkpoint of {env} at this seed (record_checkpoints names none, and the "
                           "comparison's checkpoints were not kept): J_enc / J_pred gaps not measured"}
    if run["checkpoint"] is None or not Path(run["checkpoint"]).is_file():
        return {"missing": f"no checkpoint of this run ({run['checkpoint'] or 'record_checkpoints names none'})"}
    sha = file_sha256(run["checkpoint"])
    if old and old.get("accuracy") and old.get("checkpoint_sha256") == sha and old.get("cases_sha256") == cases.sha256():
        return {k: old[k] for k in ("checkpoint", "checkpoint_sha256", "cases_sha256", "cases", "accuracy", "mean")}
    c = cases.cases()
    print(f"[kappa_sweep] {env}: J_enc / J_pred ordering of {run['checkpoint']} on {len(c)} cases", flush=True)
    acc = checkpoint_accuracies(c, run["checkpoint"], env, cases.settings(), device=str(cfg.device))
    return {"checkpoint": run["checkpoint"], "checkpoint_sha256": sha, "cases_sha256": cases.sha256(), "cases": len(c),
            "accuracy": acc, "mean": {k: float(np.mean(v)) for k, v in acc.items()}}


def ordering_gaps(block: dict, base_block: dict, *, samples: int, same: bool) -> dict:
    """J_enc / J_pred gap (this run - kappa 1) on the same cases, with the paired bootstrap interval over cases."""
    if "missing" in block or "missing" in base_block:
        return {"missing": block.get("missing") or base_block.get("missing")}
    if block["cases_sha256"] != base_block["cases_sha256"]:
        raise RuntimeError("the run's and kappa 1's ordering accuracies are on different cases")
    out = {"reference": base_block["checkpoint"], "reference_sha256": base_block["checkpoint_sha256"]}
    for kind in ("enc", "pred"):
        a, b = np.asarray(base_block["accuracy"][kind]), np.asarray(block["accuracy"][kind])
        ci = [0.0, 0.0] if same else list(paired_bootstrap_gap(a, b, num_samples=samples, seed=0))
        out[kind] = {"kappa1": float(a.mean()), "this": float(b.mean()), "gap": float(b.mean() - a.mean()), "gap_ci": ci}
    return out


# ---- one env ---------------------------------------------------------------------------------------------
def record_name(env: str, kappa: float, seed: int) -> str:
    return compare.run_name(env, kappa, seed)


def _floats(values) -> list[float]:
    return [float(v) for v in values]


def sweep_kappas(cfg: DictConfig) -> list[float]:
    """kappa 1 (the baseline) first, then the configured kappas in their order (training order)."""
    return [1.0] + [k for k in dict.fromkeys(_floats(cfg.kappas)) if k != 1.0]


def env_records(cfg: DictConfig, env: str, seeds: list[int], kappas: list[float], *, train: bool,
                cases: EnvCases) -> tuple[list[dict], list[str]]:
    """Records of ``env`` for (kappa, seed) (written to results_dir) and the missing runs with the reason."""
    results = Path(cfg.results_dir)
    records, missing = [], []
    for seed in seeds:
        base, why = get_run(cfg, env, 1.0, seed, train=train)
        if base is None:
            missing.append(f"{env} seed {seed}: kappa 1 missing ({why}): nothing of this seed is paired")
            continue
        pairs, why_pairs = pair_record(cfg, env, base)
        solved = None if pairs is None else pairs["solved_at_start"]
        reference = base["checkpoint"] if base["checkpoint"] and Path(base["checkpoint"]).is_file() else None
        base_block = None
        for kappa in [1.0] + [k for k in kappas if k != 1.0]:
            run, why = (base, None) if kappa == 1.0 else get_run(cfg, env, kappa, seed, train=train)
            if run is None:
                missing.append(f"{env} kappa {kappa:g} seed {seed}: {why}")
                continue
            if pairs is not None and not compare.same_data(pairs, run):
                raise RuntimeError(f"{run['source']} trained on another dataset than the pair record of {env}")
            stats = paired_statistics(base, run, solved, samples=int(cfg.bootstrap_samples))  # refuses unpaired runs
            path = results / f"{record_name(env, kappa, seed)}.json"
            old = compare.read_record(path).get("ordering") if path.is_file() else None
            block = ordering(cfg, env, run, reference, cases, old)
            base_block = block if kappa == 1.0 else base_block
            if stats["not_solved_at_start"] is None:
                stats["not_solved_at_start"] = {"missing": why_pairs}
            record = {"env": env, "kappa": kappa, "seed": seed, "protocol": protocol(cfg), "source": run["source"],
                      "kappa1_source": base["source"], **stats,
                      "success": run["success"], "pairs": run["pairs"], "dataset": run["dataset"],
                      "condition_number": run["condition_number"], "count_above_mean": run["count_above_mean"],
                      "latent_dim": run["latent_dim"], "ordering": block,
                      "ordering_gap": ordering_gaps(block, base_block, samples=int(cfg.ranking.bootstrap_samples),
                                                    same=kappa == 1.0),
                      "checkpoint_note": run["checkpoint_note"], "prediction_loss": run["prediction_loss"],
                      "steps": run["steps"], "train_minutes": run["train_minutes"], "train_note": run["train_note"],
                      "eval_minutes": run["eval_minutes"], "compute": run["compute"]}
            tables.write_json(record, path)
            records.append(record)
    return records, missing


def flagged_kappas(records: list[dict], alpha: float) -> list[float]:
    """kappas (not 1) with McNemar p < alpha against kappa 1 at some seed."""
    return sorted({r["kappa"] for r in records if r["kappa"] != 1.0 and r["mcnemar_p"] < alpha})


def confirmation(records: list[dict], kappa: float, seeds: list[int], *, samples: int, alpha: float) -> dict:
    """kappa vs kappa 1 pooled over ``seeds`` (those with both runs): the rule's verdict."""
    by = {(r["kappa"], r["seed"]): r for r in records}
    have = [s for s in seeds if (kappa, s) in by and (1.0, s) in by]
    out = {"kappa": kappa, "seeds_wanted": seeds, "seeds": have, "complete": len(have) == len(seeds)}
    if have:
        a = np.array([by[(1.0, s)]["success"] for s in have], dtype=bool)
        b = np.array([by[(kappa, s)]["success"] for s in have], dtype=bool)
        c = compare_paired(a, b, num_samples=samples, seed=0)
        out.update(difference=c.difference, difference_ci=list(c.difference_ci), only_kappa1=c.only_a,
                   only_this=c.only_b, mcnemar_p=c.mcnemar_p, per_seed=dict(zip(map(str, have), c.per_seed_b)))
    first = by.get((kappa, seeds[0]))
    if not out["complete"]:
        rest = " and ".join(str(s) for s in seeds if s not in have)
        out["verdict"] = f"needs seeds {rest} before it is a finding"
    elif out["mcnemar_p"] < alpha and first is not None and np.sign(out["difference"]) == np.sign(first["difference"]):
        out["verdict"] = f"holds over seeds {', '.join(map(str, have))} (pooled McNemar p {out['mcnemar_p']:.3g})"
    else:
        out["verdict"] = (f"not confirmed over seeds {', '.join(map(str, have))} (pooled difference "
                          f"{100 * out['difference']:+.1f} pp, McNemar p {out['mcnemar_p']:.3g})")
    return out


def best_kappa(records: list[dict], seed: int) -> dict | None:
    """The kappa (not 1) of the highest success at ``seed`` (ties: the smaller kappa)."""
    rows = sorted((r for r in records if r["seed"] == seed and r["kappa"] != 1.0),
                  key=lambda r: (-r["success_rate"], r["kappa"]))
    return rows[0] if rows else None


# ---- summary ---------------------------------------------------------------------------------------------
def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def _ci(rate, ci) -> str:
    return "-" if rate is None else f"{_pct(rate)} [{_pct(ci[0])}, {_pct(ci[1])}]"


def _gap(g: dict, kind: str, kappa: float) -> str:
    if "missing" in g:
        return "-"
    x = g[kind]
    if kappa == 1.0:
        return f"0 (accuracy {x['kappa1']:.3f})"
    return f"{x['gap']:+.3f} [{x['gap_ci'][0]:+.3f}, {x['gap_ci'][1]:+.3f}]"


def _num(x, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def env_table(env_summary: dict, paper: dict) -> str:
    head = ["kappa", "seed", "success % [95 % CI]", "not solved at start % [CI]", "diff vs k=1, pp [95 % CI]",
            "discordant (k=1 only / this only)", "McNemar p", "cond. number", "coords above mean",
            "J_enc gap [CI]", "J_pred gap [CI]", "pred. loss final / train / held-out", "train min", "eval min",
            f"paper % ({paper['pairs']} pairs)"]
    rows = []
    for r in sorted(env_summary["records"], key=lambda r: (r["seed"], r["kappa"])):
        ns, pl, g = r["not_solved_at_start"], r["prediction_loss"], r["ordering_gap"]
        paper_value = dict(zip(_floats(paper["kappas"]), paper.get("success", []) or [])).get(r["kappa"])
        unsolved = ("-" if "missing" in ns or ns["success_rate"] is None
                    else f"{_ci(ns['success_rate'], ns['success_ci'])} (of {ns['num_pairs']})")
        lo, hi = r["difference_ci"]
        diff = "0 (baseline)" if r["kappa"] == 1.0 else f"{100 * r['difference']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}]"
        above = ("-" if r["count_above_mean"] is None
                 else f"{r['count_above_mean']}" + (f" (of {r['latent_dim']})" if r["latent_dim"] else ""))
        rows.append([
            f"{r['kappa']:g}", r["seed"], _ci(r["success_rate"], r["success_ci"]), unsolved, diff,
            f"{r['only_kappa1']} / {r['only_this']}", f"{r['mcnemar_p']:.3g}", _num(r["condition_number"], ".2f"), above,
            _gap(g, "enc", r["kappa"]), _gap(g, "pred", r["kappa"]),
            " / ".join(_num(pl.get(k), ".4f") for k in ("final", "train", "held_out")),
            _num(r["train_minutes"], ".0f"), _num(r["eval_minutes"], ".1f"),
            "-" if paper_value is None else f"{paper_value:g}"])
    return tables.markdown_table(head, rows)


def readme_line(env: str, s: dict) -> str:
    b = s.get("best")
    if b is None:
        return f"{env}: no kappa != 1 run yet."
    line = (f"{env}: best kappa {b['kappa']:g}, {_pct(b['success_rate'])} % vs {_pct(s['kappa1_success'])} % at "
            f"kappa 1 (seed {b['seed']}, {b['num_pairs']} pairs): {100 * b['difference']:+.1f} pp "
            f"[{100 * b['difference_ci'][0]:+.1f}, {100 * b['difference_ci'][1]:+.1f}], McNemar p {b['mcnemar_p']:.2g}")
    conf = s["confirmation"].get(str(b["kappa"]))
    return line + (f"; {conf['verdict']}" if conf else "") + "."


def summary_markdown(summary: dict) -> str:
    p = summary["protocol"]
    intro = (f"The kappa sweep on the comparison's protocol (preset `{p['preset']}`, {p['num_pairs']} pairs, split seed "
             f"{p['split_seed']}, pair seed {p['pair_seed']}, data seed {p['data_seed']}): every run planned the pairs of "
             "the comparison's kappa = 1 run of its seed, so the difference is paired (bootstrap over pairs; exact "
             "McNemar on the discordant pairs). J gaps: ordering accuracy of the run minus that of the kappa-1 "
             f"checkpoint on the same cases. Paper: single runs on {summary['paper_pairs']} pairs.")
    parts = [intro]
    for env, s in summary["envs"].items():
        parts.append(f"### {env}\n\n" + env_table(s, summary["paper"][env] if env in summary["paper"] else
                                                   {"pairs": summary["paper_pairs"], "kappas": []}))
        notes = []
        for k, conf in s["confirmation"].items():
            notes.append(f"kappa {float(k):g}: McNemar p < {summary['alpha']:g} at seed {summary['seeds'][0]}: {conf['verdict']}.")
        if s["missing"]:
            notes.append("Missing: " + "; ".join(s["missing"]) + ".")
        gaps = {r["ordering_gap"]["missing"] for r in s["records"] if "missing" in r["ordering_gap"]}
        notes += [f"J gaps: {g}." for g in sorted(gaps)]
        notes += [f"kappa {r['kappa']:g}: {r['checkpoint_note']}." for r in s["records"] if r["checkpoint_note"]]
        notes += [f"kappa {r['kappa']:g} seed {r['seed']}: {r['train_note']}." for r in s["records"] if r["train_note"]]
        machines = sorted({f"{c.get('name')}, {c.get('threads')} threads, {c.get('dtype')}"
                           for r in s["records"] if (c := r["compute"])})
        if machines:
            notes.append("Compute: " + "; ".join(machines) + ".")
        notes.append(f"README: {s['readme_line']}")
        parts.append("\n".join(f"- {n}" for n in notes) + f"\n\n![{env}]({env}.png)")
    return "\n\n".join(parts) + "\n"


def env_figure(cfg: DictConfig, env: str, s: dict, path: Path) -> Path:
    primary = [r for r in s["records"] if r["seed"] in [int(x) for x in cfg.seeds]]
    base = [r for r in primary if r["kappa"] == 1.0]
    others = sorted((r for r in primary if r["kappa"] != 1.0), key=lambda r: r["kappa"])
    hits = sum(sum(r["success"]) for r in base)
    n = sum(len(r["success"]) for r in base)
    gaps = [r for r in others if "missing" not in r["ordering_gap"]]
    paper = s["paper"]
    missing_gap = next((r["ordering_gap"]["missing"] for r in others + base if "missing" in r["ordering_gap"]), "")
    return plots.plot_kappa_sweep(
        [r["kappa"] for r in others], [r["success_rate"] for r in others], [r["success_ci"] for r in others], path,
        baseline=hits / n, baseline_ci=wilson_interval(hits, n),
        gap_kappas=[r["kappa"] for r in gaps], gaps=[r["ordering_gap"]["pred"]["gap"] for r in gaps],
        gap_ci=[r["ordering_gap"]["pred"]["gap_ci"] for r in gaps],
        paper_kappas=paper["kappas"] if paper.get("success") else None,
        paper_success=[v / 100 for v in paper["success"]] if paper.get("success") else None,
        paper_pairs=paper["pairs"], gap_note="no J_pred gap: " + missing_gap.split(":")[0] if not gaps and missing_gap else "",
        title=f"{env}, {cfg.preset.name} preset, {n // max(len(base), 1)} pairs, seed {', '.join(map(str, cfg.seeds))}")


def sweep(cfg: DictConfig) -> dict:
    results = Path(cfg.results_dir)
    results.mkdir(parents=True, exist_ok=True)
    seeds, confirm_seeds = [int(s) for s in cfg.seeds], [int(s) for s in cfg.confirm_seeds]
    kappas, alpha, samples = sweep_kappas(cfg), float(cfg.alpha), int(cfg.bootstrap_samples)
    paper_kappas = _floats(cfg.paper.kappas)
    summary = {"protocol": protocol(cfg), "seeds": seeds, "kappas": kappas, "alpha": alpha,
               "paper_pairs": int(cfg.paper.pairs),
               "paper": {env: {"kappas": paper_kappas, "success": list(v), "pairs": int(cfg.paper.pairs)}
                         for env, v in cfg.paper.success.items()}, "envs": {}}
    for env in cfg.envs:
        cases = EnvCases(cfg, env)
        records, missing = env_records(cfg, env, seeds, kappas, train=bool(cfg.train), cases=cases)
        confirm, extra = {}, [s for s in confirm_seeds if s not in seeds]
        for kappa in flagged_kappas(records, alpha):  # the rule: rerun it (and use kappa 1) at confirm_seeds
            more, gone = env_records(cfg, env, extra, [1.0, kappa], train=bool(cfg.train), cases=cases)
            have = {(r["kappa"], r["seed"]) for r in records}
            records += [r for r in more if (r["kappa"], r["seed"]) not in have]
            missing += [m for m in gone if m not in missing]
            confirm[str(kappa)] = confirmation(records, kappa, seeds + extra, samples=samples, alpha=alpha)
        base = [r for r in records if r["kappa"] == 1.0 and r["seed"] == seeds[0]]
        s = {"records": records, "missing": missing, "confirmation": confirm,
             "best": best_kappa(records, seeds[0]), "kappa1_success": base[0]["success_rate"] if base else None,
             "paper": summary["paper"].get(env, {"kappas": paper_kappas, "success": [], "pairs": int(cfg.paper.pairs)})}
        s["readme_line"] = readme_line(env, s)
        if base:
            env_figure(cfg, env, s, results / f"{env}.png")
        traces = {f"kappa {r['kappa']:g} (seed {r['seed']})": condition_number_trace(log_file, kappa=r["kappa"])
                  for r in sorted(records, key=lambda r: (r["seed"], r["kappa"]))
                  if r["kappa"] > 1 and (log_file := Path(r["source"]) / "metrics.csv").is_file()}
        if traces:  # the trained runs' target condition number over training vs its bound
            plots.plot_condition_traces(traces, results / f"{env}_condition.png")
        summary["envs"][env] = s
        for m in missing:
            log.warning("missing: %s", m)
    md = summary_markdown(summary)
    tables.write_markdown(md, results / "summary.md")
    # the records hold the per-pair lists; the summary the numbers of the tables
    slim = {**summary, "envs": {e: {**s, "records": [{k: v for k, v in r.items() if k not in ("success", "pairs")}
                                                      for r in s["records"]]} for e, s in summary["envs"].items()}}
    tables.write_json(slim, results / "summary.json")
    return summary


def check_invocation(cfg: DictConfig) -> None:
    check_booleans(cfg, ["train"])
    compare.check_overrides(cfg.train_overrides, "train_overrides", OWN_ARGUMENTS)
    check_planner_overrides(cfg.train_overrides)
    for k in _floats(cfg.kappas):
        if k < 1:
            raise ValueError(f"kappas must be >= 1 (1: LeWM), got {k:g}")
    if len(cfg.paper.success) and any(len(v) != len(cfg.paper.kappas) for v in cfg.paper.success.values()):
        raise ValueError("paper.success: one value per paper.kappas for every env")
    from hydra.core.hydra_config import HydraConfig

    if HydraConfig.initialized():  # env= would only pick a tuned file: the sweep's envs are `envs`
        for o in HydraConfig.get().overrides.task:
            if compare.override_key(o) == "env":
                raise ValueError(f"{o}: kappa_sweep.py sweeps the envs of `envs` (e.g. 'envs=[pusht]'), not env=")


@hydra.main(config_path="configs", config_name="kappa_sweep", version_base=None)
def main(cfg: DictConfig) -> None:
    check_invocation(cfg)
    summary = sweep(cfg)
    print(summary_markdown(summary))
    print(f"wrote {cfg.results_dir}/summary.md, summary.json, the records and the figures")


if __name__ == "__main__":
    main()
