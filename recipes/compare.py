"""LeWM (kappa = 1) vs AnisoWM (kappa = 2), paired, over environments and training seeds.

    python recipes/compare.py                                   # cpu preset, the four envs, 3 seeds
    python recipes/compare.py 'envs=[pusht]' 'seeds=[3072]'     # a subset
    python recipes/compare.py aggregate_only=true               # tables / figures / README from results/

Every run is one ``recipes/train_lewm.py`` process (data collected once per env and shared; training;
evaluation on ``num_pairs`` held-out pairs). All runs of an env use the same dataset, the same episode
split (``split_seed``) and the same pair seed, so both kappas and every seed plan the *same* start/goal
pairs and the comparison is paired. Order: one seed of every env (both kappas) before the next seed, so a
partial sweep already covers every env.

After each run its small result (per-pair successes, rates, spectrum, losses, timings, and the settings
that define it: preset, train overrides, steps, pairs, seeds) is written atomically to
``results_dir/runs/<env>_kappa<k>_seed<s>.json``; a finished run is skipped on rerun (and a killed
training resumes from its checkpoint). Before any run, every record of the invocation's envs is checked
against the invocation (preset, ``train_overrides``, ``num_pairs``, split, pair and data seeds, kappas,
the harder variant): a record of other settings is refused, not reused. When both kappas of an (env,
seed) are done, the latent-cost ordering diagnostic (J_enc, J_pred) runs on the two checkpoints; for the
first seed of PushT and Cube the local cost geometry too, and for TwoRoom the harder variant (goal offset
and budget from ``harder``) is evaluated on the same checkpoints.

After every step the summary (``summary.json``, ``summary.md``, ``summary.png``) is regenerated from the
JSON files alone: its labels (preset, pair count, kappas, the harder variant's offset) are the records',
never this invocation's, and records that cannot be one comparison are refused with the two files and
the field named (runs of one env with other training or evaluation settings, two presets, pair counts or
treatment kappas in one ``results_dir``, two records of one env, kappa and seed, unreadable JSON). The
README's results block is rewritten only when the records are the comparison it shows (``readme_table``:
its preset, pair count and train overrides, every env and seed of ``summary_order``); otherwise it is left
as it is, with a warning, so a smoke or subset sweep never rewrites it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf

from aniso_rl.data.storage import load_dataset
from aniso_rl.eval import (check_planner_overrides, final_scalar, paired_bootstrap_gap, recorded_planner,
                           spectrum_evolution_from_log, start_outcomes, target_spectrum)
from aniso_rl.eval import plots, tables
from aniso_rl.eval.comparison import compare_paired, success_by_difficulty
from aniso_rl.eval.protocol import wilson_interval
from aniso_rl.validation import check_booleans

log = logging.getLogger("compare")
RECIPES = Path(__file__).parent
README_BEGIN, README_END = "<!-- compare:begin -->", "<!-- compare:end -->"


def run_name(env: str, kappa: float, seed: int) -> str:
    return f"{env}_kappa{kappa:g}_seed{seed}"


# train_lewm.py arguments compare.py (and lever.py) set for every run, and the setting that sets each instead:
# a train override of one of them would train another run than the record says (``kappa=2`` in both arms,
# an ``out_dir`` whose result is never found).
OWN_ARGUMENTS = {"env": "envs", "preset": "preset", "kappa": "kappas", "seed": "seeds", "split_seed": "split_seed",
                 "data_seed": "data_seed", "require_data_seed": None, "evaluate": None, "out_dir": "out_dir",
                 "data_dir": "data_dirs.<env>", "preset.eval.num_pairs": "num_pairs", "preset.eval.seed": "pair_seed"}


def override_key(item) -> str:
    """The config key a hydra override sets: ``preset.train.lr`` for ``+preset.train.lr=1e-2``."""
    key, sep, _ = str(item).partition("=")
    if not sep and not str(item).startswith("~"):
        raise ValueError(f"override {item!r} is not key=value")
    return key.strip().lstrip("+~").split("@", 1)[0]


def check_overrides(overrides, what: str, own: dict | None = None) -> None:
    """Refuse overrides of the arguments the recipe sets itself (``own``: key -> the recipe setting to use).

    Example:
        >>> check_overrides(["preset.train.steps=6", "workers=1"], "train_overrides")
        >>> check_overrides(["kappa=2"], "train_overrides")
        Traceback (most recent call last):
        ...
        ValueError: train_overrides sets kappa ('kappa=2'), which the recipe sets for every run: set kappas instead
    """
    own = OWN_ARGUMENTS if own is None else own
    for item in overrides:
        key = override_key(item)
        if key in own:
            hint = f"set {own[key]} instead" if own[key] else "it cannot be changed"
            raise ValueError(f"{what} sets {key} ({str(item)!r}), which the recipe sets for every run: {hint}")


def read_record(path: Path, required: tuple[str, ...] = ()) -> dict:
    """One JSON record of ``results_dir``; an unreadable one (empty, truncated, not an object, missing
    ``required`` keys) is refused with its path, not as a bare JSON error."""
    try:
        record = json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise RuntimeError(f"{path}: not a readable JSON record ({e}): restore it or move it aside") from e
    if not isinstance(record, dict):
        raise RuntimeError(f"{path}: not a JSON record (a {type(record).__name__}, not an object): restore it or "
                           "move it aside")
    missing = [k for k in required if k not in record]
    if missing:
        raise RuntimeError(f"{path}: a record without {', '.join(missing)}: restore it or move it aside")
    return record


RUN_KEYS = ("env", "kappa", "seed", "success", "success_rate", "success_ci", "num_pairs")


def invocation_settings(cfg: DictConfig) -> dict:
    """What an invocation's runs of an env share besides the kappa pair (what a reused record must match)."""
    return {"preset": str(cfg.preset.name), "train_overrides": [str(o) for o in cfg.train_overrides],
            "num_pairs": int(cfg.num_pairs), "split_seed": int(cfg.split_seed), "pair_seed": int(cfg.pair_seed),
            "data_seed": int(cfg.data_seed)}


def settings_mismatch(record: dict, cfg: DictConfig) -> str | None:
    """How a run record's settings differ from this invocation's (``None``: they agree). A setting the record
    does not hold (written before records carried it) agrees, except train overrides: a record without them
    cannot be told from a run of this invocation's non-empty ones.

    Example:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"preset": {"name": "cpu"}, "train_overrides": ["preset.train.steps=6"],
        ...                         "num_pairs": 4, "split_seed": 0, "pair_seed": 0, "data_seed": 3072})
        >>> record = {"preset": {"name": "cpu"}, "train_overrides": ["preset.train.steps=30"], "num_pairs": 4}
        >>> settings_mismatch(record, cfg)
        "was recorded with train_overrides ['preset.train.steps=30'], but this invocation's train_overrides is ['preset.train.steps=6']"
        >>> settings_mismatch({**record, "train_overrides": ["preset.train.steps=6"]}, cfg) is None
        True
    """
    have = {"preset": (record.get("preset") or {}).get("name"), "train_overrides": record.get("train_overrides"),
            "num_pairs": record.get("num_pairs"), "split_seed": record.get("split_seed"),
            "pair_seed": record.get("pair_seed"), "data_seed": (record.get("dataset") or {}).get("seed")}
    for field, value in invocation_settings(cfg).items():
        got = have[field]
        if got is None:
            if field == "train_overrides" and value:
                return (f"records no train_overrides (written before records carried them), but this invocation's "
                        f"train_overrides is {value}")
            continue
        if got != value:
            return f"was recorded with {field} {got!r}, but this invocation's {field} is {value!r}"
    return None


def run_settings(record: dict) -> dict:
    """The training and evaluation settings of a run record that every run of its env must share (``None``:
    not recorded, agrees with any). Bookkeeping (logging and checkpoint intervals, the first process's
    ``preset.eval``) is left out; ``precision`` is the dtype it resolved to (``auto`` without a ``compute``
    block: unknown); ``planner`` is the planner with every option (an older record's ``cem`` budget: CEM
    with it, the same value as a newer record's CEM of that budget)."""
    preset = record.get("preset") or {}
    train = {k: v for k, v in (preset.get("train") or {}).items() if k not in ("log_every", "checkpoint_every")}
    dtype = (record.get("compute") or {}).get("dtype") or {"fp32": "float32", "bf16": "bfloat16"}.get(preset.get("precision"))
    return {"preset": preset.get("name"), "train_overrides": record.get("train_overrides"), "steps": record.get("steps"),
            "num_pairs": record.get("num_pairs"), "split_seed": record.get("split_seed"),
            "pair_seed": record.get("pair_seed"), "resolution": preset.get("resolution"),
            "episodes": (preset.get("data") or {}).get("episodes"), "model": preset.get("model"),
            "train": train or None, "precision": dtype,
            "planner": None if (planner := recorded_planner(record)) is None else planner.as_dict()}


def harder_settings(record: dict) -> dict:
    """A harder-variant record's goal offset and budget (from its ``variant`` text where it predates the
    fields) and its pair count."""
    offset, budget = record.get("offset"), record.get("budget")
    if offset is None and (m := re.fullmatch(r"offset (\d+), budget (\d+)", str(record.get("variant", "")))):
        offset, budget = int(m[1]), int(m[2])
    return {"offset": offset, "budget": budget, "num_pairs": record.get("num_pairs")}


def _disagreement(named: list[tuple[Path, dict]], settings, what: str) -> None:
    """Refuse records (``named``: (path, record)) whose ``settings`` differ in a field both record."""
    first: dict[str, tuple[Path, str]] = {}
    for path, record in named:
        for field, value in settings(record).items():
            if value is None:
                continue
            text = json.dumps(value, sort_keys=True)
            if field not in first:
                first[field] = (path, text)
            elif first[field][1] != text:
                raise RuntimeError(f"{first[field][0]} and {path} differ in {field} ({first[field][1]} vs {text}): "
                                   f"{what} (move one aside, or rerun it with the other's settings)")


def load_records(results: Path, kind: str = "runs") -> list[tuple[Path, dict]]:
    """The run (``kind="runs"``) or harder-variant (``"harder"``) records of ``results_dir`` with their paths,
    checked to be one comparison: each named for its env, kappa and seed and the only one of them; the runs of
    one env on the same training and evaluation settings (``run_settings``; harder variants: the same goal
    offset, budget and pairs); one preset, one pair count and one treatment kappa (besides LeWM's 1) in all."""
    named = [(p, read_record(p, RUN_KEYS)) for p in sorted((Path(results) / kind).glob("*.json"))]
    seen: dict[tuple, Path] = {}
    for path, r in named:
        key = (r["env"], float(r["kappa"]), int(r["seed"]))
        if key in seen:
            raise RuntimeError(f"{seen[key]} and {path} both record {r['env']} kappa {r['kappa']:g} seed {r['seed']}: "
                               "a duplicate (keep one)")
        seen[key] = path
    for key, path in seen.items():
        r = dict(zip(("env", "kappa", "seed"), key))
        if path.stem != run_name(*key):
            raise RuntimeError(f"{path} records {r['env']} kappa {r['kappa']:g} seed {r['seed']}, whose record is "
                               f"{run_name(*key)}.json: rename it or move it aside")
    settings = run_settings if kind == "runs" else harder_settings
    for env in dict.fromkeys(r["env"] for _, r in named):
        _disagreement([(p, r) for p, r in named if r["env"] == env], settings,
                      f"the {kind} of {env} must share their settings to be compared")
    across = (lambda r: {"preset": run_settings(r)["preset"], "num_pairs": r["num_pairs"]}) if kind == "runs" else \
        (lambda r: {"num_pairs": r["num_pairs"]})
    _disagreement(named, across, "one summary is one preset and one pair count")
    treatments = {}
    for path, r in named:
        if float(r["kappa"]) != 1.0:
            treatments.setdefault(float(r["kappa"]), path)
    if len(treatments) > 1:
        (k1, p1), (k2, p2) = list(treatments.items())[:2]
        raise RuntimeError(f"{p1} and {p2} differ in kappa ({k1:g} vs {k2:g}): one summary compares LeWM (kappa 1) "
                           "with one AnisoWM kappa (use another results_dir per kappa)")
    return named


def check_kappas(kappas) -> tuple[float, float]:
    if len(kappas) != 2 or float(kappas[0]) != 1.0 or float(kappas[1]) == 1.0:
        raise ValueError(f"kappas must be [1, k] with k != 1 (LeWM first, then AnisoWM), got {list(kappas)}")
    return 1.0, float(kappas[1])


def check_invocation(cfg: DictConfig) -> None:
    """Everything a sweep can refuse before its first run: the kappa pair, the train overrides, the README,
    readable records, and every record of the invocation's envs against the invocation's settings (a record
    of other settings would be reused and paired with this invocation's runs)."""
    check_booleans(cfg, ["aggregate_only", "diagnostics.ranking"])  # "no" is a true string
    check_kappas(cfg.kappas)
    check_overrides(cfg.train_overrides, "train_overrides")
    check_planner_overrides(cfg.train_overrides)
    if cfg.readme and not Path(cfg.readme).is_file():
        raise FileNotFoundError(f"readme={cfg.readme}: no such file from {Path.cwd()} (compare.py rewrites its results "
                                "block): run from the repository root, or pass readme=null")
    results = Path(cfg.results_dir)
    runs, harder = load_records(results, "runs"), load_records(results, "harder")
    if cfg.aggregate_only:
        return  # nothing is run or reused: the records alone define the summary
    kappas = [float(k) for k in cfg.kappas]
    for path, r in runs:
        if r["env"] not in cfg.envs:
            continue
        if float(r["kappa"]) not in kappas:
            raise RuntimeError(f"{path} is a kappa {r['kappa']:g} run, but this invocation's kappas are {kappas}: "
                               "its summary would mix them (use another results_dir)")
        if why := settings_mismatch(r, cfg):
            raise RuntimeError(f"{path} {why}: it would be reused and compared with this invocation's runs "
                               "(use another results_dir, or move it aside to rerun it)")
    for path, h in harder:
        if h["env"] in cfg.envs and h["env"] in cfg.harder:
            want = {"offset": int(cfg.harder[h["env"]].offset), "budget": int(cfg.harder[h["env"]].budget),
                    "num_pairs": int(cfg.num_pairs)}
            for field, value in harder_settings(h).items():
                if value is not None and value != want[field]:
                    raise RuntimeError(f"{path} was recorded with {field} {value!r}, but this invocation's harder "
                                       f"variant has {want[field]!r} (use another results_dir, or move it aside)")


def train_arguments(cfg: DictConfig, env: str, kappa: float, seed: int, out: Path, extra=()) -> list[str]:
    """The train_lewm.py arguments of one run (``extra``: a lever's overrides, last)."""
    data = [f"data_dir={cfg.data_dirs[env]}"] if env in cfg.data_dirs else []
    return [*_common(cfg, env), f"kappa={kappa}", f"seed={seed}", f"out_dir={out}", f"data_seed={cfg.data_seed}",
            "require_data_seed=true", "evaluate=true", *data, *(str(o) for o in cfg.train_overrides),
            *(str(o) for o in extra)]


def check_run_arguments(run_dir: Path, args: list[str]) -> None:
    """Refuse a finished run directory whose last train_lewm.py process had other arguments than ``args``
    (its result would be recorded under this invocation's settings); paths (``out_dir``, ``data_dir``: the
    dataset is identified by its checksums) are not compared, and a directory without hydra records passes."""
    records = sorted(Path(run_dir).glob("hydra/*/.hydra/overrides.yaml"))
    if not records:
        return
    keep = lambda items: [str(a) for a in items if not str(a).startswith(("out_dir=", "data_dir="))]
    ran = keep(OmegaConf.load(records[-1]))
    if ran != keep(args):
        raise RuntimeError(f"{run_dir} holds a finished run of other arguments ({' '.join(ran)}) than this "
                           f"invocation's ({' '.join(keep(args))}): move it aside to train it anew")


def _python(recipe: str, args: list[str]) -> None:
    cmd = [sys.executable, str(RECIPES / recipe), *args]
    log.info("%s", " ".join(cmd[1:]))
    subprocess.run(cmd, check=True)


def _common(cfg: DictConfig, env: str) -> list[str]:
    return [f"env={env}", f"preset={cfg.preset.name}", f"split_seed={cfg.split_seed}",
            f"preset.eval.num_pairs={cfg.num_pairs}", f"preset.eval.seed={cfg.pair_seed}"]


def train_and_evaluate(cfg: DictConfig, env: str, kappa: float, seed: int) -> Path:
    """One train_lewm.py run (resumes if interrupted); returns its output directory."""
    out = Path(cfg.out_dir) / run_name(env, kappa, seed)
    args = train_arguments(cfg, env, kappa, seed, out)
    if not (out / "result.json").is_file() or not (out / "eval" / "evaluation.json").is_file():
        _python("train_lewm.py", args)
    else:
        check_run_arguments(out, args)
    return out


def record_run(cfg: DictConfig, env: str, kappa: float, seed: int, run_dir: Path) -> dict:
    """The small JSON result of one run (what is committed; the checkpoints are not)."""
    result = json.loads((run_dir / "result.json").read_text())
    dataset = dataset_identity(result["dataset"])
    if dataset["seed"] != int(cfg.data_seed):
        raise RuntimeError(f"{run_dir.name} trained on {result['dataset']}, collected with seed {dataset['seed']}, but "
                           f"this comparison's data_seed is {cfg.data_seed}: every run of an env must train on the same "
                           "data (move that dataset aside, or pass data_dirs / data_seed)")
    ev = json.loads((run_dir / "eval" / "evaluation.json").read_text())
    per_pair = sorted(ev["per_pair"], key=lambda r: r["pair"])
    metrics = run_dir / "metrics.csv"
    record = {
        "env": env, "kappa": kappa, "seed": seed, "split_seed": int(cfg.split_seed), "pair_seed": int(cfg.pair_seed),
        "success_rate": ev["success_rate"], "success_ci": ev["success_ci"], "num_pairs": ev["num_pairs"],
        "random_success_rate": ev.get("random", {}).get("success_rate"),
        "success": [int(r["success"]) for r in per_pair],
        "first_success_step": [int(r["first_success_step"]) for r in per_pair],
        "pairs": [[int(r["start_row"]), int(r["goal_row"])] for r in per_pair],
        "dataset": dataset, "steps": result["steps"],
        # a resumed run's process timed only its own steps: no per-run training time then
        "train_seconds": None if result.get("resumed_at_step") else result["train_seconds"],
        "eval_seconds": ev.get("seconds"), "seconds_per_plan": ev.get("seconds_per_plan"),
        "prediction_loss": final_scalar(metrics, "loss_prediction", last=10),
        "fit": result.get("prediction_loss"),  # eval-mode loss on training vs held-out clips (newer runs)
        "planner": _planner_block(ev.get("config", {})),  # the planner and its options, precision
        "compute": result.get("compute"),  # the machine and the dtype `auto` resolved to (newer runs)
        "preset": run_preset(run_dir),
        "train_overrides": [str(o) for o in cfg.train_overrides],  # what defines the run beside its preset
    }
    if result.get("resumed_at_step"):
        record["train_note"] = (f"resumed at step {result['resumed_at_step']}: {result['steps'] - result['resumed_at_step']} "
                                f"steps trained in {result['train_seconds']:.0f} s in this process")
    if kappa > 1:
        spec = target_spectrum(run_dir / "checkpoint.pt")
        evo = spectrum_evolution_from_log(run_dir / "target_spectrum.jsonl")
        keep = np.unique(np.linspace(0, len(evo.steps) - 1, min(len(evo.steps), 41)).round().astype(int))
        record["spectrum"] = {"variances": spec.variances.tolist(), "count_above_mean": spec.count_above_mean,
                              "condition_number": spec.condition_number,
                              "evolution": {"steps": evo.steps[keep].tolist(),
                                            "counts_above_mean": evo.counts_above_mean[keep].tolist(),
                                            "condition_numbers": evo.condition_numbers[keep].tolist()}}
    return record


def _planner_block(config: dict) -> dict | None:
    """An evaluation config's planner block; an evaluation written before planners had names: its CEM budget."""
    if config.get("planner"):
        return config["planner"]
    return {"name": "cem", **config["cem"]} if config.get("cem") else None


def evaluation_overrides(overrides) -> list[str]:
    """The train overrides that set the evaluation's planner (``planner``, ``planner.*``, ``preset.planning.*``):
    a re-evaluation of the run's checkpoint (the harder variant) plans with the run's planner.

    Example:
        >>> evaluation_overrides(["planner=icem", "preset.train.steps=6", "preset.planning.optim_steps=3"])
        ['planner=icem', 'preset.planning.optim_steps=3']
    """
    keys = [(str(o), override_key(o)) for o in overrides]
    return [o for o, k in keys if k.split(".")[0] == "planner" or k.startswith("preset.planning.")
            or k == "preset.planning"]


def dataset_identity(path: str | os.PathLike) -> dict:
    """The seed a dataset was collected with and a SHA-256 of its column checksums: two runs with equal
    ``sha256`` trained on identical rows, so their evaluation pairs are the same states."""
    meta = json.loads((Path(path) / "meta.json").read_text())
    columns = meta.get("checksums", {}).get("columns")
    if not columns:
        raise RuntimeError(f"{path} has no column checksums (a format-1 dataset): recollect it")
    digest = hashlib.sha256(json.dumps(columns, sort_keys=True).encode()).hexdigest()
    return {"seed": int(meta["seed"]), "sha256": digest}


def same_data(*records: dict | None) -> bool:
    """Whether the records (runs or pair records) are on the same dataset; records written before the
    dataset was recorded count as compatible (nothing to compare)."""
    known = {r["dataset"]["sha256"] for r in records if r and r.get("dataset")}
    return len(known) <= 1


def run_preset(run_dir: Path) -> dict | None:
    """The preset the run was trained with (its first hydra folder's resolved config): provenance."""
    configs = sorted((run_dir / "hydra").glob("*/.hydra/config.yaml"))
    if not configs:
        return None
    return OmegaConf.to_container(OmegaConf.load(configs[0]).preset, resolve=False)


def rank_diagnostic(cfg: DictConfig, env: str, seed: int, runs: dict) -> dict | None:
    """J_enc / J_pred ordering of the kappa-1 and kappa-2 checkpoints of one seed; candidates from the
    dataset and from the evaluation rollouts of *other* seeds' runs (same pairs)."""
    out = Path(cfg.out_dir) / f"ranking_{env}_seed{seed}"
    if not (out / "ranking.json").is_file():
        base, treat = (Path(cfg.out_dir) / run_name(env, k, seed) for k in cfg.kappas)
        others = [str(p) for p in sorted(Path(cfg.out_dir).glob(f"{env}_kappa*_seed*/eval/rollouts.pt"))
                  if not p.parent.parent.name.endswith(f"_seed{seed}")]
        _python("rank_diagnostic.py", [
            f"env={env}", f"preset={cfg.preset.name}", f"baseline={base / 'model.pt'}",
            f"treatment={treat / 'model.pt'}", f"data_dir={runs['data_dir']}", f"split_seed={cfg.split_seed}",
            f"num_pairs={cfg.num_pairs}", f"preset.eval.seed={cfg.pair_seed}", f"out_dir={out}",
            "rollouts=[" + ",".join(others) + "]"])
    return json.loads((out / "ranking.json").read_text())


def checkpoints_present(cfg: DictConfig, env: str, seed: int) -> bool:
    """Whether both kappas' checkpoints (and their run results) of one (env, seed) are in ``out_dir``."""
    return all((Path(cfg.out_dir) / run_name(env, float(k), seed) / name).is_file()
               for k in cfg.kappas for name in ("model.pt", "result.json"))


def local_cost(cfg: DictConfig, env: str, seed: int, runs: dict) -> dict:
    out = Path(cfg.out_dir) / f"local_cost_{env}_seed{seed}"
    if not (out / "local_cost.json").is_file():
        base, treat = (Path(cfg.out_dir) / run_name(env, k, seed) / "model.pt" for k in cfg.kappas)
        _python("local_cost_geometry.py", [
            f"env={env}", f"preset={cfg.preset.name}", f"data_dir={runs['data_dir']}", f"split_seed={cfg.split_seed}",
            f"preset.eval.seed={cfg.pair_seed}", f"out_dir={out}", f"+checkpoints={{LeWM: {base}, AnisoWM: {treat}}}"])
    shutil.copy(out / "local_cost.png", Path(cfg.results_dir) / f"local_cost_{env}.png")
    return {"seed": seed, **json.loads((out / "local_cost.json").read_text())}


def harder_variant(cfg: DictConfig, env: str, kappa: float, seed: int, runs: dict) -> dict:
    """Re-evaluate a trained model with a farther goal and a larger budget (same pairs' start rows)."""
    h = cfg.harder[env]
    out = Path(cfg.out_dir) / run_name(env, kappa, seed) / f"eval_offset{h.offset}"
    if not (out / "evaluation.json").is_file():
        _python("evaluate.py", [
            *_common(cfg, env), f"checkpoint={Path(cfg.out_dir) / run_name(env, kappa, seed) / 'model.pt'}",
            f"data_dir={runs['data_dir']}", f"env.eval_offset={h.offset}", f"env.eval_budget={h.budget}",
            f"out_dir={out}", "split_seed=null", *evaluation_overrides(cfg.train_overrides)])
    ev = json.loads((out / "evaluation.json").read_text())
    per_pair = sorted(ev["per_pair"], key=lambda r: r["pair"])
    return {"env": env, "variant": f"offset {h.offset}, budget {h.budget}", "offset": int(h.offset),
            "budget": int(h.budget), "kappa": kappa, "seed": seed, "dataset": dataset_identity(runs["data_dir"]),
            "success_rate": ev["success_rate"], "success_ci": ev["success_ci"], "num_pairs": ev["num_pairs"],
            "random_success_rate": ev.get("random", {}).get("success_rate"),
            "success": [int(r["success"]) for r in per_pair]}


def pair_record(env: str, evaluation: Path, data_dir: str | os.PathLike) -> dict:
    """What the evaluation pairs of an env are (shared by every run of it): their rows, each pair's outcome
    before any action and whether it is already solved there, and the random policy's per-pair success.

    ``evaluation``: one run's ``evaluation.json`` (the pairs and the random baseline are the same in all
    runs of the env). Solved-at-start pairs succeed for any policy that leaves the scene alone (a quarter
    of Cube's pairs: the block rests during much of the data policy's cycle), so the summary also reports
    success on the other pairs.
    """
    ev = json.loads(Path(evaluation).read_text())
    per_pair = sorted(ev["per_pair"], key=lambda r: r["pair"])
    rows = np.array([[r["start_row"], r["goal_row"]] for r in per_pair], dtype=np.int64)
    state = load_dataset(data_dir, verify=False).rows["state"]
    outcome, solved = start_outcomes(env, state[rows[:, 0]].numpy(), state[rows[:, 1]].numpy())
    rnd = ev.get("random", {}).get("per_pair_success")
    return {"env": env, "dataset": dataset_identity(data_dir), "pairs": rows.tolist(), "start_outcome": outcome.tolist(),
            "solved_at_start": solved.astype(int).tolist(),
            "random_success": None if rnd is None else [int(x) for x in rnd]}


def ensure_pair_records(cfg: DictConfig) -> None:
    """Write ``results_dir/pairs/<label>.json`` for every env (and harder variant) with results but no record
    yet, from a run's evaluation in ``out_dir`` and its dataset; skipped (with a warning) where those are gone."""
    results, out = Path(cfg.results_dir), Path(cfg.out_dir)
    wanted = {r["env"]: (run_name(r["env"], r["kappa"], r["seed"]), "eval") for _, r in load_records(results, "runs")}
    for _, h in load_records(results, "harder"):
        offset = harder_settings(h)["offset"]  # the record's variant, not this invocation's
        if offset is not None:
            wanted.setdefault(f"{h['env']}_offset{offset}", (run_name(h["env"], h["kappa"], h["seed"]), f"eval_offset{offset}"))
    for label, (run, sub) in wanted.items():
        path = results / "pairs" / f"{label}.json"
        evaluation, result = out / run / sub / "evaluation.json", out / run / "result.json"
        if path.is_file():
            continue
        if not (evaluation.is_file() and result.is_file()):
            log.warning("no pair record for %s: %s is missing", label, evaluation)
            continue
        env = label.split("_offset")[0]
        tables.write_json(pair_record(env, evaluation, json.loads(result.read_text())["dataset"]), path)


def add_random_repeats(cfg: DictConfig, env: str, seed: int) -> None:
    """Run the random policy with seeds 1..``random_repeats`` on the env's pairs (on the (env, seed) LeWM run's
    evaluation setup) and add them to the pair record: its one episode per pair (seed 0, the evaluation's)
    leaves a rarely successful baseline uncertain (Cube: 8 of 153 pairs, Wilson [2.7, 10.0] %)."""
    from aniso_rl.eval import EvaluationConfig, random_policy_success

    path = Path(cfg.results_dir) / "pairs" / f"{env}.json"
    record = read_record(path)
    run_dir = Path(cfg.out_dir) / run_name(env, float(cfg.kappas[0]), seed)
    c = json.loads((run_dir / "eval" / "evaluation.json").read_text())["config"]
    config = EvaluationConfig.from_record(c, parallel=False)
    seeds = [s for s in range(1, int(cfg.random_repeats) + 1) if s != c["seed"]]
    log.info("%s: the random policy with seeds %s on the %d pairs", env, seeds, c["num_pairs"])
    rnd = random_policy_success(run_dir / "model.pt", c["dataset_path"], config, env_name=c["env"], seeds=seeds)
    if rnd["pairs"] != record["pairs"]:
        raise RuntimeError(f"{path}: the random repeats drew other pairs than the record's (another split or pair seed)")
    record["random_repeats"] = {"seeds": rnd["seeds"], "success": [[int(x) for x in row] for row in rnd["success"]]}
    tables.write_json(record, path)


def random_repeats_missing(cfg: DictConfig, env: str) -> bool:
    path = Path(cfg.results_dir) / "pairs" / f"{env}.json"
    if int(cfg.random_repeats) < 1 or not path.is_file():
        return False
    have = read_record(path).get("random_repeats", {}).get("seeds", [])
    return len(have) < int(cfg.random_repeats)


def pair_states_match(record: dict, data_dir: str | os.PathLike) -> tuple[bool, float]:
    """Whether the dataset at ``data_dir`` holds a pair record's states at its pairs' rows: the start
    outcomes recomputed from its states equal the record's (relative 1e-12), and the largest difference.
    True as well of the same episodes rendered at another resolution (the resolution changes only the
    pixels: tests/data/test_collection.py), whose pairs are the same tasks."""
    rows = np.asarray(record["pairs"], dtype=np.int64)
    state = load_dataset(data_dir, verify=False).rows["state"]
    if rows.size and int(rows.max()) >= len(state):
        return False, float("inf")
    outcome, _ = start_outcomes(record["env"], state[rows[:, 0]].numpy(), state[rows[:, 1]].numpy())
    largest = float(np.abs(outcome - np.asarray(record["start_outcome"])).max()) if rows.size else 0.0
    return bool(np.allclose(outcome, record["start_outcome"], rtol=1e-12, atol=0)), largest


def check_pair_record(results: Path, label: str, data_dir: str | os.PathLike) -> None:
    """Refuse a pair record made from another dataset than ``data_dir``'s (a regenerated dataset, or one
    collected with another seed: its rows are other states). A record written before records carried
    their dataset is checked by recomputing its start outcomes, and then given the dataset's identity."""
    path = results / "pairs" / f"{label}.json"
    if not path.is_file():
        return
    record, identity = read_record(path), dataset_identity(data_dir)
    if "dataset" in record:
        if record["dataset"]["sha256"] != identity["sha256"]:
            raise RuntimeError(f"{path} was made from another dataset than {data_dir}: every run of an env must "
                               "train and plan on the same data")
        return
    match, largest = pair_states_match(record, data_dir)
    if not match:
        raise RuntimeError(f"{path}: its pairs' start outcomes differ from {data_dir}'s (largest difference "
                           f"{largest:.3g}): another dataset")
    tables.write_json({"env": record["env"], "dataset": identity, **record}, path)


def _on_record_pairs(pool: list[dict], record: dict | None) -> bool:
    """Whether every run of ``pool`` planned the pair record's pairs, in its order."""
    # harder-variant results carry no rows of their own: their evaluation is the record's, in its pair order
    return record is not None and all(r.get("pairs", record["pairs"]) == record["pairs"]
                                      and len(r["success"]) == len(record["pairs"]) for r in pool)


def _random_episodes(record: dict) -> list | None:
    """The random policy's per-pair successes: the evaluation's episode (policy seed 0) and the repeats'
    (seeds 1..R), one episode per pair and seed."""
    rnd = record.get("random_success")
    return None if rnd is None else [rnd, *record.get("random_repeats", {}).get("success", [])]


def by_difficulty(pool_a: list[dict], pool_b: list[dict], record: dict | None, bins: int) -> list[dict] | None:
    """Both kappas' and the random policy's success (pooled over the seeds) in quantile bins of the pairs'
    start outcome (how far each start is from its goal: 1 = the success boundary); ``None`` without a
    matching pair record."""
    if not _on_record_pairs(pool_a + pool_b, record) or "start_outcome" not in record:
        return None
    outcomes = {"LeWM": [r["success"] for r in pool_a], "AnisoWM": [r["success"] for r in pool_b]}
    if (rnd := _random_episodes(record)) is not None:
        outcomes["random"] = rnd
    return success_by_difficulty(record["start_outcome"], outcomes, bins=min(int(bins), len(record["pairs"])))


def unsolved_at_start(pool_a: list[dict], pool_b: list[dict], record: dict | None) -> dict | None:
    """Success of both kappas (pooled over the seeds) and of the random policy on the pairs *not* solved
    at the start; ``None`` without a matching pair record."""
    if not _on_record_pairs(pool_a + pool_b, record):
        return None
    keep = ~np.asarray(record["solved_at_start"], dtype=bool)
    if not keep.any():
        return {"solved_at_start": 1.0, "num_pairs": 0, "LeWM": None, "AnisoWM": None, "random": None}

    def rate(outcomes: list) -> dict:  # pooled over the seeds; Wilson 95 % interval of the pooled episodes
        hits = np.concatenate([np.asarray(o, dtype=bool)[keep] for o in outcomes])
        return {"rate": float(hits.mean()), "ci": list(wilson_interval(int(hits.sum()), int(hits.size)))}

    rnd = _random_episodes(record)
    return {"solved_at_start": float(1 - keep.mean()), "num_pairs": int(keep.sum()),
            "LeWM": rate([r["success"] for r in pool_a]), "AnisoWM": rate([r["success"] for r in pool_b]),
            "random": None if rnd is None else {**rate(rnd), "seeds": len(rnd)}}


def _load(results: Path, pattern: str) -> dict[str, dict]:
    return {p.stem: read_record(p) for p in sorted(results.glob(pattern))}


def summarize(cfg: DictConfig) -> dict:
    """Paired statistics per env (and variant) from the committed JSON results only: the preset, pair count,
    kappas and harder-variant offsets are the records' (``load_records`` refuses records that disagree)."""
    results = Path(cfg.results_dir)
    runs = [r for _, r in load_records(results, "runs")]
    harder = [r for _, r in load_records(results, "harder")]
    ranking, records = _load(results, "ranking/*.json"), _load(results, "pairs/*.json")
    k0 = 1.0
    k1 = next((float(r["kappa"]) for r in runs + harder if float(r["kappa"]) != k0), None)
    # Every recorded env and seed, not only this invocation's (a subset run must not shrink the summary):
    # the configured ones (those being run; none for aggregate_only) and those found in results_dir.
    configured_envs, configured_seeds = ([], []) if cfg.aggregate_only else (cfg.envs, cfg.seeds)
    envs = _in_summary_order(cfg.summary_order.envs, configured_envs, [r["env"] for r in runs])
    all_seeds = _in_summary_order(cfg.summary_order.seeds, configured_seeds, [r["seed"] for r in runs + harder])
    offsets = {r["env"]: harder_settings(r)["offset"] for r in harder}
    rows = []
    for label, pool, record in [(e, [r for r in runs if r["env"] == e], records.get(e)) for e in envs] + \
            [(f"{e} ({offsets[e]}-step goal)", [r for r in harder if r["env"] == e], records.get(f"{e}_offset{offsets[e]}"))
             for e in _in_summary_order(cfg.summary_order.envs, [], list(offsets))]:
        by = {(r["kappa"], r["seed"]): r for r in pool}
        seeds = [s for s in all_seeds if (k0, s) in by and (k1, s) in by]
        unpaired = [s for s in seeds if not same_data(by[(k0, s)], by[(k1, s)])]
        if unpaired:
            log.warning("%s: the two kappas of seed(s) %s trained on different datasets: left out", label, unpaired)
            seeds = [s for s in seeds if s not in unpaired]
        if record is not None and not same_data(record, *(by[(k, s)] for k in (k0, k1) for s in seeds)):
            log.warning("%s: the pair record is of another dataset than the runs: no solved-at-start table", label)
            record = None
        if not seeds:
            continue
        a = np.array([by[(k0, s)]["success"] for s in seeds], dtype=bool)
        b = np.array([by[(k1, s)]["success"] for s in seeds], dtype=bool)
        c = compare_paired(a, b, num_samples=int(cfg.bootstrap_samples), seed=0)
        ranked = [ranking[f"{label}_seed{s}"]["comparison"] for s in seeds if f"{label}_seed{s}" in ranking]
        rows.append({"env": label, "seeds": seeds, "comparison": c.to_dict(), "unpaired_seeds": unpaired,
                     "random_success_rate": float(np.mean([by[(k1, s)]["random_success_rate"] or 0 for s in seeds])),
                     "count_above_mean": [by[(k1, s)].get("spectrum", {}).get("count_above_mean") for s in seeds],
                     "latent_dim": next((len(by[(k1, s)]["spectrum"]["variances"]) for s in seeds
                                         if "spectrum" in by[(k1, s)]), None),
                     "prediction_loss": {str(k): [by[(k, s)].get("prediction_loss") for s in seeds] for k in (k0, k1)},
                     "train_minutes": _mean_minutes([by[(k, s)].get("train_seconds") for k in (k0, k1) for s in seeds]),
                     "ranking": ordering_gaps(ranked),
                     "unsolved_at_start": unsolved_at_start([by[(k0, s)] for s in seeds], [by[(k1, s)] for s in seeds],
                                                            record),
                     "by_difficulty": by_difficulty([by[(k0, s)] for s in seeds], [by[(k1, s)] for s in seeds], record,
                                                    int(cfg.difficulty_bins))})
    local = {stem.removeprefix("local_cost_"): d for stem, d in _load(results, "local_cost_*.json").items()}
    # a record without its seed predates recording it: not guessed from this invocation's seeds
    local = {env: {"seed": d.get("seed"), "grids": d["grids"]} for env, d in local.items()}
    return {"preset": next((run_settings(r)["preset"] for r in runs if run_settings(r)["preset"]), None),
            "kappas": [k0] if k1 is None else [k0, k1],
            "num_pairs": next((int(r["num_pairs"]) for r in runs + harder), None), "rows": rows,
            "paper": OmegaConf.to_container(cfg.paper), "local_cost": local,
            "runs_done": len(runs), "runs_planned": len(envs) * len(all_seeds) * 2}


def _union(configured, found) -> list:
    """``configured`` in its order, then the values of ``found`` not in it (first appearance)."""
    out = list(configured)
    for x in found:
        if x not in out:
            out.append(x)
    return out


def _in_summary_order(order, configured, found) -> list:
    """The configured and the recorded values, in the fixed ``order`` first (then any others): the summary's
    rows and its seed order (which the paired bootstrap resamples in) do not depend on which subset an
    invocation names."""
    present = _union(configured, found)
    return [x for x in _union(order, present) if x in present]


def _mean_minutes(seconds: list) -> float:
    """Mean training minutes over the runs that trained in their own process (a resumed-only run has None)."""
    known = [float(x) for x in seconds if x is not None]
    return float(np.mean(known)) / 60 if known else float("nan")


def ordering_gaps(comparisons: list[dict]) -> dict:
    """J_enc / J_pred pairwise-ordering accuracy of both checkpoints, pooled over the seeds' cases, with the
    paired-bootstrap interval of the gap (AnisoWM - LeWM)."""
    if not comparisons:
        return {}
    out = {"cases": sum(len(c["case_ids"]) for c in comparisons), "seeds": len(comparisons)}
    for kind in comparisons[0]["accuracy"]:
        base, treat = comparisons[0]["names"]
        a = np.concatenate([c["accuracy"][kind][base] for c in comparisons])
        b = np.concatenate([c["accuracy"][kind][treat] for c in comparisons])
        lo, hi = paired_bootstrap_gap(a, b, num_samples=10_000, seed=0)
        out[kind] = {"LeWM": float(a.mean()), "AnisoWM": float(b.mean()), "gap": float(b.mean() - a.mean()),
                     "gap_ci": [lo, hi]}
    return out


def _spectrum_counts(row: dict) -> str:
    """AnisoWM's learned target: coordinates with variance above the mean, per seed (paper, D = 192: 95 in
    PushT to 124 in Reacher)."""
    counts, dim = row.get("count_above_mean") or [], row.get("latent_dim")
    shown = [str(c) for c in counts if c is not None]
    return (", ".join(shown) + (f" (of {dim})" if dim else "")) if shown else "-"


def _pct(x: float) -> str:
    return f"{100 * x:.1f}"


def summary_markdown(summary: dict) -> str:
    kappas = summary.get("kappas") or [1.0]  # the records' (no AnisoWM record yet: no k to name)
    lewm, aniso = f"LeWM (k={kappas[0]:g})", f"AnisoWM (k={kappas[1]:g})" if len(kappas) > 1 else "AnisoWM"
    head = ["env", "seeds", f"{lewm} [95 % CI]", f"{aniso} [95 % CI]", "AnisoWM - LeWM [95 % CI]",
            "discordant (LeWM only / AnisoWM only)", "McNemar p", "random", "J_enc gap", "J_pred gap",
            "target coords above mean (of D)", "train min/run", "paper LeWM / AnisoWM"]
    rows = []
    for r in summary["rows"]:
        c = r["comparison"]
        gaps = [r["ranking"].get(kind) for kind in ("enc", "pred")]
        rows.append([
            r["env"], len(r["seeds"]),
            f"{_pct(c['success_a'])} [{_pct(c['success_a_ci'][0])}, {_pct(c['success_a_ci'][1])}]",
            f"{_pct(c['success_b'])} [{_pct(c['success_b_ci'][0])}, {_pct(c['success_b_ci'][1])}]",
            f"{100 * c['difference']:+.1f} [{100 * c['difference_ci'][0]:+.1f}, {100 * c['difference_ci'][1]:+.1f}]",
            f"{c['only_a']} / {c['only_b']}", f"{c['mcnemar_p']:.3f}", _pct(r["random_success_rate"]),
            *(f"{g['gap']:+.3f} [{g['gap_ci'][0]:+.3f}, {g['gap_ci'][1]:+.3f}]" if g else "-" for g in gaps),
            _spectrum_counts(r),
            f"{r['train_minutes']:.0f}" if np.isfinite(r["train_minutes"]) else "-",
            " / ".join(f"{v:g}" for v in summary["paper"].get(r["env"], [])) or "-"])
    table = tables.markdown_table(head, rows)
    ci = lambda x: "-" if x is None or x["ci"] is None else f"{_pct(x['rate'])} [{_pct(x['ci'][0])}, {_pct(x['ci'][1])}]"
    unsolved = [[r["env"], _pct(u["solved_at_start"]), u["num_pairs"], ci(u["LeWM"]), ci(u["AnisoWM"]), ci(u["random"]),
                 (u["random"] or {}).get("seeds", 1 if u["random"] else "-")]
                for r in summary["rows"] if (u := r.get("unsolved_at_start"))]
    if unsolved:
        table += ("\n\nPairs already solved before the first action succeed for any policy that leaves the scene "
                  "alone; success on the other pairs (pooled over the seeds; Wilson 95 % intervals; the random policy "
                  "pooled over its policy seeds, one episode per pair and seed), in %:\n\n" + tables.markdown_table(
                      ["env", "solved at start", "other pairs", "LeWM", "AnisoWM", "random", "random seeds"], unsolved))
    ranked = [r for r in summary["rows"] if r.get("by_difficulty")]
    if ranked:
        table += (f"\n\nSuccess by how far each start is from its goal: the pairs in {len(ranked[0]['by_difficulty'])} "
                  "equal-count bins of their start outcome (the success test's scalar before any action, 1 = the success "
                  "boundary; bin 1 is the nearest), pooled over the seeds, in % with Wilson 95 % intervals (the random "
                  "policy over its policy seeds):\n\n" + tables.markdown_table(
                      ["env", "bin", "start outcome", "pairs", "LeWM", "AnisoWM", "random"],
                      [[r["env"], i + 1, f"{b['range'][0]:.2f} - {b['range'][1]:.2f}", b["pairs"],
                        *(ci(b["rates"].get(name)) for name in ("LeWM", "AnisoWM", "random"))]
                       for r in ranked for i, b in enumerate(r["by_difficulty"])]))
    geometry = "".join(
        f"\n\nLocal cost geometry ({env}, {'seed not recorded' if lc['seed'] is None else 'seed %s' % lc['seed']}; lowest-10 % latent-cost region around the goal vs the "
        f"physical neighbourhood): " + ", ".join(f"{name} Spearman rho {g['spearman']:.2f}, IoU {g['iou']:.2f}"
                                                 for name, g in lc["grids"].items()) + f" ([figure](local_cost_{env}.png))."
        for env, lc in summary.get("local_cost", {}).items())
    preset = "-" if summary["preset"] is None else summary["preset"]
    pairs = "-" if summary["num_pairs"] is None else summary["num_pairs"]
    return (f"Preset `{preset}`, {pairs} held-out pairs per run (the same pairs for both "
            f"kappas and all seeds), success in %; {summary['runs_done']} of {summary['runs_planned']} runs done.\n\n"
            + table + geometry)


def readme_refusal(cfg: DictConfig, summary: dict) -> str | None:
    """Why the README's results block must not show this summary (``None``: it may): the block is the
    comparison of ``readme_table`` (its preset, pair count and train overrides) over every env and seed of
    ``summary_order``; a smoke, subset or other-setting sweep leaves it as it is."""
    table = cfg.readme_table
    if summary["preset"] != table.preset or summary["num_pairs"] != int(table.num_pairs):
        return (f"the records are preset {summary['preset']!r} with {summary['num_pairs']} pairs per run, the README's "
                f"table preset {table.preset!r} with {int(table.num_pairs)} (readme_table)")
    want = [str(o) for o in table.train_overrides]
    for path, r in load_records(Path(cfg.results_dir), "runs"):
        if r.get("train_overrides") not in (None, want):
            return f"{path} was trained with train_overrides {r['train_overrides']}, the README's table with {want}"
    done = {r["env"]: r["seeds"] for r in summary["rows"]}
    missing = [f"{e} seed {s}" for e in cfg.summary_order.envs for s in cfg.summary_order.seeds if s not in done.get(e, [])]
    if missing:
        return f"the records do not hold the whole comparison of summary_order (missing: {', '.join(missing)})"
    return None


def update_readme(readme: Path, block: str) -> bool:
    """Replace the text between the compare markers of the README; False if the markers are missing."""
    text = readme.read_text()
    if README_BEGIN not in text or README_END not in text:
        return False
    head, rest = text.split(README_BEGIN, 1)
    _, tail = rest.split(README_END, 1)
    new = f"{head}{README_BEGIN}\n{block}\n{README_END}{tail}"
    if new != text:
        tables.write_markdown(new, readme)
    return True


def spectrum_evolution_run(runs: list[dict], env: str, seeds: list) -> tuple[str, dict] | None:
    """(label, evolution) of the summary figure's spectrum-over-training panel: ``env``'s AnisoWM run of the
    first of ``seeds`` that logged one (then any other seed, lowest first), not whichever file sorts first."""
    logged = {r["seed"]: r for r in runs if r["env"] == env and "evolution" in r.get("spectrum", {})}
    order = [s for s in seeds if s in logged] + sorted(s for s in logged if s not in seeds)
    if not order:
        return None
    run = logged[order[0]]
    return f"{env} seed {run['seed']}", run["spectrum"]["evolution"]


def aggregate(cfg: DictConfig) -> dict:
    results = Path(cfg.results_dir)
    ensure_pair_records(cfg)
    summary = summarize(cfg)
    tables.write_json(summary, results / "summary.json")
    md = summary_markdown(summary)
    tables.write_markdown(md, results / "summary.md")
    if summary["rows"]:
        runs = [r for _, r in load_records(results, "runs")]
        spectra = {f"{r['env']} seed {r['seed']}": np.asarray(r["spectrum"]["variances"]) for r in runs if "spectrum" in r}
        evolution = spectrum_evolution_run(runs, cfg.spectrum_evolution_env, list(cfg.summary_order.seeds))
        plots.plot_comparison_summary(summary, spectra, results / "summary.png", evolution=evolution)
    if cfg.readme and (why := readme_refusal(cfg, summary)):
        log.warning("%s not updated: %s", cfg.readme, why)
    elif cfg.readme:
        figure = Path(cfg.results_dir) / "summary.png"
        folder = os.path.relpath(results.resolve(), Path(cfg.readme).resolve().parent)
        block = md.replace("](local_cost_", f"]({folder}/local_cost_")  # links relative to the README
        block += f"\n\n![LeWM vs AnisoWM]({folder}/summary.png)" if figure.is_file() else ""
        if not update_readme(Path(cfg.readme), block):
            log.warning("%s has no %s ... %s block; not updated", cfg.readme, README_BEGIN, README_END)
    return summary


@hydra.main(config_path="configs", config_name="compare", version_base=None)
def main(cfg: DictConfig) -> None:
    check_invocation(cfg)
    results = Path(cfg.results_dir)
    for sub in ("runs", "ranking", "harder", "pairs"):
        (results / sub).mkdir(parents=True, exist_ok=True)
    if not cfg.aggregate_only:
        for seed in cfg.seeds:
            for env in cfg.envs:
                info = {}
                for kappa in (float(k) for k in cfg.kappas):
                    path = results / "runs" / f"{run_name(env, kappa, seed)}.json"
                    if path.is_file():  # recorded (perhaps on another machine, its checkpoints gone): not retrained
                        run_dir = Path(cfg.out_dir) / run_name(env, kappa, seed)
                    else:
                        run_dir = train_and_evaluate(cfg, env, kappa, seed)
                        tables.write_json(record_run(cfg, env, kappa, seed, run_dir), path)
                    if (run_dir / "result.json").is_file():
                        info["data_dir"] = json.loads((run_dir / "result.json").read_text())["dataset"]
                        for label in (env, *([f"{env}_offset{cfg.harder[env].offset}"] if env in cfg.harder else [])):
                            check_pair_record(results, label, info["data_dir"])
                    aggregate(cfg)
                have = checkpoints_present(cfg, env, seed)
                todo = []
                if cfg.diagnostics.ranking and not (results / "ranking" / f"{env}_seed{seed}.json").is_file():
                    todo.append("ranking")
                if env in cfg.diagnostics.local_cost_envs and not (results / f"local_cost_{env}.json").is_file():
                    todo.append("local cost")  # on the first seed whose two checkpoints are here
                if env in cfg.harder and not all((results / "harder" / f"{run_name(env, k, seed)}.json").is_file()
                                                 for k in cfg.kappas):
                    todo.append("harder variant")
                if random_repeats_missing(cfg, env):
                    todo.append("random repeats")
                if todo and not have:
                    log.warning("%s seed %s: %s skipped: the checkpoints of its recorded runs are not in %s",
                                env, seed, ", ".join(todo), cfg.out_dir)
                    continue
                if "ranking" in todo:
                    tables.write_json(rank_diagnostic(cfg, env, seed, info), results / "ranking" / f"{env}_seed{seed}.json")
                if "local cost" in todo:
                    tables.write_json(local_cost(cfg, env, seed, info), results / f"local_cost_{env}.json")
                if "random repeats" in todo:
                    add_random_repeats(cfg, env, seed)
                if "harder variant" in todo:
                    for kappa in (float(k) for k in cfg.kappas):
                        path = results / "harder" / f"{run_name(env, kappa, seed)}.json"
                        if not path.is_file():
                            tables.write_json(harder_variant(cfg, env, kappa, seed, info), path)
                aggregate(cfg)
    summary = aggregate(cfg)
    print(summary_markdown(summary))
    print(f"wrote {results}/summary.json, summary.md, summary.png")


if __name__ == "__main__":
    main()
