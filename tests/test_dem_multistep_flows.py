"""The compiled loop's flows (mrinav.dem.multistep): linear (shear, extension) and pulsatile
flows against the twin, a loop of the Python integrators, and the laws' analytic limits."""

import math

import numpy as np
import pytest

from mrinav import laws
from mrinav.dem import State
from mrinav.dem.integrators import make_integrator
from mrinav.dem.model import Flow
from mrinav.dem.multistep import OK, MultiStep, unsupported
from mrinav.dem.simulate import prepare


def _pair(method, ph, pr, dt, steps, seed=5):
    a = pr.particles.radius[0]
    st0 = State.at_rest(np.array([[0.0, 0.0, 0.0], [2.02 * a, 0.4 * a, 0.0], [-3 * a, 2 * a, 0.0]]))
    it, rng, ref = make_integrator(method), np.random.default_rng(seed), st0
    for _ in range(steps):
        ref = it.step(ref, pr.particles, ph, dt, rng)
    ms = MultiStep(method, pr.particles, ph)
    if ms.brownian:
        ms.draw_noise(np.random.default_rng(seed), steps)
    new, status, _, taken = ms.advance(st0, steps, dt)
    assert status == OK and taken == steps
    return st0, ref, new


FLOWS = [
    Flow(kind="shear", mean_speed=2e-3, rate=4e4),
    Flow(kind="extension", mean_speed=1e-3, rate=3e4),
    Flow(kind="shear", mean_speed=2e-3, rate=4e4, pulsatile_amplitude=0.6, pulsatile_frequency=2e5),
    Flow(kind="uniform", mean_speed=3e-3, pulsatile_amplitude=0.8, pulsatile_frequency=3e5),
]


@pytest.mark.parametrize("method, extra, dt", [("overdamped", {"brownian"}, None),
                                               ("newton_euler", {"drag"}, 1e-11)])
@pytest.mark.parametrize("flow", FLOWS, ids=lambda f: f"{f.kind}-A{f.pulsatile_amplitude:g}")
def test_loop_flows_equal_python_integrators(method, extra, dt, flow):
    pr = prepare("three-particles")
    ph = pr.plan.physics
    ph = ph.with_terms(set(ph.terms) | {"field", "drag"} | extra).replace(flow=flow)
    assert unsupported(method, pr.particles, ph) is None
    dt = pr.plan.dt if dt is None else dt
    st0, ref, new = _pair(method, ph, pr, dt, 600)
    scale = np.max(np.abs(ref.positions))
    np.testing.assert_allclose(new.positions, ref.positions, rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(new.velocities, ref.velocities, rtol=1e-10,
                               atol=1e-12 * np.max(np.abs(ref.velocities)))
    np.testing.assert_allclose(new.omegas, ref.omegas, rtol=1e-10, atol=1e-12 * np.max(np.abs(ref.omegas)) + 1e-300)
    # the flow moved them: against the same run (same draws) in still fluid, a sphere is
    # carried at least half of the slowest v̄(t) over the run
    _, still, _ = _pair(method, ph.replace(flow=Flow()), pr, dt, 600)
    carried = np.max(np.abs(new.positions[:, 0] - still.positions[:, 0]))
    assert carried > 0.5 * (1 - flow.pulsatile_amplitude) * flow.mean_speed * 600 * dt


def test_pulsatile_law_limits():
    assert laws.pulsatile_mean_speed(2.0, 0.5, 10.0, 0.0) == 2.0
    assert laws.pulsatile_mean_speed(2.0, 0.5, 10.0, 1 / 40) == pytest.approx(3.0)     # peak
    assert laws.pulsatile_mean_speed(2.0, 0.5, 10.0, 3 / 40) == pytest.approx(1.0)     # trough
    f = Flow(kind="uniform", mean_speed=2.0, pulsatile_amplitude=0.5, pulsatile_frequency=10.0)
    assert f.mean_speed_at(0.0123) == laws.pulsatile_mean_speed(2.0, 0.5, 10.0, 0.0123)


def test_linear_flow_with_drag_exact_is_named():
    pr = prepare("three-particles")
    ph = pr.plan.physics.with_terms(set(pr.plan.physics.terms) | {"drag"}).replace(flow=FLOWS[0])
    assert "drag_exact" in unsupported("drag_exact", pr.particles, ph)


@pytest.mark.parametrize("method, extra, dt", [("overdamped", {"brownian"}, None),
                                               ("newton_euler", {"drag"}, 1e-11)])
def test_loop_mutual_induction_equals_python_integrators(method, extra, dt):
    """The loop's fixed-point solve against the driver's GMRES: the same moments to the solve
    tolerances, so the same trajectory to 1e-9 relative; the coupled moments differ from
    the linear (external-field) ones, and the dipole body torques act."""
    from mrinav.dem.multistep import mutual_moments
    pr = prepare("three-particles")
    g = np.array([[0.0, 0.2, 0.0], [0.2, 0.0, 0.0], [0.0, 0.0, 0.0]])
    ph = pr.plan.physics
    ph = ph.with_terms(set(ph.terms) | {"field", "drag"} | extra).replace(
        magnetization="mutual", B0=np.array([0.05, 0.02, 0.0]), gradient=g)
    dt = pr.plan.dt if dt is None else dt
    st0, ref, new = _pair(method, ph, pr, dt, 400)
    scale = np.max(np.abs(ref.positions))
    np.testing.assert_allclose(new.positions, ref.positions, rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(new.moments, ref.moments, rtol=1e-8, atol=1e-9 * np.max(np.abs(ref.moments)))
    # the solve itself: the fixed point of m = cap(χ (B_ext + D m)) against the NumPy twin
    from mrinav.dem.magnetics import compute_moments, external_moments, susceptibility
    pos = ref.positions
    n = pos.shape[0]
    m = np.zeros((n, 3))
    it = mutual_moments(pos, ph.B0, ph.gradient, pr.particles.saturation_moment, susceptibility(pr.particles),
                        np.zeros(n + 1, np.int64), np.zeros(1, np.int64), True, np.array([0, n]), np.inf,
                        1e-13, 500, np.zeros((n, 3)), np.zeros((1, n, 3)), m)
    assert 1 < it < 500
    twin = compute_moments(pos, pr.particles, ph)
    np.testing.assert_allclose(m, twin, rtol=1e-9, atol=1e-10 * np.max(np.abs(twin)))
    lin = external_moments(pos, pr.particles, ph.replace(magnetization="linear"))
    assert np.max(np.abs(twin - lin)) > 1e-3 * np.max(np.abs(lin))      # the coupling matters here


def test_mutual_two_sphere_closed_form():
    """Two equal spheres along the field: m = χB0 / (1 − 2K a³/r³) (docs: magnetics)."""
    from mrinav.dem.magnetics import susceptibility
    from mrinav.dem.multistep import mutual_moments
    pr = prepare("three-particles")
    p = pr.particles
    a = float(p.radius[0])
    pos = np.array([[0.0, 0.0, 0.0], [2.5 * a, 0.0, 0.0]])
    chi = susceptibility(p)[:2]
    b0 = np.array([0.01, 0.0, 0.0])
    m = np.zeros((2, 3))
    it = mutual_moments(pos, b0, np.zeros((3, 3)), p.saturation_moment[:2], chi, np.zeros(3, np.int64),
                        np.zeros(1, np.int64), True, np.array([0, 2]), np.inf, 1e-14, 500, np.zeros((2, 3)),
                        np.zeros((1, 2, 3)), m)
    assert it > 1
    k = float(p.susceptibility_factor[0])
    expected = chi[0] * b0[0] / (1.0 - 2.0 * k * a ** 3 / (2.5 * a) ** 3)
    np.testing.assert_allclose(m[:, 0], expected, rtol=1e-12)
    assert np.all(np.abs(m[:, 1:]) < 1e-30 + 1e-14 * expected)
