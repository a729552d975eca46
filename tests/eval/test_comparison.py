"""Paired LeWM-vs-AnisoWM statistics: exact McNemar, the seeds-and-pairs bootstrap, bad input."""

import numpy as np
import pytest
from scipy.stats import binom

from aniso_rl.eval.comparison import compare_paired, mcnemar_exact, paired_bootstrap_difference, success_by_difficulty
from aniso_rl.eval.protocol import wilson_interval


def _pairs(p: int, both: int, only_a: int, only_b: int) -> tuple[np.ndarray, np.ndarray]:
    a = np.zeros(p, dtype=bool)
    b = np.zeros(p, dtype=bool)
    a[:both] = b[:both] = True
    a[both : both + only_a] = True
    b[both + only_a : both + only_a + only_b] = True
    return a, b


def test_mcnemar_is_the_two_sided_binomial_tail_of_the_discordant_pairs():
    a, b = _pairs(200, 40, 6, 14)
    only_a, only_b, p = mcnemar_exact(a, b)
    assert (only_a, only_b) == (6, 14)
    assert p == pytest.approx(2 * binom.cdf(6, 20, 0.5), rel=1e-12)  # 0.1153
    assert mcnemar_exact(a, a)[2] == 1.0  # no discordant pair: no evidence either way


def test_mcnemar_pools_seeds():
    a, b = _pairs(50, 10, 1, 3)
    only_a, only_b, p = mcnemar_exact(np.stack([a] * 3), np.stack([b] * 3))
    assert (only_a, only_b) == (3, 9)
    assert p == pytest.approx(2 * binom.cdf(3, 12, 0.5), rel=1e-12)


def test_identical_outcomes_give_a_zero_width_interval():
    a, _ = _pairs(100, 30, 10, 0)
    assert paired_bootstrap_difference(a, a, num_samples=500) == (0.0, 0.0)


def test_bootstrap_spread_matches_the_paired_standard_error():
    # One seed, P pairs: d = b - a in {-1, 0, 1}; the bootstrap mean has sd sqrt(var(d) / P).
    p, only_a, only_b = 2000, 100, 160
    a, b = _pairs(p, 600, only_a, only_b)
    d = b.astype(float) - a.astype(float)
    se = d.std() / np.sqrt(p)
    lo, hi = paired_bootstrap_difference(a, b, num_samples=20_000, seed=1)
    assert (only_b - only_a) / p == pytest.approx(0.03)
    assert lo < 0.03 < hi
    assert (hi - lo) / (2 * 1.96 * se) == pytest.approx(1.0, abs=0.05)


def test_seed_resampling_widens_the_interval_when_seeds_disagree():
    # Two seeds with opposite effects: resampling seeds must add their spread to the interval.
    a1, b1 = _pairs(400, 100, 0, 60)   # seed 1: +15 points
    a2, b2 = _pairs(400, 100, 60, 0)   # seed 2: -15 points
    lo, hi = paired_bootstrap_difference(np.stack([a1, a2]), np.stack([b1, b2]), num_samples=4000)
    lo_pairs, hi_pairs = paired_bootstrap_difference(np.concatenate([a1, a2]), np.concatenate([b1, b2]),
                                                     num_samples=4000)
    assert lo < -0.1 and hi > 0.1  # a drawn pair of seeds can be (1, 1) or (2, 2)
    assert hi - lo > 3 * (hi_pairs - lo_pairs)


def test_fixed_rows_resample_the_pairs_with_all_of_their_rows():
    # Two runs that repeat each other's pairs carry no more information than one: with the rows fixed and each
    # drawn pair bringing both rows, the interval is the single run's, not sqrt(2) narrower as over 2P episodes.
    a, b = _pairs(300, 80, 12, 30)
    one = paired_bootstrap_difference(a, b, num_samples=4000, resample_seeds=False)
    two = paired_bootstrap_difference(np.stack([a, a]), np.stack([b, b]), num_samples=4000, resample_seeds=False)
    assert two == one
    lo_ep, hi_ep = paired_bootstrap_difference(np.concatenate([a, a]), np.concatenate([b, b]), num_samples=4000)
    assert (hi_ep - lo_ep) / (one[1] - one[0]) == pytest.approx(2 ** -0.5, abs=0.08)
    # fixed rows whose effects cancel on every pair: no draw picks one row alone, so every draw's mean is 0
    a1, b1 = _pairs(400, 100, 0, 60)
    a2, b2 = _pairs(400, 100, 60, 0)
    lo, hi = paired_bootstrap_difference(np.stack([a1, a2]), np.stack([b1, b2]), num_samples=4000,
                                         resample_seeds=False)
    assert (lo, hi) == (0.0, 0.0)


def test_compare_paired_reports_rates_intervals_and_per_seed_rates():
    a, b = _pairs(200, 40, 6, 14)
    c = compare_paired(np.stack([a, a]), np.stack([b, b]), num_samples=2000)
    assert (c.seeds, c.pairs) == (2, 200)
    assert c.success_a == pytest.approx(46 / 200) and c.success_b == pytest.approx(54 / 200)
    assert c.difference == pytest.approx(0.04)
    assert c.success_a_ci[0] < c.success_a < c.success_a_ci[1]
    assert c.per_seed_a == [pytest.approx(0.23)] * 2
    assert (c.only_a, c.only_b) == (12, 28)
    assert set(c.to_dict()) >= {"difference_ci", "mcnemar_p", "success_b_ci"}


@pytest.mark.parametrize("a, b, match", [
    (np.ones((2, 5), bool), np.ones((2, 4), bool), "same"),
    (np.full((1, 3), 0.5), np.ones((1, 3)), "0/1"),
    (np.ones((1, 0), bool), np.ones((1, 0), bool), "per-pair"),
])
def test_bad_outcomes_are_refused(a, b, match):
    with pytest.raises(ValueError, match=match):
        compare_paired(a, b)


def test_success_by_difficulty_bins_pairs_by_quantile_and_pools_seeds():
    # 9 pairs, difficulty given out of order: the nearest third succeeds for both seeds, the middle third
    # for one seed, the farthest never.
    difficulty = np.array([7.0, 0.5, 4.0, 9.0, 1.0, 5.0, 2.0, 8.0, 6.0])
    near, middle = difficulty < 3, (difficulty >= 3) & (difficulty < 6.5)
    seed0, seed1 = near | middle, near.copy()
    rows = success_by_difficulty(difficulty, {"LeWM": np.stack([seed0, seed1]), "random": np.zeros(9, dtype=bool)})
    assert [r["pairs"] for r in rows] == [3, 3, 3]
    assert [r["rates"]["LeWM"]["rate"] for r in rows] == [1.0, 0.5, 0.0]
    assert rows[1]["rates"]["LeWM"]["ci"] == pytest.approx(wilson_interval(3, 6))  # 2 seeds x 3 pairs pooled
    assert all(r["rates"]["random"]["rate"] == 0.0 for r in rows)
    assert rows[0]["range"][0] == 0.5 and rows[-1]["range"][1] == 9.0  # the extremes fall inside the bins
    assert sum(r["pairs"] for r in success_by_difficulty(difficulty, {"a": seed0}, bins=4)) == 9
    assert success_by_difficulty(difficulty, {"a": seed0}, bins=1)[0]["rates"]["a"]["rate"] == pytest.approx(6 / 9)


def test_success_by_difficulty_puts_tied_pairs_in_one_bin():
    # 6 pairs tied at 0 (e.g. solved at the start), 3 harder: the ties never straddle a bin edge
    difficulty = np.array([0, 0, 0, 0, 0, 0, 1, 2, 3], dtype=float)
    rows = success_by_difficulty(difficulty, {"a": np.ones(9, dtype=bool)})
    tied = [r["pairs"] for r in rows if r["range"][0] == 0.0 and r["pairs"]]
    assert sum(r["pairs"] for r in rows) == 9 and 6 in tied
    empty = [r for r in rows if r["pairs"] == 0]
    assert all(r["rates"]["a"]["ci"] is None for r in empty)  # an empty bin reports no rate, not a fake 0


@pytest.mark.parametrize("difficulty, outcomes, bins, match", [
    ([1.0, np.nan, 2.0], {"a": [1, 0, 1]}, 2, "finite"),
    ([[1.0, 2.0]], {"a": [1, 0]}, 1, "finite per-pair"),
    ([1.0, 2.0, 3.0], {"a": [1, 0]}, 2, "2 pairs, but difficulty has 3"),
    ([1.0, 2.0, 3.0], {"a": [1, 0, 1]}, 4, "bins must be in"),
    ([1.0, 2.0, 3.0], {"a": [1, 0, 1]}, 0, "bins must be in"),
    ([1.0, 2.0, 3.0], {}, 2, "outcomes is empty"),
    ([1.0, 2.0, 3.0], {"a": [1, 0, 2]}, 2, "0/1"),
])
def test_success_by_difficulty_refuses_bad_input(difficulty, outcomes, bins, match):
    with pytest.raises(ValueError, match=match):
        success_by_difficulty(difficulty, outcomes, bins=bins)
