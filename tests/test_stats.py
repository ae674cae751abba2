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


def test_cluster_bootstrap_is_wider_than_wilson_when_trains_differ():
    # 10 trains of 16: half win every bolus, half lose every one (perfectly clustered)
    k, n = [16] * 5 + [0] * 5, [16] * 10
    lo, hi = stats.cluster_bootstrap_ci(k, n, seed=1)
    wlo, whi = stats.wilson_interval(80, 160)
    assert lo <= 0.5 <= hi
    assert hi - lo > 2 * (whi - wlo)          # 10 independent units, not 160
    assert stats.cluster_bootstrap_ci(k, n, seed=1) == (lo, hi)       # seeded
    assert stats.cluster_bootstrap_ci([3, 3], [4, 4]) == (0.75, 0.75)
    assert stats.cluster_bootstrap_ci([3], [4]) is None
    with pytest.raises(ValueError, match="successes, sizes"):
        stats.cluster_bootstrap_ci([5], [4])


def test_cluster_bootstrap_matches_a_hand_resampling():
    rng = np.random.default_rng(0)
    k = rng.integers(0, 17, size=30)
    n = np.full(30, 16)
    lo, hi = stats.cluster_bootstrap_ci(k, n, n_resamples=4000, seed=3)
    r = np.random.default_rng(7)
    idx = r.integers(0, 30, size=(4000, 30))
    boot = k[idx].sum(1) / n[idx].sum(1)
    hlo, hhi = np.quantile(boot, [0.025, 0.975])
    assert abs(lo - hlo) < 0.02 and abs(hi - hhi) < 0.02


def test_cluster_sign_test_counts_trains():
    a = {(t, j): (j < 10) for t in range(5) for j in range(16)}
    b = {(t, j): (j < (12 if t < 2 else 8)) for t in range(5) for j in range(16)}
    out = stats.cluster_sign_test(a, b)
    assert out == {"clusters": 5, "only_a": 3, "only_b": 2, "ties": 0, "p_value": stats.sign_test(3, 2)}


def test_holm_by_hand():
    assert stats.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert stats.holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])


def test_rliable_metrics_by_hand():
    x = np.array([[0.1], [0.2], [0.3], [0.4], [0.5], [0.6], [0.7], [0.8]])
    assert stats.iqm(x) == pytest.approx(np.mean([0.3, 0.4, 0.5, 0.6]))
    assert stats.optimality_gap(x) == pytest.approx(1 - 0.45)
    assert stats.optimality_gap([[1.0], [0.9]], gamma=0.95) == pytest.approx(0.025)
    assert stats.performance_profile(x, [0.0, 0.45, 0.8]).tolist() == [1.0, 0.5, 0.0]
    out = stats.rl_aggregate_metrics(x, n_resamples=500, seed=2)
    for k in ("iqm", "mean", "median", "optimality_gap"):
        lo, hi = out[k]["ci"]
        assert lo <= out[k]["value"] <= hi
    assert out["performance_profile"]["fraction"][0] == 1.0
    one = stats.rl_aggregate_metrics([[0.9]])
    assert one["runs"] == 1 and one["iqm"]["ci"] is None


def test_stratified_bootstrap_keeps_tasks_apart():
    # task 0 always 0, task 1 always 1: every resample keeps one of each per row -> mean 0.5 exactly
    x = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]])
    assert stats.stratified_bootstrap_ci(x, np.mean, seed=0) == (0.5, 0.5)
    x = np.array([[0.0, 1.0], [0.2, 0.8], [0.1, 0.9]])
    lo, hi = stats.stratified_bootstrap_ci(x, lambda s: float(np.mean(s[:, 0])), seed=0)
    assert 0.0 <= lo <= 0.1 <= hi <= 0.2 + 1e-12
