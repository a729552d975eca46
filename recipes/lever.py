"""One lever (a change of the training setting) tried on the comparison's data and evaluation pairs.

    python recipes/lever.py lever_env=pusht 'overrides=["preset.train.steps=16000"]'
    python recipes/lever.py lever_env=cube 'overrides=["preset.data.episodes=4000"]' name=cube_4000ep_kappa1_seed3072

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

A recorded lever is not rerun; delete its JSON to record it again from its run directory.
"""

from __future__ import annotations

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


def lever_name(env: str, overrides, kappa: float, seed: int) -> str:
    """``pusht_steps16000_kappa1_seed3072`` for ``["preset.train.steps=16000"]``: each override's last key
    component and its value."""
    parts = []
    for item in overrides:
        key, sep, value = str(item).partition("=")
        if not sep:
            raise ValueError(f"override {item!r} is not key=value")
        parts.append(re.sub(r"[^A-Za-z0-9._]+", "-", key.rsplit(".", 1)[-1] + value).strip("-"))
    return f"{env}_{'_'.join(parts)}_{compare.run_name(env, kappa, seed).split('_', 1)[1]}"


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
    env, kappa, seed = str(cfg.lever_env), float(cfg.kappa), int(cfg.seed)
    name = cfg.name or lever_name(env, cfg.overrides, kappa, seed)
    path = Path(cfg.levers_dir) / f"{name}.json"
    if path.is_file():
        record = json.loads(path.read_text())
        log.info("%s is recorded: not rerun (delete it to record it again)", path)
    else:
        run_dir = Path(cfg.out_dir) / "levers" / name
        if not (run_dir / "result.json").is_file() or not (run_dir / "eval" / "evaluation.json").is_file():
            data = [f"data_dir={cfg.data_dirs[env]}"] if env in cfg.data_dirs else []
            compare._python("train_lewm.py", [*compare._common(cfg, env), f"kappa={kappa}", f"seed={seed}",
                                              f"out_dir={run_dir}", f"data_seed={cfg.data_seed}", "require_data_seed=true",
                                              "evaluate=true", *data, *list(cfg.train_overrides), *list(cfg.overrides)])
        record = compare.record_run(cfg, env, kappa, seed, run_dir)
        results = Path(cfg.results_dir)
        baseline_path = results / "runs" / f"{compare.run_name(env, kappa, seed)}.json"
        baseline = json.loads(baseline_path.read_text()) if baseline_path.is_file() else None
        pairs_path = results / "pairs" / f"{env}.json"
        pair_record = json.loads(pairs_path.read_text()) if pairs_path.is_file() else None
        data_dir = json.loads((run_dir / "result.json").read_text())["dataset"]
        record["lever"] = lever_block(record, baseline, baseline_path, cfg.overrides, pair_record, data_dir)
        tables.write_json(record, path)
    print(describe(record))
    return record


if __name__ == "__main__":
    main()
