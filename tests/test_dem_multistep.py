"""The compiled multi-step loop (mrinav.dem.multistep) against its twin, the Python integrators."""

import numpy as np
import pytest

from mrinav.dem import State
from mrinav.dem.integrators import make_integrator
from mrinav.dem.multistep import NON_FINITE, OK, MultiStep, unsupported
from mrinav.dem.simulate import prepare


def _python(method, state, particles, physics, dt, steps, seed):
    it = make_integrator(method)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        state = it.step(state, particles, physics, dt, rng)
    return state


def _compiled(method, state, particles, physics, dt, steps, seed):
    ms = MultiStep(method, particles, physics)
    rng = np.random.default_rng(seed)
    if ms.brownian:
        ms.draw_noise(rng, steps)
    new, status, _, taken = ms.advance(state, steps, dt)
    assert status == OK and taken == steps
    return new


def _same(a, b, scale):
    for x, y in ((a.positions, b.positions), (a.velocities, b.velocities), (a.omegas, b.omegas)):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12 * np.max(np.abs(y)) + 1e-300)
    np.testing.assert_array_equal(a.contacts.pairs, b.contacts.pairs)
    np.testing.assert_allclose(a.contacts.zeta, b.contacts.zeta, rtol=1e-9, atol=1e-12 * scale)
    assert a.t == pytest.approx(b.t, rel=1e-15)


def _chain_start(pr, gap=-0.01):
    a = pr.particles.radius[0]
    x = np.array([[0.0, 0.0, 0.0], [2 * a * (1 + gap), 0.3 * a, 0.0], [4 * a * (1 + gap), 0.0, 0.0]])
    return State.at_rest(x)


@pytest.mark.parametrize("method, extra, friction, dt, steps", [
    ("overdamped", {"brownian"}, None, None, 800),
    ("drag_exact", set(), 0.3, 2e-11, 600),
    ("newton_euler", {"brownian"}, 0.3, 1e-11, 600),
])
def test_compiled_loop_equals_python_integrator(method, extra, friction, dt, steps):
    pr = prepare("three-particles")
    terms = set(pr.plan.physics.terms) | {"field", "contact_tangential", "drag"} | extra
    g = np.array([[0.0, 0.3, 0.0], [0.3, 0.0, 0.0], [0.0, 0.0, 0.0]])      # symmetric, traceless
    ph = pr.plan.physics.with_terms(terms).replace(friction=friction, gradient=g, B0=np.array([2.0, 1.0, 0.0]))
    dt = pr.plan.dt if dt is None else dt
    st0 = _chain_start(pr)
    ref = _python(method, st0, pr.particles, ph, dt, steps, 5)
    new = _compiled(method, st0, pr.particles, ph, dt, steps, 5)
    assert ref.contacts.pairs.shape[0] > 0                 # contacts and their history took part
    _same(new, ref, pr.particles.radius[0])
    # and it goes on from the returned state as the Python path does
    ref2 = _python(method, ref, pr.particles, ph, dt, 50, 6)
    new2 = _compiled(method, new, pr.particles, ph, dt, 50, 6)
    _same(new2, ref2, pr.particles.radius[0])


def test_compiled_loop_walls_and_poiseuille_flow():
    pr = prepare("chains-80")           # channel walls, Poiseuille flow, 80 spheres
    ph = pr.plan.physics
    st0 = State.at_rest(pr.positions)
    ref = _python(pr.plan.integrator, st0, pr.particles, ph, pr.plan.dt, 150, 0)
    new = _compiled(pr.plan.integrator, st0, pr.particles, ph, pr.plan.dt, 150, 0)
    _same(new, ref, pr.particles.radius[0])


def test_unsupported_cases_are_named():
    pr = prepare("three-particles")
    ph = pr.plan.physics
    assert unsupported("overdamped", pr.particles, ph) is None
    assert "rigid_overdamped" in unsupported("rigid_overdamped", pr.particles, ph)
    assert unsupported("overdamped", pr.particles, ph.replace(magnetization="mutual")) is None
    with pytest.raises(ValueError, match="compiled loop: integrator 'overdamped_implicit'"):
        MultiStep("overdamped_implicit", pr.particles, ph)


def test_non_finite_state_is_reported_not_returned():
    pr = prepare("three-particles")
    ph = pr.plan.physics
    x = np.zeros((3, 3))
    x[1, 0] = 2.5 * pr.particles.radius[0]
    x[2] = x[0]                                            # coincident with sphere 0
    st, status, _, taken = MultiStep(pr.plan.integrator, pr.particles, ph).advance(State.at_rest(x), 10, pr.plan.dt)
    assert status == NON_FINITE and taken == 0
    assert np.all(np.isfinite(st.positions))


def test_loop_draws_equal_numpy_draws_bitwise():
    """draw_normals (numba's Generator support) gives NumPy's standard normal numbers and
    leaves the generator in NumPy's state, over enough numbers to take the ziggurat's rare
    branches; the loop drawing as it goes equals the loop fed draw_noise, generator included."""
    from mrinav.dem.multistep import draw_normals

    for seed in (0, 1, 12345):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        out = np.zeros((2, 50_000, 3))
        draw_normals(a, out)
        np.testing.assert_array_equal(out, b.standard_normal(out.shape))
        assert a.bit_generator.state == b.bit_generator.state
        assert (np.abs(out) > 3.6).any()                 # the tail beyond the ziggurat's base
    pr = prepare("size-regulation")
    ph = pr.plan.physics.with_terms(set(pr.plan.physics.terms) | {"brownian"})
    st0 = State.at_rest(pr.positions)
    res = []
    for inside in (False, True):
        ms = MultiStep(pr.plan.integrator, pr.particles, ph)
        g = np.random.default_rng(7)
        st = st0
        for _ in range(3):
            if inside:
                st, status, _, _ = ms.advance(st, 40, pr.plan.dt, rng=g)
            else:
                ms.draw_noise(g, 40)
                st, status, _, _ = ms.advance(st, 40, pr.plan.dt)
            assert status == 0
        res.append((st.positions, st.omegas, g.bit_generator.state))
    np.testing.assert_array_equal(res[0][0], res[1][0])
    np.testing.assert_array_equal(res[0][1], res[1][1])
    assert res[0][2] == res[1][2]
    assert np.abs(res[0][0] - st0.positions).max() > 0


def test_loop_draws_leave_the_generator_as_draw_noise_on_early_stop():
    """A call stopped by a non-finite state leaves the generator where draw_noise would."""
    pr = prepare("size-regulation")
    ph = pr.plan.physics.with_terms(set(pr.plan.physics.terms) | {"brownian"})
    x = pr.positions.copy()
    x[1] = x[0]                                         # coincident: non-finite forces
    states = []
    for inside in (False, True):
        ms = MultiStep(pr.plan.integrator, pr.particles, ph)
        g = np.random.default_rng(3)
        if inside:
            _, status, _, taken = ms.advance(State.at_rest(x), 25, pr.plan.dt, rng=g)
        else:
            ms.draw_noise(g, 25)
            _, status, _, taken = ms.advance(State.at_rest(x), 25, pr.plan.dt)
        assert status == NON_FINITE and taken < 25
        states.append(g.bit_generator.state)
    assert states[0] == states[1]
