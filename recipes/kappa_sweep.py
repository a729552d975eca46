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

import json
import logging
import sys
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig

from aniso_rl.eval import (
    check_planner_overrides,
    condition_number_trace,
    dataset_windows,
    plots,
    report,
    tables,
)
from aniso_rl.eval.report import (  # noqa: F401
    best_kappa,
    cases_record,
    confirmation,
    file_sha256,
    flagged_kappas,
    paired_statistics,
    read_record,
)
from aniso_rl.eval.report import kappa_sweep_markdown as summary_markdown
from aniso_rl.validation import check_booleans

log = logging.getLogger("kappa_sweep")
RECIPES = Path(__file__).parent
RECIPE = RECIPES / "train_lewm.py"


# train_lewm.py arguments this recipe sets for every run, and the setting to use instead
OWN_ARGUMENTS = {**report.PROTOCOL_ARGUMENTS, "env": "envs", "kappa": "kappas", "seed": "seeds / confirm_seeds",
                 "out_dir": "out_dir (runs go to out_dir/<env>_<preset>/kappa<k>_seed<s>)"}


# ---- runs ------------------------------------------------------------------------------------------------
def run_dir(cfg: DictConfig, env: str, kappa: float, seed: int) -> Path:
    return Path(cfg.out_dir) / f"{env}_{cfg.preset.name}" / f"kappa{kappa:g}_seed{seed}"


def train_arguments(cfg: DictConfig, env: str, kappa: float, seed: int) -> list[str]:
    """The train_lewm.py arguments of one run: the comparison's (``aniso_rl.eval.report.train_arguments``)."""
    return report.train_arguments(env, preset=cfg.preset.name, split_seed=cfg.split_seed, num_pairs=cfg.num_pairs,
                                  pair_seed=cfg.pair_seed, kappa=f"{kappa:g}", seed=seed,
                                  out_dir=run_dir(cfg, env, kappa, seed), data_seed=cfg.data_seed,
                                  data_dir=cfg.data_dirs.get(env), train_overrides=cfg.train_overrides)


def _train(cmd: list[str]) -> None:
    report.run_script(cmd, prefix="[kappa_sweep]")


def run_one(cfg: DictConfig, env: str, kappa: float, seed: int) -> Path:
    """Train and evaluate one run (resumes if interrupted; a finished one is checked and skipped)."""
    out, args = run_dir(cfg, env, kappa, seed), train_arguments(cfg, env, kappa, seed)
    if (out / "result.json").is_file():
        report.check_run_arguments(out, args)  # a finished run of other arguments is refused
        return out
    _train([sys.executable, str(RECIPE), *args])
    return out


def protocol(cfg: DictConfig) -> dict:
    return report.protocol_settings(preset=cfg.preset.name, train_overrides=cfg.train_overrides,
                                    num_pairs=cfg.num_pairs, split_seed=cfg.split_seed, pair_seed=cfg.pair_seed,
                                    data_seed=cfg.data_seed)


def comparison_run(cfg: DictConfig, env: str, kappa: float, seed: int) -> dict | None:
    """A run of ``record_kappas`` from the comparison's record (``None``: no record); a record of other
    settings than this sweep's protocol is refused."""
    name = report.run_name(env, kappa, seed)
    path = Path(cfg.comparison_dir) / "runs" / f"{name}.json"
    if not path.is_file():
        return None
    r = read_record(path, report.RUN_KEYS)
    if why := report.settings_mismatch(r, protocol(cfg)):
        raise RuntimeError(f"{path} {why}: it cannot be paired with this sweep's runs")
    return report.record_run_summary(r, path, kappa, (cfg.record_checkpoints or {}).get(name))


def trained_run(cfg: DictConfig, env: str, kappa: float, seed: int) -> dict | None:
    """A run trained here, from its run directory (``None``: not finished)."""
    return report.run_dir_summary(run_dir(cfg, env, kappa, seed), kappa, cfg.data_seed)


def get_run(cfg: DictConfig, env: str, kappa: float, seed: int, *, train: bool) -> tuple[dict | None, str | None]:
    """(run, None) or (None, why it is missing); trains a missing non-record run when ``train``."""
    if kappa in _floats(cfg.record_kappas):
        run = comparison_run(cfg, env, kappa, seed)
        missing = f"no comparison record {Path(cfg.comparison_dir) / 'runs' / report.run_name(env, kappa, seed)}.json"
        return (run, None) if run is not None else (None, missing)
    if train:
        run_one(cfg, env, kappa, seed)
    elif (run_dir(cfg, env, kappa, seed) / "result.json").is_file():
        report.check_run_arguments(run_dir(cfg, env, kappa, seed), train_arguments(cfg, env, kappa, seed))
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
            tables.write_json(report.pair_record(env, d / "eval" / "evaluation.json", data), path)
    if not path.is_file():
        return None, f"no pair record ({Path(cfg.comparison_dir) / 'pairs' / env}.json)"
    record = read_record(path, ("pairs", "solved_at_start"))
    if record["pairs"] != base["pairs"]:
        raise RuntimeError(f"{path}: its pairs are not the kappa-1 run's ({base['source']})")
    if not report.same_data(record, base):
        raise RuntimeError(f"{path} was made from another dataset than the kappa-1 run's ({base['source']})")
    return record, None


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
        windows = dataset_windows(dataset, s["horizon"], s["dataset_candidates"], int(pairs.start_rows[i]), gen)
        inputs.append({"case_id": f"{int(pairs.start_rows[i])}_{int(pairs.goal_rows[i])}",
                       "start_pixels": pairs.start_pixels[i].numpy(), "goal_pixels": pairs.goal_pixels[i].numpy(),
                       "candidates": [execute_candidate(sim, start, goals[i], w, horizon=s["horizon"], source="dataset")
                                      for w in windows]})
    sim.close()
    return build_cases(inputs)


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
        return read_record(self.path, ("sha256", "settings", "cases")) if self.path.is_file() else None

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


# ---- one env ---------------------------------------------------------------------------------------------
def record_name(env: str, kappa: float, seed: int) -> str:
    return report.run_name(env, kappa, seed)


def _floats(values) -> list[float]:
    return [float(v) for v in values]


def sweep_kappas(cfg: DictConfig) -> list[float]:
    """kappa 1 (the baseline) first, then the configured kappas in their order (training order)."""
    return [1.0] + [k for k in dict.fromkeys(_floats(cfg.kappas)) if k != 1.0]


def recorded_runs(results: Path) -> dict[str, set[tuple[float, int]]]:
    """env -> the (kappa, seed) of every run record in ``results`` (``<env>_kappa<k>_seed<s>.json``)."""
    out: dict[str, set[tuple[float, int]]] = {}
    for path in sorted(Path(results).glob("*_kappa*_seed*.json")):
        r = read_record(path)
        if {"env", "kappa", "seed"} <= set(r) and path.stem == record_name(r["env"], float(r["kappa"]), int(r["seed"])):
            out.setdefault(r["env"], set()).add((float(r["kappa"]), int(r["seed"])))
    return out


def stored_record(cfg: DictConfig, env: str, kappa: float, seed: int) -> dict | None:
    """The record of a run whose directory is not on this machine (a fresh clone): used as it is, when it was
    made with this invocation's protocol."""
    path = Path(cfg.results_dir) / f"{record_name(env, kappa, seed)}.json"
    if not path.is_file():
        return None
    record = read_record(path)
    return record if record.get("protocol") == protocol(cfg) else None


def env_records(cfg: DictConfig, env: str, seeds: list[int], kappas: list[float], *, train: bool,
                cases: EnvCases, train_kappas: list[float] | None = None) -> tuple[list[dict], list[str]]:
    """Records of ``env`` for (kappa, seed) (written to results_dir) and the missing runs with the reason.

    ``train``: train the missing runs of ``train_kappas`` (default: all of ``kappas``); the others are
    summarised from their run directories, or from their stored records where the directories are gone."""
    results = Path(cfg.results_dir)
    trainable = set(kappas if train_kappas is None else train_kappas)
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
            run, why = (base, None) if kappa == 1.0 else get_run(cfg, env, kappa, seed, train=train and kappa in trainable)
            if run is None:
                stored = stored_record(cfg, env, kappa, seed)
                if stored is not None:
                    records.append(stored)
                else:
                    missing.append(f"{env} kappa {kappa:g} seed {seed}: {why}")
                continue
            if pairs is not None and not report.same_data(pairs, run):
                raise RuntimeError(f"{run['source']} trained on another dataset than the pair record of {env}")
            stats = paired_statistics(base, run, solved, samples=int(cfg.bootstrap_samples))  # refuses unpaired runs
            path = results / f"{record_name(env, kappa, seed)}.json"
            old = read_record(path).get("ordering") if path.is_file() else None
            block = ordering(cfg, env, run, reference, cases, old)
            base_block = block if kappa == 1.0 else base_block
            if stats["not_solved_at_start"] is None:
                stats["not_solved_at_start"] = {"missing": why_pairs}
            record = {"env": env, "kappa": kappa, "seed": seed, "protocol": protocol(cfg), "source": run["source"],
                      "kappa1_source": base["source"], **stats,
                      "success": run["success"], "pairs": run["pairs"], "dataset": run["dataset"],
                      "condition_number": run["condition_number"], "count_above_mean": run["count_above_mean"],
                      "latent_dim": run["latent_dim"], "ordering": block,
                      "ordering_gap": report.checkpoint_ordering_gap(block, base_block, same=kappa == 1.0,
                                                                     samples=int(cfg.ranking.bootstrap_samples)),
                      "checkpoint_note": run["checkpoint_note"], "prediction_loss": run["prediction_loss"],
                      "steps": run["steps"], "train_minutes": run["train_minutes"], "train_note": run["train_note"],
                      "eval_minutes": run["eval_minutes"], "compute": run["compute"]}
            tables.write_json(record, path)
            records.append(record)
    return records, missing


def env_figure(cfg: DictConfig, env: str, s: dict, path: Path) -> Path:
    return report.kappa_sweep_figure(s, path, seeds=[int(x) for x in cfg.seeds], title=f"{env}, {cfg.preset.name} preset")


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
    # The summary covers every env and kappa with a record in results_dir; this invocation trains only its
    # `envs` x `kappas` (a run of one kappa or one env must not drop the others from summary.md).
    recorded = recorded_runs(results)
    envs = list(cfg.envs) + [e for e in sorted(recorded) if e not in cfg.envs]
    for env in envs:
        cases = EnvCases(cfg, env)
        own = kappas if env in cfg.envs else [1.0]
        extra = sorted({k for k, s in recorded.get(env, set()) if s in seeds and k not in own})
        records, missing = env_records(cfg, env, seeds, own + extra, train=bool(cfg.train) and env in cfg.envs,
                                       cases=cases, train_kappas=own)
        confirm, extra = {}, [s for s in confirm_seeds if s not in seeds]
        for kappa in flagged_kappas(records, alpha):  # the rule: rerun it (and use kappa 1) at confirm_seeds
            more, gone = env_records(cfg, env, extra, [1.0, kappa], train=bool(cfg.train) and env in cfg.envs,
                                     cases=cases)
            have = {(r["kappa"], r["seed"]) for r in records}
            records += [r for r in more if (r["kappa"], r["seed"]) not in have]
            missing += [m for m in gone if m not in missing]
            confirm[str(kappa)] = confirmation(records, kappa, seeds + extra, samples=samples, alpha=alpha)
        base = [r for r in records if r["kappa"] == 1.0 and r["seed"] == seeds[0]]
        s = {"records": records, "missing": missing, "confirmation": confirm,
             "best": best_kappa(records, seeds[0]), "kappa1_success": base[0]["success_rate"] if base else None,
             "paper": summary["paper"].get(env, {"kappas": paper_kappas, "success": [], "pairs": int(cfg.paper.pairs)})}
        s["readme_line"] = report.kappa_readme_line(env, s)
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
    report.check_overrides(cfg.train_overrides, "train_overrides", OWN_ARGUMENTS)
    check_planner_overrides(cfg.train_overrides)
    for k in _floats(cfg.kappas):
        if k < 1:
            raise ValueError(f"kappas must be >= 1 (1: LeWM), got {k:g}")
    if len(cfg.paper.success) and any(len(v) != len(cfg.paper.kappas) for v in cfg.paper.success.values()):
        raise ValueError("paper.success: one value per paper.kappas for every env")
    from hydra.core.hydra_config import HydraConfig

    if HydraConfig.initialized():  # env= would only pick a tuned file: the sweep's envs are `envs`
        for o in HydraConfig.get().overrides.task:
            if report.override_key(o) == "env":
                raise ValueError(f"{o}: kappa_sweep.py sweeps the envs of `envs` (e.g. 'envs=[pusht]'), not env=")


@hydra.main(config_path="configs", config_name="kappa_sweep", version_base=None)
def main(cfg: DictConfig) -> None:
    check_invocation(cfg)
    summary = sweep(cfg)
    print(summary_markdown(summary))
    print(f"wrote {cfg.results_dir}/summary.md, summary.json, the records and the figures")


if __name__ == "__main__":
    main()
