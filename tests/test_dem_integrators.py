"""DEM integrators and step guard: analytic limits, determinism, guard messages."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from mrinav import laws
from mrinav.constants import K_B, MAGNETITE
from mrinav.dem import Flow, Particles, Physics, State, Walls
from mrinav.dem.guard import StepRefused, check_state, check_step, stable_step
from mrinav.dem.integrators import NewtonEuler, Overdamped, make_integrator, run

A = 100e-9


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_single_sphere_drifts_at_force_over_stokes_drag(backend):
    p = Particles.from_material([A], MAGNETITE)
    grad = np.diag([0.4, -0.2, -0.2])
    ph = Physics(B0=(3.0, 0, 0), gradient=grad, terms={"field", "drag"})
    f = p.saturation_moment[0] * 0.4
    v_expect = f / (6 * math.pi * ph.viscosity * A)
    s = State.at_rest([[0, 0, 0]])
    s1 = Overdamped(backend).step(s, p, ph, 1e-6)
    assert s1.velocities[0, 0] == pytest.approx(v_expect, rel=1e-9)
    # Newton–Euler relaxes to the same terminal speed after many inertial times m/(6πηa)
    tau = p.mass[0] / (6 * math.pi * ph.viscosity * A)
    it = NewtonEuler(backend)
    s = State.at_rest([[0, 0, 0]])
    for _ in range(400):
        s = it.step(s, p, ph, tau / 20)
    assert s.velocities[0, 0] == pytest.approx(v_expect, rel=1e-6)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_head_on_hertz_collision_duration(backend):
    """Elastic head-on collision lasts 2.868 (m*²/(R* E*² v))^(1/5) (Hertz)."""
    a = A
    p = Particles.from_material([a, a], MAGNETITE)
    v = 1e-3                                  # each sphere, so the impact speed is 2v
    ph = Physics(terms={"contact_normal"}, normal_damping=0.0)
    s = State.at_rest(np.array([[-a - 1e-12, 0, 0], [a + 1e-12, 0, 0]]))
    s.velocities[:, 0] = [v, -v]
    e_star = laws.effective_modulus(*([p.youngs_modulus[0], p.poisson_ratio[0]] * 2))
    m_eff = p.mass[0] / 2
    tc = laws.hertz_collision_time(m_eff, a / 2, e_star, 2 * v)
    dt = tc / 400
    it = NewtonEuler(backend)
    t_in = t_out = None
    for k in range(2000):
        s = it.step(s, p, ph, dt)
        touching = it.last.contacts.pairs.shape[0] > 0
        if touching and t_in is None:
            t_in = s.t - dt
        if t_in is not None and not touching:
            t_out = s.t - dt
            break
    assert t_out is not None
    assert t_out - t_in == pytest.approx(tc, rel=0.01)
    # elastic: rebound speed equals impact speed
    assert s.velocities[1, 0] == pytest.approx(v, rel=0.01)


def test_damping_reduces_restitution():
    a = A
    p = Particles.from_material([a, a], MAGNETITE)
    e_target = 0.6
    zeta = float(laws.damping_ratio_from_restitution(e_target))
    ph = Physics(terms={"contact_normal"}, normal_damping=zeta)
    s = State.at_rest(np.array([[-a - 1e-12, 0, 0], [a + 1e-12, 0, 0]]))
    s.velocities[:, 0] = [1e-3, -1e-3]
    it = NewtonEuler("numba")
    for _ in range(3000):
        s = it.step(s, p, ph, 2e-12)
    e = s.velocities[1, 0] / 1e-3
    # the Tsuji-type damper gives a restitution near the linear-spring value (±15 %)
    assert 0 < e < 1
    assert e == pytest.approx(e_target, rel=0.15)


def _cluster_scene(n=30, seed=4, dim=3):
    rng = np.random.default_rng(seed)
    p = Particles.from_material(np.full(n, A), MAGNETITE)
    side = int(math.ceil(n ** (1 / dim)))
    g = np.stack(np.meshgrid(*[np.arange(side)] * dim, indexing="ij"), -1).reshape(-1, dim)[:n]
    pos = g * 3.0 * A + rng.uniform(-0.4, 0.4, g.shape) * A
    if dim == 2:
        pos = np.hstack([pos, np.zeros((n, 1))])
    return p, State.at_rest(pos)


@pytest.mark.parametrize("method", ["overdamped", "newton_euler"])
@pytest.mark.parametrize("dim", [2, 3])
def test_numba_integrator_matches_numpy_twin(method, dim):
    p, s0 = _cluster_scene(dim=dim)
    ph = Physics(dim=dim, B0=(0.5, 0.3, 0.0), contact_stiffness_scale=1e-3,
                 flow=Flow("poiseuille", 0.01, 4e-6), walls=Walls("channel", 4e-6),
                 terms={"field", "dipole", "contact_normal", "contact_tangential", "drag",
                        "vdw", "wall"}, vdw_cutoff=1e-7, dipole_cutoff=8e-7)
    dt = check_step(p, ph, 1.0, method, policy="adapt")
    states = []
    for backend in ("numpy", "numba"):
        it = make_integrator(method, backend)
        s = s0.copy()
        for _ in range(30):
            s = it.step(s, p, ph, dt, np.random.default_rng(0))
        states.append(s)
    a, b = states
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=1e-12 * A)
    np.testing.assert_allclose(b.velocities, a.velocities, rtol=1e-8,
                               atol=1e-8 * np.abs(a.velocities).max())
    if dim == 2:
        assert np.all(b.positions[:, 2] == 0.0) and np.all(b.omegas[:, :2] == 0.0)


@pytest.mark.parametrize("method", ["overdamped", "newton_euler"])
def test_determinism_same_seed_same_trajectory(method):
    p, s0 = _cluster_scene(n=20)
    ph = Physics(B0=(0.5, 0, 0), contact_stiffness_scale=1e-3,
                 terms={"field", "dipole", "contact_normal", "contact_tangential", "drag",
                        "brownian"})
    dt = check_step(p, ph, 1.0, method, policy="adapt")

    def go(seed):
        it = make_integrator(method)
        return run(it, s0.copy(), p, ph, dt, 50, np.random.default_rng(seed)).positions

    x1, x2, x3 = go(11), go(11), go(12)
    np.testing.assert_array_equal(x1, x2)
    assert np.abs(x1 - x3).max() > 0


def test_brownian_diffusion_coefficient():
    """Free overdamped spheres: <Δx²> = 2 D t per coordinate, D = k_B T/(6πηa)."""
    n = 4000
    p = Particles.from_material(np.full(n, A), MAGNETITE)
    ph = Physics(terms={"drag", "brownian"})
    rng = np.random.default_rng(3)
    s = State.at_rest(np.zeros((n, 3)))     # no pair term: overlapping is irrelevant
    it = Overdamped("numba")
    dt = 1e-6
    for _ in range(20):
        s = it.step(s, p, ph, dt, rng)
    dcoef = K_B * ph.temperature / (6 * math.pi * ph.viscosity * A)
    msd = np.mean(s.positions**2)
    assert msd == pytest.approx(2 * dcoef * 20 * dt, rel=0.05)


def test_guard_refuses_with_rule_and_stable_step():
    p = Particles.from_material([A, A], MAGNETITE)
    ph = Physics(B0=(3.0, 0, 0))
    rules = stable_step(p, ph, "newton_euler")
    assert set(rules) == {"collision", "rayleigh", "inertial"}
    rule = min(rules, key=rules.get)
    with pytest.raises(StepRefused) as err:
        check_step(p, ph, 1e-6, "newton_euler")
    msg = str(err.value)
    assert f"rule '{rule}'" in msg and f"use dt <= {rules[rule]:.3g} s" in msg
    assert err.value.rule == rule and err.value.dt_max == pytest.approx(rules[rule])
    assert check_step(p, ph, 1e-6, "newton_euler", policy="adapt") == pytest.approx(rules[rule])
    assert check_step(p, ph, 0.5 * rules[rule], "newton_euler") == 0.5 * rules[rule]
    od = stable_step(p, ph, "overdamped")
    assert set(od) == {"contact_relaxation", "contact_entry", "drift"}
    # softening the contacts relaxes the contact rules by s^(-2/3) (relaxation) and s^(-2/3)
    soft = stable_step(p, ph.replace(contact_stiffness_scale=1e-3), "overdamped")
    assert soft["contact_relaxation"] == pytest.approx(od["contact_relaxation"] * 100, rel=1e-9)
    assert soft["contact_entry"] == pytest.approx(od["contact_entry"] * 100, rel=1e-9)
    with pytest.raises(ValueError, match="policy"):
        check_step(p, ph, 1e-9, "overdamped", policy="maybe")


def test_guarded_step_relaxes_to_hertz_equilibrium_and_large_step_does_not():
    """A chain pair settles at the overlap where Hertz balances the dipole attraction."""
    a = A
    p = Particles.from_material([a, a], MAGNETITE)
    ph = Physics(B0=(3.0, 0, 0), terms={"field", "dipole", "contact_normal", "drag"})
    s0 = State.at_rest(np.array([[0, 0, 0], [2.001 * a, 0, 0]]))
    k_n = laws.hertz_stiffness(laws.effective_modulus(*([p.youngs_modulus[0],
                                                           p.poisson_ratio[0]] * 2)), a / 2)
    m = p.saturation_moment[0]
    xi = 0.0
    for _ in range(50):    # fixed point of k_n ξ^1.5 = 6 μ0 m² / (4π (2a − ξ)⁴)
        xi = (6 * laws.MU0_OVER_4PI * m**2 / (2 * a - xi) ** 4 / k_n) ** (2 / 3)
    dt = check_step(p, ph, 1.0, "overdamped", policy="adapt")
    it = Overdamped("numba")
    s = run(it, s0.copy(), p, ph, dt, 400)
    overlap = 2 * a - np.linalg.norm(s.positions[1] - s.positions[0])
    assert overlap == pytest.approx(xi, rel=1e-3)
    with pytest.raises(StepRefused, match="rule 'contact_relaxation'"):
        check_step(p, ph, 10 * dt, "overdamped")
    # ignoring the guard: 10x the step never settles (explicit-Euler contact instability)
    it = Overdamped("numba")
    s = s0.copy()
    overlaps = []
    for _ in range(400):
        s = it.step(s, p, ph, 10 * dt)
        overlaps.append(2 * a - np.linalg.norm(s.positions[1] - s.positions[0]))
    assert np.ptp(overlaps[-50:]) > xi


def test_implicit_contacts_reach_hertz_equilibrium_at_drift_limited_step():
    """Backward-Euler contacts: the real-Hertz pair settles at ξ* with a step 800x larger
    than the explicit overdamped contact rule allows."""
    a = A
    p = Particles.from_material([a, a], MAGNETITE)
    ph = Physics(B0=(3.0, 0, 0), terms={"field", "dipole", "contact_normal",
                                          "contact_tangential", "drag"})
    k_n = laws.hertz_stiffness(laws.effective_modulus(*([p.youngs_modulus[0],
                                                           p.poisson_ratio[0]] * 2)), a / 2)
    m = p.saturation_moment[0]
    xi = 0.0
    for _ in range(50):
        xi = (6 * laws.MU0_OVER_4PI * m**2 / (2 * a - xi) ** 4 / k_n) ** (2 / 3)
    rules = stable_step(p, ph, "overdamped_implicit")
    assert set(rules) == {"drift", "implicit_drift"}
    dt = min(rules.values())
    assert dt > 800 * stable_step(p, ph, "overdamped")["contact_relaxation"]
    it = make_integrator("overdamped_implicit")
    s = State.at_rest(np.array([[0, 0, 0], [2.2 * a, 0, 0]]))
    s = run(it, s, p, ph, dt, 150)
    overlap = 2 * a - np.linalg.norm(s.positions[1] - s.positions[0])
    assert overlap == pytest.approx(xi, rel=1e-4)
    assert it.unconverged == 0


def test_check_state_catches_non_finite():
    s = State.at_rest([[0, 0, 0], [1, 0, 0]])
    s.positions[1, 0] = np.nan
    with pytest.raises(StepRefused, match="non-finite"):
        check_state(s)


def test_kernels_run_without_jit():
    """NUMBA_DISABLE_JIT=1: the kernels run as Python and agree with the reference."""
    code = (
        "import numpy as np\n"
        "from mrinav.constants import K_B, MAGNETITE\n"
        "from mrinav.dem import Particles, Physics, State, Walls, compute_forces\n"
        "from mrinav.dem.integrators import Overdamped\n"
        "rng = np.random.default_rng(0)\n"
        "p = Particles.from_material(np.full(12, 1e-7), MAGNETITE)\n"
        "s = State.at_rest((rng.random((12, 3)) - 0.5) * 6e-7)\n"
        "ph = Physics(B0=(0.1, 0.0, 0.02), walls=Walls('pipe', 6e-7), dipole_cutoff=5e-7,"
        " magnetization='mutual', friction=0.2)\n"
        "a = compute_forces(s, p, ph, backend='numpy')\n"
        "b = compute_forces(s, p, ph, backend='numba')\n"
        "assert np.allclose(a.force, b.force, rtol=1e-9, atol=1e-9 * abs(a.force).max())\n"
        "ph2 = ph.replace(magnetization='saturated', terms={'field', 'dipole', 'contact_normal',"
        " 'contact_tangential'})\n"
        "a = compute_forces(s, p, ph2, backend='numpy')\n"
        "b = compute_forces(s, p, ph2, backend='numba')\n"
        "assert np.allclose(a.force, b.force, rtol=1e-9, atol=1e-9 * abs(a.force).max())\n"
        "Overdamped('numba').step(s, p, ph.replace(contact_stiffness_scale=1e-3), 1e-12)\n"
        "print('ok')\n")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
