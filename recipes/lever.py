"""One lever (a change of the training setting) tried on the comparison's data and evaluation pairs.

    python recipes/lever.py lever_env=pusht 'overrides=["preset.train.steps=16000"]'
    python recipes/lever.py lever_env=cube 'overrides=["preset.data.episodes=4000"]' name=cube_more_data

The run is ``recipes/compare.py``'s (same preset and tuned file, ``data_seed``, ``split_seed``,
``pair_seed``, ``num_pairs``) plus ``overrides``, trained and evaluated in ``out_dir/levers/<name>``
(resumes if interrupted). Its record, ``levers_dir/<name>.json``, is a comparison run record with a
``lever`` block against the comparison's run of the same env, kappa and seed
(``results_dir/runs/<env>_kappa<k>_seed<s>.json``): paired where both planned the same pairs (the same
dataset, or the same episodes at another resolution), unpaired with the reason otherwise
(``aniso_rl.eval.report.lever_block``).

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

import json
import logging
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from aniso_rl.eval import report, tables
from aniso_rl.eval.report import lever_name, legacy_lever_name, read_record

log = logging.getLogger("lever")
RECIPES = Path(__file__).parent

# The arguments lever.py sets for its run (compare.py's, with lever.py's own settings to use instead)
OWN_ARGUMENTS = {**report.PROTOCOL_ARGUMENTS, "env": "lever_env", "kappa": "kappa", "seed": "seed",
                 "out_dir": "out_dir (the run goes to out_dir/levers/<name>)"}


def _python(recipe: str, args: list[str]) -> None:
    report.run_script([sys.executable, str(RECIPES / recipe), *args])


def settings(cfg: DictConfig) -> dict:
    return report.protocol_settings(preset=cfg.preset.name, train_overrides=cfg.train_overrides,
                                    num_pairs=cfg.num_pairs, split_seed=cfg.split_seed, pair_seed=cfg.pair_seed,
                                    data_seed=cfg.data_seed)


def stored(cfg: DictConfig, env: str, kappa: float, seed: int) -> tuple[Path, dict | None]:
    """The lever's record path and its record where one is stored for this request (a record under the
    requested name of another lever is refused; one under its name before the hash is only looked up)."""
    name = cfg.name or lever_name(env, cfg.overrides, kappa, seed)
    path = Path(cfg.levers_dir) / f"{name}.json"
    legacy = None if cfg.name else Path(cfg.levers_dir) / f"{legacy_lever_name(env, cfg.overrides, kappa, seed)}.json"
    if path.is_file():
        record = read_record(path)
        if why := report.lever_mismatch(record, cfg.overrides, env, kappa, seed, settings(cfg)):
            raise RuntimeError(f"{path} {why}: another lever under this name (pass another name=, or move it aside)")
        return path, record
    if legacy is not None and legacy.is_file():
        record = read_record(legacy)
        if why := report.lever_mismatch(record, cfg.overrides, env, kappa, seed, settings(cfg)):
            log.info("%s %s: another lever, not reused", legacy, why)
        else:
            return legacy, record
    return path, None


@hydra.main(config_path="configs", config_name="lever", version_base=None)
def main(cfg: DictConfig) -> dict:
    if not cfg.overrides:
        raise ValueError("overrides is empty: a lever is a change of the training setting "
                         "(e.g. 'overrides=[\"preset.train.steps=16000\"]')")
    report.check_overrides(cfg.overrides, "overrides", OWN_ARGUMENTS)
    report.check_overrides(cfg.train_overrides, "train_overrides", OWN_ARGUMENTS)
    env, kappa, seed = str(cfg.lever_env), float(cfg.kappa), int(cfg.seed)
    path, record = stored(cfg, env, kappa, seed)
    if record is not None:
        log.info("%s is recorded: not rerun (delete it to record it again)", path)
    else:
        run_dir = Path(cfg.out_dir) / "levers" / path.stem
        args = report.train_arguments(env, preset=cfg.preset.name, split_seed=cfg.split_seed, num_pairs=cfg.num_pairs,
                                      pair_seed=cfg.pair_seed, kappa=kappa, seed=seed, out_dir=run_dir,
                                      data_seed=cfg.data_seed, data_dir=cfg.data_dirs.get(env),
                                      train_overrides=cfg.train_overrides, extra=cfg.overrides)
        if not (run_dir / "result.json").is_file() or not (run_dir / "eval" / "evaluation.json").is_file():
            _python("train_lewm.py", args)
        else:
            report.check_run_arguments(run_dir, args)
        record = report.record_run(run_dir, env=env, arm=report.Arm("", kappa), seed=seed, split_seed=cfg.split_seed,
                                   pair_seed=cfg.pair_seed, data_seed=cfg.data_seed, train_overrides=cfg.train_overrides)
        results = Path(cfg.results_dir)
        baseline_path = results / "runs" / f"{report.run_name(env, kappa, seed)}.json"
        baseline = read_record(baseline_path) if baseline_path.is_file() else None
        pairs_path = results / "pairs" / f"{env}.json"
        pair_record = read_record(pairs_path) if pairs_path.is_file() else None
        data_dir = json.loads((run_dir / "result.json").read_text())["dataset"]
        record["lever"] = report.lever_block(record, baseline, baseline_path, cfg.overrides, pair_record, data_dir)
        tables.write_json(record, path)
    print(report.describe_lever(record))
    return record


if __name__ == "__main__":
    main()
