"""The navigated body's motion, version 1: continuous junctions and error-controlled integration.

The forces are those of :mod:`mrinav.nav.dynamics` (the laws of :mod:`mrinav.laws`: gradient
force ``M_s V_m G(t)``, buoyant weight, dipole pairs within the plan's cutoff, drag
``6πηa f(Re)/W(λ, Re)`` with the body's drag factors along and across B0, Faxén's
correction, the quasi-steady pulsatile factor). What changes is the geometry at a junction
and the time integration (docs/physics.md §4, "The navigated body, version 1").

**Geometry** (:func:`junction_arrays`). The lumen is the union of every segment's cylinder
(``0 ≤ s ≤ L``, radius ``R``; the root closed at its inlet, a leaf open beyond its outlet)
and, at every bifurcation node ``J``, a ball of the parent's radius: the parent's end disc is
the ball's equator, and each child's start disc lies inside it, so the union has no step.
A body centre stays in the union of these shapes shrunk by its radius ``a_h``; between the
children the shrunk cylinders separate at the divider apex, which is therefore a wall.

**Flow.** In the plane (2-D trees) the flow near a junction is a blend of the stream
functions of the parent's and the children's Poiseuille flows
(:func:`mrinav.laws.junction_stream_2d`, its arguments from :func:`junction_stream_args`):
``h u = ∇ψ × e_z`` with ``ψ = (1 − σ) ψ_p + σ (χ ψ_left + (1 − χ) ψ_right)``, ``σ`` a
smoothstep along the parent's end raised to 1 outside the parent's lumen, ``χ`` the
children's smooth lumen memberships and the divider side, ``h`` the effective depth (1 in a
channel, the chord's ``(4/3)R√(1 − η²)`` on a pipe's mid-plane). ``∇·(h u) = 0`` exactly,
``u`` is continuous, each segment's Poiseuille flow where the weights are 0 or 1 (a child
from ``junc.plain`` on), and each child carries exactly its network flow. In 3-D each
segment ``j`` has its Poiseuille field ``P_j(x) = u_prof(ξ_j) v̄_j d_j`` (zero outside its
lumen, ``ξ_j = |r_j|/R_j``); near the end of a bifurcating segment ``p`` the field is
blended, with a quintic smoothstep ``σ_p`` of the axial coordinate over
``L_p − ℓ_p ≤ s_p ≤ L_p + ℓ_p`` (``ℓ_p``: the parent radius, at most a quarter of the
segment lengths; raised to 1 outside the parent's lumen), between ``P_p`` and the
children's field ``W_p = (P_0² d_0 + P_1² d_1)/(P_0 + P_1)`` (speed-weighted: the single
child's field wherever only one lumen contains the point; not divergence-free). Scalars
that belong to a segment (the wall factor of ``λ = a_h/R_j`` and Faxén's correction) are
blended with the same weights (in 3-D, ``σ`` and ``exp(−ξ_j²)`` between the children). The
field is a function of position only — the same for the parent and both children near
their junction — so it is continuous across every junction and the segment a body belongs
to changes no force.

**Segments** are bookkeeping (route progress, outcome): a body is in segment ``p`` while it
is inside ``p``'s cylinder before its end plane; it leaves for a child across the end plane
or, out of the cylinder's side, into a child's cylinder (a side branch), to the child whose
cylinder alone contains it, else the child on its side of the flow divider
(:func:`mrinav.nav.vessels.divider_geometry`); it returns when it re-enters ``p``'s
cylinder, and inside the junction zone (within ``zone`` of ``J``, reaching beyond the apex)
its child is re-decided the same way. Crossing a leaf's end plane, located inside the step, the
body leaves the tree (status 1) and stops there.

**Integration.** The gradient waveform is piecewise linear in time, with knots at the
start of the propulsion phase and at the ends of each axis' ramps
(:func:`mrinav.nav.scanner.pulse_knots`). Inertial motion, ``m_eff dv/dt = F + C(u − v)``,
is integrated by an exponential Runge–Kutta method (Hochbruck & Ostermann 2005, SIAM J.
Numer. Anal. 43, 1069; three stages, stiff order 3, :func:`_stages_etd`): the drag's
linear relaxation, with the drag coefficient of the step's start, is solved exactly
(φ-functions of ``−h c K/m_eff``) and the rest explicitly, so the relaxation time limits no
step. The whole cycle is one piece: a knot inside a step is a hinge ``Δs (t − κ)₊`` of the
magnetic acceleration, taken out of the explicit part and its response under the frozen
relaxation added in closed form (``σ² φ2``, ``σ³ φ3``, :func:`_hinges`), so the method stays
exact across knots and the relaxation to a terminal velocity under a trapezoidal force in
uniform flow is exact in a few steps per cycle (tested against the closed form); a step
that starts in wall contact ends at the next knot (the contact constraint acts on the
whole force), and a gradient with a jump (a ramp longer than half the propulsion phase)
splits the cycle at its knots. Overdamped motion, ``dx/dt = u(x, t) + C⁻¹F`` (the Reynolds
fixed point iterated to convergence), is integrated piece by piece between the knots by
the embedded Bogacki–Shampine 3(2) pair (Bogacki & Shampine 1989, Appl. Math. Lett. 2, 321;
MATLAB's ``ode23``, SciPy's ``RK23``) with local extrapolation; under a constant force in a steady Poiseuille field,
where the radial motion is linear and the axial one a cubic in time, it reproduces the
closed form exactly (tested). Both schemes have an embedded error estimate; the step is
chosen so that it stays below ``tolerance`` in units of the root's lumen radius (position)
and, for the velocity, of the larger of the tree's largest mean speed and the root radius
× the drag's relaxation rate (a velocity error δv moves the body by δv/λ before it
relaxes). A cycle's first step is proposed from the environment's step-size memory (the
estimate after the previous cycle's first accepted step). A step travels at most half the
narrowest lumen radius beyond the interior of
its segment (the part away from junction blends and zones), so no step crosses a
junction region unseen. There is no fixed cap on the number of steps. Events are located
on the step's cubic Hermite interpolant by bisection: wall contact (the wall is sampled
every travel limit along the step; the step is cut at contact; from there the outward
normal component of the velocity — overdamped — or of the velocity and the acceleration
— inertial, where the impact is inelastic — is removed while the body presses on the
wall, and the position is returned to the wall after every step, a correction of the
order of the local error) and the outlet crossing. Bodies of one environment are one
system (dipole pair forces couple them); overlapping bodies are separated after each
step as in version 0.

:func:`advance_cycle_v1` is the compiled kernel, :func:`advance_cycle_v1_ref` its NumPy
reference twin (the readable definition; tests compare them).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from mrinav import laws
from mrinav.jit import jit_law, njit, njit_kernel, njit_kernel_inline, refresh_cache
from mrinav.nav.dynamics import (WALL_TABLE_X0, WALL_TABLE_X1, _finite_re_factor, _kdf_factor, _pulse_factor,
                                 _wall_lookup, _wall_lookup_ref)
from mrinav.nav.sources import source_force as _source_force
from mrinav.nav.sources import source_force_ref
from mrinav.nav.scanner import (pulse_gradient, pulse_gradient_ref, pulse_integral, pulse_integral_ref, pulse_knots)

_reynolds = jit_law(laws.particle_reynolds)
_stokes = jit_law(laws.stokes_drag)
_pipe_speed = jit_law(laws.poiseuille_pipe_speed)
_chan_speed = jit_law(laws.poiseuille_channel_speed)
_faxen_pipe = jit_law(laws.faxen_correction_pipe)
_faxen_chan = jit_law(laws.faxen_correction_channel)
_dip_force = jit_law(laws.dipole_force_coeffs)
_junction_stream = jit_law(laws.junction_stream_2d)
_segment_stream = jit_law(laws.segment_stream_2d)

#: Default local error target of the within-cycle state (provisional: the convergence study,
#: ``mrinav bench env --convergence``, has not yet been run at full size).
DEFAULT_TOLERANCE = 1e-4
#: Allowed range of ``tolerance``.
TOLERANCE_RANGE = (1e-10, 1e-1)
#: Velocity relaxation time above which the body moves inertially, as a fraction of TR.
INERTIAL_FRACTION = 1e-3
#: Bisection iterations of the event location (θ to 2^-52 of the step).
EVENT_ITERATIONS = 52
#: Most wall samples on a step's interpolant (one per ``step_length`` of its chord).
EVENT_SAMPLES = 16
#: Reynolds fixed point: iterations at most and the relative change that ends it.
RE_ITERATIONS, RE_RTOL = 60, 1e-14
#: A body within this × tolerance × the length scale of a wall at the start of a step is in
#: contact for the step (a band, so that sliding along a wall that curves away — the union's
#: edges — does not chatter between free steps and located contacts).
CONTACT_BAND = 1e-2
#: In contact, a body whose normal velocity is above −this × its speed presses on the wall.
CONTACT_RTOL = 1e-9
#: Below ``exp(−ξ²)`` of this ξ a child's scalar weight is 0 (e^-36 ≈ 2e-16).
XI_CUT = 6.0
#: Membership margin of the 2-D junction field, in radii (:func:`mrinav.laws.junction_stream_2d`):
#: a segment's weight falls from 1 at its wall to 0 at (1 + this) radii from its axis.
JUNCTION_EDGE = 0.25
#: Below this |z| the φ-functions of the exponential stages are summed as their Taylor series.
PHI_SERIES = 0.5
#: Taylor coefficients 1/(j + 3)! of φ3, j = 0 … 12 (Horner from the last).
_PHI3_TAYLOR = tuple(1.0 / math.factorial(j + 3) for j in range(13))
#: After a rejected step the next attempt is ``max(REJECT_MIN, 0.9 err^(−1/2))`` × the step:
#: far from the asymptotic range (a first proposal of a whole phase, steps past the
#: relaxation time) the error grows more slowly than ``h³``, and a square root reaches an
#: acceptable step in fewer attempts.
REJECT_MIN = 0.02
#: The step counters of :func:`advance_cycle_v1`'s ``counters`` columns (the first three
#: always; the others when ``counters`` has as many columns): accepted steps, rejected
#: attempts, located events; accepted steps whose size was set by the end of their piece,
#: by the travel limit; rejected attempts and accepted steps with a body in wall contact at
#: the step's start; rejected attempts of a piece's first step; located wall contacts.
COUNTER_NAMES = ("accepted", "rejected", "events", "piece_end", "travel", "rejected_in_contact",
                 "accepted_in_contact", "rejected_first", "wall_events")
_NCOUNT = len(COUNTER_NAMES)
#: Scratch rows of the kernel: [X0, V0, XS, VS, KX1..4, KV1..4, X1, V1, F, X2, contact flag and wall distance,
#: position error, velocity error, relaxation rates (across, along the field)].
_NWORK = 20


# ---------------------------------------------------------------------------------------
# The junction blend's laws (backend-generic: NumPy arrays, scalars in numba kernels through
# ``jit_law``, casadi symbols in the controllers' prediction model; arithmetic and ``np``
# functions only, no branch on a value, as :mod:`mrinav.laws`)
# ---------------------------------------------------------------------------------------

#: Denominator floor of :func:`children_flow` [m/s] (the speeds there are ≥ 1e-12 m/s or 0).
_SPEED_FLOOR = 1e-300


def junction_blend(s, length, blend):
    """Blend fraction σ [-] of a segment's children at axial coordinate ``s`` [m] on a segment of
    ``length`` [m] whose flow blends over ``length − blend ≤ s ≤ length + blend`` (``blend`` ℓ > 0
    [m]): the quintic smoothstep of ``(s − (L − ℓ))/(2ℓ)`` clamped to [0, 1] (C² at both ends;
    0 before the blend, 1 after)."""
    u = np.minimum(np.maximum((s - (length - blend)) / (2.0 * blend), 0.0), 1.0)
    return u * u * u * (u * (6.0 * u - 15.0) + 10.0)


def children_flow(f, p0, p1, d0, d1):
    """``f ×`` the children's speed-weighted field ``W = (P0² d0 + P1² d1)/(P0 + P1)`` [m/s] (one
    component, or vectors ``d0``, ``d1``): ``p0``, ``p1`` the children's Poiseuille speeds at the
    point [m/s] (0 outside a lumen; 0 where neither lumen holds the point), ``d0``, ``d1`` their
    unit directions; the single child's field wherever only one lumen contains the point."""
    return f * (p0 * p0 * d0 + p1 * p1 * d1) / np.maximum(p0 + p1, _SPEED_FLOOR)


def children_scalar_terms(x0, x1):
    """Unnormalised weights ``(e0, e1)`` of the two children's scalars (wall factor, Faxén's
    correction) at ``x_j = ξ_j²`` (squared radial distance over the child's radius²):
    ``exp(−ξ_j²)``, 0 beyond ``ξ = XI_CUT``, and ½ each where both vanish; a child's weight is
    ``e_j/(e0 + e1)``."""
    cut = XI_CUT * XI_CUT
    e0 = np.exp(-np.minimum(x0, cut)) * (x0 < cut)
    e1 = np.exp(-np.minimum(x1, cut)) * (x1 < cut)
    none = 1.0 * (e0 + e1 <= 0.0)
    return e0 + 0.5 * none, e1 + 0.5 * none


def outside_blend(sig, xi2):
    """The children's share ``σ`` of a parent's blend (3-D) raised to 1 outside the parent's
    lumen: ``1 − (1 − σ) μ``, ``μ = 1 − S((ξ² − 1)/((1 + e)² − 1))`` (``S`` the clamped
    quintic smoothstep, ``ξ²`` the squared radial distance over the parent's radius²,
    ``e`` = :data:`JUNCTION_EDGE`): a side branch's lumen beside the parent's end carries the
    children's field, not a fraction of it."""
    k = (1.0 + JUNCTION_EDGE) * (1.0 + JUNCTION_EDGE) - 1.0
    u = np.minimum(np.maximum((xi2 - 1.0) / k, 0.0), 1.0)
    return 1.0 - (1.0 - sig) * (1.0 - u * u * u * (u * (6.0 * u - 15.0) + 10.0))


_junction_blend = jit_law(junction_blend)
_outside_blend = jit_law(outside_blend)
_children_flow = jit_law(children_flow)
_children_scalar_terms = jit_law(children_scalar_terms)


class JunctionArrays(NamedTuple):
    """Junction geometry of a tree for the v1 kernels (:func:`junction_arrays`)."""

    ends: np.ndarray        #: [S, dim] end node of each segment [m]
    blend: np.ndarray       #: [S] half-length ℓ of the flow blend at the segment's end [m] (0: no children)
    zone: np.ndarray        #: [S] radius of the junction zone around the end node [m] (0: < 2 children)
    sibling: np.ndarray     #: [S] int64 the other child of the parent (−1: none)
    leaf: np.ndarray        #: [S] bool: no children (open outlet)
    flux: np.ndarray        #: [S, 2] flow of each segment for the plane stream function: column 0 a pipe's
                            #: Q = πR²v̄ [m³/s], column 1 a channel's Q per unit depth 2Rv̄ [m²/s]
    base: np.ndarray        #: [S, 2] the stream function on each segment's right-hand wall (2-D; as ``flux``)
    left: np.ndarray        #: [S] int64 the child on the left of the flow (2-D; −1: no children)
    band: np.ndarray        #: [S] half width of the divider transition of the end junction [m] (2-D)
    plain: np.ndarray       #: [S] axial coordinate [m] from which the start junction's field is the
                            #: segment's own Poiseuille flow (2-D; 0 at the root)


class Integrator(NamedTuple):
    """The error control of :func:`advance_cycle_v1`."""

    tolerance: float        #: local error target (``length_scale`` for position, ``speed_scale`` for velocity) [-]
    length_scale: float     #: position error unit [m] (the root's lumen radius)
    speed_scale: float      #: velocity error unit [m/s] (the tree's largest mean speed; inertial: at least
                            #: ``length_scale`` × the drag's relaxation rate)
    step_length: float      #: largest travel per step beyond a segment's interior [m] (half the narrowest lumen radius)


def integrator(tree, tolerance: float = DEFAULT_TOLERANCE) -> Integrator:
    """The :class:`Integrator` record of a :class:`mrinav.nav.vessels.TreeArrays` tree."""
    from mrinav.config import ConfigError

    lo, hi = TOLERANCE_RANGE
    if not lo <= float(tolerance) <= hi:
        raise ConfigError(f"tolerance = {tolerance!r}: allowed range [{lo:g}, {hi:g}]")
    root = int(np.flatnonzero(np.asarray(tree.parent) < 0)[0])
    return Integrator(tolerance=float(tolerance), length_scale=float(tree.radii[root]),
                      speed_scale=float(np.max(np.abs(tree.vmean))), step_length=0.5 * float(np.min(tree.radii)))


def junction_arrays(tree) -> JunctionArrays:
    """The :class:`JunctionArrays` of a :class:`mrinav.nav.vessels.TreeArrays` record.

    The blend half-length is ``ℓ = min(R_p, L_p/4, min L_child/4)``; the zone radius is the
    distance from the node to the point where the children's lumens stop overlapping along
    the divider plane (their apex), plus one parent radius.
    """
    starts, dirs, lens, radii = tree.starts, tree.dirs, tree.lens, tree.radii
    children, parent, div_n, div_c = tree.children, tree.parent, tree.div_n, tree.div_c
    nseg, dim = starts.shape
    ends = starts + lens[:, None] * dirs
    blend = np.zeros(nseg)
    zone = np.zeros(nseg)
    sibling = -np.ones(nseg, dtype=np.int64)
    leaf = children[:, 0] < 0
    for p in range(nseg):
        c0, c1 = children[p]
        if c0 < 0:
            continue
        kids = [c for c in (c0, c1) if c >= 0]
        blend[p] = min(radii[p], 0.25 * lens[p], 0.25 * min(lens[c] for c in kids))
        if c1 >= 0:
            sibling[c0], sibling[c1] = c1, c0
            m = dirs[c0] + dirs[c1]
            m = m - div_n[p] * (m @ div_n[p])
            nm = np.linalg.norm(m)
            m = dirs[p] if nm < 1e-12 else m / nm
            base = ends[p] + div_c[p] * div_n[p]

            def inside_both(t):
                x = base + t * m
                ok = True
                for c in (c0, c1):
                    s = (x - starts[c]) @ dirs[c]
                    r = np.linalg.norm(x - starts[c] - s * dirs[c])
                    ok = ok and r < radii[c]
                return ok

            lo, hi = 0.0, 0.0
            step = radii[p]
            while inside_both(hi + step) and hi < 50 * radii[p]:
                hi += step
            lo, hi = hi, hi + step
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if inside_both(mid):
                    lo = mid
                else:
                    hi = mid
            zone[p] = hi + radii[p]
    flux = np.zeros((nseg, 2))
    base = np.zeros((nseg, 2))
    left = -np.ones(nseg, dtype=np.int64)
    band = np.zeros(nseg)
    plain = np.zeros(nseg)
    if dim == 2:
        flux[:, 0] = math.pi * radii**2 * tree.vmean
        flux[:, 1] = 2.0 * radii * tree.vmean
        order = [int(np.flatnonzero(parent < 0)[0])]
        while order:                                   # bases from the root down
            p = order.pop()
            c0, c1 = children[p]
            if c0 < 0:
                continue
            if c1 < 0:
                left[p] = c0
                base[c0] = base[p]
                band[p] = radii[p]
                order.append(int(c0))
                continue
            mp = np.array([-dirs[p, 1], dirs[p, 0]])
            lc, rc = (c0, c1) if div_n[p] @ mp > 0.0 else (c1, c0)
            left[p] = lc
            base[rc] = base[p]
            base[lc] = base[p] + flux[rc]
            off = div_c[p] if lc == c0 else -div_c[p]
            band[p] = 0.5 * (radii[p] - abs(off))
            order += [int(c0), int(c1)]
        junc = JunctionArrays(ends=np.ascontiguousarray(ends), blend=blend, zone=zone, sibling=sibling,
                              leaf=np.ascontiguousarray(leaf), flux=flux, base=base, left=left, band=band,
                              plain=plain)
        for c in range(nseg):
            p = parent[c]
            if p >= 0:
                plain[c] = _plain_from(tree, junc, p, c)
    return JunctionArrays(ends=np.ascontiguousarray(ends), blend=blend, zone=zone, sibling=sibling,
                          leaf=np.ascontiguousarray(leaf), flux=flux, base=base, left=left, band=band, plain=plain)


def junction_stream_args(tree, junc: JunctionArrays, p: int, pipe: bool) -> tuple:
    """The arguments after the point of :func:`mrinav.laws.junction_stream_2d` for the junction
    at the end of segment ``p`` of a 2-D tree (``pipe``: the pipe's mid-plane, else a channel).

    The flow near that junction is ``h u = ∇ψ × e_z`` with ``(ψ, ψ_x, ψ_y, h, w_p, w_l, w_r) =
    laws.junction_stream_2d(x − J_x, y − J_y, *junction_stream_args(tree, junc, p, pipe))``,
    ``J = junc.ends[p]``: ``u = (ψ_y, −ψ_x) / h`` [m/s] at unit pulse factor. The law is
    backend-generic (NumPy, numba scalars, casadi symbols), so a prediction model can call it
    on its own state. A junction with one child passes that child as both children.
    """
    col = 0 if pipe else 1
    c0, c1 = tree.children[p]
    lc = int(junc.left[p])
    rc = int(c1 if lc == c0 else c0) if c1 >= 0 else lc
    nrm = tree.div_n[p] if lc == c0 else -tree.div_n[p]
    off = tree.div_c[p] if lc == c0 else -tree.div_c[p]
    if c1 < 0:
        nrm, off = np.array([-tree.dirs[p, 1], tree.dirs[p, 0]]), 0.0
    d, dl, dr = tree.dirs[p], tree.dirs[lc], tree.dirs[rc]
    qr = junc.flux[rc, col] if c1 >= 0 else junc.flux[lc, col]
    return (float(d[0]), float(d[1]), float(tree.radii[p]), float(junc.flux[p, col]), float(junc.base[p, col]),
            float(dl[0]), float(dl[1]), float(tree.radii[lc]), float(junc.flux[lc, col]), float(junc.base[lc, col]),
            float(dr[0]), float(dr[1]), float(tree.radii[rc]), float(qr), float(junc.base[rc, col]),
            float(nrm[0]), float(nrm[1]), float(off), float(junc.band[p]), float(junc.blend[p]), JUNCTION_EDGE,
            1.0 if pipe else 0.0)


def _plain_from(tree, junc: JunctionArrays, p: int, c: int) -> float:
    """The axial coordinate of child ``c`` beyond which the field of its start junction is
    exactly the child's own Poiseuille flow over its whole cross-section (a scan in steps of
    R_c/20, the last cross-section where it is not, plus a step)."""
    rc, J = tree.radii[c], junc.ends[p]
    eta = np.linspace(-1.0, 1.0, 41)
    m = np.array([-tree.dirs[c, 1], tree.dirs[c, 0]])
    step = rc / 20.0
    last = -step
    for s in np.arange(0.0, tree.lens[c] + step, step):
        pts = J + s * tree.dirs[c] + (eta * rc)[:, None] * m[None, :]
        ok = True
        for pipe in (True, False):
            args = junction_stream_args(tree, junc, p, pipe)
            _, _, _, _, wp, wl, wr = laws.junction_stream_2d(pts[:, 0] - J[0], pts[:, 1] - J[1], *args)
            mine = wl if c == junc.left[p] else wr
            if tree.children[p, 1] < 0:
                mine = wl + wr
            ok = ok and bool(np.all(mine == 1.0) and np.all(wp == 0.0))
        if not ok:
            last = s
    return float(min(last + step, tree.lens[c]))


def check_tree(tree, junc: JunctionArrays) -> None:
    """Refuse a tree whose segments are too short for the junction blend to end inside them
    (a segment must be longer than the blends and zones at both its ends)."""
    from mrinav.config import ConfigError

    for k in range(tree.lens.shape[0]):
        p = tree.parent[k]
        need = junc.blend[k] + (max(junc.blend[p], junc.zone[p], junc.plain[k]) if p >= 0 else 0.0)
        if tree.lens[k] <= need:
            raise ConfigError(f"tree: segment {k} is {tree.lens[k]:.3g} m long; the v1 junction model needs > "
                              f"{need:.3g} m (blend and junction zone at its ends)")


def inertial_v1(bodies, phys_viscosity: float, repetition_time: float) -> tuple[bool, float]:
    """Whether version 1 moves these bodies inertially: the largest velocity relaxation time
    ``m_eff / (6πηa_h)`` [s] above :data:`INERTIAL_FRACTION` of TR. Returns (inertial, τ)."""
    tau = float(np.max(bodies.effective_mass / laws.stokes_drag(1.0, bodies.hydrodynamic_radius, phys_viscosity)))
    return tau > INERTIAL_FRACTION * repetition_time, tau


# ---------------------------------------------------------------------------------------
# Compiled kernel
# ---------------------------------------------------------------------------------------


@njit_kernel_inline
def _proj(w, m, i, j, starts, dirs):
    """Axial coordinate of point ``w[m, i]`` on segment ``j`` and its squared radial distance."""
    dim = w.shape[2]
    s = 0.0
    for k in range(dim):
        s += (w[m, i, k] - starts[j, k]) * dirs[j, k]
    r2 = 0.0
    for k in range(dim):
        d = w[m, i, k] - starts[j, k] - s * dirs[j, k]
        r2 += d * d
    return s, r2


@njit_kernel_inline
def _prof(xi2, pipe):
    """Poiseuille speed over the mean speed at ``ξ² = (r/R)²`` (0 outside the lumen)."""
    if xi2 >= 1.0:
        return 0.0
    return _pipe_speed(math.sqrt(xi2), 0.0, 1.0, 2.0) if pipe else _chan_speed(math.sqrt(xi2), 1.0, 2.0)


@njit_kernel_inline
def _add_weight(j, wt, wseg, wval, nw):
    if wt > 0.0:
        wseg[nw] = j
        wval[nw] = wt
        return nw + 1
    return nw


@njit_kernel_inline
def _children_field(w, m, i, p, tree, pipe, u, f, wseg, wval, nw, scale):
    """Add ``f ×`` the children's speed-weighted field of segment ``p`` into ``u [dim]``
    and their scalar weights (``scale`` × normalised ``exp(−ξ²)``) into ``wseg``/``wval``."""
    starts, dirs, radii, vmean, children = tree.starts, tree.dirs, tree.radii, tree.vmean, tree.children
    dim = w.shape[2]
    c0, c1 = children[p, 0], children[p, 1]
    if c1 < 0:
        s0, r20 = _proj(w, m, i, c0, starts, dirs)
        p0 = _prof(r20 / (radii[c0] * radii[c0]), pipe) * vmean[c0]
        for k in range(dim):
            u[k] += f * p0 * dirs[c0, k]
        return _add_weight(c0, scale, wseg, wval, nw)
    s0, r20 = _proj(w, m, i, c0, starts, dirs)
    s1, r21 = _proj(w, m, i, c1, starts, dirs)
    x0, x1 = r20 / (radii[c0] * radii[c0]), r21 / (radii[c1] * radii[c1])
    p0 = _prof(x0, pipe) * vmean[c0]
    p1 = _prof(x1, pipe) * vmean[c1]
    for k in range(dim):
        u[k] += _children_flow(f, p0, p1, dirs[c0, k], dirs[c1, k])
    e0, e1 = _children_scalar_terms(x0, x1)
    et = e0 + e1
    nw = _add_weight(c0, scale * e0 / et, wseg, wval, nw)
    return _add_weight(c1, scale * e1 / et, wseg, wval, nw)


@njit_kernel_inline
def _junction_u(w, m, i, p, tree, junc, pipe, u, wseg, wval, nw):
    """The plane junction field at the end of segment ``p`` (:func:`junction_stream_args`,
    :func:`mrinav.laws.junction_stream_2d`) at ``w[m, i]`` into ``u [2]``; the segment
    weights of the scalars appended after ``nw`` (returns their number)."""
    dirs, radii, children, div_n, div_c = tree.dirs, tree.radii, tree.children, tree.div_n, tree.div_c
    col = 0 if pipe else 1
    c0, c1 = children[p, 0], children[p, 1]
    lc = junc.left[p]
    if c1 < 0:
        rc = lc
        nx, ny, off = -dirs[p, 1], dirs[p, 0], 0.0
        qr = junc.flux[lc, col]
    else:
        rc = c1 if lc == c0 else c0
        sg = 1.0 if lc == c0 else -1.0
        nx, ny, off = sg * div_n[p, 0], sg * div_n[p, 1], sg * div_c[p]
        qr = junc.flux[rc, col]
    psi, gx, gy, h, wp, wl, wr = _junction_stream(
        w[m, i, 0] - junc.ends[p, 0], w[m, i, 1] - junc.ends[p, 1], dirs[p, 0], dirs[p, 1], radii[p],
        junc.flux[p, col], junc.base[p, col], dirs[lc, 0], dirs[lc, 1], radii[lc], junc.flux[lc, col],
        junc.base[lc, col], dirs[rc, 0], dirs[rc, 1], radii[rc], qr, junc.base[rc, col], nx, ny, off, junc.band[p],
        junc.blend[p], JUNCTION_EDGE, 1.0 if pipe else 0.0)
    if h > 0.0:
        u[0], u[1] = gy / h, -gx / h
    else:
        u[0], u[1] = 0.0, 0.0
    nw = _add_weight(p, wp, wseg, wval, nw)
    if c1 < 0:
        return _add_weight(lc, wl + wr, wseg, wval, nw)
    nw = _add_weight(lc, wl, wseg, wval, nw)
    return _add_weight(rc, wr, wseg, wval, nw)


@njit_kernel_inline
def _field(w, m, i, lab, tree, junc, pipe, u, wseg, wval):
    """The flow field (unit pulse factor) at ``w[m, i]`` for a body in segment ``lab``: writes
    ``u [dim]`` [m/s] and the segment weights of the scalars; returns their number. In the
    plane, the junction stream function (:func:`_junction_u`) near a junction and the
    segment's Poiseuille flow elsewhere; in 3-D, the blended Poiseuille fields (:func:`_field_blend`)."""
    if w.shape[2] != 2:
        return _field_blend(w, m, i, lab, tree, junc, pipe, u, wseg, wval)
    s, _r = _proj(w, m, i, lab, tree.starts, tree.dirs)
    # the junction whose field holds the point: at lab's end, or at its parent's (one call
    # site of the inlined junction field: each site costs numba a compile of its body)
    jp = -1
    if not junc.leaf[lab] and s > tree.lens[lab] - junc.blend[lab]:
        jp = lab
    elif tree.parent[lab] >= 0 and s < junc.plain[lab]:
        jp = tree.parent[lab]
    if jp >= 0:
        return _junction_u(w, m, i, jp, tree, junc, pipe, u, wseg, wval, 0)
    psi, gx, gy, h = _segment_stream(w[m, i, 0] - tree.starts[lab, 0], w[m, i, 1] - tree.starts[lab, 1],
                                     tree.dirs[lab, 0], tree.dirs[lab, 1], tree.radii[lab],
                                     junc.flux[lab, 0 if pipe else 1], 0.0, 1.0 if pipe else 0.0)
    if h > 0.0:
        u[0], u[1] = gy / h, -gx / h
    else:
        u[0], u[1] = 0.0, 0.0
    wseg[0] = lab
    wval[0] = 1.0
    return 1


@njit_kernel_inline
def _field_blend(w, m, i, lab, tree, junc, pipe, u, wseg, wval):
    """Blended Poiseuille field (unit pulse factor) at ``w[m, i]`` for a body in segment
    ``lab`` (3-D): writes ``u [dim]`` [m/s] and the segment weights of the scalars; returns their number."""
    starts, dirs, lens, radii, vmean, parent = tree.starts, tree.dirs, tree.lens, tree.radii, tree.vmean, tree.parent
    blend, leaf = junc.blend, junc.leaf
    dim = w.shape[2]
    for k in range(dim):
        u[k] = 0.0
    nw = 0
    cp, fp = -1, 0.0
    # the field entering lab: the parent's junction blend (or lab's own Poiseuille field)
    p = parent[lab]
    sk, r2k = _proj(w, m, i, lab, starts, dirs)
    sig_k = 0.0
    if not leaf[lab]:
        sig_k = _junction_blend(sk, lens[lab], blend[lab])
    keep = 1.0 - sig_k
    if keep > 0.0:
        if p < 0:
            pk = _prof(r2k / (radii[lab] * radii[lab]), pipe) * vmean[lab]
            for k in range(dim):
                u[k] += keep * pk * dirs[lab, k]
            nw = _add_weight(lab, keep, wseg, wval, nw)
        else:
            sp, r2p = _proj(w, m, i, p, starts, dirs)
            sig_p = _outside_blend(_junction_blend(sp, lens[p], blend[p]), r2p / (radii[p] * radii[p]))
            if sig_p < 1.0:
                pp = _prof(r2p / (radii[p] * radii[p]), pipe) * vmean[p]
                for k in range(dim):
                    u[k] += keep * (1.0 - sig_p) * pp * dirs[p, k]
                nw = _add_weight(p, keep * (1.0 - sig_p), wseg, wval, nw)
            if sig_p > 0.0:
                cp, fp = p, keep * sig_p
    # the children's fields: of the parent's blend (cp = p), then of lab's own (cp = lab); one
    # call site of the inlined children's field
    for q in range(2):
        if q == 1:
            cp, fp = (lab, sig_k) if sig_k > 0.0 else (-1, 0.0)
        if cp >= 0:
            nw = _children_field(w, m, i, cp, tree, pipe, u, fp, wseg, wval, nw, fp)
    return nw


@njit_kernel_inline
def _wall(w, m, i, lab, a, tree, junc, nrm):
    """Signed distance [m] of ``w[m, i]`` outside the free region of a centre of radius ``a``
    near segment ``lab`` (≤ 0 inside); writes the outward normal of the nearest wall into ``nrm``."""
    starts, dirs, lens, radii, parent, children = tree.starts, tree.dirs, tree.lens, tree.radii, tree.parent, \
        tree.children
    ends, leaf, sibling = junc.ends, junc.leaf, junc.sibling
    dim = w.shape[2]
    best = math.inf
    kind, bj = -1, -1
    p = parent[lab]
    for q in range(7):
        if q == 0:
            j = lab
        elif q == 1:
            j = p
        elif q == 2:
            j = sibling[lab]
        elif q == 3:
            j = children[lab, 0]
        elif q == 4:
            j = children[lab, 1]
        elif q == 5:
            j = p          # ball at lab's start node
        else:
            j = lab if not leaf[lab] else -1   # ball at lab's end node
        if j < 0:
            continue
        if q < 5:
            s, r2 = _proj(w, m, i, j, starts, dirs)
            rn = math.sqrt(r2)
            phi = rn - (radii[j] - a)
            if parent[j] < 0:
                if s > lens[j]:
                    continue
                if -s > phi:
                    if -s < best:
                        best, kind, bj = -s, 2, j
                    continue
            elif s < 0.0 or (s > lens[j] and not leaf[j]):
                continue
            if phi < best:
                best, kind, bj = phi, 0, j
        else:
            d2 = 0.0
            for k in range(dim):
                d = w[m, i, k] - ends[j, k]
                d2 += d * d
            phi = math.sqrt(d2) - (radii[j] - a)
            if phi < best:
                best, kind, bj = phi, 1, j
    if kind == 0:
        s, r2 = _proj(w, m, i, bj, starts, dirs)
        rn = math.sqrt(r2)
        for k in range(dim):
            nrm[k] = (w[m, i, k] - starts[bj, k] - s * dirs[bj, k]) / rn if rn > 0.0 else 0.0
    elif kind == 1:
        dn = 0.0
        for k in range(dim):
            dn += (w[m, i, k] - ends[bj, k]) ** 2
        dn = math.sqrt(dn)
        for k in range(dim):
            nrm[k] = (w[m, i, k] - ends[bj, k]) / dn if dn > 0.0 else 0.0
    elif kind == 2:
        for k in range(dim):
            nrm[k] = -dirs[bj, k]
    else:
        for k in range(dim):
            nrm[k] = 0.0
    return best


@njit_kernel
def _inlet_corner(w, m, i, lab, a, tree, band):
    """Whether a centre of radius ``a`` at ``w[m, i]`` on the root segment ``lab`` touches
    both walls of the inlet's corner within ``band`` [m]: the inlet plane (``s = 0``) and the
    root's lateral wall. The free region is their intersection there, so both constrain the
    motion (the nearest alone would switch between them on round-off)."""
    if tree.parent[lab] >= 0:
        return False
    s, r2 = _proj(w, m, i, lab, tree.starts, tree.dirs)
    return -s >= -band and math.sqrt(r2) - (tree.radii[lab] - a) >= -band


@njit_kernel
def _corner_normal(w, m, i, lab, tree, q, nrm):
    """The outward normal of wall ``q`` of the inlet's corner at ``w[m, i]`` into ``nrm``:
    ``q = 0`` the root's lateral wall (radial), ``q = 1`` the inlet plane (``-dir``)."""
    dim = w.shape[2]
    if q == 1:
        for k in range(dim):
            nrm[k] = -tree.dirs[lab, k]
        return
    s, r2 = _proj(w, m, i, lab, tree.starts, tree.dirs)
    rn = math.sqrt(r2)
    for k in range(dim):
        nrm[k] = (w[m, i, k] - tree.starts[lab, k] - s * tree.dirs[lab, k]) / rn if rn > 0.0 else 0.0


@njit_kernel_inline
def _wall_coeff(re, lre, i, a, wseg, wval, nw, tree, phys, wtab):
    """Blended wall factor Σ w_j W(a/R_j, Re) (table inside its range, the law outside)."""
    if not phys.wall:
        return 1.0
    wsum = 0.0
    for q in range(nw):
        j = wseg[q]
        if WALL_TABLE_X0 <= lre <= WALL_TABLE_X1:
            wsum += wval[q] * _wall_lookup(lre, wtab, i, j)
        else:
            wsum += wval[q] * _kdf_factor(lre, a / tree.radii[j])
    return wsum


@njit_kernel_inline
def _drag(speed, i, a, wseg, wval, nw, tree, phys, wtab):
    """Drag per relative speed c = 6πηa f(Re) / W [N·s/m] at the blended wall factor."""
    re = _reynolds(speed, a, phys.fluid_density, phys.viscosity)
    lre = math.log(re) if re > 0.0 else -math.inf
    f = _finite_re_factor(re, lre) if phys.finite_re else 1.0
    return _stokes(1.0, a, phys.viscosity) * f / _wall_coeff(re, lre, i, a, wseg, wval, nw, tree, phys, wtab)


@njit_kernel
def _source_term(w, mx, i, phys, moment, buoyant_mass, gvec, g):
    """Body ``i``'s magnetic force under a gradient source varying in space into row 14
    (``phys.source_*``, :class:`mrinav.nav.sources.NavSource`): a commanded source's force in
    place of the uniform ``M_s V_m g``, a held source's added to it (a 2-D tree's plane is
    ``z = 0``)."""
    dim = w.shape[2]
    x2 = w[mx, i, 2] if dim == 3 else 0.0
    ax = phys.source_axis_index
    f = _source_force(phys, w[mx, i, 0], w[mx, i, 1], x2, g[ax] if ax >= 0 else 0.0, moment)
    for k in range(dim):
        base = buoyant_mass * gvec[k] if ax >= 0 else w[14, i, k]
        w[14, i, k] = base + f[k]


@njit_kernel_inline
def _rhs(t, w, mx, mv, mkx, mkv, seg, status, b, tree, junc, bodies, phys, wtab, gvec, mdir, g, u, nrm, wseg,
         wval, store_rates):
    """Time derivative of the state in rows ``mx`` (positions) and ``mv`` (velocities) of
    ``w`` at time ``t`` (environment ``b``; ``g [dim]`` the gradient at ``t``), written into
    rows ``mkx``, ``mkv``. Row ``14`` holds the forces (scratch). Inertial, with
    ``store_rates``: the relaxation rates ``c k_⊥/m_eff``, ``c k_∥/m_eff`` [1/s] of the drag
    at this state into row 19 (0 for a body that has left)."""
    nb, dim = w.shape[1], w.shape[2]
    pf = _pulse_factor(t, phys)
    pipe = phys.pipe
    for i in range(nb):
        for k in range(dim):
            w[14, i, k] = bodies.moment[i] * g[k] + bodies.buoyant_mass[i] * gvec[k]
        if phys.source_kind >= 0 and status[b, i] == 0:
            _source_term(w, mx, i, phys, bodies.moment[i], bodies.buoyant_mass[i], gvec, g)
    cutoff = phys.dipole_cutoff
    if nb > 1 and cutoff > 0.0:
        for i in range(nb):
            for j in range(i + 1, nb):
                if status[b, i] != 0 or status[b, j] != 0:
                    continue
                r2 = 0.0
                for k in range(dim):
                    d = w[mx, i, k] - w[mx, j, k]
                    r2 += d * d
                r0 = math.sqrt(r2)
                if r0 >= cutoff or r0 <= 0.0:
                    continue
                r = max(r0, bodies.hydrodynamic_radius[i] + bodies.hydrodynamic_radius[j])
                mi, mj = bodies.moment[i], bodies.moment[j]
                mi_r, mj_r = 0.0, 0.0
                for k in range(dim):
                    rh = (w[mx, i, k] - w[mx, j, k]) / r0
                    mi_r += mi * mdir[k] * rh
                    mj_r += mj * mdir[k] * rh
                c_mj, c_mi, c_r = _dip_force(r, mi_r, mj_r, mi * mj)
                for k in range(dim):
                    rh = (w[mx, i, k] - w[mx, j, k]) / r0
                    fk = c_mj * mj * mdir[k] + c_mi * mi * mdir[k] + c_r * rh
                    w[14, i, k] += fk
                    w[14, j, k] -= fk
    for i in range(nb):
        if status[b, i] != 0:
            for k in range(dim):
                w[mkx, i, k] = 0.0
                w[mkv, i, k] = 0.0
            if store_rates:
                w[19, i, 0] = 0.0
                w[19, i, 1] = 0.0
            continue
        lab = seg[b, i]
        a = bodies.hydrodynamic_radius[i]
        nw = _field(w, mx, i, lab, tree, junc, pipe, u, wseg, wval)
        for k in range(dim):
            u[k] *= pf
        for q in range(nw):     # Faxén's correction, blended
            j = wseg[q]
            lam = a / tree.radii[j]
            fx = _faxen_pipe(tree.vmean[j] * pf, lam) if pipe else _faxen_chan(tree.vmean[j] * pf, lam)
            fx *= 1.0 if phys.faxen else 0.0
            for k in range(dim):
                u[k] += wval[q] * fx * tree.dirs[j, k]
        k_par, k_perp = bodies.drag_along_field[i], bodies.drag_across_field[i]
        contact = w[16, i, 0] > 0.0      # in contact at the step's start: the wall constrains the whole step
        walls = 0 if not contact else (2 if w[16, i, 0] > 1.5 else 1)   # 2: both walls of the inlet's corner
        if walls == 1:
            _wall(w, mx, i, lab, a, tree, junc, nrm)
        # the drag at the relative speed: inertial, at the body's own; overdamped, at the
        # drift's, found by fixed-point iteration (one call site of the inlined drag)
        fn = 0.0
        if phys.inertial:
            rel2 = 0.0
            for k in range(dim):
                d = w[mv, i, k] - u[k]
                rel2 += d * d
            sp = math.sqrt(rel2)
            iterations = 1
        else:
            fm = 0.0
            for k in range(dim):
                fm += w[14, i, k] * mdir[k]
            fn2 = 0.0
            for k in range(dim):
                if k_par == k_perp:
                    w[15, i, k] = w[14, i, k] / k_par
                else:
                    w[15, i, k] = fm * mdir[k] / k_par + (w[14, i, k] - fm * mdir[k]) / k_perp
                fn2 += w[15, i, k] * w[15, i, k]
            fn = math.sqrt(fn2)
            sp = fn / _stokes(1.0, a, phys.viscosity)
            iterations = RE_ITERATIONS
        c = 0.0
        for _ in range(iterations):
            c = _drag(sp, i, a, wseg, wval, nw, tree, phys, wtab)
            if phys.inertial:
                break
            new = fn / c
            done = abs(new - sp) <= RE_RTOL * new
            sp = new
            if done:
                break
        if phys.inertial:
            mass = bodies.effective_mass[i]
            if store_rates:
                w[19, i, 0] = c * k_perp / mass
                w[19, i, 1] = c * k_par / mass
            um = 0.0
            for k in range(dim):
                um += (u[k] - w[mv, i, k]) * mdir[k]
            v2 = 0.0
            for k in range(dim):
                acc = (w[14, i, k] + c * k_perp * (u[k] - w[mv, i, k]) + c * (k_par - k_perp) * um * mdir[k]) / mass
                w[mkv, i, k] = acc
                w[mkx, i, k] = w[mv, i, k]
                v2 += w[mv, i, k] * w[mv, i, k]
            # each wall in contact removes its outward parts (the inlet's corner: two
            # orthogonal walls, one after the other)
            for q in range(walls):
                if walls == 2:
                    _corner_normal(w, mx, i, lab, tree, q, nrm)
                vn, an = 0.0, 0.0
                for k in range(dim):
                    vn += w[mv, i, k] * nrm[k]
                    an += w[mkv, i, k] * nrm[k]
                if vn > 0.0:
                    for k in range(dim):
                        w[mkx, i, k] -= vn * nrm[k]
                # pressed on the wall unless clearly moving away (the sign of a tangential
                # velocity's normal part is round-off)
                if vn >= -CONTACT_RTOL * math.sqrt(v2) and an > 0.0:
                    for k in range(dim):
                        w[mkv, i, k] -= an * nrm[k]
        else:
            scale = sp / fn if fn > 0.0 else 0.0
            for k in range(dim):
                w[mkx, i, k] = u[k] + w[15, i, k] * scale
            for q in range(walls):
                if walls == 2:
                    _corner_normal(w, mx, i, lab, tree, q, nrm)
                vn = 0.0
                for k in range(dim):
                    vn += w[mkx, i, k] * nrm[k]
                if vn > 0.0:
                    for k in range(dim):
                        w[mkx, i, k] -= vn * nrm[k]
            for k in range(dim):
                w[mv, i, k] = w[mkx, i, k]      # the velocity is the drift
                w[mkv, i, k] = 0.0


@njit_kernel_inline
def _child_at(w, m, i, p, tree, junc):
    """The child of ``p`` that ``w[m, i]`` belongs to once out of ``p``'s cylinder: the one
    whose cylinder (``s ≥ 0``, ``r < R``) alone contains it, else the divider side."""
    c0, c1 = tree.children[p, 0], tree.children[p, 1]
    if c1 < 0:
        return c0
    s0, r20 = _proj(w, m, i, c0, tree.starts, tree.dirs)
    s1, r21 = _proj(w, m, i, c1, tree.starts, tree.dirs)
    in0 = s0 >= 0.0 and r20 < tree.radii[c0] * tree.radii[c0]
    in1 = s1 >= 0.0 and r21 < tree.radii[c1] * tree.radii[c1]
    if in0 and not in1:
        return c0
    if in1 and not in0:
        return c1
    side = 0.0
    for k in range(w.shape[2]):
        side += (w[m, i, k] - junc.ends[p, k]) * tree.div_n[p, k]
    return c0 if side > tree.div_c[p] else c1


@njit_kernel_inline
def _in_child(w, m, i, p, tree):
    """Whether ``w[m, i]`` is inside the cylinder (``s ≥ 0``, ``r < R``) of a child of ``p``."""
    for q in range(2):
        c = tree.children[p, q]
        if c >= 0:
            s, r2 = _proj(w, m, i, c, tree.starts, tree.dirs)
            if s >= 0.0 and r2 < tree.radii[c] * tree.radii[c]:
                return True
    return False


@njit_kernel_inline
def _relabel(w, m, i, lab, tree, junc):
    """The segment of ``w[m, i]`` starting from ``lab``: a body is in a segment with
    children while it is inside that segment's cylinder before its end plane; it passes to
    a child across the end plane or, out of the cylinder's side, into a child's cylinder
    (a side branch), to the child whose cylinder alone contains it (the divider side where
    both or neither do), re-decided inside the junction zone."""
    starts, dirs, lens, radii, parent, children = tree.starts, tree.dirs, tree.lens, tree.radii, tree.parent, \
        tree.children
    ends, zone, leaf = junc.ends, junc.zone, junc.leaf
    dim = w.shape[2]
    for _ in range(8):
        p = parent[lab]
        if p >= 0:
            sp, r2p = _proj(w, m, i, p, starts, dirs)
            if sp < lens[p] and r2p < radii[p] * radii[p]:
                lab = p
                continue
            if children[p, 1] >= 0:
                d2 = 0.0
                for k in range(dim):
                    d = w[m, i, k] - ends[p, k]
                    d2 += d * d
                if math.sqrt(d2) < zone[p]:
                    new = _child_at(w, m, i, p, tree, junc)
                    if new != lab:
                        lab = new
                        continue
        if not leaf[lab]:
            s, r2 = _proj(w, m, i, lab, starts, dirs)
            if s >= lens[lab] or (r2 >= radii[lab] * radii[lab] and _in_child(w, m, i, lab, tree)):
                lab = _child_at(w, m, i, lab, tree, junc)
                continue
        break
    return lab


@njit_kernel_inline
def _hermite(w, i, th, h, dim, out_row, end_row):
    """Cubic Hermite interpolant of the position between rows 0 (start) and 12 (end), slopes
    rows 4 and ``end_row``, at fraction ``th``, written into ``w[out_row, i]``."""
    t2, t3 = th * th, th * th * th
    h00, h10, h01, h11 = 2 * t3 - 3 * t2 + 1.0, t3 - 2 * t2 + th, 3 * t2 - 2 * t3, t3 - t2
    for k in range(dim):
        w[out_row, i, k] = (h00 * w[0, i, k] + h10 * h * w[4, i, k] + h01 * w[12, i, k]
                            + h11 * h * w[end_row, i, k])


@njit_kernel_inline
def _free_travel(w, m, i, lab, tree, junc):
    """Axial distance [m] of ``w[m, i]`` from the ends of segment ``lab``'s interior, the part
    away from its junctions (0 inside a blend or a junction zone): the interior reaches from
    ``max(ℓ_p, zone_p, plain)`` after its start (0 at the root) to ``max(ℓ, zone)`` before its end
    (its outlet for a leaf)."""
    p = tree.parent[lab]
    s, _r = _proj(w, m, i, lab, tree.starts, tree.dirs)
    lo = max(junc.blend[p], junc.zone[p], junc.plain[lab]) if p >= 0 else 0.0
    hi = tree.lens[lab] - (0.0 if junc.leaf[lab] else max(junc.blend[lab], junc.zone[lab]))
    return max(0.0, min(s - lo, hi - s))


@njit_kernel_inline
def _gradient(peak, ramp, b, tp, tau0, dt, g):
    """The gradient [T/m] at ``tau0 + dt`` into the propulsion phase into ``g`` (0 in the
    tracking phase, ``tau0 < 0``)."""
    for k in range(g.shape[0]):
        g[k] = pulse_gradient(peak[b, k], ramp[b, k], tp, tau0 + dt) if tau0 >= 0.0 else 0.0


@njit_kernel_inline
def _soft_pulses(peak, ramp, b, tp):
    """Whether every axis' gradient of environment ``b`` is continuous in time (a trapezoid,
    ``2 × ramp ≤ tp``, or no pulse): then the inertial steps may span its knots (hinges)."""
    for k in range(peak.shape[1]):
        if ramp[b, k] > 0.0 and 2.0 * ramp[b, k] > tp:
            return False
    return True


@njit_kernel_inline
def _knot(peak, ramp, b, tp, tprop, k, j):
    """Knot ``j`` (0 … 2) of axis ``k``'s gradient: its time [s] and the change of the
    gradient's slope there [T/m/s] (the start of the propulsion phase ``tprop``, the end of the
    ramp up, the start of the ramp down); slope change 0 for an axis without a pulse."""
    r = ramp[b, k]
    if r <= 0.0:
        return tprop, 0.0
    sl = peak[b, k] / r
    if j == 0:
        return tprop, sl
    if j == 1:
        return tprop + r, -sl
    return tprop + (tp - r), -sl


@njit_kernel_inline
def _next_knot(peak, ramp, b, tp, tprop, t, margin, t1):
    """The first knot of the gradient after ``t + margin`` (``t1`` if none before it)."""
    best = t1
    for k in range(peak.shape[1]):
        for j in range(3):
            kt, sl = _knot(peak, ramp, b, tp, tprop, k, j)
            if sl != 0.0 and t + margin < kt < best:
                best = kt
    return best


@njit_kernel_inline
def _hinges(w, rx, i, b, peak, ramp, tp, tprop, t, hh, tau, cm, mdir, mode):
    """The gradient's knots inside the step ``(t, t + hh)`` as hinges ``Δs (t − κ)₊`` of the
    magnetic acceleration (``cm`` = moment / effective mass; ``Δs`` the slope change): at the
    offset ``tau`` into the step, ``mode`` 0 subtracts their sum from the acceleration row
    ``rx`` (the remainder ``N`` keeps the part linear over the step); ``mode`` 1 adds their
    exact response under the frozen relaxation to the position row ``rx`` and the velocity
    row ``rx + 1``: ``σ³ φ3(−σA) Δs``, ``σ² φ2(−σA) Δs`` with ``σ = tau − (κ − t)``."""
    dim = w.shape[2]
    lp, la = w[19, i, 0], w[19, i, 1]
    for k in range(dim):
        for j in range(3):
            kt, sl = _knot(peak, ramp, b, tp, tprop, k, j)
            rel = kt - t
            if sl == 0.0 or not (0.0 < rel < hh):
                continue
            sg = tau - rel
            if sg <= 0.0:
                continue
            d = cm * sl
            if mode == 0:
                w[rx, i, k] -= d * sg
                continue
            p1p, p2p, p3p = _phis(-sg * lp)
            p1a, p2a, p3a = p1p, p2p, p3p
            if la != lp:
                p1a, p2a, p3a = _phis(-sg * la)
            de = d * mdir[k]
            for kk in range(dim):
                dk = d if kk == k else 0.0
                w[rx, i, kk] += sg * sg * sg * (p3p * dk + (p3a - p3p) * de * mdir[kk])
                w[rx + 1, i, kk] += sg * sg * (p2p * dk + (p2a - p2p) * de * mdir[kk])


#: Bogacki–Shampine 3(2): stage nodes, the rows of A (stages 2–4; the 4th row is the
#: third-order solution, FSAL) and the error weights b − b̂.
_BS_C = (0.0, 0.5, 0.75, 1.0)
_BS_A = ((0.0, 0.0, 0.0), (0.5, 0.0, 0.0), (0.0, 0.75, 0.0), (2.0 / 9.0, 1.0 / 3.0, 4.0 / 9.0))
_BS_E = (-5.0 / 72.0, 1.0 / 12.0, 1.0 / 9.0, -1.0 / 8.0)


@njit_kernel
def _stages(w, seg, status, b, t, t0, hh, tau0, tp, peak, ramp, tree, junc, bodies, phys, wtab, gvec, mdir, g, u,
            nrm, wseg, wval, band, q_first, q_last):
    """Stages ``q_first … q_last`` of a Bogacki–Shampine step of size ``hh`` from ``t``
    (stage 0: the derivative at the start into rows 4/8; stage q ≥ 1: its state from rows
    0/1 and the earlier stages, its derivative into rows 4+q/8+q; the state of stage 3 — the
    third-order solution — stays in rows 12/13, the earlier ones use rows 2/3)."""
    nb, dim = w.shape[1], w.shape[2]
    for q in range(q_first, q_last + 1):
        mx = 0 if q == 0 else (12 if q == 3 else 2)
        if q > 0:
            for i in range(nb):
                for k in range(dim):
                    x = w[0, i, k]
                    v = w[1, i, k]
                    for r in range(q):
                        x += (_BS_A[q][r] * hh) * w[4 + r, i, k]
                        v += (_BS_A[q][r] * hh) * w[8 + r, i, k]
                    w[mx, i, k] = x
                    w[mx + 1, i, k] = v
        tq = t + _BS_C[q] * hh
        _gradient(peak, ramp, b, tp, tau0, tq - t0, g)
        _rhs(tq, w, mx, mx + 1, 4 + q, 8 + q, seg, status, b, tree, junc, bodies, phys, wtab, gvec, mdir, g, u, nrm,
             wseg, wval, q == 0)


@njit_kernel_inline
def _phis(z):
    """``(φ1, φ2, φ3)(z)`` for ``z ≤ 0``, ``φ_k(z) = Σ_j z^j/(j + k)!`` (``φ1 = (e^z − 1)/z``,
    ``φ_{k+1} = (φ_k − 1/k!)/z``): Taylor series of φ3 for ``|z| <`` :data:`PHI_SERIES`, then
    upward; else from ``expm1`` downward."""
    if z > -PHI_SERIES:
        p3 = _PHI3_TAYLOR[12]
        for j in range(11, -1, -1):
            p3 = p3 * z + _PHI3_TAYLOR[j]
        p2 = 0.5 + z * p3
        return 1.0 + z * p2, p2, p3
    p1 = math.expm1(z) / z
    p2 = (p1 - 1.0) / z
    return p1, p2, (p2 - 0.5) / z


@njit_kernel_inline
def _remainder(w, rk, rs, i, mdir):
    """Rows ``rk`` (x- and v-derivative, rows ``rk`` and ``rk + 4``) of body ``i`` become the
    remainder ``N = f − L y`` of the stage state in rows ``rs``/``rs + 1``: ``N_x = ẋ − v``,
    ``N_v = v̇ + A v`` (``A``: the frozen relaxation, rates in row 19)."""
    dim = w.shape[2]
    lp, la = w[19, i, 0], w[19, i, 1]
    ve = 0.0
    for k in range(dim):
        ve += w[rs + 1, i, k] * mdir[k]
    for k in range(dim):
        v = w[rs + 1, i, k]
        w[rk, i, k] -= v
        w[rk + 4, i, k] += lp * v + (la - lp) * ve * mdir[k]


@njit_kernel
def _etd_start(w, seg, status, b, t, tprop, tp, peak, ramp, tree, junc, bodies, phys, wtab, gvec, mdir, g, u, nrm,
               wseg, wval):
    """Stage 0 of :func:`_stages_etd`'s step from ``t``: ``f(y0)`` into rows 4/8, the drag's
    relaxation rates into row 19, the remainder ``N1`` into rows 7/11. (Its own kernel, as
    stages 1–3 are: each compiled once, with one copy of the inlined right-hand side.)"""
    nb, dim = w.shape[1], w.shape[2]
    for k in range(dim):
        g[k] = pulse_gradient(peak[b, k], ramp[b, k], tp, t - tprop)
    _rhs(t, w, 0, 1, 4, 8, seg, status, b, tree, junc, bodies, phys, wtab, gvec, mdir, g, u, nrm, wseg, wval, True)
    for i in range(nb):
        for k in range(dim):
            w[7, i, k] = w[4, i, k]
            w[11, i, k] = w[8, i, k]
        _remainder(w, 7, 0, i, mdir)


@njit_kernel
def _stages_etd(w, seg, status, b, t, hh, tprop, tp, peak, ramp, tree, junc, bodies, phys, wtab, gvec, mdir, g,
                u, nrm, wseg, wval, kn):
    """Stages 1–3 of an exponential Runge–Kutta step of size ``hh`` from
    ``t`` for the inertial motion: ``y = (x, v)``, ``y' = L y + N(t, y)`` with ``L = [[0, I],
    [0, −A]]``, ``A = c K/m_eff`` the drag's linear relaxation frozen at the step's start
    (rates ``c k_∥/m_eff`` along the field, ``c k_⊥/m_eff`` across it) and ``N = f − L y``
    the rest. The method is the three-stage one of stiff order 3 of Hochbruck & Ostermann
    (2005, SIAM J. Numer. Anal. 43, 1069), ``c = (0, 1/3, 2/3)``, ``a32 = 4/3 φ2(2Z/3)``,
    ``b = (φ1 − 3/2 φ2, 0, 3/2 φ2)``, ``Z = hL``, in increment form; it is exact when ``N``
    is constant or linear in time along the step (the relaxation to a terminal velocity
    under a constant or ramped force):

    - stage 0 (:func:`_etd_start`): ``f(y0)`` into rows 4/8, the rates into row 19, ``N1`` into rows 7/11;
    - stage 1: ``Y2 = y0 + h/3 φ1(Z/3) f(y0)`` (rows 2/3), its ``N2`` into rows 5/9;
    - stage 2: ``Y3 = y0 + 2h/3 φ1(2Z/3) f(y0) + 4h/3 φ2(2Z/3) (N2 − N1)``, ``N3`` into rows 6/10;
    - stage 3 (no evaluation): ``y1 = y0 + h φ1(Z) f(y0) + 3h/2 φ2(Z) (N3 − N1)`` into rows
      12/13, and its difference to the embedded second-order solution ``y0 + h φ1(Z) f(y0)
      + 3h φ2(Z) (N2 − N1)``, ``3h/2 φ2(Z) (N3 − 2 N2 + N1)``, into rows 17/18.

    ``φ_k(hL)`` acts on ``(p_x, p_v)`` as ``(p_x/k! + h φ_{k+1}(−hA) p_v, φ_k(−hA) p_v)``.

    The gradient is that of the propulsion phase starting at ``tprop`` (0 before it). Knots
    of the gradient inside the step (:func:`_hinges`; ``kn`` the first knot after ``t``, ∞
    where the steps do not span knots) are taken out of ``N`` and their response added
    exactly to each stage and the solution, so that the method stays exact for a force
    piecewise linear in time across them."""
    nb, dim = w.shape[1], w.shape[2]
    hinged = kn - t < hh
    for q in range(1, 4):
        hq = hh * (1.0 / 3.0 if q == 1 else (2.0 / 3.0 if q == 2 else 1.0))
        for i in range(nb):
            lp, la = w[19, i, 0], w[19, i, 1]
            p1p, p2p, p3p = _phis(-hq * lp)
            p1a, p2a, p3a = p1p, p2p, p3p
            if la != lp:
                p1a, p2a, p3a = _phis(-hq * la)
            # components along the field: of f(y0)_v, of the remainder differences
            ke, de, ee = 0.0, 0.0, 0.0
            for k in range(dim):
                ke += w[8, i, k] * mdir[k]
                if q == 2:
                    de += (w[9, i, k] - w[11, i, k]) * mdir[k]
                elif q == 3:
                    de += (w[10, i, k] - w[11, i, k]) * mdir[k]
                    ee += (w[10, i, k] - 2.0 * w[9, i, k] + w[11, i, k]) * mdir[k]
            for k in range(dim):
                kv = w[8, i, k]
                f1 = p1p * kv + (p1a - p1p) * ke * mdir[k]       # φ1(−hA) v̇0
                f2 = p2p * kv + (p2a - p2p) * ke * mdir[k]       # φ2(−hA) v̇0
                xq = w[0, i, k] + hq * (w[4, i, k] + hq * f2)
                vq = w[1, i, k] + hq * f1
                if q == 1:
                    w[2, i, k] = xq
                    w[3, i, k] = vq
                    continue
                if q == 2:
                    dx, dv = w[5, i, k] - w[7, i, k], w[9, i, k] - w[11, i, k]
                    c2, cn = 4.0 / 3.0 * hh, hq
                else:
                    dx, dv = w[6, i, k] - w[7, i, k], w[10, i, k] - w[11, i, k]
                    c2, cn = 1.5 * hh, hh
                d2 = p2p * dv + (p2a - p2p) * de * mdir[k]       # φ2(−hA) ΔN_v
                d3 = p3p * dv + (p3a - p3p) * de * mdir[k]       # φ3(−hA) ΔN_v
                xq += c2 * (0.5 * dx + cn * d3)
                vq += c2 * d2
                if q == 2:
                    w[2, i, k] = xq
                    w[3, i, k] = vq
                    continue
                w[12, i, k] = xq
                w[13, i, k] = vq
                ex = w[6, i, k] - 2.0 * w[5, i, k] + w[7, i, k]
                ev = w[10, i, k] - 2.0 * w[9, i, k] + w[11, i, k]
                e2 = p2p * ev + (p2a - p2p) * ee * mdir[k]
                e3 = p3p * ev + (p3a - p3p) * ee * mdir[k]
                w[17, i, k] = 1.5 * hh * (0.5 * ex + hh * e3)
                w[18, i, k] = 1.5 * hh * e2
            if hinged and status[b, i] == 0:
                _hinges(w, 2 if q < 3 else 12, i, b, peak, ramp, tp, tprop, t, hh, hq,
                        bodies.moment[i] / bodies.effective_mass[i], mdir, 1)
        if q < 3:
            for k in range(dim):
                g[k] = pulse_gradient(peak[b, k], ramp[b, k], tp, t + hq - tprop)
            _rhs(t + hq, w, 2, 3, 4 + q, 8 + q, seg, status, b, tree, junc, bodies, phys, wtab, gvec, mdir, g, u,
                 nrm, wseg, wval, False)
            for i in range(nb):
                _remainder(w, 4 + q, 2, i, mdir)
                if hinged and status[b, i] == 0:
                    _hinges(w, 8 + q, i, b, peak, ramp, tp, tprop, t, hh, hq,
                            bodies.moment[i] / bodies.effective_mass[i], mdir, 0)

@njit_kernel
def _integrate_piece(w, seg, status, b, t0, t1, tau0, tp, peak, ramp, tree, junc, bodies, phys, wtab, gvec, mdir,
                     integ, g, u, nrm, wseg, wval, coef, h, counters, tprop, soft, step, memo):
    """Integrate environment ``b`` from ``t0`` to ``t1`` [s] (a smooth piece of the cycle;
    ``tau0`` the propulsion-phase time at ``t0``, negative in the tracking phase; ``tprop``
    the start of the propulsion phase). State in rows 0 (positions) and 1 (velocities) of
    ``w``. Inertial: the exponential stages (:func:`_stages_etd`); with ``soft``, ``t0 … t1``
    is the whole cycle and a step spans the gradient's knots (hinges) unless a body is in wall
    contact at its start (then it ends at the next knot); overdamped: Bogacki–Shampine
    (:func:`_stages`). With ``memo``, the step-size estimate after the piece's first accepted
    step is written into ``step[b]`` (the step-size memory). Returns the proposal for the step
    after the piece's last one."""
    nb, dim = w.shape[1], w.shape[2]
    tol = integ.tolerance
    band = CONTACT_BAND * tol * integ.length_scale
    inertial = phys.inertial
    end_row = 13 if inertial else 7
    sx = 1.0 / (tol * integ.length_scale)
    ext = counters.shape[1] >= _NCOUNT
    first = True
    t = t0
    while t < t1:
        hh = min(h, t1 - t)
        if (t1 - t) - hh < 1e-9 * (t1 - t0):
            hh = t1 - t
        # the piece's end shortened the proposed step: if nothing else does, the next piece
        # starts from the proposal, not from the shortened step
        end_cut = hh < h
        why = 3 if hh == t1 - t else 0      # what set the step: 3 the piece's end, 4 the travel limit
        touching = False
        for i in range(nb):     # contact at the start of the step (the wall distance kept in w[16, i, 1])
            w[16, i, 0] = 0.0
            if status[b, i] == 0:
                w[16, i, 1] = _wall(w, 0, i, seg[b, i], bodies.hydrodynamic_radius[i], tree, junc, nrm)
                if w[16, i, 1] >= -band:
                    w[16, i, 0] = 2.0 if _inlet_corner(w, 0, i, seg[b, i], bodies.hydrodynamic_radius[i], tree,
                                                       band) else 1.0
                    touching = True
        if soft and touching:   # the wall constraint acts on the whole force: no knot inside the step
            kt = _next_knot(peak, ramp, b, tp, tprop, t, 1e-9 * (t1 - t0), t1)
            if kt - t < hh:
                hh = kt - t
                end_cut = hh < h
                why = 3
        kn = _next_knot(peak, ramp, b, tp, tprop, t, 0.0, math.inf) if soft else math.inf
        if inertial:
            _etd_start(w, seg, status, b, t, tprop, tp, peak, ramp, tree, junc, bodies, phys, wtab, gvec, mdir, g, u,
                       nrm, wseg, wval)
        else:
            _stages(w, seg, status, b, t, t0, hh, tau0, tp, peak, ramp, tree, junc, bodies, phys, wtab, gvec, mdir, g,
                    u, nrm, wseg, wval, band, 0, 0)
        # travel limit per step: half the narrowest radius beyond the segment's interior
        for i in range(nb):
            if status[b, i] != 0:
                continue
            vv = 0.0
            for k in range(dim):
                vv += w[4, i, k] * w[4, i, k]
            vv = math.sqrt(vv)
            lim = integ.step_length + _free_travel(w, 0, i, seg[b, i], tree, junc)
            if vv * hh > lim:
                hh = lim / vv
                end_cut = False
                why = 4
        while True:
            err = 0.0
            if inertial:
                _stages_etd(w, seg, status, b, t, hh, tprop, tp, peak, ramp, tree, junc, bodies, phys, wtab, gvec, mdir,
                            g, u, nrm, wseg, wval, kn)
                for i in range(nb):
                    if status[b, i] != 0:
                        continue
                    # a velocity error δv moves the body by δv/λ before it relaxes: its unit is
                    # the larger of the speed scale and the length scale × the slower rate λ
                    svi = 1.0 / (tol * max(integ.speed_scale, integ.length_scale * min(w[19, i, 0], w[19, i, 1])))
                    for k in range(dim):
                        err = max(err, abs(w[17, i, k]) * sx, abs(w[18, i, k]) * svi)
            else:
                _stages(w, seg, status, b, t, t0, hh, tau0, tp, peak, ramp, tree, junc, bodies, phys, wtab, gvec,
                        mdir, g, u, nrm, wseg, wval, band, 1, 3)
                for i in range(nb):
                    if status[b, i] != 0:
                        continue
                    for k in range(dim):
                        ex = hh * (_BS_E[0] * w[4, i, k] + _BS_E[1] * w[5, i, k] + _BS_E[2] * w[6, i, k]
                                   + _BS_E[3] * w[7, i, k])
                        err = max(err, abs(ex) * sx)
            fac = 5.0 if err <= 0.0 else min(5.0, max(0.2, 0.9 * err ** (-1.0 / 3.0)))
            if err <= 1.0 or hh <= 1e-14 * max(t1, 1e-300):
                counters[b, 0] += 1
                if ext:
                    if why > 0:
                        counters[b, why] += 1
                    if touching:
                        counters[b, 6] += 1
                break
            counters[b, 1] += 1
            if ext:
                if touching:
                    counters[b, 5] += 1
                if first:
                    counters[b, 7] += 1
            end_cut = False
            why = 0
            hh = hh * max(REJECT_MIN, 0.9 * err ** -0.5)
        if memo and first:
            step[b] = hh * fac
        h_next = max(hh * fac, h) if end_cut else hh * fac
        th_ev, who, what = _events(w, seg, status, b, hh, tree, junc, bodies, nrm, band, end_row, integ.step_length)
        if who >= 0 and th_ev < 1.0:
            # redo the step up to the event (stage 0 is still in its rows); the state of the
            # shortened step is built without evaluating its end derivative
            hh = hh * th_ev
            if inertial:
                _stages_etd(w, seg, status, b, t, hh, tprop, tp, peak, ramp, tree, junc, bodies, phys, wtab, gvec, mdir,
                            g, u, nrm, wseg, wval, kn)
            else:
                _stages(w, seg, status, b, t, t0, hh, tau0, tp, peak, ramp, tree, junc, bodies, phys, wtab, gvec,
                        mdir, g, u, nrm, wseg, wval, band, 1, 2)
                for i in range(nb):
                    for k in range(dim):
                        x = w[0, i, k]
                        v = w[1, i, k]
                        for r in range(3):
                            x += (_BS_A[3][r] * hh) * w[4 + r, i, k]
                            v += (_BS_A[3][r] * hh) * w[8 + r, i, k]
                        w[12, i, k] = x
                        w[13, i, k] = v
            counters[b, 2] += 1
            if ext and what == 1:
                counters[b, 8] += 1
            h_next = max(h_next, 1e-6 * (t1 - t0))     # next: the whole step's proposal
            cut = True
        else:
            cut = hh < t1 - t
        _accept(w, seg, status, b, who, what, tree, junc, bodies, phys, nrm)
        t = t + hh if cut else t1
        h = h_next
        first = False
    return h


@njit_kernel
def _events(w, seg, status, b, hh, tree, junc, bodies, nrm, band, end_row, step_length):
    """The earliest event inside the accepted step (rows 0 → 12, slopes rows 4 and
    ``end_row``; the wall distance at its start in ``w[16, i, 1]``): wall contact (1) or
    outlet crossing (2). The wall is sampled on the step's
    interpolant every ``step_length`` of the chord (at its end for a short step) and the
    first crossing is bisected. Returns (fraction of the step, body, kind); body −1: none."""
    nb, dim = w.shape[1], w.shape[2]
    th_ev, who, what = 2.0, -1, 0
    for i in range(nb):
        if status[b, i] != 0:
            continue
        lab = seg[b, i]
        a = bodies.hydrodynamic_radius[i]
        phi0 = w[16, i, 1]          # the wall distance at the step's start (:func:`_integrate_piece`)
        if phi0 < -band:
            ch = 0.0
            for k in range(dim):
                ch += (w[12, i, k] - w[0, i, k]) ** 2
            ns = min(EVENT_SAMPLES, max(1, int(math.ceil(math.sqrt(ch) / step_length))))
            lo, hi = 0.0, 2.0
            for q in range(1, ns + 1):
                th = q / ns
                row = 12        # the step's end, else its interpolant at th
                if q < ns:
                    _hermite(w, i, th, hh, dim, 15, end_row)
                    row = 15
                phi1 = _wall(w, row, i, lab, a, tree, junc, nrm)
                if phi1 > band:
                    hi = th
                    break
                lo = th
            if hi <= 1.0:
                for _ in range(EVENT_ITERATIONS):
                    mid = 0.5 * (lo + hi)
                    _hermite(w, i, mid, hh, dim, 15, end_row)
                    if _wall(w, 15, i, lab, a, tree, junc, nrm) > 0.0:
                        hi = mid
                    else:
                        lo = mid
                if hi < th_ev:
                    th_ev, who, what = hi, i, 1
        endlab = _relabel(w, 12, i, lab, tree, junc)
        if junc.leaf[endlab]:
            s1, _r = _proj(w, 12, i, endlab, tree.starts, tree.dirs)
            if s1 > tree.lens[endlab]:
                lo, hi = 0.0, 1.0
                for _ in range(EVENT_ITERATIONS):
                    mid = 0.5 * (lo + hi)
                    _hermite(w, i, mid, hh, dim, 15, end_row)
                    if _proj(w, 15, i, endlab, tree.starts, tree.dirs)[0] > tree.lens[endlab]:
                        hi = mid
                    else:
                        lo = mid
                if hi < th_ev:
                    th_ev, who, what = hi, i, 2
    return th_ev, who, what


@njit_kernel
def _accept(w, seg, status, b, who, what, tree, junc, bodies, phys, nrm):
    """Take the step's state (rows 12/13 into 0/1), separate overlapping bodies, return
    bodies outside onto the wall (the body of a located contact onto it, its outward
    velocity removed in inertial mode), stop the body of an outlet event, relabel."""
    nb, dim = w.shape[1], w.shape[2]
    for i in range(nb):
        if status[b, i] != 0:
            continue
        for k in range(dim):
            w[0, i, k] = w[12, i, k]
            w[1, i, k] = w[13, i, k]
    if nb > 1:
        for i in range(nb):
            for j in range(i + 1, nb):
                if status[b, i] != 0 or status[b, j] != 0:
                    continue
                r2 = 0.0
                for k in range(dim):
                    d = w[0, i, k] - w[0, j, k]
                    r2 += d * d
                r = math.sqrt(r2)
                gap = bodies.hydrodynamic_radius[i] + bodies.hydrodynamic_radius[j] - r
                if gap > 0.0 and r > 0.0:
                    for k in range(dim):
                        d = 0.5 * gap * (w[0, i, k] - w[0, j, k]) / r
                        w[0, i, k] += d
                        w[0, j, k] -= d
    for i in range(nb):
        if status[b, i] != 0:
            continue
        lab = seg[b, i]
        a = bodies.hydrodynamic_radius[i]
        if who == i and what == 2:
            status[b, i] = 1
            for k in range(dim):
                w[1, i, k] = 0.0
        else:
            # onto the wall; a centre outside both walls of the inlet's corner is returned
            # onto the second after the first
            for q in range(2 if tree.parent[lab] < 0 else 1):
                phi = _wall(w, 0, i, lab, a, tree, junc, nrm)
                if not (phi > 0.0 or (q == 0 and who == i and what == 1)):
                    break
                for k in range(dim):
                    w[0, i, k] -= phi * nrm[k]
                if phys.inertial:
                    vn = 0.0
                    for k in range(dim):
                        vn += w[1, i, k] * nrm[k]
                    if vn > 0.0:
                        for k in range(dim):
                            w[1, i, k] -= vn * nrm[k]
        seg[b, i] = _relabel(w, 0, i, lab, tree, junc)


@njit_kernel
def advance_kernel_v1(pos, vel, seg, status, time, peak, ramp, cycle, tree, junc, bodies, phys, wtab, gvec, mdir,
                      integ, impulse, counters, step, w, g, u, nrm, wseg, wval, coef, knots):
    """:func:`advance_cycle_v1` with the step-size memory ``step [B]`` [s] (read and updated,
    0: none) and its scratch (``w [16, nb, dim]``, ``g``, ``u``, ``nrm`` [dim], ``wseg`` int64
    [8], ``wval`` [8], ``coef`` [3], ``knots`` [2 dim + 2])."""
    nbatch, nb, dim = pos.shape
    tr, duty = cycle.repetition_time, cycle.duty_cycle
    t_track = (1.0 - duty) * tr
    tp = duty * tr
    for b in range(nbatch):
        moving = False
        for i in range(nb):
            moving = moving or status[b, i] == 0
        if not moving:          # every body has left or stopped: nothing moves (no steps taken)
            for k in range(dim):
                impulse[b, k] = pulse_integral(peak[b, k], ramp[b, k], tp, tp)
            time[b] = time[b] + tr
            continue
        for i in range(nb):
            for k in range(dim):
                w[0, i, k] = pos[b, i, k]
                w[1, i, k] = vel[b, i, k]
        # the cycle's smooth pieces: the tracking phase, then the propulsion phase cut at every
        # axis' ramp knots (sorted; insertion sort of at most 2 dim values)
        nk = 0
        for k in range(dim):
            k1, k2 = pulse_knots(ramp[b, k], tp)
            for kv in (k1, k2):
                if 0.0 < kv < tp:
                    j = nk
                    while j > 0 and knots[j - 1] > kv:
                        knots[j] = knots[j - 1]
                        j -= 1
                    knots[j] = kv
                    nk += 1
        knots[nk] = tp
        nk += 1
        t0 = time[b]
        # the first proposed step: the step-size memory (the estimate after the last cycle's
        # first accepted step, replaced by this cycle's), else the tracking phase's length, or
        # with none (duty 1, a held gradient) the propulsion phase's
        h = step[b] if step[b] > 0.0 else (t_track if t_track > 0.0 else tp)
        memo = True
        tprop = t0 + t_track
        soft = phys.inertial and _soft_pulses(peak, ramp, b, tp) and phys.source_kind < 0
        if soft:
            # inertial, the gradient continuous in time: the whole cycle is one piece, its
            # knots hinges inside the steps (:func:`_stages_etd`)
            _integrate_piece(w, seg, status, b, t0, t0 + tr, -1.0, tp, peak, ramp, tree, junc, bodies, phys, wtab,
                             gvec, mdir, integ, g, u, nrm, wseg, wval, coef, h, counters, tprop, soft, step, memo)
            nk = 0
        elif t_track > 0.0:     # the tracking phase (none at duty 1)
            h = _integrate_piece(w, seg, status, b, t0, t0 + t_track, -1.0, tp, peak, ramp, tree, junc, bodies,
                                 phys, wtab, gvec, mdir, integ, g, u, nrm, wseg, wval, coef, h, counters, tprop,
                                 soft, step, memo)
            memo = False
        prev = 0.0
        for q in range(nk):
            if knots[q] <= prev:
                continue
            h = _integrate_piece(w, seg, status, b, t0 + t_track + prev, t0 + t_track + knots[q], prev, tp, peak,
                                 ramp, tree, junc, bodies, phys, wtab, gvec, mdir, integ, g, u, nrm, wseg, wval, coef,
                                 h, counters, tprop, soft, step, memo)
            memo = False
            prev = knots[q]
        for i in range(nb):
            for k in range(dim):
                pos[b, i, k] = w[0, i, k]
                vel[b, i, k] = w[1, i, k]
        for k in range(dim):
            impulse[b, k] = pulse_integral(peak[b, k], ramp[b, k], tp, tp)
        time[b] = time[b] + tr


@njit
def advance_cycle_v1(pos, vel, seg, status, time, peak, ramp, cycle, tree, junc, bodies, phys, wtab, gvec, mdir,
                     integ, impulse, counters, step=None):
    """Move every body through one MRI cycle with the v1 model (module docstring), in place.

    Arguments as :func:`mrinav.nav.dynamics.advance_cycle` (``cycle``'s sub-step counts are
    not used) plus ``junc`` (:func:`junction_arrays`), ``integ`` (:class:`Integrator`) and
    ``counters`` int64 [B, 3] (accepted steps, rejected steps, located events; added to; with
    as many columns as :data:`COUNTER_NAMES`, also why the steps were short). An environment
    whose bodies have all left or stopped takes no step.

    ``step`` float64 [B] is each environment's step-size memory [s] (an environment's state,
    0 after a reset; None: none kept): the cycle's first step is proposed from it, and the
    error control's estimate of the next step size after the cycle's first accepted step is
    written back (the same phase of the cycle: its start). Without it the first proposal is
    the tracking phase's length (the propulsion phase's at duty 1).
    """
    nbatch, nb, dim = pos.shape
    memory = np.zeros(nbatch) if step is None else step
    advance_kernel_v1(pos, vel, seg, status, time, peak, ramp, cycle, tree, junc, bodies, phys, wtab, gvec, mdir,
                      integ, impulse, counters, memory, np.zeros((_NWORK, nb, dim)), np.zeros(dim), np.zeros(dim),
                      np.zeros(dim), np.zeros(8, dtype=np.int64), np.zeros(8), np.zeros(3), np.zeros(2 * dim + 2))


# ---------------------------------------------------------------------------------------
# NumPy reference twin (one environment at a time; bodies as rows)
# ---------------------------------------------------------------------------------------


class _Ref:
    """The v1 model of one environment in NumPy (the readable definition of the kernel)."""

    def __init__(self, tree, junc, bodies, phys, wtab, gvec, mdir, integ):
        self.tree, self.junc, self.bodies, self.phys = tree, junc, bodies, phys
        self.wtab, self.gvec, self.mdir, self.integ = wtab, gvec, mdir, integ

    # -- geometry ------------------------------------------------------------------
    def proj(self, x, j):
        """Axial coordinate of ``x`` on segment ``j`` and its squared radial distance."""
        t = self.tree
        s = float((x - t.starts[j]) @ t.dirs[j])
        r = x - t.starts[j] - s * t.dirs[j]
        return s, float(r @ r)

    def prof(self, xi2):
        if xi2 >= 1.0:
            return 0.0
        xi = math.sqrt(xi2)
        return float(laws.poiseuille_pipe_speed(xi, 0.0, 1.0, 2.0) if self.phys.pipe
                     else laws.poiseuille_channel_speed(xi, 1.0, 2.0))

    def children_field(self, x, p, f, weights):
        """``f ×`` the speed-weighted field of ``p``'s children; their scalar weights appended."""
        t = self.tree
        c0, c1 = t.children[p]
        if c1 < 0:
            _, r2 = self.proj(x, c0)
            weights.append((c0, f))
            return f * self.prof(r2 / t.radii[c0] ** 2) * t.vmean[c0] * t.dirs[c0]
        x0 = self.proj(x, c0)[1] / t.radii[c0] ** 2
        x1 = self.proj(x, c1)[1] / t.radii[c1] ** 2
        p0, p1 = self.prof(x0) * t.vmean[c0], self.prof(x1) * t.vmean[c1]
        u = children_flow(f, p0, p1, t.dirs[c0], t.dirs[c1])
        e0, e1 = children_scalar_terms(x0, x1)
        weights += [(c0, f * e0 / (e0 + e1)), (c1, f * e1 / (e0 + e1))]
        return u

    def junction_u(self, x, p):
        """The plane junction field at the end of ``p`` (:func:`junction_stream_args`) and the
        scalar weights."""
        t, jn = self.tree, self.junc
        args = junction_stream_args(t, jn, p, bool(self.phys.pipe))
        _, gx, gy, h, wp, wl, wr = laws.junction_stream_2d(x[0] - jn.ends[p, 0], x[1] - jn.ends[p, 1], *args)
        u = np.array([gy / h, -gx / h]) if h > 0.0 else np.zeros(2)
        lc = int(jn.left[p])
        if t.children[p, 1] < 0:
            weights = [(p, wp), (lc, wl + wr)]
        else:
            rc = int(t.children[p, 1] if lc == t.children[p, 0] else t.children[p, 0])
            weights = [(p, wp), (lc, wl), (rc, wr)]
        return u, [(j, wt) for j, wt in weights if wt > 0.0]

    def field(self, x, lab):
        """The flow field at ``x`` (unit pulse factor) and the scalar weights: in the plane, the
        junction stream function near a junction, else the segment's Poiseuille flow; in
        3-D, the blended Poiseuille fields."""
        t, jn = self.tree, self.junc
        if x.shape[0] == 2:
            s = self.proj(x, lab)[0]
            if not jn.leaf[lab] and s > t.lens[lab] - jn.blend[lab]:
                return self.junction_u(x, lab)
            p = t.parent[lab]
            if p >= 0 and s < jn.plain[lab]:
                return self.junction_u(x, p)
            _, gx, gy, h = laws.segment_stream_2d(x[0] - t.starts[lab, 0], x[1] - t.starts[lab, 1], t.dirs[lab, 0],
                                                  t.dirs[lab, 1], t.radii[lab],
                                                  jn.flux[lab, 0 if self.phys.pipe else 1], 0.0,
                                                  1.0 if self.phys.pipe else 0.0)
            return (np.array([gy / h, -gx / h]) if h > 0.0 else np.zeros(2)), [(lab, 1.0)]
        weights: list = []
        u = np.zeros_like(x)
        p = t.parent[lab]
        sk, r2k = self.proj(x, lab)
        sig_k = 0.0 if jn.leaf[lab] else float(junction_blend(sk, t.lens[lab], jn.blend[lab]))
        keep = 1.0 - sig_k
        if keep > 0.0:
            if p < 0:
                u = u + keep * self.prof(r2k / t.radii[lab] ** 2) * t.vmean[lab] * t.dirs[lab]
                weights.append((lab, keep))
            else:
                sp, r2p = self.proj(x, p)
                sig_p = float(outside_blend(float(junction_blend(sp, t.lens[p], jn.blend[p])), r2p / t.radii[p] ** 2))
                if sig_p < 1.0:
                    u = u + keep * (1 - sig_p) * self.prof(r2p / t.radii[p] ** 2) * t.vmean[p] * t.dirs[p]
                    weights.append((p, keep * (1 - sig_p)))
                if sig_p > 0.0:
                    u = u + self.children_field(x, p, keep * sig_p, weights)
        if sig_k > 0.0:
            u = u + self.children_field(x, lab, sig_k, weights)
        return u, [(j, wt) for j, wt in weights if wt > 0.0]

    def wall(self, x, lab, a):
        """Signed distance outside the free region near ``lab`` and the outward normal."""
        t, jn = self.tree, self.junc
        p = t.parent[lab]
        members = [(lab, "cyl"), (p, "cyl"), (jn.sibling[lab], "cyl"), (t.children[lab, 0], "cyl"),
                   (t.children[lab, 1], "cyl"), (p, "ball"), (lab if not jn.leaf[lab] else -1, "ball")]
        best, normal = math.inf, np.zeros_like(x)
        for j, kind in members:
            if j < 0:
                continue
            if kind == "cyl":
                s, r2 = self.proj(x, j)
                rad = x - t.starts[j] - s * t.dirs[j]
                phi = math.sqrt(r2) - (t.radii[j] - a)
                if t.parent[j] < 0:
                    if s > t.lens[j]:
                        continue
                    if -s > phi:
                        if -s < best:
                            best, normal = -s, -t.dirs[j]
                        continue
                elif s < 0 or (s > t.lens[j] and not jn.leaf[j]):
                    continue
                if phi < best:
                    rn = math.sqrt(r2)
                    best, normal = phi, (rad / rn if rn > 0 else np.zeros_like(x))
            else:
                d = x - jn.ends[j]
                dn = float(np.linalg.norm(d))
                phi = dn - (t.radii[j] - a)
                if phi < best:
                    best, normal = phi, (d / dn if dn > 0 else np.zeros_like(x))
        return best, normal

    def inlet_corner(self, x, lab, a, band):
        """Whether ``x`` (radius ``a``) on the root segment ``lab`` touches both walls of the
        inlet's corner within ``band``: the inlet plane and the lateral wall."""
        t = self.tree
        if t.parent[lab] >= 0:
            return False
        s, r2 = self.proj(x, lab)
        return -s >= -band and math.sqrt(r2) - (t.radii[lab] - a) >= -band

    def corner_normals(self, x, lab):
        """The outward normals of the inlet's corner at ``x``: the root's radial one, then
        the inlet plane's (``-dir``)."""
        t = self.tree
        s, r2 = self.proj(x, lab)
        rad = x - t.starts[lab] - s * t.dirs[lab]
        rn = math.sqrt(r2)
        return [rad / rn if rn > 0 else np.zeros_like(x), -t.dirs[lab]]

    def child_at(self, x, p):
        """The child of ``p`` that ``x`` belongs to out of ``p``'s cylinder: the one whose
        cylinder alone contains it, else the divider side."""
        t, jn = self.tree, self.junc
        c0, c1 = t.children[p]
        if c1 < 0:
            return int(c0)
        inside = []
        for c in (c0, c1):
            s, r2 = self.proj(x, c)
            inside.append(s >= 0.0 and r2 < t.radii[c] ** 2)
        if inside[0] != inside[1]:
            return int(c0 if inside[0] else c1)
        return int(c0 if (x - jn.ends[p]) @ t.div_n[p] > t.div_c[p] else c1)

    def relabel(self, x, lab):
        """The segment of ``x`` from ``lab``: in a bifurcating segment while inside its
        cylinder before its end plane; out of it, in :meth:`child_at` (re-decided in the zone)."""
        t, jn = self.tree, self.junc
        for _ in range(8):
            p = t.parent[lab]
            if p >= 0:
                sp, r2p = self.proj(x, p)
                if sp < t.lens[p] and r2p < t.radii[p] ** 2:
                    lab = p
                    continue
                if t.children[p, 1] >= 0 and np.linalg.norm(x - jn.ends[p]) < jn.zone[p]:
                    new = self.child_at(x, p)
                    if new != lab:
                        lab = new
                        continue
            if not jn.leaf[lab]:
                s, r2 = self.proj(x, lab)
                in_child = any(self.proj(x, c)[0] >= 0.0 and self.proj(x, c)[1] < t.radii[c] ** 2
                               for c in t.children[lab] if c >= 0)
                if s >= t.lens[lab] or (r2 >= t.radii[lab] ** 2 and in_child):
                    lab = self.child_at(x, lab)
                    continue
            break
        return int(lab)

    # -- forces and the right-hand side --------------------------------------------
    def drag(self, speed, i, a, weights):
        ph = self.phys
        re = laws.particle_reynolds(speed, a, ph.fluid_density, ph.viscosity)
        f = float(laws.drag_correction(re)) if ph.finite_re else 1.0
        wf = 1.0
        if ph.wall:
            with np.errstate(divide="ignore"):
                lre = math.log(re) if re > 0 else -math.inf
            wf = 0.0
            for j, wt in weights:
                if WALL_TABLE_X0 <= lre <= WALL_TABLE_X1:
                    wf += wt * float(_wall_lookup_ref(np.array(lre), self.wtab, np.array(i), np.array(j)))
                else:
                    wf += wt * float(laws.wall_factor_kdf(a / self.tree.radii[j], re))
        return laws.stokes_drag(1.0, a, ph.viscosity) * f / wf

    def rhs(self, t, X, V, g, seg, status, contact_at_start):
        """(dX/dt, dV/dt, V_used, rates) of the bodies at time ``t`` with gradient ``g``; a
        body in contact at the step's start (``contact_at_start [nb]``) has the wall's
        outward components removed throughout the step. ``rates [nb, 2]``: inertial, the
        drag's relaxation rates ``c k_⊥/m_eff``, ``c k_∥/m_eff`` [1/s] (0 for a body that has left)."""
        bd, ph, tr = self.bodies, self.phys, self.tree
        nb = X.shape[0]
        F = bd.moment[:, None] * g[None, :] + bd.buoyant_mass[:, None] * self.gvec[None, :]
        if ph.source_kind >= 0:      # a gradient source varying in space (kernel: _source_term)
            for i in range(nb):
                if status[i] != 0:
                    continue
                f = source_force_ref(ph, X[i], g, float(bd.moment[i]))
                F[i] = (bd.buoyant_mass[i] * self.gvec if ph.source_axis_index >= 0 else F[i]) + f
        if nb > 1 and ph.dipole_cutoff > 0.0:
            for i in range(nb):
                for j in range(i + 1, nb):
                    if status[i] != 0 or status[j] != 0:
                        continue
                    d = X[i] - X[j]
                    r0 = float(np.linalg.norm(d))
                    if r0 >= ph.dipole_cutoff or r0 <= 0:
                        continue
                    r = max(r0, bd.hydrodynamic_radius[i] + bd.hydrodynamic_radius[j])
                    rh = d / r0
                    mi, mj = bd.moment[i], bd.moment[j]
                    c_mj, c_mi, c_r = laws.dipole_force_coeffs(r, mi * (self.mdir @ rh), mj * (self.mdir @ rh), mi * mj)
                    f = c_mj * mj * self.mdir + c_mi * mi * self.mdir + c_r * rh
                    F[i] += f
                    F[j] -= f
        pf = float(_pulse_factor_ref(t, ph))
        dX, dV, Vout = np.zeros_like(X), np.zeros_like(X), V.copy()
        rates = np.zeros((nb, 2))
        for i in range(nb):
            if status[i] != 0:
                continue
            a = bd.hydrodynamic_radius[i]
            u, weights = self.field(X[i], seg[i])
            u = u * pf
            for j, wt in weights:
                lam = a / tr.radii[j]
                fx = (laws.faxen_correction_pipe(tr.vmean[j] * pf, lam) if ph.pipe
                      else laws.faxen_correction_channel(tr.vmean[j] * pf, lam)) * (1.0 if ph.faxen else 0.0)
                u = u + wt * fx * tr.dirs[j]
            k_par, k_perp = bd.drag_along_field[i], bd.drag_across_field[i]
            contact = bool(contact_at_start[i])
            # the walls in contact: the nearest, or both walls of the inlet's corner
            normals = ([] if not contact else [self.wall(X[i], seg[i], a)[1]] if contact_at_start[i] == 1
                       else self.corner_normals(X[i], seg[i]))
            if ph.inertial:
                c = self.drag(float(np.linalg.norm(V[i] - u)), i, a, weights)
                rates[i] = c * k_perp / bd.effective_mass[i], c * k_par / bd.effective_mass[i]
                um = (u - V[i]) @ self.mdir
                acc = (F[i] + c * k_perp * (u - V[i]) + c * (k_par - k_perp) * um * self.mdir) / bd.effective_mass[i]
                dx = V[i].copy()
                for n in normals:
                    vn, an = V[i] @ n, acc @ n
                    if vn > 0:
                        dx = dx - vn * n
                    if vn >= -CONTACT_RTOL * float(np.linalg.norm(V[i])) and an > 0:
                        acc = acc - an * n
                dX[i], dV[i] = dx, acc
            else:
                fm = F[i] @ self.mdir
                rel = F[i] / k_par if k_par == k_perp else fm * self.mdir / k_par + (F[i] - fm * self.mdir) / k_perp
                fn = float(np.linalg.norm(rel))
                sp = fn / laws.stokes_drag(1.0, a, ph.viscosity)
                for _ in range(RE_ITERATIONS):
                    new = fn / self.drag(sp, i, a, weights)
                    done = abs(new - sp) <= RE_RTOL * new
                    sp = new
                    if done:
                        break
                v = u + rel * (sp / fn if fn > 0 else 0.0)
                for n in normals:
                    vn = v @ n
                    if vn > 0:
                        v = v - vn * n
                dX[i] = v
                Vout[i] = v
        return dX, dV, Vout, rates

    # -- the integrator ------------------------------------------------------------
    def free_travel(self, x, lab):
        """Axial distance of ``x`` from the ends of ``lab``'s interior (away from its junctions)."""
        t, jn = self.tree, self.junc
        p = t.parent[lab]
        s = self.proj(x, lab)[0]
        lo = max(jn.blend[p], jn.zone[p], jn.plain[lab]) if p >= 0 else 0.0
        hi = t.lens[lab] - (0.0 if jn.leaf[lab] else max(jn.blend[lab], jn.zone[lab]))
        return max(0.0, min(s - lo, hi - s))

    def etd(self, t, X, V, k1x, k1v, rates, hh, grad_at, seg, status, cflag, hinges=()):
        """One exponential Runge–Kutta step (the kernel's :func:`_stages_etd`; the gradient's
        knots inside the step, ``hinges``, taken out of ``N`` and added exactly): returns
        ``(X1, V1, error_x, error_v)``."""
        e = self.mdir

        def along(v):
            return (v @ e)[:, None] * e[None, :]

        def relax(v):          # A v
            return rates[:, 0:1] * v + (rates[:, 1:2] - rates[:, 0:1]) * along(v)

        def phi(hq):           # φ1, φ2, φ3 of −hq·rate, [nb, 3] across and along the field
            return (np.array([_phis_ref(-hq * r) for r in rates[:, 0]]),
                    np.array([_phis_ref(-hq * r) for r in rates[:, 1]]))

        def apply(P, k, v):    # φ_{k+1}(−hq A) v
            return P[0][:, k:k + 1] * v + (P[1][:, k:k + 1] - P[0][:, k:k + 1]) * along(v)

        n1x, n1v = k1x - V, k1v + relax(V)
        h1 = hh * (1.0 / 3.0)
        P = phi(h1)
        X2, V2 = X + h1 * (k1x + h1 * apply(P, 1, k1v)), V + h1 * apply(P, 0, k1v)
        K, Gx, Gv = self.hinge_terms(hinges, t, hh, h1, rates, status)
        X2, V2 = X2 + Gx, V2 + Gv
        f2x, f2v, _, _ = self.rhs(t + h1, X2, V2, grad_at(t + h1), seg, status, cflag)
        n2x, n2v = f2x - V2, f2v + relax(V2) - K
        h2 = hh * (2.0 / 3.0)
        P = phi(h2)
        dx, dv = n2x - n1x, n2v - n1v
        X3 = X + h2 * (k1x + h2 * apply(P, 1, k1v)) + 4.0 / 3.0 * hh * (0.5 * dx + h2 * apply(P, 2, dv))
        V3 = V + h2 * apply(P, 0, k1v) + 4.0 / 3.0 * hh * apply(P, 1, dv)
        K, Gx, Gv = self.hinge_terms(hinges, t, hh, h2, rates, status)
        X3, V3 = X3 + Gx, V3 + Gv
        f3x, f3v, _, _ = self.rhs(t + h2, X3, V3, grad_at(t + h2), seg, status, cflag)
        n3x, n3v = f3x - V3, f3v + relax(V3) - K
        P = phi(hh)
        dx, dv = n3x - n1x, n3v - n1v
        ex, ev = n3x - 2.0 * n2x + n1x, n3v - 2.0 * n2v + n1v
        X1 = X + hh * (k1x + hh * apply(P, 1, k1v)) + 1.5 * hh * (0.5 * dx + hh * apply(P, 2, dv))
        V1 = V + hh * apply(P, 0, k1v) + 1.5 * hh * apply(P, 1, dv)
        _, Gx, Gv = self.hinge_terms(hinges, t, hh, hh, rates, status)
        X1, V1 = X1 + Gx, V1 + Gv
        return X1, V1, 1.5 * hh * (0.5 * ex + hh * apply(P, 2, ev)), 1.5 * hh * apply(P, 1, ev)

    def bs3(self, t, X, V, k1x, k1v, hh, grad_at, seg, status, cflag, last=True):
        """One Bogacki–Shampine step: ``(X1, V1, k4x, error_x)`` (without ``last``: the
        third-order state from the first three stages only, ``k4x``/error None)."""
        k2x, k2v, _, _ = self.rhs(t + 0.5 * hh, X + 0.5 * hh * k1x, V + 0.5 * hh * k1v, grad_at(t + 0.5 * hh),
                                  seg, status, cflag)
        k3x, k3v, _, _ = self.rhs(t + 0.75 * hh, X + 0.75 * hh * k2x, V + 0.75 * hh * k2v, grad_at(t + 0.75 * hh),
                                  seg, status, cflag)
        X1 = X + (2 / 9 * hh) * k1x + (1 / 3 * hh) * k2x + (4 / 9 * hh) * k3x
        V1 = V + (2 / 9 * hh) * k1v + (1 / 3 * hh) * k2v + (4 / 9 * hh) * k3v
        if not last:
            return X1, V1, None, None
        k4x, k4v, V1, _ = self.rhs(t + hh, X1, V1, grad_at(t + hh), seg, status, cflag)
        return X1, V1, k4x, hh * (-5 / 72 * k1x + 1 / 12 * k2x + 1 / 9 * k3x - 1 / 8 * k4x)

    def knots(self, peak, ramp, tp, tprop):
        """The gradient's knots: (time, axis, change of the slope) — the start of the
        propulsion phase, the end of the ramp up, the start of the ramp down of every axis
        with a pulse."""
        out = []
        for k in range(peak.shape[0]):
            r = ramp[k]
            if r > 0.0:
                sl = peak[k] / r
                out += [(tprop, k, sl), (tprop + r, k, -sl), (tprop + (tp - r), k, -sl)]
        return out

    def hinge_terms(self, hinges, t, hh, tau, rates, status):
        """The knots inside the step ``(t, t + hh)`` as hinges of the magnetic acceleration
        (the kernel's :func:`_hinges`) at the offset ``tau``: their sum ``K [nb, dim]`` and their
        exact response under the frozen relaxation ``(Γ_x, Γ_v) [nb, dim]``."""
        bd, e = self.bodies, self.mdir
        nb, dim = rates.shape[0], e.shape[0]
        K, Gx, Gv = np.zeros((nb, dim)), np.zeros((nb, dim)), np.zeros((nb, dim))
        cm = bd.moment / bd.effective_mass
        for kt, k, sl in hinges:
            rel = kt - t
            sg = tau - rel
            if not (0.0 < rel < hh) or sg <= 0.0:
                continue
            for i in range(nb):
                if status[i] != 0:
                    continue
                d = cm[i] * sl
                K[i, k] += d * sg
                pp, pa = _phis_ref(-sg * rates[i, 0]), _phis_ref(-sg * rates[i, 1])
                dk = np.zeros(dim)
                dk[k] = d
                Gx[i] += sg ** 3 * (pp[2] * dk + (pa[2] - pp[2]) * (d * e[k]) * e)
                Gv[i] += sg ** 2 * (pp[1] * dk + (pa[1] - pp[1]) * (d * e[k]) * e)
        return K, Gx, Gv

    def piece(self, X, V, seg, status, t0, t1, tau0, tp, peak, ramp, h, counters, tprop, soft, memo=None):
        """Integrate from ``t0`` to ``t1`` (one smooth piece; inertial with ``soft``: the whole
        cycle, steps spanning the gradient's knots unless a body is in wall contact); returns
        (X, V, h). ``memo`` (an array [1]): the step-size estimate after the first accepted step
        is written into it."""
        tr, ph, bd = self.tree, self.phys, self.bodies
        tol = self.integ.tolerance
        nb = X.shape[0]
        band = CONTACT_BAND * tol * self.integ.length_scale
        hinges = self.knots(peak, ramp, tp, tprop) if soft else []

        def grad_at(tt):
            """The gradient at time ``tt`` (inertial: from the propulsion phase's start
            ``tprop``; overdamped: 0 in the tracking phase, ``tau0 < 0``)."""
            if ph.inertial:
                return np.array([float(pulse_gradient_ref(peak[k], ramp[k], tp, tt - tprop))
                                 for k in range(peak.shape[0])])
            if tau0 < 0.0:
                return np.zeros(peak.shape[0])
            return np.array([float(pulse_gradient_ref(peak[k], ramp[k], tp, tau0 + (tt - t0)))
                             for k in range(peak.shape[0])])

        t = t0
        first = True
        while t < t1:
            hh = min(h, t1 - t)
            if (t1 - t) - hh < 1e-9 * (t1 - t0):
                hh = t1 - t
            end_cut = hh < h        # shortened by the piece's end only: the next step from h
            # 0 free, 1 on the nearest wall, 2 on both walls of the inlet's corner
            cflag = np.array([0 if not (status[i] == 0 and self.wall(X[i], seg[i], bd.hydrodynamic_radius[i])[0]
                                        >= -band)
                              else 2 if self.inlet_corner(X[i], seg[i], bd.hydrodynamic_radius[i], band) else 1
                              for i in range(nb)])
            if soft and cflag.any():    # in wall contact: the step ends at the next knot
                later = [kt for kt, _k, sl in hinges if sl != 0.0 and t + 1e-9 * (t1 - t0) < kt < t1]
                kt = min(later) if later else t1
                if kt - t < hh:
                    hh = kt - t
                    end_cut = hh < h
            k1x, k1v, V, rates = self.rhs(t, X, V, grad_at(t), seg, status, cflag)
            act = status == 0
            for i in range(nb):
                if act[i]:
                    vv = float(np.linalg.norm(k1x[i]))
                    lim = self.integ.step_length + self.free_travel(X[i], seg[i])
                    if vv * hh > lim:
                        hh = lim / vv
                        end_cut = False
            while True:
                if ph.inertial:
                    X1, V1, ex, ev = self.etd(t, X, V, k1x, k1v, rates, hh, grad_at, seg, status, cflag, hinges)
                    slope1 = V1
                else:
                    X1, V1, slope1, ex = self.bs3(t, X, V, k1x, k1v, hh, grad_at, seg, status, cflag)
                err = 0.0
                for i in range(nb):
                    if act[i]:
                        err = max(err, float(np.max(np.abs(ex[i]))) / (tol * self.integ.length_scale))
                        if ph.inertial:     # velocity unit: max(speed scale, length scale × slower rate)
                            unit = max(self.integ.speed_scale, self.integ.length_scale * float(np.min(rates[i])))
                            err = max(err, float(np.max(np.abs(ev[i]))) / (tol * unit))
                fac = 5.0 if err <= 0 else min(5.0, max(0.2, 0.9 * err ** (-1 / 3)))
                if err <= 1.0 or hh <= 1e-14 * max(t1, 1e-300):
                    counters[0] += 1
                    break
                counters[1] += 1
                end_cut = False
                hh = hh * max(REJECT_MIN, 0.9 * err ** -0.5)
            if memo is not None and first:
                memo[0] = hh * fac
            first = False
            h_next = max(hh * fac, h) if end_cut else hh * fac

            def herm(i, th):
                t2, t3 = th * th, th ** 3
                return ((2 * t3 - 3 * t2 + 1) * X[i] + (t3 - 2 * t2 + th) * hh * k1x[i] + (3 * t2 - 2 * t3) * X1[i]
                        + (t3 - t2) * hh * slope1[i])

            th_ev, who, what = 2.0, -1, 0
            for i in range(nb):
                if not act[i]:
                    continue
                lab, a = seg[i], bd.hydrodynamic_radius[i]
                if self.wall(X[i], lab, a)[0] < -band:
                    # samples every step_length of the chord, the first crossing bisected
                    ns = min(EVENT_SAMPLES, max(1, math.ceil(float(np.linalg.norm(X1[i] - X[i]))
                                                             / self.integ.step_length)))
                    lo, hi = 0.0, 2.0
                    for q in range(1, ns + 1):
                        th = q / ns
                        if self.wall(X1[i] if q == ns else herm(i, th), lab, a)[0] > band:
                            hi = th
                            break
                        lo = th
                    if hi <= 1.0:
                        for _ in range(EVENT_ITERATIONS):
                            mid = 0.5 * (lo + hi)
                            if self.wall(herm(i, mid), lab, a)[0] > 0:
                                hi = mid
                            else:
                                lo = mid
                        if hi < th_ev:
                            th_ev, who, what = hi, i, 1
                endlab = self.relabel(X1[i], lab)
                if self.junc.leaf[endlab] and self.proj(X1[i], endlab)[0] > tr.lens[endlab]:
                    lo, hi = 0.0, 1.0
                    for _ in range(EVENT_ITERATIONS):
                        mid = 0.5 * (lo + hi)
                        if self.proj(herm(i, mid), endlab)[0] > tr.lens[endlab]:
                            hi = mid
                        else:
                            lo = mid
                    if hi < th_ev:
                        th_ev, who, what = hi, i, 2
            if who >= 0 and th_ev < 1.0:
                hh = hh * th_ev
                if ph.inertial:
                    X1, V1, _, _ = self.etd(t, X, V, k1x, k1v, rates, hh, grad_at, seg, status, cflag, hinges)
                else:   # the drift at t (no end evaluation)
                    X1, V1, _, _ = self.bs3(t, X, V, k1x, k1v, hh, grad_at, seg, status, cflag, last=False)
                counters[2] += 1
                h_next = max(h_next, 1e-6 * (t1 - t0))     # next: the whole step's proposal
                cut = True
            else:
                cut = hh < t1 - t
            X = np.where(act[:, None], X1, X)
            V = np.where(act[:, None], V1, V)
            if nb > 1:
                for i in range(nb):
                    for j in range(i + 1, nb):
                        if not (act[i] and act[j]):
                            continue
                        d = X[i] - X[j]
                        r = float(np.linalg.norm(d))
                        gap = bd.hydrodynamic_radius[i] + bd.hydrodynamic_radius[j] - r
                        if gap > 0 and r > 0:
                            X[i] = X[i] + 0.5 * gap * d / r
                            X[j] = X[j] - 0.5 * gap * d / r
            for i in range(nb):
                if not act[i]:
                    continue
                lab, a = seg[i], bd.hydrodynamic_radius[i]
                if who == i and what == 2:
                    seg[i] = self.relabel(X[i], lab)
                    status[i] = 1
                    V[i] = 0.0
                    continue
                for q in range(2 if tr.parent[lab] < 0 else 1):   # outside both walls of the inlet's corner: onto each
                    phi, n = self.wall(X[i], lab, a)
                    if not (phi > 0 or (q == 0 and who == i and what == 1)):
                        break
                    X[i] = X[i] - phi * n
                    if ph.inertial and V[i] @ n > 0:
                        V[i] = V[i] - (V[i] @ n) * n
                seg[i] = self.relabel(X[i], lab)
            t = t + hh if cut else t1
            h = h_next
        return X, V, h


#: ``(φ1, φ2, φ3)(z)``, ``z ≤ 0``: the kernel's :func:`_phis` run as plain Python
_phis_ref = getattr(_phis, "py_func", _phis)


def _pulse_factor_ref(t, phys):
    return 1.0 + phys.pulsatility * math.sin(2.0 * math.pi * phys.frequency * t) if phys.pulsatility != 0.0 else 1.0


def advance_cycle_v1_ref(pos, vel, seg, status, time, peak, ramp, cycle, tree, junc, bodies, phys, wtab, gvec, mdir,
                         integ, step=None):
    """NumPy reference of :func:`advance_cycle_v1` (inputs not modified but the step-size
    memory ``step [B]``, updated in place as the kernel's). Returns
    ``(pos, vel, seg, status, time, impulse, counters)``."""
    pos, vel, seg, status = pos.copy(), vel.copy(), seg.copy(), status.copy()
    nbatch, nb, dim = pos.shape
    tr, duty = cycle.repetition_time, cycle.duty_cycle
    t_track, tp = (1.0 - duty) * tr, duty * tr
    counters = np.zeros((nbatch, 3), dtype=np.int64)
    model = _Ref(tree, junc, bodies, phys, wtab, gvec, mdir, integ)
    for b in range(nbatch):
        if not np.any(status[b] == 0):
            continue
        knots = sorted(kv for k in range(dim) for kv in (min(ramp[b, k], tp), max(tp - ramp[b, k], 0.0))
                       if 0.0 < kv < tp) + [tp]
        X, V = pos[b].copy(), vel[b].copy()
        t0 = float(time[b])
        tprop = t0 + t_track
        # first proposal: the step-size memory (the estimate after the last cycle's first
        # accepted step; this cycle's replaces it), else the tracking phase's length, or the
        # propulsion phase's
        h = t_track if t_track > 0.0 else tp
        memo = None
        if step is not None:
            if step[b] > 0.0:
                h = float(step[b])
            memo = step[b:b + 1]
        if phys.inertial and not np.any((ramp[b] > 0.0) & (2.0 * ramp[b] > tp)) and phys.source_kind < 0:
            # the gradient continuous in time: one piece, its knots spanned by the steps (the
            # hinges are those of a uniform force: not with a source varying in space)
            X, V, _ = model.piece(X, V, seg[b], status[b], t0, t0 + tr, -1.0, tp, peak[b], ramp[b], h,
                                  counters[b], tprop, True, memo)
            knots = []
        elif t_track > 0.0:     # the tracking phase (none at duty 1)
            X, V, h = model.piece(X, V, seg[b], status[b], t0, t0 + t_track, -1.0, tp, peak[b], ramp[b], h,
                                  counters[b], tprop, False, memo)
            memo = None
        prev = 0.0
        for kv in knots:
            if kv <= prev:
                continue
            X, V, h = model.piece(X, V, seg[b], status[b], t0 + t_track + prev, t0 + t_track + kv, prev, tp, peak[b],
                                  ramp[b], h, counters[b], tprop, False, memo)
            memo = None
            prev = kv
        pos[b], vel[b] = X, V
    impulse = pulse_integral_ref(peak, ramp, tp, tp)
    return pos, vel, seg, status, time + tr, impulse, counters


refresh_cache(globals(), ("mrinav.nav.scanner", "mrinav.laws", "mrinav.jit", "mrinav.nav.dynamics",
                          "mrinav.nav.sources"))
