"""Arms (LeWM, AnisoWM, ...) compared, paired, over environments and training seeds.

    python recipes/compare.py                                   # cpu preset, the four envs, 3 seeds: LeWM vs AnisoWM
    python recipes/compare.py 'envs=[pusht]' 'seeds=[3072]'     # a subset
    python recipes/compare.py '+arms.frozen=["kappa=1","preset.model.name=frozen_encoder"]'   # a third arm
    python recipes/compare.py aggregate_only=true               # tables / figures / README from results/
    python recipes/compare.py aggregate_only=true results_dir=outputs/train_lewm/multirun/<time> readme=null

An arm is a list of ``recipes/train_lewm.py`` overrides (``arms``: name -> overrides, each setting kappa);
``baseline`` names the arm every other is compared with. Every run is one train_lewm.py process (data
collected once per env and shared; training; evaluation on ``num_pairs`` held-out pairs). All runs of an
env use the same dataset, episode split (``split_seed``) and pair seed, so every arm and seed plans the
*same* start/goal pairs and the comparison is paired. Order: one seed of every env (all arms) before the
next seed, so a partial sweep already covers every env. To spread the runs over a cluster instead, run them
as a hydra multirun of train_lewm.py and aggregate its records here (docs/reproduction.md).

After each run its record is written atomically to ``results_dir/runs/<env>_<arm>_seed<s>.json`` (an arm
of kappa alone: ``<env>_kappa<k>_seed<s>.json``); a finished run is skipped on rerun (and a killed training
resumes from its checkpoint). Before any run, every record of the invocation's envs is checked against the
invocation (preset, ``train_overrides``, ``num_pairs``, split, pair and data seeds, arms, the harder
variant): a record of other settings is refused, not reused. When all arms of an (env, seed) are done, the
latent-cost ordering diagnostic (J_enc, J_pred) runs on the baseline's and each arm's checkpoints; for the
first seed of PushT and Cube the local cost geometry, for TwoRoom the harder variant (``harder``).

After every step ``aniso_rl.eval.report.aggregate`` rebuilds the summary (``summary.json``, ``summary.md``,
``summary.png``) from the JSON files alone, labelled by the records, and the README's results block where
the records are the comparison it shows (``readme_table``); otherwise the block is left as it is.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from aniso_rl.eval import check_planner_overrides, report, tables
from aniso_rl.eval.report import read_record
from aniso_rl.validation import check_booleans

log = logging.getLogger("compare")
RECIPES = Path(__file__).parent


def arms(cfg: DictConfig) -> list[report.Arm]:
    return report.parse_arms(OmegaConf.to_container(cfg.arms))


def settings(cfg: DictConfig) -> dict:
    """What an invocation's runs of an env share besides their arm (what a reused record must match)."""
    return report.protocol_settings(preset=cfg.preset.name, train_overrides=cfg.train_overrides,
                                    num_pairs=cfg.num_pairs, split_seed=cfg.split_seed, pair_seed=cfg.pair_seed,
                                    data_seed=cfg.data_seed)


def summary_spec(cfg: DictConfig) -> report.SummarySpec:
    aggregate_only = bool(cfg.aggregate_only)
    return report.SummarySpec(
        arms=tuple(arms(cfg)), baseline=str(cfg.baseline), envs=() if aggregate_only else tuple(cfg.envs),
        seeds=() if aggregate_only else tuple(cfg.seeds), order_envs=tuple(cfg.summary_order.envs),
        order_seeds=tuple(cfg.summary_order.seeds), aggregate_only=aggregate_only,
        bootstrap_samples=int(cfg.bootstrap_samples), difficulty_bins=int(cfg.difficulty_bins),
        paper=OmegaConf.to_container(cfg.paper))


def _arms_text(arms: list[report.Arm]) -> str:
    return ", ".join(f"{a.name} ({' '.join(a.all_overrides)})" for a in arms)


def check_invocation(cfg: DictConfig) -> list[report.Arm]:
    """Everything a sweep can refuse before its first run (returns the arms): the arms and their baseline, the
    train overrides, the README, readable records, and every record of the invocation's envs against the
    invocation's settings (a record of other settings would be reused and paired with this invocation's runs)."""
    check_booleans(cfg, ["aggregate_only", "diagnostics.ranking"])  # "no" is a true string
    chosen = arms(cfg)
    summary_spec(cfg).baseline_arm()  # refuses a baseline that is no arm
    report.check_overrides(cfg.train_overrides, "train_overrides")
    for overrides in (cfg.train_overrides, *(a.overrides for a in chosen)):
        check_planner_overrides(overrides)
    if cfg.readme and not Path(cfg.readme).is_file():
        raise FileNotFoundError(f"readme={cfg.readme}: no such file from {Path.cwd()} (compare.py rewrites its results "
                                "block): run from the repository root, or pass readme=null")
    results = Path(cfg.results_dir)
    runs, harder = report.load_records(results, "runs"), report.load_records(results, "harder")
    if cfg.aggregate_only:
        return chosen  # nothing is run or reused: the records alone define the summary
    by_id = {a.id: a for a in chosen}
    for path, r in runs:
        if r["env"] not in cfg.envs:
            continue
        arm = report.record_arm(r)
        known = by_id.get(arm.id)
        if known is None or (known.kappa, known.overrides) != (arm.kappa, arm.overrides):
            what = f"a kappa {arm.kappa:g} run" if not arm.overrides else f"a run of arm {_arms_text([arm])}"
            raise RuntimeError(f"{path} is {what}, but this invocation's arms are {_arms_text(chosen)}: its summary "
                               "would mix them (use another results_dir)")
        if why := report.settings_mismatch(r, settings(cfg)):
            raise RuntimeError(f"{path} {why}: it would be reused and compared with this invocation's runs "
                               "(use another results_dir, or move it aside to rerun it)")
    for path, h in harder:
        if h["env"] in cfg.envs and h["env"] in cfg.harder:
            want = {"offset": int(cfg.harder[h["env"]].offset), "budget": int(cfg.harder[h["env"]].budget),
                    "num_pairs": int(cfg.num_pairs)}
            for field, value in report.harder_settings(h).items():
                if value is not None and value != want[field]:
                    raise RuntimeError(f"{path} was recorded with {field} {value!r}, but this invocation's harder "
                                       f"variant has {want[field]!r} (use another results_dir, or move it aside)")
    return chosen


def train_arguments(cfg: DictConfig, env: str, kappa: float, seed: int, out: Path, extra=()) -> list[str]:
    """The train_lewm.py arguments of one run (``extra``: an arm's or a lever's overrides, last)."""
    return report.train_arguments(env, preset=cfg.preset.name, split_seed=cfg.split_seed, num_pairs=cfg.num_pairs,
                                  pair_seed=cfg.pair_seed, kappa=kappa, seed=seed, out_dir=out, data_seed=cfg.data_seed,
                                  data_dir=cfg.data_dirs.get(env), train_overrides=cfg.train_overrides, extra=extra)


def _python(recipe: str, args: list[str]) -> None:
    report.run_script([sys.executable, str(RECIPES / recipe), *args])


def _common(cfg: DictConfig, env: str) -> list[str]:
    return [f"env={env}", f"preset={cfg.preset.name}", f"split_seed={cfg.split_seed}",
            f"preset.eval.num_pairs={cfg.num_pairs}", f"preset.eval.seed={cfg.pair_seed}"]


def run_dir(cfg: DictConfig, env: str, arm: report.Arm, seed: int) -> Path:
    return Path(cfg.out_dir) / report.run_name(env, arm, seed)


def train_and_evaluate(cfg: DictConfig, env: str, arm: report.Arm, seed: int) -> Path:
    """One train_lewm.py run (resumes if interrupted); returns its output directory."""
    out = run_dir(cfg, env, arm, seed)
    args = train_arguments(cfg, env, arm.kappa, seed, out, extra=arm.overrides)
    if not (out / "result.json").is_file() or not (out / "eval" / "evaluation.json").is_file():
        _python("train_lewm.py", args)
    else:
        report.check_run_arguments(out, args)
    return out


def checkpoints_present(cfg: DictConfig, env: str, seed: int, chosen: list[report.Arm]) -> bool:
    """Whether every arm's checkpoint (and its run result) of one (env, seed) is in ``out_dir``."""
    return all((run_dir(cfg, env, a, seed) / name).is_file() for a in chosen for name in ("model.pt", "result.json"))


def ranking_done(cfg: DictConfig, env: str, base: report.Arm, arm: report.Arm, seed: int) -> bool:
    folder = Path(cfg.results_dir) / "ranking"
    found = {p.stem: read_record(p) for p in (folder / f"{report.ranking_name(env, arm, seed)}.json",
                                              folder / f"{env}_seed{seed}.json") if p.is_file()}
    return report.find_ranking(found, env, base, arm, seed) is not None


def rank_diagnostic(cfg: DictConfig, env: str, base: report.Arm, arm: report.Arm, seed: int, runs: dict) -> dict:
    """J_enc / J_pred ordering of the baseline's and the arm's checkpoints of one seed; candidates from the
    dataset and from the evaluation rollouts of *other* seeds' runs (same pairs)."""
    out = Path(cfg.out_dir) / f"ranking_{report.ranking_name(env, arm, seed)}"
    if not (out / "ranking.json").is_file():
        others = [str(p) for p in sorted(Path(cfg.out_dir).glob(f"{env}_*_seed*/eval/rollouts.pt"))
                  if not p.parent.parent.name.endswith(f"_seed{seed}")]
        _python("rank_diagnostic.py", [
            f"env={env}", f"preset={cfg.preset.name}", f"baseline={run_dir(cfg, env, base, seed) / 'model.pt'}",
            f"treatment={run_dir(cfg, env, arm, seed) / 'model.pt'}", f"data_dir={runs['data_dir']}",
            f"split_seed={cfg.split_seed}", f"num_pairs={cfg.num_pairs}", f"preset.eval.seed={cfg.pair_seed}",
            f"out_dir={out}", "rollouts=[" + ",".join(others) + "]"])
    return json.loads((out / "ranking.json").read_text())


def local_cost(cfg: DictConfig, env: str, seed: int, chosen: list[report.Arm], runs: dict) -> dict:
    out = Path(cfg.out_dir) / f"local_cost_{env}_seed{seed}"
    if not (out / "local_cost.json").is_file():
        checkpoints = ", ".join(f"{label}: {run_dir(cfg, env, a, seed) / 'model.pt'}"
                                for a, label in zip(chosen, report.arm_labels(chosen)))
        _python("local_cost_geometry.py", [
            f"env={env}", f"preset={cfg.preset.name}", f"data_dir={runs['data_dir']}", f"split_seed={cfg.split_seed}",
            f"preset.eval.seed={cfg.pair_seed}", f"out_dir={out}", f"+checkpoints={{{checkpoints}}}"])
    return report.local_cost_record(out, cfg.results_dir, env, seed)


def harder_variant(cfg: DictConfig, env: str, arm: report.Arm, seed: int, runs: dict) -> dict:
    """Re-evaluate a trained model with a farther goal and a larger budget (same pairs' start rows)."""
    h = cfg.harder[env]
    out = run_dir(cfg, env, arm, seed) / f"eval_offset{h.offset}"
    if not (out / "evaluation.json").is_file():
        _python("evaluate.py", [
            *_common(cfg, env), f"checkpoint={run_dir(cfg, env, arm, seed) / 'model.pt'}", f"data_dir={runs['data_dir']}",
            f"env.eval_offset={h.offset}", f"env.eval_budget={h.budget}", f"out_dir={out}", "split_seed=null",
            *report.evaluation_overrides([*cfg.train_overrides, *arm.overrides])])
    return report.harder_record(out / "evaluation.json", env=env, arm=arm, seed=seed, offset=h.offset, budget=h.budget,
                                data_dir=runs["data_dir"])


def aggregate(cfg: DictConfig) -> dict:
    table = {"preset": str(cfg.readme_table.preset), "num_pairs": int(cfg.readme_table.num_pairs),
             "train_overrides": [str(o) for o in cfg.readme_table.train_overrides]}
    return report.aggregate(cfg.results_dir, summary_spec(cfg), out_dir=cfg.out_dir,
                            spectrum_evolution_env=str(cfg.spectrum_evolution_env), readme=cfg.readme or None,
                            readme_table=table)


def diagnostics(cfg: DictConfig, env: str, seed: int, chosen: list[report.Arm], info: dict) -> None:
    """The (env, seed)'s diagnostics not recorded yet, where the checkpoints of its runs are in ``out_dir``."""
    results = Path(cfg.results_dir)
    base = summary_spec(cfg).baseline_arm()
    todo = []
    ranked = [a for a in chosen if a.id != base.id and cfg.diagnostics.ranking
              and not ranking_done(cfg, env, base, a, seed)]
    if ranked:
        todo.append("ranking")
    if env in cfg.diagnostics.local_cost_envs and not (results / f"local_cost_{env}.json").is_file():
        todo.append("local cost")  # on the first seed whose checkpoints are here
    harder = [a for a in chosen if env in cfg.harder
              and not (results / "harder" / f"{report.run_name(env, a, seed)}.json").is_file()]
    if harder:
        todo.append("harder variant")
    if report.random_repeats_missing(results, env, cfg.random_repeats):
        todo.append("random repeats")
    if todo and not checkpoints_present(cfg, env, seed, chosen):
        log.warning("%s seed %s: %s skipped: the checkpoints of its recorded runs are not in %s",
                    env, seed, ", ".join(todo), cfg.out_dir)
        return
    for arm in ranked:
        tables.write_json(rank_diagnostic(cfg, env, base, arm, seed, info),
                          results / "ranking" / f"{report.ranking_name(env, arm, seed)}.json")
    if "local cost" in todo:
        tables.write_json(local_cost(cfg, env, seed, chosen, info), results / f"local_cost_{env}.json")
    if "random repeats" in todo:
        report.add_random_repeats(results, env, run_dir(cfg, env, base, seed), cfg.random_repeats)
    for arm in harder:
        tables.write_json(harder_variant(cfg, env, arm, seed, info), results / "harder" / f"{report.run_name(env, arm, seed)}.json")


@hydra.main(config_path="configs", config_name="compare", version_base=None)
def main(cfg: DictConfig) -> None:
    chosen = check_invocation(cfg)
    results = Path(cfg.results_dir)
    for sub in ("runs", "ranking", "harder", "pairs"):
        (results / sub).mkdir(parents=True, exist_ok=True)
    if not cfg.aggregate_only:
        for seed in cfg.seeds:
            for env in cfg.envs:
                info = {}
                for arm in chosen:
                    path = results / "runs" / f"{report.run_name(env, arm, seed)}.json"
                    out = run_dir(cfg, env, arm, seed)
                    if not path.is_file():  # recorded (perhaps on another machine, its checkpoints gone): not retrained
                        train_and_evaluate(cfg, env, arm, seed)
                        tables.write_json(report.record_run(
                            out, env=env, arm=arm, seed=seed, split_seed=cfg.split_seed, pair_seed=cfg.pair_seed,
                            data_seed=cfg.data_seed, train_overrides=cfg.train_overrides), path)
                    if (out / "result.json").is_file():
                        info["data_dir"] = json.loads((out / "result.json").read_text())["dataset"]
                        for label in (env, *([f"{env}_offset{cfg.harder[env].offset}"] if env in cfg.harder else [])):
                            report.check_pair_record(results, label, info["data_dir"])
                    aggregate(cfg)
                diagnostics(cfg, env, seed, chosen, info)
                aggregate(cfg)
    summary = aggregate(cfg)
    print(report.summary_markdown(summary))
    print(f"wrote {results}/summary.json, summary.md, summary.png")


if __name__ == "__main__":
    main()
