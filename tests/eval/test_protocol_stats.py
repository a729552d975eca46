"""wilson_interval is SciPy's Wilson interval, with the numbers of the closed form it replaced."""

from __future__ import annotations

import math

import pytest

from aniso_rl.eval import wilson_interval


def _closed_form(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The hand-written interval wilson_interval used to compute (aniso-rl 0.1.0), as the reference."""
    p = k / n
    denom = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def test_same_numbers_as_the_closed_form():
    worst = 0.0
    for n in (1, 2, 3, 5, 10, 49, 50, 51, 100, 200):
        for k in range(n + 1):
            lo, hi = wilson_interval(k, n)
            ref = _closed_form(k, n)
            worst = max(worst, abs(lo - ref[0]), abs(hi - ref[1]))
            assert isinstance(lo, float) and isinstance(hi, float)
            assert 0.0 <= lo <= k / n <= hi <= 1.0
    assert worst < 1e-15  # measured: 3.3e-16 over every k <= n <= 200


def test_exact_bounds_at_zero_and_all_successes():
    # the closed form's cancellation left 6.9e-18 at k = 0 (n = 50) and 1 - 2e-16 at k = n
    assert wilson_interval(0, 50)[0] == 0.0
    assert wilson_interval(50, 50)[1] == 1.0


def test_confidence_level_and_bad_counts():
    lo95, hi95 = wilson_interval(25, 50)
    lo99, hi99 = wilson_interval(25, 50, confidence_level=0.99)
    z99 = 2.5758293035489004  # Phi^-1(0.995)
    assert (lo99, hi99) == pytest.approx(_closed_form(25, 50, z99), abs=1e-15)
    assert lo99 < lo95 and hi99 > hi95
    for k, n in ((51, 50), (-1, 50), (1, 0), (1.5, 3)):
        with pytest.raises(ValueError):
            wilson_interval(k, n)
