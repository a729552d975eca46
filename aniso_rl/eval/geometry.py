"""Geometry diagnostics: learned target spectra, measured feature spectra, local cost geometry.

Shape letters: D latent dim, K checkpoints, N probe samples, Gy Gx grid size, h w image size.

* Learned target (paper App. "Learned target allocation"): the variances v = D softmax(alpha) of
  Lambda-Reg, sorted, the number of coordinates above the mean variance (the paper quotes 95-124 of
  192 at kappa = 2) and the condition number; its evolution over training from checkpoints (the
  right panel of the spectra figure) or the logged condition number from a CSV log (the
  target-condition figure: the bound is reached for kappa <= 8, not at kappa = 16).
* Measured features (App. "Realized representation geometry"): eigenvalues of the centred feature
  covariance on a fixed probe, normalised by their mean, and the entropy effective rank
  exp(-sum p log p), p = eigenvalues / sum (the paper: 74-111 of 192).
* Local cost geometry (Fig. ``cost-main``, App. "Additional local cost geometry"): a grid of object
  positions around the goal with everything else fixed; latent cost ||z(x) - z_g||^2 against the
  physical distance, Spearman rho, and the lowest-10 % latent-cost region against the physical
  neighbourhood holding the same fraction of the grid (the dashed circle).
* Prediction loss vs planning success across runs (App. "Additional prediction diagnostics").
"""

from __future__ import annotations

import csv
import logging
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.stats import rankdata
from torch import Tensor

__all__ = [
    "TargetSpectrum",
    "SpectrumEvolution",
    "ConditionTrace",
    "FeatureSpectrum",
    "LocalCostGrid",
    "RunSummary",
    "target_spectrum",
    "target_spectrum_evolution",
    "read_scalar_log",
    "final_scalar",
    "condition_number_trace",
    "effective_rank",
    "feature_spectrum",
    "encode_probe",
    "spearman_rho",
    "local_cost_grid",
    "render_via_set_state",
    "prediction_vs_success",
]

log = logging.getLogger(__name__)

PathLike = str | os.PathLike


# ---- learned target spectrum -----------------------------------------------------------------------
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
    alpha = alpha.detach().double().reshape(-1)
    # Same parameterisation as GaussianTarget.variances (paper Eq. target_parameterization).
    v = (alpha.numel() * torch.softmax(alpha, dim=0)).numpy()
    return _spectrum_from_variances(v, step, rtol)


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
    import json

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


# ---- scalar logs -------------------------------------------------------------------------------------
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
        source: a log path (see :func:`read_scalar_log`) or a sequence of checkpoints.
        kappa: the bound; "reached" means value >= kappa (1 - rtol) (the logits are clipped to the
            box, so the bound is attained exactly up to float32 rounding).

    Example:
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


# ---- measured feature spectrum -------------------------------------------------------------------------
def effective_rank(eigenvalues) -> float:
    """Entropy effective rank exp(-sum_j p_j log p_j), p = l / sum(l), over p_j > 0.

    Example:
        >>> round(effective_rank(np.ones(192)), 6), effective_rank([5.0, 0.0, 0.0])
        (192.0, 1.0)
    """
    lam = np.clip(np.asarray(eigenvalues, dtype=np.float64).reshape(-1), 0.0, None)
    total = lam.sum()
    if total <= 0:
        raise ValueError("effective rank of an all-zero spectrum is undefined")
    p = lam[lam > 0] / total
    return float(np.exp(-(p * np.log(p)).sum()))


@dataclass
class FeatureSpectrum:
    """Eigenvalues of the centred feature covariance [D] (decreasing), normalised by their mean, and
    the entropy effective rank."""

    eigenvalues: np.ndarray
    normalized: np.ndarray
    effective_rank: float

    def to_dict(self) -> dict[str, Any]:
        return {"eigenvalues": self.eigenvalues.tolist(), "normalized": self.normalized.tolist(),
                "effective_rank": self.effective_rank}


def feature_spectrum(embeddings) -> FeatureSpectrum:
    """Spectrum of the centred covariance of probe embeddings [.., D] (flattened to [N, D]).

    Computed in float64 (eigenvalues a thousand times below the mean matter here: the paper quotes
    0.009 at index 100). Tiny negative eigenvalues from rounding are clipped to 0.

    Example:
        >>> z = torch.randn(4096, 8) * torch.tensor([3., 1, 1, 1, 1, 1, 1, 1])
        >>> fs = feature_spectrum(z)
        >>> fs.normalized.shape, bool(fs.normalized[0] > 3), 1 < fs.effective_rank < 8
        ((8,), True, True)
    """
    z = torch.as_tensor(embeddings).detach().double().cpu()
    z = z.reshape(-1, z.shape[-1])
    if z.shape[0] < 2:
        raise ValueError(f"need at least 2 probe embeddings, got {z.shape[0]}")
    zc = z - z.mean(0, keepdim=True)
    cov = zc.T @ zc / (z.shape[0] - 1)
    lam = torch.linalg.eigvalsh(cov).clamp_min(0.0).flip(0).numpy()
    if lam.sum() <= 0:
        raise ValueError("the probe embeddings are constant (collapsed representation)")
    return FeatureSpectrum(lam, lam / lam.mean(), effective_rank(lam))


def encode_probe(encode_fn: Callable[[Tensor], Tensor], pixels, *, batch_size: int = 256,
                 preprocess: Callable | None = None, device=None) -> Tensor:
    """Encode a fixed probe batch [N, ...] in chunks without gradients -> [N, D] (CPU).

    ``preprocess`` maps a chunk of pixels to the encoder input (default: uint8 [.., h, w, 3] through
    ``to_model_pixels``; float taken as ready).
    """
    from .ranking import _default_preprocess

    preprocess = preprocess or _default_preprocess
    out = []
    with torch.inference_mode():
        for i in range(0, len(pixels), batch_size):
            x = preprocess(pixels[i : i + batch_size])
            out.append(encode_fn(x if device is None else x.to(device)).cpu())
    return torch.cat(out)


# ---- local cost geometry --------------------------------------------------------------------------------
def spearman_rho(x, y) -> float:
    """Spearman's rank correlation (Pearson of average ranks; ``nan`` if either is constant).

    Example:
        >>> x = np.arange(10.0)
        >>> spearman_rho(x, np.exp(x)), spearman_rho(x, -x ** 3)
        (1.0, -1.0)
    """
    rx = rankdata(np.asarray(x, dtype=np.float64).reshape(-1))
    ry = rankdata(np.asarray(y, dtype=np.float64).reshape(-1))
    if rx.shape != ry.shape:
        raise ValueError(f"x {rx.shape} and y {ry.shape} differ")
    rx, ry = rx - rx.mean(), ry - ry.mean()
    denom = math.sqrt(float((rx * rx).sum() * (ry * ry).sum()))
    if denom == 0.0:
        return math.nan
    return float(np.clip((rx * ry).sum() / denom, -1.0, 1.0))


@dataclass
class LocalCostGrid:
    """Latent cost on a grid of object positions around the goal (one checkpoint).

    Attributes:
        center: goal object position [2].
        positions: [Gy, Gx, 2] = center + offsets.
        latent_cost: [Gy, Gx] ||z(x) - z_g||^2.
        physical_distance: [Gy, Gx] ||x - center||.
        spearman: rho(latent cost, physical distance) over the grid.
        low_fraction: the fraction defining the low-cost regions (paper: 0.1).
        latent_low: [Gy, Gx] bool, the lowest ``low_fraction`` of latent cost.
        physical_low: [Gy, Gx] bool, the same number of points nearest the goal.
        radius: the physical neighbourhood's radius (the dashed circle).
        iou: |latent_low & physical_low| / |latent_low | physical_low|.
        inside_circle: fraction of latent-low points within ``radius``.
        goal_pixels: the rendered goal observation (for the arena panel).
    """

    center: np.ndarray
    positions: np.ndarray
    latent_cost: np.ndarray
    physical_distance: np.ndarray
    spearman: float
    low_fraction: float
    latent_low: np.ndarray
    physical_low: np.ndarray
    radius: float
    iou: float
    inside_circle: float
    goal_pixels: np.ndarray | None = None

    def summary(self) -> dict[str, float]:
        return {"spearman": self.spearman, "iou": self.iou, "inside_circle": self.inside_circle,
                "radius": self.radius, "low_fraction": self.low_fraction}

    def to_dict(self) -> dict[str, Any]:
        return self.summary() | {"center": self.center.tolist(), "positions": self.positions.tolist(),
                                 "latent_cost": self.latent_cost.tolist()}


def _offset_grid(offsets) -> np.ndarray:
    off = np.asarray(offsets, dtype=np.float64)
    if off.ndim == 1:  # a square grid: x along columns, y along rows
        dx, dy = np.meshgrid(off, off, indexing="xy")
        return np.stack([dx, dy], axis=-1)
    if off.ndim == 3 and off.shape[-1] == 2:
        return off
    raise ValueError(f"offsets must be [K] (square grid) or [Gy, Gx, 2], got {off.shape}")


def _lowest(values: np.ndarray, fraction: float) -> tuple[np.ndarray, float]:
    """Mask of the ceil(fraction n) lowest values (ties at the threshold included) and the threshold."""
    flat = values.reshape(-1)
    m = max(1, math.ceil(fraction * flat.size))
    threshold = float(np.partition(flat, m - 1)[m - 1])
    return values <= threshold, threshold


def local_cost_grid(
    encode_fn: Callable[[Tensor], Tensor],
    render_fn: Callable[[Any], Any],
    base_state,
    goal_state,
    set_position: Callable[[Any, np.ndarray], Any],
    offsets,
    *,
    center,
    low_fraction: float = 0.1,
    batch_size: int = 64,
    preprocess: Callable | None = None,
    device=None,
) -> LocalCostGrid:
    """Latent cost against physical distance on a grid of positions around the goal.

    Every grid state is ``set_position(base_state, center + offset)`` (the object moved, everything
    else fixed); the goal latent is ``encode(render(goal_state))``. Pass ``base_state = goal_state`` to
    vary only the object's position relative to the goal configuration.

    Args:
        encode_fn: float [B, 3, h, w] -> [B, D] (``model.encode``; put the model in eval mode).
        render_fn: state -> pixels uint8 [h, w, 3] (or model-ready float [3, h, w]), e.g.
            :func:`render_via_set_state`.
        base_state, goal_state: env states.
        set_position: (state, xy [2]) -> a new state with the object (PushT block, Cube cube) at xy.
        offsets: [K] for a K x K square grid, or an explicit [Gy, Gx, 2] offset grid.
        center: the goal object's xy [2] (e.g. ``goal_state[2:4]`` in PushT).
        low_fraction: size of the compared low-cost regions (paper: lowest 10 %).
        batch_size: frames per encoder call.
        preprocess: see :func:`encode_probe`.

    Example:
        >>> enc = lambda x: x.flatten(1)[:, :2] * 3.0       # latent = isotropic map of position
        >>> render = lambda s: torch.tensor(s, dtype=torch.float32).reshape(2, 1, 1).repeat(2, 1, 1)[:3]
        >>> grid = local_cost_grid(enc, render, np.zeros(2), np.zeros(2), lambda s, xy: xy,
        ...                        np.arange(-5.0, 6.0), center=np.zeros(2))
        >>> grid.spearman, grid.iou
        (1.0, 1.0)
    """
    from .ranking import _default_preprocess

    preprocess = preprocess or _default_preprocess
    off = _offset_grid(offsets)
    c = np.asarray(center, dtype=np.float64).reshape(2)
    positions = c + off
    gy, gx = off.shape[:2]
    flat_pos = positions.reshape(-1, 2)
    goal_pixels = render_fn(goal_state)
    goal_np = np.asarray(goal_pixels.cpu() if isinstance(goal_pixels, Tensor) else goal_pixels).copy()
    with torch.inference_mode():
        z_goal = encode_fn(_to(preprocess(_stack([goal_pixels])), device)).double().cpu()[0]
        costs = []
        for i in range(0, flat_pos.shape[0], batch_size):
            frames = [render_fn(set_position(base_state, xy)) for xy in flat_pos[i : i + batch_size]]
            z = encode_fn(_to(preprocess(_stack(frames)), device)).double().cpu()
            costs.append((z - z_goal).pow(2).sum(-1))
    latent = torch.cat(costs).numpy().reshape(gy, gx)
    dist = np.linalg.norm(off, axis=-1)
    latent_low, _ = _lowest(latent, low_fraction)
    physical_low, radius = _lowest(dist, low_fraction)
    union = np.logical_or(latent_low, physical_low).sum()
    iou = float(np.logical_and(latent_low, physical_low).sum() / union)
    inside = float((dist[latent_low] <= radius).mean())
    return LocalCostGrid(c, positions, latent, dist, spearman_rho(latent, dist), float(low_fraction),
                         latent_low, physical_low, float(radius), iou, inside, goal_np)


def _stack(frames):
    if isinstance(frames[0], Tensor):
        return torch.stack([f.cpu() for f in frames])
    return np.stack([np.asarray(f) for f in frames])


def _to(x: Tensor, device) -> Tensor:
    return x if device is None else x.to(device)


def render_via_set_state(env, pixel_key: str = "pixels") -> Callable[[Any], np.ndarray]:
    """``state -> env.set_state(state)[pixel_key]`` for an aniso_envs env (wrappers bypassed)."""
    base = getattr(env, "unwrapped", env)

    def render(state):
        return np.asarray(base.set_state(state)[pixel_key]).copy()

    return render


# ---- prediction loss vs planning success -------------------------------------------------------------------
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
