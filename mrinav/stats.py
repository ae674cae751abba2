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
- :func:`cluster_bootstrap_ci`, :func:`cluster_sign_test`: the same for outcomes that come in
  clusters (the boluses of a train): whole clusters resampled, clusters compared.
- :func:`holm`: Holm's adjustment of a family of p-values.
- :func:`rl_aggregate_metrics` (:func:`iqm`, :func:`optimality_gap`,
  :func:`performance_profile`, :func:`stratified_bootstrap_ci`): the aggregate metrics of
  Agarwal et al. (NeurIPS 2021) over training seeds, as their library ``rliable`` computes
  them, written on NumPy/SciPy here (rliable 1.2 does not import with this environment's
  ``arch``/``pandas``).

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




# ---------------------------------------------------------------------------------------
# Clustered outcomes (bolus trains) and multiple comparisons
# ---------------------------------------------------------------------------------------


def cluster_bootstrap_ci(successes, sizes, confidence: float = 0.95, n_resamples: int = 2000,
                         seed: int = 0) -> tuple[float, float] | None:
    """Percentile cluster-bootstrap interval ``(low, high)`` of a pooled success rate
    ``Σ successes / Σ sizes`` whose outcomes come in clusters (the boluses of one train).

    ``successes[i]`` of ``sizes[i]`` outcomes succeeded in cluster ``i``; whole clusters are
    resampled with replacement (Davison & Hinkley, *Bootstrap Methods and their Application*,
    1997, §3.8), so outcomes that are correlated within a cluster are not counted as
    independent (the Wilson interval over outcomes does count them so). ``scipy.stats.bootstrap``
    with the two arrays paired, ``n_resamples`` resamples from ``numpy.random.default_rng(seed)``.
    None below two clusters; ``(p, p)`` when every cluster has the same rate ``p`` (nothing to
    resample). Dimensionless.
    """
    k = np.asarray(list(successes), dtype=float)
    n = np.asarray(list(sizes), dtype=float)
    if k.shape != n.shape or k.ndim != 1:
        raise ValueError(f"successes, sizes: allowed two sequences of the same length ({k.shape} vs {n.shape})")
    if np.any(n <= 0) or np.any(k < 0) or np.any(k > n):
        raise ValueError("successes, sizes: allowed 0 ≤ successes[i] ≤ sizes[i], sizes[i] ≥ 1")
    if k.size < 2:
        return None
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence = {confidence!r}: allowed (0, 1)")
    rate = k / n
    if np.all(rate == rate[0]):
        return float(rate[0]), float(rate[0])
    from scipy.stats import bootstrap

    def ratio(a, b, axis=-1):
        return np.sum(a, axis=axis) / np.sum(b, axis=axis)

    res = bootstrap((k, n), ratio, paired=True, vectorized=True, confidence_level=confidence,
                    n_resamples=int(n_resamples), method="percentile", rng=np.random.default_rng(int(seed)))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def cluster_sign_test(a: Mapping, b: Mapping) -> dict:
    """Paired comparison of two controllers clustered by train: ``a`` and ``b`` map
    ``(cluster, item)`` keys to success. Per cluster present in both, the successes over the
    items both have are counted; ``only_a``: clusters where A has more, ``only_b``: where B
    has more, ``ties``: equal; ``p_value``: :func:`sign_test` of ``only_a`` against ``only_b``."""
    common = set(a) & set(b)
    ka: dict = {}
    kb: dict = {}
    for q in common:
        ka[q[0]] = ka.get(q[0], 0) + int(bool(a[q]))
        kb[q[0]] = kb.get(q[0], 0) + int(bool(b[q]))
    only_a = sum(1 for c in ka if ka[c] > kb[c])
    only_b = sum(1 for c in ka if kb[c] > ka[c])
    return {"clusters": len(ka), "only_a": only_a, "only_b": only_b, "ties": len(ka) - only_a - only_b,
            "p_value": sign_test(only_a, only_b)}


def holm(p_values) -> list[float]:
    """Holm's step-down adjustment of a family of p-values (Holm, Scand. J. Stat. 6, 65,
    1979): controls the family-wise error rate of the comparisons; same order as given."""
    p = np.asarray(list(p_values), dtype=float)
    m = p.size
    order = np.argsort(p, kind="stable")
    adj = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adj[i] = running
    return adj.tolist()


# ---------------------------------------------------------------------------------------
# Aggregate metrics over training seeds (Agarwal et al., NeurIPS 2021, "Deep RL at the edge
# of the statistical precipice"; the metrics of their library rliable)
# ---------------------------------------------------------------------------------------


def iqm(scores) -> float:
    """Interquartile mean of all scores (runs × tasks pooled): the mean of the middle 50 %
    (``scipy.stats.trim_mean(x, 0.25)``), as rliable's ``aggregate_iqm``."""
    from scipy.stats import trim_mean

    return float(trim_mean(np.asarray(scores, dtype=float).ravel(), 0.25))


def optimality_gap(scores, gamma: float = 1.0) -> float:
    """Mean shortfall of the scores below ``gamma`` (``mean(max(gamma − x, 0))``), as rliable's
    ``aggregate_optimality_gap``; with success rates and ``gamma = 1``: the mean failure rate."""
    return float(np.mean(np.maximum(float(gamma) - np.asarray(scores, dtype=float), 0.0)))


def performance_profile(scores, taus) -> np.ndarray:
    """Run-score distribution: for each threshold ``tau``, the fraction of (run, task) scores
    above it (rliable's ``create_performance_profile``, score distributions over runs)."""
    x = np.asarray(scores, dtype=float).ravel()
    return np.array([float(np.mean(x > t)) for t in np.asarray(taus, dtype=float)])


def stratified_bootstrap_ci(scores, statistic: Callable, confidence: float = 0.95, n_resamples: int = 2000,
                            seed: int = 0) -> tuple[float, float] | None:
    """Stratified percentile bootstrap interval of ``statistic(scores)`` for a score matrix
    ``[runs, tasks]``: each resample draws the runs of every task with replacement,
    independently per task (rliable's ``StratifiedBootstrap``). None below two runs."""
    x = np.asarray(scores, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"scores: allowed a [runs, tasks] matrix, got shape {x.shape}")
    runs, tasks = x.shape
    if runs < 2:
        return None
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence = {confidence!r}: allowed (0, 1)")
    rng = np.random.default_rng(int(seed))
    cols = np.arange(tasks)[None, :]
    stats = np.empty(int(n_resamples))
    for r in range(int(n_resamples)):
        idx = rng.integers(0, runs, size=(runs, tasks))
        stats[r] = statistic(x[idx, cols])
    a = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(stats, [a, 1.0 - a])
    return float(lo), float(hi)


#: Thresholds of :func:`rl_aggregate_metrics`' performance profile (success rate).
PROFILE_TAUS = tuple(round(0.05 * i, 2) for i in range(21))


def rl_aggregate_metrics(scores, gamma: float = 1.0, confidence: float = 0.95, n_resamples: int = 2000,
                         seed: int = 0) -> dict:
    """rliable's aggregate metrics of a score matrix ``[runs, tasks]`` (runs: training seeds
    of one policy recipe; scores: success rates over the evaluation seeds): ``iqm``,
    ``mean``, ``median`` and ``optimality_gap`` (``gamma``) each as ``{"value", "ci"}`` with a
    stratified bootstrap interval (:func:`stratified_bootstrap_ci`; None below two runs), and
    ``performance_profile`` ``{"tau", "fraction", "ci"}`` on :data:`PROFILE_TAUS`."""
    x = np.asarray(scores, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    fns = {"iqm": iqm, "mean": lambda s: float(np.mean(s)), "median": lambda s: float(np.median(s)),
           "optimality_gap": lambda s: optimality_gap(s, gamma)}
    out: dict = {"runs": int(x.shape[0]), "tasks": int(x.shape[1]), "confidence": confidence,
                 "n_resamples": int(n_resamples), "seed": int(seed)}
    for name, f in fns.items():
        out[name] = {"value": f(x), "ci": stratified_bootstrap_ci(x, f, confidence, n_resamples, seed)}
    taus = np.asarray(PROFILE_TAUS)
    prof_ci = [stratified_bootstrap_ci(x, lambda s, t=t: float(np.mean(s > t)), confidence, n_resamples, seed)
               for t in taus]
    out["performance_profile"] = {"tau": taus.tolist(), "fraction": performance_profile(x, taus).tolist(),
                                  "ci": prof_ci}
    return out


__all__ = ["Z95", "wilson_interval", "sign_test", "mcnemar_exact", "paired_outcomes", "bootstrap_ci",
           "cluster_bootstrap_ci", "cluster_sign_test", "holm", "iqm", "optimality_gap", "performance_profile",
           "stratified_bootstrap_ci", "PROFILE_TAUS", "rl_aggregate_metrics"]
