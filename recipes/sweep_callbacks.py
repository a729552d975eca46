"""Hydra callbacks of ``recipes/train_lewm.py``'s multiruns (``configs/train_lewm.yaml``: ``hydra.callbacks``).

    python recipes/train_lewm.py -m env=tworoom,pusht seed=1,2 kappa=1,2 split_seed=0 preset=smoke hydra/launcher=joblib
    python recipes/compare.py aggregate_only=true results_dir=outputs/train_lewm/multirun/<time> readme=null

:class:`RunRecords`, in a multirun only (a single run does nothing here):

- before a job, it waits while another job of the sweep collects the job's dataset (two jobs of one env
  started at once, e.g. by the joblib launcher, would both collect into one ``data_dir``, and the second
  is refused: one writer per dataset folder). The first job of a dataset holds ``.<data_dir name>.sweep-lock``
  beside it until the dataset is complete (or the job ends); the others wait for it, then find it complete.
- after a job that finished and evaluated, it writes the job's run record, the one ``recipes/compare.py``
  writes (``aniso_rl.eval.report.record_run``, with the ``run_dir`` it lies in), to
  ``<sweep dir>/runs/<env>_<arm>_seed<s>.json``: the sweep directory is a ``results_dir`` that
  ``compare.py aggregate_only=true`` summarises. The arm is the job's values of the keys the sweep varies
  besides ``env`` and ``seed`` (``kappa=1,2``: ``kappa1`` / ``kappa2``, the comparison's record names);
  the overrides every job shares (but those the comparison's protocol names: env, preset, seeds, out_dir,
  data_dir, pairs...) are the record's ``train_overrides``.

Imported by hydra from ``recipes/`` (the script's folder, on ``sys.path``); the launchers' workers (joblib's
processes, submitit's cluster jobs) get it pickled by value, so they need not import it.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Any

from hydra.core.utils import JobStatus
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger("sweep_callbacks")


def _multirun(config: DictConfig) -> bool:
    return config.hydra.mode == RunMode.MULTIRUN


def _parse(overrides) -> list:
    from hydra.core.override_parser.overrides_parser import OverridesParser

    return OverridesParser.create().parse_overrides([str(o) for o in overrides])


def swept_keys(sweep_dir: Path) -> set[str]:
    """The keys a sweep varies: its command line's sweeps (``seed=1,2``) and ``hydra.sweeper.params``."""
    multirun = OmegaConf.load(sweep_dir / "multirun.yaml")
    params = OmegaConf.select(multirun, "hydra.sweeper.params") or {}
    lines = [*multirun.hydra.overrides.task, *(f"{k}={v}" for k, v in params.items())]
    return {o.key_or_group for o in _parse(lines) if o.is_sweep_override()}


def job_record(config: DictConfig, cfg: DictConfig) -> tuple[Path, dict]:
    """(path, record) of a finished multirun job (``config``: its hydra config, ``cfg``: its task config, whose
    ``out_dir`` train_lewm.py resolved to the job's own)."""
    from aniso_rl.eval import report

    sweep_dir = Path(config.hydra.sweep.dir)
    swept = swept_keys(sweep_dir)
    job = _parse(config.hydra.overrides.task)
    arm = report.multirun_arm(float(cfg.kappa), [o.input_line for o in job if o.key_or_group in swept - {"env", "seed", "kappa"}])
    shared = [o.input_line for o in job if o.key_or_group not in swept and o.key_or_group not in report.PROTOCOL_ARGUMENTS]
    record = report.record_run(cfg.out_dir, env=str(cfg.env.name), arm=arm, seed=int(cfg.seed),
                               split_seed=int(cfg.split_seed), pair_seed=int(cfg.preset.eval.seed),
                               data_seed=int(cfg.data_seed), train_overrides=shared,
                               preset=OmegaConf.to_container(cfg.preset, resolve=False), keep_run_dir=True)
    return sweep_dir / "runs" / f"{report.run_name(record['env'], arm, record['seed'])}.json", record


class RunRecords(Callback):
    """A multirun job waits for a dataset another job collects, and writes its run record to the sweep dir."""

    def __init__(self) -> None:
        self._held: tuple[Any, threading.Event, threading.Thread] | None = None

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        # The launchers pickle this callback into their workers (joblib's loky processes, submitit's cluster
        # jobs), which need not have recipes/ on sys.path: pickle this module by value, not by name.
        import importlib
        import sys

        for name in ("cloudpickle", "joblib.externals.cloudpickle"):
            try:
                importlib.import_module(name).register_pickle_by_value(sys.modules[__name__])
            except (ImportError, AttributeError):  # no such pickler here (or one before by-value pickling)
                pass

    def on_job_start(self, config: DictConfig, **kwargs: Any) -> None:
        if not _multirun(config):
            return
        import multiprocessing

        if multiprocessing.get_start_method(allow_none=True) == "loky":
            # A joblib worker's default start method is loky's, which the processes it starts (the data
            # collection's workers) cannot set up ("cannot find context for 'loky'"): theirs is spawn's.
            multiprocessing.set_start_method("spawn", force=True)
        self._wait_for_dataset(Path(str(config.data_dir)))

    def _wait_for_dataset(self, data_dir: Path) -> None:
        import fcntl

        from aniso_rl.data.storage import is_complete

        if is_complete(data_dir):
            return
        data_dir.parent.mkdir(parents=True, exist_ok=True)
        lock = open(data_dir.parent / f".{data_dir.name}.sweep-lock", "w")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            log.info("waiting for %s: another job of the sweep collects it", data_dir)
            fcntl.flock(lock, fcntl.LOCK_EX)  # until that job's dataset is complete (or the job ended)
        if is_complete(data_dir):
            lock.close()
            return
        # this job collects it: hold the lock until the dataset is complete, or the job ends
        done = threading.Event()

        def release() -> None:
            while not done.wait(1.0) and not is_complete(data_dir):
                pass
            lock.close()

        thread = threading.Thread(target=release, daemon=True)
        thread.start()
        self._held = (lock, done, thread)

    def on_job_end(self, config: DictConfig, job_return: Any, **kwargs: Any) -> None:
        if self._held is not None:
            _, done, thread = self._held
            done.set()
            thread.join()
            self._held = None
        if not _multirun(config) or job_return.status != JobStatus.COMPLETED or not job_return.cfg.evaluate:
            return
        from aniso_rl.eval import tables

        try:
            path, record = job_record(config, job_return.cfg)
        except (RuntimeError, FileNotFoundError) as e:  # the job itself finished: its sweep goes on
            log.error("job %s: no run record (%s)", config.hydra.job.num, e)
            return
        tables.write_json(record, path)
        log.info("job %s: run record %s", config.hydra.job.num, path)
