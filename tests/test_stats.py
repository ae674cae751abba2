"""mrinav.stats against hand-written references: Wilson interval, exact sign (McNemar) test,
paired table, bootstrap interval."""

import math
from math import comb

import numpy as np
import pytest

from mrinav import stats


def wilson_by_hand(k: int, n: int, z: float = stats.Z95) -> tuple[float, float]:
    """The textbook Wilson score interval (the benchmark's formula before scipy)."""
    p = k / n
    z2 = z * z
    den = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / den
    half = z / den * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def sign_test_by_hand(b: int, c: int) -> float:
    n = b + c
    if n == 0:
        return 1.0
    return min(1.0, 2.0 * sum(comb(n, i) for i in range(min(b, c) + 1)) / 2.0 ** n)


def test_wilson_agrees_with_the_formula_to_round_off():
    worst = 0.0
    for n in list(range(1, 121)) + [200, 500, 1000, 2000]:
        for k in range(n + 1):
            lo, hi = stats.wilson_interval(k, n)
            rl, rh = wilson_by_hand(k, n)
            worst = max(worst, abs(lo - rl), abs(hi - rh))
            assert 0.0 <= lo <= k / n <= hi <= 1.0
    assert worst < 2e-15, worst
    # z = 1.96 (experiments/ladder_rungs.py, sweep_figure.py) through its confidence level
    for n, k in ((10, 3), (50, 45), (200, 0), (16, 16)):
        np.testing.assert_allclose(stats.wilson_interval(k, n, z=1.96), wilson_by_hand(k, n, 1.96), rtol=0, atol=2e-15)


def test_wilson_edges_and_errors():
    assert stats.wilson_interval(0, 0) == (0.0, 1.0)
    assert stats.wilson_interval(0, 10)[0] == 0.0 and stats.wilson_interval(10, 10)[1] == 1.0
    with pytest.raises(ValueError, match="successes"):
        stats.wilson_interval(3, 2)
    lo90, hi90 = stats.wilson_interval(5, 20, confidence=0.9)
    lo95, hi95 = stats.wilson_interval(5, 20)
    assert lo95 < lo90 < 0.25 < hi90 < hi95


def test_sign_test_is_the_exact_mcnemar_test():
    for b in range(0, 30):
        for c in range(0, 30):
            assert stats.sign_test(b, c) == pytest.approx(sign_test_by_hand(b, c), rel=1e-12, abs=1e-300)
    assert stats.sign_test(0, 0) == 1.0 and stats.sign_test(10, 0) == pytest.approx(2 / 2**10)
    assert stats.mcnemar_exact is stats.sign_test
    with pytest.raises(ValueError):
        stats.sign_test(-1, 2)


def test_paired_outcomes_table():
    a = {1: True, 2: True, 3: False, 4: False, 5: True}
    b = {1: True, 2: False, 3: True, 4: False, 6: True}
    t = stats.paired_outcomes(a, b)
    assert t == {"pairs": 4, "both": 1, "only_a": 1, "only_b": 1, "neither": 1, "p_value": 1.0}


def test_bootstrap_ci_is_seeded_and_covers_the_statistic():
    x = np.random.default_rng(3).normal(2.0, 0.5, 200)
    a = stats.bootstrap_ci(x, np.mean, seed=1)
    assert a == stats.bootstrap_ci(x, np.mean, seed=1)
    assert a[0] < x.mean() < a[1]
    se = x.std(ddof=1) / math.sqrt(len(x))          # normal theory: the percentile interval ≈ mean ± 1.96 se
    assert a[1] - a[0] == pytest.approx(2 * 1.96 * se, rel=0.15)
    assert stats.bootstrap_ci([1.0]) is None and stats.bootstrap_ci([2.0, 2.0, 2.0]) is None
