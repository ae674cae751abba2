"""Aggregation study (docs/aggregation.md): the linear flows of the DEM, the definitions,
the free-draining chain model, the break-up thresholds above/below, the size-law fit on a
small grid, and the measured laws in mrinav.laws."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrinav import aggregation as ag
from mrinav import laws
from mrinav.config import ConfigError
from mrinav.constants import COMPOSITE_50, MU0
from mrinav.dem import Flow, Particles, Physics, State, compute_forces
from mrinav.dem.integrators import make_integrator

from dem_states import moving_state

# ---------------------------------------------------------------------------------------
# Linear flows (flow kinds "shear" and "extension")
# ---------------------------------------------------------------------------------------


def test_linear_flow_velocity_and_spin_are_the_analytic_fields():
    rng = np.random.default_rng(3)
    p = rng.normal(size=(20, 3)) * 1e-6
    g, v0 = 250.0, 0.02
    sh = Flow("shear", mean_speed=v0, rate=g)
    u = sh.velocity(p)
    assert np.allclose(u[:, 0], v0 + g * p[:, 1]) and np.all(u[:, 1:] == 0)
    w = sh.spin(p)
    assert np.allclose(w, [0, 0, -g / 2])
    # Ω0 = ½∇×u by finite differences
    h = 1e-9
    du_dy = (sh.velocity(p + [0, h, 0])[:, 0] - sh.velocity(p - [0, h, 0])[:, 0]) / (2 * h)
    assert np.allclose(-0.5 * du_dy, w[:, 2])
    ex = Flow("extension", rate=g)
    u = ex.velocity(p)
    assert np.allclose(u[:, 0], g * p[:, 0]) and np.allclose(u[:, 1], -g * p[:, 1])
    assert np.all(u[:, 2] == 0) and np.all(ex.spin(p) == 0)
    assert ex.linear and sh.linear and not Flow("uniform", 0.1).linear
    assert math.isinf(sh.max_speed) and Flow("shear").max_speed == 0.0
    with pytest.raises(ValueError, match="flow.kind"):
        Flow("couette")


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kind", ["shear", "extension"])
def test_linear_flow_kernels_match_reference(dim, kind):
    """Twin check: numba kernels (flow added in NumPy after the compiled terms) = reference."""
    rng = np.random.default_rng(7)
    n = 12
    p = Particles.from_material(np.full(n, 1e-7), COMPOSITE_50)
    pos = rng.uniform(-1.5e-6, 1.5e-6, (n, 3))
    if dim == 2:
        pos[:, 2] = 0.0
    st = moving_state(pos, rng, dim, 1e-4, 1e2)
    ph = Physics(dim=dim, B0=(0, 3, 0), flow=Flow(kind, mean_speed=0.01, rate=800.0),
                 terms=frozenset({"dipole", "drag", "contact_normal"}), contact_stiffness_scale=1e-3)
    a = compute_forces(st, p, ph, backend="numpy")
    b = compute_forces(st, p, ph, backend="numba")
    assert np.allclose(a.force, b.force, rtol=1e-10, atol=1e-12 * np.abs(a.force).max())
    assert np.allclose(a.torque, b.torque, rtol=1e-10, atol=1e-12 * np.abs(a.torque).max())
    # the drag term alone is the Stokes drag in the analytic flow
    d = compute_forces(st, p, ph.with_terms({"drag"}), backend="numba")
    u = ph.flow.velocity(pos)
    assert np.allclose(d.force, 6 * math.pi * ph.viscosity * 1e-7 * (u - st.velocities), rtol=1e-12)
    for name in ("overdamped", "newton_euler"):
        s1 = make_integrator(name, "numpy").step(st, p, ph, 1e-9)
        s2 = make_integrator(name, "numba").step(st, p, ph, 1e-9)
        assert np.allclose(s1.positions, s2.positions, rtol=1e-12, atol=1e-20)
        assert np.allclose(s1.velocities, s2.velocities, rtol=1e-9, atol=1e-12)
        assert np.allclose(s1.omegas, s2.omegas, rtol=1e-9, atol=1e-6)


def test_free_sphere_follows_the_linear_flow():
    """A lone sphere in the overdamped integrator moves with u(x) and spins at Ω0."""
    p = Particles.from_material(np.array([1e-7]), COMPOSITE_50)
    for kind in ("shear", "extension"):
        ph = Physics(dim=2, flow=Flow(kind, rate=100.0), terms=frozenset({"drag"}))
        st = State.at_rest([[1e-6, 2e-6, 0.0]])
        new = make_integrator("overdamped", "numba").step(st, p, ph, 1e-4)
        assert np.allclose(new.velocities[0], ph.flow.velocity(st.positions)[0])
        assert np.allclose(new.omegas[0], ph.flow.spin(st.positions)[0])


def test_linear_flow_scene_checks_and_step_rule():
    from mrinav.dem.plan import FLOW_STRAIN_PER_STEP, make_plan
    from mrinav.dem.scene import load_scene

    with pytest.raises(ConfigError, match="linear flow"):
        load_scene("chains-80", flow={"kind": "shear", "rate": 100.0})
    sc = load_scene("chains-80", walls={"kind": "none"}, flow={"kind": "shear", "rate": "1e6 1/s"},
                    particles={"count": 10}, placement={"size": ["6 um", "6 um", 0]})
    plan = make_plan(sc)
    assert plan.physics.flow.kind == "shear" and plan.physics.flow.rate == 1e6
    assert plan.dt <= FLOW_STRAIN_PER_STEP / 1e6 * (1 + 1e-12)
    assert plan.scales["wall_shear_rate_per_s"] == 1e6


# ---------------------------------------------------------------------------------------
# Definitions
# ---------------------------------------------------------------------------------------


def test_mason_number_conventions_agree():
    a, eta, rate = 1e-7, 3.5e-3, 1000.0
    m_sat = COMPOSITE_50.saturation_magnetization * COMPOSITE_50.magnetic_fraction
    m = m_sat * 4 / 3 * math.pi * a**3
    f_dd = 6 * MU0 / (4 * math.pi) * m**2 / (2 * a) ** 4
    mn = laws.mason_number(eta, rate, a, m)
    assert mn == pytest.approx(6 * math.pi * eta * a**2 * rate / f_dd, rel=1e-12)
    assert mn == pytest.approx(laws.mason_number_magnetization(eta, rate, m_sat), rel=1e-9)
    # radius-independent for saturated spheres
    m10 = m_sat * 4 / 3 * math.pi * (10 * a) ** 3
    assert laws.mason_number(eta, rate, 10 * a, m10) == pytest.approx(mn, rel=1e-9)
    assert mn == pytest.approx(1.74e-3, rel=0.01)  # the beads of docs/aggregation.md at 1000 1/s


def test_coupling_and_aggregation_parameter():
    from mrinav.constants import K_B

    kt = K_B * 310.15
    m, a = 1e-17, 1e-7
    g = laws.magnetic_coupling(m, a, kt)
    assert g == pytest.approx(MU0 * m**2 / (2 * math.pi * (2 * a) ** 3 * kt), rel=1e-12)
    assert laws.aggregation_parameter(0.01, 1.0 + math.log(100.0)) == pytest.approx(1.0)
    assert laws.isodesmic_mean_size(0.0) == 1.0
    assert laws.isodesmic_mean_size(1e3) == pytest.approx(1e3, rel=1e-3)


def test_free_draining_model_limits():
    assert ag.dipolar_cohesion(2) == 1.0
    assert ag.dipolar_cohesion(3, 1) == pytest.approx(1 + 2**-4)
    assert ag.free_draining_chain_threshold(2, "extension") == pytest.approx(1.0)
    assert ag.free_draining_chain_threshold(2, "extension", 4.5) == pytest.approx(5.5)
    # dimer in shear: tan φ = Mn, break where 2 tan²φ = 2 − tan²φ − ... → Mn = √(2/3)
    assert ag.free_draining_chain_threshold(2, "shear") == pytest.approx(math.sqrt(2 / 3), rel=1e-6)
    # long chains: Mn_c n² → 4 ζ(3) in extension
    assert ag.free_draining_chain_threshold(200, "extension") * 200**2 == pytest.approx(4 * 1.2020569, rel=0.01)


def test_structures():
    assert len(ag.structure_positions("hex", 19, 1.0, (1, 0, 0))) == 19
    for n in (13, 55):
        p = ag.structure_positions("fcc", n, 1.0, None)
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        assert len(p) == n and d[d > 0].min() == pytest.approx(2.002)
    p = ag.chain_positions(5, 1.0, (0, 1, 0), gap=0.0)
    assert np.allclose(p[:, 1], [-4, -2, 0, 2, 4])


# ---------------------------------------------------------------------------------------
# Break-up above / below the measured threshold
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("n,flow,vdw,law", [
    (2, "extension", False, lambda n: laws.chain_breakup_mason_extension(n, 0.0)),
    (8, "extension", False, lambda n: laws.chain_breakup_mason_extension(n, 0.0)),
    (4, "extension", True, lambda n: laws.chain_breakup_mason_extension(n, 4.4989)),
    (8, "shear", False, lambda n: laws.chain_breakup_mason_shear(n)),
])
def test_breakup_above_and_below_threshold(n, flow, vdw, law):
    mc = law(n)
    below = ag.breakup_run({"n": n, "flow": flow, "vdw": vdw, "mason": 0.85 * mc}, 0)
    above = ag.breakup_run({"n": n, "flow": flow, "vdw": vdw, "mason": 1.15 * mc}, 0)
    assert not below["broken"] and below["fragments"] == [n]
    assert above["broken"] and sum(above["fragments"]) == n and len(above["fragments"]) >= 2


def test_breakup_in_the_middle_and_field_along_flow_holds():
    r = ag.breakup_run({"n": 8, "flow": "extension", "mason": 0.1}, 0)
    assert r["broken"] and r["fragments"] == [4, 4]   # the tension is largest at the middle bond
    r = ag.breakup_run({"n": 8, "flow": "shear", "mason": 1.0, "field_axis": (1, 0, 0), "t_tmag": 60}, 0)
    assert not r["broken"]


def test_breakup_depends_on_mason_number_only():
    base = {"n": 6, "flow": "extension", "mason": 0.9 * laws.chain_breakup_mason_extension(6, 0.0)}
    ref = ag.breakup_run(base, 0)
    # 4× the viscosity: a quarter of the strain rate; 10× the radius: the same (saturated
    # spheres: drag and F_dd both ∝ a²); half the moment (0.1 T, linear): a quarter
    for extra, ratio in (({"viscosity": 14e-3}, 0.25), ({"radius": 1e-6}, 1.0),
                         ({"B": 0.1, "magnetization": "linear"}, 0.247)):
        r = ag.breakup_run({**base, **extra}, 0)
        assert r["broken"] == ref["broken"]
        if "B" not in extra:   # the guard's step scale is the saturation moment's, not the moment's
            assert abs(r["steps"] - ref["steps"]) <= 1
        assert r["rate_per_s"] / ref["rate_per_s"] == pytest.approx(ratio, rel=0.01)


# ---------------------------------------------------------------------------------------
# Size law on a small grid
# ---------------------------------------------------------------------------------------


def test_shear_limited_size_law_reproduces_on_a_small_grid():
    """60 spheres at φ = 0.2, Mn = 0.2, 0.45, 1 to a strain of 20: the plateau falls with Mn
    with an exponent within 0.2 of the study's (laws.SHEAR_SIZE_EXPONENT)."""
    mns = (0.2, 0.45, 1.0)
    sizes = []
    for mn in mns:
        r = ag.size_run({"count": 60, "phi": 0.2, "mason": mn, "t_tmag": 20.0 / mn, "frames": 2,
                         "extra_times": list(np.linspace(8.0 / mn, 20.0 / mn, 5))}, 1)
        st = np.array(r["strain"])
        sizes.append(np.mean([s["n_mean"] for s, e in zip(r["stats"], st) if e >= 7.99]))
    assert sizes[0] > sizes[1] > sizes[2]
    fit = ag.fit_power_law(mns, sizes)
    assert fit["b"] == pytest.approx(laws.SHEAR_SIZE_EXPONENT, abs=0.2)
    assert laws.shear_limited_size(0.45) == pytest.approx(sizes[1], rel=0.35)


def test_fit_power_law_recovers_exponent():
    x = np.geomspace(0.01, 1, 8)
    y = 3.0 * x**-0.5 * np.exp(np.random.default_rng(0).normal(0, 0.02, 8))
    f = ag.fit_power_law(x, y)
    assert f["b"] == pytest.approx(-0.5, abs=0.03) and f["b_ci95"][0] < -0.5 < f["b_ci95"][1]
