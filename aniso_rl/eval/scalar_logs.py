"""Scalar training logs read back: one logged quantity as (steps, values).

Shape letters: T logged steps.

Reads the run folder's ``metrics.csv`` (``aniso_rl.training.loggers.MetricsCSV``: a header row
``step,<names>``, empty cells where a step did not log the quantity) and TorchRL ``CSVLogger`` folders
(``scalars/<name>.csv``, headerless ``step,value`` lines).
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

__all__ = ["read_scalar_log", "final_scalar"]

PathLike = str | os.PathLike


def _locate_scalar_file(path: Path, name: str) -> Path:
    if path.is_file():
        return path
    for candidate in (path / "metrics.csv", path / "scalars" / f"{name}.csv", path / f"{name}.csv"):
        if candidate.is_file():
            return candidate
    hits = sorted(path.rglob(f"{name}.csv")) if path.is_dir() else []
    if len(hits) != 1:
        raise FileNotFoundError(f"expected one {name}.csv under {path}, found {[str(h) for h in hits]}")
    return hits[0]


def read_scalar_log(path: PathLike, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Read one logged scalar as (steps [T], values [T]), sorted by step.

    Args:
        path: a run folder with ``metrics.csv`` (header ``step,<names>``), a TorchRL ``CSVLogger`` folder
            (``<dir>/scalars/<name>.csv``, searched recursively, headerless ``step,value`` lines), that
            file itself, or a CSV with a header row holding a ``step`` column and a ``name`` column.
        name: e.g. ``"target_condition_number"`` or ``"loss_prediction"``.

    Example:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     d = Path(tmp) / "scalars"; d.mkdir()
        ...     _ = (d / "x.csv").write_text("20,2.0\\n10,1.5\\n")
        ...     read_scalar_log(tmp, "x")
        (array([10, 20]), array([1.5, 2. ]))
    """
    file = _locate_scalar_file(Path(path), name)
    with open(file, newline="") as fh:
        rows = [r for r in csv.reader(fh) if r]
    if not rows:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    try:
        float(rows[0][0])
        header = None
    except ValueError:
        header = [h.strip() for h in rows[0]]
        rows = rows[1:]
    if header is None:
        steps = [int(float(r[0])) for r in rows]
        values = [float(r[1]) for r in rows]
    else:
        if "step" not in header or name not in header:
            raise KeyError(f"{file} has columns {header}; need 'step' and {name!r}")
        i, j = header.index("step"), header.index(name)
        pairs = [(int(float(r[i])), float(r[j])) for r in rows if len(r) > j and r[j].strip() != ""]
        steps, values = [p[0] for p in pairs], [p[1] for p in pairs]
    steps_a, values_a = np.asarray(steps, dtype=np.int64), np.asarray(values, dtype=np.float64)
    order = np.argsort(steps_a, kind="stable")
    return steps_a[order], values_a[order]


def final_scalar(path: PathLike, name: str, *, last: int = 1) -> float:
    """Mean of the last ``last`` logged values of ``name`` (e.g. the final prediction loss of a run)."""
    _, values = read_scalar_log(path, name)
    if values.size == 0:
        raise ValueError(f"no values of {name!r} in {path}")
    return float(values[-max(1, int(last)):].mean())
