"""Markdown and JSON writers for the diagnostics (every number goes to JSON; tables to markdown).

Layouts follow the paper: :func:`ranking_table` is Table ``action_ranking`` (Task | J_enc LeWM,
AnisoWM, Gap | J_pred LeWM, AnisoWM, Gap | Cases), :func:`kappa_sweep_table` is Table ``kappa_sweep``
(kappa rows x env columns), :func:`spectrum_table` the counts quoted in App. "Learned target
allocation".
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from ..files import atomic_write_json, atomic_write_text
from .ranking_accuracy import OrderingComparison
from .target_spectra import TargetSpectrum

__all__ = ["to_jsonable", "write_json", "write_markdown", "markdown_table", "ranking_table",
           "kappa_sweep_table", "spectrum_table", "retire_evaluation"]


def to_jsonable(obj: Any) -> Any:
    """numpy arrays/scalars, tensors, paths and dataclasses (their ``to_dict`` if any) -> JSON types;
    non-finite floats -> ``None`` (JSON has no NaN).

    Example:
        >>> to_jsonable({"a": np.arange(2), "b": float("nan"), "c": (np.float32(1.5),)})
        {'a': [0, 1], 'b': None, 'c': [1.5]}
    """
    if hasattr(obj, "to_dict") and callable(obj.to_dict):
        return to_jsonable(obj.to_dict())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(dataclasses.asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if hasattr(obj, "detach") and hasattr(obj, "cpu"):  # torch tensor
        obj = obj.detach().cpu().numpy()
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, os.PathLike):
        return str(obj)
    return obj


def write_json(obj: Any, path) -> Path:
    """Write ``to_jsonable(obj)`` (indented, keys in insertion order) atomically; returns the path.

    Through :func:`aniso_rl.files.atomic_write_json`: an interruption never leaves a half-written JSON
    under the final name.
    """
    return atomic_write_json(path, to_jsonable(obj), indent=2)


def retire_evaluation(eval_dir, *, reason: str) -> dict[str, Any] | None:
    """Move an earlier evaluation out of the way: ``eval_dir`` -> ``<eval_dir>.stale-<its time>``.

    ``recipes/train_lewm.py evaluate=false`` rewrites ``model.pt`` without evaluating it, so what
    ``eval/`` holds (``evaluation.json``, ``rollouts.pt``, the media) belongs to an earlier model; left
    in place it would pass for this model's (``rank_diagnostic`` reads ``eval/rollouts.pt``). Nothing
    is deleted. Returns what ``result.json`` records as ``"previous_evaluation"`` (``None`` if there
    was no ``eval_dir``): the moved ``evaluation.json``'s path, time and success rate, and ``reason``.

    Example:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     _ = write_json({"success_rate": 0.5, "success_ci": [0.2, 0.8], "num_pairs": 4},
        ...                    Path(tmp, "eval", "evaluation.json"))
        ...     prev = retire_evaluation(Path(tmp, "eval"), reason="an earlier run's")
        ...     Path(tmp, "eval").exists(), Path(prev["path"]).is_file(), prev["success_rate"]
        (False, True, 0.5)
    """
    eval_dir = Path(eval_dir)
    if not eval_dir.is_dir() or not any(eval_dir.iterdir()):
        return None
    evaluation = eval_dir / "evaluation.json"
    stamp_of = evaluation if evaluation.is_file() else eval_dir
    when = datetime.fromtimestamp(stamp_of.stat().st_mtime)
    dest = eval_dir.with_name(f"{eval_dir.name}.stale-{when:%Y-%m-%d_%H-%M-%S}")
    n = 1
    while dest.exists():  # two retirements within a second
        n += 1
        dest = eval_dir.with_name(f"{eval_dir.name}.stale-{when:%Y-%m-%d_%H-%M-%S}-{n}")
    summary: dict[str, Any] = {"path": str(dest / evaluation.name) if evaluation.is_file() else None,
                               "written_at": when.isoformat(timespec="seconds"), "reason": reason}
    if evaluation.is_file():
        try:
            ev = json.loads(evaluation.read_text())
        except (OSError, ValueError):
            ev = {}
        summary.update({k: ev.get(k) for k in ("success_rate", "success_ci", "num_pairs")})
        summary["model_path"] = (ev.get("config") or {}).get("model_path")
    eval_dir.rename(dest)
    return summary


def write_markdown(text: str, path) -> Path:
    """Write ``text`` (with a final newline) atomically; returns the path."""
    return atomic_write_text(path, text if text.endswith("\n") else text + "\n")


def _fmt(value: Any, floatfmt: str) -> str:
    if value is None:
        return "-"
    if isinstance(value, (float, np.floating)):
        return "-" if not math.isfinite(float(value)) else format(float(value), floatfmt)
    return str(value)


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]], *, floatfmt: str = ".3f") -> str:
    """A GitHub markdown table; floats formatted with ``floatfmt``, None/NaN as ``-``.

    Example:
        >>> print(markdown_table(["a", "b"], [[1, 0.5]]))
        | a | b |
        |---|---|
        | 1 | 0.500 |
    """
    lines = ["| " + " | ".join(map(str, headers)) + " |", "|" + "---|" * len(headers)]
    for row in rows:
        if len(row) != len(headers):
            raise ValueError(f"row {row} has {len(row)} cells for {len(headers)} headers")
        lines.append("| " + " | ".join(_fmt(v, floatfmt) for v in row) + " |")
    return "\n".join(lines)


def ranking_table(comparisons: Sequence[OrderingComparison], *, kinds: Sequence[str] = ("enc", "pred")) -> str:
    """The paper's ordering table, one row per env (gaps signed, ``+0.097``), plus the case count.

    Example:
        >>> acc = {k: {"LeWM": np.array([.5, .6]), "AnisoWM": np.array([.7, .6])} for k in ("enc", "pred")}
        >>> print(ranking_table([OrderingComparison("toy", ("LeWM", "AnisoWM"), ["0", "1"], acc)]))
        | Task | J_enc LeWM | J_enc AnisoWM | J_enc Gap | J_pred LeWM | J_pred AnisoWM | J_pred Gap | Cases |
        |---|---|---|---|---|---|---|---|
        | toy | 0.550 | 0.650 | +0.100 | 0.550 | 0.650 | +0.100 | 2 |
    """
    if not comparisons:
        raise ValueError("no comparisons")
    names = comparisons[0].names
    headers = ["Task"]
    for kind in kinds:
        headers += [f"J_{kind} {names[0]}", f"J_{kind} {names[1]}", f"J_{kind} Gap"]
    headers.append("Cases")
    rows = []
    for comp in comparisons:
        row: list[Any] = [comp.env]
        for kind in kinds:
            if kind in comp.accuracy:
                row += [comp.mean(kind, comp.names[0]), comp.mean(kind, comp.names[1]), f"{comp.gap(kind):+.3f}"]
            else:
                row += [None, None, None]
        row.append(len(comp.case_ids))
        rows.append(row)
    return markdown_table(headers, rows)


def kappa_sweep_table(success: Mapping[str, Mapping[float, float]], *,
                      condition: Mapping[str, Mapping[float, float]] | None = None, floatfmt: str = ".1f") -> str:
    """kappa rows x env columns of success (e.g. %); with ``condition``, a ``(cond)`` column per env
    holding the realised target condition number.

    Example:
        >>> print(kappa_sweep_table({"TwoRoom": {2.0: 90.0, 1.25: 88.0}}))
        | kappa | TwoRoom |
        |---|---|
        | 1.25 | 88.0 |
        | 2 | 90.0 |
    """
    envs = list(success)
    kappas = sorted({float(k) for env in envs for k in success[env]})
    headers = ["kappa"]
    for env in envs:
        headers.append(env)
        if condition is not None:
            headers.append(f"{env} (cond)")
    rows = []
    for k in kappas:
        row: list[Any] = [f"{k:g}"]
        for env in envs:
            row.append(success[env].get(k))
            if condition is not None:
                c = condition.get(env, {}).get(k)
                row.append(None if c is None else f"{c:.2f}")
        rows.append(row)
    return markdown_table(headers, rows, floatfmt=floatfmt)


def spectrum_table(spectra: Mapping[str, TargetSpectrum]) -> str:
    """env | D | coordinates above the mean variance | condition number | step."""
    rows = [[env, s.dim, s.count_above_mean, s.condition_number, s.step] for env, s in spectra.items()]
    return markdown_table(["Task", "D", "above mean", "condition number", "step"], rows)
