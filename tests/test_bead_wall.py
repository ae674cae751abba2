"""The bead-on-a-wall plant (mrinav.nav.bead_wall): settling at Brenner's speed, motion along
the wall at the Goldman–Cox–Brenner speed, rolling and sliding on an incline against the
analytic results, the friction threshold, a sliding bead that starts to roll, the compiled
kernel against its NumPy twin, convergence with the tolerance, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrinav import laws
from mrinav.config import ConfigError
from mrinav.fluids import glycerol_water
from mrinav.nav import bead_wall as bw

G = 9.80665
#: a fluid that neither drags nor buoys measurably (the vacuum limit of the incline results)
VACUUM = {"name": "vacuum-like", "viscosity": 1e-13, "density": 1e-9}
STEEL = dict(radius=0.001, density=7800.0)


def _incline(theta):
    return (G * math.sin(theta), 0.0, -G * math.cos(theta))


def test_settling_bead_moves_at_brenners_speed():
    """A glass bead (a = 0.5 mm) settling in 95 wt% glycerol–water (Re ≈ 3e-3, Stokes number
    ≈ 1e-3): with inertia, from rest at h = 4a, its speed relaxes to the buoyant weight over
    6πηa λ(h/a) (Brenner's series) and follows it to 5e-4 at every gap below 3a; overdamped
    it follows the same path (gap within 3e-3 a after 2 s) and on to the wall — Brenner's
    series down to h/a = 1e-3, the Cox–Brenner asymptote below — and comes to rest there at
    the contact gap."""
    fl = glycerol_water(0.95)
    a = 0.5e-3
    bead = dict(radius=a, density=2500.0, friction=0.3, contact_gap=1e-4)
    weight = 4 / 3 * math.pi * a ** 3 * (2500.0 - fl.density) * G

    def brenner_speed(hr):
        lam = laws.cox_brenner_normal_resistance(hr) if hr < 1e-3 else laws.brenner_normal_resistance(hr)
        return weight / (6 * math.pi * fl.viscosity * a * lam)

    inertial = bw.simulate(bead, 2.0, position=(0.0, 0.0, a * 5.0), fluid=fl, tolerance=1e-8, inertia="on")
    sel = inertial.gap_ratios < 3.0
    assert sel.sum() > 100 and inertial.gap_ratios[-1] < 1.0
    for hr, v in zip(inertial.gap_ratios[sel], inertial.velocities[sel, 2]):
        assert -v == pytest.approx(brenner_speed(hr), rel=5e-4), hr
    run = bw.simulate(bead, 6.0, position=(0.0, 0.0, a * 5.0), fluid=fl, tolerance=1e-8, inertia="off")
    k = int(np.searchsorted(run.times, 2.0))
    at_2s = np.interp(2.0, run.times[k - 1:k + 1], run.gap_ratios[k - 1:k + 1])
    assert at_2s == pytest.approx(inertial.gap_ratios[-1], abs=3e-3)
    free = (run.modes == bw.FREE) & (run.gap_ratios > 2e-4)
    assert run.gap_ratios[free].min() < 1e-3
    for hr, v in zip(run.gap_ratios[free], run.velocities[free, 2]):
        assert -v == pytest.approx(brenner_speed(hr), rel=1e-9)
    assert run.modes[-1] == bw.ROLLING and run.gap_ratios[-1] == pytest.approx(1e-4, rel=1e-9)
    assert np.all(np.abs(run.velocities[-1]) < 1e-15)
    assert run.events == 1 and run.max_reynolds < 0.01


@pytest.mark.parametrize("gap", [0.003, 0.02, 0.2, 3.0])
def test_bead_pulled_along_the_wall_moves_at_the_gcb_speed(gap):
    """A neutrally buoyant bead pulled parallel to the wall, free of torque, reaches
    ``F / (6πηa (f_tt − f_tr f_rt / f_rr))`` and spins at ``(f_rt/f_rr) v / a`` in the rolling
    sense (the resistances of mrinav.laws.gcb_parallel_resistances at its gap)."""
    fl = {"name": "oil", "viscosity": 0.5, "density": 1000.0}
    a, force = 0.5e-3, 1e-6
    run = bw.simulate(dict(radius=a, density=1000.0), 0.05, position=(0.0, 0.0, a * (1 + gap)), fluid=fl,
                      extra_force=(force, 0.0, 0.0), tolerance=1e-9, inertia="on")
    f_tt, f_rt, f_tr, f_rr = laws.gcb_parallel_resistances(gap)
    v = force / (6 * math.pi * 0.5 * a * (f_tt - f_tr * f_rt / f_rr))
    assert run.velocities[-1, 0] == pytest.approx(v, rel=1e-6)
    # the spin's error is controlled in units of the speed scale over the radius (absolute)
    assert abs(run.spins[-1, 1] - f_rt / f_rr * v / a) < 1e-6 * v / a
    assert abs(run.gap_ratios[-1] - gap) < 1e-9 and np.all(run.modes == bw.FREE)


def test_frictionless_bead_on_the_floor_slides_at_the_contact_gcb_speed():
    """On the floor with μ = 0 the bead is torque-free at the contact gap: the same speed at
    h/a = contact_gap, in the sliding mode."""
    fl = {"name": "oil", "viscosity": 0.5, "density": 1000.0}
    a, force, hc = 0.5e-3, 1e-6, 2e-3
    run = bw.simulate(dict(radius=a, density=3000.0, friction=0.0, contact_gap=hc), 0.05, position=(0, 0, a * (1 + hc)),
                      fluid=fl, extra_force=(force, 0.0, 0.0), tolerance=1e-9, inertia="on")
    f_tt, f_rt, f_tr, f_rr = laws.gcb_parallel_resistances(hc)
    v = force / (6 * math.pi * 0.5 * a * (f_tt - f_tr * f_rt / f_rr))
    assert run.modes[-1] == bw.SLIDING
    assert run.velocities[-1, 0] == pytest.approx(v, rel=1e-6)


@pytest.mark.parametrize("mu", [1.0, 0.05])
def test_overdamped_contact_motion_equals_the_inertial_steady_state(mu):
    """On the floor under a constant tangential pull, the overdamped balance (rolling with the
    friction it needs, or sliding at μN against the pull) equals the terminal state of the
    inertial motion, and the friction decides the mode alike."""
    fl = {"name": "oil", "viscosity": 0.5, "density": 1000.0}
    a, hc = 0.5e-3, 2e-3
    bead = dict(radius=a, density=3000.0, friction=mu, contact_gap=hc)
    kw = dict(position=(0, 0, a * (1 + hc)), fluid=fl, extra_force=(1e-5, 2e-6, 0.0), tolerance=1e-9)
    over = bw.simulate(bead, 0.05, inertia="off", **kw)
    inert = bw.simulate(bead, 0.05, inertia="on", **kw)
    assert over.modes[-1] == inert.modes[-1] == (bw.ROLLING if mu == 1.0 else bw.SLIDING)
    assert np.allclose(over.velocities[-1], inert.velocities[-1], rtol=1e-6, atol=1e-12)
    assert np.allclose(over.spins[-1], inert.spins[-1], rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_incline_rolls_at_five_sevenths_and_slides_below_the_friction_threshold(backend):
    """Vacuum-like fluid: with μ above (2/7) tan θ the bead rolls without slip at (5/7) g sin θ
    (v = aω throughout); below it slides at g (sin θ − μ cos θ). The regime switches at
    tan θ = (7/2) μ (±2 % on either side)."""
    theta, t_end = 0.3, 0.2
    run = bw.simulate(dict(STEEL, friction=0.5), t_end, position=(0, 0, 0.001 * 1.001), fluid=VACUUM,
                      gravity=_incline(theta), backend=backend)
    assert np.all(run.modes == bw.ROLLING)
    acc = np.diff(run.velocities[:, 0]) / np.diff(run.times)
    assert np.allclose(acc, 5 / 7 * G * math.sin(theta), rtol=1e-7)
    assert np.allclose(run.velocities[:, 0], 0.001 * run.spins[:, 1], rtol=1e-12, atol=1e-15)
    mu = 0.05
    run = bw.simulate(dict(STEEL, friction=mu), t_end, position=(0, 0, 0.001 * 1.001), fluid=VACUUM,
                      gravity=_incline(theta), backend=backend)
    assert np.all(run.modes[1:] == bw.SLIDING)
    acc = np.diff(run.velocities[:, 0]) / np.diff(run.times)
    assert np.allclose(acc, G * (math.sin(theta) - mu * math.cos(theta)), rtol=1e-7)
    mu = 0.1
    for factor, mode in ((0.98, bw.ROLLING), (1.02, bw.SLIDING)):
        th = math.atan(3.5 * mu * factor)
        run = bw.simulate(dict(STEEL, friction=mu), 0.05, position=(0, 0, 0.001 * 1.001), fluid=VACUUM,
                          gravity=_incline(th), backend=backend)
        assert run.modes[-1] == mode, (factor, run.modes)


def test_a_sliding_bead_starts_to_roll_at_five_sevenths_of_its_speed():
    """Launched sliding (v0, no spin) on a level floor, friction μg decelerates it and spins it
    up until it rolls, at t = 2 v0 / (7 μ g), with the speed (5/7) v0 — the friction impulse
    conserves m v + (I/a) ω × n̂."""
    v0, mu = 0.2, 0.2
    run = bw.simulate(dict(STEEL, friction=mu), 0.05, position=(0, 0, 0.001 * 1.001), velocity=(v0, 0, 0),
                      fluid=VACUUM, tolerance=1e-9)
    assert run.modes[1] == bw.SLIDING and run.modes[-1] == bw.ROLLING
    k = int(np.argmax(run.modes == bw.ROLLING))
    assert run.times[k] == pytest.approx(2 * v0 / (7 * mu * G), rel=1e-9)
    assert run.velocities[-1, 0] == pytest.approx(5 / 7 * v0, rel=1e-9)
    assert run.events == 1


_MAGNET = dict(kind="permanent_magnet", radius=0.003, length=0.006, magnetization=1.0e6,
               centre=(0.02, 0.0, 0.004), axis=(1.0, 0.0, 0.0))


def _magnet_run(backend, tolerance=1e-7, duration=0.4):
    """A 1 mm steel bead dropped onto the floor of a glycerol–water phantom, pulled along it by
    a cylindrical NdFeB magnet outside it (ahead of the bead, above the floor), on a slight
    incline."""
    magnet = _MAGNET
    bead = dict(radius=0.0005, density=7800.0, saturation_magnetization=1.4e6, relative_permeability=1000.0,
                friction=0.2)
    return bw.simulate(bead, duration, position=(0.0, 0.001, 0.0005 * 1.5), fluid=glycerol_water(0.8), source=magnet,
                       gravity=(0.3, 0.0, -G), tolerance=tolerance, backend=backend)


def test_kernel_equals_twin():
    """Free fall onto the floor, a short slide, rolling along it under a magnet: the compiled
    kernel and the NumPy twin pass through the same modes, locate the same events (to 1e-8 of
    the duration: the landing, at 0.06 m/s, moves by a tolerance) and end within 10 tolerances (in radii) of each other. (Their right-hand sides
    agree to round-off, 1e-12 — the gradient's finite difference — which moves the step
    sequence; each run is within its own tolerance.)"""
    tol = 1e-7
    a, b = _magnet_run("numba", tolerance=tol, duration=0.15), _magnet_run("numpy", tolerance=tol, duration=0.15)
    ka, kb = np.flatnonzero(np.diff(a.modes)), np.flatnonzero(np.diff(b.modes))
    assert np.array_equal(a.modes[ka + 1], b.modes[kb + 1]) and a.events == b.events
    assert np.allclose(a.times[ka + 1], b.times[kb + 1], rtol=0, atol=1e-8 * 0.15)
    assert a.modes[0] == bw.FREE and set(a.modes.tolist()) == {bw.FREE, bw.ROLLING, bw.SLIDING}
    assert np.max(np.abs(a.positions[-1] - b.positions[-1])) < 10 * tol * 0.0005
    assert np.max(np.abs(a.velocities[-1] - b.velocities[-1])) < 10 * tol * np.max(np.abs(a.velocities[-1]))
    # the right-hand sides themselves, in every mode, at a state off the wall
    P = bw.plant_params(bw.Bead(radius=0.0005, density=7800.0, saturation_magnetization=1.4e6,
                                relative_permeability=1000.0, friction=0.2),
                        glycerol_water(0.8), bw.Wall(), (0.3, 0.0, -G), _MAGNET)
    s = np.array([0.001, 0.001, 0.0007, 0.01, 0.002, -0.03, 3.0, 1.0, 0.5])
    for over in (False, True):
        q = P._replace(overdamped=over)
        for mode in (bw.FREE, bw.ROLLING, bw.SLIDING):
            d1, a1, d2, a2 = np.empty(9), np.empty(12), np.empty(9), np.empty(12)
            bw._rhs(s, mode, np.array([1.0, 0.0, 0.0]), q, d1, a1)
            bw.rhs_ref(s, mode, np.array([1.0, 0.0, 0.0]), q, d2, a2)
            assert np.allclose(d1, d2, rtol=1e-10, atol=1e-300) and np.allclose(a1, a2, rtol=1e-10, atol=1e-20)


def test_convergence_with_the_tolerance_and_determinism():
    """The final position converges as the tolerance tightens (each setting closer to a 1000×
    tighter reference than the looser one, all within 1e-3 radii); same inputs, same bytes."""
    ref = _magnet_run("numba", tolerance=1e-11)
    errs = []
    for tol in (1e-5, 1e-7, 1e-9):
        run = _magnet_run("numba", tolerance=tol)
        errs.append(float(np.linalg.norm(run.positions[-1] - ref.positions[-1])) / 0.0005)
    assert errs[0] > errs[1] > errs[2] and errs[0] < 1e-3, errs
    again = _magnet_run("numba", tolerance=1e-7)
    first = _magnet_run("numba", tolerance=1e-7)
    assert np.array_equal(again.positions, first.positions) and np.array_equal(again.modes, first.modes)
    # the magnet pulled it along the floor: further than the incline alone takes it
    alone = bw.simulate(dict(radius=0.0005, density=7800.0, friction=0.2), 0.4, position=(0.0, 0.001, 0.00075),
                        fluid=glycerol_water(0.8), gravity=(0.3, 0.0, -G), tolerance=1e-7)
    assert ref.positions[-1, 0] > 1.5 * alone.positions[-1, 0] > 0


def test_bad_input_is_refused_in_one_line():
    cases = [
        (dict(bead=dict(radius=-1.0, density=1000.0), duration=1.0, position=(0, 0, 1)), "radius"),
        (dict(bead=dict(STEEL, friction=-0.1), duration=1.0, position=(0, 0, 1)), "friction"),
        (dict(bead=STEEL, duration=1.0, position=(0, 0, 0.0005)), "position"),
        (dict(bead=STEEL, duration=0.0, position=(0, 0, 0.01)), "duration"),
        (dict(bead=STEEL, duration=1.0, position=(0, 0, 0.01), tolerance=1.0), "tolerance"),
        (dict(bead=STEEL, duration=1.0, position=(0, 0, 0.01), backend="gpu"), "backend"),
        (dict(bead=STEEL, duration=1.0, position=(0, 0, 0.01), wall=dict(normal=(0, 0, 0))), "normal"),
        (dict(bead=STEEL, duration=1.0, position=(0, float("nan"), 0.01)), "position"),
        (dict(bead=STEEL, duration=1.0, position=(0, 0, 0.01), gravity=(0, 0)), "gravity"),
        (dict(bead=STEEL, duration=1.0, position=(0, 0, 0.01), fluid="mercury"), "fluid"),
    ]
    for kw, word in cases:
        kw = dict(kw)
        with pytest.raises(ConfigError) as err:
            bw.simulate(kw.pop("bead"), kw.pop("duration"), **kw)
        msg = str(err.value)
        assert word in msg and "\n" not in msg, msg
    with pytest.raises(ConfigError, match="max_steps"):
        bw.simulate(STEEL, 1.0, position=(0, 0, 0.01), max_steps=3, max_step=1e-3)


def test_a_bead_that_reaches_the_magnet_is_refused_naming_the_time():
    magnet = dict(kind="permanent_magnet", shape="sphere", radius=0.001, magnetization=1.0e6,
                  centre=(0.003, 0.0, 0.0015), axis=(1.0, 0.0, 0.0))
    bead = dict(radius=0.0005, density=7800.0, saturation_magnetization=1.4e6, relative_permeability=1000.0)
    with pytest.raises(ConfigError, match=r"reaches the source's body at t = ") as err:
        bw.simulate(bead, 1.0, position=(0.0, 0.0, 0.0005 * 1.001), fluid=glycerol_water(0.8), source=magnet)
    assert "\n" not in str(err.value)
    from mrinav.nav import sources as S
    mag = S.source(magnet)
    assert mag.touches([[0.0016, 0.0, 0.0015], [0.0, 0.0, 0.0015]], 0.0005).tolist() == [True, False]
    cyl = S.PermanentMagnet(radius=0.002, length=0.004, magnetization=1e6)
    assert cyl.touches([[0.0, 0.0, 0.0024], [0.0, 0.0, 0.0026], [0.0024, 0.0, 0.0], [0.0023, 0.0, 0.0023]],
                       0.0005).tolist() == [True, False, True, True]
