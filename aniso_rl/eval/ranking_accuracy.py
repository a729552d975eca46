"""Ordering accuracy of latent costs, two checkpoints compared on identical cases, and the paired
bootstrap of their gap (paper App. "Latent-cost ordering diagnostic", Table ``action_ranking``).

Shape letters: C cases, N candidates per case.

4. Accuracy of a case: over all candidate pairs with different outcomes, the fraction whose cost order
   agrees with the outcome order, an exact cost tie counting 1/2 (:func:`pairwise_ordering_accuracy`);
   then the mean over cases, so every case weighs the same whatever its number of candidates.
5. Both checkpoints score identical candidate sets under J_enc and J_pred (:func:`compare_checkpoints`,
   costs from :mod:`~aniso_rl.eval.ranking_costs`); :func:`paired_bootstrap_gap` gives the interval of
   the gap over cases.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from torch import Tensor

from .ranking_cases import RankingCase
from .ranking_costs import (
    encoded_costs,
    predicted_costs,
    squared_distance,
    terminal_cost,
)

__all__ = [
    "pairwise_ordering_accuracy",
    "ordering_accuracies",
    "OrderingComparison",
    "compare_checkpoints",
    "paired_bootstrap_gap",
]

def pairwise_ordering_accuracy(
    costs, outcomes, *, outcome_atol: float = 0.0, cost_atol: float = 0.0, block_size: int = 256
) -> float:
    """Fraction of candidate pairs whose cost order agrees with their outcome order.

    Pairs with equal outcomes (``|o_i - o_j| <= outcome_atol``) are excluded; pairs with equal costs
    (``|c_i - c_j| <= cost_atol``) count 1/2; lower cost should mean lower (better) outcome.
    Vectorised over [block, N] slabs (memory O(block_size * N), no Python loop over pairs); the count is
    kept in integers, so a perfect cost gives exactly 1.0, its negation 0.0 and a constant 0.5.

    Args:
        costs: [N] latent costs.
        outcomes: [N] outcome scalars.

    Returns:
        the accuracy in [0, 1], ``nan`` if no pair has different outcomes.

    Example:
        >>> o = np.array([0.1, 0.5, 0.9, 1.3])
        >>> pairwise_ordering_accuracy(o ** 2, o), pairwise_ordering_accuracy(-o, o)
        (1.0, 0.0)
        >>> pairwise_ordering_accuracy(np.array([0., 0., 1.]), np.array([0., 1., 2.]))  # one tie
        0.8333333333333334
    """
    c = np.asarray(costs, dtype=np.float64).reshape(-1)
    o = np.asarray(outcomes, dtype=np.float64).reshape(-1)
    if c.shape != o.shape:
        raise ValueError(f"costs {c.shape} and outcomes {o.shape} differ")
    if not (np.isfinite(c).all() and np.isfinite(o).all()):
        raise ValueError("costs and outcomes must be finite")
    n = c.shape[0]
    block = max(1, int(block_size))
    score2 = 0  # 2 x (agreeing pairs + 1/2 tied pairs), over ordered pairs: exact integers
    valid_pairs = 0
    for start in range(0, n, block):
        do = o[start : start + block, None] - o[None, :]  # [b, N]
        dc = c[start : start + block, None] - c[None, :]
        valid = np.abs(do) > outcome_atol
        tie = (np.abs(dc) <= cost_atol) & valid
        agree = (np.sign(do) == np.sign(dc)) & valid & ~tie
        score2 += 2 * int(agree.sum()) + int(tie.sum())
        valid_pairs += int(valid.sum())
    if valid_pairs == 0:
        return math.nan
    return score2 / (2 * valid_pairs)


def ordering_accuracies(cases: Sequence[RankingCase], cost_fn: Callable[[RankingCase], Any], **kwargs) -> np.ndarray:
    """Per-case accuracy [C] of ``cost_fn(case) -> costs [N]``; the paper's number is its mean.

    ``kwargs`` go to :func:`pairwise_ordering_accuracy`.

    Example:
        >>> from aniso_rl.eval import Candidate, build_case
        >>> case, _ = build_case(0, None, None, [Candidate(np.zeros((1, 1)), float(i), "d") for i in range(8)])
        >>> ordering_accuracies([case], lambda c: c.outcomes).tolist()
        [1.0]
    """
    return np.array([pairwise_ordering_accuracy(cost_fn(case), case.outcomes, **kwargs) for case in cases],
                    dtype=np.float64)


_COSTS = {"enc": encoded_costs, "pred": predicted_costs}


@dataclass
class OrderingComparison:
    """Per-case accuracies of two checkpoints on identical cases (one env).

    Attributes:
        env: env name (table row).
        names: (baseline, treatment), e.g. ("LeWM", "AnisoWM"); gap = treatment - baseline.
        case_ids: [C].
        accuracy: ``{kind: {name: [C] accuracies}}`` with kind in {"enc", "pred"}.
        discarded: the counts of :func:`~aniso_rl.eval.ranking_cases.build_cases` if known.
    """

    env: str
    names: tuple[str, str]
    case_ids: list[str]
    accuracy: dict[str, dict[str, np.ndarray]]
    discarded: dict[str, int] = field(default_factory=dict)

    @property
    def kinds(self) -> list[str]:
        return list(self.accuracy)

    def mean(self, kind: str, name: str) -> float:
        return float(np.mean(self.accuracy[kind][name]))

    def gap(self, kind: str) -> float:
        return self.mean(kind, self.names[1]) - self.mean(kind, self.names[0])

    def row(self) -> dict[str, Any]:
        """The paper's table row: ``{"env", "cases", kind: {baseline, treatment, "gap"}}``."""
        row: dict[str, Any] = {"env": self.env, "cases": len(self.case_ids)}
        for kind in self.kinds:
            row[kind] = {n: self.mean(kind, n) for n in self.names} | {"gap": self.gap(kind)}
        return row

    def to_dict(self) -> dict[str, Any]:
        return {
            "env": self.env, "names": list(self.names), "case_ids": list(self.case_ids),
            "accuracy": {k: {n: v.tolist() for n, v in d.items()} for k, d in self.accuracy.items()},
            "summary": self.row(), "discarded": dict(self.discarded),
        }


def compare_checkpoints(
    cases: Sequence[RankingCase],
    models: Mapping[str, Any],
    *,
    env: str,
    generated_sources: Iterable[str] = (),
    kinds: Sequence[str] = ("enc", "pred"),
    action_transform: Callable | Mapping[str, Callable] | None = None,
    preprocess: Callable | None = None,
    encoded_cost: Callable[[Tensor, Tensor], Tensor] = squared_distance,
    planner_cost: Callable[[Tensor, Tensor], Tensor] = terminal_cost,
    batch_size: int = 256,
    device=None,
    discarded: Mapping[str, int] | None = None,
) -> OrderingComparison:
    """Score identical candidate sets with two world models and return the per-case accuracies.

    Args:
        cases: from :func:`~aniso_rl.eval.ranking_cases.build_cases` (built with the two checkpoints' tags excluded).
        models: exactly two, in table order ``{"LeWM": baseline, "AnisoWM": treatment}``.
        env: the row name.
        generated_sources: the source tags of sequences the two checkpoints generated; a ValueError if
            any case still contains one (the protocol excludes them).
        kinds: subset of ``("enc", "pred")``.
        action_transform: one callable, or one per model name (see
            :func:`~aniso_rl.eval.ranking_costs.predicted_costs`).
        preprocess, batch_size, device: see :func:`~aniso_rl.eval.ranking_costs.predicted_costs`.
        encoded_cost: J_enc's distance (see :func:`~aniso_rl.eval.ranking_costs.encoded_costs`).
        planner_cost: J_pred's cost (see :func:`~aniso_rl.eval.ranking_costs.predicted_costs`).
        discarded: the discard counts to carry into the result.

    Example:
        >>> from aniso_rl.eval import Candidate, build_case
        >>> class Toy:  # latent = first two pixel values, rollout = integrate the actions
        ...     def encode(self, x): return x.flatten(-3)[..., :2]
        ...     def rollout(self, z, u): return z[:, -1, None, None] + u.cumsum(2)
        >>> rng = np.random.default_rng(0)
        >>> g = np.zeros((3, 1, 1)); cands = []
        >>> for _ in range(10):
        ...     u = rng.normal(size=(4, 2)); p = u.sum(0)
        ...     cands.append(Candidate(u, float(np.linalg.norm(p)), "dataset", np.r_[p, 0.][:, None, None]))
        >>> case, _ = build_case(0, g, g, cands)
        >>> res = compare_checkpoints([case], {"LeWM": Toy(), "AnisoWM": Toy()}, env="toy")
        >>> res.row()["pred"]["gap"], res.mean("enc", "LeWM")
        (0.0, 1.0)
    """
    if len(models) != 2:
        raise ValueError(f"compare_checkpoints needs exactly two models, got {list(models)}")
    unknown = set(kinds) - set(_COSTS)
    if unknown:
        raise ValueError(f"unknown cost kinds {sorted(unknown)}; use 'enc' and/or 'pred'")
    banned = set(generated_sources)
    for case in cases:
        leaked = banned.intersection(case.sources)
        if leaked:
            raise ValueError(f"case {case.case_id} contains sequences generated by a compared checkpoint: "
                             f"{sorted(leaked)} (build the cases with exclude_sources)")
    names = tuple(models)
    accuracy: dict[str, dict[str, np.ndarray]] = {}
    for kind in kinds:
        accuracy[kind] = {}
        for name, model in models.items():
            kw: dict[str, Any] = {"preprocess": preprocess, "batch_size": batch_size, "device": device}
            if kind == "pred":
                kw["planner_cost"] = planner_cost
                kw["action_transform"] = (action_transform.get(name) if isinstance(action_transform, Mapping)
                                          else action_transform)
            else:
                kw["cost"] = encoded_cost
            accuracy[kind][name] = ordering_accuracies(cases,
                                                       lambda case, m=model, k=kind, kw=kw: _COSTS[k](m, case, **kw))
    return OrderingComparison(env, names, [c.case_id for c in cases], accuracy, dict(discarded or {}))


def paired_bootstrap_gap(acc_a, acc_b, *, num_samples: int = 10_000, confidence: float = 0.95,
                         seed: int = 0, clusters=None) -> tuple[float, float]:
    """Percentile bootstrap interval of mean(acc_b - acc_a) resampling cases (paired).

    ``scipy.stats.bootstrap(paired=True, method="percentile")``: one level, the cases. Evaluation pairs
    vary a lot (docs/environments.md): a gap of a few hundredths over ~40 cases needs an interval.
    (Success over several training seeds needs two levels, seeds then pairs, which scipy does not
    resample: :func:`~aniso_rl.eval.comparison.paired_bootstrap_difference`.)

    ``clusters``: one label per case (the case id, where the cases of several seeds are pooled): the
    bootstrap then draws labels, each with all of its cases, since one pair's cases in several seeds are
    not independent; the interval is of the pooled mean ``sum(b - a) / n`` over the drawn cases.

    Example:
        >>> lo, hi = paired_bootstrap_gap(np.full(30, 0.5), np.full(30, 0.6))
        >>> round(lo, 6), round(hi, 6)
        (0.1, 0.1)
    """
    from scipy.stats import bootstrap  # here: scipy.stats costs ~2 s to import

    a, b = np.asarray(acc_a, dtype=np.float64), np.asarray(acc_b, dtype=np.float64)
    if a.ndim != 1 or a.shape != b.shape or a.size == 0:
        raise ValueError(f"need two equal-length, non-empty per-case accuracy vectors, got shapes {a.shape} "
                         f"and {b.shape}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if clusters is not None:
        labels = np.asarray(clusters)
        if labels.shape != a.shape:
            raise ValueError(f"need one cluster label per case, got shape {labels.shape} for {a.shape[0]} cases")
        _, index = np.unique(labels, return_inverse=True)
        sums = np.bincount(index, weights=b - a)  # [U] per label
        counts = np.bincount(index).astype(np.float64)
        drawn = np.random.default_rng(seed).integers(0, sums.size, size=(int(num_samples), sums.size))
        means = sums[drawn].sum(axis=1) / counts[drawn].sum(axis=1)
        alpha = (1.0 - confidence) / 2
        lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
        return float(lo), float(hi)
    result = bootstrap((a, b), lambda x, y, axis: np.mean(y - x, axis=axis), paired=True, vectorized=True,
                       n_resamples=int(num_samples), confidence_level=confidence, method="percentile",
                       rng=np.random.default_rng(seed))
    lo, hi = result.confidence_interval
    return float(lo), float(hi)
