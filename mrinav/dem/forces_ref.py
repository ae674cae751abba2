"""NumPy reference implementation of every force term (the test oracle of the kernels).

Readable, vectorised over an all-pairs list (O(N²) memory in chunks of pairs), no
neighbour list. Each formula is a function of :mod:`mrinav.laws`; this module only does the
geometry (pair vectors, unit normals, lever arms) and sums. One function per registered
term (:data:`mrinav.dem.terms.REGISTRY`, the term's ``reference``) computes that term alone
from a :class:`TermContext`, which computes the shared pair and contact geometry once.

Sign conventions: for a pair (i, j), ``r = r_i − r_j``, ``n = r/|r|`` (from j to i). The
overlap is ``ξ = a_i + a_j − |r|`` (Eq. 13 corrected), its rate ``ξ̇ = −(v_i − v_j)·n``.
The slip of i relative to j at the contact point is
``v_s = v_i − v_j + a_i n×ω_i + a_j n×ω_j`` (Eq. 16, with the sign that makes pure rolling
slip-free), tangential part ``v_t = v_s − (v_s·n) n``. The tangential force on i is
``F_t = −(k_t ζ + b_t v_t)`` (Eq. 18), on j ``−F_t``; the torque on each is
``−a n × F_t`` (lever arm ``∓a n`` to the contact point). ζ is projected onto the current
tangent plane every evaluation and rescaled with the Coulomb cap when it applies.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from mrinav import laws

from mrinav.dem.geometry import cross, match_history, wall_geometry
from mrinav.dem.geometry import dot as _dot
from mrinav.dem.magnetics import compute_moments, dipole_fields_ref
from mrinav.dem.model import ContactHistory, ForceResult, Particles, Physics, State
from mrinav.dem.terms import MAGNETIC_TERMS, PAIR_TERMS, POTENTIAL_TERMS, REGISTRY, TERMS


def tangential_contact(n, zeta, slip, k_t, b_t, f_n, friction):
    """Tangential spring-damper with Coulomb cap on K contacts (Eq. 18).

    Parameters
    ----------
    n : [K, 3] unit normals; zeta : [K, 3] m (history); slip : [K, 3] m/s (tangential slip)
    k_t, b_t : [K] N/m, N·s/m; f_n : [K] N normal force; friction : float or None

    Returns
    -------
    force [K, 3] N on i, zeta [K, 3] m (projected, capped)
    """
    zeta = zeta - _dot(zeta, n)[:, None] * n
    f_t = laws.tangential_spring_force(k_t[:, None], b_t[:, None], zeta, slip)
    if friction is not None:
        s = laws.coulomb_scale(np.sqrt(_dot(f_t, f_t)), friction, f_n)
        f_t = f_t * s[:, None]
        zeta = zeta * s[:, None]
    return f_t, zeta


def _zero(n):
    return np.zeros((n, 3)), np.zeros((n, 3))


# ---------------------------------------------------------------------------------------
# The terms' twins (one function per registered term, mrinav.dem.terms.REGISTRY)
# ---------------------------------------------------------------------------------------


class TermContext:
    """What the twins read, and the shared geometry they compute once (lazily).

    Attributes
    ----------
    state, particles, physics : the arguments of :func:`compute_forces_ref`
    damping : bool
    moments : [N, 3] A·m²
    out : dict name -> (force [N, 3], torque [N, 3]) — each twin writes its own term's
    energies : dict name -> J — each potential twin writes its own term's
    """

    def __init__(self, state: State, particles: Particles, physics: Physics, damping: bool,
                 moments: np.ndarray):
        self.state, self.particles, self.physics = state, particles, physics
        self.damping = damping
        self.moments = moments
        n = state.positions.shape[0]
        self.n = n
        self.out = {name: _zero(n) for name in TERMS}
        self.energies = {name: 0.0 for name in POTENTIAL_TERMS}
        self._pairs = None
        self._contacts = None
        self._normal = None
        self.slip = np.zeros((0, 3))
        self.wall_zeta = self.wall_slip = None
        self.wall_overlap = 0.0

    def pairs(self):
        """``(i, j, d, n)`` of every pair i < j (when a pair term is on; else empty):
        centre distance [m] and unit normal from j to i."""
        if self._pairs is None:
            pos = self.state.positions
            on = not PAIR_TERMS.isdisjoint(self.physics.terms)
            ii, jj = np.triu_indices(self.n if on else 0, 1)
            if ii.size:
                r = pos[ii] - pos[jj]
                d = np.sqrt(_dot(r, r))
                self._pairs = (ii, jj, d, r / d[:, None])
            else:
                self._pairs = (ii, jj, np.zeros(0), np.zeros((0, 3)))
        return self._pairs

    def contacts(self):
        """``(pairs [K, 2], ξ [K] m, normals [K, 3], ζ of the history [K, 3] m)`` of the
        touching pairs."""
        if self._contacts is None:
            a = self.particles.radius
            ii, jj, d, nrm = self.pairs()
            if ii.size:
                xi_all = a[ii] + a[jj] - d
                touch = xi_all > 0.0
                pairs = np.stack([ii[touch], jj[touch]], axis=1).astype(np.int64)
                xi, cn = xi_all[touch], nrm[touch]
            else:
                pairs = np.zeros((0, 2), dtype=np.int64)
                xi = np.zeros(0)
                cn = np.zeros((0, 3))
            zeta_prev = match_history(self.state.contacts, pairs, self.n)
            self._contacts = (pairs, xi, cn, zeta_prev)
            self.zeta_new = zeta_prev.copy()
            self.slip = np.zeros((pairs.shape[0], 3))
        return self._contacts

    def normal_contact(self):
        """``(f_n [K] N, k_lin [K] N/m, m* [K] kg, k_n [K])`` of the touching pairs (Eq. 17)."""
        if self._normal is None:
            p, ph = self.particles, self.physics
            pairs, xi, cn, _ = self.contacts()
            ci, cj = pairs[:, 0], pairs[:, 1]
            a = p.radius
            e_star = laws.effective_modulus(p.youngs_modulus[ci], p.poisson_ratio[ci],
                                            p.youngs_modulus[cj], p.poisson_ratio[cj])
            r_star = laws.effective_radius(a[ci], a[cj])
            k_n = ph.contact_stiffness_scale * laws.hertz_stiffness(e_star, r_star)
            m_eff = p.mass[ci] * p.mass[cj] / (p.mass[ci] + p.mass[cj])
            k_lin = laws.hertz_contact_stiffness(k_n, xi)
            dv = self.state.velocities[ci] - self.state.velocities[cj]
            zn = ph.normal_damping if self.damping else 0.0
            b_n = laws.contact_damping_coefficient(zn, m_eff, k_lin)
            xi_dot = -_dot(dv, cn)
            f_n = laws.normal_contact_force(k_n, b_n, xi, xi_dot)
            self._normal = (f_n, k_lin, m_eff, k_n, dv)
        return self._normal


def field_term(c: TermContext) -> None:
    """Force ∇(m·B) = Gᵀ m and torque m × B of the external field (Eqs. 8-9)."""
    ph, m = c.physics, c.moments
    b = ph.field_at(c.state.positions)
    f, t = c.out["field"]
    f[:] = m @ ph.gradient                                 # ∇(m·B) = Gᵀ m = G m  (Eq. 8)
    t[:] = cross(m, b)                                     # m × B          (Eq. 9)
    half = 0.5 if ph.magnetization != "saturated" else 1.0
    c.energies["field"] = float(-half * np.sum(_dot(m, b)))


def drag_term(c: TermContext) -> None:
    """Stokes drag and torque in the local flow (Eqs. 19-22)."""
    ph, st, a = c.physics, c.state, c.particles.radius
    f, t = c.out["drag"]
    u = ph.flow.velocity(st.positions, st.t)
    w0 = ph.flow.spin(st.positions, st.t)
    f[:] = ph.lambda_f * laws.stokes_drag(u - st.velocities, a[:, None], ph.viscosity)
    t[:] = ph.lambda_m * laws.rotational_drag(w0 - st.omegas, a[:, None], ph.viscosity)


def gravity_term(c: TermContext) -> None:
    """Weight minus buoyancy (Eq. 23)."""
    p, ph = c.particles, c.physics
    a = p.radius
    f, _ = c.out["gravity"]
    f[:] = laws.buoyant_weight((4.0 / 3.0) * np.pi * a[:, None] ** 3, p.density[:, None],
                               ph.fluid_density, ph.gravity[None, :])
    c.energies["gravity"] = float(-np.sum(f * c.state.positions))


def dipole_term(c: TermContext) -> None:
    """Dipole-dipole force within the cutoff (Eqs. 10-11); torques with mutual induction."""
    ph, m = c.physics, c.moments
    ii, jj, d, nrm = c.pairs()
    if not ii.size:
        return
    sel = d < ph.dipole_cutoff
    i_, j_, d_, n_ = ii[sel], jj[sel], d[sel], nrm[sel]
    mi, mj = m[i_], m[j_]
    mir, mjr, mimj = _dot(mi, n_), _dot(mj, n_), _dot(mi, mj)
    c_mj, c_mi, c_r = laws.dipole_force_coeffs(d_, mir, mjr, mimj)
    fij = c_mj[:, None] * mj + c_mi[:, None] * mi + c_r[:, None] * n_
    # torques m_i × B_j(at i) and m_j × B_i(at j)
    bj_r, bj_m = laws.dipole_field_coeffs(d_, mjr)
    bi_r, bi_m = laws.dipole_field_coeffs(d_, mir)      # field of i at j: same r̂ up to sign²
    b_at_i = bj_r[:, None] * n_ + bj_m[:, None] * mj
    b_at_j = bi_r[:, None] * n_ + bi_m[:, None] * mi
    f, t = c.out["dipole"]
    np.add.at(f, i_, fij)
    np.add.at(f, j_, -fij)
    if ph.magnetization == "mutual":
        # saturated / linear moments stand for moments along the local field, whose
        # body torque m × B_local is 0: the dipole torque is dropped for them (see
        # mrinav.dem.magnetics, "Body torques")
        np.add.at(t, i_, cross(mi, b_at_i))
        np.add.at(t, j_, cross(mj, b_at_j))
    c.energies["dipole"] = float(np.sum(laws.dipole_pair_energy(d_, mir, mjr, mimj)))


def vdw_term(c: TermContext) -> None:
    """Van der Waals sphere-sphere attraction, held at the minimum gap (Eqs. 24-25)."""
    p, ph = c.particles, c.physics
    a = p.radius
    ii, jj, d, nrm = c.pairs()
    if not ii.size:
        return
    gap = d - a[ii] - a[jj]
    sel = gap < ph.vdw_cutoff
    i_, j_, d_, n_ = ii[sel], jj[sel], d[sel], nrm[sel]
    ham = ph.hamaker_scale * np.sqrt(p.hamaker[i_] * p.hamaker[j_])
    fr = laws.vdw_sphere_force(d_, a[i_], a[j_], ham, ph.vdw_min_gap)
    f, _ = c.out["vdw"]
    np.add.at(f, i_, fr[:, None] * n_)
    np.add.at(f, j_, -fr[:, None] * n_)
    c.energies["vdw"] = float(np.sum(laws.vdw_sphere_energy(d_, a[i_], a[j_], ham, ph.vdw_min_gap)))


def contact_normal_term(c: TermContext) -> None:
    """Hertz normal contact with damping between touching spheres (Eq. 17)."""
    pairs, xi, cn, _ = c.contacts()
    if not xi.size:
        return
    f_n, _, _, k_n, _ = c.normal_contact()
    ci, cj = pairs[:, 0], pairs[:, 1]
    f, _ = c.out["contact_normal"]
    np.add.at(f, ci, f_n[:, None] * cn)
    np.add.at(f, cj, -f_n[:, None] * cn)
    c.energies["contact_normal"] = float(np.sum(laws.hertz_energy(k_n, xi)))


def contact_tangential_term(c: TermContext) -> None:
    """Tangential spring-damper with history and Coulomb cap (Eqs. 15, 16, 18)."""
    ph, a, om = c.physics, c.particles.radius, c.state.omegas
    pairs, xi, cn, zeta_prev = c.contacts()
    if not xi.size:
        return
    f_n, k_lin, m_eff, _, dv = c.normal_contact()
    ci, cj = pairs[:, 0], pairs[:, 1]
    vs = dv + a[ci, None] * cross(cn, om[ci]) + a[cj, None] * cross(cn, om[cj])
    slip_t = vs - _dot(vs, cn)[:, None] * cn
    k_t = ph.tangential_stiffness * k_lin
    zt = ph.tangential_damping if c.damping else 0.0
    b_t = laws.contact_damping_coefficient(zt, m_eff, k_t)
    f_t, c.zeta_new = tangential_contact(cn, zeta_prev, slip_t, k_t, b_t, f_n, ph.friction)
    c.slip = slip_t
    f, t = c.out["contact_tangential"]
    np.add.at(f, ci, f_t)
    np.add.at(f, cj, -f_t)
    np.add.at(t, ci, -a[ci, None] * cross(cn, f_t))
    np.add.at(t, cj, -a[cj, None] * cross(cn, f_t))


def wall_term(c: TermContext) -> None:
    """Hertz and tangential contact of each sphere with the channel or pipe wall."""
    p, ph, st = c.particles, c.physics, c.state
    if ph.walls.kind == "none":
        return
    n, a, vel, om = c.n, p.radius, st.velocities, st.omegas
    c.wall_zeta = wall_zeta = np.zeros((n, 3))
    c.wall_slip = wall_slip = np.zeros((n, 3))
    overlap, wn = wall_geometry(st.positions, a, ph.walls)
    w = overlap > 0.0
    if not np.any(w):
        return
    c.wall_overlap = float(np.max(overlap[w] / a[w]))
    idx = np.nonzero(w)[0]
    xi_w, n_w = overlap[w], wn[w]
    e_star = laws.wall_effective_modulus(p.youngs_modulus[w], p.poisson_ratio[w])
    k_n = ph.contact_stiffness_scale * laws.hertz_stiffness(e_star, a[w])
    k_lin = laws.hertz_contact_stiffness(k_n, xi_w)
    zn = ph.normal_damping if c.damping else 0.0
    b_n = laws.contact_damping_coefficient(zn, p.mass[w], k_lin)
    f_n = laws.normal_contact_force(k_n, b_n, xi_w, -_dot(vel[w], n_w))
    vs = vel[w] + a[w, None] * cross(n_w, om[w])
    slip = vs - _dot(vs, n_w)[:, None] * n_w
    k_t = ph.tangential_stiffness * k_lin
    zt = ph.tangential_damping if c.damping else 0.0
    b_t = laws.contact_damping_coefficient(zt, p.mass[w], k_t)
    prev = st.contacts.wall_zeta
    zprev = prev[w] if prev is not None and prev.shape == (n, 3) else np.zeros_like(n_w)
    f_t, zw = tangential_contact(n_w, zprev, slip, k_t, b_t, f_n, ph.friction)
    f, t = c.out["wall"]
    f[idx] = f_n[:, None] * n_w + f_t
    t[idx] = -a[w, None] * cross(n_w, f_t)
    wall_zeta[idx] = zw
    wall_slip[idx] = slip
    c.energies["wall"] = float(np.sum(laws.hertz_energy(k_n, xi_w)))


def _twin(term) -> Callable:
    module, _, name = term.reference.partition(":")
    if module != __name__:
        raise KeyError(f"term {term.name!r}: its twin {term.reference} is not a force twin")
    return globals()[name]


#: The twin of every force term of the registry (the noise is drawn by the integrators).
TWINS = {name: _twin(t) for name, t in REGISTRY.items() if t.kind != "noise"}


# ---------------------------------------------------------------------------------------
# Reference compute_forces
# ---------------------------------------------------------------------------------------


def compute_forces_ref(state: State, particles: Particles, physics: Physics, *,
                       per_term: bool = False, energies: bool = False,
                       damping: bool = True, moments: np.ndarray | None = None) -> ForceResult:
    """All force terms of ``physics.terms`` on every particle (NumPy reference): the twin
    of every term in ``physics.terms`` (:data:`TWINS`, in registry order), summed.

    Parameters
    ----------
    state : State — positions, velocities, omegas [N, 3]; ``state.contacts`` holds ζ.
    particles : Particles
    physics : Physics
    per_term : also return each term's (force, torque).
    energies : also return each potential term's energy [J].
    damping : include the contact dampers (off in the overdamped integrator, where the
        fluid drag dominates and velocities are not independent variables).
    moments : [N, 3] A·m² to use instead of computing them.

    Returns
    -------
    ForceResult
    """
    pos = state.positions
    n = pos.shape[0]
    terms = physics.terms
    if moments is None:
        moments = (compute_moments(pos, particles, physics, warm=state.moments)
                   if not MAGNETIC_TERMS.isdisjoint(terms) else np.zeros((n, 3)))
    c = TermContext(state, particles, physics, damping, moments)
    for name in TERMS:
        if name in terms and name in TWINS:
            TWINS[name](c)
    pairs, xi, _, _ = c.contacts()
    a = particles.radius
    max_overlap = float(np.max(xi / np.minimum(a[pairs[:, 0]], a[pairs[:, 1]]))) if xi.size else 0.0
    max_overlap = max(max_overlap, c.wall_overlap)

    # -- 2-D: keep motion in the plane ----------------------------------------------------
    if physics.dim == 2:
        for f, t in c.out.values():
            f[:, 2] = 0.0
            t[:, :2] = 0.0

    force = np.zeros((n, 3))
    torque = np.zeros((n, 3))
    for name in TERMS:
        if name in terms:
            force += c.out[name][0]
            torque += c.out[name][1]
    return ForceResult(
        force=force, torque=torque, moments=moments,
        per_term={k: v for k, v in c.out.items() if k in terms} if per_term else None,
        energies={k: v for k, v in c.energies.items() if k in terms} if energies else None,
        contacts=ContactHistory(pairs, c.zeta_new, c.wall_zeta), slip=c.slip, wall_slip=c.wall_slip,
        max_overlap=max_overlap)


def dipole_fields(positions, moments, cutoff=np.inf):
    """Alias of :func:`mrinav.dem.magnetics.dipole_fields_ref` [N, 3] T."""
    return dipole_fields_ref(positions, moments, cutoff)
