"""Learned target spectra (paper App. "Learned target allocation").

Shape letters: D latent dim, K checkpoints, T logged steps.

The variances v = D softmax(alpha) of Lambda-Reg's target, sorted, the number of coordinates above the
mean variance (the paper quotes 95-124 of 192 at kappa = 2) and the condition number
(:func:`target_spectrum`); their evolution over training from checkpoints
(:func:`target_spectrum_evolution`, the right panel of the spectra figure) or from the training run's
spectrum log (:func:`spectrum_evolution_from_log`); the target condition number over training against
its bound (:func:`condition_number_trace`, the target-condition figure: the bound is reached for
kappa <= 8, not at kappa = 16).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ..objectives.regularizers import GaussianTarget
from .scalar_logs import PathLike, read_scalar_log

__all__ = [
    "TargetSpectrum",
    "SpectrumEvolution",
    "ConditionTrace",
    "target_spectrum",
    "target_spectrum_evolution",
    "spectrum_evolution_from_log",
    "condition_number_trace",
]


@dataclass
class TargetSpectrum:
    """A learned target Lambda = diag(v).

    Attributes:
        variances: [D] sorted in decreasing order (sum D).
        count_above_mean: coordinates with v > mean(v) (mean is 1 by construction).
        condition_number: max v / min v.
        step: training step of the checkpoint, if known.
    """

    variances: np.ndarray
    count_above_mean: int
    condition_number: float
    step: int | None = None

    @property
    def dim(self) -> int:
        return int(self.variances.shape[0])

    def to_dict(self) -> dict[str, Any]:
        return {"variances": self.variances.tolist(), "count_above_mean": self.count_above_mean,
                "condition_number": self.condition_number, "step": self.step, "dim": self.dim}


def _variances_of_logits(alpha: Tensor) -> np.ndarray:
    """v [D] (float64) of the logits alpha [D], computed by :meth:`GaussianTarget.variances` itself so that
    the diagnostic can never drift from the parameterisation the model trains (paper Eq.
    ``target_parameterization``). The kappa of the throwaway target is irrelevant: it only bounds clipping."""
    alpha = alpha.detach().double().reshape(-1)
    target = GaussianTarget(alpha.numel()).double()
    with torch.no_grad():
        target.alpha.copy_(alpha)
        return target.variances().numpy()


def _find_alpha(state: Mapping[str, Any], key: str | None) -> Tensor:
    if key is not None:
        return torch.as_tensor(state[key])
    hits = [k for k in state if isinstance(k, str) and (k == "alpha" or k.endswith("target.alpha"))]
    if len(hits) != 1:
        raise KeyError(f"expected one '*target.alpha' entry in the state_dict, found {hits}; pass key=")
    return torch.as_tensor(state[hits[0]])


def _spectrum_from_variances(v: np.ndarray, step: int | None, rtol: float) -> TargetSpectrum:
    v = np.sort(np.asarray(v, dtype=np.float64))[::-1].copy()
    # v = D softmax(0) is 1 only up to rounding: a tolerance keeps the isotropic target at 0 above mean.
    count = int((v > v.mean() * (1.0 + rtol)).sum())
    return TargetSpectrum(v, count, float(v[0] / v[-1]), step)


def target_spectrum(source, *, key: str | None = None, rtol: float = 1e-6) -> TargetSpectrum:
    """The learned target spectrum of a checkpoint, a state_dict or a module.

    Args:
        source: a path to a trainer checkpoint (``{"loss_module": state_dict, "step": ..}``), such a
            dict, a bare state_dict (keys like ``"regularizer.target.alpha"``), a module with
            ``.target.variances()`` (LambdaReg) or ``.variances()`` (GaussianTarget), or the logits
            alpha [D] themselves.
        key: the logits' state_dict key when it is not the unique ``*target.alpha``.
        rtol: relative margin for "above the mean".

    Example:
        >>> from aniso_rl.objectives import LambdaReg
        >>> reg = LambdaReg(4, kappa=4.0)
        >>> with torch.no_grad(): _ = reg.target.alpha.copy_(torch.tensor([0.5, 0.5, -0.5, 0.0]))
        >>> s = target_spectrum(reg)
        >>> s.count_above_mean, round(s.condition_number, 4)
        (2, 2.7183)
    """
    step = None
    if isinstance(source, (str, os.PathLike)):
        from aniso_rl.training.checkpoints import load_checkpoint

        source = load_checkpoint(source)
    if isinstance(source, torch.nn.Module):
        target = getattr(source, "target", source)
        v = target.variances().detach().double().cpu().numpy()
        return _spectrum_from_variances(v, None, rtol)
    if isinstance(source, Mapping):
        if "loss_module" in source:
            step = int(source["step"]) if "step" in source else None
            source = source["loss_module"]
        alpha = _find_alpha(source, key)
    else:
        alpha = torch.as_tensor(source)
    return _spectrum_from_variances(_variances_of_logits(alpha), step, rtol)


@dataclass
class SpectrumEvolution:
    """Target spectra over training: steps [K], sorted variances [K, D], condition numbers and counts [K]."""

    steps: np.ndarray
    variances: np.ndarray
    condition_numbers: np.ndarray
    counts_above_mean: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k).tolist() for k in ("steps", "variances", "condition_numbers", "counts_above_mean")}


def target_spectrum_evolution(checkpoints: Sequence[Any], *, steps: Sequence[int] | None = None,
                              key: str | None = None) -> SpectrumEvolution:
    """:func:`target_spectrum` of each checkpoint (paths or dicts), sorted by training step.

    Args:
        checkpoints: K checkpoints of one run.
        steps: their steps when the checkpoints do not store ``"step"``.

    Example:
        >>> cks = [{"step": s, "loss_module": {"regularizer.target.alpha": torch.tensor([a, -a])}}
        ...        for s, a in [(20, 0.3), (10, 0.1)]]
        >>> ev = target_spectrum_evolution(cks)
        >>> ev.steps.tolist(), ev.variances.shape
        ([10, 20], (2, 2))
    """
    spectra = [target_spectrum(c, key=key) for c in checkpoints]
    if steps is not None:
        if len(steps) != len(spectra):
            raise ValueError(f"{len(steps)} steps for {len(spectra)} checkpoints")
        for s, st in zip(spectra, steps):
            s.step = int(st)
    if any(s.step is None for s in spectra):
        raise ValueError("a checkpoint has no 'step': pass steps=")
    order = np.argsort([s.step for s in spectra], kind="stable")
    spectra = [spectra[i] for i in order]
    return SpectrumEvolution(
        steps=np.array([s.step for s in spectra], dtype=np.int64),
        variances=np.stack([s.variances for s in spectra]),
        condition_numbers=np.array([s.condition_number for s in spectra]),
        counts_above_mean=np.array([s.count_above_mean for s in spectra], dtype=np.int64),
    )


def spectrum_evolution_from_log(path: PathLike, *, rtol: float = 1e-6) -> SpectrumEvolution:
    """Target spectra over training from the JSON-lines file of ``aniso_rl.training.loggers.SpectrumRecorder``
    (``{"step", "variances"}`` per line; written by ``recipes/train_lewm.py`` as ``target_spectrum.jsonl``).

    A resumed run may have logged some steps twice: the last record of a step wins.

    Example:
        >>> import tempfile, json
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     p = Path(tmp) / "s.jsonl"
        ...     _ = p.write_text("\\n".join(json.dumps({"step": s, "variances": v})
        ...                    for s, v in [(10, [1.2, 0.8]), (20, [1.5, 0.5]), (10, [1.1, 0.9])]))
        ...     ev = spectrum_evolution_from_log(p)
        >>> ev.steps.tolist(), [round(c, 3) for c in ev.condition_numbers.tolist()]
        ([10, 20], [1.222, 3.0])
    """
    records: dict[int, np.ndarray] = {}
    for line in Path(path).read_text().splitlines():
        if line.strip():
            rec = json.loads(line)
            records[int(rec["step"])] = np.sort(np.asarray(rec["variances"], dtype=np.float64))[::-1]
    if not records:
        raise ValueError(f"{path} holds no spectrum records")
    steps = sorted(records)
    spectra = [_spectrum_from_variances(records[s], s, rtol) for s in steps]
    return SpectrumEvolution(
        steps=np.array(steps, dtype=np.int64),
        variances=np.stack([sp.variances for sp in spectra]),
        condition_numbers=np.array([sp.condition_number for sp in spectra]),
        counts_above_mean=np.array([sp.count_above_mean for sp in spectra], dtype=np.int64),
    )


@dataclass
class ConditionTrace:
    """The logged target condition number of one run.

    Attributes:
        steps, values: [T].
        kappa: the bound, if given.
        reached_bound: whether some logged value is within ``rtol`` of kappa.
        first_step_at_bound: the first such step, or ``None``.
    """

    steps: np.ndarray
    values: np.ndarray
    kappa: float | None
    reached_bound: bool | None
    first_step_at_bound: int | None

    def to_dict(self) -> dict[str, Any]:
        return {"steps": self.steps.tolist(), "values": self.values.tolist(), "kappa": self.kappa,
                "reached_bound": self.reached_bound, "first_step_at_bound": self.first_step_at_bound,
                "final": float(self.values[-1]) if self.values.size else None}


def condition_number_trace(source, *, kappa: float | None = None, name: str = "target_condition_number",
                           rtol: float = 1e-3) -> ConditionTrace:
    """The target condition number over training, from a CSV log or from a list of checkpoints.

    Args:
        source: a log path (see :func:`~aniso_rl.eval.scalar_logs.read_scalar_log`) or a sequence of checkpoints.
        kappa: the bound; "reached" means value >= kappa (1 - rtol) (the logits are clipped to the
            box, so the bound is attained exactly up to float32 rounding).

    Example:
        >>> import math
        >>> cks = [{"step": s, "loss_module": {"regularizer.target.alpha": torch.tensor([a, -a])}}
        ...        for s, a in [(1, 0.1), (2, 0.5 * math.log(2))]]
        >>> tr = condition_number_trace(cks, kappa=2.0)
        >>> tr.reached_bound, tr.first_step_at_bound
        (True, 2)
    """
    if isinstance(source, (str, os.PathLike)):
        steps, values = read_scalar_log(source, name)
    else:
        ev = target_spectrum_evolution(source)
        steps, values = ev.steps, ev.condition_numbers
    reached, first = None, None
    if kappa is not None:
        at = values >= kappa * (1.0 - rtol)
        reached = bool(at.any())
        first = int(steps[np.argmax(at)]) if reached else None
    return ConditionTrace(steps, values, None if kappa is None else float(kappa), reached, first)
