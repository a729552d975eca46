"""Run logging: one ``metrics.csv`` of every scalar (with TensorBoard / W&B through TorchRL's
``get_logger`` next to it), and a recorder of the learned target spectrum over training.

``metrics.csv`` (in the run's output directory)::

    step,loss_prediction,loss_lambdareg,...,grad_norm,loss_total,lr
    10,0.4121,0.0873,...,0.9,0.4994,5e-05
    20,0.3355,0.0791,...

One header row (``step`` then every scalar in the order first logged), one row per logging step; a
cell is empty where that step did not log the metric. :func:`read_metrics` reads it back (NaN for
the empty cells); ``aniso_rl.eval.read_scalar_log(path, name)`` reads one column of it.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from torchrl.record.loggers import Logger

from ..files import atomic_write_bytes

__all__ = ["make_logger", "MetricsCSV", "MetricsLogger", "read_metrics", "SpectrumRecorder", "flatten_hparams",
           "METRICS_FILE", "HPARAMS_FILE"]


LOGGERS = ("csv", "tensorboard", "wandb", "none")
METRICS_FILE = "metrics.csv"
HPARAMS_FILE = "hparams.json"  # MetricsLogger.log_hparams: the run's resolved configuration


def make_logger(kind: str, log_dir: str | Path, exp_name: str, create: bool = True):
    """The run's logger: ``"csv"`` (default: ``log_dir/metrics.csv`` only), ``"tensorboard"`` or
    ``"wandb"`` (TorchRL's logger under ``log_dir/exp_name`` *and* ``metrics.csv``), or ``"none"``.

    Every kind but ``"none"`` returns a :class:`MetricsLogger`, so ``metrics.csv`` (and the recipe's
    ``curves.png`` drawn from it, and ``kappa_sweep``'s summaries read from it) exists whichever
    backend a run chose. ``create=False`` only validates ``kind`` and returns ``None`` (non-zero ranks
    of a DDP run), so a typo fails on every rank before any work.

    Why not ``torchrl.record.loggers.get_logger`` for all of it: its ``"csv"`` is TorchRL's
    ``CSVLogger``, which writes one headerless ``scalars/<name>.csv`` per metric (the layout users
    asked to replace); ``"tensorboard"`` and ``"wandb"`` do go through ``get_logger``.

    Example:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     logger = make_logger("csv", tmp, "run")
        ...     logger.log_scalar("loss", 0.5, step=10)
        ...     logger.log_scalar("lr", 1e-4, step=10)
        ...     print(Path(tmp, "metrics.csv").read_text(), end="")
        step,loss,lr
        10,0.5,0.0001
    """
    kind = (kind or "none").lower()
    if kind not in LOGGERS:
        raise ValueError(f"unknown logger {kind!r}: use one of {', '.join(LOGGERS)}")
    if kind == "none" or not create:
        return None
    also = None
    if kind != "csv":
        from torchrl.record.loggers import get_logger

        also = get_logger(kind, str(log_dir), exp_name)
    return MetricsLogger(log_dir, exp_name=exp_name, also=also)


def _plain_config(cfg) -> dict:
    """A DictConfig resolved to plain containers (a dict is used as it is)."""
    from omegaconf import DictConfig, OmegaConf

    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)
    if isinstance(cfg, Mapping):
        return dict(cfg)
    raise TypeError(f"hparams must be a dict or a DictConfig, got {type(cfg).__name__}")


def flatten_hparams(cfg, prefix: str = "") -> dict[str, int | float | str | bool]:
    """Nested config -> ``{"a.b": scalar}``: what TensorBoard's ``add_hparams`` accepts (int, float, str,
    bool). Lists and tuples become their JSON text, ``None`` becomes ``"None"`` (``add_hparams`` would drop
    the key), anything else its ``str``.

    Example:
        >>> flatten_hparams({"kappa": 2.0, "preset": {"name": "smoke", "train": {"lr": 1e-3}}, "dims": [1, 2],
        ...                  "tag": None})
        {'kappa': 2.0, 'preset.name': 'smoke', 'preset.train.lr': 0.001, 'dims': '[1, 2]', 'tag': 'None'}
    """
    out: dict[str, int | float | str | bool] = {}
    for key, value in _plain_config(cfg).items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten_hparams(dict(value), prefix=f"{name}."))
        elif isinstance(value, (bool, int, float, str)):
            out[name] = value
        elif isinstance(value, (list, tuple)):
            out[name] = json.dumps(list(value), default=str)
        else:
            out[name] = str(value)
    return out


def _format(value: float) -> str:
    # repr: the shortest text that reads back to the same float64, so read_metrics returns exactly what
    # was logged (a float32 loss 0.1 is 0.10000000149011612 as a float64, and is written so)
    return repr(float(value))


class MetricsCSV:
    """``step,<name>,...`` rows in one CSV file, written as they come (see the module docstring).

    :meth:`log` takes one (step, name) at a time; the current step's row is rewritten in place as its
    metrics arrive, so the file on disk holds everything logged up to the last call (a killed run loses
    at most the value being written). The header, and with it the whole file (atomically: temporary
    file + rename), is rewritten only when a new name appears: once per metric in the first logging
    step (~11 for LeWMLoss), rarely after. An existing file is continued, not overwritten (a
    resumed run appends to it; :meth:`truncate_after` first drops what the resume will redo).

    Example:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     m = MetricsCSV(Path(tmp) / "metrics.csv")
        ...     for step in (10, 20, 30):
        ...         m.log("loss", 1.0 / step, step)
        ...     m.log("kappa", 2.0, 30)  # a new column: the header grows, earlier rows get an empty cell
        ...     m.truncate_after(20)     # a resume from the step-20 checkpoint redoes step 30
        ...     print(m.path.read_text(), end="")
        step,loss,kappa
        10,0.1,
        20,0.05,
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns: list[str] = ["step"]
        if self.path.is_file() and self.path.stat().st_size:
            with self.path.open(newline="") as f:
                header = next(csv.reader(f), None)
            if not header or header[0] != "step":
                raise ValueError(f"{self.path} is not a metrics CSV (its first column is not 'step': {header})")
            self.columns = header
        self._step: int | None = None  # the step of the row being filled
        self._row: dict[str, str] = {}  # column -> formatted cell
        self._row_offset: int | None = None  # where that row starts in the file (None: not written yet)

    def _line(self, row: dict) -> str:
        out = io.StringIO()
        csv.writer(out, lineterminator="\n").writerow([row.get(c, "") for c in self.columns])
        return out.getvalue()

    def _rewrite(self, rows: list[dict]) -> None:
        atomic_write_bytes(self.path, (self._line({c: c for c in self.columns})
                                       + "".join(self._line(r) for r in rows)).encode())

    def _committed_rows(self) -> list[dict]:
        """The rows on disk before the one being filled (as text cells)."""
        if not self.path.is_file():
            return []
        data = self.path.read_bytes()
        if self._row_offset is not None:
            data = data[: self._row_offset]
        text = data.decode()
        rows = list(csv.DictReader(io.StringIO(text)))
        return [{k: v for k, v in r.items() if k is not None and v not in (None, "")} for r in rows]

    def log(self, name: str, value: float, step: int) -> None:
        """Record ``name = value`` at ``step`` (a new step starts a new row)."""
        step = int(step)
        if step != self._step:
            self._step, self._row, self._row_offset = step, {"step": str(step)}, None
        self._row[name] = _format(value)
        if name not in self.columns:
            rows = self._committed_rows()
            self.columns.append(name)
            self._rewrite(rows)
            self._row_offset = None
        self._write_row()

    def _write_row(self) -> None:
        if not self.path.is_file() or not self.path.stat().st_size:
            self._rewrite([])
        with self.path.open("r+b") as f:  # binary: byte offsets, seek anywhere
            if self._row_offset is None:
                end = f.seek(0, os.SEEK_END)
                f.seek(end - 1)
                if f.read(1) != b"\n":  # a killed writer's unterminated last line: do not glue onto it
                    f.write(b"\n")
                self._row_offset = f.tell()
            else:
                f.seek(self._row_offset)
            f.truncate()
            f.write(self._line(self._row).encode())
            f.flush()

    def truncate_after(self, step: int) -> None:
        """Drop the rows logged after ``step`` (a killed run logs past its last checkpoint; the resume
        from that checkpoint logs those steps again)."""
        self._step, self._row, self._row_offset = None, {}, None
        if not self.path.is_file():
            return
        rows = self._committed_rows()
        kept = [r for r in rows if int(float(r["step"])) <= step]
        if len(kept) != len(rows):
            self._rewrite(kept)


def read_metrics(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a ``metrics.csv``: ``{"step": int64 [R], name: float64 [R] (NaN where not logged), ...}``.

    Example:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     _ = Path(tmp, "metrics.csv").write_text("step,loss,lr\\n10,0.5,\\n20,0.25,1e-4\\n")
        ...     m = read_metrics(Path(tmp, "metrics.csv"))
        >>> m["step"].tolist(), m["loss"].tolist(), m["lr"].tolist()
        ([10, 20], [0.5, 0.25], [nan, 0.0001])
    """
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or not rows[0] or rows[0][0] != "step":
        raise ValueError(f"{path} is not a metrics CSV (no 'step,...' header)")
    header, body = rows[0], [r for r in rows[1:] if r]
    cols = list(zip(*[r + [""] * (len(header) - len(r)) for r in body])) if body else [()] * len(header)
    out = {"step": np.array([int(float(v)) for v in cols[0]], dtype=np.int64)}
    for name, values in zip(header[1:], cols[1:]):
        out[name] = np.array([float(v) if v.strip() else math.nan for v in values], dtype=np.float64)
    return out


class MetricsLogger(Logger):
    """A TorchRL ``Logger`` writing every scalar to ``log_dir/metrics.csv`` (:class:`MetricsCSV`),
    and forwarding every call to ``also`` (e.g. a ``TensorboardLogger``) when given.

    Args:
        log_dir: the run's output directory (``metrics.csv`` goes directly into it).
        exp_name: the experiment name (used by ``also``; kept for TorchRL's ``Logger`` interface).
        also: another TorchRL logger that receives every call too (``None``: metrics.csv only).

    Example:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     logger = MetricsLogger(tmp)
        ...     _ = logger.log_metrics({"loss": 0.5, "lr": 1e-4}, step=1)
        ...     read_metrics(logger.path)["loss"].tolist()
        [0.5]
    """

    def __init__(self, log_dir: str | os.PathLike, exp_name: str = "", also: Logger | None = None) -> None:
        self.also = also
        super().__init__(exp_name=exp_name, log_dir=str(log_dir))

    @property
    def path(self) -> Path:
        return self.experiment.path

    def _create_experiment(self) -> MetricsCSV:
        return MetricsCSV(Path(self.log_dir) / METRICS_FILE)

    def truncate_after(self, step: int) -> None:
        """See :meth:`MetricsCSV.truncate_after` (``also``'s own files are left as they are)."""
        self.experiment.truncate_after(step)

    def log_scalar(self, name: str, value: float, step: int | None = None) -> None:
        if step is None:
            raise ValueError("metrics.csv rows are keyed by step: log_scalar needs step=")
        self.experiment.log(name, value, step)
        if self.also is not None:
            self.also.log_scalar(name, value, step=step)

    def _forward(self, method: str, *args, **kwargs):
        if self.also is None:
            raise NotImplementedError(f"metrics.csv holds scalars only: {method} needs a TensorBoard or W&B logger")
        return getattr(self.also, method)(*args, **kwargs)

    def log_video(self, name: str, video, step: int | None = None, **kwargs) -> None:
        self._forward("log_video", name, video, step=step, **kwargs)

    def log_hparams(self, cfg) -> None:
        """Record the run's configuration: ``log_dir/hparams.json`` (nested, resolved, written atomically;
        each call replaces it: a resumed run records its own invocation's), and ``also``'s hparams:
        TensorBoard's as flat scalars (:func:`flatten_hparams`: its ``add_hparams`` takes int, float, str
        and bool values only), any other backend's (W&B: the run config) as the nested dict.

        Args:
            cfg: a ``dict`` or an OmegaConf ``DictConfig`` (resolved here).
        """
        config = _plain_config(cfg)
        atomic_write_bytes(Path(self.log_dir) / HPARAMS_FILE,
                           (json.dumps(config, indent=1, sort_keys=True, default=str) + "\n").encode())
        if self.also is not None:
            from torchrl.record.loggers import TensorboardLogger

            self.also.log_hparams(flatten_hparams(config) if isinstance(self.also, TensorboardLogger) else config)

    def log_histogram(self, name: str, data: Sequence, **kwargs):
        self._forward("log_histogram", name, data, **kwargs)

    def log_str(self, name: str, value: str, step: int | None = None) -> None:
        self._forward("log_str", name, value, step=step)

    def flush(self, timeout: float | None = None) -> None:
        if self.also is not None:
            self.also.flush()

    def shutdown(self, timeout: float | None = None) -> None:
        super().shutdown(timeout)  # flushes ``also`` first
        if self.also is not None:
            self.also.shutdown()

    def __repr__(self) -> str:
        return f"MetricsLogger(path={str(self.path)!r}, also={self.also!r})"


class SpectrumRecorder:
    """Trainer callback appending ``{"step", "variances"}`` (sorted, descending) to a JSON-lines file.

    The learned target of Lambda-Reg (``loss_module.regularizer.target``); a no-op for SIGReg.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)

    def truncate_after(self, step: int) -> None:
        """Drop entries logged after ``step`` (a killed run logs past its last checkpoint; a resume redoes them)."""
        if not self.path.is_file():
            return
        lines = [ln for ln in self.path.read_text().splitlines() if ln.strip()]
        kept = [ln for ln in lines if json.loads(ln)["step"] <= step]
        if len(kept) != len(lines):
            self.path.write_text("".join(ln + "\n" for ln in kept))

    def __call__(self, trainer, metrics) -> None:
        target = getattr(getattr(trainer.loss_module, "regularizer", None), "target", None)
        if target is None:
            return
        v = target.variances().detach().float().sort(descending=True).values.cpu().tolist()
        with self.path.open("a") as f:
            f.write(json.dumps({"step": trainer.step, "variances": v}) + "\n")
