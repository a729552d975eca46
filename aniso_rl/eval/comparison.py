"""Paired comparison of two training settings (LeWM vs AnisoWM) on the same evaluation pairs.

Shape letters: S training seeds, P evaluation pairs (the same P pairs for every seed and both settings:
a fixed data split and pair seed).

Success is binary per pair, and the two settings plan the *same* start/goal pairs, so the comparison is
paired: most pairs are solved by both or by neither, and only the discordant ones carry information
(an unpaired test of two 200-pair rates throws that away). Two statistics:

- :func:`paired_bootstrap_difference`: the success difference ``mean(b) - mean(a)`` with a percentile
  bootstrap interval that resamples seeds and pairs (two-stage: a seed drawn twice counts twice; the pair
  draw is shared by the drawn seeds, because pair ``p`` is the same start/goal in every seed). With
  ``resample_seeds=False`` the rows are fixed runs (both kappas, several planner draws) and only the pairs
  are resampled, each pair with all of its rows: episodes of one pair are not independent (a hard pair is
  hard in every run), so resampling them one by one makes the interval too narrow.
- :func:`mcnemar_exact`: the exact (binomial) McNemar test on the pooled discordant pairs,
  ``p = P(|X - n/2| >= |n_b - n/2|)`` for ``X ~ Binomial(n, 1/2)``, ``n = n_a + n_b``.

Example:
    >>> import numpy as np
    >>> a = np.array([[1, 0, 0, 1, 0, 1, 0, 0]] * 3, dtype=bool)
    >>> b = np.array([[1, 1, 0, 1, 1, 1, 0, 1]] * 3, dtype=bool)
    >>> c = compare_paired(a, b, num_samples=2000)
    >>> round(c.difference, 3), c.only_a, c.only_b
    (0.375, 0, 9)
    >>> round(c.mcnemar_p, 4)
    0.0039
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .protocol import wilson_interval

__all__ = ["PairedComparison", "compare_paired", "mcnemar_exact", "paired_bootstrap_difference", "success_by_difficulty"]


def _as_outcomes(x, name: str) -> np.ndarray:
    a = np.asarray(x)
    if a.ndim == 1:
        a = a[None]
    if a.ndim != 2 or a.size == 0:
        raise ValueError(f"{name}: need per-pair outcomes [S, P] (or [P]), got shape {a.shape}")
    if a.dtype != bool:
        if not np.isin(a, (0, 1)).all():
            raise ValueError(f"{name}: outcomes must be 0/1 or bool")
        a = a.astype(bool)
    return a


def _check_pair(a, b) -> tuple[np.ndarray, np.ndarray]:
    a, b = _as_outcomes(a, "a"), _as_outcomes(b, "b")
    if a.shape != b.shape:
        raise ValueError(f"paired outcomes need the same [S, P] shape, got {a.shape} and {b.shape}")
    return a, b


def paired_bootstrap_difference(a, b, *, num_samples: int = 10_000, confidence: float = 0.95,
                                seed: int = 0, resample_seeds: bool = True) -> tuple[float, float]:
    """Percentile interval of ``mean(b) - mean(a)`` under a seeds-then-pairs bootstrap.

    Args:
        a, b: bool ``[S, P]`` successes of the baseline and the treatment (``[P]`` = one seed).
        num_samples: bootstrap draws. confidence: interval level. seed: the draw's generator seed.
        resample_seeds: draw the ``S`` rows too (training seeds: a random factor); ``False`` keeps every row
            once (fixed runs, e.g. both kappas) and resamples the pairs only, shared by all rows.

    With one seed this is the ordinary paired bootstrap over pairs.
    """
    a, b = _check_pair(a, b)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    d = b.astype(np.float64) - a.astype(np.float64)  # [S, P]
    s, p = d.shape
    rng = np.random.default_rng(seed)
    if resample_seeds:
        seeds = rng.integers(0, s, size=(num_samples, s))  # [N, S]
    else:  # every row once in every draw
        seeds = np.broadcast_to(np.arange(s), (num_samples, s))
    pairs = rng.integers(0, p, size=(num_samples, p))  # [N, P]
    # Mean over the drawn (seed, pair) grid, d[seeds[n]][:, pairs[n]].mean() for every draw n at once.
    per_seed = d[:, pairs].mean(axis=2).T  # [S, N, P] -> [N, S]
    means = np.take_along_axis(per_seed, seeds, axis=1).mean(axis=1)
    alpha = (1.0 - confidence) / 2
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def mcnemar_exact(a, b) -> tuple[int, int, float]:
    """Exact two-sided McNemar test on pooled pairs: ``(only_a, only_b, p)``; p = 1 without discordance."""
    from scipy.stats import binomtest  # here: scipy.stats costs ~2 s to import (see local_cost.spearman_rho)

    a, b = _check_pair(a, b)
    only_a, only_b = int((a & ~b).sum()), int((b & ~a).sum())
    n = only_a + only_b
    p = binomtest(only_b, n, 0.5).pvalue if n else 1.0
    return only_a, only_b, float(p)


@dataclass
class PairedComparison:
    """The outcome of :func:`compare_paired` (rates in [0, 1]; ``*_ci`` are 95 % intervals)."""

    seeds: int
    pairs: int
    success_a: float
    success_b: float
    success_a_ci: tuple[float, float]  # Wilson, pooled over seeds
    success_b_ci: tuple[float, float]
    per_seed_a: list[float]
    per_seed_b: list[float]
    difference: float  # mean(b) - mean(a)
    difference_ci: tuple[float, float]  # paired bootstrap over seeds and pairs
    only_a: int  # pooled discordant pairs
    only_b: int
    mcnemar_p: float

    def to_dict(self) -> dict:
        return asdict(self)


def compare_paired(a, b, *, num_samples: int = 10_000, confidence: float = 0.95, seed: int = 0) -> PairedComparison:
    """Success rates, their paired difference with its bootstrap interval, and the exact McNemar test.

    Args:
        a, b: bool ``[S, P]`` per-pair successes of the baseline (e.g. LeWM, kappa = 1) and the treatment
            (AnisoWM), row ``s`` of both from the same training seed, column ``p`` the same pair.
    """
    a, b = _check_pair(a, b)
    n = a.size
    lo, hi = paired_bootstrap_difference(a, b, num_samples=num_samples, confidence=confidence, seed=seed)
    only_a, only_b, p = mcnemar_exact(a, b)
    return PairedComparison(
        seeds=a.shape[0], pairs=a.shape[1],
        success_a=float(a.mean()), success_b=float(b.mean()),
        success_a_ci=wilson_interval(int(a.sum()), n, confidence), success_b_ci=wilson_interval(int(b.sum()), n, confidence),
        per_seed_a=[float(r.mean()) for r in a], per_seed_b=[float(r.mean()) for r in b],
        difference=float(b.mean() - a.mean()), difference_ci=(lo, hi), only_a=only_a, only_b=only_b, mcnemar_p=p,
    )


def success_by_difficulty(difficulty, outcomes: dict, *, bins: int = 3, confidence: float = 0.95) -> list[dict]:
    """Success pooled over seeds within quantile bins of a per-pair difficulty (e.g. the start outcome).

    Where the pairs differ in how far the start is from the goal, one rate hides where a planner fails:
    at the cpu preset PushT solves about half of the nearest third of its pairs and a sixth of the
    farthest. Bins are the ``bins``-quantiles of ``difficulty`` (pairs at an edge go to the upper bin;
    the last bin includes its upper edge), so with ties a bin may hold more or fewer than P / bins pairs.

    Args:
        difficulty: float ``[P]``, larger = harder (the pair's outcome scalar before any action, 1 = the
            success boundary).
        outcomes: name -> bool ``[S, P]`` (or ``[P]``) per-pair successes on the same P pairs, e.g.
            ``{"LeWM": a, "AnisoWM": b, "random": r}``; rows (seeds) are pooled.
        bins: number of quantile bins (1 <= bins <= P). confidence: Wilson interval level.

    Returns:
        one dict per bin, easiest first: ``range`` [lo, hi] of its difficulty, ``pairs`` (count) and
        ``rates``: name -> ``{"rate", "ci"}`` over its pooled episodes (S x pairs).

    Example:
        >>> rows = success_by_difficulty([0.5, 2, 3, 9, 12, 15], {"LeWM": [1, 1, 0, 1, 0, 0]}, bins=2)
        >>> [(r["pairs"], round(r["rates"]["LeWM"]["rate"], 3)) for r in rows]
        [(3, 0.667), (3, 0.333)]
    """
    d = np.asarray(difficulty, dtype=np.float64)
    if d.ndim != 1 or d.size == 0 or not np.isfinite(d).all():
        raise ValueError(f"difficulty: need finite per-pair values [P], got shape {d.shape}")
    if not 1 <= int(bins) <= d.size:
        raise ValueError(f"bins must be in [1, {d.size}] (the number of pairs), got {bins}")
    if not outcomes:
        raise ValueError("outcomes is empty: name at least one policy's per-pair successes")
    table = {name: _as_outcomes(o, name) for name, o in outcomes.items()}
    for name, o in table.items():
        if o.shape[1] != d.size:
            raise ValueError(f"{name}: {o.shape[1]} pairs, but difficulty has {d.size}")
    edges = np.quantile(d, np.linspace(0.0, 1.0, int(bins) + 1))
    # searchsorted on the inner edges: bin i holds edges[i] <= d < edges[i + 1], the last one also d == max
    which = np.searchsorted(edges[1:-1], d, side="right")
    rows = []
    for i in range(int(bins)):
        keep = which == i
        rates = {}
        for name, o in table.items():
            hits = o[:, keep]
            rates[name] = {"rate": float(hits.mean()) if hits.size else float("nan"),
                           "ci": list(wilson_interval(int(hits.sum()), int(hits.size), confidence)) if hits.size else None}
        rows.append({"range": [float(edges[i]), float(edges[i + 1])], "pairs": int(keep.sum()), "rates": rates})
    return rows
