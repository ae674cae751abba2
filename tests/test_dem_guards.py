"""Physics guards of the DEM engine: Maxwell's equations for the gradient tensor, coincident
and non-finite positions (direct use, scenes, checkpoints), and the van der Waals energy
inside the minimum gap (docs/physics.md §2, §6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrinav import laws
from mrinav.config import ConfigError
from mrinav.constants import MAGNETITE
from mrinav.dem import Particles, Physics, State, compute_forces, scanner_gradient
from mrinav.dem.guard import COINCIDENT_TOL, StepRefused, _scan_positions, check_positions, coincident_pair
from mrinav.dem.integrators import make_integrator
from mrinav.dem.model import complete_gradient, maxwell_violations
from mrinav.dem.scene import initial_positions, load_scene, sample_radii

A = 100e-9


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


# ---------------------------------------------------------------------------------------
# Maxwell: the gradient tensor
# ---------------------------------------------------------------------------------------


def test_non_maxwellian_gradient_is_refused_naming_the_entries():
    # the case: a scanner gradient entered as ∂B_z/∂y alone
    g = np.zeros((3, 3))
    g[2, 1] = 0.025
    with pytest.raises(ValueError) as e:
        Physics(B0=(0, 0, 3.0), gradient=g)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith("physics.gradient: a field gradient must be symmetric (∇×B = 0) "
                          "and traceless (∇·B = 0)")
    assert "G[1][2] = 0 ≠ G[2][1] = 0.025 T/m" in msg
    assert "did you mean [[0, 0, 0], [0, 0, 0.025], [0, 0.025, 0]] T/m?" in msg
    # a trace is named too, and its completion is the cylindrical z coil's −G/2 diagonal
    with pytest.raises(ValueError, match=r"trace G\[0\]\[0\] \+ G\[1\]\[1\] \+ G\[2\]\[2\] = 0\.04 T/m ≠ 0; "
                                         r"did you mean \[\[-0\.02, 0, 0\], \[0, -0\.02, 0\], \[0, 0, 0\.04\]\]"):
        Physics(B0=(0, 0, 3.0), gradient=np.diag([0.0, 0.0, 0.04]))
    # the scene refuses it as a one-line configuration error
    with pytest.raises(ConfigError, match=r"^field\.gradient = .*G\[0\]\[2\] = 0 ≠ G\[2\]\[0\] = 0\.4 T/m") as e:
        load_scene("chains-80", field={"gradient": [[0, 0, 0], [0, 0, 0], ["0.4 T/m", 0, 0]]})
    assert "\n" not in str(e.value)


def test_maxwell_tolerance_is_relative_to_the_norm():
    g = scanner_gradient((0.01, -0.02, 0.03), (0, 0, 3.0))
    # round-off far below 1e-9 |G| passes, 1e-8 |G| is refused
    ok = g.copy()
    ok[0, 1] += 1e-12 * np.linalg.norm(g)
    Physics(B0=(0, 0, 3.0), gradient=ok)
    bad = g.copy()
    bad[0, 1] += 1e-8 * np.linalg.norm(g)
    assert maxwell_violations(bad) and not maxwell_violations(ok)
    # a rotated physical tensor (R G Rᵀ in floating point) is accepted
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Physics(B0=q @ (0, 0, 3.0), gradient=q @ g @ q.T)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_completion_is_symmetric_traceless_and_keeps_the_given_entries(seed):
    rng = np.random.default_rng(seed)
    g = np.zeros((3, 3))
    g[rng.integers(3), rng.integers(3)] = rng.normal()
    g[rng.integers(3), rng.integers(3)] += rng.normal()
    c = complete_gradient(g)
    assert not maxwell_violations(c)
    for i in range(3):
        for j in range(3):
            if i != j and g[i, j] != 0 and g[j, i] == 0:
                assert c[i, j] == g[i, j]


@pytest.mark.parametrize("b0", [(0, 0, 3.0), (3.0, 0, 0), (0.4, -1.2, 2.5)])
def test_scanner_gradient_is_maxwellian_with_the_channel_force(b0):
    """For B0 along z: ∂B_z/∂x_k = G_k, ∂B_x/∂z = G_x, ∂B_y/∂z = G_y, ∂B_x/∂x = ∂B_y/∂y = −G_z/2;
    symmetric, traceless, Gᵀ b̂ = g, so a moment along B0 feels |m| g."""
    ch = np.array([0.011, -0.023, 0.037])
    g = scanner_gradient(ch, b0)
    u = _unit(b0)
    np.testing.assert_allclose(g, g.T, atol=1e-18)
    assert abs(np.trace(g)) < 1e-16
    np.testing.assert_allclose(g.T @ u, ch, rtol=1e-14, atol=1e-17)
    if b0 == (0, 0, 3.0):
        np.testing.assert_array_equal(g, [[-ch[2] / 2, 0, ch[0]], [0, -ch[2] / 2, ch[1]],
                                          [ch[0], ch[1], ch[2]]])
    # invariant under a rotation about b̂ of the transverse frame (no preferred axis)
    th = 0.7
    k = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    rot = np.eye(3) + math.sin(th) * k + (1 - math.cos(th)) * k @ k
    np.testing.assert_allclose(rot @ scanner_gradient(rot.T @ ch, b0) @ rot.T, g, atol=1e-17)
    # the engine's field force on a saturated sphere at the origin (moment along B0)
    p = Particles.from_material([A], MAGNETITE)
    ph = Physics.from_scanner(b0, ch, terms={"field"})
    for backend in ("numpy", "numba"):
        r = compute_forces(State.at_rest([[0.0, 0.0, 0.0]]), p, ph, backend=backend)
        np.testing.assert_allclose(r.force[0], p.saturation_moment[0] * ch, rtol=1e-12)


def test_lateral_scanner_gradient_pushes_z_moments_sideways():
    """The issue's case done right: channel G_y = ∂B_z/∂y with B0 along z gives the lateral
    force M_s V_m G_y ŷ on a z-moment (and F = ∇(m·B) by finite differences, m held fixed)."""
    gy = 0.045
    ph = Physics.from_scanner((0, 0, 3.0), (0, gy, 0), terms={"field"})
    p = Particles.from_material([A], MAGNETITE)
    m = np.array([[0.0, 0.0, p.saturation_moment[0]]])
    x0 = np.array([[1e-6, -2e-6, 0.5e-6]])
    for backend in ("numpy", "numba"):
        f = compute_forces(State.at_rest(x0), p, ph, backend=backend, moments=m).force[0]
        np.testing.assert_allclose(f, [0.0, m[0, 2] * gy, 0.0], rtol=1e-12, atol=1e-30)
    h = 1e-4
    fd = [(m[0] @ ph.field_at(x0 + h * e)[0] - m[0] @ ph.field_at(x0 - h * e)[0]) / (2 * h)
          for e in np.eye(3)[:, None, :]]
    np.testing.assert_allclose(fd, [0.0, m[0, 2] * gy, 0.0], rtol=1e-6, atol=1e-12 * m[0, 2] * gy)


def test_valid_tensors_give_bitwise_the_same_field_force_as_g_m():
    """F = Gᵀ m equals the former G m bit for bit for the exactly symmetric tensors of the
    shipped scenes and environments (the agglomerate-transport scene's ∂B_z/∂y = ∂B_y/∂z)."""
    sc = load_scene("agglomerate-transport")
    g = np.array(sc.field.gradient)
    assert np.array_equal(g, g.T)
    rng = np.random.default_rng(0)
    p = Particles.from_material(np.full(5, A), MAGNETITE)
    m = rng.normal(size=(5, 3)) * p.saturation_moment[0]
    s = State.at_rest(rng.normal(size=(5, 3)) * 1e-5)
    ph = Physics(B0=sc.field.B0, gradient=g, terms={"field"})
    for backend in ("numpy", "numba"):
        f = compute_forces(s, p, ph, backend=backend, moments=m).force
        np.testing.assert_array_equal(f, m @ g.T)


# ---------------------------------------------------------------------------------------
# Coincident and non-finite positions
# ---------------------------------------------------------------------------------------


def _three(a=A):
    return np.array([[0.0, 0, 0], [2.1 * a, 0, 0], [0, 2.1 * a, 0]])


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_coincident_spheres_are_refused_before_any_kernel(backend):
    part = Particles.from_material(np.full(3, A), MAGNETITE)
    ph = Physics(dim=3, B0=(0, 0, 3.0), terms=frozenset({"dipole", "vdw", "contact_normal"}))
    pos = _three()
    compute_forces(State.at_rest(pos), part, ph, backend=backend)     # apart: fine
    pos[2] = pos[0]
    with pytest.raises(StepRefused) as e:
        compute_forces(State.at_rest(pos), part, ph, backend=backend)
    assert e.value.rule == "coincident"
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith("spheres 0 and 2 are coincident (centres 0 m apart at [0.0, 0.0, 0.0] m, "
                          "within 1e-06 of the smaller radius 1e-07 m) at t = 0 s (rule 'coincident')")
    # closer than the tolerance counts too; just outside it does not
    pos[2] = pos[0] + [0.5 * COINCIDENT_TOL * A, 0, 0]
    with pytest.raises(StepRefused, match="spheres 0 and 2 are coincident"):
        compute_forces(State.at_rest(pos), part, ph, backend=backend)
    pos[2] = pos[0] + [0, 0, 2 * COINCIDENT_TOL * A]
    assert coincident_pair(pos, part.radius) is None
    compute_forces(State.at_rest(pos), part, ph, backend=backend)
    # without a pair term nothing divides by the distance: non-interacting spheres may coincide
    pos[2] = pos[0]
    r = compute_forces(State.at_rest(pos), part, ph.with_terms({"drag", "gravity"}), backend=backend)
    assert np.isfinite(r.force).all()


def test_coincidence_scan_finds_exactly_the_close_pairs_in_any_start_order():
    """The compiled scan agrees with the brute-force distance test on lattices (aligned with
    the axes, many equal coordinates), random clouds and duplicates, whatever order it starts
    from (the order cached between steps never changes the answer)."""
    rng = np.random.default_rng(7)
    lat = np.stack(np.meshgrid(*[np.arange(6)] * 3, indexing="ij"), -1).reshape(-1, 3) * 3 * A
    cases = [lat.astype(float), rng.uniform(0, 1e-5, (300, 3)), np.zeros((2, 3))]
    dup = lat.astype(float).copy()
    dup[100] = dup[17]
    near = rng.uniform(0, 1e-5, (300, 3))
    near[250] = near[3] + 0.3 * COINCIDENT_TOL * A * _unit([1, -2, 0.5])
    cases += [dup, near]
    for pos in cases:
        rad = np.full(len(pos), A)
        d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        expect = bool((d <= COINCIDENT_TOL * A).any())
        ref = coincident_pair(pos, rad)
        assert (ref is not None) == expect
        if ref is not None:
            assert d[ref[0], ref[1]] <= COINCIDENT_TOL * A and ref[0] < ref[1]
        for start in (np.arange(len(pos)), rng.permutation(len(pos))):
            order = start.astype(np.int64)
            assert _scan_positions(pos, rad, order, COINCIDENT_TOL, True) == (2 if expect else 0)
            assert sorted(order.tolist()) == list(range(len(pos)))


def test_non_finite_positions_refused_by_the_shared_check():
    pos = _three()
    pos[1, 2] = np.inf
    with pytest.raises(StepRefused, match=r"^1 of 3 particle positions are not finite at t = 2e-06 s "
                                          r"\(rule 'non-finite'\)") as e:
        check_positions(pos, np.full(3, A), t=2e-6)
    assert e.value.rule == "non-finite"


def test_scene_with_coincident_or_non_finite_positions_is_refused(tmp_path):
    base = {"dim": 3, "particles": {"count": 3, "radius": "100 nm"},
            "placement": {"kind": "explicit",
                          "positions": [[0, 0, 0], ["0.3 um", 0, 0], [0, 0, 0]]}}
    sc = load_scene(base)
    with pytest.raises(ConfigError, match=r"^placement: spheres 0 and 2 are coincident \(centres 0 m apart"):
        initial_positions(sc, sample_radii(sc))
    arr = np.array([[0, 0, 0], [3e-7, 0, 0], [np.nan, 0, 0]])
    np.save(tmp_path / "p.npy", arr)
    sc = load_scene({**base, "placement": {"kind": "file", "file": str(tmp_path / "p.npy")}})
    with pytest.raises(ConfigError, match=r"^placement: sphere 2 has a non-finite position \[nan, 0.0, 0.0\] m$"):
        initial_positions(sc, sample_radii(sc))


def test_checkpoint_with_coincident_spheres_is_refused_before_writing(tmp_path):
    from mrinav.dem.simulate import CHECKPOINT, simulate

    scene = {"name": "ck", "dim": 2, "t_end": "2 us", "seed": 3,
             "particles": {"count": 6, "radius": "200 nm"},
             "placement": {"size": ["6 um", "6 um", 0]}, "field": {"B0": ["3 T", 0, 0]},
             "output": {"frames": 5, "checkpoint_every": 1e6}}
    out = tmp_path / "run"

    def stop(k, state):
        if k == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        simulate(scene, out, frame_callback=stop, progress=False, write_pictures=False)
    ck = out / CHECKPOINT
    with np.load(ck) as z:
        arrays = {k: z[k] for k in z.files}
    pos = arrays["state__positions"]
    pos[4] = pos[1]

    def rewrite():
        with open(ck, "wb") as fh:
            np.savez(fh, **arrays)

    rewrite()
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(ConfigError, match=r"^--resume: .*checkpoint\.npz: spheres 1 and 4 are coincident"):
        simulate(scene, out, resume=True, progress=False, write_pictures=False)
    pos[4, 0] = np.nan
    rewrite()
    with pytest.raises(ConfigError, match=r"^--resume: .*: sphere 4 has non-finite positions"):
        simulate(scene, out, resume=True, progress=False, write_pictures=False)
    assert sorted(p.name for p in out.iterdir()) == before


# ---------------------------------------------------------------------------------------
# van der Waals energy inside the minimum gap
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("a_j", [A, 1.7 * A])
def test_vdw_energy_is_conjugate_to_the_force_inside_the_minimum_gap(a_j):
    """F = −dV/dr at every distance, including gaps below δ and overlaps, and V continuous at δ."""
    a_i, ham, delta = A, 3.3e-20, 0.4e-9
    r_d = a_i + a_j + delta
    for r in (r_d + 5 * delta, r_d + 0.3 * delta, r_d - 0.3 * delta, a_i + a_j, a_i + a_j - 2 * delta):
        h = 1e-3 * delta
        fd = -(laws.vdw_sphere_energy(r + h, a_i, a_j, ham, delta)
               - laws.vdw_sphere_energy(r - h, a_i, a_j, ham, delta)) / (2 * h)
        assert fd == pytest.approx(laws.vdw_sphere_force(r, a_i, a_j, ham, delta), rel=1e-4), r
    eps = 1e-6 * delta
    assert laws.vdw_sphere_energy(r_d - eps, a_i, a_j, ham, delta) == pytest.approx(
        laws.vdw_sphere_energy(r_d + eps, a_i, a_j, ham, delta), rel=1e-8)
    # beyond δ the energy is the Hamaker form itself, bit for bit
    r = r_d + 3 * delta
    s, d, p = (a_i + a_j) ** 2, (a_i - a_j) ** 2, 2 * a_i * a_j
    hamaker = -(ham / 6) * (p / (r * r - s) + p / (r * r - d) + np.log((r * r - s) / (r * r - d)))
    assert laws.vdw_sphere_energy(r, a_i, a_j, ham, delta) == hamaker


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_vdw_contact_collision_conserves_energy(backend):
    """Two spheres released 1 nm apart fall together under vdW and bounce on an undamped
    Hertz contact (deep inside δ): kinetic + vdW + contact energy stays constant (Newton–Euler,
    no drag), to 0.2 % of the largest kinetic energy. With the energy held constant inside δ
    (the former convention) the total drifted by 2.3 times that kinetic energy."""
    part = Particles.from_material([A, A], MAGNETITE)
    ph = Physics(dim=3, terms=frozenset({"vdw", "contact_normal"}), normal_damping=0.0,
                 contact_stiffness_scale=1e-3)
    s = State.at_rest([[0.0, 0, 0], [2 * A + 1e-9, 0, 0]])
    it = make_integrator("newton_euler", backend=backend)

    def total(st):
        e = compute_forces(st, part, ph, backend=backend, energies=True).energies
        kin = 0.5 * np.sum(part.mass[:, None] * st.velocities ** 2)
        return kin + e["vdw"] + e["contact_normal"], kin

    e0, _ = total(s)
    dt = 1e-11       # ~1000 steps per (softened) Hertz contact
    min_gap, kin_max, drift = np.inf, 0.0, 0.0
    for _ in range(3000):
        s = it.step(s, part, ph, dt)
        gap = np.linalg.norm(s.positions[1] - s.positions[0]) - 2 * A
        min_gap = min(min_gap, gap)
        e, kin = total(s)
        kin_max = max(kin_max, kin)
        drift = max(drift, abs(e - e0))
    assert min_gap < 0.0                       # the spheres touched (overlap, inside δ)
    assert np.linalg.norm(s.positions[1] - s.positions[0]) - 2 * A > 0.0    # and bounced
    assert kin_max > 0.0
    assert drift < 0.02 * kin_max
