"""Prediction loss vs planning success across runs (paper App. "Additional prediction diagnostics").

Shape letters: R runs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .local_cost import spearman_rho

__all__ = ["RunSummary", "prediction_vs_success"]


@dataclass
class RunSummary:
    """One trained run: its final latent prediction loss (own coordinates) and planning success."""

    name: str
    kappa: float
    prediction_loss: float
    success: float
    seed: int | None = None


def prediction_vs_success(runs: Sequence[RunSummary]) -> dict[str, Any]:
    """Scatter data across runs: arrays ``kappa``, ``prediction_loss``, ``success``, ``names``, the
    indices ``best_planning`` and ``lowest_loss`` (ties: first), whether they coincide, and Spearman
    rho(loss, success). The MSE lives in each run's own representation (App. "Additional prediction
    diagnostics"): a diagnostic, not a common physical error.

    Example:
        >>> d = prediction_vs_success([RunSummary("a", 2, 0.1, 0.8), RunSummary("b", 4, 0.2, 0.9)])
        >>> d["best_planning"], d["lowest_loss"], d["same_run"]
        (1, 0, False)
    """
    if not runs:
        raise ValueError("no runs")
    loss = np.array([r.prediction_loss for r in runs], dtype=np.float64)
    success = np.array([r.success for r in runs], dtype=np.float64)
    best, lowest = int(np.argmax(success)), int(np.argmin(loss))
    return {
        "names": [r.name for r in runs],
        "kappa": np.array([r.kappa for r in runs], dtype=np.float64),
        "prediction_loss": loss,
        "success": success,
        "best_planning": best,
        "lowest_loss": lowest,
        "same_run": best == lowest,
        "spearman": spearman_rho(loss, success) if len(runs) > 1 else math.nan,
    }
