"""The compiled loop's Verlet neighbour list (mrinav.dem.multistep): the list against its
brute-force twin, the listed sums against the all-pairs loop (bit for bit) and the Python
integrators, the overflow refused, and ``mrinav/Aggregate-size-v1`` on it."""

import gymnasium as gym
import numpy as np
import pytest

import mrinav  # noqa: F401  (registers the environments)
from mrinav.dem import State
from mrinav.dem.integrators import make_integrator
from mrinav.dem.multistep import OK, MultiStep, build_pairs
from mrinav.dem.neighbors import neighbors_ref
from mrinav.dem.simulate import prepare


def test_build_pairs_equals_brute_force_twin_and_reports_overflow():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0.0, 10.0, (60, 3))
    start, index = np.zeros(61, np.int64), np.zeros(60 * 59 // 2, np.int64)
    m = build_pairs(pos, 2.5 ** 2, start, index)
    ref = neighbors_ref(pos, 2.5)
    assert m == sum(r.size for r in ref) > 0
    for i, r in enumerate(ref):
        np.testing.assert_array_equal(index[start[i]:start[i + 1]], r)      # ascending j > i
    assert build_pairs(pos, 2.5 ** 2, start, np.zeros(m - 1, np.int64)) == -1


def _size_scene(cutoff_diameters=4.0):
    pr = prepare("size-regulation")
    ph = pr.plan.physics.with_terms(set(pr.plan.physics.terms) | {"field"})
    ph = ph.replace(dipole_cutoff=cutoff_diameters * 2 * float(pr.particles.radius.max()),
                    B0=np.array([0.25, 0.08, 0.0]))
    # a denser start (spheres 0.7× closer to the centre) so that contacts form within the run
    c = pr.positions.mean(axis=0)
    return pr, ph, State.at_rest(c + 0.7 * (pr.positions - c))


def _run(ms, state, dt, steps, seed):
    ms.draw_noise(np.random.default_rng(seed), steps)
    new, status, _, taken = ms.advance(state, steps, dt)
    assert status == OK and taken == steps
    return new


def test_listed_sums_equal_all_pairs_bitwise_and_python_path():
    pr, ph, st0 = _size_scene()
    dt, steps = pr.plan.dt, 3000
    listed = MultiStep(pr.plan.integrator, pr.particles, ph)
    every = MultiStep(pr.plan.integrator, pr.particles, ph, neighbours="all_pairs")
    assert np.isfinite(listed.list_cutoff) and not np.isfinite(every.list_cutoff)
    a = _run(listed, st0, dt, steps, 7)
    assert listed.builds > 1                                  # rebuilt as the spheres moved
    assert 0 < listed.control[0]["listed"] < 30 * 29 // 2      # fewer pairs than all pairs
    b = _run(every, st0, dt, steps, 7)
    assert a.contacts.pairs.shape[0] > 0                      # contacts took part
    for x, y in ((a.positions, b.positions), (a.velocities, b.velocities)):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.contacts.pairs, b.contacts.pairs)
    # the twin: the Python integrator (cell-list Verlet list, another summation order)
    it, rng, st = make_integrator(pr.plan.integrator), np.random.default_rng(7), st0
    for _ in range(steps):
        st = it.step(st, pr.particles, ph, dt, rng)
    np.testing.assert_allclose(a.positions, st.positions, rtol=0, atol=1e-9 * pr.particles.radius[0])


def test_list_overflow_is_refused_naming_the_capacity():
    pr, ph, st0 = _size_scene()
    ms = MultiStep(pr.plan.integrator, pr.particles, ph, list_capacity=3)
    ms.draw_noise(np.random.default_rng(0), 5)
    with pytest.raises(ValueError, match="list_capacity = 3"):
        ms.advance(st0, 5, pr.plan.dt)
    with pytest.raises(ValueError, match="neighbours"):
        MultiStep(pr.plan.integrator, pr.particles, ph, neighbours="cells")


def test_size_v1_runs_on_the_list_and_equals_its_python_backend():
    envs = {b: gym.make("mrinav/Aggregate-size-v1", backend=b, steps_per_action=25, time_budget_steps=8)
            for b in ("compiled", "python")}
    assert np.isfinite(envs["compiled"].unwrapped._stepper.list_cutoff)
    v0 = gym.make("mrinav/Aggregate-size-v0", steps_per_action=25, time_budget_steps=8).unwrapped
    assert not np.isfinite(v0._stepper.list_cutoff)                  # v0: all pairs, its bytes
    rng = np.random.default_rng(2)
    acts = [rng.uniform(-1, 1, 4).astype(np.float32) for _ in range(6)]
    final = {}
    for b, env in envs.items():
        env.reset(seed=4)
        for act in acts:
            env.step(act)
        final[b] = env.unwrapped.state.positions
    a = envs["compiled"].unwrapped.radius
    np.testing.assert_allclose(final["compiled"], final["python"], rtol=0, atol=1e-9 * a)
    with pytest.raises(Exception, match="dipole_cutoff"):
        gym.make("mrinav/Aggregate-size-v1", dipole_cutoff=0.5)
