"""PNG figures of the diagnostics (headless).

Figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas directly, never through
``pyplot``: no global backend switch (a user's interactive session keeps its backend), no global figure
registry to leak memory in sweeps, and it works without a display. Every function writes one PNG
(atomically, :func:`aniso_rl.files.atomic_open`) and returns its path.

Figures (paper):
    :func:`plot_ranking_scatter`      Fig. ``action_ranking`` (per-case accuracies, pair by pair)
    :func:`plot_target_spectra`       Fig. ``target_spectra`` (sorted targets; evolution in one run)
    :func:`plot_condition_traces`     Fig. ``target_condition`` (condition number vs its bound)
    :func:`plot_feature_spectra`      Fig. ``feature_spectrum`` (normalised feature eigenvalues)
    :func:`plot_local_cost_geometry`  Figs. ``cost-main`` / ``cost-additional``
    :func:`plot_success_vs_kappa`     Fig. ``kappa_sweep`` (+ realised condition number vs bound)
    :func:`plot_kappa_sweep`          one env's sweep: success with intervals beside the J_pred gap
    :func:`plot_prediction_vs_success` Fig. ``prediction_planning``
    :func:`plot_toy_separation`       Fig. ``toy`` (the 2-D prediction-planning separation)

Run outputs:
    :func:`plot_training_curves`      ``curves.png`` of a training run (from its ``metrics.csv``)
    :func:`plot_episode_strips`       ``episodes.png`` of an evaluation (labelled start .. goal strips)
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from matplotlib import cm, colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from ..files import atomic_open
from .feature_spectra import FeatureSpectrum
from .local_cost import LocalCostGrid
from .loss_vs_success import RunSummary, prediction_vs_success
from .ranking_accuracy import OrderingComparison
from .target_spectra import ConditionTrace, SpectrumEvolution, TargetSpectrum

if TYPE_CHECKING:
    from ..theory.toy_system import ToySystem

__all__ = [
    "plot_ranking_scatter",
    "plot_target_spectra",
    "plot_condition_traces",
    "plot_feature_spectra",
    "plot_local_cost_geometry",
    "plot_success_vs_kappa",
    "plot_kappa_sweep",
    "plot_prediction_vs_success",
    "plot_toy_separation",
    "toy_separation_figure",
    "plot_training_curves",
    "plot_comparison_summary",
    "episode_strips_figure",
    "plot_episode_strips",
]

KIND_LABELS = {"enc": r"$J_{\mathrm{enc}}$", "pred": r"$J_{\mathrm{pred}}$"}


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | os.PathLike, dpi: int) -> Path:
    # atomically: a sweep interrupted while drawing never leaves a truncated PNG under the final name
    with atomic_open(path) as f:
        fig.savefig(f, dpi=dpi, format="png")
    return Path(path)


# ---- ranking -------------------------------------------------------------------------------------------
def plot_ranking_scatter(comparisons: Sequence[OrderingComparison], path, *, kinds: Sequence[str] = ("enc", "pred"),
                         dpi: int = 120) -> Path:
    """One point per case: baseline accuracy (x) vs treatment accuracy (y); rows = cost kinds, columns
    = envs (rows of a column share limits). The shaded half-plane above the diagonal is where the
    treatment orders that case better.

    Example:
        >>> import tempfile
        >>> from aniso_rl.eval import OrderingComparison
        >>> acc = {k: {"LeWM": np.array([.5, .6]), "AnisoWM": np.array([.7, .6])} for k in ("enc", "pred")}
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     p = plot_ranking_scatter([OrderingComparison("toy", ("LeWM", "AnisoWM"), ["0", "1"], acc)],
        ...                              Path(tmp) / "r.png")
        ...     p.stat().st_size > 0
        True
    """
    if not comparisons:
        raise ValueError("no comparisons to plot")
    kinds = [k for k in kinds if all(k in c.accuracy for c in comparisons)]
    if not kinds:
        raise ValueError("no cost kind is present in every comparison")
    fig = _figure(3.0 * len(comparisons), 3.0 * len(kinds))
    axes = fig.subplots(len(kinds), len(comparisons), squeeze=False)
    for j, comp in enumerate(comparisons):
        base, treat = comp.names
        values = np.concatenate([comp.accuracy[k][n] for k in kinds for n in comp.names])
        lo, hi = float(np.nanmin(values)), float(np.nanmax(values))
        pad = max(0.02, 0.05 * (hi - lo))
        lim = (max(0.0, lo - pad), min(1.0, hi + pad)) if hi > lo else (lo - 0.05, hi + 0.05)
        for i, kind in enumerate(kinds):
            ax = axes[i, j]
            x, y = comp.accuracy[kind][base], comp.accuracy[kind][treat]
            ax.fill_between(lim, lim, [lim[1], lim[1]], color="tab:red", alpha=0.08, lw=0)
            ax.plot(lim, lim, color="0.4", lw=0.8, ls="--")
            ax.scatter(x, y, s=14, color="tab:red", alpha=0.75, edgecolor="none")
            ax.set_xlim(lim)
            ax.set_ylim(lim)
            ax.set_aspect("equal")
            ax.set_title(f"{comp.env} {KIND_LABELS.get(kind, kind)}: gap {comp.gap(kind):+.3f}", fontsize=9)
            ax.set_xlabel(f"{base} accuracy", fontsize=8)
            ax.set_ylabel(f"{treat} accuracy", fontsize=8)
            ax.tick_params(labelsize=7)
    return _save(fig, path, dpi)


# ---- spectra -------------------------------------------------------------------------------------------
def plot_target_spectra(spectra: Mapping[str, TargetSpectrum], path, *, evolution: SpectrumEvolution | None = None,
                        evolution_label: str = "", dpi: int = 120) -> Path:
    """Left: sorted learned target variances per env (legend: count above the mean), isotropic target
    dashed. Right (if ``evolution``): the sorted spectrum at every logged checkpoint, coloured by step.
    """
    if not spectra:
        raise ValueError("no spectra to plot")
    ncols = 2 if evolution is not None else 1
    fig = _figure(5.0 * ncols, 3.6)
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    ax = axes[0]
    for label, s in spectra.items():
        ax.plot(np.arange(1, s.dim + 1), s.variances, lw=1.4, label=f"{label} ({s.count_above_mean} above mean)")
    ax.axhline(1.0, color="0.3", ls="--", lw=0.9, label="isotropic")
    ax.set_xlabel("coordinate (sorted)")
    ax.set_ylabel("target variance")
    ax.set_title("learned targets")
    ax.legend(fontsize=7)
    if evolution is not None:
        ax = axes[1]
        steps = evolution.steps
        norm = Normalize(float(steps.min()), float(max(steps.max(), steps.min() + 1)))
        cmap = colormaps["viridis"]
        d = evolution.variances.shape[1]
        for step, v in zip(steps, evolution.variances):
            ax.plot(np.arange(1, d + 1), v, color=cmap(norm(step)), lw=1.0)
        ax.axhline(1.0, color="0.3", ls="--", lw=0.9)
        fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, label="training step")
        ax.set_xlabel("coordinate (sorted)")
        ax.set_ylabel("target variance")
        ax.set_title(f"during training {evolution_label}".strip())
    return _save(fig, path, dpi)


def plot_condition_traces(traces: Mapping[str, ConditionTrace], path, *, dpi: int = 120) -> Path:
    """Target condition number over training per run, the bound of each run dotted; the final marker is
    filled where the run reached its bound."""
    if not traces:
        raise ValueError("no traces to plot")
    fig = _figure(5.0, 3.6)
    ax = fig.subplots()
    cmap = colormaps["plasma"]
    for i, (label, tr) in enumerate(traces.items()):
        color = cmap(i / max(1, len(traces)))
        ax.plot(tr.steps, tr.values, color=color, lw=1.3, label=label)
        if tr.kappa is not None:
            ax.axhline(tr.kappa, color=color, ls=":", lw=1.0)
        if tr.values.size:
            ax.plot(tr.steps[-1], tr.values[-1], "o", color=color,
                    markerfacecolor=color if tr.reached_bound else "white", markersize=6)
    ax.set_yscale("log")
    ax.set_xlabel("training step")
    ax.set_ylabel("target condition number")
    ax.legend(fontsize=7)
    return _save(fig, path, dpi)


def plot_feature_spectra(spectra: Mapping[str, FeatureSpectrum], path, *, mark_index: int | None = 100,
                         dpi: int = 120) -> Path:
    """Measured feature-covariance eigenvalues / mean, sorted, log scale (legend: effective rank);
    the dashed line marks ``mark_index`` (1-based; the paper quotes index 100)."""
    if not spectra:
        raise ValueError("no spectra to plot")
    fig = _figure(5.0, 3.6)
    ax = fig.subplots()
    for label, s in spectra.items():
        v = np.where(s.normalized > 0, s.normalized, np.nan)
        ax.plot(np.arange(1, v.size + 1), v, lw=1.3, label=f"{label} (eff. rank {s.effective_rank:.0f})")
    if mark_index is not None:
        ax.axvline(mark_index, color="0.3", ls="--", lw=0.9)
    ax.set_yscale("log")
    ax.set_xlabel("eigenvalue index (sorted)")
    ax.set_ylabel("eigenvalue / mean")
    ax.legend(fontsize=7)
    return _save(fig, path, dpi)


# ---- local cost geometry ----------------------------------------------------------------------------------
def plot_local_cost_geometry(grids: Mapping[str, LocalCostGrid], path, *,
                             colors: Sequence[str] = ("tab:blue", "tab:red"),
                             arena_pixels=None, invert_y: bool = False, log_cost: bool = True,
                             dpi: int = 120) -> Path:
    """Local latent cost around the goal for one or more checkpoints side by side.

    Panels: the arena (``arena_pixels`` or the first grid's goal render), one latent-cost heatmap per
    checkpoint (title: Spearman rho; contour: its lowest-``low_fraction`` region; dashed: the physical
    neighbourhood circle; star: the goal), and an overlay of all low-cost regions against the circle
    (LeWM blue, AnisoWM red in the paper).

    Args:
        grids: ``{label: grid}`` on the same positions (e.g. ``{"LeWM": .., "AnisoWM": ..}``).
        invert_y: image-style y-down axes (PushT's pixel coordinates).
        log_cost: colour by log latent cost (costs span orders of magnitude near the goal).
    """
    if not grids:
        raise ValueError("no grids to plot")
    items = list(grids.items())
    ref = items[0][1]
    for label, g in items[1:]:
        if g.positions.shape != ref.positions.shape or not np.allclose(g.positions, ref.positions):
            raise ValueError(f"grid {label!r} is not on the same positions as {items[0][0]!r}")
    arena = arena_pixels if arena_pixels is not None else ref.goal_pixels
    show_arena = arena is not None and np.asarray(arena).ndim == 3 and np.asarray(arena).shape[-1] == 3
    ncols = len(items) + 1 + int(show_arena)
    fig = _figure(3.2 * ncols, 3.2)
    axes = list(fig.subplots(1, ncols, squeeze=False)[0])
    if show_arena:
        ax = axes.pop(0)
        ax.imshow(np.asarray(arena))
        ax.set_title("goal", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    x, y = ref.positions[..., 0], ref.positions[..., 1]
    cx, cy = ref.center

    def decorate(ax):
        ax.add_patch(Circle((cx, cy), ref.radius, fill=False, ls="--", color="k", lw=1.0))
        ax.plot([cx], [cy], marker="*", color="gold", markeredgecolor="k", markersize=12)
        ax.set_aspect("equal")
        if invert_y:
            ax.invert_yaxis()
        ax.tick_params(labelsize=7)

    for (label, g), color, ax in zip(items, list(colors) + ["k"] * len(items), axes):
        cost = g.latent_cost
        norm = None
        if log_cost and np.all(cost > 0):
            norm = LogNorm(vmin=float(cost.min()), vmax=float(cost.max()))
        mesh = ax.pcolormesh(x, y, cost, shading="nearest", cmap="viridis", norm=norm)
        fig.colorbar(mesh, ax=ax, shrink=0.8)
        if g.latent_low.any() and not g.latent_low.all():
            ax.contour(x, y, g.latent_low.astype(float), levels=[0.5], colors=[color], linewidths=1.5)
        decorate(ax)
        ax.set_title(f"{label}: rho = {g.spearman:.2f}", fontsize=9)
    ax = axes[-1]
    for (label, g), color in zip(items, list(colors) + ["k"] * len(items)):
        ax.scatter(x[g.latent_low], y[g.latent_low], s=10, color=color, alpha=0.5, label=f"{label} lowest "
                   f"{100 * g.low_fraction:.0f}%")
        if g.latent_low.any() and not g.latent_low.all():
            ax.contour(x, y, g.latent_low.astype(float), levels=[0.5], colors=[color], linewidths=1.2)
    ax.set_xlim(float(x.min()), float(x.max()))
    ax.set_ylim(float(y.min()), float(y.max()))
    decorate(ax)
    ax.legend(fontsize=6, loc="upper right")
    ax.set_title("low-cost regions vs physical circle", fontsize=9)
    return _save(fig, path, dpi)


# ---- kappa sweep and runs ------------------------------------------------------------------------------------
def _kappa_ticks(ax, kappas) -> None:
    """Ticks at the swept kappas, labelled 1.25, 2, ... rather than powers of two."""
    ax.set_xticks([float(v) for v in kappas], [f"{v:g}" for v in kappas])
    ax.minorticks_off()


def plot_success_vs_kappa(kappas: Sequence[float], success: Sequence[float], path, *,
                          realised_condition: Sequence[float] | None = None, baseline_success: float | None = None,
                          title: str = "", rtol: float = 1e-3, dpi: int = 120) -> Path:
    """Left: planning success vs kappa (one point per run, line through the per-kappa means; the
    ``baseline_success`` marker at kappa = 1 is LeWM). Right (if ``realised_condition``): the final
    target condition number vs its bound kappa (dotted y = kappa); filled where it reached the bound.

    Args:
        kappas: [R] bound of each run (repeated for several seeds).
        success: [R] success rate of each run (fraction or %).
        realised_condition: [R] final target condition number of each run.
    """
    k = np.asarray(kappas, dtype=np.float64)
    s = np.asarray(success, dtype=np.float64)
    if k.shape != s.shape or k.size == 0:
        raise ValueError(f"kappas {k.shape} and success {s.shape} must be equal, non-empty")
    ncols = 2 if realised_condition is not None else 1
    fig = _figure(4.6 * ncols, 3.4)
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    ax = axes[0]
    uk = np.unique(k)
    means = np.array([s[k == v].mean() for v in uk])
    ax.scatter(k, s, s=18, color="tab:red", alpha=0.6, zorder=3)
    ax.plot(uk, means, color="tab:red", lw=1.3, label="AnisoWM")
    if baseline_success is not None:
        ax.plot([1.0], [baseline_success], "s", color="tab:blue", markersize=7, label="LeWM (kappa = 1)")
    ax.set_xscale("log", base=2)
    _kappa_ticks(ax, np.unique(np.r_[k, 1.0] if baseline_success is not None else k))
    ax.set_xlabel("anisotropy bound kappa")
    ax.set_ylabel("planning success")
    ax.set_title(title or "success vs kappa", fontsize=9)
    ax.legend(fontsize=7)
    if realised_condition is not None:
        rc = np.asarray(realised_condition, dtype=np.float64)
        if rc.shape != k.shape:
            raise ValueError(f"realised_condition {rc.shape} must match kappas {k.shape}")
        ax = axes[1]
        grid = np.geomspace(min(1.0, k.min()), k.max(), 50)
        ax.plot(grid, grid, ":", color="0.3", label="bound")
        reached = rc >= k * (1.0 - rtol)
        ax.scatter(k[reached], rc[reached], color="tab:red", zorder=3, label="reached bound")
        ax.scatter(k[~reached], rc[~reached], facecolor="white", edgecolor="tab:red", zorder=3, label="below bound")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log", base=2)
        _kappa_ticks(ax, uk)
        ax.set_xlabel("anisotropy bound kappa")
        ax.set_ylabel("realised target condition number")
        ax.legend(fontsize=7)
    return _save(fig, path, dpi)


def plot_kappa_sweep(kappas: Sequence[float], success: Sequence[float], success_ci: Sequence[Sequence[float]], path, *,
                     baseline: float, baseline_ci: Sequence[float] | None = None,
                     gap_kappas: Sequence[float] = (), gaps: Sequence[float] = (),
                     gap_ci: Sequence[Sequence[float]] = (), paper_kappas: Sequence[float] | None = None,
                     paper_success: Sequence[float] | None = None, paper_pairs: int | None = None,
                     gap_label: str = r"$J_{\mathrm{pred}}$ gap vs kappa = 1", gap_note: str = "", title: str = "",
                     dpi: int = 120) -> Path:
    """One env's kappa sweep (``recipes/kappa_sweep.py``). Left: success (%) vs kappa (log x) with its
    intervals, the kappa = 1 run as a horizontal line with its interval as a band, and the paper's sweep as a
    second series (with ``paper_pairs``: Wilson intervals of that many pairs). Right: an ordering gap (the
    run's accuracy minus kappa 1's on the same cases) vs kappa with its intervals, or ``gap_note`` where there
    is none.

    Args:
        kappas, success, success_ci: [R] the runs (kappa != 1), success in [0, 1], (low, high) intervals.
        baseline, baseline_ci: kappa 1's success and interval, in [0, 1].
        gap_kappas, gaps, gap_ci: [G] the runs with a gap (kappa 1 itself is 0 by definition).
        paper_kappas, paper_success: the paper's sweep, success in [0, 1].
    """
    k = np.asarray(kappas, dtype=np.float64)
    s = np.asarray(success, dtype=np.float64)
    if k.shape != s.shape or len(success_ci) != k.size:
        raise ValueError(f"kappas {k.shape}, success {s.shape} and success_ci ({len(success_ci)}) must agree")
    if len(gap_kappas) != len(gaps) or len(gaps) != len(gap_ci):
        raise ValueError("gap_kappas, gaps and gap_ci must have one entry per run")
    fig = _figure(9.2, 3.4)
    ax, gx = fig.subplots(1, 2)
    shown = [1.0, *k.tolist(), *(float(v) for v in (paper_kappas or []))]
    lo_k, hi_k = min(shown) / 1.25, max(shown) * 1.25
    ax.axhline(100 * baseline, color="tab:blue", lw=1.2, label="kappa = 1 (LeWM)")
    if baseline_ci is not None:
        ax.axhspan(100 * baseline_ci[0], 100 * baseline_ci[1], color="tab:blue", alpha=0.12, lw=0)
    if k.size:
        ci = np.asarray(success_ci, dtype=np.float64).reshape(-1, 2)
        order = np.argsort(k)
        ax.errorbar(k[order], 100 * s[order], yerr=100 * np.abs(ci[order].T - s[order]), fmt="o-", color="tab:red",
                    ms=5, lw=1.2, capsize=3, label="AnisoWM (this repo)", zorder=3)
    if paper_kappas is not None and paper_success is not None:
        pk, ps = np.asarray(paper_kappas, dtype=np.float64), np.asarray(paper_success, dtype=np.float64)
        yerr = None
        if paper_pairs:
            from .protocol import wilson_interval

            bounds = np.array([wilson_interval(round(p * paper_pairs), int(paper_pairs)) for p in ps])
            yerr = 100 * np.abs(bounds.T - ps)
        label = "paper" + (f" ({paper_pairs} pairs, single runs)" if paper_pairs else "")
        ax.errorbar(pk * 1.04, 100 * ps, yerr=yerr, fmt="s--", color="0.45", ms=4, lw=1.0, capsize=2, label=label)
    for a in (ax, gx):
        a.set_xscale("log", base=2)
        a.set_xlim(lo_k, hi_k)
        _kappa_ticks(a, sorted(set(shown)))
        a.set_xlabel("anisotropy bound kappa")
    ax.set_ylabel("planning success (%)")
    ax.set_title(title or "success vs kappa", fontsize=9)
    ax.legend(fontsize=7)
    gx.axhline(0.0, color="tab:blue", lw=1.0)
    if len(gaps):
        gk, g = np.asarray(gap_kappas, dtype=np.float64), np.asarray(gaps, dtype=np.float64)
        gci = np.asarray(gap_ci, dtype=np.float64).reshape(-1, 2)
        order = np.argsort(gk)
        gx.errorbar(gk[order], g[order], yerr=np.abs(gci[order].T - g[order]), fmt="o-", color="tab:red", ms=5,
                    lw=1.2, capsize=3)
    else:
        gx.text(0.5, 0.5, gap_note or "no gap measured", transform=gx.transAxes, ha="center", va="center",
                fontsize=8, wrap=True)
    gx.set_ylabel(gap_label)
    gx.set_title("ordering accuracy gap (same cases)", fontsize=9)
    return _save(fig, path, dpi)


def plot_prediction_vs_success(runs: Sequence[RunSummary], path, *, dpi: int = 120) -> Path:
    """One marker per run: final latent prediction loss (x, log) vs planning success (y), coloured by
    kappa; a red ring marks the best-planning run and a grey ring the lowest-loss one (concentric when
    one run is both)."""
    d = prediction_vs_success(runs)
    fig = _figure(4.8, 3.6)
    ax = fig.subplots()
    kap = d["kappa"]
    norm = LogNorm(vmin=float(kap.min()), vmax=float(max(kap.max(), kap.min() * 1.0001))) if np.all(kap > 0) else None
    pts = ax.scatter(d["prediction_loss"], d["success"], c=kap, cmap="plasma", norm=norm, s=36, zorder=3)
    fig.colorbar(pts, ax=ax, label="kappa")
    b, low = d["best_planning"], d["lowest_loss"]
    ax.scatter([d["prediction_loss"][b]], [d["success"][b]], s=170, facecolor="none", edgecolor="red", lw=1.5,
               label="best planning")
    ax.scatter([d["prediction_loss"][low]], [d["success"][low]], s=320, facecolor="none", edgecolor="0.5", lw=1.5,
               label="lowest loss")
    if np.all(d["prediction_loss"] > 0):
        ax.set_xscale("log")
    ax.set_xlabel("latent prediction MSE (own representation)")
    ax.set_ylabel("planning success")
    ax.legend(fontsize=7)
    if not math.isnan(d["spearman"]):
        ax.set_title(f"Spearman rho = {d['spearman']:.2f}", fontsize=9)
    return _save(fig, path, dpi)


# ---- theory: the toy separation ------------------------------------------------------------------------------
def _level_set(metric, through, center, circle):
    """{x : (x - c)^T M (x - c) = (p - c)^T M (p - c)}: the metric's level set around ``center`` through
    the point ``through``, as [2, K] coordinates (``circle``: [2, K] unit circle)."""
    d = through - center
    level = float(d @ metric @ d)
    evals, evecs = torch.linalg.eigh(metric)
    pts = evecs @ (circle / evals.sqrt()[:, None]) * math.sqrt(level)
    return (pts + center[:, None]).numpy()


# t_{0.975, n-1}: 12.71 for 2 seeds (a half-width of 9 sd, ~8x the spread of the two values: the bars of a
# 2-seed sweep ran far off the axes), 4.30 for 3, 2.26 for 10. Below 3 seeds panel (b) shows the range.
TOY_T_INTERVAL_MIN_SEEDS = 3


def _toy_bars(rows: Sequence[Mapping], runs: Mapping[str, Mapping], metric: str, t_intervals: bool) -> np.ndarray:
    """[2, R] lower / upper error-bar lengths of ``metric`` for each row: the 95 % t interval
    (``half_width``) or the per-seed min-max range from ``runs`` (0 where the row has no per-seed values)."""
    out = np.zeros((2, len(rows)))
    for i, r in enumerate(rows):
        mean = r[metric]["mean"]
        if t_intervals:
            half = r[metric]["half_width"]
            out[:, i] = half if math.isfinite(half) else 0.0
            continue
        prefix = f"{r['label']}/noise={r['noise_std']:g}/seed="
        values = [float(run[metric]) for k, run in runs.items() if k.startswith(prefix) and metric in run]
        if values:
            out[:, i] = mean - min(values), max(values) - mean
    return np.clip(out, 0.0, None)


def toy_separation_figure(system: ToySystem, rows: Sequence[Mapping], runs: Mapping[str, Mapping], *,
                          noise_scales: Sequence[float], seeds: int) -> Figure:
    """The figure of :func:`plot_toy_separation` (returned for embedding or inspection; arguments there).

    Panel (b)'s bars: the 95 % t interval when every point has at least ``TOY_T_INTERVAL_MIN_SEEDS`` (3)
    seeds, else the per-seed min-max range (``runs`` must then hold each run's
    ``"conditional_mean_error"`` and ``"normalized_regret"``); the title says which. Both axes' limits
    hold every bar.
    """
    noise0 = min(noise_scales)
    fig = _figure(11, 4.6)
    ax, bx = fig.subplots(1, 2)
    # (a) the reachable disk, one goal, the task and the latent choices, and the metric level sets
    ax.add_patch(Circle((0, 0), system.action_bound, fill=True, alpha=0.12, color="tab:gray", label="reachable set"))
    goal = system.goals()[0]
    task = system.task_choice()[0]
    sigma_inv = torch.linalg.inv(system.stationary_covariance())
    ref = system.metric_choice(sigma_inv)[0]
    ax.plot(*goal.tolist(), "k*", ms=12, label="goal")
    theta = torch.linspace(0, 2 * math.pi, 400, dtype=torch.float64)
    circle = torch.stack([theta.cos(), theta.sin()])
    eye = torch.eye(2, dtype=torch.float64)
    ax.plot(*_level_set(eye, task, goal, circle), color="tab:green", lw=1.2, label="Euclidean task cost")
    ax.plot(*_level_set(sigma_inv, ref, goal, circle), "--", color="tab:red", lw=1.2,
            label=r"$\Sigma^{-1}$ reference cost")
    ax.plot(*task.tolist(), "o", color="tab:green", ms=8, label="task optimum")
    ax.plot(*ref.tolist(), "s", color="tab:red", ms=8, mfc="none", label=r"$\Sigma^{-1}$ optimum")
    # Every learned quantity of panel (a) at the one sigma of its title (drawn at another noise, the
    # Lambda-Reg choices would not match the title).
    sig = [r for k, r in runs.items() if k.startswith("sigreg/") and r["noise_std"] == noise0]
    if sig:
        metric = torch.tensor([r["metric"] for r in sig], dtype=torch.float64).mean(0)
        chosen = torch.tensor([r["chosen_actions"][0] for r in sig], dtype=torch.float64)
        ax.plot(*_level_set(metric, chosen.mean(0), goal, circle), ":", color="tab:blue", lw=1.5,
                label="learned SIGReg latent cost")
        ax.plot(chosen[:, 0], chosen[:, 1], "x", color="tab:blue", ms=7, label=f"SIGReg choices ({len(sig)} seeds)")
    cond = system.condition_number()
    lam = [r for k, r in runs.items()
           if k.startswith("lambdareg_") and r["noise_std"] == noise0 and abs(r["kappa"] - cond) < 1e-9]
    if lam:
        chosen = torch.tensor([r["chosen_actions"][0] for r in lam], dtype=torch.float64)
        ax.plot(chosen[:, 0], chosen[:, 1], "+", color="tab:purple", ms=8,
                label=rf"$\Lambda$Reg $\kappa$=c choices ({len(lam)} seeds)")
    ax.set_aspect("equal")
    ax.set_xlim(-0.65, 1.35)
    ax.set_ylim(-0.65, 1.35)
    ax.set_xlabel("$x_1$ (high variance)")
    ax.set_ylabel("$x_2$ (low variance)")
    ax.set_title(rf"(a) selected outcomes, $\sigma$={noise0:g}")
    ax.legend(fontsize=6.5, loc="lower right")
    # (b) prediction error and regret vs noise
    counts = [int(r.get("seeds", r["normalized_regret"].get("n", seeds))) for r in rows]
    t_intervals = bool(counts) and min(counts) >= TOY_T_INTERVAL_MIN_SEEDS
    colors = {"sigreg": "tab:blue"}
    palette = iter(["tab:purple", "tab:orange", "tab:brown"])
    cx = bx.twinx()
    reg_low, reg_high, err_ends = [], [], []
    for label in dict.fromkeys(r["label"] for r in rows):
        own = [r for r in rows if r["label"] == label]
        color = colors.get(label) or colors.setdefault(label, next(palette))
        xs = [r["noise_std"] for r in own]
        name = "SIGReg" if label == "sigreg" else rf"$\Lambda$Reg $\kappa$={own[0]['kappa']:g}"
        if label == "sigreg":
            err = [r["conditional_mean_error"]["mean"] for r in own]
            bars = _toy_bars(own, runs, "conditional_mean_error", t_intervals)
            if t_intervals:  # a log axis: a t interval reaching 0 or below ends at a tenth of its mean
                bars[0] = np.minimum(bars[0], np.asarray(err) * 0.9)
            bx.errorbar(xs, err, yerr=bars, fmt="o-", color="tab:gray", capsize=3, label="SIGReg pred. error")
            err_ends += (np.asarray(err) - bars[0]).tolist() + (np.asarray(err) + bars[1]).tolist()
        reg = np.asarray([r["normalized_regret"]["mean"] for r in own])
        bars = _toy_bars(own, runs, "normalized_regret", t_intervals)
        cx.errorbar(xs, reg, yerr=bars, fmt="s-", color=color, capsize=3, label=f"{name} regret")
        cx.axhline(own[0]["reference_regret"], color=color, ls=(0, (4, 2 + 2 * len(colors))), lw=0.9)
        reg_low += (reg - bars[0]).tolist() + [own[0]["reference_regret"]]
        reg_high += (reg + bars[1]).tolist() + [own[0]["reference_regret"]]
    bx.set_xscale("log")
    bx.set_yscale("log")
    bx.set_xticks(list(noise_scales))
    bx.set_xticklabels([f"{x:g}" for x in noise_scales])
    bx.minorticks_off()
    bx.set_xlabel(r"process-noise std $\sigma$")
    bx.set_ylabel("held-out cond.-mean prediction error (normalised)")
    cx.set_ylabel("normalised physical regret (dashed: analytic reference)")
    err_ends = [e for e in err_ends if e > 0]
    if err_ends:  # every bar and its caps inside the log axis (autoscaling put the lowest cap on the frame)
        low, high = min(err_ends), max(err_ends)
        pad = (high / low) ** 0.06 if high > low else 1.5
        bx.set_ylim(low / pad, high * pad)
    if reg_high:  # room for every bar and reference line (the regret is >= 0; the references sit at 0 .. 0.23)
        low, high = min(reg_low), max(reg_high)
        pad = 0.05 * max(high - low, 0.45)
        cx.set_ylim(min(-0.02, low - pad), max(0.45, high + pad))
    h1, l1 = bx.get_legend_handles_labels()
    h2, l2 = cx.get_legend_handles_labels()
    # below the panel: inside it covered the bars of the lowest noise
    bx.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3)
    spread = "95% t CI" if t_intervals else "min-max range"
    n = f"{min(counts)}-{max(counts)}" if counts and min(counts) != max(counts) else f"{counts[0] if counts else seeds}"
    bx.set_title(f"(b) noise sweep: mean and {spread} over {n} seeds")
    return fig


def plot_toy_separation(system: ToySystem, rows: Sequence[Mapping], runs: Mapping[str, Mapping], path, *,
                        noise_scales: Sequence[float], seeds: int, dpi: int = 130) -> Path:
    """The toy prediction-planning separation (paper Fig. ``toy``) in two panels
    (:func:`toy_separation_figure` returns the figure).

    (a) At the lowest noise: the reachable action disk, the first goal, the Euclidean task cost and the
    Sigma^-1 reference cost through their optima, the learned SIGReg latent cost (mean pullback metric
    over seeds) with the SIGReg choices, and the Lambda-Reg (kappa = cond Sigma) choices. (b) Against the
    process-noise std: SIGReg's held-out conditional-mean prediction error (left axis) and every method's
    normalised regret with its analytic reference dashed (right axis): means with their 95 % t intervals
    (3 seeds or more per point) or their per-seed min-max range (fewer: a 2-seed t interval is 9 sd wide).

    Args:
        system: the toy system (:class:`~aniso_rl.theory.toy_system.ToySystem`; panel (a) uses only
            its noise-free geometry: the disk, the goals, Sigma).
        rows: one summary row per (method label, noise): ``"label"``, ``"kappa"``, ``"noise_std"``,
            ``"reference_regret"``, ``"seeds"`` (optional; else ``"n"`` of the intervals, else ``seeds``)
            and ``"conditional_mean_error"`` / ``"normalized_regret"`` as ``{"mean", "half_width"}``.
        runs: ``{"<label>/noise=<sigma>/seed=<s>": run}``, each run with ``"noise_std"``, ``"kappa"``,
            ``"metric"`` [2, 2] and ``"chosen_actions"`` [G, 2] (labels ``"sigreg"``, ``"lambdareg_k<kappa>"``),
            and for the min-max bars ``"conditional_mean_error"`` and ``"normalized_regret"``.
        noise_scales: the swept noise stds (ticks of panel (b); its lowest is panel (a)'s).
        seeds: the seeds per point (panel (b)'s title where the rows do not say).

    Example:
        >>> import tempfile
        >>> from aniso_rl.theory.toy_system import ToySystem
        >>> err, reg = {"mean": 1e-3, "half_width": 1e-4}, {"mean": 0.2, "half_width": 0.01}
        >>> rows = [{"label": "sigreg", "kappa": 1.0, "noise_std": n, "reference_regret": 0.23,
        ...          "conditional_mean_error": err, "normalized_regret": reg} for n in (0.3, 0.03)]
        >>> runs = {"sigreg/noise=0.03/seed=0": {"noise_std": 0.03, "kappa": 1.0, "metric": [[0.6, 0.0], [0.0, 2.5]],
        ...                                       "chosen_actions": [[0.45, 0.2]]}}
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     p = plot_toy_separation(ToySystem(), rows, runs, Path(tmp) / "toy.png", noise_scales=[0.3, 0.03],
        ...                             seeds=1)
        ...     p.stat().st_size > 10_000
        True
    """
    return _save(toy_separation_figure(system, rows, runs, noise_scales=noise_scales, seeds=seeds), path, dpi)


# ---- run outputs ---------------------------------------------------------------------------------------------
def _regularizer_column(names: Sequence[str]) -> str | None:
    """The regulariser's loss term: the ``loss_*`` column other than the prediction loss and the total."""
    terms = [n for n in names if n.startswith("loss_") and n not in ("loss_prediction", "loss_total")]
    return terms[0] if terms else None


def plot_training_curves(metrics, path, *, kappa: float | None = None, title: str = "", dpi: int = 120) -> Path:
    """``curves.png`` of a training run: prediction loss, regulariser, target condition number and
    learning rate against the training step (2 x 2 panels).

    Args:
        metrics: a ``metrics.csv`` path (:class:`~aniso_rl.training.loggers.MetricsLogger`) or what
            :func:`~aniso_rl.training.loggers.read_metrics` returns (``{"step": [R], name: [R]}``, NaN
            where a step did not log a metric).
        kappa: the condition-number bound, drawn dotted (Lambda-Reg); SIGReg logs no condition number
            (its target is isotropic: 1) and the panel says so.
        title: figure title (e.g. ``"tworoom, kappa 2"``).

    Example:
        >>> import tempfile
        >>> steps = np.arange(10, 110, 10)
        >>> m = {"step": steps, "loss_prediction": 1.0 / steps, "loss_lambdareg": 0.1 + 0 * steps,
        ...      "target_condition_number": np.minimum(2.0, 1 + steps / 50), "lr": 5e-5 + 0 * steps}
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     plot_training_curves(m, Path(tmp) / "curves.png", kappa=2.0).stat().st_size > 0
        True
    """
    if isinstance(metrics, (str, os.PathLike)):
        from ..training.loggers import read_metrics

        metrics = read_metrics(metrics)
    steps = np.asarray(metrics.get("step", []))
    if steps.size == 0:
        raise ValueError("no logged steps to plot")
    reg = _regularizer_column(list(metrics))
    panels = [("loss_prediction", "prediction loss", True),
              (reg, f"regulariser ({reg})" if reg else "regulariser", False),
              ("target_condition_number", "target condition number", False), ("lr", "learning rate", False)]
    fig = _figure(9.0, 6.0)
    axes = fig.subplots(2, 2, squeeze=False).ravel()
    for ax, (name, label, log_y) in zip(axes, panels):
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("training step", fontsize=8)
        values = np.asarray(metrics[name], dtype=np.float64) if name in metrics else None
        ok = None if values is None else np.isfinite(values)
        if values is None or not ok.any():
            note = ("isotropic target (SIGReg): 1" if name == "target_condition_number" else "not logged")
            ax.text(0.5, 0.5, note, ha="center", va="center", transform=ax.transAxes, fontsize=9, color="0.4")
            ax.set_xticks([])
            ax.set_yticks([])
            continue
        x, y = steps[ok], values[ok]
        ax.plot(x, y, lw=1.2, color="tab:red", marker="o" if x.size < 3 else None, markersize=3)
        if name == "target_condition_number" and kappa is not None:
            ax.axhline(kappa, color="0.3", ls=":", lw=1.0, label=f"bound kappa = {kappa:g}")
            ax.legend(fontsize=7)
        if log_y and np.all(y > 0):
            ax.set_yscale("log")
        ax.tick_params(which="both", labelsize=7)  # after set_yscale: the log axis resets its minor labels
        ax.yaxis.get_offset_text().set_fontsize(7)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path, dpi)


def episode_row_label(pair: int, success: bool, first_success_step: int, episode: int | None = None) -> str:
    r"""``"pair 3 (episode 12)\nsuccess at step 17"`` / ``"pair 3\nfailure"`` (steps are raw env steps).

    Example:
        >>> episode_row_label(3, True, 17, episode=12)
        'pair 3 (episode 12)\nsuccess at step 17'
        >>> episode_row_label(4, False, -1)
        'pair 4\nfailure'
    """
    head = f"pair {pair}" + (f" (episode {episode})" if episode is not None else "")
    if not success:
        return f"{head}\nfailure"
    return f"{head}\nsuccess" + (f" at step {first_success_step}" if first_success_step >= 0 else "")


def episode_strips_figure(frames, goals, *, success, first_success_step, pair_ids=None, episode_ids=None,
                          every: int = 5) -> Figure:
    """The figure of :func:`plot_episode_strips` (returned for embedding or inspection).

    One row per episode: frames 0, ``every``, 2 ``every``, ... (column titles ``t = ..``, raw env
    steps) and the goal frame in the last column (titled ``goal``, boxed); the row label gives the
    pair, success / failure and the first success step, green for success and red for failure.

    Args:
        frames: uint8 [N, T + 1, H, W, 3] (start, then after each raw step).
        goals: uint8 [N, H, W, 3].
        success: [N] bool.
        first_success_step: [N] int, raw steps (-1: never).
        pair_ids: [N] the pairs' indices in the evaluation (default 0 .. N - 1).
        episode_ids: [N] the pairs' dataset episodes (optional, shown after the pair).
    """
    frames, goals = np.asarray(frames), np.asarray(goals)
    if frames.ndim != 5 or goals.ndim != 4 or len(frames) != len(goals) or len(frames) == 0:
        raise ValueError(f"frames [N, T+1, H, W, 3] and goals [N, H, W, 3] with N >= 1, got {frames.shape}, "
                         f"{goals.shape}")
    n = len(frames)
    success = np.asarray(success, dtype=bool).reshape(n)
    first = np.asarray(first_success_step, dtype=np.int64).reshape(n)
    pair_ids = np.arange(n) if pair_ids is None else np.asarray(pair_ids).reshape(n)
    picks = list(range(0, frames.shape[1], max(1, int(every))))
    ncols = len(picks) + 1
    h, w = frames.shape[2:4]
    cell = 0.85
    fig = _figure(1.3 + cell * ncols * w / max(h, w), 0.35 + cell * n * h / max(h, w) * 1.05)
    axes = fig.subplots(n, ncols, squeeze=False)
    for i in range(n):
        for j, t in enumerate(picks):
            axes[i, j].imshow(frames[i, t])
            if i == 0:
                axes[i, j].set_title(f"t = {t}", fontsize=7)
        goal_ax = axes[i, -1]
        goal_ax.imshow(goals[i])
        for spine in goal_ax.spines.values():
            spine.set_edgecolor("gold")
            spine.set_linewidth(2.0)
        if i == 0:
            goal_ax.set_title("goal", fontsize=8, fontweight="bold")
        for ax in axes[i]:
            ax.set_xticks([])
            ax.set_yticks([])
        episode = None if episode_ids is None else int(np.asarray(episode_ids).reshape(n)[i])
        axes[i, 0].set_ylabel(episode_row_label(int(pair_ids[i]), bool(success[i]), int(first[i]), episode),
                              fontsize=7, rotation=0, ha="right", va="center",
                              color="tab:green" if success[i] else "tab:red")
    return fig


def plot_episode_strips(frames, goals, path, *, success, first_success_step, pair_ids=None, episode_ids=None,
                        every: int = 5, dpi: int = 120) -> Path:
    """``episodes.png``: labelled start .. goal strips of evaluation episodes (see
    :func:`episode_strips_figure` for the layout and arguments).

    Example:
        >>> import tempfile
        >>> frames = np.zeros((2, 11, 8, 8, 3), np.uint8); frames[:, :, 2:6, 2:6] = 200
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     p = plot_episode_strips(frames, frames[:, -1], Path(tmp) / "episodes.png", success=[True, False],
        ...                             first_success_step=[7, -1])
        ...     p.stat().st_size > 0
        True
    """
    fig = episode_strips_figure(frames, goals, success=success, first_success_step=first_success_step,
                                pair_ids=pair_ids, episode_ids=episode_ids, every=every)
    return _save(fig, path, dpi)


SOLVED_AT_START_SHOWN = 0.10  # envs with at least this share of pairs solved before any action get hollow markers


def plot_comparison_summary(summary: Mapping, spectra: Mapping[str, np.ndarray], path, *,
                            evolution: tuple[str, Mapping[str, Sequence[float]]] | None = None,
                            names: tuple[str, str] | None = None, dpi: int = 120) -> Path:
    """One page for a LeWM vs AnisoWM comparison (``recipes/compare.py``'s ``summary.json``).

    Left: success per env for both kappas (pooled over seeds) with Wilson 95 % intervals, the random
    policy on the same pairs as a grey tick; where >= 10 % of the pairs pass the success test before any
    action (the row's ``unsolved_at_start``), hollow markers give the success on the other pairs. Middle:
    the paired difference AnisoWM - LeWM in success points (bootstrap 95 % interval over seeds and pairs)
    and the J_pred ordering-accuracy gap x 100 (paired-bootstrap interval over cases), per env. Right: the
    learned target spectra (sorted variances; mean 1 by construction) of the AnisoWM runs.

    Args:
        summary: ``{"rows": [{"env", "comparison": PairedComparison.to_dict(), "random_success_rate",
            "ranking": {"pred": {"gap", "gap_ci"}}}, ...], "kappas": [1, k]}``.
        spectra: label -> [D] target variances.
        evolution: ``(label, {"steps", "counts_above_mean", "condition_numbers"})`` of one AnisoWM run: a
            fourth panel with the number of coordinates above the mean variance and the condition number
            over training.
        names: the legend's baseline and arm (default: LeWM (kappa 1) and AnisoWM (kappa k)).
    """
    rows = list(summary["rows"])
    if not rows:
        raise ValueError("the summary has no finished (env, seed) pairs to plot")
    fig = _figure(18.5 if evolution else 14.0, 3.8)
    axes = fig.subplots(1, 4 if evolution else 3)
    ax_s, ax_d, ax_v = axes[:3]
    x = np.arange(len(rows))
    k1 = summary.get("kappas", [1.0, 2.0])[1]
    names = names or ("LeWM (kappa 1)", f"AnisoWM (kappa {k1:g})")
    for off, (name, key, color) in zip((-0.12, 0.12), ((names[0], "a", "tab:blue"), (names[1], "b", "tab:red"))):
        rate = np.array([100 * r["comparison"][f"success_{key}"] for r in rows])
        ci = np.array([[100 * v for v in r["comparison"][f"success_{key}_ci"]] for r in rows])
        ax_s.errorbar(x + off, rate, yerr=[rate - ci[:, 0], ci[:, 1] - rate], fmt="o", color=color, capsize=3,
                      label=name)
    ax_s.scatter(x, [100 * r["random_success_rate"] for r in rows], marker="_", s=200, color="0.5",
                 label="random actions")
    # Where many pairs pass the success test before any action (Cube: 30 %), the demanding measure is the
    # success on the other pairs: hollow markers beside the headline.
    hard = [(i, u) for i, r in enumerate(rows) if (u := r.get("unsolved_at_start")) and u.get("LeWM")
            and u["solved_at_start"] >= SOLVED_AT_START_SHOWN]
    for off, key, color in ((-0.32, "LeWM", "tab:blue"), (0.32, "AnisoWM", "tab:red")):
        for i, u in hard:
            rate, (lo, hi) = 100 * u[key]["rate"], (100 * v for v in u[key]["ci"])
            ax_s.errorbar(i + off, rate, yerr=[[rate - lo], [hi - rate]], fmt="o", mfc="white", color=color,
                          capsize=2,
                          label=f"pairs not solved at the start" if (i, key) == (hard[0][0], "LeWM") else None)
        if key == "LeWM" and hard:
            ax_s.scatter([i + 0.32 for i, u in hard if u.get("random")],
                         [100 * u["random"]["rate"] for _, u in hard if u.get("random")], marker="_", s=80, color="0.5")
    wrap = lambda env: env.replace(" (", "\n(")  # "tworoom (50-step goal)" on two lines
    ax_s.set_xticks(x, [f"{wrap(r['env'])}\n({len(r['seeds'])} seed{'s' * (len(r['seeds']) != 1)})" for r in rows],
                    fontsize=7)
    ax_s.set_ylabel("planning success (%)")
    ax_s.set_ylim(0, 100)
    ax_s.legend(fontsize=7)
    ax_s.set_title("success, pooled over seeds (Wilson 95 %)", fontsize=9)
    diff = np.array([100 * r["comparison"]["difference"] for r in rows])
    dci = np.array([[100 * v for v in r["comparison"]["difference_ci"]] for r in rows])
    ax_d.axhline(0.0, color="0.3", lw=0.8)
    ax_d.errorbar(x - 0.1, diff, yerr=[diff - dci[:, 0], dci[:, 1] - diff], fmt="s", color="tab:purple", capsize=3,
                  label="success difference (points)")
    gaps = [(i, r["ranking"]["pred"]) for i, r in enumerate(rows) if r.get("ranking", {}).get("pred")]
    if gaps:
        gi = np.array([i for i, _ in gaps]) + 0.1
        g = np.array([100 * p["gap"] for _, p in gaps])
        gci = np.array([[100 * v for v in p["gap_ci"]] for _, p in gaps])
        ax_d.errorbar(gi, g, yerr=[g - gci[:, 0], gci[:, 1] - g], fmt="D", color="tab:green", capsize=3,
                      label="J_pred ordering gap x 100")
    ax_d.set_xticks(x, [wrap(r["env"]) for r in rows], fontsize=7)
    ax_d.set_ylabel(" - ".join(n.split(" (")[0] for n in names[::-1]))  # AnisoWM - LeWM
    ax_d.legend(fontsize=7)
    ax_d.set_title("paired differences (95 % intervals)", fontsize=9)
    for label, v in spectra.items():
        v = np.sort(np.asarray(v, dtype=np.float64))[::-1]
        ax_v.plot(np.arange(1, v.size + 1), v, lw=1.0, label=f"{label} ({int((v > v.mean()).sum())} > mean)")
    ax_v.axhline(1.0, color="0.3", lw=0.8, ls=":")
    ax_v.set_xlabel("coordinate (sorted)")
    ax_v.set_ylabel("target variance")
    ax_v.set_title("learned target spectra (AnisoWM)", fontsize=9)
    if spectra:
        ax_v.legend(fontsize=6)
    if evolution:
        label, evo = evolution
        ax_e = axes[3]
        ax_e.plot(evo["steps"], evo["counts_above_mean"], color="tab:red", lw=1.2)
        ax_e.set_xlabel("training step")
        ax_e.set_ylabel("coordinates above the mean variance", color="tab:red", fontsize=8)
        twin = ax_e.twinx()
        twin.plot(evo["steps"], evo["condition_numbers"], color="0.3", lw=1.0, ls="--")
        twin.set_ylabel("target condition number (dashed)", fontsize=8)
        ax_e.set_title(f"spectrum over training: {label}", fontsize=9)
    return _save(fig, path, dpi)
