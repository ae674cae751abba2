"""The compiled force path: the driver over the numba kernels; twin of :mod:`mrinav.dem.forces_ref`.

The laws are those of :mod:`mrinav.laws`, compiled once with the central jit options
(:mod:`mrinav.dem.compiled_laws`, :mod:`mrinav.jit`), so no formula is written twice. Python checks inputs, matches
the contact history and allocates outputs; the kernels write into preallocated arrays.

Kernels (each loops over particles or contacts with ``prange``, no write conflicts), in
:mod:`mrinav.dem.kernels_magnetic`, :mod:`mrinav.dem.kernels_pairs`,
:mod:`mrinav.dem.kernels_contacts` and :mod:`mrinav.dem.kernels_body`:

- :func:`external_moments` — saturated / linear moments in the external field;
- :func:`dipole_field_kernel` — Eq. 10's dipole sum (for the mutual-induction solve);
- :func:`pair_kernel` — dipole force and torque, van der Waals, contact counting, over the
  full neighbour list (each pair evaluated from both sides);
- :func:`pair_kernel_blocked` (neighbour list) and :func:`pair_kernel_uniform` (all
  pairs) — the fast path when every moment is equal (saturated / linear in a uniform field,
  equal particles) and vdW is off: geometry-only dipole force, no torques; the blocked one
  evaluates the law on blocks of pairs in a vectorisable loop. ``FAST_PATHS = False``
  switches the fast paths off (for old-against-new measurements);
- :func:`contact_kernel` + :func:`scatter_contacts` — Hertz normal and tangential
  spring-damper per touching pair with history, then a serial scatter-add;
- :func:`wall_kernel` — particle–wall contacts (channel planes or pipe);
- :func:`one_body_kernel` — external-field force and torque, Stokes drag in the local flow,
  gravity and buoyancy.

Conventions are those documented in :mod:`mrinav.dem.forces_ref`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from mrinav import laws
from mrinav.jit import jit
from mrinav.dem.geometry import match_history
from mrinav.dem.magnetics import solve_mutual, susceptibility
from mrinav.dem.model import ContactHistory, ForceResult, Particles, Physics, State
from mrinav.dem.terms import MAGNETIC_TERMS, PAIR_TERMS, POTENTIAL_TERMS, REGISTRY, TERMS, switches
from mrinav.dem.neighbors import NeighborList
from mrinav.dem.kernels_magnetic import (external_moments, dipole_field_kernel, reduce_buffers, reduce_into_first)
from mrinav.dem.kernels_pairs import (pair_kernel, pair_kernel_uniform, pair_kernel_blocked, uniform_work)
from mrinav.dem.kernels_contacts import (collect_contacts, offsets, rows_equal, contact_kernel, scatter_contacts, wall_kernel)
from mrinav.dem.kernels_body import (one_body_kernel)

FLOW_CODES = {"none": 0, "uniform": 1}

#: Use the specialised kernels (equal-moment pair kernel, ...) where they apply. False
#: runs the general kernels everywhere (the same results to round-off; kept selectable so
#: the benchmark can measure old against new in one run: ``mrinav bench dem --general``).
FAST_PATHS = True
WALL_CODES = {"none": 0, "channel": 1, "pipe": 2}


# ---------------------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------------------


@jit
def _merge_history(old_pairs, old_zeta, pairs, zeta):
    """zeta[k] = old_zeta of the same pair in ``old_pairs`` (both sorted by (i, j)), else 0."""
    p = 0
    m = old_pairs.shape[0]
    for k in range(pairs.shape[0]):
        i = pairs[k, 0]
        j = pairs[k, 1]
        while p < m and (old_pairs[p, 0] < i or (old_pairs[p, 0] == i and old_pairs[p, 1] < j)):
            p += 1
        if p < m and old_pairs[p, 0] == i and old_pairs[p, 1] == j:
            zeta[k, 0] = old_zeta[p, 0]
            zeta[k, 1] = old_zeta[p, 1]
            zeta[k, 2] = old_zeta[p, 2]
        else:
            zeta[k, 0] = 0.0
            zeta[k, 1] = 0.0
            zeta[k, 2] = 0.0


@jit
def _is_sorted_pairs(pairs):
    for k in range(1, pairs.shape[0]):
        a0 = pairs[k - 1, 0]
        b0 = pairs[k, 0]
        if a0 > b0 or (a0 == b0 and pairs[k - 1, 1] >= pairs[k, 1]):
            return False
    return True


def _match_history(prev: ContactHistory, pairs: np.ndarray, n: int) -> np.ndarray:
    """Compiled twin of :func:`mrinav.dem.geometry.match_history` for sorted pair lists
    (a merge); falls back to it if the previous pairs are not sorted."""
    if prev is None or prev.pairs.shape[0] == 0 or pairs.shape[0] == 0:
        return np.zeros((pairs.shape[0], 3))
    old = np.ascontiguousarray(prev.pairs, dtype=np.int64)
    if old.ndim != 2 or not _is_sorted_pairs(old):
        return match_history(prev, pairs, n)
    zeta = np.empty((pairs.shape[0], 3))
    _merge_history(old, np.ascontiguousarray(prev.zeta, dtype=np.float64), pairs, zeta)
    return zeta


def n_tasks() -> int:
    """Number of parallel chunks of the pair kernels: numba's thread count."""
    return max(1, int(numba.get_num_threads()))


_BUFFERS: dict = {}


def _buffers(nch: int, n: int):
    """Per-chunk accumulation buffers [nch, n, 3] (reused between calls; kernels zero them)."""
    key = (nch, n)
    if key not in _BUFFERS:
        if len(_BUFFERS) > 4:
            _BUFFERS.clear()
        _BUFFERS[key] = (np.empty((nch, n, 3)), np.empty((nch, n, 3)))
    return _BUFFERS[key]


def flow_code(physics: Physics) -> int:
    """Integer code of the flow for the kernels (0 none, 1 uniform, 2 channel, 3 pipe).

    The linear flows (``shear``, ``extension``) have code 0: the compiled one-body kernels
    see no flow and :func:`add_linear_flow_drag` / the overdamped update add it in NumPy.
    """
    fl = physics.flow
    if fl.kind == "poiseuille":
        return 2 if physics.dim == 2 else 3
    if fl.linear:
        return 0
    return FLOW_CODES[fl.kind]


def add_linear_flow_drag(pos, particles: Particles, physics: Physics, t: float, force, torque) -> None:
    """Add the drag of a linear flow, ``λ_f 6πηa u(x)`` and ``λ_m 8πηa³ Ω0``, to ``force``
    and ``torque`` [N, 3] in place (the kernels computed the drag in still fluid)."""
    a = particles.radius
    u = physics.flow.velocity(pos, t)
    w0 = physics.flow.spin(pos, t)
    force += physics.lambda_f * laws.stokes_drag(u, a[:, None], physics.viscosity)
    torque += physics.lambda_m * laws.rotational_drag(w0, a[:, None], physics.viscosity)


def _particle_constants(particles: Particles, nl: NeighborList | None) -> tuple:
    """``(M_s V_m [N], χ [N], largest radius)`` of ``particles``, cached on the neighbour list
    of a run (the same Particles object from step to step; a small run's step is dominated
    by such per-call Python work)."""
    cached = getattr(nl, "particle_cache", None) if nl is not None else None
    if cached is not None and cached[0] is particles:
        return cached[1]
    consts = (particles.saturation_moment, susceptibility(particles),
              float(np.max(particles.radius)) if particles.n else 0.0)
    if nl is not None:
        nl.particle_cache = (particles, consts)
    return consts


def list_cutoff(particles: Particles, physics: Physics, amax: float | None = None) -> float:
    """Neighbour-list cutoff [m]: the largest cutoff of the pair terms in use (inf = all pairs).
    ``amax``: the largest radius, if known."""
    if amax is None:
        amax = float(np.max(particles.radius)) if particles.n else 0.0
    rc = 2.0 * amax
    on = switches(physics.terms)
    if on.dipole:
        rc = max(rc, physics.dipole_cutoff)
    if on.vdw:
        rc = max(rc, physics.vdw_cutoff + 2.0 * amax)
    return rc


def moments_numba(positions, particles: Particles, physics: Physics, warm=None,
                  neighbors: NeighborList | None = None) -> np.ndarray:
    """Moments [N, 3] A·m² for ``physics.magnetization`` (compiled twin of ``compute_moments``)."""
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    n = pos.shape[0]
    out = np.empty((n, 3))
    if physics.magnetization == "mutual" and switches(physics.terms).dipole:
        nl = neighbors or NeighborList()
        nl.update(pos, list_cutoff(particles, physics))
        rc2 = physics.dipole_cutoff ** 2

        bounds = nl.bounds(n, n_tasks() if dipole_field_kernel.use_parallel(n) else 1)
        buf = np.empty((bounds.size - 1, n, 3))

        def field_fn(m):
            b = np.zeros((n, 3))
            dipole_field_kernel(n, pos, np.ascontiguousarray(m), nl.start, nl.index, nl.all_pairs,
                                 bounds, rc2, buf)
            reduce_buffers(n, bounds, buf, b)
            return b
        return solve_mutual(pos, particles, physics, field_fn, warm=warm)
    uniform = physics.uniform_field
    if neighbors is not None:
        neighbors.moments_equal = None      # unknown unless cached below
    if uniform and neighbors is not None:
        # a uniform field gives position-independent moments: reuse them between steps
        key = (physics.magnetization, tuple(physics.B0), id(particles), n)
        cached = getattr(neighbors, "moment_cache", None)
        if cached is not None and cached[0] == key and cached[2] is particles:
            neighbors.moments_equal = cached[3]
            return cached[1]            # read-only, shared between steps
    msat, chi, _ = _particle_constants(particles, neighbors)
    external_moments(n, pos, physics.B0, physics.gradient, msat, chi, physics.magnetization == "saturated", out)
    if uniform and neighbors is not None:
        equal = bool(n > 0 and rows_equal(out))
        shared = out.copy()
        shared.flags.writeable = False
        neighbors.moment_cache = (key, shared, particles, equal)
        neighbors.moments_equal = equal
    return out


_UNIFORM_WORK: dict = {}


def _uniform_work(chunks: int) -> np.ndarray:
    """The work array of :func:`pair_kernel_uniform` for ``chunks`` chunks (kept per count:
    the kernel overwrites it before reading)."""
    w = _UNIFORM_WORK.get(chunks)
    if w is None:
        w = _UNIFORM_WORK[chunks] = uniform_work(chunks)
    return w


def compute_forces_numba(state: State, particles: Particles, physics: Physics, *,
                         per_term: bool = False, energies: bool = False, damping: bool = True,
                         neighbors: NeighborList | None = None, moments=None) -> ForceResult:
    """Compiled twin of :func:`mrinav.dem.forces_ref.compute_forces_ref` (same arguments)."""
    pos = np.ascontiguousarray(state.positions, dtype=np.float64)
    vel = np.ascontiguousarray(state.velocities, dtype=np.float64)
    om = np.ascontiguousarray(state.omegas, dtype=np.float64)
    n = pos.shape[0]
    terms = physics.terms
    nl = neighbors if neighbors is not None else NeighborList()
    magnetic = not MAGNETIC_TERMS.isdisjoint(terms)
    own_moments = moments is None
    moments_equal = None        # whether all moments are equal (None: not known yet)
    if moments is None:
        moments = (moments_numba(pos, particles, physics, warm=state.moments, neighbors=nl)
                   if magnetic else np.zeros((n, 3)))
        moments_equal = getattr(nl, "moments_equal", None) if magnetic else None
    mom = np.ascontiguousarray(moments, dtype=np.float64)

    if per_term:
        parts = {}
        total = None
        for name in TERMS:
            if name not in terms:
                continue
            r = compute_forces_numba(state, particles, physics.with_terms({name}),
                                     energies=energies, damping=damping, neighbors=nl,
                                     moments=mom)
            parts[name] = (r.force, r.torque)
            if total is None:
                total = r
                total.energies = dict(r.energies or {})
                total.force = r.force.copy()
                total.torque = r.torque.copy()
            else:
                total.force += r.force
                total.torque += r.torque
                if energies:
                    total.energies.update(r.energies)
                kind = REGISTRY[name].kind
                if kind == "contact":
                    total.contacts, total.slip = r.contacts, r.slip
                if kind == "wall":
                    total.contacts.wall_zeta, total.wall_slip = r.contacts.wall_zeta, r.wall_slip
                total.max_overlap = max(total.max_overlap, r.max_overlap)
        if total is None:
            total = compute_forces_numba(state, particles, physics, energies=energies,
                                         damping=damping, neighbors=nl, moments=mom)
        full = compute_forces_numba(state, particles, physics, damping=damping, neighbors=nl,
                                    moments=mom)
        full.per_term = parts
        full.energies = total.energies if energies else None
        return full

    force = np.zeros((n, 3))
    torque = np.zeros((n, 3))
    a = particles.radius
    en = {}

    on = switches(terms)
    # pair terms (skipped entirely when no pair term is on)
    pair_terms = not PAIR_TERMS.isdisjoint(terms)
    do_dip = on.dipole
    do_vdw = on.vdw
    ncont = np.zeros(n, dtype=np.int64)
    rc_dip2 = physics.dipole_cutoff ** 2 if math.isfinite(physics.dipole_cutoff) else np.inf
    ebuf = np.zeros((1, 2))
    if pair_terms:
        nl.update(pos, list_cutoff(particles, physics, _particle_constants(particles, nl)[2]))
        bounds = nl.bounds(n, n_tasks() if pair_kernel.use_parallel(n) else 1)
        nch = bounds.size - 1
        if nch == 1:
            # one chunk: the kernel accumulates straight into the (still zero) outputs
            fbuf, tbuf = force.reshape(1, n, 3), torque.reshape(1, n, 3)
        else:
            fbuf, tbuf = _buffers(nch, n)
        ebuf = np.zeros((nch, 2))
        # equal moments without torques or vdW: the geometry-only kernel (same law)
        uniform = (FAST_PATHS and do_dip and not do_vdw and physics.magnetization != "mutual"
                   and n > 0 and (moments_equal if moments_equal is not None
                                  else rows_equal(mom)))
        if uniform:
            if nch > 1:
                # chunk 0 accumulates into the force array itself (the kernel zeroes it),
                # the others are added to it afterwards: half the reduction work
                fbuf = np.empty((nch, n, 3))
            if nl.all_pairs:
                pair_kernel_uniform(n, pos, mom[0].copy(), a, nl.start, nl.index, True,
                                     bounds, rc_dip2, energies, fbuf, ebuf, ncont, _uniform_work(nch))
            else:
                pair_kernel_blocked(n, pos, mom[0].copy(), a, nl.start, nl.index, nl.rows(),
                                     bounds, rc_dip2, energies, fbuf, ebuf, ncont)
            if nch > 1:
                reduce_into_first(n, bounds, fbuf)
                force = fbuf[0]
        else:
            pair_kernel(n, pos, mom, a, particles.hamaker, nl.start, nl.index, nl.all_pairs,
                         bounds, do_dip, rc_dip2, do_vdw, physics.vdw_cutoff,
                         physics.vdw_min_gap, physics.hamaker_scale, energies, fbuf, tbuf, ebuf,
                         ncont, physics.magnetization == "mutual")
        if nch > 1 and not uniform:
            reduce_buffers(n, bounds, fbuf, force)
            reduce_buffers(n, bounds, tbuf, torque)
    if energies:
        if do_dip:
            en["dipole"] = float(ebuf[:, 0].sum())
        if do_vdw:
            en["vdw"] = float(ebuf[:, 1].sum())

    # contacts
    offs = np.empty(n + 1, dtype=np.int64)
    k = int(offsets(ncont, offs))
    pairs = np.empty((k, 2), dtype=np.int64)
    if k:
        collect_contacts(n, pos, a, nl.start, nl.index, nl.all_pairs, offs, pairs)
        order = np.lexsort((pairs[:, 1], pairs[:, 0]))
        pairs = np.ascontiguousarray(pairs[order])
    zeta_prev = _match_history(state.contacts, pairs, n)
    zeta_new = zeta_prev.copy()
    slip = np.zeros((k, 3))
    max_overlap = 0.0
    do_n = on.contact_normal
    do_t = on.contact_tangential
    friction = -1.0 if physics.friction is None else float(physics.friction)
    zn = physics.normal_damping if damping else 0.0
    zt = physics.tangential_damping if damping else 0.0
    if k:
        fc = np.empty((k, 3))
        tci = np.empty((k, 3))
        tcj = np.empty((k, 3))
        e_c = np.empty(k)
        rel = np.empty(k)
        contact_kernel(k, pairs, zeta_prev, pos, vel, om, a, particles.mass,
                        particles.youngs_modulus, particles.poisson_ratio,
                        physics.contact_stiffness_scale, zn, physics.tangential_stiffness, zt,
                        friction, do_n, do_t, fc, tci, tcj, zeta_new, slip, e_c, rel)
        max_overlap = float(rel.max())
        if do_n or do_t:
            scatter_contacts(pairs, fc, tci, tcj, force, torque)
        if energies and do_n:
            en["contact_normal"] = float(e_c.sum())
    elif energies and do_n:
        en["contact_normal"] = 0.0

    # walls
    wall_zeta = wall_slip = None
    if on.wall:
        if physics.walls.kind != "none":
            wall_zeta = np.zeros((n, 3))
            wall_slip = np.zeros((n, 3))
            prev = state.contacts.wall_zeta
            zprev = (np.ascontiguousarray(prev) if prev is not None and prev.shape == (n, 3)
                     else np.zeros((n, 3)))
            e_w = np.empty(n)
            rel = np.empty(n)
            wall_kernel(n, pos, vel, om, a, particles.mass, particles.youngs_modulus,
                         particles.poisson_ratio, WALL_CODES[physics.walls.kind],
                         0.5 * physics.walls.width, physics.contact_stiffness_scale, zn,
                         physics.tangential_stiffness, zt, friction, zprev, force, torque,
                         wall_zeta, wall_slip, e_w, rel)
            max_overlap = max(max_overlap, float(rel.max()) if n else 0.0)
            if energies:
                en["wall"] = float(e_w.sum())
        elif energies:
            en["wall"] = 0.0

    # one-body terms
    do_field = on.field
    if (FAST_PATHS and do_field and own_moments and not energies
            and physics.magnetization != "mutual" and physics.uniform_field):
        # moments computed here along a uniform B0: (m·∇)B = 0 and m × B0 = 0 (to round-off)
        do_field = False
    do_drag = on.drag
    do_grav = on.gravity
    if do_field or do_drag or do_grav:
        e_f = np.zeros(n)
        e_g = np.zeros(n)
        half = 1.0 if physics.magnetization == "saturated" else 0.5
        width = physics.flow.width if math.isfinite(physics.flow.width) else 1.0
        one_body_kernel(n, pos, vel, om, mom, a, particles.density, physics.B0, physics.gradient,
                         do_field, do_drag, do_grav, flow_code(physics),
                         physics.flow.mean_speed_at(state.t), width, physics.viscosity,
                         physics.lambda_f, physics.lambda_m, physics.fluid_density,
                         physics.gravity, force, torque, e_f, e_g, half)
        if do_drag and physics.flow.linear:
            add_linear_flow_drag(pos, particles, physics, state.t, force, torque)
        if energies:
            if do_field:
                en["field"] = float(e_f.sum())
            if do_grav:
                en["gravity"] = float(e_g.sum())

    if physics.dim == 2:
        force[:, 2] = 0.0
        torque[:, :2] = 0.0
    if energies:
        for name in POTENTIAL_TERMS:
            if name in terms:
                en.setdefault(name, 0.0)
    return ForceResult(force=force, torque=torque, moments=mom, per_term=None,
                       energies=en if energies else None,
                       contacts=ContactHistory(pairs, zeta_new, wall_zeta), slip=slip,
                       wall_slip=wall_slip, max_overlap=max_overlap)



from mrinav.jit import refresh_cache  # noqa: E402

refresh_cache(globals(), ("mrinav.laws", "mrinav.jit", "mrinav.dem.compiled_laws", "mrinav.dem.magnetics", "mrinav.dem.geometry"))
