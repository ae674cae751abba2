"""Statistics of paired benchmark results, on :mod:`scipy.stats`.

- :func:`wilson_interval`: the Wilson score interval of a success rate
  (``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")``; Wilson, J. Am. Stat.
  Assoc. 22, 209, 1927).
- :func:`sign_test`: the exact two-sided sign test on the discordant pairs of a paired
  comparison of two success/failure outcomes — the exact McNemar test (McNemar,
  Psychometrika 12, 153, 1947), ``scipy.stats.binomtest(b, b + c, 0.5)``.
- :func:`paired_outcomes`: the 2 × 2 table of two controllers' outcomes on the same seeds.
- :func:`bootstrap_ci`: a seeded percentile bootstrap interval of a statistic
  (``scipy.stats.bootstrap``; Efron & Tibshirani, *An Introduction to the Bootstrap*, 1993).

Everything here is a pure function of its arguments (the bootstrap takes its seed), so the
benchmark's numbers do not depend on the order in which cells are computed.
"""

from __future__ import annotations

import math
from typing import Callable, Mapping

import numpy as np

#: z of the two-sided 95 % normal quantile (``scipy.special.ndtri(0.975)``).
Z95 = 1.959963984540054


def _confidence_of(z: float) -> float:
    """Two-sided confidence level of the normal quantile ``z`` (``2 Φ(z) − 1``)."""
    return math.erf(float(z) / math.sqrt(2.0))


def wilson_interval(successes: int, n: int, z: float = Z95, *, confidence: float | None = None) -> tuple[float, float]:
    """Wilson score interval ``(low, high)`` of a binomial proportion ``successes / n``.

    ``confidence`` (default 0.95) or, equivalently, ``z`` (the two-sided normal quantile,
    default :data:`Z95`; ``z = 1.96`` is a confidence of 0.950004). ``n = 0`` gives (0, 1).
    Computed by ``scipy.stats.binomtest(successes, n).proportion_ci(confidence,
    method="wilson")``; it agrees with the textbook formula
    ``(p + z²/2n ± z √(p(1 − p)/n + z²/4n²)) / (1 + z²/n)`` to round-off (tests/test_stats.py).
    """
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= successes <= n:
        raise ValueError(f"successes = {successes}: allowed [0, {n}]")
    from scipy.stats import binomtest

    level = (0.95 if z == Z95 else _confidence_of(z)) if confidence is None else float(confidence)
    if not 0.0 < level < 1.0:
        raise ValueError(f"confidence = {level!r}: allowed (0, 1)")
    ci = binomtest(int(successes), int(n)).proportion_ci(confidence_level=level, method="wilson")
    return max(0.0, float(ci.low)), min(1.0, float(ci.high))


def sign_test(only_a: int, only_b: int) -> float:
    """Exact two-sided p-value of the sign test on ``only_a + only_b`` discordant pairs.

    ``only_a``: pairs (the same seed) that A won and B lost; ``only_b``: the reverse. Under
    the null hypothesis (both equally good) each discordant pair is a fair coin, so the
    p-value is ``binomtest(only_a, only_a + only_b, 0.5)`` two-sided — the exact McNemar
    test. No discordant pair gives 1.
    """
    b, c = int(only_a), int(only_b)
    if b < 0 or c < 0:
        raise ValueError(f"discordant pairs ({b}, {c}): allowed counts ≥ 0")
    if b + c == 0:
        return 1.0
    from scipy.stats import binomtest

    return float(min(1.0, binomtest(b, b + c, 0.5, alternative="two-sided").pvalue))


#: Exact McNemar test (the same test as :func:`sign_test`).
mcnemar_exact = sign_test


def paired_outcomes(a: Mapping, b: Mapping) -> dict:
    """The 2 × 2 table of two paired outcome maps ``{pair key: success}`` (the same keys,
    e.g. ``(scenario, seed, bolus)``): ``{"pairs", "both", "only_a", "only_b", "neither",
    "p_value"}`` over the keys both have (``p_value``: :func:`sign_test`)."""
    common = sorted(set(a) & set(b), key=repr)
    both = sum(1 for q in common if a[q] and b[q])
    only_a = sum(1 for q in common if a[q] and not b[q])
    only_b = sum(1 for q in common if b[q] and not a[q])
    return {"pairs": len(common), "both": both, "only_a": only_a, "only_b": only_b,
            "neither": len(common) - both - only_a - only_b, "p_value": sign_test(only_a, only_b)}


def bootstrap_ci(values, statistic: Callable = np.median, confidence: float = 0.95, n_resamples: int = 2000,
                 seed: int = 0) -> tuple[float, float] | None:
    """Percentile bootstrap interval ``(low, high)`` of ``statistic`` over ``values``
    (``scipy.stats.bootstrap``, ``n_resamples`` resamples from ``numpy.random.default_rng(seed)``).

    None for fewer than two values or values that are all equal (no spread to resample).
    The unit is that of ``values``.
    """
    x = np.asarray(list(values), dtype=float)
    if x.size < 2 or np.all(x == x[0]):
        return None
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence = {confidence!r}: allowed (0, 1)")
    from scipy.stats import bootstrap

    res = bootstrap((x,), statistic, confidence_level=confidence, n_resamples=int(n_resamples), method="percentile",
                    rng=np.random.default_rng(int(seed)))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


__all__ = ["Z95", "wilson_interval", "sign_test", "mcnemar_exact", "paired_outcomes", "bootstrap_ci"]
