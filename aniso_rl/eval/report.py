"""Experiment reports from run records: the comparison of arms, the levers and the kappa sweep.

Everything here reads JSON records (and, to make a record, a finished run directory of
``recipes/train_lewm.py``) and takes plain values: the recipes (``compare.py``, ``lever.py``,
``kappa_sweep.py`` and ``train_lewm.py``'s multirun callback, ``recipes/sweep_callbacks.py``) hold the
configuration and pass what it says; nothing here reads a hydra config.

A results directory (``results_dir``; a multirun's sweep directory is one too):

    runs/<env>_<arm>_seed<s>.json     one run (:func:`record_run`): per-pair success, rates, losses, settings
    harder/<env>_<arm>_seed<s>.json   the same checkpoint on a harder protocol (farther goal, larger budget)
    pairs/<env>.json                  the env's evaluation pairs (:func:`pair_record`): start outcomes, random policy
    ranking/<env>_<arm>_seed<s>.json  J_enc / J_pred ordering of the baseline's and the arm's checkpoints
    summary.json, summary.md, summary.png   :func:`aggregate`, rebuilt from the records alone

An arm (:class:`Arm`) is a set of ``train_lewm.py`` overrides, ``kappa=`` among them; an arm that sets
nothing but kappa is ``kappa<k>`` (the records' names before arms: ``pusht_kappa2_seed3072.json``), any
other is its name. Every arm is compared with one baseline arm, paired on the same pairs of each seed.

Example (arms, and a record's name):
    >>> arms = parse_arms({"lewm": ["kappa=1"], "anisowm": ["kappa=2"],
    ...                    "frozen": ["kappa=1", "preset.model.name=frozen_encoder"]})
    >>> [a.id for a in arms], [arm_label(a) for a in arms]
    (['kappa1', 'kappa2', 'frozen'], ['LeWM', 'AnisoWM', 'frozen'])
    >>> run_name("pusht", arms[1], 3072), run_name("pusht", arms[2], 3072)
    ('pusht_kappa2_seed3072', 'pusht_frozen_seed3072')
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from . import tables
from .comparison import compare_paired, success_by_difficulty
from .protocol import wilson_interval

log = logging.getLogger(__name__)

__all__ = [
    "Arm", "parse_arms", "record_arm", "arm_label", "arm_labels", "run_name", "multirun_arm", "README_BEGIN",
    "README_END",
    "PROTOCOL_ARGUMENTS", "RUN_KEYS", "override_key", "check_overrides", "protocol_settings", "settings_mismatch",
    "run_settings", "harder_settings", "load_records", "read_record", "train_arguments", "check_run_arguments",
    "run_script", "evaluation_overrides", "protocol_planner", "PROTOCOL_PLANNER", "dataset_identity", "same_data",
    "run_preset", "record_run", "pair_record",
    "pair_states_match", "check_pair_record", "ensure_pair_records", "add_random_repeats", "random_repeats_missing",
    "SummarySpec", "summarize", "summary_markdown", "readme_markdown", "unsolved_at_start", "by_difficulty",
    "ordering_gaps",
    "ranking_name", "find_ranking", "spectrum_evolution_run", "readme_refusal", "update_readme", "aggregate",
    "local_cost_record", "harder_record", "lever_name", "legacy_lever_name", "lever_mismatch",
    "repository_path", "lever_block", "describe_lever", "record_run_summary", "run_dir_summary", "paired_statistics",
    "checkpoint_ordering_gap", "flagged_kappas", "confirmation", "best_kappa", "kappa_readme_line",
    "kappa_sweep_markdown",
    "kappa_sweep_figure", "cases_record", "file_sha256",
]

README_BEGIN, README_END = "<!-- compare:begin -->", "<!-- compare:end -->"


# ---- arms --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Arm:
    """One arm of a comparison: its ``kappa`` and its other ``train_lewm.py`` overrides (in their order).

    ``id`` names its records: ``kappa<k>`` for an arm of kappa alone (whatever its configured name), else
    ``name``."""

    name: str
    kappa: float
    overrides: tuple[str, ...] = ()

    @property
    def id(self) -> str:
        return self.name if self.overrides else f"kappa{self.kappa:g}"

    @property
    def all_overrides(self) -> list[str]:
        return [f"kappa={self.kappa}", *self.overrides]


def arm_label(arm: Arm) -> str:
    """How tables name an arm: ``LeWM`` (kappa 1 alone), ``AnisoWM`` (another kappa alone), else its name."""
    return arm.name if arm.overrides else ("LeWM" if arm.kappa == 1.0 else "AnisoWM")


def arm_labels(arms: Sequence[Arm]) -> list[str]:
    """Each arm's :func:`arm_label`, its id where two arms would share one (two AnisoWM kappas)."""
    labels = [arm_label(a) for a in arms]
    return [label if labels.count(label) == 1 else a.id for a, label in zip(arms, labels)]


def _check_name(name: str, what: str) -> str:
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", str(name)):
        raise ValueError(f"{what} {name!r}: letters, digits, '.', '_' and '-' only (it names record files)")
    return str(name)


def parse_arms(arms: Mapping[str, Sequence[str]], own: Mapping[str, str | None] | None = None) -> list[Arm]:
    """Arms from ``{name: [train_lewm.py overrides]}``: each sets ``kappa`` once, none sets what the recipe sets
    for every run (``own``, kappa aside), no two are the same run.

    Example:
        >>> parse_arms({"lewm": ["kappa=1"], "other": ["kappa=1.0"]})
        Traceback (most recent call last):
        ...
        ValueError: arms lewm and other are the same run (kappa=1.0)
    """
    own = {k: v for k, v in (PROTOCOL_ARGUMENTS if own is None else own).items() if k != "kappa"}
    out: list[Arm] = []
    for name, overrides in arms.items():
        _check_name(name, "arm")
        overrides = [str(o) for o in overrides]
        kappas = [o for o in overrides if override_key(o) == "kappa"]
        if len(kappas) != 1:
            raise ValueError(f"arm {name} {overrides}: an arm sets kappa once (e.g. [kappa=1]), with any other "
                             "train_lewm.py overrides")
        check_overrides(overrides, f"arm {name}", own)
        try:
            kappa = float(kappas[0].partition("=")[2])
        except ValueError:
            raise ValueError(f"arm {name}: {kappas[0]!r} is not a number") from None
        rest = tuple(o for o in overrides if o not in kappas)
        arm = Arm(name, kappa, rest)
        if rest and re.fullmatch(r"kappa[0-9.e+-]+", name):
            raise ValueError(f"arm {name}: a name of the form kappa<k> is an arm of kappa alone")
        for other in out:
            if (other.kappa, other.overrides) == (arm.kappa, arm.overrides) or other.id == arm.id:
                raise ValueError(f"arms {other.name} and {name} are the same run ({' '.join(arm.all_overrides)})")
        out.append(arm)
    return out


def record_arm(record: Mapping) -> Arm:
    """The arm of a run record: its ``arm`` block, or (records before arms, arms of kappa alone) its kappa."""
    block = record.get("arm")
    kappa = float(record["kappa"])
    if not block:
        return Arm(f"kappa{kappa:g}", kappa)
    return Arm(str(block["name"]), kappa, tuple(o for o in block["overrides"] if override_key(o) != "kappa"))


def run_name(env: str, arm: Arm | float, seed: int) -> str:
    """A run's record name, ``<env>_<arm id>_seed<s>`` (``arm`` a kappa: the arm of that kappa alone)."""
    arm = arm if isinstance(arm, Arm) else Arm("", float(arm))
    return f"{env}_{arm.id}_seed{seed}"


def _describe(record: Mapping) -> str:
    arm = record_arm(record)
    what = f"kappa {arm.kappa:g}" if not arm.overrides else f"arm {arm.id} (kappa {arm.kappa:g})"
    return f"{record['env']} {what} seed {record['seed']}"


def _readable(overrides) -> str:
    """Each override's last key component and its value, file-name safe
    (``preset.train.steps=16000``: ``steps16000``)."""
    parts = []
    for item in overrides:
        key, sep, value = str(item).partition("=")
        if not sep:
            raise ValueError(f"override {item!r} is not key=value")
        parts.append(re.sub(r"[^A-Za-z0-9._]+", "-", key.rsplit(".", 1)[-1] + value).strip("-"))
    return "_".join(parts)


def _digest(overrides) -> str:
    return hashlib.sha256(json.dumps([str(o) for o in overrides]).encode()).hexdigest()[:8]


def multirun_arm(kappa: float, swept: Sequence[str]) -> Arm:
    """The arm of a multirun job: its kappa and its values of the swept keys other than env, seed and kappa
    (``swept``); named ``kappa<k>_<readable>_<8 hex digits of their SHA-256>`` where there are any.

    Example:
        >>> multirun_arm(2.0, []).id, multirun_arm(1.0, ["preset.model.name=frozen_encoder"]).id[:26]
        ('kappa2', 'kappa1_namefrozen_encoder_')
    """
    swept = tuple(str(o) for o in swept)
    if not swept:
        return Arm(f"kappa{kappa:g}", float(kappa))
    return Arm(f"kappa{kappa:g}_{_readable(swept)}_{_digest([f'kappa={kappa}', *swept])}", float(kappa), swept)


# ---- records and their settings ----------------------------------------------------------------------------
# train_lewm.py arguments the comparison's recipes set for every run, and the setting that sets each instead:
# an override of one of them would train another run than the record says (``kappa=2`` in every arm, an
# ``out_dir`` whose result is never found).
PROTOCOL_ARGUMENTS: dict[str, str | None] = {
    "env": "envs", "preset": "preset", "kappa": "arms", "seed": "seeds", "split_seed": "split_seed",
    "data_seed": "data_seed", "require_data_seed": None, "evaluate": None, "out_dir": "out_dir",
    "data_dir": "data_dirs.<env>", "preset.eval.num_pairs": "num_pairs", "preset.eval.seed": "pair_seed"}

RUN_KEYS = ("env", "kappa", "seed", "success", "success_rate", "success_ci", "num_pairs")


def override_key(item) -> str:
    """The config key a hydra override sets: ``preset.train.lr`` for ``+preset.train.lr=1e-2``."""
    key, sep, _ = str(item).partition("=")
    if not sep and not str(item).startswith("~"):
        raise ValueError(f"override {item!r} is not key=value")
    return key.strip().lstrip("+~").split("@", 1)[0]


def check_overrides(overrides, what: str, own: Mapping[str, str | None] | None = None) -> None:
    """Refuse overrides of the arguments the recipe sets itself (``own``: key -> the recipe setting to use).

    Example:
        >>> check_overrides(["preset.train.steps=6", "workers=1"], "train_overrides")
        >>> check_overrides(["kappa=2"], "train_overrides")
        Traceback (most recent call last):
        ...
        ValueError: train_overrides sets kappa ('kappa=2'), which the recipe sets for every run: set arms instead
    """
    own = PROTOCOL_ARGUMENTS if own is None else own
    for item in overrides:
        key = override_key(item)
        if key in own:
            hint = f"set {own[key]} instead" if own[key] else "it cannot be changed"
            raise ValueError(f"{what} sets {key} ({str(item)!r}), which the recipe sets for every run: {hint}")


def read_record(path, required: tuple[str, ...] = ()) -> dict:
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


def protocol_settings(*, preset: str, train_overrides, num_pairs: int, split_seed: int, pair_seed: int,
                      data_seed: int) -> dict:
    """What every run of a comparison shares besides its arm (what a reused record must match)."""
    return {"preset": str(preset), "train_overrides": [str(o) for o in train_overrides], "num_pairs": int(num_pairs),
            "split_seed": int(split_seed), "pair_seed": int(pair_seed), "data_seed": int(data_seed)}


def settings_mismatch(record: Mapping, settings: Mapping) -> str | None:
    """How a run record's settings differ from ``settings`` (:func:`protocol_settings`; ``None``: they agree). A
    setting the record does not hold (written before records carried it) agrees, except train overrides: a
    record without them cannot be told from a run of non-empty ones.

    Example:
        >>> want = protocol_settings(preset="cpu", train_overrides=["preset.train.steps=6"], num_pairs=4, split_seed=0,
        ...                          pair_seed=0, data_seed=3072)
        >>> record = {"preset": {"name": "cpu"}, "train_overrides": ["preset.train.steps=30"], "num_pairs": 4}
        >>> settings_mismatch(record, want)
        "was recorded with train_overrides ['preset.train.steps=30'], but this invocation's train_overrides is ['preset.train.steps=6']"
        >>> settings_mismatch({**record, "train_overrides": ["preset.train.steps=6"]}, want) is None
        True
    """
    have = {"preset": (record.get("preset") or {}).get("name"), "train_overrides": record.get("train_overrides"),
            "num_pairs": record.get("num_pairs"), "split_seed": record.get("split_seed"),
            "pair_seed": record.get("pair_seed"), "data_seed": (record.get("dataset") or {}).get("seed")}
    for field, value in settings.items():
        got = have[field]
        if got is None:
            if field == "train_overrides" and value:
                return (f"records no train_overrides (written before records carried them), but this invocation's "
                        f"train_overrides is {value}")
            continue
        if got != value:
            return f"was recorded with {field} {got!r}, but this invocation's {field} is {value!r}"
    return None


def _recorded_planner(record: Mapping):
    from .evaluate import recorded_planner  # the planners: imported where a planner block is read

    return recorded_planner(record)


def run_settings(record: Mapping) -> dict:
    """The training and evaluation settings of a run record that every run of its env must share (``None``:
    not recorded, agrees with any). Bookkeeping (logging and checkpoint intervals, the first process's
    ``preset.eval``) is left out; ``precision`` is the dtype it resolved to (``auto`` without a ``compute``
    block: unknown); ``planner`` is the planner with every option (an older record's ``cem`` budget: CEM
    with it, the same value as a newer record's CEM of that budget); the model's ``name: lewm`` is the model
    of the records written before presets named it."""
    preset = record.get("preset") or {}
    train = {k: v for k, v in (preset.get("train") or {}).items() if k not in ("log_every", "checkpoint_every")}
    dtype = ((record.get("compute") or {}).get("dtype")
             or {"fp32": "float32", "bf16": "bfloat16"}.get(preset.get("precision")))
    model = preset.get("model")
    if isinstance(model, dict) and model.get("name") == "lewm":
        model = {k: v for k, v in model.items() if k != "name"}
    return {"preset": preset.get("name"), "train_overrides": record.get("train_overrides"),
            "steps": record.get("steps"),
            "num_pairs": record.get("num_pairs"), "split_seed": record.get("split_seed"),
            "pair_seed": record.get("pair_seed"), "resolution": preset.get("resolution"),
            "episodes": (preset.get("data") or {}).get("episodes"), "model": model,
            "train": train or None, "precision": dtype,
            "planner": None if (planner := _recorded_planner(record)) is None else planner.as_dict()}


# run_settings fields an override may change (an arm's overrides differ from the baseline's there)
_FIELDS_SET_BY = (("preset.model", ("model",)), ("preset.train.steps", ("steps", "train")),
                  ("preset.train", ("train",)),
                  ("preset.resolution", ("resolution", "model")), ("preset.data.episodes", ("episodes",)),
                  ("preset.precision", ("precision",)), ("preset.planning", ("planner",)), ("planner", ("planner",)))


def _arm_free_settings(record: Mapping) -> dict:
    """:func:`run_settings` without the fields its arm's overrides set (those differ between arms)."""
    settings = run_settings(record)
    for override in record_arm(record).overrides:
        key = override_key(override)
        for prefix, fields in _FIELDS_SET_BY:
            if key == prefix or key.startswith(prefix + "."):
                settings.update(dict.fromkeys(fields))
    return settings


def harder_settings(record: Mapping) -> dict:
    """A harder-variant record's goal offset and budget (from its ``variant`` text where it predates the
    fields) and its pair count."""
    offset, budget = record.get("offset"), record.get("budget")
    if offset is None and (m := re.fullmatch(r"offset (\d+), budget (\d+)", str(record.get("variant", "")))):
        offset, budget = int(m[1]), int(m[2])
    return {"offset": offset, "budget": budget, "num_pairs": record.get("num_pairs")}


def _disagreement(named: list[tuple[Path, dict]], settings: Callable, what: str) -> None:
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


def load_records(results, kind: str = "runs") -> list[tuple[Path, dict]]:
    """The run (``kind="runs"``) or harder-variant (``"harder"``) records of ``results`` with their paths,
    checked to be one comparison: each named for its env, arm and seed and the only one of them; the runs of
    one env on the same training and evaluation settings but for what their arms set (:func:`run_settings`;
    harder variants: the same goal offset, budget and pairs); one preset and one pair count in all."""
    named = [(p, read_record(p, RUN_KEYS)) for p in sorted((Path(results) / kind).glob("*.json"))]
    seen: dict[tuple, Path] = {}
    for path, r in named:
        key = (r["env"], record_arm(r).id, int(r["seed"]))
        if key in seen:
            raise RuntimeError(f"{seen[key]} and {path} both record {_describe(r)}: a duplicate (keep one)")
        seen[key] = path
    for path, r in named:
        if path.stem != (name := run_name(r["env"], record_arm(r), r["seed"])):
            raise RuntimeError(f"{path} records {_describe(r)}, whose record is {name}.json: "
                               "rename it or move it aside")
    for env in dict.fromkeys(r["env"] for _, r in named):
        pool = [(p, r) for p, r in named if r["env"] == env]
        if kind == "runs":
            _disagreement(pool, _arm_free_settings, f"the {kind} of {env} must share their settings to be compared")
            for arm in dict.fromkeys(record_arm(r).id for _, r in pool if record_arm(r).overrides):
                _disagreement([(p, r) for p, r in pool if record_arm(r).id == arm], run_settings,
                              f"the runs of {env} arm {arm} must share their settings")
        else:
            _disagreement(pool, harder_settings, f"the {kind} of {env} must share their settings to be compared")
    across = (lambda r: {"preset": run_settings(r)["preset"], "num_pairs": r["num_pairs"]}) if kind == "runs" else \
        (lambda r: {"num_pairs": r["num_pairs"]})
    _disagreement(named, across, "one summary is one preset and one pair count")
    return named


PROTOCOL_PLANNER = "planner=cem"


def protocol_planner(overrides) -> list[str]:
    """``["planner=cem"]``, unless ``overrides`` choose the planner themselves (``planner=...``).

    The comparison's protocol plans with LeWM's CEM on the tuned budget, whatever the preset's default planner
    is (iCEM at the cpu preset). Its runs and re-evaluations say so on the command line: compare.py,
    kappa_sweep.py, lever.py and the harder variant.

    Example:
        >>> protocol_planner(["preset.train.steps=6"]), protocol_planner(["planner=icem", "planner.top_k=8"])
        (['planner=cem'], [])
    """
    chosen = any(override_key(o) == "planner" for o in overrides)
    return [] if chosen else [PROTOCOL_PLANNER]


def train_arguments(env: str, *, preset: str, split_seed: int, num_pairs: int, pair_seed: int, kappa, seed: int,
                    out_dir, data_seed: int, data_dir=None, train_overrides=(), extra=()) -> list[str]:
    """The ``train_lewm.py`` arguments of one run of the comparison's protocol (``kappa`` as it is to be
    written, ``extra``: an arm's or a lever's overrides, last; ``planner=cem`` unless they choose the planner:
    :func:`protocol_planner`).

    Example:
        >>> train_arguments("pusht", preset="cpu", split_seed=0, num_pairs=200, pair_seed=0, kappa=1.0, seed=42,
        ...                 out_dir="out/pusht_kappa1_seed42", data_seed=3072)[4:9]
        ['preset.eval.seed=0', 'kappa=1.0', 'seed=42', 'out_dir=out/pusht_kappa1_seed42', 'data_seed=3072']
    """
    data = [] if data_dir is None else [f"data_dir={data_dir}"]
    return [f"env={env}", f"preset={preset}", f"split_seed={split_seed}", f"preset.eval.num_pairs={num_pairs}",
            f"preset.eval.seed={pair_seed}", f"kappa={kappa}", f"seed={seed}", f"out_dir={out_dir}",
            f"data_seed={data_seed}", "require_data_seed=true", "evaluate=true", *data,
            *protocol_planner([*train_overrides, *extra]), *(str(o) for o in train_overrides),
            *(str(o) for o in extra)]


def check_run_arguments(run_dir, args: Sequence[str]) -> None:
    """Refuse a finished run directory whose last train_lewm.py process had other arguments than ``args``
    (its result would be recorded under this invocation's settings); paths (``out_dir``, ``data_dir``: the
    dataset is identified by its checksums) are not compared, and a directory without hydra records passes.
    A run whose arguments choose no planner was started before the protocol named its planner, when every
    preset's default was CEM: it matches ``args`` with ``planner=cem``."""
    from omegaconf import OmegaConf

    records = sorted(Path(run_dir).glob("hydra/*/.hydra/overrides.yaml"))
    if not records:
        return
    keep = lambda items: [str(a) for a in items if not str(a).startswith(("out_dir=", "data_dir="))]
    ran, now = keep(OmegaConf.load(records[-1])), keep(args)
    if not any(override_key(a) == "planner" for a in ran):
        now = [a for a in now if a != PROTOCOL_PLANNER]
    if ran != now:
        raise RuntimeError(f"{run_dir} holds a finished run of other arguments ({' '.join(ran)}) than this "
                           f"invocation's ({' '.join(keep(args))}): move it aside to train it anew")


def run_script(cmd: Sequence[str], *, prefix: str | None = None) -> None:
    """Run one recipe process (``cmd``: interpreter, script, arguments) to its end; a failure raises. Logged, or
    printed after ``prefix`` (what a caller's log reader looks for)."""
    text = " ".join([Path(cmd[1]).name, *map(str, cmd[2:])])
    if prefix is None:
        log.info("%s", text)
    else:
        print(f"{prefix} {text}", flush=True)
    subprocess.run(list(map(str, cmd)), check=True)


def evaluation_overrides(overrides) -> list[str]:
    """The train overrides that set the evaluation's planner (``planner``, ``planner.*``, ``preset.planning.*``),
    after the protocol's ``planner=cem`` where they choose none (:func:`protocol_planner`): a re-evaluation of
    the run's checkpoint (the harder variant) plans with the run's planner.

    Example:
        >>> evaluation_overrides(["planner=icem", "preset.train.steps=6", "preset.planning.optim_steps=3"])
        ['planner=icem', 'preset.planning.optim_steps=3']
        >>> evaluation_overrides(["preset.train.steps=6", "planner.top_k=8"])
        ['planner=cem', 'planner.top_k=8']
    """
    keys = [(str(o), override_key(o)) for o in overrides]
    return [*protocol_planner(overrides),
            *(o for o, k in keys if k.split(".")[0] == "planner" or k.startswith("preset.planning.")
              or k == "preset.planning")]


def dataset_identity(path) -> dict:
    """The seed a dataset was collected with and a SHA-256 of its column checksums: two runs with equal
    ``sha256`` trained on identical rows, so their evaluation pairs are the same states."""
    meta = json.loads((Path(path) / "meta.json").read_text())
    columns = meta.get("checksums", {}).get("columns")
    if not columns:
        raise RuntimeError(f"{path} has no column checksums (a format-1 dataset): recollect it")
    digest = hashlib.sha256(json.dumps(columns, sort_keys=True).encode()).hexdigest()
    return {"seed": int(meta["seed"]), "sha256": digest}


def same_data(*records: Mapping | None) -> bool:
    """Whether the records (runs or pair records) are on the same dataset; records written before the
    dataset was recorded count as compatible (nothing to compare)."""
    known = {r["dataset"]["sha256"] for r in records if r and r.get("dataset")}
    return len(known) <= 1


def run_preset(run_dir) -> dict | None:
    """The preset a run was trained with (its first hydra folder's resolved config): provenance."""
    from omegaconf import OmegaConf

    configs = sorted((Path(run_dir) / "hydra").glob("*/.hydra/config.yaml"))
    if not configs:
        return None
    return OmegaConf.to_container(OmegaConf.load(configs[0]).preset, resolve=False)


def _planner_block(config: Mapping) -> dict | None:
    """An evaluation config's planner block; an evaluation written before planners had names: its CEM budget."""
    if config.get("planner"):
        return config["planner"]
    return {"name": "cem", **config["cem"]} if config.get("cem") else None


def record_run(run_dir, *, env: str, arm: Arm, seed: int, split_seed: int, pair_seed: int, data_seed: int,
               train_overrides=(), preset: Mapping | None = None, keep_run_dir: bool = False) -> dict:
    """The small JSON record of one finished run (what is committed; the checkpoints are not).

    ``preset``: the preset it trained with (``None``: its first hydra folder's, :func:`run_preset`);
    ``keep_run_dir``: record ``run_dir`` (a multirun's records, whose runs lie elsewhere)."""
    from .scalar_logs import final_scalar
    from .target_spectra import spectrum_evolution_from_log, target_spectrum

    run_dir = Path(run_dir)
    result = json.loads((run_dir / "result.json").read_text())
    dataset = dataset_identity(result["dataset"])
    if dataset["seed"] != int(data_seed):
        raise RuntimeError(f"{run_dir.name} trained on {result['dataset']}, collected with seed {dataset['seed']}, but "
                           f"this comparison's data_seed is {data_seed}: every run of an env must train on the same "
                           "data (move that dataset aside, or pass data_dirs / data_seed)")
    ev = json.loads((run_dir / "eval" / "evaluation.json").read_text())
    per_pair = sorted(ev["per_pair"], key=lambda r: r["pair"])
    kappa = arm.kappa
    record = {
        "env": env, "kappa": kappa, "seed": seed, "split_seed": int(split_seed), "pair_seed": int(pair_seed),
        "success_rate": ev["success_rate"], "success_ci": ev["success_ci"], "num_pairs": ev["num_pairs"],
        "random_success_rate": ev.get("random", {}).get("success_rate"),
        "success": [int(r["success"]) for r in per_pair],
        "first_success_step": [int(r["first_success_step"]) for r in per_pair],
        "pairs": [[int(r["start_row"]), int(r["goal_row"])] for r in per_pair],
        "dataset": dataset, "steps": result["steps"],
        # a resumed run's process timed only its own steps: no per-run training time then
        "train_seconds": None if result.get("resumed_at_step") else result["train_seconds"],
        "eval_seconds": ev.get("seconds"), "seconds_per_plan": ev.get("seconds_per_plan"),
        "prediction_loss": final_scalar(run_dir / "metrics.csv", "loss_prediction", last=10),
        "fit": result.get("prediction_loss"),  # eval-mode loss on training vs held-out clips (newer runs)
        "planner": _planner_block(ev.get("config", {})),  # the planner and its options, precision
        "compute": result.get("compute"),  # the machine and the dtype `auto` resolved to (newer runs)
        "preset": run_preset(run_dir) if preset is None else dict(preset),
        "train_overrides": [str(o) for o in train_overrides],  # what defines the run beside its preset and arm
    }
    if result.get("resumed_at_step"):
        record["train_note"] = (f"resumed at step {result['resumed_at_step']}: "
                                f"{result['steps'] - result['resumed_at_step']} "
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
    if arm.overrides:
        record["arm"] = {"name": arm.id, "overrides": arm.all_overrides}
    if keep_run_dir:
        record["run_dir"] = str(run_dir)
    return record


# ---- pair records ------------------------------------------------------------------------------------------
def _pair_states(env: str, rows: np.ndarray, data_dir):
    from ..data.storage import load_dataset
    from .planning import start_outcomes

    state = load_dataset(data_dir, verify=False).rows["state"]
    if rows.size and int(rows.max()) >= len(state):
        return None
    return start_outcomes(env, state[rows[:, 0]].numpy(), state[rows[:, 1]].numpy())


def pair_record(env: str, evaluation, data_dir) -> dict:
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
    outcome, solved = _pair_states(env, rows, data_dir)
    rnd = ev.get("random", {}).get("per_pair_success")
    return {"env": env, "dataset": dataset_identity(data_dir), "pairs": rows.tolist(),
            "start_outcome": outcome.tolist(),
            "solved_at_start": solved.astype(int).tolist(),
            "random_success": None if rnd is None else [int(x) for x in rnd]}


def pair_states_match(record: Mapping, data_dir) -> tuple[bool, float]:
    """Whether the dataset at ``data_dir`` holds a pair record's states at its pairs' rows: the start
    outcomes recomputed from its states equal the record's (relative 1e-12), and the largest difference.
    True as well of the same episodes rendered at another resolution (the resolution changes only the
    pixels: tests/data/test_collection.py), whose pairs are the same tasks."""
    rows = np.asarray(record["pairs"], dtype=np.int64)
    states = _pair_states(record["env"], rows, data_dir)
    if states is None:
        return False, float("inf")
    outcome = states[0]
    largest = float(np.abs(outcome - np.asarray(record["start_outcome"])).max()) if rows.size else 0.0
    return bool(np.allclose(outcome, record["start_outcome"], rtol=1e-12, atol=0)), largest


def check_pair_record(results, label: str, data_dir) -> None:
    """Refuse a pair record made from another dataset than ``data_dir``'s (a regenerated dataset, or one
    collected with another seed: its rows are other states). A record written before records carried
    their dataset is checked by recomputing its start outcomes, and then given the dataset's identity."""
    path = Path(results) / "pairs" / f"{label}.json"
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


def _run_dir(record: Mapping, out_dir) -> Path:
    """Where a record's run lies: the ``run_dir`` it names (a multirun's), else ``out_dir/<its name>``."""
    return (Path(record["run_dir"]) if record.get("run_dir")
            else Path(out_dir) / run_name(record["env"], record_arm(record), record["seed"]))


def ensure_pair_records(results, out_dir) -> None:
    """Write ``results/pairs/<label>.json`` for every env (and harder variant) with results but no record
    yet, from a run's evaluation (in ``out_dir`` or the record's ``run_dir``) and its dataset; skipped (with a
    warning) where those are gone."""
    results = Path(results)
    wanted = {r["env"]: (_run_dir(r, out_dir), "eval") for _, r in load_records(results, "runs")}
    for _, h in load_records(results, "harder"):
        offset = harder_settings(h)["offset"]  # the record's variant, not this invocation's
        if offset is not None:
            wanted.setdefault(f"{h['env']}_offset{offset}", (_run_dir(h, out_dir), f"eval_offset{offset}"))
    for label, (run, sub) in wanted.items():
        path = results / "pairs" / f"{label}.json"
        evaluation, result = run / sub / "evaluation.json", run / "result.json"
        if path.is_file():
            continue
        if not (evaluation.is_file() and result.is_file()):
            log.warning("no pair record for %s: %s is missing", label, evaluation)
            continue
        env = label.split("_offset")[0]
        tables.write_json(pair_record(env, evaluation, json.loads(result.read_text())["dataset"]), path)


def add_random_repeats(results, env: str, run_dir, repeats: int) -> None:
    """Run the random policy with seeds 1..``repeats`` on the env's pairs (on ``run_dir``'s evaluation setup)
    and add them to the pair record: its one episode per pair (seed 0, the evaluation's) leaves a rarely
    successful baseline uncertain (Cube: 8 of 153 pairs, Wilson [2.7, 10.0] %)."""
    from .evaluate import EvaluationConfig, random_policy_success

    path, run_dir = Path(results) / "pairs" / f"{env}.json", Path(run_dir)
    record = read_record(path)
    c = json.loads((run_dir / "eval" / "evaluation.json").read_text())["config"]
    config = EvaluationConfig.from_record(c, parallel=False)
    seeds = [s for s in range(1, int(repeats) + 1) if s != c["seed"]]
    log.info("%s: the random policy with seeds %s on the %d pairs", env, seeds, c["num_pairs"])
    rnd = random_policy_success(run_dir / "model.pt", c["dataset_path"], config, env_name=c["env"], seeds=seeds)
    if rnd["pairs"] != record["pairs"]:
        raise RuntimeError(f"{path}: the random repeats drew other pairs than the record's "
                           "(another split or pair seed)")
    record["random_repeats"] = {"seeds": rnd["seeds"], "success": [[int(x) for x in row] for row in rnd["success"]]}
    tables.write_json(record, path)


def random_repeats_missing(results, env: str, repeats: int) -> bool:
    path = Path(results) / "pairs" / f"{env}.json"
    if int(repeats) < 1 or not path.is_file():
        return False
    have = read_record(path).get("random_repeats", {}).get("seeds", [])
    return len(have) < int(repeats)


# ---- the comparison's summary ------------------------------------------------------------------------------
def _on_record_pairs(pool: list[Mapping], record: Mapping | None) -> bool:
    """Whether every run of ``pool`` planned the pair record's pairs, in its order."""
    # harder-variant results carry no rows of their own: their evaluation is the record's, in its pair order
    return record is not None and all(r.get("pairs", record["pairs"]) == record["pairs"]
                                      and len(r["success"]) == len(record["pairs"]) for r in pool)


def _random_episodes(record: Mapping) -> list | None:
    """The random policy's per-pair successes: the evaluation's episode (policy seed 0) and the repeats'
    (seeds 1..R), one episode per pair and seed."""
    rnd = record.get("random_success")
    return None if rnd is None else [rnd, *record.get("random_repeats", {}).get("success", [])]


def by_difficulty(pools: Mapping[str, list[Mapping]], record: Mapping | None, bins: int) -> list[dict] | None:
    """Each pool's (label -> runs, pooled over the seeds) and the random policy's success in quantile bins of
    the pairs' start outcome (how far each start is from its goal: 1 = the success boundary); ``None``
    without a matching pair record."""
    if not _on_record_pairs([r for pool in pools.values() for r in pool], record) or "start_outcome" not in record:
        return None
    outcomes = {label: [r["success"] for r in pool] for label, pool in pools.items()}
    if (rnd := _random_episodes(record)) is not None:
        outcomes["random"] = rnd
    return success_by_difficulty(record["start_outcome"], outcomes, bins=min(int(bins), len(record["pairs"])))


def unsolved_at_start(pools: Mapping[str, list[Mapping]], record: Mapping | None) -> dict | None:
    """Each pool's success (label -> runs, pooled over the seeds) and the random policy's on the pairs *not*
    solved at the start; ``None`` without a matching pair record."""
    if not _on_record_pairs([r for pool in pools.values() for r in pool], record):
        return None
    keep = ~np.asarray(record["solved_at_start"], dtype=bool)
    if not keep.any():
        return {"solved_at_start": 1.0, "num_pairs": 0, **dict.fromkeys(pools), "random": None}

    def rate(outcomes: list) -> dict:  # pooled over the seeds; Wilson 95 % interval of the pooled episodes
        hits = np.concatenate([np.asarray(o, dtype=bool)[keep] for o in outcomes])
        return {"rate": float(hits.mean()), "ci": list(wilson_interval(int(hits.sum()), int(hits.size)))}

    rnd = _random_episodes(record)
    return {"solved_at_start": float(1 - keep.mean()), "num_pairs": int(keep.sum()),
            **{label: rate([r["success"] for r in pool]) for label, pool in pools.items()},
            "random": None if rnd is None else {**rate(rnd), "seeds": len(rnd)}}


def ordering_gaps(comparisons: list[Mapping], labels: tuple[str, str] = ("LeWM", "AnisoWM")) -> dict:
    """J_enc / J_pred pairwise-ordering accuracy of both checkpoints (``labels``: baseline, arm), pooled over the
    seeds' cases, with the paired-bootstrap interval of the gap (arm - baseline) over the case ids (a case id
    is one start/goal pair, the same in every seed: a drawn id brings its cases of every seed)."""
    from .ranking_accuracy import paired_bootstrap_gap

    if not comparisons:
        return {}
    out = {"cases": sum(len(c["case_ids"]) for c in comparisons), "seeds": len(comparisons)}
    for kind in comparisons[0]["accuracy"]:
        base, treat = comparisons[0]["names"]
        a = np.concatenate([c["accuracy"][kind][base] for c in comparisons])
        b = np.concatenate([c["accuracy"][kind][treat] for c in comparisons])
        ids = np.concatenate([np.asarray(c["case_ids"], dtype=str) for c in comparisons])
        lo, hi = paired_bootstrap_gap(a, b, num_samples=10_000, seed=0, clusters=ids)
        out[kind] = {labels[0]: float(a.mean()), labels[1]: float(b.mean()), "gap": float(b.mean() - a.mean()),
                     "gap_ci": [lo, hi]}
    return out


def ranking_name(env: str, arm: Arm, seed: int) -> str:
    """The ordering diagnostic's record of the baseline and ``arm`` at a seed: ``ranking/<env>_<arm>_seed<s>``."""
    return run_name(env, arm, seed)


def find_ranking(rankings: Mapping[str, dict], label: str, base: Arm, arm: Arm, seed: int) -> dict | None:
    """The ordering record of ``base`` vs ``arm`` at ``seed`` (``rankings``: stem -> record): its own name, or a
    record named before arms (``<env>_seed<s>``) whose checkpoints are those two runs'."""
    if (found := rankings.get(ranking_name(label, arm, seed))) is not None:
        return found
    legacy = rankings.get(f"{label}_seed{seed}")
    if legacy is None:
        return None
    config = legacy.get("config") or {}
    ran = [Path(str(config.get(k, ""))).parent.name for k in ("baseline", "treatment")]
    want = [run_name(label, a, seed) for a in (base, arm)]
    return legacy if ran == want or not any(ran) else None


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


def _load(results: Path, pattern: str) -> dict[str, dict]:
    return {p.stem: read_record(p) for p in sorted(results.glob(pattern))}


@dataclass(frozen=True)
class SummarySpec:
    """What a comparison's summary is of, besides its records.

    ``arms`` / ``baseline`` (an arm's name): the configured arms and the one every other is compared with;
    ``envs`` / ``seeds``: those an invocation runs (empty: aggregate only, the records alone define the summary);
    ``order_envs`` / ``order_seeds``: the fixed row and seed order (the paired bootstrap resamples in seed order);
    ``paper``: env -> the paper's (LeWM, AnisoWM) success, for the table."""

    arms: tuple[Arm, ...]
    baseline: str
    envs: tuple[str, ...] = ()
    seeds: tuple[int, ...] = ()
    order_envs: tuple[str, ...] = ()
    order_seeds: tuple[int, ...] = ()
    aggregate_only: bool = False
    bootstrap_samples: int = 10_000
    difficulty_bins: int = 3
    paper: Mapping | None = None

    def baseline_arm(self) -> Arm:
        found = [a for a in self.arms if a.name == self.baseline]
        if not found:
            raise ValueError(f"baseline {self.baseline!r} is not an arm ({', '.join(a.name for a in self.arms)})")
        return found[0]


def _loss_key(arm: Arm) -> str:
    return str(arm.kappa) if not arm.overrides else arm.id


def _row_labels(base: Arm, arm: Arm) -> tuple[str, str]:
    a, b = arm_label(base), arm_label(arm)
    return (a, b) if a != b else (base.id, arm.id)


def summarize(results, spec: SummarySpec) -> dict:
    """Paired statistics per env (and harder variant) and arm from the JSON records only: the preset, pair count,
    arms and harder-variant offsets are the records' (:func:`load_records` refuses records that disagree).

    One row per env and arm other than the baseline, on the seeds where both are recorded on the same data.
    A summary of one arm of kappa alone against a baseline of kappa alone (LeWM vs AnisoWM) is the shape
    before arms; others list their ``arms`` (baseline first) and, with more than one arm against the baseline,
    each row's ``arm``."""
    results = Path(results)
    runs = [r for _, r in load_records(results, "runs")]
    harder = [r for _, r in load_records(results, "harder")]
    ranking, records = _load(results, "ranking/*.json"), _load(results, "pairs/*.json")
    recorded = {a.id: a for a in (record_arm(r) for r in runs + harder)}  # the records' arms label the summary
    base = recorded.get(spec.baseline_arm().id, spec.baseline_arm())
    arms = _union(list(spec.arms), [a for i, a in recorded.items() if i not in {c.id for c in spec.arms}])
    treatments = [recorded[a.id] for a in arms if a.id != base.id and a.id in recorded]
    # The runs the summary counts as planned: every env x seed of the baseline and of the invocation's arms
    # (aggregating only, of those recorded; all of them where none is recorded beside the baseline); an arm
    # found only in the records was planned where it was run (e.g. one env's frozen-encoder control).
    configured = {a.id for a in spec.arms}
    counted = 1 + len([a for a in arms if a.id != base.id and a.id in configured
                       and (a.id in recorded or not spec.aggregate_only or not treatments)])
    record_only = {a.id for a in arms if a.id not in configured}
    # Every recorded env and seed, not only this invocation's (a subset run must not shrink the summary):
    # the configured ones (those being run; none for aggregate_only) and those found in results_dir.
    envs = _in_summary_order(spec.order_envs, spec.envs, [r["env"] for r in runs])
    all_seeds = _in_summary_order(spec.order_seeds, spec.seeds, [r["seed"] for r in runs + harder])
    offsets = {r["env"]: harder_settings(r)["offset"] for r in harder}
    rows = []
    for label, pool, record in [(e, [r for r in runs if r["env"] == e], records.get(e)) for e in envs] + \
            [(f"{e} ({offsets[e]}-step goal)", [r for r in harder if r["env"] == e],
              records.get(f"{e}_offset{offsets[e]}"))
             for e in _in_summary_order(spec.order_envs, [], list(offsets))]:
        by = {(record_arm(r).id, r["seed"]): r for r in pool}
        for arm in treatments:
            rows += _summary_row(label, arm, base, by, all_seeds, record, ranking, spec, multi=len(treatments) > 1)
    local = {stem.removeprefix("local_cost_"): d for stem, d in _load(results, "local_cost_*.json").items()}
    # a record without its seed predates recording it: not guessed from this invocation's seeds
    local = {env: {"seed": d.get("seed"), "grids": d["grids"]} for env, d in local.items()}
    summary = {"preset": next((run_settings(r)["preset"] for r in runs if run_settings(r)["preset"]), None),
               "kappas": [base.kappa, *(a.kappa for a in treatments)]}
    if len(treatments) > 1 or base.overrides or any(a.overrides for a in treatments):
        summary["arms"] = [{"id": a.id, "label": arm_label(a), "kappa": a.kappa, "overrides": a.all_overrides}
                           for a in [base, *treatments]]
    summary.update({"num_pairs": next((int(r["num_pairs"]) for r in runs + harder), None), "rows": rows,
                    "paper": dict(spec.paper or {}), "local_cost": local, "runs_done": len(runs),
                    "runs_planned": len(envs) * len(all_seeds) * counted
                    + len({(r["env"], r["seed"], record_arm(r).id) for r in runs if record_arm(r).id in record_only})})
    return summary


def _summary_row(label, arm: Arm, base: Arm, by: dict, all_seeds, record, ranking, spec: SummarySpec, *,
                 multi: bool) -> list[dict]:
    """The row of ``arm`` vs ``base`` in one env (or variant): ``[]`` where no seed has both on the same data."""
    seeds = [s for s in all_seeds if (base.id, s) in by and (arm.id, s) in by]
    unpaired = [s for s in seeds if not same_data(by[(base.id, s)], by[(arm.id, s)])]
    if unpaired:
        log.warning("%s: %s and %s of seed(s) %s trained on different datasets: left out", label, base.id, arm.id,
                    unpaired)
        seeds = [s for s in seeds if s not in unpaired]
    pool_a, pool_b = [by[(base.id, s)] for s in seeds], [by[(arm.id, s)] for s in seeds]
    if record is not None and not same_data(record, *pool_a, *pool_b):
        log.warning("%s: the pair record is of another dataset than the runs: no solved-at-start table", label)
        record = None
    if not seeds:
        return []
    a = np.array([r["success"] for r in pool_a], dtype=bool)
    b = np.array([r["success"] for r in pool_b], dtype=bool)
    c = compare_paired(a, b, num_samples=int(spec.bootstrap_samples), seed=0)
    labels = _row_labels(base, arm)
    ranked = [found["comparison"] for s in seeds if (found := find_ranking(ranking, label, base, arm, s)) is not None]
    pools = dict(zip(labels, (pool_a, pool_b)))
    row = {"env": label, **({"arm": arm.id} if multi else {}), "seeds": seeds, "comparison": c.to_dict(),
           "unpaired_seeds": unpaired,
           "random_success_rate": float(np.mean([r["random_success_rate"] or 0 for r in pool_b])),
           "count_above_mean": [r.get("spectrum", {}).get("count_above_mean") for r in pool_b],
           "latent_dim": next((len(r["spectrum"]["variances"]) for r in pool_b if "spectrum" in r), None),
           "prediction_loss": {_loss_key(x): [r.get("prediction_loss") for r in pool]
                               for x, pool in ((base, pool_a), (arm, pool_b))},
           "train_minutes": _mean_minutes([r.get("train_seconds") for r in pool_a + pool_b]),
           "ranking": ordering_gaps(ranked, labels),
           "unsolved_at_start": unsolved_at_start(pools, record),
           "by_difficulty": by_difficulty(pools, record, int(spec.difficulty_bins))}
    return [row]


def _summary_arms(summary: Mapping) -> list[dict]:
    """The summary's arms, baseline first (a summary of LeWM vs AnisoWM names only their kappas)."""
    if summary.get("arms"):
        return list(summary["arms"])
    kappas = summary.get("kappas") or [1.0]
    return [{"id": f"kappa{k:g}", "label": "LeWM" if k == 1.0 else "AnisoWM", "kappa": k, "overrides": [f"kappa={k}"]}
            for k in kappas]


def _spectrum_counts(row: Mapping) -> str:
    """The arm's learned target: coordinates with variance above the mean, per seed (paper, D = 192: 95 in
    PushT to 124 in Reacher)."""
    counts, dim = row.get("count_above_mean") or [], row.get("latent_dim")
    shown = [str(c) for c in counts if c is not None]
    return (", ".join(shown) + (f" (of {dim})" if dim else "")) if shown else "-"


def _pct(x: float) -> str:
    return f"{100 * x:.1f}"


def summary_markdown(summary: Mapping) -> str:
    """The summary's tables: one row per env and arm against the baseline (with more than one arm, an ``arm``
    column), success on the pairs not solved at the start, success by distance, local cost geometry."""
    arms = _summary_arms(summary)
    base, treats = arms[0], arms[1:]
    by_id = {a["id"]: a for a in arms}
    multi = len(treats) > 1
    head_of = lambda a: f"{a['label']} (k={a['kappa']:g})"
    none = {"id": "AnisoWM", "label": "AnisoWM"}  # no arm recorded beside the baseline yet: no kappa to name

    def keys(r=None) -> tuple[str, str]:  # the labels of the baseline and a row's arm (unsolved, by difficulty)
        arm = by_id[r["arm"]] if multi else (treats[0] if treats else none)
        return (base["label"], arm["label"]) if base["label"] != arm["label"] else (base["id"], arm["id"])

    a_label, b_label = (base["label"], "arm") if multi else keys()
    b_head = "arm" if multi else (head_of(treats[0]) if treats else none["label"])
    arm_cell = (lambda r: [head_of(by_id[r["arm"]])]) if multi else (lambda r: [])
    head = ["env", *(["arm"] if multi else []), "seeds", f"{head_of(base)} [95 % CI]", f"{b_head} [95 % CI]",
            f"{b_label} - {a_label} [95 % CI]", f"discordant ({a_label} only / {b_label} only)", "McNemar p", "random",
            "J_enc gap", "J_pred gap", "target coords above mean (of D)", "train min/run", "paper LeWM / AnisoWM"]
    rows = []
    for r in summary["rows"]:
        c = r["comparison"]
        gaps = [r["ranking"].get(kind) for kind in ("enc", "pred")]
        rows.append([
            r["env"], *arm_cell(r), len(r["seeds"]),
            f"{_pct(c['success_a'])} [{_pct(c['success_a_ci'][0])}, {_pct(c['success_a_ci'][1])}]",
            f"{_pct(c['success_b'])} [{_pct(c['success_b_ci'][0])}, {_pct(c['success_b_ci'][1])}]",
            f"{100 * c['difference']:+.1f} [{100 * c['difference_ci'][0]:+.1f}, {100 * c['difference_ci'][1]:+.1f}]",
            f"{c['only_a']} / {c['only_b']}", f"{c['mcnemar_p']:.3f}", _pct(r["random_success_rate"]),
            *(f"{g['gap']:+.3f} [{g['gap_ci'][0]:+.3f}, {g['gap_ci'][1]:+.3f}]" if g else "-" for g in gaps),
            _spectrum_counts(r),
            f"{r['train_minutes']:.0f}" if np.isfinite(r["train_minutes"]) else "-",
            " / ".join(f"{v:g}" for v in summary["paper"].get(r["env"], [])) or "-"])
    table = tables.markdown_table(head, rows)
    ci = lambda x: ("-" if x is None or x["ci"] is None
                    else f"{_pct(x['rate'])} [{_pct(x['ci'][0])}, {_pct(x['ci'][1])}]")
    unsolved = [[r["env"], *arm_cell(r), _pct(u["solved_at_start"]), u["num_pairs"], ci(u[keys(r)[0]]),
                 ci(u[keys(r)[1]]), ci(u["random"]), (u["random"] or {}).get("seeds", 1 if u["random"] else "-")]
                for r in summary["rows"] if (u := r.get("unsolved_at_start"))]
    if unsolved:
        table += ("\n\nPairs already solved before the first action succeed for any policy that leaves the scene "
                  "alone; success on the other pairs (pooled over the seeds; Wilson 95 % intervals; the random policy "
                  "pooled over its policy seeds, one episode per pair and seed), in %:\n\n" + tables.markdown_table(
                      ["env", *(["arm"] if multi else []), "solved at start", "other pairs", a_label, b_label, "random",
                       "random seeds"], unsolved))
    ranked = [r for r in summary["rows"] if r.get("by_difficulty")]
    if ranked:
        table += (f"\n\nSuccess by how far each start is from its goal: the pairs in {len(ranked[0]['by_difficulty'])} "
                  "equal-count bins of their start outcome (the success test's scalar before any action, 1 = the "
                  "success boundary; bin 1 is the nearest), pooled over the seeds, in % with Wilson 95 % intervals "
                  "(the random policy over its policy seeds):\n\n" + tables.markdown_table(
                      ["env", *(["arm"] if multi else []), "bin", "start outcome", "pairs", a_label, b_label, "random"],
                      [[r["env"], *arm_cell(r), i + 1, f"{b['range'][0]:.2f} - {b['range'][1]:.2f}", b["pairs"],
                        *(ci(b["rates"].get(name)) for name in (*keys(r), "random"))]
                       for r in ranked for i, b in enumerate(r["by_difficulty"])]))
    geometry = "".join(
        f"\n\nLocal cost geometry ({env}, {'seed not recorded' if lc['seed'] is None else 'seed %s' % lc['seed']}; "
        f"lowest-10 % latent-cost region around the goal vs the "
        f"physical neighbourhood): " + ", ".join(f"{name} Spearman rho {g['spearman']:.2f}, IoU {g['iou']:.2f}"
                                                 for name, g in lc["grids"].items())
        + f" ([figure](local_cost_{env}.png))."
        for env, lc in summary.get("local_cost", {}).items())
    preset = "-" if summary["preset"] is None else summary["preset"]
    pairs = "-" if summary["num_pairs"] is None else summary["num_pairs"]
    return (f"Preset `{preset}`, {pairs} held-out pairs per run (the same pairs for "
            f"{'both kappas' if not summary.get('arms') else 'every arm'} and all seeds), success in %; "
            f"{summary['runs_done']} of {summary['runs_planned']} runs done.\n\n" + table + geometry)


def readme_markdown(summary: Mapping, folder: str) -> str:
    """The README's block: the summary's main table with the columns a reader needs first (success of the
    baseline and each arm with Wilson 95 % intervals, the paired difference and McNemar p, the random policy,
    the paper's numbers), and a link to ``folder/summary.md`` (relative to the README) for the rest."""
    arms = _summary_arms(summary)
    base, treats = arms[0], arms[1:]
    by_id = {a["id"]: a for a in arms}
    multi = len(treats) > 1
    head_of = lambda a: f"{a['label']} (k={a['kappa']:g})"
    b_head = "arm" if multi or not treats else head_of(treats[0])
    ci = lambda rate, bounds: f"{_pct(rate)} [{_pct(bounds[0])}, {_pct(bounds[1])}]"
    rows = []
    for r in summary["rows"]:
        c = r["comparison"]
        rows.append([r["env"], *([head_of(by_id[r["arm"]])] if multi else []), len(r["seeds"]),
                     ci(c["success_a"], c["success_a_ci"]), ci(c["success_b"], c["success_b_ci"]),
                     f"{100 * c['difference']:+.1f} [{100 * c['difference_ci'][0]:+.1f}, "
                     f"{100 * c['difference_ci'][1]:+.1f}]",
                     f"{c['mcnemar_p']:.3f}", _pct(r["random_success_rate"]),
                     " / ".join(f"{v:g}" for v in summary["paper"].get(r["env"], [])) or "-"])
    a_label = base["label"]
    b_label = "arm" if multi or not treats else treats[0]["label"]
    head = ["env", *(["arm"] if multi else []), "seeds", f"{head_of(base)} [95 % CI]",
            f"{'success' if multi else b_head} [95 % CI]", f"{b_label} - {a_label} [95 % CI]", "McNemar p", "random",
            "paper LeWM / AnisoWM"]
    preset = "-" if summary["preset"] is None else summary["preset"]
    pairs = "-" if summary["num_pairs"] is None else summary["num_pairs"]
    return (f"Preset `{preset}`, {pairs} held-out pairs per run, the same pairs for every arm and seed (paired "
            f"differences: bootstrap over pairs), success in %; {summary['runs_done']} of {summary['runs_planned']} "
            "runs done.\n\n" + tables.markdown_table(head, rows)
            + f"\n\nThe pairs not solved at the start, success by distance to the goal, the ordering gaps, spectra "
              f"and figures: [{folder}/summary.md]({folder}/summary.md).")


def spectrum_evolution_run(runs: list[Mapping], env: str, seeds: list) -> tuple[str, dict] | None:
    """(label, evolution) of the summary figure's spectrum-over-training panel: ``env``'s AnisoWM run of the
    first of ``seeds`` that logged one (then any other seed, lowest first), not whichever file sorts first."""
    logged = {r["seed"]: r for r in runs if r["env"] == env and "evolution" in r.get("spectrum", {})}
    order = [s for s in seeds if s in logged] + sorted(s for s in logged if s not in seeds)
    if not order:
        return None
    run = logged[order[0]]
    return f"{env} seed {run['seed']}", run["spectrum"]["evolution"]


def readme_refusal(summary: Mapping, results, *, preset: str, num_pairs: int, train_overrides,
                   envs: Sequence[str], seeds: Sequence[int]) -> str | None:
    """Why the README's results block must not show this summary (``None``: it may): the block is the
    comparison of one preset, pair count and train overrides over every env and seed of ``envs`` x ``seeds``;
    a smoke, subset or other-setting sweep leaves it as it is."""
    if summary["preset"] != preset or summary["num_pairs"] != int(num_pairs):
        return (f"the records are preset {summary['preset']!r} with {summary['num_pairs']} pairs per run, the README's "
                f"table preset {preset!r} with {int(num_pairs)} (readme_table)")
    want = [str(o) for o in train_overrides]
    for path, r in load_records(Path(results), "runs"):
        if r.get("train_overrides") not in (None, want):
            return f"{path} was trained with train_overrides {r['train_overrides']}, the README's table with {want}"
    done = {r["env"]: r["seeds"] for r in summary["rows"]}
    missing = [f"{e} seed {s}" for e in envs for s in seeds if s not in done.get(e, [])]
    if missing:
        return f"the records do not hold the whole comparison of summary_order (missing: {', '.join(missing)})"
    return None


def update_readme(readme, block: str) -> bool:
    """Replace the text between the compare markers of the README; False if the markers are missing."""
    readme = Path(readme)
    text = readme.read_text()
    if README_BEGIN not in text or README_END not in text:
        return False
    head, rest = text.split(README_BEGIN, 1)
    _, tail = rest.split(README_END, 1)
    new = f"{head}{README_BEGIN}\n{block}\n{README_END}{tail}"
    if new != text:
        tables.write_markdown(new, readme)
    return True


def _figure_view(summary: Mapping, arm: Mapping, base: Mapping) -> dict:
    """The summary of one arm against the baseline, its rows' labels as the figure reads them."""
    a, b = (base["label"], arm["label"]) if base["label"] != arm["label"] else (base["id"], arm["id"])
    relabel = lambda u: u and {**u, "LeWM": u.get(a), "AnisoWM": u.get(b)}
    rows = [{**r, "unsolved_at_start": relabel(r.get("unsolved_at_start"))} for r in summary["rows"]
            if r.get("arm", arm["id"]) == arm["id"]]
    return {**summary, "rows": rows, "kappas": [base["kappa"], arm["kappa"]]}


def _figures(summary: Mapping, runs: list[Mapping], results: Path, evolution_env: str, seeds: list) -> list[Path]:
    """``summary.png`` (one arm against the baseline; several: ``summary_<arm>.png`` each)."""
    from . import plots

    arms = _summary_arms(summary)
    base, treats = arms[0], arms[1:]
    written = []
    for arm in treats:
        view = summary if not summary.get("arms") else _figure_view(summary, arm, base)
        if not view["rows"]:
            continue
        mine = [r for r in runs if record_arm(r).id == arm["id"]]
        spectra = {f"{r['env']} seed {r['seed']}": np.asarray(r["spectrum"]["variances"])
                   for r in mine if "spectrum" in r}
        evolution = spectrum_evolution_run(mine, evolution_env, seeds)
        names = None if not summary.get("arms") else (f"{base['label']} (kappa {base['kappa']:g})",
                                                     f"{arm['label']} (kappa {arm['kappa']:g})")
        path = results / ("summary.png" if len(treats) == 1 else f"summary_{arm['id']}.png")
        written.append(plots.plot_comparison_summary(view, spectra, path, evolution=evolution, names=names))
    if len(treats) > 1:  # summary.png of an earlier two-arm aggregation would show a subset as the whole
        (results / "summary.png").unlink(missing_ok=True)
    return written


def aggregate(results, spec: SummarySpec, *, out_dir, spectrum_evolution_env: str, readme=None,
              readme_table: Mapping | None = None) -> dict:
    """Rebuild ``summary.json``, ``summary.md`` and the figures of ``results`` from its records (pair records
    made first where a run's evaluation in ``out_dir`` allows), and the README's block where ``readme`` is
    given and the records are the comparison of ``readme_table`` (``preset``, ``num_pairs``,
    ``train_overrides``) over ``spec.order_envs`` x ``spec.order_seeds``; otherwise a warning says why not."""
    results = Path(results)
    ensure_pair_records(results, out_dir)
    summary = summarize(results, spec)
    tables.write_json(summary, results / "summary.json")
    md = summary_markdown(summary)
    tables.write_markdown(md, results / "summary.md")
    if summary["rows"]:
        runs = [r for _, r in load_records(results, "runs")]
        _figures(summary, runs, results, spectrum_evolution_env, list(spec.order_seeds))
    if readme and (why := readme_refusal(summary, results, **dict(readme_table or {}), envs=spec.order_envs,
                                         seeds=spec.order_seeds)):
        log.warning("%s not updated: %s", readme, why)
    elif readme:
        folder = os.path.relpath(results.resolve(), Path(readme).resolve().parent)  # links relative to the README
        block = readme_markdown(summary, folder)
        if not update_readme(readme, block):
            log.warning("%s has no %s ... %s block; not updated", readme, README_BEGIN, README_END)
    return summary


def local_cost_record(out: Path, results, env: str, seed: int) -> dict:
    """A local-cost-geometry run's record (``out``: its ``local_cost.json`` and figure, copied to ``results``)."""
    shutil.copy(Path(out) / "local_cost.png", Path(results) / f"local_cost_{env}.png")
    return {"seed": seed, **json.loads((Path(out) / "local_cost.json").read_text())}


def harder_record(evaluation, *, env: str, arm: Arm, seed: int, offset: int, budget: int, data_dir) -> dict:
    """A harder-variant record: the checkpoint's evaluation with the goal ``offset`` steps ahead and ``budget``."""
    ev = json.loads(Path(evaluation).read_text())
    per_pair = sorted(ev["per_pair"], key=lambda r: r["pair"])
    record = {"env": env, "variant": f"offset {offset}, budget {budget}", "offset": int(offset), "budget": int(budget),
              "kappa": arm.kappa, "seed": seed, "dataset": dataset_identity(data_dir),
              "success_rate": ev["success_rate"], "success_ci": ev["success_ci"], "num_pairs": ev["num_pairs"],
              "random_success_rate": ev.get("random", {}).get("success_rate"),
              "success": [int(r["success"]) for r in per_pair]}
    if arm.overrides:
        record["arm"] = {"name": arm.id, "overrides": arm.all_overrides}
    return record


# ---- levers ------------------------------------------------------------------------------------------------
def lever_name(env: str, overrides, kappa: float, seed: int) -> str:
    """``pusht_steps16000_<hash>_kappa1_seed3072`` for ``["preset.train.steps=16000"]``: each override's last key
    component and its value (readable, not one-to-one: ``1e+2`` reads ``1e-2``), then the first 8 hex digits of
    the SHA-256 of the exact override list, which tells them apart.

    Example:
        >>> (lever_name("pusht", ["preset.train.lr=1e-2"], 1.0, 3072)
        ...  != lever_name("pusht", ["preset.train.lr=1e+2"], 1.0, 3072))
        True
    """
    return f"{env}_{_readable(overrides)}_{_digest(overrides)}_{run_name(env, kappa, seed).split('_', 1)[1]}"


def legacy_lever_name(env: str, overrides, kappa: float, seed: int) -> str:
    """The name records had before the hash (``pusht_steps16000_kappa1_seed3072``): looked up too, and reused
    only where the record's overrides are the request's."""
    return f"{env}_{_readable(overrides)}_{run_name(env, kappa, seed).split('_', 1)[1]}"


def lever_mismatch(record: Mapping, overrides, env: str, kappa: float, seed: int, settings: Mapping) -> str | None:
    """How a stored lever record differs from this request (``None``: it is this lever, reuse it)."""
    lever = record.get("lever")
    recorded = lever.get("overrides") if isinstance(lever, dict) else None
    wanted = [str(o) for o in overrides]
    if recorded is None:
        return "records no lever overrides (a record written before lever.py, its lever described in words)"
    if recorded != wanted:
        return f"records the overrides {recorded}, not {wanted}"
    for field, value in (("env", env), ("kappa", kappa), ("seed", seed)):
        if record.get(field) != value:
            return f"records {field} {record.get(field)!r}, not {value!r}"
    return settings_mismatch(record, settings)


def repository_path(path) -> str:
    """``path`` relative to the git checkout that holds it (``results/compare_cpu/runs/...``), so a record
    names its baseline the same way wherever the checkout lies and whether ``results_dir`` was given
    relative or absolute; as given when no checkout holds it."""
    resolved = Path(path).resolve()
    for parent in resolved.parents:
        if (parent / ".git").exists():  # a directory in a clone, a file in a worktree
            return resolved.relative_to(parent).as_posix()
    return str(path)


def lever_block(record: Mapping, baseline: Mapping | None, baseline_path, overrides, pair_record: Mapping | None,
                data_dir=None) -> dict:
    """The lever's comparison with its baseline run: paired where both planned the same pairs, unpaired
    (with the reason) otherwise.

    The same pairs: the same rows of the same dataset, or of the same episodes rendered at another
    resolution (``data_dir``, the lever's dataset, holds the states of ``pair_record``, the env's pair
    record of the baseline's dataset: :func:`pair_states_match`); ``pairing`` says which.
    """
    block = {"overrides": [str(o) for o in overrides], "baseline": repository_path(baseline_path)}
    if baseline is None:
        return {**block, "paired": False, "why": "no baseline record"}
    block["baseline_success_rate"], block["baseline_success_ci"] = baseline["success_rate"], baseline["success_ci"]
    if record["pairs"] != baseline["pairs"]:
        return {**block, "paired": False, "why": "other evaluation pairs than the baseline's (another split)"}
    if pair_record is not None and not same_data(baseline, pair_record):
        pair_record = None  # describes other data than the baseline's
    if same_data(record, baseline) and same_data(record, pair_record):
        block["pairing"] = "the same dataset"
    elif (pair_record is not None and data_dir is not None and record["pairs"] == pair_record["pairs"]
          and pair_states_match(pair_record, data_dir)[0]):
        block["pairing"] = "the same states at the pairs' rows (the same episodes, another rendering)"
    else:
        return {**block, "paired": False, "why": "another dataset than the baseline's (other states at the pairs' rows"
                + (")" if pair_record is not None else ", or no pair record of the baseline's data to tell)")}
    c = compare_paired(np.asarray([baseline["success"]], dtype=bool), np.asarray([record["success"]], dtype=bool))
    block.update(paired=True, difference=c.difference, difference_ci=list(c.difference_ci),
                 only_baseline=c.only_a, only_lever=c.only_b, mcnemar_p=c.mcnemar_p)
    unsolved = unsolved_at_start({"baseline": [baseline], "lever": [record]}, pair_record)
    if unsolved is not None:
        block["unsolved_at_start"] = {k: unsolved[k] for k in ("num_pairs", "baseline", "lever", "random")}
    return block


def describe_lever(record: Mapping) -> str:
    lever = record["lever"]
    line = (f"{record['env']} kappa {record['kappa']:g} seed {record['seed']} with {' '.join(lever['overrides'])}: "
            f"{100 * record['success_rate']:.1f} % of {record['num_pairs']} pairs")
    if lever["paired"]:
        lo, hi = lever["difference_ci"]
        return (f"{line}; baseline {100 * lever['baseline_success_rate']:.1f} % on the same pairs: "
                f"{100 * lever['difference']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}], discordant "
                f"{lever['only_baseline']} / {lever['only_lever']}, McNemar p {lever['mcnemar_p']:.3g}")
    return f"{line}; unpaired ({lever['why']})"


# ---- the kappa sweep ---------------------------------------------------------------------------------------
def _fit(fit: Mapping | None, final) -> dict:
    fit = fit or {}
    return {"final": final, "train": fit.get("train"), "held_out": fit.get("val"), "clips": fit.get("clips")}


def _minutes(seconds) -> float | None:
    return None if seconds is None else float(seconds) / 60


def record_run_summary(record: Mapping, source, kappa: float, checkpoint=None) -> dict:
    """A kappa-sweep run from a comparison run record (``checkpoint``: a retrained model.pt of the record's
    recipe, the reference of the ordering gaps where the comparison's own checkpoint is gone)."""
    spec = record.get("spectrum") or {}
    return {"source": str(source), "success": [int(x) for x in record["success"]], "pairs": record["pairs"],
            "dataset": record.get("dataset"), "steps": record.get("steps"),
            "train_minutes": _minutes(record.get("train_seconds")), "train_note": record.get("train_note"),
            "eval_minutes": _minutes(record.get("eval_seconds")),
            "prediction_loss": _fit(record.get("fit"), record.get("prediction_loss")), "compute": record.get("compute"),
            "condition_number": 1.0 if kappa == 1 else spec.get("condition_number"),
            "count_above_mean": 0 if kappa == 1 else spec.get("count_above_mean"),
            "latent_dim": len(spec["variances"]) if spec.get("variances") else None,
            "checkpoint": None if checkpoint is None else str(checkpoint),
            "checkpoint_note": None if checkpoint is None else
            f"J_enc / J_pred of {checkpoint}, retrained with the record's recipe (the comparison's own checkpoint is "
            "gone); success, spectrum and losses from the comparison's record"}


def run_dir_summary(run_dir, kappa: float, data_seed: int) -> dict | None:
    """A kappa-sweep run from a finished run directory (``None``: not finished); one on data of another seed
    than ``data_seed`` is refused."""
    from .scalar_logs import final_scalar
    from .target_spectra import target_spectrum

    d = Path(run_dir)
    if not (d / "result.json").is_file():
        return None
    result = json.loads((d / "result.json").read_text())
    ev_path = d / "eval" / "evaluation.json"
    ev = json.loads(ev_path.read_text()) if ev_path.is_file() else result.get("evaluation")
    if not ev or "per_pair" not in ev:
        raise RuntimeError(f"{d} holds no evaluation (eval/evaluation.json): rerun it with evaluate=true")
    per_pair = sorted(ev["per_pair"], key=lambda p: p["pair"])
    dataset = dataset_identity(result["dataset"]) if (Path(result["dataset"]) / "meta.json").is_file() else None
    if dataset is not None and dataset["seed"] != int(data_seed):
        raise RuntimeError(f"{d} trained on {result['dataset']}, collected with seed {dataset['seed']}, not data_seed "
                           f"{data_seed}: it cannot be paired with the comparison's runs")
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


def paired_statistics(base: Mapping, run: Mapping, solved: list | None, *, samples: int) -> dict:
    """Success [Wilson], success on the pairs not solved at the start, and the paired comparison with kappa 1
    (bootstrap interval of the difference over pairs, discordant pairs, exact McNemar p)."""
    if run["pairs"] != base["pairs"]:
        raise RuntimeError(f"{run['source']} planned other pairs than the kappa-1 run {base['source']}: not paired "
                           "(another split, pair seed or pair count)")
    if not same_data(run, base):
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
                                      "success_ci": (list(wilson_interval(int(hits.sum()), int(hits.size)))
                                                     if hits.size else None)}
    return out


def checkpoint_ordering_gap(block: Mapping, base_block: Mapping, *, samples: int, same: bool) -> dict:
    """J_enc / J_pred gap (this run - kappa 1) on the same cases, with the paired bootstrap interval over cases."""
    from .ranking_accuracy import paired_bootstrap_gap

    if "missing" in block or "missing" in base_block:
        return {"missing": block.get("missing") or base_block.get("missing")}
    if block["cases_sha256"] != base_block["cases_sha256"]:
        raise RuntimeError("the run's and kappa 1's ordering accuracies are on different cases")
    out = {"reference": base_block["checkpoint"], "reference_sha256": base_block["checkpoint_sha256"]}
    for kind in ("enc", "pred"):
        a, b = np.asarray(base_block["accuracy"][kind]), np.asarray(block["accuracy"][kind])
        ci = [0.0, 0.0] if same else list(paired_bootstrap_gap(a, b, num_samples=samples, seed=0))
        out[kind] = {"kappa1": float(a.mean()), "this": float(b.mean()), "gap": float(b.mean() - a.mean()),
                     "gap_ci": ci}
    return out


def flagged_kappas(records: list[Mapping], alpha: float) -> list[float]:
    """kappas (not 1) with McNemar p < alpha against kappa 1 at some seed."""
    return sorted({r["kappa"] for r in records if r["kappa"] != 1.0 and r["mcnemar_p"] < alpha})


def confirmation(records: list[Mapping], kappa: float, seeds: list[int], *, samples: int, alpha: float) -> dict:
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


def best_kappa(records: list[Mapping], seed: int) -> dict | None:
    """The kappa (not 1) of the highest success at ``seed`` (ties: the smaller kappa)."""
    rows = sorted((r for r in records if r["seed"] == seed and r["kappa"] != 1.0),
                  key=lambda r: (-r["success_rate"], r["kappa"]))
    return rows[0] if rows else None


def _pct_or_dash(x) -> str:
    return "-" if x is None else _pct(x)


def _ci(rate, ci) -> str:
    return "-" if rate is None else f"{_pct_or_dash(rate)} [{_pct_or_dash(ci[0])}, {_pct_or_dash(ci[1])}]"


def _gap(g: Mapping, kind: str, kappa: float) -> str:
    if "missing" in g:
        return "-"
    x = g[kind]
    if kappa == 1.0:
        return f"0 (accuracy {x['kappa1']:.3f})"
    return f"{x['gap']:+.3f} [{x['gap_ci'][0]:+.3f}, {x['gap_ci'][1]:+.3f}]"


def _num(x, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def _kappa_env_table(env_summary: Mapping, paper: Mapping) -> str:
    head = ["kappa", "seed", "success % [95 % CI]", "not solved at start % [CI]", "diff vs k=1, pp [95 % CI]",
            "discordant (k=1 only / this only)", "McNemar p", "cond. number", "coords above mean",
            "J_enc gap [CI]", "J_pred gap [CI]", "pred. loss final / train / held-out", "train min", "eval min",
            f"paper % ({paper['pairs']} pairs)"]
    rows = []
    for r in sorted(env_summary["records"], key=lambda r: (r["seed"], r["kappa"])):
        ns, pl, g = r["not_solved_at_start"], r["prediction_loss"], r["ordering_gap"]
        paper_value = dict(zip([float(k) for k in paper["kappas"]], paper.get("success", []) or [])).get(r["kappa"])
        unsolved = ("-" if "missing" in ns or ns["success_rate"] is None
                    else f"{_ci(ns['success_rate'], ns['success_ci'])} (of {ns['num_pairs']})")
        lo, hi = r["difference_ci"]
        diff = ("0 (baseline)" if r["kappa"] == 1.0
                else f"{100 * r['difference']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}]")
        above = ("-" if r["count_above_mean"] is None
                 else f"{r['count_above_mean']}" + (f" (of {r['latent_dim']})" if r["latent_dim"] else ""))
        rows.append([
            f"{r['kappa']:g}", r["seed"], _ci(r["success_rate"], r["success_ci"]), unsolved, diff,
            f"{r['only_kappa1']} / {r['only_this']}", f"{r['mcnemar_p']:.3g}", _num(r["condition_number"], ".2f"),
            above, _gap(g, "enc", r["kappa"]), _gap(g, "pred", r["kappa"]),
            " / ".join(_num(pl.get(k), ".4f") for k in ("final", "train", "held_out")),
            _num(r["train_minutes"], ".0f"), _num(r["eval_minutes"], ".1f"),
            "-" if paper_value is None else f"{paper_value:g}"])
    return tables.markdown_table(head, rows)


def kappa_readme_line(env: str, s: Mapping) -> str:
    """One line per env of the kappa sweep: its best kappa against kappa 1, and the rule's verdict."""
    b = s.get("best")
    if b is None:
        return f"{env}: no kappa != 1 run yet."
    line = (f"{env}: best kappa {b['kappa']:g}, {_pct_or_dash(b['success_rate'])} % vs "
            f"{_pct_or_dash(s['kappa1_success'])} % at kappa 1 (seed {b['seed']}, {b['num_pairs']} pairs): "
            f"{100 * b['difference']:+.1f} pp [{100 * b['difference_ci'][0]:+.1f}, "
            f"{100 * b['difference_ci'][1]:+.1f}], "
            f"McNemar p {b['mcnemar_p']:.2g}")
    conf = s["confirmation"].get(str(b["kappa"]))
    return line + (f"; {conf['verdict']}" if conf else "") + "."


def kappa_sweep_markdown(summary: Mapping) -> str:
    """The kappa sweep's ``summary.md``: the protocol, one table per env beside the paper's values, and notes."""
    p = summary["protocol"]
    intro = (f"The kappa sweep on the comparison's protocol (preset `{p['preset']}`, {p['num_pairs']} pairs, "
             f"split seed {p['split_seed']}, pair seed {p['pair_seed']}, data seed {p['data_seed']}): every run "
             "planned the pairs of the comparison's kappa = 1 run of its seed, so the difference is paired (bootstrap "
             "over pairs; exact McNemar on the discordant pairs). J gaps: ordering accuracy of the run minus that of "
             f"the kappa-1 checkpoint on the same cases. Paper: single runs on {summary['paper_pairs']} pairs.")
    parts = [intro]
    for env, s in summary["envs"].items():
        parts.append(f"### {env}\n\n" + _kappa_env_table(s, summary["paper"][env] if env in summary["paper"] else
                                                          {"pairs": summary["paper_pairs"], "kappas": []}))
        notes = []
        for k, conf in s["confirmation"].items():
            notes.append(f"kappa {float(k):g}: McNemar p < {summary['alpha']:g} at seed {summary['seeds'][0]}: "
                         f"{conf['verdict']}.")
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


def kappa_sweep_figure(env_summary: Mapping, path, *, seeds: Sequence[int], title: str) -> Path:
    """Success vs kappa (the runs of ``seeds``, kappa 1 as a band) beside the J_pred gap vs kappa."""
    from . import plots

    primary = [r for r in env_summary["records"] if r["seed"] in [int(x) for x in seeds]]
    base = [r for r in primary if r["kappa"] == 1.0]
    others = sorted((r for r in primary if r["kappa"] != 1.0), key=lambda r: r["kappa"])
    hits = sum(sum(r["success"]) for r in base)
    n = sum(len(r["success"]) for r in base)
    gaps = [r for r in others if "missing" not in r["ordering_gap"]]
    paper = env_summary["paper"]
    missing_gap = next((r["ordering_gap"]["missing"] for r in others + base if "missing" in r["ordering_gap"]), "")
    return plots.plot_kappa_sweep(
        [r["kappa"] for r in others], [r["success_rate"] for r in others], [r["success_ci"] for r in others], path,
        baseline=hits / n, baseline_ci=wilson_interval(hits, n),
        gap_kappas=[r["kappa"] for r in gaps], gaps=[r["ordering_gap"]["pred"]["gap"] for r in gaps],
        gap_ci=[r["ordering_gap"]["pred"]["gap_ci"] for r in gaps],
        paper_kappas=paper["kappas"] if paper.get("success") else None,
        paper_success=[v / 100 for v in paper["success"]] if paper.get("success") else None,
        paper_pairs=paper["pairs"],
        gap_note="no J_pred gap: " + missing_gap.split(":")[0] if not gaps and missing_gap else "",
        title=f"{title}, {n // max(len(base), 1)} pairs, seed {', '.join(map(str, seeds))}")


def cases_record(env: str, settings: Mapping, cases: list, counts: Mapping) -> dict:
    """What identifies ordering cases (JSON; their pixels are rebuilt deterministically): ids and outcomes."""
    items = [{"case_id": c.case_id, "outcomes": c.outcomes.tolist()} for c in cases]
    digest = hashlib.sha256(json.dumps(items).encode()).hexdigest()
    return {"env": env, "settings": dict(settings), "discarded": dict(counts), "sha256": digest, "cases": items}


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
