"""The v1 body motion (mrinav.nav.dynamics_v1): kernel against its NumPy twin, junction
continuity, the closed-form drift, tolerance monotonicity, physical invariants, and the v1 ids."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from mrinav.config import ConfigError
from mrinav.envs.navigate import core_params
from mrinav.envs.scenarios import make_scenario
from mrinav.nav import dynamics_v1 as v1
from mrinav.nav.scanner import Cycle, gradient_pulses_ref

#: A held gradient (duty 1, no tracking phase) with the clinical scanner's limits
HELD = dict(kind="static", max_gradient="40 mT/m", axial_field=3.0, command_period="30 ms", slew_rate=200.0)


def _setup(name, tolerance=1e-4, **over):
    scn = make_scenario(name, **over)
    p = core_params(scn)
    junc = v1.junction_arrays(p.tree)
    inert, _ = v1.inertial_v1(p.bodies, p.phys.viscosity, p.cycle.repetition_time)
    phys = p.phys._replace(inertial=inert if scn.inertial is None else bool(scn.inertial))
    return p, junc, phys, v1.integrator(p.tree, tolerance)


def _starts(p, B, rng, axial=1e-3):
    nb, d = p.n_bodies, p.dim
    pos = np.zeros((B, nb, d))
    a = p.bodies.hydrodynamic_radius
    for b in range(B):
        for i in range(nb):
            pos[b, i, 0] = axial + 4 * i * a[i]
            pos[b, i, 1] = rng.uniform(-0.6, 0.6) * (p.tree.radii[0] - a[i])
    vel = np.zeros((B, nb, d))
    vel[..., 0] = p.tree.vmean[0]
    return pos, vel, np.zeros((B, nb), np.int64), np.zeros((B, nb), np.int64), np.zeros(B)


def _run(p, junc, phys, integ, state, peak, ramp, cycle=None, ref=False, step=None):
    """One cycle of the kernel (or its twin, ``ref``) from ``state``; ``step``: the step-size
    memory (copied; the new one is the result's last entry). Returns (pos, vel, seg, status,
    time, counters, step)."""
    pos, vel, seg, st, tm = (x.copy() for x in state)
    step = np.zeros(pos.shape[0]) if step is None else step.copy()
    cycle = p.cycle if cycle is None else cycle
    if ref:
        out = v1.advance_cycle_v1_ref(pos, vel, seg, st, tm, peak, ramp, cycle, p.tree, junc, p.bodies, phys, p.wtab,
                                      p.gvec, p.mdir, integ, step=step)
        return out[0], out[1], out[2], out[3], out[4], out[6], step
    cnt = np.zeros((pos.shape[0], 3), np.int64)
    imp = np.zeros((pos.shape[0], pos.shape[2]))
    v1.advance_cycle_v1(pos, vel, seg, st, tm, peak, ramp, cycle, p.tree, junc, p.bodies, phys, p.wtab, p.gvec,
                        p.mdir, integ, imp, cnt, step)
    return pos, vel, seg, st, tm, cnt, step


@pytest.mark.parametrize("name,cycles", [("phantom", 70), ("tree3d", 25), ("arteriole_bead", 12),
                                         ("phantom_swarm", 20)])
def test_kernel_equals_twin(name, cycles):
    """Cycle by cycle from the same state: the same segments and statuses, and positions equal
    to round-off where both took the same steps (a step-size decision can flip on round-off;
    then they agree within the error target)."""
    p, junc, phys, integ = _setup(name)
    rng = np.random.default_rng(3)
    state = _starts(p, 3, rng)
    rms = np.zeros((3, p.dim))
    acts = rng.uniform(-1, 1, (3, p.dim))
    same_steps = 0
    step = np.zeros(3)      # the step-size memory, carried from cycle to cycle (the kernel's)
    for c in range(cycles):
        peak, ramp, rms = gradient_pulses_ref(acts, p.scanner, rms)
        k = _run(p, junc, phys, integ, state, peak, ramp, step=step)
        r = _run(p, junc, phys, integ, state, peak, ramp, ref=True, step=step)
        assert np.all(k[6] > 0.0)
        np.testing.assert_array_equal(k[2], r[2])
        np.testing.assert_array_equal(k[3], r[3])
        dx = np.max(np.abs(k[0] - r[0])) / integ.length_scale
        if np.array_equal(k[5], r[5]):
            same_steps += 1
            # one body in 2-D: round-off. Sliding on a curved (3-D) wall the contact constraint
            # switches on the sign of a normal component near zero, and between bodies the
            # steep dipole forces and the overlap separation amplify round-off: there the two
            # agree within the error target
            strict = p.dim == 2 and p.n_bodies == 1
            assert dx < (1e-10 if strict else integ.tolerance)
            np.testing.assert_allclose(k[1], r[1], rtol=0,
                                       atol=(1e-8 if strict else 10 * integ.tolerance) * integ.speed_scale)
            np.testing.assert_allclose(k[6], r[6], rtol=1e-6 if strict else 1e-2)
        else:
            assert dx < 50 * integ.tolerance
        state, step = k[:5], k[6]
        if rng.uniform() < 0.25:
            acts = rng.uniform(-1, 1, (3, p.dim))
    assert same_steps >= 0.8 * cycles


@pytest.mark.parametrize("ref", [False, True])
def test_a_body_pressed_into_the_inlet_corner_stays_there_in_few_steps(ref):
    """tree3d: a body on the floor of the root at its inlet, the gradient pushing it upstream
    (against the flow) and gravity onto the floor. The free region is the intersection of two
    walls there: the body stays in the corner (both constraints hold, no outward velocity)
    and the cycle takes a few tens of steps, as a free body's does. Handling only the nearest
    of the two walls switched between them on round-off inside a step: the velocity error
    then fell only linearly with the step and a cycle took thousands of steps."""
    p, junc, phys, integ = _setup("tree3d")
    assert phys.inertial
    tree = p.tree
    r = int(np.flatnonzero(tree.parent < 0)[0])
    a = p.bodies.hydrodynamic_radius[0]
    d = tree.dirs[r]
    down = p.gvec - (p.gvec @ d) * d
    down /= np.linalg.norm(down)
    pos = np.zeros((2, 1, p.dim))
    pos[:, 0] = tree.starts[r] + (tree.radii[r] - a) * down
    pos[1, 0] += 0.5 * a * d                       # the second env starts off the inlet plane
    vel = np.zeros_like(pos)
    state = (pos, vel, np.full((2, 1), r, np.int64), np.zeros((2, 1), np.int64), np.zeros(2))
    acts = np.tile(-d / np.abs(d).max(), (2, 1))   # upstream at the full gradient
    rms = np.zeros((2, p.dim))
    band = v1.CONTACT_BAND * integ.tolerance * integ.length_scale
    for c in range(4):
        peak, ramp, rms = gradient_pulses_ref(acts, p.scanner, rms)
        out = _run(p, junc, phys, integ, state, peak, ramp, ref=ref)
        state = out[:5]
        steps = out[5][:, 0] + out[5][:, 1]
        assert np.all(steps < 200), steps
    x = state[0][:, 0] - tree.starts[r]
    s = x @ d
    radial = np.linalg.norm(x - s[:, None] * d[None, :], axis=1)
    np.testing.assert_allclose(s, 0.0, atol=band)                        # on the inlet plane
    np.testing.assert_allclose(radial, tree.radii[r] - a, atol=band)     # and on the floor
    assert np.all(state[3] == 0) and np.all(state[2] == r)
    v = state[1][:, 0]
    assert np.all(v @ d <= 1e-9 * integ.speed_scale)                     # no velocity into the inlet plane


def test_v1_moves_bodies_through_junctions_and_out():
    p, junc, phys, integ = _setup("phantom")
    rng = np.random.default_rng(0)
    state = _starts(p, 8, rng)
    zero = np.zeros((8, p.dim))
    for _ in range(400):
        state = _run(p, junc, phys, integ, state, zero, zero)[:5]
        if np.all(state[3] != 0):
            break
    assert np.all(state[3] == 1)
    assert set(state[2].ravel().tolist()) <= {1, 2}


def _crossing_points(p, junc, n, rng, seg_p):
    """Points on the end plane of ``seg_p`` inside the free lumen (random lateral offsets)."""
    tree = p.tree
    d = tree.dirs[seg_p]
    a = p.bodies.hydrodynamic_radius[0]
    dim = p.dim
    basis = np.linalg.svd(d[None, :])[2][1:]          # lateral unit vectors
    rad = (tree.radii[seg_p] - a) * 0.98
    if dim == 2:
        lat = rng.uniform(-rad, rad, (n, 1))
    else:
        r = rad * np.sqrt(rng.uniform(0, 1, n))
        th = rng.uniform(0, 2 * np.pi, n)
        lat = np.stack([r * np.cos(th), r * np.sin(th)], axis=1)
    return junc.ends[seg_p][None, :] + lat @ basis


@pytest.mark.parametrize("name", ["phantom", "tree3d"])
def test_junction_crossing_is_continuous(name):
    """1e4 bodies on the end plane of a bifurcating segment, each placed just before it
    (labelled the parent) and just after it (labelled the child its side gives): after a
    short propulsion-free interval both copies have moved the same distance to round-off
    (no lateral jump), and the segment changed without moving the body. The v0 hand-over
    on the same points jumps laterally (the check can fail)."""
    p, junc, phys, integ = _setup(name, tolerance=1e-6)
    rng = np.random.default_rng(11)
    n = 10_000
    seg_p = int(np.flatnonzero(p.tree.parent < 0)[0])
    x = _crossing_points(p, junc, n, rng, seg_p)
    eps = 1e-9 * p.tree.radii[seg_p]
    dvec = p.tree.dirs[seg_p]
    before, after = x - eps * dvec, x + eps * dvec
    side = (x - junc.ends[seg_p]) @ p.tree.div_n[seg_p] > p.tree.div_c[seg_p]
    child = np.where(side, p.tree.children[seg_p, 0], p.tree.children[seg_p, 1])
    cyc = Cycle(repetition_time=2e-3, duty_cycle=0.5, tracking_substeps=1, propulsion_substeps=1)
    zero = np.zeros((n, p.dim))
    outs = []
    for start, lab in ((before, np.full(n, seg_p)), (after, child)):
        st = (start[:, None, :].copy(), np.zeros((n, 1, p.dim)), lab[:, None].astype(np.int64).copy(),
              np.zeros((n, 1), np.int64), np.zeros(n))
        st[1][:, 0, :] = p.tree.vmean[seg_p] * dvec
        outs.append(_run(p, junc, phys, integ, st, zero, zero, cycle=cyc))
    disp0 = outs[0][0][:, 0] - before
    disp1 = outs[1][0][:, 0] - after
    jump = np.max(np.linalg.norm(disp0 - disp1, axis=1)) / p.tree.radii[seg_p]
    assert jump < 1e-7       # the starts differ by 2e-9 R; every difference is of that order
    np.testing.assert_array_equal(outs[0][2], outs[1][2])
    # the v0 hand-over of the same crossings: clamped into the child
    from mrinav.nav.dynamics import _clamp_ref

    a = p.bodies.hydrodynamic_radius[0]
    moved, _ = _clamp_ref(after[:, None, :], np.zeros((n, 1, p.dim)), child[:, None], a, p.tree.starts, p.tree.dirs,
                          p.tree.radii, False, np.ones((n, 1), bool))
    assert np.max(np.linalg.norm(moved[:, 0] - after, axis=1)) / p.tree.radii[seg_p] > 0.02


def test_constant_force_drift_is_exact():
    """Overdamped drift under a constant force in steady Poiseuille flow: the radial motion
    is linear and the axial one the integral of the profile (a cubic) — closed form; the
    third-order scheme reproduces it to round-off at a loose tolerance, in few steps."""
    p, junc, phys, integ = _setup("phantom", tolerance=1e-2, inertial=False)
    phys = phys._replace(finite_re=False, wall=False)    # a drag independent of the speed: C⁻¹F constant
    g = np.array([0.0, -3.0])                         # a lateral constant body force (scaled gravity)
    p = p._replace(gvec=g)
    x0 = np.array([2e-3, 0.3e-3])
    n = 1
    st = (x0[None, None, :].copy(), np.zeros((n, 1, 2)), np.zeros((n, 1), np.int64), np.zeros((n, 1), np.int64),
          np.zeros(n))
    zero = np.zeros((n, 2))
    out = _run(p, junc, phys, integ, st, zero, zero)
    # closed form
    a = p.bodies.hydrodynamic_radius[0]
    R, vm = p.tree.radii[0], p.tree.vmean[0]
    from mrinav import laws

    lam = a / R
    w_lat = p.bodies.buoyant_mass[0] * g[1] / p.bodies.drag_across_field[0] / laws.stokes_drag(1.0, a, phys.viscosity)
    T = p.cycle.repetition_time
    y0 = x0[1]
    # ∫0^T 2 vm (1 − (y0 + w t)²/R²) dt + Faxén
    integral = 2 * vm * (T - (y0 * y0 * T + y0 * w_lat * T * T + w_lat * w_lat * T**3 / 3) / R**2)
    integral += laws.faxen_correction_pipe(vm, lam) * T
    exact = np.array([x0[0] + integral, y0 + w_lat * T])
    assert abs(exact[1] - y0) > 0.05 * R             # a real lateral drift
    np.testing.assert_allclose(out[0][0, 0], exact, rtol=0, atol=1e-11 * R)
    assert out[5][0, 0] <= 12                         # steps: the travel limit, not the tolerance


def _relaxation_exact(x0, w0, lam, u, knots, forces):
    """Closed form of ``ẋ = v``, ``v̇ = λ(u − v) + f(t)`` with ``f`` linear between ``knots``
    (values ``forces`` there) and ``u`` constant: ``w = v − u`` relaxes to the force's
    terminal speed (exact exponentials on each linear piece). Returns (x, v) at the last knot."""
    x, w = x0, w0
    for k in range(len(knots) - 1):
        s = knots[k + 1] - knots[k]
        fa, f1 = forces[k], (forces[k + 1] - forces[k]) / s
        e = -math.expm1(-lam * s)                       # 1 − e^{−λs}
        x += u * s + w0_int(w, fa, f1, lam, s, e)
        w = w * (1.0 - e) + fa * e / lam + f1 * (s / lam - e / lam**2)
    return x, w + u


def w0_int(w, fa, f1, lam, s, e):
    """∫0^s w dt of one linear piece (see :func:`_relaxation_exact`)."""
    return w * e / lam + fa * (s - e / lam) / lam + f1 * (s * s / (2 * lam) - (s - e / lam) / lam**2)


def _axial_relaxation(ref, **over):
    """The phantom's body on the pipe's axis from rest under one axial trapezoid (0.03 T/m,
    ramp 3 ms), speed-independent drag, no wall, no gravity: the v1 run (kernel or twin) and
    the closed form at the cycle's end (tolerance 1e-2; ``over``: e.g. a static source)."""
    p, junc, phys, integ = _setup("phantom", tolerance=1e-2, **over)
    phys = phys._replace(finite_re=False, wall=False)
    p = p._replace(gvec=np.zeros(2))
    from mrinav import laws

    a, R, vm = p.bodies.hydrodynamic_radius[0], p.tree.radii[0], p.tree.vmean[0]
    u = 2 * vm + laws.faxen_correction_pipe(vm, a / R)
    lam = laws.stokes_drag(1.0, a, phys.viscosity) * p.bodies.drag_across_field[0] / p.bodies.effective_mass[0]
    tr, duty = p.cycle.repetition_time, p.cycle.duty_cycle
    tt, tp = (1 - duty) * tr, duty * tr
    peak, ramp = np.array([[0.03, 0.0]]), np.array([[3e-3, 0.0]])
    fm = p.bodies.moment[0] * peak[0, 0] / p.bodies.effective_mass[0]
    knots = [0.0, tt, tt + ramp[0, 0], tt + tp - ramp[0, 0], tr]
    forces = [0.0, 0.0, fm, fm, 0.0]
    if tt == 0.0:           # no tracking phase: the trapezoid starts the cycle
        knots, forces = knots[1:], forces[1:]
    x0 = 3e-3
    st = (np.array([[[x0, 0.0]]]), np.zeros((1, 1, 2)), np.zeros((1, 1), np.int64), np.zeros((1, 1), np.int64),
          np.zeros(1))
    out = _run(p, junc, phys, integ, st, peak, ramp, ref=ref)
    xe, ve = _relaxation_exact(x0, -u, lam, u, knots, forces)
    return dict(out=out, xe=xe, ve=ve, x0=x0, u=u, lam=lam, R=R, vm=vm, tr=tr, tt=tt, duty=duty, phys=phys,
                mdir=p.mdir)


@pytest.mark.parametrize("ref", [False, True])
def test_inertial_relaxation_is_exact(ref):
    """Inertial motion on the axis of a straight pipe (constant flow speed, a drag that does
    not depend on the speed) under a ramped axial force, from rest: the velocity relaxes to
    the flow plus the force's terminal speed, a closed form (exponentials on each linear
    piece of the trapezoid). The exponential stages, with the trapezoid's knots as hinges
    inside the steps, reproduce it to round-off at a loose tolerance in fewer steps than the
    cycle has pieces (the steps span the knots)."""
    c = _axial_relaxation(ref)
    assert c["phys"].inertial
    assert abs(c["mdir"][0]) < 1e-12                      # the force along x is across B0
    out, R, vm = c["out"], c["R"], c["vm"]
    assert c["lam"] * c["tt"] > 3 and abs(c["xe"] - c["x0"] - c["u"] * c["tr"]) > 0.01 * R   # a real relaxation and force
    np.testing.assert_allclose(out[0][0, 0], [c["xe"], 0.0], rtol=0, atol=1e-12 * R)
    np.testing.assert_allclose(out[1][0, 0], [c["ve"], 0.0], rtol=0, atol=1e-12 * vm)
    assert out[5][0, 0] <= 3 and out[5][0, 1] == 0          # 4 pieces; no rejected step


@pytest.mark.parametrize("ref", [False, True])
def test_inertial_relaxation_is_exact_at_duty_1(ref):
    """As :func:`test_inertial_relaxation_is_exact` under a held gradient (duty 1: the
    trapezoid fills the cycle, no tracking phase): the closed form to round-off, in fewer
    steps than the cycle has pieces."""
    c = _axial_relaxation(ref, source=HELD)
    assert c["phys"].inertial and c["duty"] == 1.0
    out, R, vm = c["out"], c["R"], c["vm"]
    assert c["lam"] * c["tr"] > 3 and abs(c["xe"] - c["x0"] - c["u"] * c["tr"]) > 0.01 * R   # a real relaxation and force
    np.testing.assert_allclose(out[0][0, 0], [c["xe"], 0.0], rtol=0, atol=1e-12 * R)
    np.testing.assert_allclose(out[1][0, 0], [c["ve"], 0.0], rtol=0, atol=1e-12 * vm)
    assert out[5][0, 0] <= 2 and out[5][0, 1] == 0          # 3 pieces; no rejected step


def test_kernel_equals_twin_with_a_jump_in_the_gradient():
    """A ramp longer than half the propulsion phase makes the gradient jump (at the ramp's
    end): the cycle is then split at the knots (no hinge); kernel and twin agree there and
    on a regular pulse in the same batch (hinges)."""
    p, junc, phys, integ = _setup("phantom")
    rng = np.random.default_rng(9)
    state = _starts(p, 2, rng)
    tp = p.cycle.repetition_time * p.cycle.duty_cycle
    peak = np.array([[0.02, -0.03], [0.02, -0.03]])
    ramp = np.array([[0.6 * tp, 0.2 * tp], [0.2 * tp, 0.1 * tp]])      # env 0 jumps, env 1 is regular
    k = _run(p, junc, phys, integ, state, peak, ramp)
    r = _run(p, junc, phys, integ, state, peak, ramp, ref=True)
    np.testing.assert_array_equal(k[5], r[5])
    np.testing.assert_allclose(k[0], r[0], rtol=0, atol=1e-10 * integ.length_scale)
    np.testing.assert_array_equal(k[2], r[2])


@pytest.mark.parametrize("name,inertial", [("phantom", None), ("phantom", False), ("tree3d", None)])
def test_kernel_equals_twin_at_duty_1(name, inertial):
    """Duty 1 (a held gradient, an empty tracking phase): the cycle's first step is proposed
    from the propulsion phase. Kernel and twin agree cycle by cycle on a batch of a regular
    pulse, no pulse and a pulse whose gradient jumps (split at its knots), each cycle in a
    bounded number of steps (at a zero first step the cycle would never end)."""
    over = {} if inertial is None else dict(inertial=inertial)
    p, junc, phys, integ = _setup(name, source=HELD, **over)
    assert p.cycle.duty_cycle == 1.0 and (1.0 - p.cycle.duty_cycle) * p.cycle.repetition_time == 0.0
    assert phys.inertial == (inertial is None)
    rng = np.random.default_rng(11)
    B, tp = 3, p.cycle.repetition_time
    state = _starts(p, B, rng)
    rms = np.zeros((B, p.dim))
    same_steps, moved = 0, 0.0
    for c in range(10):
        peak, ramp, rms = gradient_pulses_ref(rng.uniform(-1, 1, (B, p.dim)), p.scanner, rms)
        peak[1], ramp[1] = 0.0, 0.0                          # no pulse: one piece
        ramp[2] = np.where(peak[2] != 0.0, [0.6 * tp] + [0.2 * tp] * (p.dim - 1), 0.0)   # the gradient jumps
        k = _run(p, junc, phys, integ, state, peak, ramp)
        r = _run(p, junc, phys, integ, state, peak, ramp, ref=True)
        np.testing.assert_array_equal(k[2], r[2])
        np.testing.assert_array_equal(k[3], r[3])
        assert np.all(k[5][:, 0] >= 1) and np.all(k[5][:, 0] + k[5][:, 1] < 200)
        np.testing.assert_allclose(k[4], state[4] + tp, rtol=1e-15)
        dx = np.max(np.abs(k[0] - r[0])) / integ.length_scale
        if np.array_equal(k[5], r[5]):
            same_steps += 1
            assert dx < (1e-10 if p.dim == 2 else integ.tolerance)
        else:
            assert dx < 50 * integ.tolerance
        moved = max(moved, float(np.max(np.abs(k[0] - state[0]))))
        state = k[:5]
    assert same_steps >= 8 and moved > 0.0


def test_ramped_force_converges_with_tolerance():
    """Tolerance monotonicity: over cycles with ramps, pulsatility, a junction and wall
    contact, the distance to a reference 1000× tighter shrinks with the tolerance and stays
    within the looser tolerance's bound (steps × tolerance)."""
    p, junc, phys, integ = _setup("bifurcation_heat")
    rng = np.random.default_rng(5)
    acts = rng.uniform(-1, 1, (40, 4, p.dim))
    state0 = _starts(p, 4, rng)

    def trajectory(tol):
        it = v1.integrator(p.tree, tol)
        state, rms, steps = state0, np.zeros((4, p.dim)), 0
        for c in range(40):
            peak, ramp, rms = gradient_pulses_ref(acts[c], p.scanner, rms)
            out = _run(p, junc, phys, it, state, peak, ramp)
            state, steps = out[:5], steps + out[5][:, 0]
        return state, steps

    ref, _ = trajectory(1e-9)
    prev = None
    for tol in (1e-3, 1e-4, 1e-5, 1e-6):
        st, steps = trajectory(tol)
        err = np.linalg.norm(st[0] - ref[0], axis=-1).max(axis=1) / integ.length_scale
        bound = steps * tol
        assert np.all(err <= bound), (tol, err, bound)
        if prev is not None:
            moved = np.linalg.norm(st[0] - prev[0][0], axis=-1).max(axis=1) / integ.length_scale
            assert np.all(moved <= prev[1])
        prev = (st, bound)


def test_mirror_symmetry_of_a_symmetric_y():
    """A symmetric 2-D Y without gravity: a body started at +y and its mirror at −y, with
    mirrored commands, follow mirrored paths into mirrored children."""
    p, junc, phys, integ = _setup("phantom")
    p = p._replace(gvec=np.zeros(2))
    rng = np.random.default_rng(8)
    state = _starts(p, 1, rng)
    mir = (state[0] * np.array([1.0, -1.0]), state[1] * np.array([1.0, -1.0])) + tuple(x.copy() for x in state[2:])
    rms = np.zeros((1, 2))
    rms_m = np.zeros((1, 2))
    for c in range(90):
        a = rng.uniform(-1, 1, (1, 2))
        peak, ramp, rms = gradient_pulses_ref(a, p.scanner, rms)
        pm, rm, rms_m = gradient_pulses_ref(a * np.array([1.0, -1.0]), p.scanner, rms_m)
        state = _run(p, junc, phys, integ, state, peak, ramp)[:5]
        mir = _run(p, junc, phys, integ, mir, pm, rm)[:5]
        np.testing.assert_allclose(mir[0] * np.array([1.0, -1.0]), state[0], rtol=0, atol=1e-9 * integ.length_scale)
        if state[2][0, 0] != 0:
            assert {int(state[2][0, 0]), int(mir[2][0, 0])} == {1, 2}


def test_field_is_label_independent_near_a_junction():
    """The blended flow near a junction is the same whichever of the parent and the children
    the body is labelled in (the field is a function of position)."""
    p, junc, phys, integ = _setup("tree3d")
    rng = np.random.default_rng(2)
    tree = p.tree
    for seg_p in range(tree.lens.shape[0]):
        if tree.children[seg_p, 0] < 0:
            continue
        pts = _crossing_points(p, junc, 200, rng, seg_p) + rng.uniform(-0.5, 0.5, (200, 1)) * tree.radii[seg_p] \
            * tree.dirs[seg_p]
        model = v1._Ref(tree, junc, p.bodies, phys, p.wtab, p.gvec, p.mdir, integ)
        for x in pts:
            u_p, w_p = model.field(x, seg_p)
            for c in tree.children[seg_p]:
                u_c, w_c = model.field(x, int(c))
                np.testing.assert_allclose(u_c, u_p, rtol=1e-13, atol=1e-15)
                assert [j for j, _ in w_c] == [j for j, _ in w_p]


def test_v1_ids_and_tolerance():
    import gymnasium as gym

    import mrinav  # noqa: F401
    from mrinav._registration import NO_V0, TASK_STEPS, task_id, task_ids

    assert "mrinav/Navigate-v1" in gym.registry
    assert task_ids(1) and all(t in gym.registry for t in task_ids(1))
    assert len(task_ids(0)) == len(TASK_STEPS) - len(NO_V0)
    assert all(task_id(n, 0) not in gym.registry and task_id(n, 1) in gym.registry for n in NO_V0)
    env = gym.make(task_id("phantom", 1), tolerance=1e-3)
    assert env.unwrapped.core.motion is not None and env.unwrapped.core.motion.integ.tolerance == 1e-3
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert np.all(np.isfinite(obs))
    with pytest.raises(ConfigError, match="tolerance"):
        gym.make("mrinav/Navigate-v1", tolerance=1.0)
    with pytest.raises(ConfigError, match="tolerance"):
        make_scenario("phantom", tolerance=1e-3)        # v0 physics has no tolerance
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        gym.make(task_id("phantom", 0))
    assert any(issubclass(w.category, DeprecationWarning) and "Navigate-phantom-v1" in str(w.message) for w in rec)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        gym.make(task_id("phantom", 1))
    assert not any(issubclass(w.category, DeprecationWarning) for w in rec)


def test_v1_core_step_equals_reference():
    """The whole v1 step (scanner, measurement, motion, filter, reward, observation) against
    the NumPy reference of the step."""
    import gymnasium as gym

    import mrinav  # noqa: F401
    from mrinav.envs._core import navigate_step_ref

    env = gym.make("mrinav/Navigate-tree_lookahead-v1")
    env.reset(seed=4)
    core = env.unwrapped.core
    rng = np.random.default_rng(4)
    for _ in range(12):
        a = rng.uniform(-1, 1, (1, core.p.dim))
        ref = navigate_step_ref(core, a)
        core.step(a)
        np.testing.assert_allclose(core.pos, ref["pos"], rtol=0, atol=1e-10 * core.motion.integ.length_scale)
        np.testing.assert_array_equal(core.seg, ref["seg"])
        np.testing.assert_allclose(core.parts, ref["parts"], rtol=1e-9, atol=1e-12)


def test_step_memory_is_state_reset_and_restored():
    """The v1 step-size memory is part of an environment's state: 0 after reset, set by a
    step; an episode replayed after a reset with the same seed, and one continued from a
    restored state, repeat the same observations bit for bit (the memory changes the step
    sizes, so a memory not reset or not restored would change them)."""
    import gymnasium as gym

    import mrinav  # noqa: F401

    env = gym.make("mrinav/Navigate-tree_lookahead-v1")
    core = env.unwrapped.core
    acts = np.random.default_rng(5).uniform(-1, 1, (8,) + env.action_space.shape).astype(np.float32)

    def episode(first=0):
        return [env.step(a)[0].copy() for a in acts[first:]]

    env.reset(seed=11)
    assert core.h_step[0] == 0.0
    first = episode()
    assert core.h_step[0] > 0.0
    env.reset(seed=11)
    assert core.h_step[0] == 0.0
    for a, b in zip(first, episode()):
        np.testing.assert_array_equal(a, b)
    env.reset(seed=11)
    for a in acts[:3]:
        env.step(a)
    saved = env.unwrapped.get_state()
    assert saved["core"]["h_step"][0] > 0.0
    env.unwrapped.core.h_step[...] = 0.0        # a memory not restored would change the steps below
    env.unwrapped.set_state(saved)
    for a, b in zip(first[3:], episode(3)):
        np.testing.assert_array_equal(a, b)


def test_vector_env_step_memory_per_env():
    """The vector env keeps one step-size memory per environment, cleared for the
    environments that reset."""
    import gymnasium as gym

    import mrinav  # noqa: F401

    env = gym.make_vec("mrinav/Navigate-tree_lookahead-v1", num_envs=3, vectorization_mode="vector_entry_point")
    env.reset(seed=2)
    core = env.unwrapped.core if hasattr(env.unwrapped, "core") else env.core
    assert core.h_step.shape == (3,) and np.all(core.h_step == 0.0)
    acts = np.random.default_rng(1).uniform(-1, 1, (3,) + env.single_action_space.shape)
    env.step(acts)
    assert np.all(core.h_step > 0.0)
    mask = np.array([True, False, True])
    before = core.h_step.copy()
    core.reset(mask)
    assert np.all(core.h_step[mask] == 0.0) and core.h_step[1] == before[1]
