"""Laws of a sphere at a plane wall (mrinav.laws): Brenner's series against his table and its
limits, the Cox–Brenner asymptote, the parallel resistances (limits, reciprocity, positive
definiteness), the incline accelerations and the friction threshold."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrinav import laws


def test_brenner_series_against_his_table_and_limits():
    """Brenner (1961), Table 1: λ at α = 0.5, 1.0, 1.5, 2.0 (z/a = cosh α) is 9.2518, 3.0361,
    1.8375, 1.4129; far away 1 + (9/8)(a/z); near contact the Cox–Brenner asymptote; the
    truncated tail is negligible at the default number of terms."""
    for alpha, table in ((0.5, 9.2518), (1.0, 3.0361), (1.5, 1.8375), (2.0, 1.4129)):
        assert laws.brenner_normal_resistance(math.cosh(alpha) - 1.0) == pytest.approx(table, abs=6e-5)
    for z_over_a in (50.0, 200.0):
        lam = laws.brenner_normal_resistance(z_over_a - 1.0)
        assert lam - 1.0 == pytest.approx(9.0 / 8.0 / z_over_a, rel=2.0 / z_over_a)
    for gap in (1e-3, 3e-3, 1e-2):
        exact = laws.brenner_normal_resistance(gap)
        assert exact == pytest.approx(laws.brenner_normal_resistance(gap, terms=4 * laws.BRENNER_TERMS), rel=1e-12)
        assert laws.cox_brenner_normal_resistance(gap) == pytest.approx(exact, rel=5 * gap ** 2 * 10)
    gaps = np.geomspace(1e-3, 10.0, 30)
    lam = laws.brenner_normal_resistance(gaps)
    assert np.all(np.diff(lam) < 0) and np.all(lam > 1.0)


def test_parallel_resistances_limits_reciprocity_and_definiteness():
    """The parallel resistances: the Goldman–Cox–Brenner lubrication forms below the join, the
    far-field reflections above it (f_tt → 1 + (9/16)(a/z), f_rr → 1, couplings → 0), Lorentz
    reciprocity of the couplings (6 f_tr = 8 f_rt) at every gap, a positive definite
    resistance matrix, continuity across the join."""
    small = np.array([1e-4, 1e-3, 1e-2, 0.04])
    f_tt, f_rt, f_tr, f_rr = laws.gcb_parallel_resistances(small)
    lh = np.log(small)
    assert np.allclose(f_tt, -8 / 15 * lh + 0.9588, rtol=1e-14)
    assert np.allclose(f_rr, -2 / 5 * lh + 0.3817, rtol=1e-14)
    assert np.allclose(f_tr, -2 / 15 * lh + 0.2526, rtol=1e-14)
    gaps = np.geomspace(1e-5, 1e3, 400)
    f_tt, f_rt, f_tr, f_rr = laws.gcb_parallel_resistances(gaps)
    assert np.allclose(6 * f_tr, 8 * f_rt, rtol=1e-3)
    # resistance matrix [[6 f_tt, −6 f_tr], [−8 f_rt, 8 f_rr]] (force per v, per aω; torque/a …)
    assert np.all(6 * f_tt * 8 * f_rr - (6 * f_tr) * (8 * f_rt) > 0) and np.all(f_tt > 0) and np.all(f_rr > 0)
    far = gaps > 100
    z = 1.0 + gaps[far]
    assert np.allclose(f_tt[far] - 1.0, 9 / 16 / z, rtol=0.05)
    assert np.all(np.abs(f_rr[far] - 1.0) < 1e-6) and np.all(f_tr[far] < 1e-8)
    assert np.max(np.abs(np.diff(f_tt))) < 0.05 and np.max(np.abs(np.diff(f_rr))) < 0.05


def test_incline_accelerations_and_the_friction_threshold():
    """A solid sphere on an incline in vacuum rolls at (5/7) g sin θ, slides at g(sin θ − μ cos θ),
    and needs μ ≥ (2/7) tan θ to roll: the regimes switch at tan θ = (7/2) μ."""
    g, theta, a, m = 9.80665, 0.3, 0.001, 1e-5
    inertia = 0.4 * m * a * a
    along, normal = m * g * math.sin(theta), m * g * math.cos(theta)
    assert laws.rolling_acceleration(along, m, 0.0, inertia, a) == pytest.approx(5 / 7 * g * math.sin(theta), rel=1e-14)
    mu = 0.05
    assert laws.sliding_acceleration(along, normal, mu, m, 0.0) == pytest.approx(
        g * (math.sin(theta) - mu * math.cos(theta)), rel=1e-14)
    assert laws.rolling_friction_limit(m, 0.0, inertia, a) == pytest.approx(2 / 7, rel=1e-14)
