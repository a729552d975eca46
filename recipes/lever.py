"""One lever (a change of the training setting) tried on the comparison's data and evaluation pairs.

    python recipes/lever.py lever_env=pusht 'overrides=["preset.train.steps=16000"]'
    python recipes/lever.py lever_env=cube 'overrides=["preset.data.episodes=4000"]' name=cube_more_data

The run is ``recipes/compare.py``'s (same preset and tuned file, ``data_seed``, ``split_seed``,
``pair_seed``, ``num_pairs``) plus ``overrides``, trained and evaluated in ``out_dir/levers/<name>``
(resumes if interrupted). Its record, ``levers_dir/<name>.json``, is a comparison run record (per-pair
successes, rates, losses, timings, compute) with a ``lever`` block against the comparison's run of the
same env, kappa and seed (``results_dir/runs/<env>_kappa<k>_seed<s>.json``):

- the same dataset and pairs (overrides that keep the data and split): *paired*, the success difference
  with its bootstrap interval over pairs, the discordant pairs and the exact McNemar p, and both on the
  pairs not solved at the start (the env's pair record);
- another resolution: the same episodes rendered anew, so the same pairs are the same tasks (checked: the
  lever's dataset holds the pair record's states at the pairs' rows): *paired* as well, ``pairing`` says so;
- other pairs (more episodes change the split) or other states: *unpaired*, each rate with its Wilson
  interval, and the reason.

Its name is the env, each override's last key component and value, an 8-digit hash of the exact
override list (``1e-2`` and ``1e+2`` are two levers) and the kappa and seed. A recorded lever is not
rerun: its record is reused when it records the same env, kappa, seed and exact overrides, and the
invocation's comparison settings (preset, train overrides, pairs, seeds); a record of that name that
does not is refused. A record named before the hash (``pusht_steps16000_kappa1_seed3072.json``) is reused
under the same condition. Delete a record to record it again from its run directory. Overrides of what
lever.py sets itself (``kappa``, ``seed``, ``env``, ``out_dir``, the split, data and pair seeds...) are
refused before any run: use ``kappa=``, ``seed=``, ``lever_env=``... instead.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import logging
import re
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig

from aniso_rl.eval import tables
from aniso_rl.eval.comparison import compare_paired

log = logging.getLogger("lever")
RECIPES = Path(__file__).parent


def _load_compare():
    spec = importlib.util.spec_from_file_location("compare_recipe", RECIPES / "compare.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


compare = _load_compare()  # the comparison's protocol and run records, not a copy of them


# The arguments lever.py sets for its run (compare.py's, with lever.py's own settings to use instead)
OWN_ARGUMENTS = {**compare.OWN_ARGUMENTS, "env": "lever_env", "kappa": "kappa", "seed": "seed",
                 "out_dir": "out_dir (the run goes to out_dir/levers/<name>)"}


def _readable(overrides) -> str:
    parts = []
    for item in overrides:
        key, sep, value = str(item).partition("=")
        if not sep:
            raise ValueError(f"override {item!r} is not key=value")
        parts.append(re.sub(r"[^A-Za-z0-9._]+", "-", key.rsplit(".", 1)[-1] + value).strip("-"))
    return "_".join(parts)


def lever_name(env: str, overrides, kappa: float, seed: int) -> str:
    """``pusht_steps16000_<hash>_kappa1_seed3072`` for ``["preset.train.steps=16000"]``: each override's last key
    component and its value (readable, not one-to-one: ``1e+2`` reads ``1e-2``), then the first 8 hex digits of
    the SHA-256 of the exact override list, which tells them apart.

    Example:
        >>> lever_name("pusht", ["preset.train.lr=1e-2"], 1.0, 3072) != lever_name("pusht", ["preset.train.lr=1e+2"], 1.0, 3072)
        True
    """
    digest = hashlib.sha256(json.dumps([str(o) for o in overrides]).encode()).hexdigest()[:8]
    return f"{env}_{_readable(overrides)}_{digest}_{compare.run_name(env, kappa, seed).split('_', 1)[1]}"


def legacy_lever_name(env: str, overrides, kappa: float, seed: int) -> str:
    """The name records had before the hash (``pusht_steps16000_kappa1_seed3072``): looked up too, and reused
    only where the record's overrides are the request's."""
    return f"{env}_{_readable(overrides)}_{compare.run_name(env, kappa, seed).split('_', 1)[1]}"


def stored_mismatch(record: dict, cfg: DictConfig, env: str, kappa: float, seed: int) -> str | None:
    """How a stored lever record differs from this request (``None``: it is this lever, reuse it)."""
    lever = record.get("lever")
    recorded = lever.get("overrides") if isinstance(lever, dict) else None
    if recorded is None:
        return "records no lever overrides (a record written before lever.py, its lever described in words)"
    if recorded != [str(o) for o in cfg.overrides]:
        return f"records the overrides {recorded}, not {[str(o) for o in cfg.overrides]}"
    for field, value in (("env", env), ("kappa", kappa), ("seed", seed)):
        if record.get(field) != value:
            return f"records {field} {record.get(field)!r}, not {value!r}"
    return compare.settings_mismatch(record, cfg)


def repository_path(path: Path) -> str:
    """``path`` relative to the git checkout that holds it (``results/compare_cpu/runs/...``), so a record
    names its baseline the same way wherever the checkout lies and whether ``results_dir`` was given
    relative or absolute; as given when no checkout holds it."""
    resolved = Path(path).resolve()
    for parent in resolved.parents:
        if (parent / ".git").exists():  # a directory in a clone, a file in a worktree
            return resolved.relative_to(parent).as_posix()
    return str(path)


def lever_block(record: dict, baseline: dict | None, baseline_path: Path, overrides, pair_record: dict | None,
                data_dir: str | Path | None = None) -> dict:
    """The lever's comparison with its baseline run: paired where both planned the same pairs, unpaired
    (with the reason) otherwise.

    The same pairs: the same rows of the same dataset, or of the same episodes rendered at another
    resolution (``data_dir``, the lever's dataset, holds the states of ``pair_record``, the env's pair
    record of the baseline's dataset: ``compare.pair_states_match``); ``pairing`` says which.
    """
    block = {"overrides": [str(o) for o in overrides], "baseline": repository_path(baseline_path)}
    if baseline is None:
        return {**block, "paired": False, "why": "no baseline record"}
    block["baseline_success_rate"], block["baseline_success_ci"] = baseline["success_rate"], baseline["success_ci"]
    if record["pairs"] != baseline["pairs"]:
        return {**block, "paired": False, "why": "other evaluation pairs than the baseline's (another split)"}
    if pair_record is not None and not compare.same_data(baseline, pair_record):
        pair_record = None  # describes other data than the baseline's
    if compare.same_data(record, baseline) and compare.same_data(record, pair_record):
        block["pairing"] = "the same dataset"
    elif (pair_record is not None and data_dir is not None and record["pairs"] == pair_record["pairs"]
          and compare.pair_states_match(pair_record, data_dir)[0]):
        block["pairing"] = "the same states at the pairs' rows (the same episodes, another rendering)"
    else:
        return {**block, "paired": False, "why": "another dataset than the baseline's (other states at the pairs' rows"
                + (")" if pair_record is not None else ", or no pair record of the baseline's data to tell)")}
    c = compare_paired(np.asarray([baseline["success"]], dtype=bool), np.asarray([record["success"]], dtype=bool))
    block.update(paired=True, difference=c.difference, difference_ci=list(c.difference_ci),
                 only_baseline=c.only_a, only_lever=c.only_b, mcnemar_p=c.mcnemar_p)
    unsolved = compare.unsolved_at_start([baseline], [record], pair_record)
    if unsolved is not None:
        block["unsolved_at_start"] = {"num_pairs": unsolved["num_pairs"], "baseline": unsolved["LeWM"],
                                      "lever": unsolved["AnisoWM"], "random": unsolved["random"]}
    return block


def describe(record: dict) -> str:
    lever = record["lever"]
    line = (f"{record['env']} kappa {record['kappa']:g} seed {record['seed']} with {' '.join(lever['overrides'])}: "
            f"{100 * record['success_rate']:.1f} % of {record['num_pairs']} pairs")
    if lever["paired"]:
        lo, hi = lever["difference_ci"]
        return (f"{line}; baseline {100 * lever['baseline_success_rate']:.1f} % on the same pairs: "
                f"{100 * lever['difference']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}], discordant "
                f"{lever['only_baseline']} / {lever['only_lever']}, McNemar p {lever['mcnemar_p']:.3g}")
    return f"{line}; unpaired ({lever['why']})"


@hydra.main(config_path="configs", config_name="lever", version_base=None)
def main(cfg: DictConfig) -> dict:
    if not cfg.overrides:
        raise ValueError("overrides is empty: a lever is a change of the training setting "
                         "(e.g. 'overrides=[\"preset.train.steps=16000\"]')")
    compare.check_overrides(cfg.overrides, "overrides", OWN_ARGUMENTS)
    compare.check_overrides(cfg.train_overrides, "train_overrides", OWN_ARGUMENTS)
    env, kappa, seed = str(cfg.lever_env), float(cfg.kappa), int(cfg.seed)
    name = cfg.name or lever_name(env, cfg.overrides, kappa, seed)
    path = Path(cfg.levers_dir) / f"{name}.json"
    legacy = None if cfg.name else Path(cfg.levers_dir) / f"{legacy_lever_name(env, cfg.overrides, kappa, seed)}.json"
    record = None
    if path.is_file():
        record = compare.read_record(path)
        if why := stored_mismatch(record, cfg, env, kappa, seed):
            raise RuntimeError(f"{path} {why}: another lever under this name (pass another name=, or move it aside)")
    elif legacy is not None and legacy.is_file():
        stored = compare.read_record(legacy)
        if why := stored_mismatch(stored, cfg, env, kappa, seed):
            log.info("%s %s: another lever, not reused", legacy, why)
        else:
            path, record = legacy, stored
    if record is not None:
        log.info("%s is recorded: not rerun (delete it to record it again)", path)
    else:
        run_dir = Path(cfg.out_dir) / "levers" / name
        args = compare.train_arguments(cfg, env, kappa, seed, run_dir, extra=cfg.overrides)
        if not (run_dir / "result.json").is_file() or not (run_dir / "eval" / "evaluation.json").is_file():
            compare._python("train_lewm.py", args)
        else:
            compare.check_run_arguments(run_dir, args)
        record = compare.record_run(cfg, env, kappa, seed, run_dir)
        results = Path(cfg.results_dir)
        baseline_path = results / "runs" / f"{compare.run_name(env, kappa, seed)}.json"
        baseline = compare.read_record(baseline_path) if baseline_path.is_file() else None
        pairs_path = results / "pairs" / f"{env}.json"
        pair_record = compare.read_record(pairs_path) if pairs_path.is_file() else None
        data_dir = json.loads((run_dir / "result.json").read_text())["dataset"]
        record["lever"] = lever_block(record, baseline, baseline_path, cfg.overrides, pair_record, data_dir)
        tables.write_json(record, path)
    print(describe(record))
    return record


if __name__ == "__main__":
    main()
