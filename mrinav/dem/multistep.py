"""A compiled multi-step loop over the engine's kernels, for small scenes stepped many times.

One call of :func:`advance_kernel` takes ``n_steps`` steps of an integrator inside numba: the
moments (:func:`mrinav.dem.kernels_magnetic.external_moments`), the pair terms over all
pairs or, when every pair term has a finite reach, over a Verlet neighbour list
(:func:`build_pairs`; the same sums bit for bit) (:func:`mrinav.dem.kernels_pairs.pair_kernel`, or the equal-moment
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

Flows: the kernels' flows (uniform, Poiseuille), the linear flows (``shear``,
``extension``: their velocity and rotation added to the overdamped update, their drag to the
forces of Newton–Euler, as the Python integrators do) and the pulsatile modulation
``v̄(t) = v̄ (1 + A sin 2πft)`` (:func:`mrinav.laws.pulsatile_mean_speed`, taken at the start
of every step).

Mutual induction: the moments are solved every step by fixed-point iteration
(:func:`mutual_moments`, to :data:`MUTUAL_TOLERANCE` of the largest moment, warm-started from
the last step's), the dipole body torques kept, as the driver does with GMRES.

What it leaves out (:func:`unsupported` names it; callers then use the Python path):
linear flows with ``drag_exact``, the implicit,
inertial-overdamped and rigid integrators, more than :data:`MAX_PARTICLES` spheres (the
all-pairs loop and the list's brute-force build are O(N²)). The per-step check of coincident spheres
(:func:`mrinav.dem.guard.check_positions`) is replaced by a check that the state stays
finite after every step (coincident spheres give non-finite forces): the step is then
refused with rule ``non-finite``.

The kernel takes named records (numba passes a NamedTuple of arrays and scalars as one
argument): the control record :data:`CONTROL` (a one-row structured array the kernel
writes), the state :class:`Dynamic`, the spheres :class:`Spheres`, what it computes
:class:`Switches` (the terms by name, :class:`mrinav.dem.terms.TermSwitches`), the
parameters :class:`Params`, the field :class:`Field`, the noise and the work arrays
:class:`Scratch`.

Brownian random numbers come from the caller's ``numpy.random.Generator``: drawn by the loop
itself step by step (``advance(..., rng=rng)``, :func:`draw_normals`: numba's Generator
support, the same ziggurat on the same bit generator) or by the caller beforehand as
``standard_normal((n_steps, 2, N, 3))`` (:meth:`MultiStep.draw_noise`) — either way the same
numbers, in the same order, that the Python integrators draw step by step (two ``(N, 3)``
draws per step), so all paths give the same trajectory for the same generator state.
"""

from __future__ import annotations

import math
import types
from typing import NamedTuple

import numba
import numpy as np

from mrinav.constants import K_B
from mrinav.jit import OPTIONS, Bound, jit, refresh_cache
from mrinav.dem.kernels import _merge_history, FAST_PATHS, WALL_CODES, flow_code
from mrinav.dem.kernels_magnetic import external_moments, dipole_field_kernel
from mrinav.dem.compiled_laws import sat_scale as law_sat_scale
from mrinav.dem.kernels_pairs import pair_kernel, pair_kernel_uniform, uniform_work
from mrinav.dem.kernels_contacts import (collect_contacts, offsets, rows_equal, contact_kernel,
                                         scatter_contacts, wall_kernel)
from mrinav.dem.compiled_laws import (stokes as law_stokes, rot_drag as law_rot_drag, pulsatile as law_pulsatile,
                                      shear_u as law_shear_u, shear_w as law_shear_w,
                                      extension_u as law_extension_u)
from mrinav.dem.kernels_body import one_body_kernel, overdamped_update, drag_exact_update
from mrinav.dem.magnetics import susceptibility
from mrinav.dem.model import ContactHistory, Particles, Physics, State
from mrinav.dem.neighbors import max_displacement2
from mrinav.dem.terms import BROWNIAN, DRAG, MOBILITY_TERMS, TermSwitches, ordered, switches

DIPOLE = "dipole"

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

# the builds the loop calls (module globals: the compiled loop binds them by name)
(_external_moments, _pair_kernel, _pair_kernel_uniform, _collect_contacts, _contact_kernel, _wall_kernel,
 _one_body_kernel, _overdamped_update, _drag_exact_update, _offsets, _rows_equal, _scatter_contacts,
 _merge, _dipole_field) = map(_no_nrt, (external_moments, pair_kernel, pair_kernel_uniform, collect_contacts,
                                        contact_kernel, wall_kernel, one_body_kernel, overdamped_update,
                                        drag_exact_update, offsets, rows_equal, scatter_contacts, _merge_history,
                                        dipole_field_kernel))

#: Integrators the compiled loop implements (code passed to the kernel).
METHODS = {"overdamped": 0, "drag_exact": 1, "newton_euler": 2}
#: Largest scene the loop takes (its all-pairs loop and list build are O(N²)).
MAX_PARTICLES = 512

#: The terms the loop computes (a term added to the registry is refused by :func:`unsupported`
#: until the loop reads its switch).
LOOP_TERMS = frozenset({"field", "dipole", "contact_normal", "contact_tangential", "wall", "drag", "gravity",
                        "vdw", "brownian"})

#: Codes of the linear flows the loop adds (u = v̄ x̂ + L x; the kernels see flow code 0).
LINEAR_FLOWS = {"shear": 1, "extension": 2}

#: Kernel status codes.
OK, NON_FINITE, CAPACITY, LIST_CAPACITY, NOT_CONVERGED = 0, 1, 2, 3, 4
#: Mutual induction: the fixed-point iteration stops when no moment changed by more than
#: this fraction of the largest moment [-] …
MUTUAL_TOLERANCE = 1e-12
#: … or refuses the step (status :data:`NOT_CONVERGED`) after this many sweeps.
MUTUAL_MAX_ITERATIONS = 500
#: Default Verlet skin of the loop's neighbour list, as a fraction of the list's cutoff [-].
SKIN = 0.1

#: The call's control record (one row; the kernel reads and writes it): ``steps`` to take,
#: ``k`` the contacts in the history (in and out), ``status`` (:data:`OK`,
#: :data:`NON_FINITE`, :data:`CAPACITY`, :data:`LIST_CAPACITY`), ``taken`` steps, ``t`` [s] (in and
#: out), ``dt`` [s], ``overlap`` the last step's largest overlap ξ/a [-], ``builds`` the
#: neighbour-list builds of the call, ``listed`` the pairs of the last build, ``sweeps`` the
#: most dipole-field sweeps a step's mutual-induction solve took, ``draw`` 1 to draw the Brownian
#: numbers inside the loop from its generator argument (else they are read from ``noise``),
#: ``drawn`` the steps whose numbers were drawn there.
CONTROL = np.dtype([("steps", np.int64), ("k", np.int64), ("status", np.int64), ("taken", np.int64),
                    ("t", np.float64), ("dt", np.float64), ("overlap", np.float64), ("builds", np.int64),
                    ("listed", np.int64), ("sweeps", np.int64), ("draw", np.int64), ("drawn", np.int64)])


class Switches(NamedTuple):
    """What the loop computes: the terms (:class:`mrinav.dem.terms.TermSwitches`, the force
    terms of the method: the drag and the noise are the mobility of the overdamped step) and
    the options."""

    terms: TermSwitches
    brownian: bool          #: Brownian motion (noise drawn by the caller)
    dim2: bool              #: 2-D scene (z = 0, spin along z)
    fast: bool              #: the driver's fast paths (:data:`mrinav.dem.kernels.FAST_PATHS`)
    saturated: bool         #: saturated moments (else linear)
    mutual: bool            #: mutual induction (moments solved with the dipole fields; needs the dipole term)


class Params(NamedTuple):
    """Scalar parameters of the physics (SI) and the integer codes of the method and geometry."""

    method: int             #: :data:`METHODS` code
    flow_code: int          #: :func:`mrinav.dem.kernels.flow_code`
    wall_code: int          #: :data:`mrinav.dem.kernels.WALL_CODES`
    viscosity: float        #: Pa·s
    lambda_f: float         #: drag shielding factor [-]
    lambda_m: float         #: torque shielding factor [-]
    fluid_density: float    #: kg/m³
    dipole_cutoff2: float   #: squared dipole cutoff [m²] (inf: all pairs)
    vdw_cutoff: float       #: vdW surface-gap cutoff [m]
    vdw_min_gap: float      #: m
    hamaker_scale: float    #: [-]
    stiffness_scale: float  #: contact stiffness scale s [-]
    normal_damping: float   #: ζ_n [-]
    tangential_stiffness: float  #: k_t / (dF_n/dξ) [-]
    tangential_damping: float    #: ζ_t [-]
    friction: float         #: Coulomb μ (-1: none)
    half_width: float       #: half the wall width [m]
    mean_speed: float       #: v̄ [m/s]
    flow_width: float       #: flow width [m] (1 when unbounded)
    kT: float               #: k_B T [J]
    flow_mean: float        #: v̄ of the flow before the pulsatile modulation [m/s]
    pulse_amp: float        #: pulsatile amplitude A [-] (0: steady; v̄(t) = v̄ (1 + A sin 2πft))
    pulse_freq: float       #: pulsatile frequency f [Hz]
    linear_code: int        #: linear flow: 0 none, 1 shear, 2 extension (:data:`LINEAR_FLOWS`)
    flow_rate: float        #: shear rate γ̇ or strain rate ε̇ of the linear flow [1/s]
    mutual_tol: float       #: :data:`MUTUAL_TOLERANCE`
    mutual_maxiter: int     #: :data:`MUTUAL_MAX_ITERATIONS`
    list_cutoff2: float     #: squared radius of the neighbour list, (r_c + skin)² [m²] (inf: all pairs)
    half_skin2: float       #: squared half skin [m²]: the list is rebuilt when a sphere moved farther


class Spheres(NamedTuple):
    """Per-sphere constants [N] (SI): the kernels' particle arguments."""

    radius: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    density: np.ndarray
    hamaker: np.ndarray
    saturation_moment: np.ndarray
    susceptibility: np.ndarray
    youngs_modulus: np.ndarray
    poisson_ratio: np.ndarray


class Dynamic(NamedTuple):
    """The state the loop advances in place: positions, velocities, spins [N, 3] (SI), the
    moments [N, 3] A·m², the contact history (sorted ``pairs`` [Kmax, 2] int64 with ``zeta``
    [Kmax, 3] m, the first ``k`` rows of the control record valid) and ``wall_zeta`` [N, 3] m."""

    pos: np.ndarray
    vel: np.ndarray
    om: np.ndarray
    mom: np.ndarray
    pairs: np.ndarray
    zeta: np.ndarray
    wall_zeta: np.ndarray


class Field(NamedTuple):
    """The external field ``B0`` [3] T, its gradient [3, 3] T/m and the gravity [3] m/s²."""

    b0: np.ndarray
    grad: np.ndarray
    gravity: np.ndarray


class Scratch(NamedTuple):
    """Work arrays of the loop (it allocates nothing)."""

    start: np.ndarray       #: neighbour-list starts [N + 1] (CSR; unused: all pairs)
    index: np.ndarray       #: neighbour-list index [capacity] (j > i, ascending in each row)
    ref: np.ndarray         #: positions at the last list build [N, 3]
    bounds: np.ndarray      #: the one chunk [0, N]
    ebuf: np.ndarray        #: pair energies [1, 2]
    ncont: np.ndarray       #: contacts per sphere [N]
    offs: np.ndarray        #: contact offsets [N + 1]
    force: np.ndarray       #: [N, 3] N
    torque: np.ndarray      #: [N, 3] N·m
    fbuf: np.ndarray        #: ``force`` as [1, N, 3]
    tbuf: np.ndarray        #: ``torque`` as [1, N, 3]
    e_field: np.ndarray     #: [N] J
    e_grav: np.ndarray      #: [N] J
    x: np.ndarray           #: new positions [N, 3]
    v: np.ndarray           #: new velocities [N, 3]
    w: np.ndarray           #: new spins [N, 3]
    noise_v: np.ndarray     #: scaled draws [N, 3]
    noise_w: np.ndarray     #: scaled draws [N, 3]
    m0: np.ndarray          #: the common moment [3]
    no_noise: np.ndarray    #: [0, 3]
    pairs_b: np.ndarray     #: the other history buffer [Kmax, 2]
    zeta_p: np.ndarray      #: ζ of the previous step per contact [Kmax, 3]
    zeta_b: np.ndarray      #: the other ζ buffer [Kmax, 3]
    slip: np.ndarray        #: [Kmax, 3] m/s
    fc: np.ndarray          #: contact forces [Kmax, 3]
    tci: np.ndarray         #: contact torques on i [Kmax, 3]
    tcj: np.ndarray         #: contact torques on j [Kmax, 3]
    e_c: np.ndarray         #: contact energies [Kmax]
    rel: np.ndarray         #: contact overlaps ξ/a [Kmax]
    wz_new: np.ndarray      #: wall ζ [N, 3]
    wslip: np.ndarray       #: wall slip [N, 3]
    e_w: np.ndarray         #: wall energies [N]
    relw: np.ndarray        #: wall overlaps ξ/a [N]
    uf: np.ndarray          #: the linear flow's velocity at a sphere [3] m/s
    wf: np.ndarray          #: the linear flow's rotation Ω0 at a sphere [3] rad/s
    bext: np.ndarray        #: external field at each sphere [N, 3] T (mutual induction)
    bdip: np.ndarray        #: dipole field at each sphere [1, N, 3] T (mutual induction)
    step_noise: np.ndarray  #: one step's standard normal draws [2, N, 3] (drawn inside the loop)
    pair_work: np.ndarray   #: the equal-moment pair kernel's blocks [1, 6, block]

    @classmethod
    def allocate(cls, n: int, kmax: int, list_capacity: int = 0) -> "Scratch":
        km = max(kmax, 1)
        force, torque = np.zeros((n, 3)), np.zeros((n, 3))
        z3 = lambda rows: np.zeros((rows, 3))      # noqa: E731
        return cls(np.zeros(n + 1, np.int64), np.zeros(max(int(list_capacity), 1), np.int64), z3(n),
                   np.zeros(2, np.int64), np.zeros((1, 2)),
                   np.zeros(n, np.int64), np.zeros(n + 1, np.int64), force, torque,
                   force.reshape(1, n, 3), torque.reshape(1, n, 3), np.zeros(n), np.zeros(n),
                   z3(n), z3(n), z3(n), z3(n), z3(n), np.zeros(3), z3(0),
                   np.zeros((km, 2), np.int64), z3(km), z3(km), z3(km), z3(km), z3(km), z3(km),
                   np.zeros(km), np.zeros(km), z3(n), z3(n), np.zeros(n), np.zeros(n), np.zeros(3), np.zeros(3),
                   z3(n), np.zeros((1, n, 3)), np.zeros((2, n, 3)), uniform_work(1))


@(numba.njit(_nrt=False, **OPTIONS) if _NRT_OPTION else jit)
def _finite(a):
    for i in range(a.shape[0]):
        for k in range(a.shape[1]):
            if not math.isfinite(a[i, k]):
                return False
    return True


@(numba.njit(_nrt=False, **OPTIONS) if _NRT_OPTION else jit)
def build_pairs(pos, rc2, start, index):
    """Half Verlet list of the pairs closer than ``sqrt(rc2)`` [m], by brute force over all
    pairs (O(N²), meant for the loop's small scenes): CSR ``start`` [N + 1], ``index``
    (``j > i``, ascending in each row — the order of the all-pairs loop, so that a kernel
    sums the listed pairs in the same order). Returns the pairs listed, or −1 if they exceed
    ``index``'s length (nothing is reallocated). Twin: :func:`mrinav.dem.neighbors.neighbors_ref`."""
    n = pos.shape[0]
    cap = index.shape[0]
    m = 0
    for i in range(n):
        start[i] = m
        for j in range(i + 1, n):
            rx = pos[i, 0] - pos[j, 0]
            ry = pos[i, 1] - pos[j, 1]
            rz = pos[i, 2] - pos[j, 2]
            if rx * rx + ry * ry + rz * rz < rc2:
                if m >= cap:
                    return -1
                index[m] = j
                m += 1
    start[n] = m
    return m


@(numba.njit(_nrt=False, **OPTIONS) if _NRT_OPTION else jit)
def _linear_flow(pos, i, vbar, code, rate, u, w):
    """Velocity ``u`` [3] m/s and rotation ``w`` [3] rad/s of the linear flow ``code``
    (:data:`LINEAR_FLOWS`) at sphere ``i`` (twin: :meth:`mrinav.dem.model.Flow.velocity`,
    :meth:`~mrinav.dem.model.Flow.spin`)."""
    u[1] = 0.0
    u[2] = 0.0
    w[0] = 0.0
    w[1] = 0.0
    w[2] = 0.0
    if code == 1:
        u[0] = vbar + law_shear_u(pos[i, 1], rate)
        w[2] = law_shear_w(rate)
    else:
        ux, uy = law_extension_u(pos[i, 0], pos[i, 1], rate)
        u[0] = vbar + ux
        u[1] = uy


@(numba.njit(_nrt=False, **OPTIONS) if _NRT_OPTION else jit)
def mutual_moments(pos, b0, grad, msat, chi, start, index, all_pairs, bounds, rc2, tol, maxiter, bext, bdip,
                   mom):
    """Moments with mutual induction, ``m_i = cap(χ_i (B_ext(x_i) + Σ_j B_ji(m_j)))``
    (Eqs. 10–12), by fixed-point (Jacobi) iteration from ``mom`` [N, 3] A·m² (the warm
    start, overwritten by the solution): each sweep takes the dipole fields of the current
    moments (:func:`mrinav.dem.kernels_magnetic.dipole_field_kernel`, pairs closer than
    ``sqrt(rc2)`` [m]) and sets every moment at once. Stops when no moment changed by more
    than ``tol`` of the largest; returns the sweeps taken, or −1 after ``maxiter`` (the
    iteration converges when the spectral radius of χD is below 1: two touching spheres
    have K/4). Twin: :func:`mrinav.dem.magnetics.solve_mutual` (GMRES, the same solution to
    its tolerance)."""
    n = pos.shape[0]
    for i in range(n):
        for a in range(3):
            bext[i, a] = b0[a] + grad[a, 0] * pos[i, 0] + grad[a, 1] * pos[i, 1] + grad[a, 2] * pos[i, 2]
    bd = bdip[0]
    for it in range(maxiter):
        _dipole_field(pos, mom, start, index, all_pairs, bounds, rc2, bdip)
        change = 0.0
        big = 0.0
        for i in range(n):
            hx = chi[i] * (bext[i, 0] + bd[i, 0])
            hy = chi[i] * (bext[i, 1] + bd[i, 1])
            hz = chi[i] * (bext[i, 2] + bd[i, 2])
            sc = law_sat_scale(math.sqrt(hx * hx + hy * hy + hz * hz), msat[i])
            hx *= sc
            hy *= sc
            hz *= sc
            change = max(change, abs(hx - mom[i, 0]), abs(hy - mom[i, 1]), abs(hz - mom[i, 2]))
            big = max(big, math.sqrt(hx * hx + hy * hy + hz * hz))
            mom[i, 0] = hx
            mom[i, 1] = hy
            mom[i, 2] = hz
        if change <= tol * big:
            return it + 1
    return -1


@(numba.njit(_nrt=False, **OPTIONS) if _NRT_OPTION else jit)
def draw_normals(rng, out):
    """Fill ``out`` [2, N, 3] with ``rng.standard_normal()`` in C order: numba's
    ``numpy.random.Generator`` support, the same algorithm (ziggurat) on the same bit
    generator as NumPy's, so the numbers and the generator's state afterwards are those of
    ``rng.standard_normal(out=out)`` (twin: that call; tested bitwise)."""
    for a in range(out.shape[0]):
        for i in range(out.shape[1]):
            for c in range(out.shape[2]):
                out[a, i, c] = rng.standard_normal()


def _loop(control, st, sp, sw, par, fld, noise, scr, rng):
    """Take ``control[0].steps`` steps of ``control[0].dt`` [s] from time ``control[0].t``
    and the state ``st`` (a :class:`Dynamic`, updated in place) of the spheres ``sp``
    (:class:`Spheres`) under the field ``fld`` (:class:`Field`), computing the terms of
    ``sw`` (:class:`Switches`) with the parameters ``par`` (:class:`Params`).

    ``noise`` [≥ steps, 2, N, 3]: standard normal draws (Brownian term; else any shape);
    ``scr``: :class:`Scratch`; ``rng``: a ``numpy.random.Generator`` from which, when the
    control record's ``draw`` is 1, each step's numbers are drawn instead (:func:`draw_normals`:
    the numbers and order of ``noise``; ``drawn`` counts the steps drawn). The kernel writes the control record's ``k``, ``status``,
    ``taken``, ``t`` and ``overlap`` (:data:`CONTROL`). Status :data:`OK`,
    :data:`NON_FINITE` (the state after a step was not finite: the state is the last finite
    one), :data:`CAPACITY` (more contacts than the history holds) or :data:`LIST_CAPACITY`
    (more pairs within the list's radius than its index holds). Nothing is returned.

    Neighbour list (``par.list_cutoff2`` finite): a Verlet list of the pairs within the
    terms' reach plus a skin (:func:`build_pairs`), built at the start of the call and
    rebuilt when a sphere has moved more than half the skin since the last build (Verlet
    1967); the pair and contact kernels then visit the listed pairs only, in the order of the
    all-pairs loop, so the sums are the all-pairs loop's bit for bit (the pairs left out lie
    beyond every cutoff, where the kernels skip them too).
    """
    ctl = control[0]
    pos, vel, om, mom = st.pos, st.vel, st.om, st.mom
    hist_pairs, hist_zeta, wall_zeta = st.pairs, st.zeta, st.wall_zeta
    rad, mass, inertia, density = sp.radius, sp.mass, sp.inertia, sp.density
    hamaker, msat, chi, young, poisson = (sp.hamaker, sp.saturation_moment, sp.susceptibility,
                                          sp.youngs_modulus, sp.poisson_ratio)
    b0, grad, gvec = fld.b0, fld.grad, fld.gravity
    start, index, bounds, ebuf, ncont, offs = scr.start, scr.index, scr.bounds, scr.ebuf, scr.ncont, scr.offs
    ref = scr.ref
    force, torque, fbuf, tbuf, e_f, e_g = scr.force, scr.torque, scr.fbuf, scr.tbuf, scr.e_field, scr.e_grav
    x, v, w, nv, nw, m0, empty_noise = scr.x, scr.v, scr.w, scr.noise_v, scr.noise_w, scr.m0, scr.no_noise
    pairs_b, zeta_p, zeta_b, slip = scr.pairs_b, scr.zeta_p, scr.zeta_b, scr.slip
    fc, tci, tcj, e_c, rel = scr.fc, scr.tci, scr.tcj, scr.e_c, scr.rel
    wz_new, wslip, e_w, relw = scr.wz_new, scr.wslip, scr.e_w, scr.relw
    uf, wf = scr.uf, scr.wf
    bext, bdip = scr.bext, scr.bdip
    n = pos.shape[0]
    dt = ctl.dt
    on = sw.terms
    method = par.method
    do_wall = on.wall and par.wall_code != 0
    do_field = on.field
    uniform_field = True
    for a in range(3):
        for b in range(3):
            if grad[a, b] != 0.0:
                uniform_field = False
    damping = method != 0                     # the overdamped step turns contact dampers off
    zn = par.normal_damping if damping else 0.0
    zt = par.tangential_damping if damping else 0.0
    # the driver skips the field term for moments along a uniform B0 (force and torque 0)
    if sw.fast and do_field and uniform_field and not sw.mutual:
        do_field = False
    magnetic = on.dipole or on.field
    half = 1.0 if sw.saturated else 0.5
    pair_terms = on.dipole or on.vdw or on.contact_normal or on.contact_tangential
    kmax = hist_pairs.shape[0]
    bounds[0] = 0
    bounds[1] = n
    pairs = hist_pairs
    zeta = hist_zeta
    k_old = ctl.k
    t = ctl.t
    max_overlap = 0.0
    moments_equal = False
    sweeps = 0
    if magnetic and uniform_field and not sw.mutual:
        # position-independent moments: once per call (the driver caches them likewise)
        _external_moments(pos, b0, grad, msat, chi, sw.saturated, mom)
        moments_equal = n > 0 and _rows_equal(mom)
    amp_od = math.sqrt(2.0 * par.kT / dt)
    status = OK
    taken = 0
    swapped = False
    use_list = pair_terms and par.list_cutoff2 < math.inf
    all_pairs = not use_list
    builds = 0
    listed = 0
    inside = ctl.draw != 0
    drawn = 0
    for s in range(ctl.steps):
        vbar = par.mean_speed
        if par.pulse_amp != 0.0:          # the flow's v̄(t) at the start of the step
            vbar = law_pulsatile(par.flow_mean, par.pulse_amp, par.pulse_freq, t)
        if use_list and (builds == 0 or max_displacement2(pos, ref) > par.half_skin2):
            listed = build_pairs(pos, par.list_cutoff2, start, index)
            if listed < 0:
                status = LIST_CAPACITY
                break
            for i in range(n):
                for c in range(3):
                    ref[i, c] = pos[i, c]
            builds += 1
        if sw.mutual:
            # moments solved with each other's fields (the driver's solve_mutual; never the
            # equal-moment kernel, and the dipole body torques kept)
            it = mutual_moments(pos, b0, grad, msat, chi, start, index, all_pairs, bounds,
                                par.dipole_cutoff2, par.mutual_tol, par.mutual_maxiter, bext, bdip, mom)
            if it < 0:
                status = NOT_CONVERGED
                break
            if it > sweeps:
                sweeps = it
            moments_equal = False
        elif magnetic and not uniform_field:
            _external_moments(pos, b0, grad, msat, chi, sw.saturated, mom)
            moments_equal = n > 0 and _rows_equal(mom)
        elif not magnetic:
            mom[:, :] = 0.0
        force[:, :] = 0.0
        torque[:, :] = 0.0
        ncont[:] = 0
        if pair_terms:
            ebuf[0, 0] = 0.0
            ebuf[0, 1] = 0.0
            if sw.fast and on.dipole and not on.vdw and n > 0 and moments_equal:
                m0[0] = mom[0, 0]
                m0[1] = mom[0, 1]
                m0[2] = mom[0, 2]
                _pair_kernel_uniform(pos, m0, rad, start, index, all_pairs, bounds, par.dipole_cutoff2,
                                     False, fbuf, ebuf, ncont, scr.pair_work)
            else:
                _pair_kernel(pos, mom, rad, hamaker, start, index, all_pairs, bounds, on.dipole,
                             par.dipole_cutoff2, on.vdw, par.vdw_cutoff, par.vdw_min_gap,
                             par.hamaker_scale, False, fbuf, tbuf, ebuf, ncont, sw.mutual)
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
            _collect_contacts(pos, rad, start, index, all_pairs, offs, new_pairs)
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
                            par.stiffness_scale, zn, par.tangential_stiffness, zt, par.friction,
                            on.contact_normal, on.contact_tangential,
                            fck, tcik, tcjk, zeta_new, sl, e_c[:k], relk)
            for q in range(k):
                if relk[q] > max_overlap:
                    max_overlap = relk[q]
            if on.contact_normal or on.contact_tangential:
                _scatter_contacts(new_pairs, fck, tcik, tcjk, force, torque)
        if do_wall:
            wz_new[:, :] = 0.0
            wslip[:, :] = 0.0
            _wall_kernel(pos, vel, om, rad, mass, young, poisson, par.wall_code, par.half_width,
                         par.stiffness_scale, zn, par.tangential_stiffness, zt, par.friction, wall_zeta,
                         force, torque, wz_new, wslip, e_w, relw)
            for i in range(n):
                if relw[i] > max_overlap:
                    max_overlap = relw[i]
        if do_field or on.drag or on.gravity:
            _one_body_kernel(pos, vel, om, mom, rad, density, b0, grad, do_field, on.drag,
                             on.gravity, par.flow_code, vbar, par.flow_width, par.viscosity,
                             par.lambda_f, par.lambda_m, par.fluid_density, gvec, force, torque,
                             e_f, e_g, half)
            if on.drag and par.linear_code != 0:
                # the drag of the linear flow (the kernel saw still fluid; kernels.add_linear_flow_drag)
                for i in range(n):
                    _linear_flow(pos, i, vbar, par.linear_code, par.flow_rate, uf, wf)
                    for c in range(3):
                        force[i, c] += par.lambda_f * law_stokes(uf[c], rad[i], par.viscosity)
                        torque[i, c] += par.lambda_m * law_rot_drag(wf[c], rad[i], par.viscosity)
        if sw.dim2:
            for i in range(n):
                force[i, 2] = 0.0
                torque[i, 0] = 0.0
                torque[i, 1] = 0.0
        # the update of the method
        nz = scr.step_noise
        if sw.brownian:
            if inside:
                draw_normals(rng, nz)
                drawn += 1
            else:
                nz = noise[s]
        if method == 0:
            if sw.brownian:
                for i in range(n):
                    for c in range(3):
                        nv[i, c] = amp_od * nz[0, i, c]
                        nw[i, c] = amp_od * nz[1, i, c]
                _overdamped_update(pos, force, torque, rad, par.viscosity, par.lambda_f,
                                   par.lambda_m, par.flow_code, vbar, par.flow_width, dt, sw.dim2,
                                   nv, nw, x, v, w)
            else:
                _overdamped_update(pos, force, torque, rad, par.viscosity, par.lambda_f,
                                   par.lambda_m, par.flow_code, vbar, par.flow_width, dt, sw.dim2,
                                   empty_noise, empty_noise, x, v, w)
            if par.linear_code != 0:
                # advected by the linear flow (the update saw still fluid; Overdamped.step)
                for i in range(n):
                    _linear_flow(pos, i, vbar, par.linear_code, par.flow_rate, uf, wf)
                    for c in range(3):
                        v[i, c] += uf[c]
                        x[i, c] += uf[c] * dt
                        w[i, c] += wf[c]
        elif method == 1:
            _drag_exact_update(pos, vel, om, force, torque, rad, mass, inertia, par.viscosity,
                               par.lambda_f, par.lambda_m, par.flow_code, vbar, par.flow_width,
                               dt, sw.dim2, x, v, w)
        else:
            for i in range(n):
                sf = 0.0
                st_ = 0.0
                if sw.brownian:
                    gam = par.lambda_f * law_stokes(1.0, rad[i], par.viscosity)
                    gam_r = par.lambda_m * law_rot_drag(1.0, rad[i], par.viscosity)
                    sf = math.sqrt(2.0 * gam * par.kT / dt)
                    st_ = math.sqrt(2.0 * gam_r * par.kT / dt)
                for c in range(3):
                    f = force[i, c]
                    tq = torque[i, c]
                    if sw.brownian:
                        f = f + sf * nz[0, i, c]
                        tq = tq + st_ * nz[1, i, c]
                    v[i, c] = vel[i, c] + f / mass[i] * dt
                    w[i, c] = om[i, c] + tq / inertia[i] * dt
                    x[i, c] = pos[i, c] + v[i, c] * dt
            if sw.dim2:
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
    ctl.k = k_old
    ctl.status = status
    ctl.taken = taken
    ctl.t = t
    ctl.overlap = max_overlap
    ctl.builds = builds
    ctl.listed = listed
    ctl.sweeps = sweeps
    ctl.drawn = drawn


#: The compiled loop: no NRT (it and its callees allocate nothing; the caller passes scratch).
advance_kernel = (numba.njit(_nrt=False, **OPTIONS) if _NRT_OPTION else jit)(_loop)


def unsupported(method: str, particles: Particles, physics: Physics) -> str | None:
    """Why the compiled loop cannot run this case (None if it can)."""
    if method not in METHODS:
        return f"integrator {method!r} (the compiled loop has {', '.join(METHODS)})"
    if particles.n > MAX_PARTICLES:
        return f"{particles.n} particles (the compiled loop's all-pairs loop takes at most {MAX_PARTICLES})"
    other = ordered(physics.terms - LOOP_TERMS)
    if other:
        return f"the term(s) {', '.join(other)} (the compiled loop has {', '.join(ordered(LOOP_TERMS))})"
    on = switches(physics.terms)
    fl = physics.flow
    if fl.linear and method == "drag_exact":
        return f"linear flow {fl.kind!r} with drag_exact (its compiled update takes no linear flow)"
    if method == "drag_exact" and on.brownian:
        return "Brownian motion with drag_exact (refused by the integrator)"
    if method == "drag_exact" and not on.drag:
        return "drag_exact without the drag term (refused by the integrator)"
    return None


class MultiStep:
    """The compiled loop for one scene (constants packed once); :meth:`advance` steps a State.

    ``method``: ``overdamped``, ``drag_exact`` or ``newton_euler``; ``physics``: the physics
    the integrator would get (its ``B0``, ``gradient`` are replaced per call by
    :meth:`advance`'s ``b0``, ``grad`` when given). Raises ``ValueError`` naming what the loop
    does not implement (:func:`unsupported`).

    Neighbour list: when every pair term has a finite reach (the dipole cutoff
    ``physics.dipole_cutoff``, the vdW gap cutoff plus the diameters, the contact distance
    ``a_i + a_j``), the loop keeps a Verlet list of the pairs within that reach ``r_c`` plus
    a skin ``skin · r_c`` (``neighbours="auto"``, default); ``neighbours="all_pairs"`` loops
    over all pairs instead (the same sums, bit for bit: tested). ``list_capacity``: pairs the
    list holds (default all pairs up to N = 64, else 64 N); a list that would hold more stops
    the call with a ``ValueError`` naming it (never a silent reallocation).
    """

    def __init__(self, method: str, particles: Particles, physics: Physics, *, neighbours: str = "auto",
                 skin: float = SKIN, list_capacity: int | None = None):
        why = unsupported(method, particles, physics)
        if why is not None:
            raise ValueError(f"compiled loop: {why} is not implemented; use the Python integrators")
        if neighbours not in ("auto", "all_pairs"):
            raise ValueError(f"neighbours = {neighbours!r}: allowed 'auto' or 'all_pairs'")
        if not (math.isfinite(skin) and 0.0 < skin <= 10.0):
            raise ValueError(f"skin = {skin!r}: allowed range (0, 10] (fraction of the list's cutoff)")
        self.method = method
        self.code = METHODS[method]
        self.particles = p = particles
        self.physics = ph = physics
        # the forces of the method: the overdamped steps take the drag as their mobility
        # and the noise as their random displacement; Newton-Euler adds the noise itself
        absorbed = {"overdamped": MOBILITY_TERMS, "drag_exact": {DRAG}}.get(method, {BROWNIAN})
        self.brownian = BROWNIAN in ph.terms
        self.switches = Switches(terms=switches(ph.terms - absorbed), brownian=self.brownian,
                                 dim2=ph.dim == 2, fast=bool(FAST_PATHS),
                                 saturated=ph.magnetization == "saturated",
                                 mutual=ph.magnetization == "mutual" and DIPOLE in ph.terms)
        self.flow_code = int(flow_code(ph))
        self.wall_code = int(WALL_CODES[ph.walls.kind])
        self.params = Params(
            method=self.code, flow_code=self.flow_code, wall_code=self.wall_code,
            viscosity=float(ph.viscosity), lambda_f=float(ph.lambda_f), lambda_m=float(ph.lambda_m),
            fluid_density=float(ph.fluid_density),
            dipole_cutoff2=float(ph.dipole_cutoff ** 2 if math.isfinite(ph.dipole_cutoff) else np.inf),
            vdw_cutoff=float(ph.vdw_cutoff), vdw_min_gap=float(ph.vdw_min_gap),
            hamaker_scale=float(ph.hamaker_scale), stiffness_scale=float(ph.contact_stiffness_scale),
            normal_damping=float(ph.normal_damping), tangential_stiffness=float(ph.tangential_stiffness),
            tangential_damping=float(ph.tangential_damping),
            friction=-1.0 if ph.friction is None else float(ph.friction),
            half_width=float(0.5 * ph.walls.width), mean_speed=float(ph.flow.mean_speed_at(0.0)),
            flow_width=float(ph.flow.width if math.isfinite(ph.flow.width) else 1.0),
            kT=float(K_B * ph.temperature), flow_mean=float(ph.flow.mean_speed),
            pulse_amp=float(ph.flow.pulsatile_amplitude if ph.flow.kind != "none" else 0.0),
            pulse_freq=float(ph.flow.pulsatile_frequency), linear_code=int(LINEAR_FLOWS.get(ph.flow.kind, 0)),
            flow_rate=float(ph.flow.rate), mutual_tol=MUTUAL_TOLERANCE, mutual_maxiter=MUTUAL_MAX_ITERATIONS,
            list_cutoff2=math.inf, half_skin2=math.inf)
        c = np.ascontiguousarray
        self.spheres = Spheres(c(p.radius, float), c(p.mass, float), c(p.inertia, float), c(p.density, float),
                               c(p.hamaker, float), c(p.saturation_moment, float), c(susceptibility(p), float),
                               c(p.youngs_modulus, float), c(p.poisson_ratio, float))
        n = p.n
        # the neighbour list's reach: every pair a kernel evaluates lies within it
        a_max = float(np.max(p.radius)) if n else 0.0
        on = switches(ph.terms)
        reach = 2.0 * a_max                 # the pair kernels count contacts on every pair
        if on.dipole:
            reach = max(reach, float(ph.dipole_cutoff))
        if on.vdw:
            reach = max(reach, 2.0 * a_max + float(ph.vdw_cutoff))
        self.list_cutoff = reach if (neighbours == "auto" and math.isfinite(reach)) else math.inf
        self.skin = float(skin) * self.list_cutoff if math.isfinite(self.list_cutoff) else math.inf
        cap = n * (n - 1) // 2 if n <= 64 else 64 * n
        self.list_capacity = int(cap if list_capacity is None else list_capacity)
        if self.list_capacity < 1:
            raise ValueError(f"list_capacity = {list_capacity!r}: allowed an integer >= 1")
        if math.isfinite(self.list_cutoff):
            self.params = self.params._replace(list_cutoff2=float((self.list_cutoff + self.skin) ** 2),
                                               half_skin2=float((0.5 * self.skin) ** 2))
        # persistent kernel arguments (the same objects on every call: mrinav.jit.Bound)
        self.kmax = n * (n - 1) // 2 if n <= 64 else 16 * n
        km = max(self.kmax, 1)
        self.dynamic = Dynamic(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)),
                               np.zeros((km, 2), dtype=np.int64), np.zeros((km, 3)), np.zeros((n, 3)))
        self.field = Field(np.zeros(3), np.zeros((3, 3)), np.ascontiguousarray(ph.gravity, dtype=np.float64))
        self.control = np.zeros(1, dtype=CONTROL)
        self.noise = np.zeros((0, 2, n, 3))
        self._rng = np.random.default_rng(0)      # the kernel's generator argument (replaced per call)
        self._scratch = Scratch.allocate(n, self.kmax, self.list_capacity if math.isfinite(self.list_cutoff) else 0)
        self._bind()

    def _bind(self):
        self._call = Bound(advance_kernel, self.control, self.dynamic, self.spheres, self.switches, self.params,
                           self.field, self.noise, self._scratch, self._rng)

    def _use_rng(self, rng: np.random.Generator):
        """Make ``rng`` the kernel's generator argument (the resolved entry point is kept: every
        ``numpy.random.Generator`` has the same numba type)."""
        if rng is self._rng:
            return
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng: a numpy.random.Generator is needed, got {type(rng).__name__}")
        self._rng = rng
        entry = self._call._entry
        self._bind()
        self._call._entry = entry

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

    def advance(self, state: State, n_steps: int, dt: float, b0=None, grad=None, noise=None, rng=None):
        """``n_steps`` steps of ``dt`` [s] from ``state``; returns ``(new State, status,
        max_overlap, steps_taken)``. ``b0`` [3] T, ``grad`` [3, 3] T/m: the field (default the
        physics'). With Brownian motion on, either ``rng`` (a ``numpy.random.Generator``: the
        loop draws each step's numbers from it as it goes, the numbers and order of
        ``draw_noise(rng, n_steps)``, and leaves it where ``draw_noise`` would have: the numbers
        of steps not taken are drawn afterwards and dropped), or ``noise``
        (``standard_normal(noise_shape(n_steps))``), or neither when :meth:`draw_noise` has just
        filled the buffer. On status :data:`NON_FINITE` the returned state is the last finite one."""
        ph = self.physics
        n_steps = int(n_steps)
        inside = self.brownian and rng is not None
        if inside:
            if noise is not None:
                raise ValueError("advance: pass either rng or noise, not both")
            self._use_rng(rng)
        elif self.brownian:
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
        fld, dyn = self.field, self.dynamic
        fld.b0[:] = ph.B0 if b0 is None else b0
        fld.grad[:] = ph.gradient if grad is None else grad
        dyn.pos[:] = state.positions
        dyn.vel[:] = state.velocities
        dyn.om[:] = state.omegas
        if state.moments is not None and np.shape(state.moments) == dyn.pos.shape:
            dyn.mom[:] = state.moments          # (mutual induction: the warm start)
        else:
            dyn.mom[:] = 0.0
        hist = state.contacts
        k = hist.pairs.shape[0]
        if k > self.kmax:
            raise ValueError(f"compiled loop: {k} contacts exceed its buffer of {self.kmax}")
        dyn.pairs[:k] = hist.pairs
        dyn.zeta[:k] = hist.zeta
        if hist.wall_zeta is not None and np.shape(hist.wall_zeta) == dyn.wall_zeta.shape:
            dyn.wall_zeta[:] = hist.wall_zeta
        else:
            dyn.wall_zeta[:] = 0.0
        ctl = self.control[0]
        ctl["steps"] = n_steps
        ctl["k"] = k
        ctl["t"] = state.t
        ctl["dt"] = dt
        ctl["draw"] = 1 if inside else 0
        self._call()
        if inside and int(ctl["drawn"]) < n_steps:
            # leave the generator where draw_noise(rng, n_steps) would have
            rng.standard_normal((n_steps - int(ctl["drawn"])) * 6 * self.particles.n)
        if ctl["status"] == CAPACITY:
            raise ValueError(f"compiled loop: more contacts than its buffer of {self.kmax}")
        if ctl["status"] == NOT_CONVERGED:
            raise ValueError(f"compiled loop: mutual induction did not converge in {MUTUAL_MAX_ITERATIONS} "
                             f"fixed-point sweeps at t = {float(ctl['t']):.3g} s; use the Python path (GMRES) or "
                             "magnetization='linear'")
        self.sweeps = int(ctl["sweeps"])     # most dipole-field sweeps of a step (mutual induction)
        if ctl["status"] == LIST_CAPACITY:
            raise ValueError(f"compiled loop: more pairs within the neighbour list's radius "
                             f"{self.list_cutoff + self.skin:.3g} m than its capacity, list_capacity = "
                             f"{self.list_capacity}; pass a larger list_capacity")
        self.builds = int(ctl["builds"])     # neighbour-list builds of this call
        k = int(ctl["k"])
        walls = self.switches.terms.wall and self.wall_code != 0
        new = State(float(ctl["t"]), dyn.pos.copy(), dyn.vel.copy(), dyn.om.copy(), dyn.mom.copy(),
                    ContactHistory(dyn.pairs[:k].copy(), dyn.zeta[:k].copy(),
                                   dyn.wall_zeta.copy() if walls else None))
        return new, int(ctl["status"]), float(ctl["overlap"]), int(ctl["taken"])


refresh_cache(globals(), ("mrinav.laws", "mrinav.jit", "mrinav.dem.compiled_laws", "mrinav.dem.kernels",
                          "mrinav.dem.kernels_magnetic", "mrinav.dem.kernels_pairs",
                          "mrinav.dem.kernels_contacts", "mrinav.dem.kernels_body", "mrinav.dem.neighbors"))

__all__ = ["METHODS", "MAX_PARTICLES", "LOOP_TERMS", "LINEAR_FLOWS", "OK", "NON_FINITE", "CAPACITY", "LIST_CAPACITY", "NOT_CONVERGED", "SKIN",
           "MUTUAL_TOLERANCE", "MUTUAL_MAX_ITERATIONS", "mutual_moments",
           "build_pairs", "draw_normals", "CONTROL", "Switches", "Params", "Spheres",
           "Dynamic", "Field", "Scratch", "advance_kernel", "unsupported", "MultiStep"]
