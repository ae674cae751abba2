"""DEM force terms: kernels vs NumPy reference, and the physics checks of docs/physics.md §6."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrinav import laws
from mrinav.constants import MAGNETITE, MU0
from mrinav.dem import Flow, Particles, Physics, State, Walls, compute_forces
from mrinav.dem.magnetics import compute_moments, susceptibility
from mrinav.dem.model import ContactHistory
from mrinav.dem.neighbors import NeighborList, build_list, neighbors_ref

from dem_states import moving_state

A = 100e-9


def _random_scene(n=50, dim=3, seed=1, box=2e-6, spread=0.4):
    rng = np.random.default_rng(seed)
    p = Particles.from_material(A * (1 - spread / 2 + spread * rng.random(n)), MAGNETITE)
    pos = (rng.random((n, 3)) - 0.5) * box
    if dim == 2:
        pos[:, 2] = 0.0
    return p, moving_state(pos, rng, dim, 1e-3, 1e3)


def _physics(dim=3, **kw):
    walls = Walls("pipe", 1.6e-6) if dim == 3 else Walls("channel", 1.6e-6)
    base = dict(dim=dim, B0=(0.01, 0.02, 0.005 if dim == 3 else 0.0),
                gradient=np.diag([0.2, -0.1, -0.1]), walls=walls,
                flow=Flow("poiseuille", 0.01, 1.6e-6), gravity=(0, -9.8, 0), friction=0.3,
                vdw_cutoff=3e-7, dipole_cutoff=1.0e-6)
    base.update(kw)
    return Physics(**base)


def _with_history(p, s, ph):
    """Give the touching pairs and wall contacts a nonzero tangential history."""
    r = compute_forces(s, p, ph, backend="numpy")
    rng = np.random.default_rng(5)
    s.contacts = ContactHistory(r.contacts.pairs, rng.normal(size=r.contacts.zeta.shape) * 1e-10,
                                rng.normal(size=(s.n, 3)) * 1e-10)
    return s


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("magnetization", ["saturated", "linear", "mutual"])
@pytest.mark.parametrize("cutoff", [1.0e-6, math.inf])
def test_kernels_match_reference(dim, magnetization, cutoff):
    p, s = _random_scene(dim=dim)
    ph = _physics(dim, magnetization=magnetization, dipole_cutoff=cutoff)
    s = _with_history(p, s, ph)
    ref = compute_forces(s, p, ph, backend="numpy", per_term=True, energies=True)
    fast = compute_forces(s, p, ph, backend="numba", per_term=True, energies=True)
    assert ref.contacts.pairs.shape[0] > 0, "scene must have contacts"
    np.testing.assert_allclose(fast.moments, ref.moments, rtol=1e-9, atol=1e-9 * np.abs(ref.moments).max())
    # round-off floor: 1e-6 of the largest term (e.g. m × B of a saturated moment is ~0)
    floor_f = 1e-6 * max(np.abs(f).max() for f, _ in ref.per_term.values())
    floor_t = 1e-6 * max(np.abs(t).max() for _, t in ref.per_term.values())
    for name, (f_ref, t_ref) in ref.per_term.items():
        f_fast, t_fast = fast.per_term[name]
        scale_f = max(np.abs(f_ref).max(), floor_f)
        scale_t = max(np.abs(t_ref).max(), floor_t)
        np.testing.assert_allclose(f_fast, f_ref, rtol=0, atol=1e-10 * scale_f, err_msg=name)
        np.testing.assert_allclose(t_fast, t_ref, rtol=0, atol=1e-10 * scale_t, err_msg=name)
    for name, e in ref.energies.items():
        assert fast.energies[name] == pytest.approx(e, rel=1e-9, abs=1e-300), name
    np.testing.assert_array_equal(fast.contacts.pairs, ref.contacts.pairs)
    np.testing.assert_allclose(fast.contacts.zeta, ref.contacts.zeta, atol=1e-22)
    np.testing.assert_allclose(fast.slip, ref.slip, atol=1e-15)
    np.testing.assert_allclose(fast.contacts.wall_zeta, ref.contacts.wall_zeta, atol=1e-22)
    assert fast.max_overlap == pytest.approx(ref.max_overlap)


def test_neighbor_list_matches_brute_force():
    rng = np.random.default_rng(0)
    pos = rng.random((800, 3))
    pos[:200, 2] = 0.5   # a flat slab in part: empty cells and degenerate extents
    start, index = build_list(pos, 0.12)
    ref = neighbors_ref(pos, 0.12)
    for i in range(pos.shape[0]):
        np.testing.assert_array_equal(np.sort(index[start[i]:start[i + 1]]), ref[i])
    nl = NeighborList(skin=0.2)
    assert nl.update(pos, 0.1)
    assert not nl.update(pos + [0.009, 0, 0], 0.1)   # moved less than skin/2 = 0.01: kept
    assert nl.update(pos + [0.011, 0, 0], 0.1)


def _two(sep_vec, a=A, moments=None):
    p = Particles.from_material([a, a], MAGNETITE)
    s = State.at_rest(np.array([[0, 0, 0], sep_vec], dtype=float))
    return p, s


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_head_to_tail_attraction_is_twice_side_by_side_repulsion(backend):
    r = 3 * A
    ph = Physics(B0=(3.0, 0, 0), terms={"dipole"})
    p, s = _two([r, 0, 0])
    f_ht = compute_forces(s, p, ph, backend=backend).force
    p, s = _two([0, r, 0])
    f_ss = compute_forces(s, p, ph, backend=backend).force
    m = p.saturation_moment[0]
    expect = 6 * MU0 / (4 * math.pi) * m**2 / r**4
    # particle 1 at +r x̂ is pulled towards particle 0 (−x̂); side by side it is pushed away (+ŷ)
    assert f_ht[1, 0] == pytest.approx(-expect, rel=1e-12)
    assert f_ss[1, 1] == pytest.approx(expect / 2, rel=1e-12)
    assert f_ht[1, 0] / f_ss[1, 1] == pytest.approx(-2.0, rel=1e-12)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("term", ["dipole", "vdw", "contact_normal", "contact_tangential"])
def test_newton_third_law_per_pair_term(backend, term):
    p, s = _random_scene(n=40, seed=3, box=1.2e-6)
    ph = Physics(B0=(0.3, 0.2, 0.1), terms={term}, friction=0.2)
    s = _with_history(p, s, ph)
    r = compute_forces(s, p, ph, backend=backend)
    scale = np.abs(r.force).max()
    assert scale > 0
    np.testing.assert_allclose(r.force.sum(axis=0), 0.0, atol=1e-12 * scale * s.n)
    if term == "contact_tangential":
        # lever arms: for one pair, Σ (x × F) + T = (|r| − a_i − a_j) n × F_t, the moment of
        # the force pair whose points of application differ by the overlap
        p2 = Particles.from_material([A, 1.1 * A], MAGNETITE)
        a = p2.radius
        s2 = State.at_rest(np.array([[0, 0, 0], [0.3 * A, 1.9 * A, 0.2 * A]]))
        s2.velocities[1] = [1e-3, 0, 2e-3]
        s2.omegas[0] = [0, 0, 1e4]
        r2 = compute_forces(s2, p2, ph, backend=backend)
        s2.contacts = ContactHistory(r2.contacts.pairs, np.array([[1e-10, -2e-10, 3e-10]]))
        r2 = compute_forces(s2, p2, ph, backend=backend)
        rr = s2.positions[0] - s2.positions[1]
        d = np.linalg.norm(rr)
        n = rr / d
        total = np.cross(s2.positions, r2.force).sum(axis=0) + r2.torque.sum(axis=0)
        expect = (d - a.sum()) * np.cross(n, r2.force[0])
        assert np.abs(r2.torque).max() > 0
        np.testing.assert_allclose(total, expect, atol=1e-9 * np.abs(r2.torque).max())


def _energy(p, s, ph, backend, term):
    return compute_forces(s, p, ph, backend=backend, energies=True).energies[term]


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("term", ["dipole", "vdw", "contact_normal", "field", "gravity", "wall"])
def test_force_is_minus_energy_gradient(backend, term):
    a = A
    pos = np.array([[0, 0, 0], [2.3 * a, 0.4 * a, -0.2 * a], [-0.5 * a, 2.4 * a, 0.3 * a]])
    if term == "contact_normal":
        pos = np.array([[0, 0, 0], [1.97 * a, 0.2 * a, 0.1 * a], [-0.3 * a, 1.99 * a, 0]])
    if term == "wall":
        pos = np.array([[0, 0.0, 0], [0.5 * a, 3.98 * a, 0.1 * a], [-4 * a, -3.99 * a, 0]])
    p = Particles.from_material([a, 1.2 * a, 0.9 * a], MAGNETITE)
    grad = np.array([[0.3, 0.1, 0.0], [0.1, -0.2, 0.05], [0.0, 0.05, -0.1]])  # curl- and div-free
    ph = Physics(B0=(0.5, 0.2, -0.1), gradient=grad, gravity=(0.0, -9.8, 1.0),
                 walls=Walls("channel", 10 * a), terms={term}, normal_damping=0.0)
    s = State.at_rest(pos)
    f = compute_forces(s, p, ph, backend=backend).force
    # energies linear in x need a larger step to beat round-off in |B| and x·g
    h = (1e-2 if term in ("field", "gravity") else 1e-4) * a
    for i in range(3):
        for k in range(3):
            sp, sm = s.copy(), s.copy()
            sp.positions[i, k] += h
            sm.positions[i, k] -= h
            fd = -(_energy(p, sp, ph, backend, term) - _energy(p, sm, ph, backend, term)) / (2 * h)
            assert fd == pytest.approx(f[i, k], rel=1e-5, abs=1e-6 * np.abs(f).max()), (i, k)


def test_torque_aligns_moment_with_field():
    p = Particles.from_material([A], MAGNETITE)
    s = State.at_rest([[0, 0, 0]])
    b0 = np.array([0.0, 0.0, 0.01])
    ph = Physics(B0=b0, terms={"field"})
    theta = 0.7
    m = p.saturation_moment[0] * np.array([[math.sin(theta), 0.0, math.cos(theta)]])
    for backend in ("numpy", "numba"):
        t = compute_forces(s, p, ph, backend=backend, moments=m).torque[0]
        assert np.linalg.norm(t) == pytest.approx(p.saturation_moment[0] * 0.01 * math.sin(theta))
        # rotating m by a small angle about t reduces the angle to the field
        dm = np.cross(t / np.linalg.norm(t), m[0]) * 1e-3
        new = m[0] + dm
        assert np.dot(new, b0) / np.linalg.norm(new) > np.dot(m[0], b0) / np.linalg.norm(m[0])


def test_saturation_caps_moment():
    p = Particles.from_material([A, A], MAGNETITE)
    pos = np.array([[0, 0, 0], [2.0 * A, 0, 0]])
    msat = p.saturation_moment[0]
    for mag in ("linear", "mutual"):
        m = compute_moments(pos, p, Physics(B0=(3.0, 0, 0), magnetization=mag))
        np.testing.assert_allclose(np.linalg.norm(m, axis=1), msat, rtol=1e-9)
    # linear law below saturation: m = χ B
    m = compute_moments(pos, p, Physics(B0=(1e-3, 0, 0), magnetization="linear"))
    assert m[0, 0] == pytest.approx(susceptibility(p)[0] * 1e-3)
    assert m[0, 0] < msat


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("axis", ["parallel", "perpendicular"])
@pytest.mark.parametrize("r_over_a", [2.0, 2.5, 4.0])
def test_two_sphere_mutual_induction_closed_form(backend, axis, r_over_a):
    """m = χB0/(1 − 2K a³/r³) along the line of centres, χB0/(1 + K a³/r³) across it."""
    b = 1e-3
    p = Particles.from_material([A, A], MAGNETITE)
    sep = [r_over_a * A, 0, 0]
    field = (b, 0, 0) if axis == "parallel" else (0, b, 0)
    ph = Physics(B0=field, magnetization="mutual", terms={"dipole", "field"})
    s = State.at_rest(np.array([[0, 0, 0], sep]))
    m = compute_forces(s, p, ph, backend=backend).moments
    k = p.susceptibility_factor[0]
    chi = susceptibility(p)[0]
    q = k / r_over_a**3
    expect = chi * b / (1 - 2 * q) if axis == "parallel" else chi * b / (1 + q)
    comp = 0 if axis == "parallel" else 1
    np.testing.assert_allclose(m[:, comp], expect, rtol=1e-8)
    assert m[0, comp] > chi * b if axis == "parallel" else m[0, comp] < chi * b


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_zero_net_force_on_symmetric_arrangement(backend):
    a = A
    d = 3.0 * a
    ring = [[d, 0, 0], [-d, 0, 0], [0, d, 0], [0, -d, 0], [0, 0, d], [0, 0, -d]]
    pos = np.array([[0, 0, 0]] + ring)
    p = Particles.from_material([a] * 7, MAGNETITE)
    ph = Physics(B0=(0.0, 0.0, 3.0), terms={"dipole", "vdw", "field"})
    f = compute_forces(State.at_rest(pos), p, ph, backend=backend).force
    assert np.abs(f[1:]).max() > 0
    np.testing.assert_allclose(f[0], 0.0, atol=1e-12 * np.abs(f[1:]).max())


def _rotation(seed=0):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_rotation_invariance(backend):
    p, s = _random_scene(n=40, seed=7, box=1.2e-6)
    grad = np.array([[0.3, 0.1, 0.0], [0.1, -0.2, 0.05], [0.0, 0.05, -0.1]])
    ph = Physics(B0=(0.5, 0.2, -0.1), gradient=grad, gravity=(0, -9.8, 0), friction=0.3,
                 dipole_cutoff=8e-7, vdw_cutoff=2e-7, magnetization="mutual")
    s = _with_history(p, s, ph)
    r0 = compute_forces(s, p, ph, backend=backend)
    rot = _rotation()
    s2 = s.copy()
    s2.positions = s.positions @ rot.T
    s2.velocities = s.velocities @ rot.T
    s2.omegas = s.omegas @ rot.T
    s2.contacts = ContactHistory(s.contacts.pairs, s.contacts.zeta @ rot.T, s.contacts.wall_zeta)
    s2.moments = s.moments @ rot.T
    ph2 = ph.replace(B0=rot @ ph.B0, gradient=rot @ grad @ rot.T, gravity=rot @ ph.gravity)
    r1 = compute_forces(s2, p, ph2, backend=backend)
    np.testing.assert_allclose(r1.force, r0.force @ rot.T, atol=1e-9 * np.abs(r0.force).max())
    np.testing.assert_allclose(r1.torque, r0.torque @ rot.T, atol=1e-9 * np.abs(r0.torque).max())


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_pure_rolling_has_no_slip_and_no_tangential_force(backend):
    a = A
    p = Particles.from_material([a, a], MAGNETITE)
    s = State.at_rest(np.array([[0, 0, 0], [0, 1.99 * a, 0]]))
    v = 1e-3
    s.velocities[1] = [v, 0, 0]
    s.omegas[1] = [0, 0, -v / a]     # rolls on the fixed sphere 0: contact point at rest
    ph = Physics(terms={"contact_normal", "contact_tangential"})
    r = compute_forces(s, p, ph, backend=backend, per_term=True)
    np.testing.assert_allclose(r.slip, 0.0, atol=1e-18)
    assert np.abs(r.per_term["contact_tangential"][0]).max() < 1e-30
    # sliding without rolling: tangential force opposes the slip of sphere 1
    s.omegas[1] = 0.0
    r = compute_forces(s, p, ph, backend=backend, per_term=True)
    assert r.per_term["contact_tangential"][0][1, 0] < 0


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_coulomb_cap(backend):
    p, s = _random_scene(n=40, seed=3, box=1.2e-6)
    ph = Physics(terms={"contact_normal", "contact_tangential"}, friction=0.1, normal_damping=0.0)
    s = _with_history(p, s, ph)
    s.contacts.zeta *= 1e3                 # far beyond the Coulomb limit
    r = compute_forces(s, p, ph, backend=backend, per_term=True)
    i, j = r.contacts.pairs.T
    rr = s.positions[i] - s.positions[j]
    d = np.linalg.norm(rr, axis=1)
    e_star = laws.effective_modulus(p.youngs_modulus[i], p.poisson_ratio[i],
                                    p.youngs_modulus[j], p.poisson_ratio[j])
    k_n = laws.hertz_stiffness(e_star, laws.effective_radius(p.radius[i], p.radius[j]))
    fn = k_n * (p.radius[i] + p.radius[j] - d) ** 1.5
    # reconstruct the capped tangential forces from the returned (capped) history
    k_t = ph.tangential_stiffness * laws.hertz_contact_stiffness(k_n, p.radius[i] + p.radius[j] - d)
    ft = np.linalg.norm(k_t[:, None] * r.contacts.zeta + 0 * r.slip, axis=1)
    assert np.all(ft <= 0.1 * fn * (1 + 1e-9) + 1e-6 * 0.1 * fn)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_wall_contact_equals_hertz_against_rigid_plane(backend):
    a = A
    p = Particles.from_material([a], MAGNETITE)
    xi = 0.01 * a
    s = State.at_rest([[0, 5 * a - a + xi, 0]])         # channel walls at y = ±5a
    ph = Physics(walls=Walls("channel", 10 * a), terms={"wall"}, normal_damping=0.0)
    f = compute_forces(s, p, ph, backend=backend).force[0]
    k = laws.hertz_stiffness(p.youngs_modulus[0] / (1 - p.poisson_ratio[0] ** 2), a)
    assert f[1] == pytest.approx(-k * xi**1.5, rel=1e-9)
    s = State.at_rest([[0, 0, 0]])
    assert np.abs(compute_forces(s, p, ph, backend=backend).force).max() == 0.0


def test_flow_field_and_spin():
    fl = Flow("poiseuille", 0.02, 1e-5, dim=3)
    y = np.linspace(-0.5e-5, 0.5e-5, 5)
    pos = np.stack([np.zeros(5), y, np.zeros(5)], axis=1)
    u = fl.velocity(pos)
    assert u[2, 0] == pytest.approx(2 * 0.02)
    assert u[0, 0] == pytest.approx(0.0, abs=1e-15)
    # Ω0 = ½ ∇×u: Ω_z = −½ ∂u_x/∂y, by finite differences
    h = 1e-9
    up = fl.velocity(pos + [0, h, 0])[:, 0]
    um = fl.velocity(pos - [0, h, 0])[:, 0]
    np.testing.assert_allclose(fl.spin(pos)[:, 2], -0.5 * (up - um) / (2 * h), rtol=1e-6, atol=1e-6)
    fl2 = Flow("poiseuille", 0.02, 1e-5, dim=2)
    assert fl2.velocity(pos)[2, 0] == pytest.approx(1.5 * 0.02)


def test_bad_parameters_name_the_field():
    with pytest.raises(ValueError, match="physics.magnetization"):
        Physics(magnetization="strong")
    with pytest.raises(ValueError, match="physics.terms"):
        Physics(terms={"dipole", "magic"})
    with pytest.raises(ValueError, match="walls.kind"):
        Physics(dim=2, walls=Walls("pipe", 1e-5))
    with pytest.raises(ValueError, match="flow.width"):
        Flow("poiseuille", 0.01)
    with pytest.raises(ValueError, match="Particles.radius"):
        Particles.from_material([-1e-7], MAGNETITE)
    with pytest.raises(ValueError, match="backend"):
        compute_forces(State.at_rest([[0, 0, 0]]), Particles.from_material([A], MAGNETITE),
                       Physics(), backend="fortran")


def test_dem_laws_evaluate_symbolically_with_casadi():
    """The DEM laws serve casadi symbols too (for the NMPC), with the same values."""
    from mrinav.symbolic import casadi_module
    ca = casadi_module()
    x = ca.SX.sym("x", 4)
    cases = [
        (laws.dipole_force_coeffs, [3e-7, 1e-15, 2e-15, 1.5e-30]),
        (laws.dipole_field_coeffs, [3e-7, 1e-15]),
        (laws.normal_contact_force, [4e7, 1e-6, 2e-9, 1e-3]),
        (laws.vdw_sphere_force, [2.3e-7, 1e-7, 1.2e-7, 3.3e-20]),
        (laws.saturation_scale, [3e-15, 2e-15]),
        (laws.hertz_contact_stiffness, [4e7, 2e-9]),
        (laws.coulomb_scale, [1e-9, 0.3, 2e-9]),
    ]
    for law, vals in cases:
        k = len(vals)
        args = [x[i] for i in range(k)]
        if law is laws.vdw_sphere_force:
            args = args + [0.4e-9]
            vals_np = vals + [0.4e-9]
        else:
            vals_np = vals
        out = law(*args)
        outs = out if isinstance(out, tuple) else (out,)
        fn = ca.Function("f", [x], list(outs))
        got = fn(vals + [0.0] * (4 - k))
        got = got if isinstance(got, (list, tuple)) else [got]
        ref = law(*[np.float64(v) for v in vals_np])
        ref = ref if isinstance(ref, tuple) else (ref,)
        for g, r in zip(got, ref):
            assert float(g) == pytest.approx(float(r), rel=1e-12), law.__name__
