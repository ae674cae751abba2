"""Magnetic body torques: moments along the local field feel none (saturated and mutual).

A superparamagnetic sphere's moment lies along the local field B_ext + B_dip, so
m × B_local = 0. The ``saturated`` law places the moments along B_ext and therefore drops the
dipole body torque m × B_dip (mrinav.dem.magnetics, "Body torques"); before this, the
spurious torque spun touching spheres and, through the tangential spring, kept a dimer at
~19° from the field after 5 µs where mutual induction aligns it to < 0.3°.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrinav.constants import MAGNETITE
from mrinav.dem import Particles, Physics, State, compute_forces
from mrinav.dem.guard import check_step
from mrinav.dem.integrators import make_integrator

A = 200e-9


def _cluster(n=12, seed=4):
    """A compact random cluster of touching-or-close spheres (gaps 0-0.5 a)."""
    rng = np.random.default_rng(seed)
    pos = [np.zeros(3)]
    while len(pos) < n:
        base = pos[rng.integers(len(pos))]
        u = rng.normal(size=3)
        cand = base + u / np.linalg.norm(u) * A * (2.0 + 0.5 * rng.random())
        if min(np.linalg.norm(cand - q) for q in pos) >= 2.0 * A:
            pos.append(cand)
    return Particles.from_material(np.full(n, A), MAGNETITE), State.at_rest(np.array(pos))


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_magnetic_torque_on_saturated_sphere_vanishes(backend):
    p, s = _cluster()
    ph = Physics(B0=(3.0, 0.5, -0.2), magnetization="saturated", terms={"field", "dipole"})
    r = compute_forces(s, p, ph, backend=backend, per_term=True)
    f_dip, t_dip = r.per_term["dipole"]
    assert np.abs(f_dip).max() > 0                 # the dipole forces are there
    m = p.saturation_moment[0]
    b_dip_scale = 1e-7 * m / (2 * A) ** 3          # μ0 m/(4π r³) at contact [T]
    # no body torque on any sphere (round-off of m × B0 only; the old value was ~m |B_dip|)
    np.testing.assert_allclose(r.torque, 0.0, atol=1e-9 * m * b_dip_scale)
    # mutual induction at 3 T (moments along the local field) agrees: its torque per sphere
    # is the solve tolerance, far below the dropped saturated-along-B0 value m |B_dip|
    rm = compute_forces(s, p, ph.replace(magnetization="mutual"), backend=backend, per_term=True)
    assert np.abs(rm.per_term["dipole"][1]).max() > 0.1 * m * b_dip_scale   # parts nonzero
    assert np.abs(rm.torque).max() < 1e-6 * m * b_dip_scale                 # sum cancels


def _dimer_angle(magnetization, t_end):
    """Angle [deg] to B0 of a touching dimer started at 20°, uncapped tangential spring."""
    p = Particles.from_material([A, A], MAGNETITE)
    th = math.radians(20.0)
    d = 2 * A * 0.999
    s = State.at_rest(np.array([[0, 0, 0], [d * math.cos(th), d * math.sin(th), 0]]))
    ph = Physics(B0=(3.0, 0, 0), magnetization=magnetization, friction=None,
                 contact_stiffness_scale=1e-3,
                 terms={"field", "dipole", "contact_normal", "contact_tangential", "drag"})
    dt = check_step(p, ph, 1.0, "overdamped", policy="adapt")
    it = make_integrator("overdamped", "numba")
    for _ in range(int(round(t_end / dt))):
        s = it.step(s, p, ph, dt)
    r = s.positions[1] - s.positions[0]
    return math.degrees(math.atan2(math.hypot(r[1], r[2]), abs(r[0])))


def test_saturated_dimer_aligns_as_fast_as_mutual_induction():
    t_end = 3e-6
    sat = _dimer_angle("saturated", t_end)
    mut = _dimer_angle("mutual", t_end)
    assert mut < 2.0                     # mutual induction: aligned
    # saturated moments align at the same rate (before the fix: ~19° after 5 µs)
    assert sat < 2.0
    assert abs(sat - mut) < 0.5
