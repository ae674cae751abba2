"""A compiled multi-step loop over the engine's kernels, for small scenes stepped many times.

One call of :func:`advance_kernel` takes ``n_steps`` steps of an integrator inside numba: the
moments (:func:`mrinav.dem.kernels_magnetic.external_moments`), the pair terms over all
pairs (:func:`mrinav.dem.kernels_pairs.pair_kernel`, or the equal-moment
:func:`~mrinav.dem.kernels_pairs.pair_kernel_uniform` where the driver would take it), the
contacts with their history (:func:`~mrinav.dem.kernels_contacts.collect_contacts`, the
compiled history merge, :func:`~mrinav.dem.kernels_contacts.contact_kernel`,
:func:`~mrinav.dem.kernels_contacts.scatter_contacts`), walls, the one-body terms and the
update of the method (:func:`~mrinav.dem.kernels_body.overdamped_update`,
:func:`~mrinav.dem.kernels_body.drag_exact_update`, or Newton–Euler's semi-implicit Euler).
It calls the serial builds of the same kernels the Python driver
(:func:`mrinav.dem.kernels.compute_forces_numba`) calls, in the same order and with the same
arguments, so no law is written here and the result is the Python path's: its twin is a loop
of :meth:`mrinav.dem.integrators.Integrator.step` (``tests/test_dem_multistep.py`` compares
them, with Brownian motion and contacts, to 1e-12 relative).

What it leaves out (:func:`unsupported` names it; callers then use the Python path):
mutual induction, linear flows (``shear``, ``extension``), pulsatile flow, the implicit,
inertial-overdamped and rigid integrators, more than :data:`MAX_PARTICLES` spheres (the
pair loop is over all pairs, O(N²)). The per-step check of coincident spheres
(:func:`mrinav.dem.guard.check_positions`) is replaced by a check that the state stays
finite after every step (coincident spheres give non-finite forces): the step is then
refused with rule ``non-finite``.

Brownian random numbers are drawn by the caller, in Python, from its ``numpy.random.Generator``,
as ``standard_normal((n_steps, 2, N, 3))`` — the same numbers, in the same order, that the
Python integrators draw step by step (two ``(N, 3)`` draws per step), so both paths give the
same trajectory for the same generator state.
"""

from __future__ import annotations

import math
import types

import numba
import numpy as np

from mrinav.constants import K_B
from mrinav.jit import OPTIONS, jit, refresh_cache
from mrinav.dem.kernels import _merge_history, FAST_PATHS, WALL_CODES, flow_code
from mrinav.dem.kernels_magnetic import external_moments
from mrinav.dem.kernels_pairs import pair_kernel, pair_kernel_uniform
from mrinav.dem.kernels_contacts import (collect_contacts, offsets, rows_equal, contact_kernel,
                                         scatter_contacts, wall_kernel)
from mrinav.dem.compiled_laws import stokes as law_stokes, rot_drag as law_rot_drag
from mrinav.dem.kernels_body import one_body_kernel, overdamped_update, drag_exact_update
from mrinav.dem.model import ContactHistory, Particles, Physics, State

def _no_nrt(kernel):
    """A build of ``kernel`` (a :class:`mrinav.jit.Dual` or a jit dispatcher) with the same
    options as its serial build but without numba's reference-counting runtime (NRT), for
    calls from the loop below: the loop and everything it calls allocate nothing, and with
    NRT every array argument and view costs atomic reference-count updates (the navigation
    core's measurement, docs/environments.md). Same source, same options otherwise, so the
    same arithmetic. Falls back to the serial build if this numba lacks the option."""
    disp = getattr(kernel, "serial", kernel)
    if not _NRT_OPTION or not hasattr(disp, "py_func"):
        return disp
    f = disp.py_func
    twin = types.FunctionType(f.__code__, f.__globals__, f.__name__ + "_multistep", f.__defaults__, f.__closure__)
    twin.__qualname__ = f.__qualname__ + "_multistep"
    # counted as this module's by refresh_cache below, which drops the twins' disk cache when
    # a module they inline (the laws, the kernels' sources) changes
    twin.__module__ = __name__
    opts = {k: v for k, v in disp.targetoptions.items() if k not in ("parallel", "_nrt", "nopython")}
    return numba.njit(_nrt=False, **opts)(twin)


try:
    from numba.core.cpu import CPUTargetOptions
    _NRT_OPTION = hasattr(CPUTargetOptions, "_nrt")
except ImportError:        # pragma: no cover
    _NRT_OPTION = False

_external_moments = _no_nrt(external_moments)
_pair_kernel = _no_nrt(pair_kernel)
_pair_kernel_uniform = _no_nrt(pair_kernel_uniform)
_collect_contacts = _no_nrt(collect_contacts)
_contact_kernel = _no_nrt(contact_kernel)
_wall_kernel = _no_nrt(wall_kernel)
_one_body_kernel = _no_nrt(one_body_kernel)
_overdamped_update = _no_nrt(overdamped_update)
_drag_exact_update = _no_nrt(drag_exact_update)
_offsets = _no_nrt(offsets)
_rows_equal = _no_nrt(rows_equal)
_scatter_contacts = _no_nrt(scatter_contacts)
_merge = _no_nrt(_merge_history)

#: Integrators the compiled loop implements (code passed to the kernel).
METHODS = {"overdamped": 0, "drag_exact": 1, "newton_euler": 2}
#: Largest scene the loop takes (its pair loop is over all pairs).
MAX_PARTICLES = 512

# flags (bool array) and float parameters (float array) of the kernel, by index
F_DIP, F_VDW, F_NORMAL, F_TANG, F_WALL, F_FIELD, F_DRAG, F_GRAV, F_BROWN, F_DIM2, F_FAST, F_SAT = range(12)
(P_VISC, P_LAMF, P_LAMM, P_RHOF, P_RCDIP2, P_VDWCUT, P_VDWGAP, P_HAMSCALE, P_KSCALE, P_ZN, P_KAPPA,
 P_ZT, P_FRICTION, P_HALF, P_VBAR, P_WIDTH, P_KT) = range(17)

#: Kernel status codes.
OK, NON_FINITE, CAPACITY = 0, 1, 2
# control arrays of the kernel, by index
I_STEPS, I_METHOD, I_FLOW, I_WALL, I_K, I_STATUS, I_TAKEN = range(7)
C_T, C_DT, C_OVERLAP = range(3)


@(numba.njit(_nrt=False, **OPTIONS) if _NRT_OPTION else jit)
def _finite(a):
    for i in range(a.shape[0]):
        for k in range(a.shape[1]):
            if not math.isfinite(a[i, k]):
                return False
    return True


def _loop(ictl, ctl, pos, vel, om, mom, hist_pairs, hist_zeta, wall_zeta, rad, mass, inertia,
          density, hamaker, msat, chi, young, poisson, b0, grad, gvec, flags, par, noise,
          start, index, bounds, ebuf, ncont, offs, force, torque, fbuf, tbuf, e_f, e_g, x, v, w, nv, nw,
          m0, empty_noise, pairs_b, zeta_p, zeta_b, slip, fc, tci, tcj, e_c, rel, wz_new, wslip, e_w, relw):
    """Take ``ictl[I_STEPS]`` steps of ``ctl[C_DT]`` [s] from time ``ctl[C_T]`` and the state
    ``pos, vel, om`` [N, 3] (SI; updated in place, with the moments ``mom`` [N, 3] A·m²).

    ``hist_pairs`` [Kmax, 2] int64 and ``hist_zeta`` [Kmax, 3] m hold the contact history
    (sorted pairs; the first ``ictl[I_K]`` rows), ``wall_zeta`` [N, 3] m the wall history;
    ``noise`` [≥ steps, 2, N, 3] standard normal draws (Brownian term; else any shape).
    ``ictl`` = (steps, method, flow code, wall code, K, status, steps taken), ``ctl`` = (t,
    dt, the last step's largest overlap ξ/a); the kernel writes K, status, steps taken, t
    and the overlap. Status :data:`OK`, :data:`NON_FINITE` (the state after a step was not
    finite: the state is the last finite one) or :data:`CAPACITY` (more than Kmax contacts).
    Everything in place; nothing is returned.
    """
    n = pos.shape[0]
    n_steps = ictl[I_STEPS]
    method = ictl[I_METHOD]
    flow_code = ictl[I_FLOW]
    wall_code = ictl[I_WALL]
    dt = ctl[C_DT]
    do_dip = flags[F_DIP]
    do_vdw = flags[F_VDW]
    do_n = flags[F_NORMAL]
    do_t = flags[F_TANG]
    do_wall = flags[F_WALL] and wall_code != 0
    do_field = flags[F_FIELD]
    do_drag = flags[F_DRAG]
    do_grav = flags[F_GRAV]
    brown = flags[F_BROWN]
    dim2 = flags[F_DIM2]
    fast = flags[F_FAST]
    saturated = flags[F_SAT]
    uniform_field = True
    for a in range(3):
        for b in range(3):
            if grad[a, b] != 0.0:
                uniform_field = False
    damping = method != 0                     # the overdamped step turns contact dampers off
    zn = par[P_ZN] if damping else 0.0
    zt = par[P_ZT] if damping else 0.0
    # the driver skips the field term for moments along a uniform B0 (force and torque 0)
    if fast and do_field and uniform_field:
        do_field = False
    magnetic = do_dip or flags[F_FIELD]
    half = 1.0 if saturated else 0.5
    pair_terms = do_dip or do_vdw or do_n or do_t
    kmax = hist_pairs.shape[0]
    bounds[0] = 0
    bounds[1] = n
    pairs = hist_pairs
    zeta = hist_zeta
    k_old = ictl[I_K]
    t = ctl[C_T]
    max_overlap = 0.0
    moments_equal = False
    if magnetic and uniform_field:
        # position-independent moments: once per call (the driver caches them likewise)
        _external_moments(pos, b0, grad, msat, chi, saturated, mom)
        moments_equal = n > 0 and _rows_equal(mom)
    amp_od = math.sqrt(2.0 * par[P_KT] / dt)
    status = OK
    taken = 0
    swapped = False
    for s in range(n_steps):
        if magnetic and not uniform_field:
            _external_moments(pos, b0, grad, msat, chi, saturated, mom)
            moments_equal = n > 0 and _rows_equal(mom)
        elif not magnetic:
            mom[:, :] = 0.0
        force[:, :] = 0.0
        torque[:, :] = 0.0
        ncont[:] = 0
        if pair_terms:
            ebuf[0, 0] = 0.0
            ebuf[0, 1] = 0.0
            if fast and do_dip and not do_vdw and n > 0 and moments_equal:
                m0[0] = mom[0, 0]
                m0[1] = mom[0, 1]
                m0[2] = mom[0, 2]
                _pair_kernel_uniform(pos, m0, rad, start, index, True, bounds, par[P_RCDIP2],
                                     False, fbuf, ebuf, ncont)
            else:
                _pair_kernel(pos, mom, rad, hamaker, start, index, True, bounds, do_dip,
                             par[P_RCDIP2], do_vdw, par[P_VDWCUT], par[P_VDWGAP],
                             par[P_HAMSCALE], False, fbuf, tbuf, ebuf, ncont, False)
        # contacts
        k = _offsets(ncont, offs)
        if k > kmax:
            status = CAPACITY
            break
        max_overlap = 0.0
        if k > 0:
            new_pairs = pairs_b[:k]
            zp = zeta_p[:k]
            zeta_new = zeta_b[:k]
            sl = slip[:k]
            _collect_contacts(pos, rad, start, index, True, offs, new_pairs)
            zp[:, :] = 0.0
            if k_old > 0:
                _merge(pairs[:k_old], zeta[:k_old], new_pairs, zp)
            for q in range(k):
                for c in range(3):
                    zeta_new[q, c] = zp[q, c]
            sl[:, :] = 0.0
            fck = fc[:k]
            tcik = tci[:k]
            tcjk = tcj[:k]
            relk = rel[:k]
            _contact_kernel(new_pairs, zp, pos, vel, om, rad, mass, young, poisson,
                            par[P_KSCALE], zn, par[P_KAPPA], zt, par[P_FRICTION], do_n, do_t,
                            fck, tcik, tcjk, zeta_new, sl, e_c[:k], relk)
            for q in range(k):
                if relk[q] > max_overlap:
                    max_overlap = relk[q]
            if do_n or do_t:
                _scatter_contacts(new_pairs, fck, tcik, tcjk, force, torque)
        if do_wall:
            wz_new[:, :] = 0.0
            wslip[:, :] = 0.0
            _wall_kernel(pos, vel, om, rad, mass, young, poisson, wall_code, par[P_HALF],
                         par[P_KSCALE], zn, par[P_KAPPA], zt, par[P_FRICTION], wall_zeta,
                         force, torque, wz_new, wslip, e_w, relw)
            for i in range(n):
                if relw[i] > max_overlap:
                    max_overlap = relw[i]
        if do_field or do_drag or do_grav:
            _one_body_kernel(pos, vel, om, mom, rad, density, b0, grad, do_field, do_drag,
                             do_grav, flow_code, par[P_VBAR], par[P_WIDTH], par[P_VISC],
                             par[P_LAMF], par[P_LAMM], par[P_RHOF], gvec, force, torque,
                             e_f, e_g, half)
        if dim2:
            for i in range(n):
                force[i, 2] = 0.0
                torque[i, 0] = 0.0
                torque[i, 1] = 0.0
        # the update of the method
        if method == 0:
            if brown:
                for i in range(n):
                    for c in range(3):
                        nv[i, c] = amp_od * noise[s, 0, i, c]
                        nw[i, c] = amp_od * noise[s, 1, i, c]
                _overdamped_update(pos, force, torque, rad, par[P_VISC], par[P_LAMF],
                                   par[P_LAMM], flow_code, par[P_VBAR], par[P_WIDTH], dt, dim2,
                                   nv, nw, x, v, w)
            else:
                _overdamped_update(pos, force, torque, rad, par[P_VISC], par[P_LAMF],
                                   par[P_LAMM], flow_code, par[P_VBAR], par[P_WIDTH], dt, dim2,
                                   empty_noise, empty_noise, x, v, w)
        elif method == 1:
            _drag_exact_update(pos, vel, om, force, torque, rad, mass, inertia, par[P_VISC],
                               par[P_LAMF], par[P_LAMM], flow_code, par[P_VBAR], par[P_WIDTH],
                               dt, dim2, x, v, w)
        else:
            for i in range(n):
                sf = 0.0
                st = 0.0
                if brown:
                    gam = par[P_LAMF] * law_stokes(1.0, rad[i], par[P_VISC])
                    gam_r = par[P_LAMM] * law_rot_drag(1.0, rad[i], par[P_VISC])
                    sf = math.sqrt(2.0 * gam * par[P_KT] / dt)
                    st = math.sqrt(2.0 * gam_r * par[P_KT] / dt)
                for c in range(3):
                    f = force[i, c]
                    tq = torque[i, c]
                    if brown:
                        f = f + sf * noise[s, 0, i, c]
                        tq = tq + st * noise[s, 1, i, c]
                    v[i, c] = vel[i, c] + f / mass[i] * dt
                    w[i, c] = om[i, c] + tq / inertia[i] * dt
                    x[i, c] = pos[i, c] + v[i, c] * dt
            if dim2:
                for i in range(n):
                    x[i, 2] = 0.0
                    v[i, 2] = 0.0
                    w[i, 0] = 0.0
                    w[i, 1] = 0.0
        if not (_finite(x) and _finite(v) and _finite(w)):
            status = NON_FINITE
            break
        for i in range(n):
            for c in range(3):
                pos[i, c] = x[i, c]
                vel[i, c] = v[i, c]
                om[i, c] = w[i, c]
        # the new history: ζ advanced by the slip (stepping.advance_history); swap buffers
        if k > 0:
            for q in range(k):
                for c in range(3):
                    zeta_b[q, c] = zeta_b[q, c] + slip[q, c] * dt
            pairs, pairs_b = pairs_b, pairs
            zeta, zeta_b = zeta_b, zeta
            swapped = not swapped
        k_old = k
        if do_wall:
            for i in range(n):
                for c in range(3):
                    wall_zeta[i, c] = wz_new[i, c] + wslip[i, c] * dt
        t = t + dt
        taken += 1
    if swapped:
        # the history ended in the scratch buffers: copy it to the caller's
        for q in range(k_old):
            for c in range(2):
                hist_pairs[q, c] = pairs[q, c]
            for c in range(3):
                hist_zeta[q, c] = zeta[q, c]
    ictl[I_K] = k_old
    ictl[I_STATUS] = status
    ictl[I_TAKEN] = taken
    ctl[C_T] = t
    ctl[C_OVERLAP] = max_overlap


#: The compiled loop: no NRT (it and its callees allocate nothing; the caller passes scratch).
advance_kernel = (numba.njit(_nrt=False, **OPTIONS) if _NRT_OPTION else jit)(_loop)


def unsupported(method: str, particles: Particles, physics: Physics) -> str | None:
    """Why the compiled loop cannot run this case (None if it can)."""
    if method not in METHODS:
        return f"integrator {method!r} (the compiled loop has {', '.join(METHODS)})"
    if particles.n > MAX_PARTICLES:
        return f"{particles.n} particles (the compiled loop's all-pairs loop takes at most {MAX_PARTICLES})"
    if physics.magnetization == "mutual" and "dipole" in physics.terms:
        return "mutual induction (an iterative solve per step)"
    fl = physics.flow
    if fl.linear:
        return f"linear flow {fl.kind!r} (added in NumPy by the driver)"
    if fl.kind != "none" and fl.pulsatile_amplitude != 0.0:
        return "pulsatile flow"
    if method == "drag_exact" and "brownian" in physics.terms:
        return "Brownian motion with drag_exact (refused by the integrator)"
    if method == "drag_exact" and "drag" not in physics.terms:
        return "drag_exact without the drag term (refused by the integrator)"
    return None


class MultiStep:
    """The compiled loop for one scene (constants packed once); :meth:`advance` steps a State.

    ``method``: ``overdamped``, ``drag_exact`` or ``newton_euler``; ``physics``: the physics
    the integrator would get (its ``B0``, ``gradient`` are replaced per call by
    :meth:`advance`'s ``b0``, ``grad`` when given). Raises ``ValueError`` naming what the loop
    does not implement (:func:`unsupported`).
    """

    def __init__(self, method: str, particles: Particles, physics: Physics):
        why = unsupported(method, particles, physics)
        if why is not None:
            raise ValueError(f"compiled loop: {why} is not implemented; use the Python integrators")
        from mrinav.dem.magnetics import susceptibility

        self.method = method
        self.code = METHODS[method]
        self.particles = p = particles
        self.physics = ph = physics
        terms = set(ph.terms)
        if method == "overdamped":
            force_terms = terms - {"drag", "brownian"}
        elif method == "drag_exact":
            force_terms = terms - {"drag"}
        else:
            force_terms = terms - {"brownian"}
        self.brownian = "brownian" in terms
        flags = np.zeros(12, dtype=np.bool_)
        flags[F_DIP] = "dipole" in force_terms
        flags[F_VDW] = "vdw" in force_terms
        flags[F_NORMAL] = "contact_normal" in force_terms
        flags[F_TANG] = "contact_tangential" in force_terms
        flags[F_WALL] = "wall" in force_terms
        flags[F_FIELD] = "field" in force_terms
        flags[F_DRAG] = "drag" in force_terms
        flags[F_GRAV] = "gravity" in force_terms
        flags[F_BROWN] = self.brownian
        flags[F_DIM2] = ph.dim == 2
        flags[F_FAST] = FAST_PATHS
        flags[F_SAT] = ph.magnetization == "saturated"
        self.flags = flags
        par = np.zeros(17)
        par[P_VISC] = ph.viscosity
        par[P_LAMF] = ph.lambda_f
        par[P_LAMM] = ph.lambda_m
        par[P_RHOF] = ph.fluid_density
        par[P_RCDIP2] = ph.dipole_cutoff ** 2 if math.isfinite(ph.dipole_cutoff) else np.inf
        par[P_VDWCUT] = ph.vdw_cutoff
        par[P_VDWGAP] = ph.vdw_min_gap
        par[P_HAMSCALE] = ph.hamaker_scale
        par[P_KSCALE] = ph.contact_stiffness_scale
        par[P_ZN] = ph.normal_damping
        par[P_KAPPA] = ph.tangential_stiffness
        par[P_ZT] = ph.tangential_damping
        par[P_FRICTION] = -1.0 if ph.friction is None else float(ph.friction)
        par[P_HALF] = 0.5 * ph.walls.width
        par[P_VBAR] = ph.flow.mean_speed_at(0.0)
        par[P_WIDTH] = ph.flow.width if math.isfinite(ph.flow.width) else 1.0
        par[P_KT] = K_B * ph.temperature
        self.par = par
        self.flow_code = int(flow_code(ph))
        self.wall_code = int(WALL_CODES[ph.walls.kind])
        self.gvec = np.ascontiguousarray(ph.gravity, dtype=np.float64)
        c = np.ascontiguousarray
        self._arrays = (c(p.radius, float), c(p.mass, float), c(p.inertia, float), c(p.density, float),
                        c(p.hamaker, float), c(p.saturation_moment, float), c(susceptibility(p), float),
                        c(p.youngs_modulus, float), c(p.poisson_ratio, float))
        n = p.n
        # persistent kernel arguments (the same objects on every call: mrinav.jit.Bound)
        self.kmax = n * (n - 1) // 2 if n <= 64 else 16 * n
        self._pos, self._vel, self._om, self._mom = (np.zeros((n, 3)) for _ in range(4))
        self._pairs = np.zeros((max(self.kmax, 1), 2), dtype=np.int64)
        self._zeta = np.zeros((max(self.kmax, 1), 3))
        self._wz = np.zeros((n, 3))
        self._b0 = np.zeros(3)
        self._grad = np.zeros((3, 3))
        self._ictl = np.zeros(7, dtype=np.int64)
        self._ictl[I_METHOD] = self.code
        self._ictl[I_FLOW] = self.flow_code
        self._ictl[I_WALL] = self.wall_code
        self._ctl = np.zeros(3)
        self.noise = np.zeros((0, 2, n, 3))
        km = max(self.kmax, 1)
        force, torque = np.zeros((n, 3)), np.zeros((n, 3))
        # scratch of the loop (it allocates nothing): start, index, bounds, ebuf, ncont, offs,
        # force, torque and their [1, N, 3] views, e_f, e_g, x, v, w, nv, nw, m0, empty noise,
        # pairs_b, zeta_p, zeta_b, slip, fc, tci, tcj, e_c, rel, wz_new, wslip, e_w, relw
        self._scratch = (np.zeros(1, np.int64), np.zeros(1, np.int64), np.zeros(2, np.int64), np.zeros((1, 2)),
                         np.zeros(n, np.int64), np.zeros(n + 1, np.int64), force, torque,
                         force.reshape(1, n, 3), torque.reshape(1, n, 3), np.zeros(n), np.zeros(n),
                         *(np.zeros((n, 3)) for _ in range(5)), np.zeros(3), np.zeros((0, 3)),
                         np.zeros((km, 2), np.int64), *(np.zeros((km, 3)) for _ in range(6)), np.zeros(km),
                         np.zeros(km), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n), np.zeros(n))
        self._bind()

    def _bind(self):
        from mrinav.jit import Bound
        self._call = Bound(advance_kernel, self._ictl, self._ctl, self._pos, self._vel, self._om, self._mom,
                           self._pairs, self._zeta, self._wz, *self._arrays, self._b0, self._grad, self.gvec,
                           self.flags, self.par, self.noise, *self._scratch)

    def noise_shape(self, n_steps: int) -> tuple:
        """Shape of the standard-normal draws :meth:`advance` needs for ``n_steps`` steps."""
        return (int(n_steps), 2, self.particles.n, 3) if self.brownian else (0, 2, self.particles.n, 3)

    def draw_noise(self, rng: np.random.Generator, n_steps: int) -> np.ndarray:
        """Fill the kernel's noise buffer with ``rng.standard_normal(noise_shape(n_steps))``
        (in place, no allocation once the buffer is large enough); returns the draws."""
        shape = self.noise_shape(n_steps)
        if shape[0] > self.noise.shape[0]:
            self.noise = np.zeros(shape)
            self._bind()
        out = self.noise[:shape[0]]
        rng.standard_normal(out=out)
        return out

    def advance(self, state: State, n_steps: int, dt: float, b0=None, grad=None, noise=None):
        """``n_steps`` steps of ``dt`` [s] from ``state``; returns ``(new State, status,
        max_overlap, steps_taken)``. ``b0`` [3] T, ``grad`` [3, 3] T/m: the field (default the
        physics'). With Brownian motion on, ``noise`` is ``standard_normal(noise_shape(n_steps))``
        or None when :meth:`draw_noise` has just filled the buffer. On status
        :data:`NON_FINITE` the returned state is the last finite one."""
        ph = self.physics
        n_steps = int(n_steps)
        if self.brownian:
            if noise is not None:
                if noise.shape != self.noise_shape(n_steps):
                    raise ValueError(f"noise: Brownian motion needs standard normal draws of shape "
                                     f"{self.noise_shape(n_steps)}, got {noise.shape}")
                if noise.base is not self.noise and noise is not self.noise:
                    if n_steps > self.noise.shape[0]:
                        self.noise = np.zeros(self.noise_shape(n_steps))
                        self._bind()
                    self.noise[:n_steps] = noise
            elif self.noise.shape[0] < n_steps:
                raise ValueError("noise: Brownian motion is on; pass the draws or call draw_noise first")
        self._b0[:] = ph.B0 if b0 is None else b0
        self._grad[:] = ph.gradient if grad is None else grad
        self._pos[:] = state.positions
        self._vel[:] = state.velocities
        self._om[:] = state.omegas
        if state.moments is not None and np.shape(state.moments) == self._pos.shape:
            self._mom[:] = state.moments
        hist = state.contacts
        k = hist.pairs.shape[0]
        if k > self.kmax:
            raise ValueError(f"compiled loop: {k} contacts exceed its buffer of {self.kmax}")
        self._pairs[:k] = hist.pairs
        self._zeta[:k] = hist.zeta
        if hist.wall_zeta is not None and np.shape(hist.wall_zeta) == self._wz.shape:
            self._wz[:] = hist.wall_zeta
        else:
            self._wz[:] = 0.0
        ic, c = self._ictl, self._ctl
        ic[I_STEPS] = n_steps
        ic[I_K] = k
        c[C_T] = state.t
        c[C_DT] = dt
        self._call()
        if ic[I_STATUS] == CAPACITY:
            raise ValueError(f"compiled loop: more contacts than its buffer of {self.kmax}")
        k = int(ic[I_K])
        walls = bool(self.flags[F_WALL]) and self.wall_code != 0
        new = State(float(c[C_T]), self._pos.copy(), self._vel.copy(), self._om.copy(), self._mom.copy(),
                    ContactHistory(self._pairs[:k].copy(), self._zeta[:k].copy(),
                                   self._wz.copy() if walls else None))
        return new, int(ic[I_STATUS]), float(c[C_OVERLAP]), int(ic[I_TAKEN])


refresh_cache(globals(), ("mrinav.laws", "mrinav.jit", "mrinav.dem.compiled_laws", "mrinav.dem.kernels",
                          "mrinav.dem.kernels_magnetic", "mrinav.dem.kernels_pairs",
                          "mrinav.dem.kernels_contacts", "mrinav.dem.kernels_body"))

__all__ = ["METHODS", "MAX_PARTICLES", "OK", "NON_FINITE", "advance_kernel", "unsupported", "MultiStep"]
