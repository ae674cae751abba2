"""The navigated body's dynamics: forces, motion, segments, and the compiled step.

Forces (the simulator's laws from :mod:`mrinav.laws`, no second copy):

- gradient force ``F_m = V_m M_s G(t)`` (:func:`laws.gradient_force`; the body is saturated
  by B0, its moment ``M_s V_m`` is along B0);
- gravity and buoyancy ``V_s (ρ_s − ρ_f) g`` (:func:`laws.buoyant_weight`);
- dipole–dipole forces between agglomerates (:func:`laws.dipole_force_coeffs`), only for
  pairs closer than a cutoff (the plan sets it where the pair force falls below a tolerance
  of the gradient force; beyond it the term is skipped);
- drag on the velocity relative to the local flow, ``6πη a_h U · f(Re) / W(λ, Re)`` (times
  the body's drag factors ``drag_along_field``/``drag_across_field`` for the components along
  and across B0: an elongated agglomerate held along B0 has an anisotropic drag) with the
  Schiller–Naumann correction ``f`` (:func:`laws.drag_correction`) and the
  Kehlenbeck–Di Felice wall factor ``W`` (:func:`laws.wall_factor_kdf`, ``λ = a_h/R``) —
  the same combination the steerability analysis uses. ``W`` is the confinement factor of
  axial motion in a tube, applied here to every direction (an approximation: lateral
  motion near a wall is hindered more, Brenner 1961);
- the local flow is the segment's Poiseuille profile at the body centre
  (:func:`laws.poiseuille_pipe_speed`) with Faxén's correction ``(a²/6)∇²u``
  (:func:`laws.faxen_correction_pipe`), times the quasi-steady pulsatile factor;
- walls: a body centre stays at least ``a_h`` inside the lumen (a hard, frictionless
  contact: the position is projected back; in inertial mode the outward velocity is
  removed). Bodies do not overlap each other (pairwise projection).

Motion: overdamped (velocity = flow + the relative velocity the force balance gives, solved
for ``Re`` by fixed-point iteration) or inertial (``m_eff dv/dt = F + c (u − v)`` with the
added mass ``ρ_f V_h/2``, integrated semi-implicitly so any step is stable); :func:`motion_plan`
decides from the velocity relaxation time against the sub-step and says why.

Segments and junctions: a body belongs to one segment; when its axial coordinate passes the
segment end it enters the child on its side of the flow divider
(:func:`mrinav.nav.vessels.divider_geometry`); passing a leaf's end it leaves the tree
(status 1) and stops. Moving upstream behind the parent's end returns it to the parent.

Kernels are batched over environments ``B`` and bodies ``nb`` (:func:`advance_cycle`);
:func:`advance_cycle_ref` is the NumPy reference twin the tests compare against.

Parameters are named records, shared by the kernels and the twin: the tree
(:class:`mrinav.nav.vessels.TreeArrays`), the bodies (:class:`BodyParams`, one array per
property, indexed by body), the model's switches and fluid constants (:class:`Phys`, from
:func:`motion_plan`) and the cycle timing (:class:`mrinav.nav.scanner.Cycle`). They are
named tuples: numba takes each as one argument and compiles a field read
(``phys.viscosity``, ``bodies.moment[i]``) to the same load as an index into a vector, so
the records cost nothing in the kernels (measured: :mod:`mrinav.envs._core`). Adding a
parameter means adding a field to its record and reading it where it is used.
"""


from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from mrinav import laws
from mrinav.constants import BLOOD, MU0, Fluid
from mrinav.jit import jit_law, njit, njit_kernel, njit_kernel_inline, refresh_cache
from mrinav.nav.body import Body, relative_speed
from mrinav.nav.scanner import pulse_integral, pulse_integral_ref
from mrinav.nav.sources import NO_SOURCE

PI = math.pi

# compiled twins of the laws for the kernels (the formulas live only in mrinav.laws)
_reynolds = jit_law(laws.particle_reynolds)
_stokes = jit_law(laws.stokes_drag)
_pipe_speed = jit_law(laws.poiseuille_pipe_speed)
_chan_speed = jit_law(laws.poiseuille_channel_speed)
_faxen_pipe = jit_law(laws.faxen_correction_pipe)
_faxen_chan = jit_law(laws.faxen_correction_channel)
_dip_force = jit_law(laws.dipole_force_coeffs)
#: The drag laws' coefficients, for the log-domain evaluation in :func:`_drag_coefficient`.
_SN, _NEWTON_CD = laws.SCHILLER_NAUMANN, laws.NEWTON_CD
_KDF_P, _KDF_L0 = laws.KDF_P, laws.KDF_LAMBDA0


class BodyParams(NamedTuple):
    """The bodies' constants for the kernels (:func:`body_params`): one float64 array [nb]
    per property, indexed by body."""

    hydrodynamic_radius: np.ndarray     #: a_h [m]
    moment: np.ndarray                  #: M_s V_m [A·m²]
    buoyant_mass: np.ndarray            #: V_s (ρ_s − ρ_f) [kg]
    effective_mass: np.ndarray          #: m_eff (with the added mass) [kg]
    drag_along_field: np.ndarray        #: drag factor along B0 [-]
    drag_across_field: np.ndarray       #: drag factor across B0 [-]


class Phys(NamedTuple):
    """The body model's fluid constants and switches (:func:`motion_plan` decides them)."""

    viscosity: float        #: η [Pa·s]
    fluid_density: float    #: ρ_f [kg/m³]
    pulsatility: float      #: relative amplitude of the quasi-steady pulsatile flow [-]
    frequency: float        #: its frequency [Hz]
    inertial: bool          #: inertial motion (else overdamped)
    finite_re: bool         #: Schiller–Naumann finite-Re drag correction
    wall: bool              #: Kehlenbeck–Di Felice wall factor
    faxen: bool             #: Faxén correction of the flow at the body centre
    pipe: bool              #: round tubes (else plane channels)
    dipole_cutoff: float    #: pair distance [m] beyond which dipole forces are skipped (0: none)
    # a gradient source varying in space (the v1 motion only; the fields of
    # mrinav.nav.sources.NavSource, flat for the parallel drivers; default: none)
    source_kind: int = NO_SOURCE.source_kind
    source_axis_index: int = NO_SOURCE.source_axis_index
    source_scale: float = NO_SOURCE.source_scale
    source_saturation_field: float = NO_SOURCE.source_saturation_field
    source_size: float = NO_SOURCE.source_size
    source_half_length: float = NO_SOURCE.source_half_length
    source_strength: float = NO_SOURCE.source_strength
    source_centre: np.ndarray = NO_SOURCE.source_centre
    source_axis: np.ndarray = NO_SOURCE.source_axis
    source_bias: np.ndarray = NO_SOURCE.source_bias
    source_tensor: np.ndarray = NO_SOURCE.source_tensor


#: Fields of :class:`BodyParams` (:func:`body_params`).
BODY_FIELDS = BodyParams._fields
#: Fields of :class:`Phys` (:func:`motion_plan`).
PHYS_FIELDS = Phys._fields


def body_params(bodies: list[Body], fluid: Fluid = BLOOD) -> BodyParams:
    """The :class:`BodyParams` record of ``bodies``: a_h [m], moment M_s V_m [A·m²],
    V_s(ρ_s−ρ_f) [kg], m_eff [kg], and the drag factors along and across B0 [-]."""
    return BodyParams(
        hydrodynamic_radius=np.array([b.hydrodynamic_radius for b in bodies], dtype=float),
        moment=np.array([b.moment for b in bodies], dtype=float),
        buoyant_mass=np.array([b.solid_volume * (b.particle_density - fluid.density) for b in bodies], dtype=float),
        effective_mass=np.array([b.effective_mass(fluid) for b in bodies], dtype=float),
        drag_along_field=np.array([b.drag_along_field for b in bodies], dtype=float),
        drag_across_field=np.array([b.drag_across_field for b in bodies], dtype=float))


def motion_plan(bodies: list[Body], tree, flow, scanner, fluid: Fluid = BLOOD, substeps: int = 3,
         dipole_tolerance: float = 1e-3, inertial: bool | None = None) -> dict:
    """Decide which terms and approximations the body model uses, each with a reason.

    Returns ``{"phys": Phys record, "reasons": {term: text}}``.
    """
    reasons = {}
    dt = scanner.repetition_time / max(substeps, 1)
    a_min = min(b.hydrodynamic_radius for b in bodies)
    tau = max(b.effective_mass(fluid) / laws.stokes_drag(1.0, b.hydrodynamic_radius, fluid.viscosity) for b in bodies)
    if inertial is None:
        inertial = tau > 0.05 * dt
        reasons["inertia"] = (f"{'inertial' if inertial else 'overdamped'}: velocity relaxation time "
                              f"{tau:.3g} s vs sub-step {dt:.3g} s (inertial above 5 %)")
    else:
        reasons["inertia"] = f"{'inertial' if inertial else 'overdamped'} (forced); relaxation {tau:.3g} s"
    # finite-Re drag: relative speed at the full gradient
    vmax = max(float(relative_speed(laws.gradient_force(b.magnetic_volume, b.saturation_magnetization,
                                                        scanner.max_gradient), b, float(tree.radii.min()), fluid))
               for b in bodies)
    re = float(laws.particle_reynolds(vmax, max(b.hydrodynamic_radius for b in bodies), fluid.density, fluid.viscosity))
    finite_re = re > 0.01
    reasons["finite_re_drag"] = (f"{'on' if finite_re else 'off'}: particle Re ≈ {re:.3g} at full gradient "
                                 f"(Schiller–Naumann correction {float(laws.drag_correction(re)):.4f})")
    lam = a_min / float(tree.radii.max())
    wall = lam > 1e-3
    reasons["wall_factor"] = f"{'on' if wall else 'off'}: smallest λ = a_h/R ≈ {lam:.3g}"
    reasons["faxen"] = "on: Faxén correction of the Poiseuille profile (a²/6)∇²u"
    cutoff = 0.0
    if len(bodies) > 1:
        m = max(b.moment for b in bodies)
        f_ref = min(b.moment for b in bodies) * scanner.max_gradient
        # head-to-tail pair force 6 μ0 m² / (4π r⁴) equals tol × gradient force at the cutoff
        cutoff = (6.0 * MU0 * m * m / (4.0 * PI * dipole_tolerance * f_ref)) ** 0.25
        reasons["dipole_pairs"] = (f"on within {cutoff:.3g} m (pair force < {dipole_tolerance:g} × gradient "
                                   f"force beyond)")
    else:
        reasons["dipole_pairs"] = "off: a single agglomerate"
    phys = Phys(viscosity=float(fluid.viscosity), fluid_density=float(fluid.density),
                pulsatility=float(flow.pulsatility), frequency=float(flow.frequency), inertial=bool(inertial),
                finite_re=bool(finite_re), wall=bool(wall), faxen=True, pipe=tree.cross_section == "pipe",
                dipole_cutoff=float(cutoff))
    return {"phys": phys, "reasons": reasons}


# ---------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------
#
# With numba's reference-counting runtime every view (``pos[b]``) and every array argument
# of a compiled call that is not inlined costs an atomic increment and decrement, executed
# per body and sub-step (about half of a sub-step's time, measured). The kernels here are
# compiled without it (:data:`mrinav.jit.njit_kernel`; scratch comes from the caller), index
# the state as ``pos[b, i, k]`` and advance one environment at a time. The sub-step
# (:func:`_substep_env`) is inlined into :func:`advance_kernel` (:data:`mrinav.jit.njit_kernel_inline`):
# numba passes every array as its whole descriptor (7–15 words) and a record as all its
# fields, ≈ 250 words per call here, per environment and sub-step (measured on the phantom
# batch of 1024: the records had made the called sub-step ≈ 3 % slower than positional
# arrays; inlined, ``advance_kernel`` takes ≈ 25 % less time than before; bitwise the same
# results).


@njit_kernel
def _project_at(pos, b, i, seg, starts, dirs, radial):
    """Axial coordinate [m] of body ``pos[b, i]`` on ``seg``; writes its radial offset into ``radial``."""
    s = 0.0
    for k in range(pos.shape[2]):
        s += (pos[b, i, k] - starts[seg, k]) * dirs[seg, k]
    for k in range(pos.shape[2]):
        radial[k] = pos[b, i, k] - starts[seg, k] - s * dirs[seg, k]
    return s


@njit
def _norm(v):
    s = 0.0
    for k in range(v.shape[0]):
        s += v[k] * v[k]
    return math.sqrt(s)


@njit_kernel
def _clamp_at(pos, vel, b, i, seg, a, starts, dirs, radii, inertial, radial):
    """Project body ``[b, i]`` back inside the lumen of ``seg`` (centre ≥ a from the wall);
    in inertial mode the outward velocity is removed."""
    s = _project_at(pos, b, i, seg, starts, dirs, radial)
    rn = _norm(radial)
    lim = max(radii[seg] - a, 0.0)
    if rn > lim:
        f = lim / rn
        vr = 0.0
        for k in range(pos.shape[2]):
            vr += vel[b, i, k] * radial[k] / rn
        for k in range(pos.shape[2]):
            pos[b, i, k] = starts[seg, k] + s * dirs[seg, k] + radial[k] * f
            if inertial and vr > 0.0:
                vel[b, i, k] -= vr * radial[k] / rn


@njit_kernel
def _flow_speed(xi, vm, lam, phys):
    """Axial speed [m/s] of a free sphere at ``xi`` = distance from the axis / R in the
    Poiseuille flow of mean speed ``vm`` [m/s], with Faxén's correction (``lam = a/R``)."""
    faxen = 1.0 if phys.faxen else 0.0    # the correction times 1 or 0, as the twin
    if phys.pipe:
        return _pipe_speed(xi, 0.0, vm, 2.0) + faxen * _faxen_pipe(vm, lam)
    return _chan_speed(xi, vm, 2.0) + faxen * _faxen_chan(vm, lam)


@njit_kernel
def _pulse_factor(t, phys):
    """Quasi-steady pulsatile factor of the mean flow at time ``t`` [s] (1 if steady)."""
    return 1.0 + phys.pulsatility * math.sin(2.0 * PI * phys.frequency * t) if phys.pulsatility != 0.0 else 1.0


@njit_kernel
def _drag_coefficient(speed, a, lam, phys):
    """Drag per relative speed c = 6πηa f(Re)/W [N·s/m]: :func:`laws.drag_correction` and
    :func:`laws.wall_factor_kdf` (with :func:`laws.kdf_parameters`).

    The five powers of those laws (Re^0.687, Re^0.434, Re^0.524, λ^p, (λ/λ0)^p) are
    evaluated as ``exp(y ln x)`` sharing ``ln Re`` and ``ln λ``: 2–3 logarithms and five
    exponentials instead of five ``pow`` calls, the hot spot of a sub-step. Same formulas
    and coefficients; the result differs from the laws by rounding only (relative error
    ≤ ~1e-15 for Re ≤ 1e3, λ ≥ 1e-6; ``test_drag_coefficient_equals_the_laws`` checks
    1e-13 over that range). The coefficients are the laws' own (``laws.SCHILLER_NAUMANN``,
    ``laws.NEWTON_CD``, ``laws.KDF_P``, ``laws.KDF_LAMBDA0``). The NumPy reference twin uses
    the laws themselves."""
    re = _reynolds(speed, a, phys.fluid_density, phys.viscosity)
    lre = math.log(re) if re > 0.0 else -math.inf   # exp(y · −inf) = 0 = 0^y
    f = _finite_re_factor(re, lre) if phys.finite_re else 1.0
    w = _kdf_factor(lre, lam) if phys.wall else 1.0
    return _stokes(1.0, a, phys.viscosity) * f / w


@njit_kernel
def _finite_re_factor(re, lre):
    """Schiller–Naumann joined to the Newton regime (:func:`laws.drag_correction`) with the
    power as ``exp(0.687 ln Re)``; ``lre`` = ln Re."""
    return max(1.0 + _SN[0] * math.exp(_SN[1] * lre), _NEWTON_CD * re / 24.0)


@njit_kernel
def _kdf_factor(lre, lam):
    """Kehlenbeck–Di Felice wall factor (:func:`laws.kdf_parameters`,
    :func:`laws.wall_factor_kdf`) with its powers as ``exp(y ln x)``; ``lre`` = ln Re."""
    r1 = math.exp(_KDF_P[3] * lre)
    r2 = math.exp(_KDF_L0[3] * lre)
    p = (_KDF_P[0] + _KDF_P[1] * r1) / (1.0 + _KDF_P[2] * r1)
    lambda0 = (_KDF_L0[0] + _KDF_L0[1] * r2) / (1.0 + _KDF_L0[2] * r2)
    llam = math.log(lam)
    return (1.0 - math.exp(p * llam)) / (1.0 + math.exp(p * (llam - math.log(lambda0))))


#: The KDF wall factor of each (body, segment) is tabulated on x = ln Re at
#: ``WALL_TABLE_N`` nodes over [ln 1e-6, ln 1e3] (:func:`wall_table`) and interpolated by
#: cubic Hermite polynomials (:func:`_drag_coefficient_tab`); outside that range the law
#: is evaluated directly. Interpolation error < 1e-8 relative (6e-9 at λ = 0.9, 4e-10 at
#: λ = 0.1; tested), far below the
#: correlation's own uncertainty; it replaces 2 logarithms and 4 exponentials per sub-step.
WALL_TABLE_X0 = math.log(1e-6)
WALL_TABLE_X1 = math.log(1e3)
WALL_TABLE_N = 256
_WT_DX = (WALL_TABLE_X1 - WALL_TABLE_X0) / (WALL_TABLE_N - 1)
_WT_INV_DX = 1.0 / _WT_DX


def wall_table(hydrodynamic_radius: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """KDF wall factor W(λ = a_i/R_s, Re) and dW/d(ln Re) of every body ``i`` (hydrodynamic
    radius ``a_i``: ``BodyParams.hydrodynamic_radius``) in every segment ``s`` (lumen radius
    ``R_s``) at the table's nodes: ``[nb, nseg, WALL_TABLE_N, 2]`` (from
    :func:`laws.wall_factor_kdf`; the derivative by central differences, step 1e-5)."""
    x = WALL_TABLE_X0 + _WT_DX * np.arange(WALL_TABLE_N)
    lam = (np.asarray(hydrodynamic_radius, dtype=float)[:, None] / np.asarray(radii, dtype=float)[None, :])[..., None]
    h = 1e-5
    w = laws.wall_factor_kdf(lam, np.exp(x))
    dw = (laws.wall_factor_kdf(lam, np.exp(x + h)) - laws.wall_factor_kdf(lam, np.exp(x - h))) / (2.0 * h)
    return np.ascontiguousarray(np.stack([w, dw], axis=-1))


@njit_kernel
def _wall_lookup(lre, wtab, i, sg):
    """Cubic Hermite interpolation of ``wtab[i, sg]`` at x = ln Re (inside the table)."""
    u = (lre - WALL_TABLE_X0) * _WT_INV_DX
    k = min(int(u), WALL_TABLE_N - 2)
    t = u - k
    t2 = t * t
    t3 = t2 * t
    return ((2.0 * t3 - 3.0 * t2 + 1.0) * wtab[i, sg, k, 0] + (t3 - 2.0 * t2 + t) * _WT_DX * wtab[i, sg, k, 1]
            + (3.0 * t2 - 2.0 * t3) * wtab[i, sg, k + 1, 0] + (t3 - t2) * _WT_DX * wtab[i, sg, k + 1, 1])


@njit_kernel
def _drag_coefficient_tab(speed, a, lam, phys, wtab, i, sg):
    """:func:`_drag_coefficient` of body ``i`` in segment ``sg`` with the wall factor from
    the table ``wtab`` (:func:`wall_table`) inside its range."""
    re = _reynolds(speed, a, phys.fluid_density, phys.viscosity)
    lre = math.log(re) if re > 0.0 else -math.inf
    f = _finite_re_factor(re, lre) if phys.finite_re else 1.0
    w = 1.0
    if phys.wall:
        w = _wall_lookup(lre, wtab, i, sg) if WALL_TABLE_X0 <= lre <= WALL_TABLE_X1 else _kdf_factor(lre, lam)
    return _stokes(1.0, a, phys.viscosity) * f / w


def _wall_lookup_ref(lre, wtab, body_index, seg):
    """NumPy twin of :func:`_wall_lookup` (any shape; ``lre`` inside the table)."""
    u = (lre - WALL_TABLE_X0) * _WT_INV_DX
    k = np.minimum(u.astype(np.int64), WALL_TABLE_N - 2)
    t = u - k
    tab = wtab[body_index, seg]          # [..., N, 2]
    w0 = np.take_along_axis(tab[..., 0], k[..., None], axis=-1)[..., 0]
    d0 = np.take_along_axis(tab[..., 1], k[..., None], axis=-1)[..., 0]
    w1 = np.take_along_axis(tab[..., 0], k[..., None] + 1, axis=-1)[..., 0]
    d1 = np.take_along_axis(tab[..., 1], k[..., None] + 1, axis=-1)[..., 0]
    t2, t3 = t * t, t * t * t
    return ((2.0 * t3 - 3.0 * t2 + 1.0) * w0 + (t3 - 2.0 * t2 + t) * _WT_DX * d0
            + (3.0 * t2 - 2.0 * t3) * w1 + (t3 - t2) * _WT_DX * d1)


@njit_kernel
def _pair_forces(pos, status, b, bodies, mdir, cutoff, forces):
    """Dipole forces between the bodies of environment ``b`` (added into ``forces [nb, dim]``)."""
    nb, dim = pos.shape[1], pos.shape[2]
    for i in range(nb):
        for j in range(i + 1, nb):
            if status[b, i] != 0 or status[b, j] != 0:
                continue
            r2 = 0.0
            for k in range(dim):
                d = pos[b, i, k] - pos[b, j, k]
                r2 += d * d
            r = math.sqrt(r2)
            if r >= cutoff or r <= 0.0:
                continue
            r = max(r, bodies.hydrodynamic_radius[i] + bodies.hydrodynamic_radius[j])  # contact: touching spheres
            mi, mj = bodies.moment[i], bodies.moment[j]
            mi_r, mj_r = 0.0, 0.0
            for k in range(dim):
                rh = (pos[b, i, k] - pos[b, j, k]) / math.sqrt(r2)
                mi_r += mi * mdir[k] * rh
                mj_r += mj * mdir[k] * rh
            c_mj, c_mi, c_r = _dip_force(r, mi_r, mj_r, mi * mj)
            for k in range(dim):
                rh = (pos[b, i, k] - pos[b, j, k]) / math.sqrt(r2)
                f = c_mj * mj * mdir[k] + c_mi * mi * mdir[k] + c_r * rh
                forces[i, k] += f
                forces[j, k] -= f


@njit_kernel
def _separate(pos, status, b, bodies):
    """Push overlapping bodies of environment ``b`` apart along their centre line (symmetric)."""
    nb, dim = pos.shape[1], pos.shape[2]
    for i in range(nb):
        for j in range(i + 1, nb):
            if status[b, i] != 0 or status[b, j] != 0:
                continue
            r2 = 0.0
            for k in range(dim):
                d = pos[b, i, k] - pos[b, j, k]
                r2 += d * d
            r = math.sqrt(r2)
            gap = bodies.hydrodynamic_radius[i] + bodies.hydrodynamic_radius[j] - r
            if gap > 0.0 and r > 0.0:
                for k in range(dim):
                    d = 0.5 * gap * (pos[b, i, k] - pos[b, j, k]) / r
                    pos[b, i, k] += d
                    pos[b, j, k] -= d


@njit_kernel_inline
def _substep_env(b, j, pos, vel, seg, status, time, peak, ramp, cycle, tree, bodies, phys, wtab, gvec, mdir, forces,
                 radial, g):
    """Sub-step ``j`` of the cycle (the first ``n_t`` in the tracking phase) of environment
    ``b``; ``forces [nb, dim]``, ``radial [dim]``, ``g [dim]`` are scratch."""
    nb, dim = pos.shape[1], pos.shape[2]
    starts, dirs, lens, radii, vmean = tree.starts, tree.dirs, tree.lens, tree.radii, tree.vmean
    children, parent, div_n, div_c = tree.children, tree.parent, tree.div_n, tree.div_c
    inertial = phys.inertial
    tr, duty = cycle.repetition_time, cycle.duty_cycle
    n_t, n_p = cycle.tracking_substeps, cycle.propulsion_substeps
    t_track = (1.0 - duty) * tr
    tp = duty * tr
    if j < n_t:
        dt = t_track / n_t
        t = time[b] + (j + 0.5) * dt
        for k in range(dim):
            g[k] = 0.0
    else:
        dt = tp / n_p
        jp = j - n_t
        t = time[b] + t_track + (jp + 0.5) * dt
        for k in range(dim):
            g[k] = (pulse_integral(peak[b, k], ramp[b, k], tp, (jp + 1) * dt)
                    - pulse_integral(peak[b, k], ramp[b, k], tp, jp * dt)) / dt
    pulse = _pulse_factor(t, phys)
    for i in range(nb):
        for k in range(dim):
            forces[i, k] = bodies.moment[i] * g[k] + bodies.buoyant_mass[i] * gvec[k]  # M_s V_m G + V_s(ρ−ρ_f) g
    if nb > 1 and phys.dipole_cutoff > 0.0:
        _pair_forces(pos, status, b, bodies, mdir, phys.dipole_cutoff, forces)
    for i in range(nb):
        if status[b, i] != 0:
            continue
        sg = seg[b, i]
        a = bodies.hydrodynamic_radius[i]
        lam = a / radii[sg]
        _project_at(pos, b, i, sg, starts, dirs, radial)
        uf = _flow_speed(_norm(radial) / radii[sg], vmean[sg] * pulse, lam, phys)
        if inertial:
            rel2 = 0.0
            for k in range(dim):
                d = vel[b, i, k] - uf * dirs[sg, k]
                rel2 += d * d
            c = _drag_coefficient_tab(math.sqrt(rel2), a, lam, phys, wtab, i, sg)
            m = bodies.effective_mass[i]
            k_par, k_perp = bodies.drag_along_field[i], bodies.drag_across_field[i]
            if k_par == k_perp:     # isotropic drag c k
                ck = c * k_par
                for k in range(dim):
                    vel[b, i, k] = (vel[b, i, k] + dt / m * (forces[i, k] + ck * uf * dirs[sg, k])) / (1.0 + dt * ck / m)
            else:                   # drag c k∥ along B0 (mdir), c k⊥ across: solve per direction
                um = 0.0
                for k in range(dim):
                    um += uf * dirs[sg, k] * mdir[k]
                rm = 0.0
                for k in range(dim):
                    radial[k] = vel[b, i, k] + dt / m * (forces[i, k] + c * k_perp * uf * dirs[sg, k]
                                                         + c * (k_par - k_perp) * um * mdir[k])
                    rm += radial[k] * mdir[k]
                d_par, d_perp = 1.0 + dt * c * k_par / m, 1.0 + dt * c * k_perp / m
                for k in range(dim):
                    vel[b, i, k] = rm * mdir[k] / d_par + (radial[k] - rm * mdir[k]) / d_perp
        else:
            # relative velocity C⁻¹F with C = c (k∥ m̂m̂ + k⊥ (I − m̂m̂)); the Re fixed point on its norm
            k_par, k_perp = bodies.drag_along_field[i], bodies.drag_across_field[i]
            fm = 0.0
            for k in range(dim):
                fm += forces[i, k] * mdir[k]
            fn2 = 0.0
            for k in range(dim):
                if k_par == k_perp:
                    radial[k] = forces[i, k] / k_par
                else:
                    radial[k] = fm * mdir[k] / k_par + (forces[i, k] - fm * mdir[k]) / k_perp
                fn2 += radial[k] * radial[k]
            fn = math.sqrt(fn2)
            c0 = _stokes(1.0, a, phys.viscosity)
            u = fn / c0
            for _ in range(4):
                u = fn / _drag_coefficient_tab(u, a, lam, phys, wtab, i, sg)
            scale = u / fn if fn > 0.0 else 0.0
            for k in range(dim):
                vel[b, i, k] = uf * dirs[sg, k] + radial[k] * scale
        for k in range(dim):
            pos[b, i, k] += vel[b, i, k] * dt
        # junctions
        s = _project_at(pos, b, i, sg, starts, dirs, radial)
        if s > lens[sg]:
            c0i, c1i = children[sg, 0], children[sg, 1]
            if c0i < 0:
                status[b, i] = 1
                continue
            if c1i < 0:
                sg = c0i
            else:
                side = 0.0
                for k in range(dim):
                    side += radial[k] * div_n[sg, k]
                sg = c0i if side > div_c[sg] else c1i
        elif s < 0.0:
            if parent[sg] >= 0:
                # back upstream only once behind the parent's end (straight segments overlap
                # near a junction: a body just past it can project to s < 0 on the child)
                ps = _project_at(pos, b, i, parent[sg], starts, dirs, radial)
                if ps < lens[parent[sg]]:
                    sg = parent[sg]
            else:
                for k in range(dim):
                    pos[b, i, k] -= s * dirs[sg, k]
                if inertial:
                    vn = 0.0
                    for k in range(dim):
                        vn += vel[b, i, k] * dirs[sg, k]
                    if vn < 0.0:
                        for k in range(dim):
                            vel[b, i, k] -= vn * dirs[sg, k]
        seg[b, i] = sg
        _clamp_at(pos, vel, b, i, sg, a, starts, dirs, radii, inertial, radial)
    if nb > 1:
        _separate(pos, status, b, bodies)
        for i in range(nb):
            if status[b, i] == 0:
                _clamp_at(pos, vel, b, i, seg[b, i], bodies.hydrodynamic_radius[i], starts, dirs, radii, inertial,
                          radial)


@njit
def advance_cycle(pos, vel, seg, status, time, peak, ramp, cycle, tree, bodies, phys, wtab, gvec, mdir, impulse):
    """Move every body through one MRI cycle (tracking phase, then propulsion), in place.

    Parameters
    ----------
    pos, vel : [B, nb, dim] m, m/s
    seg, status : int64 [B, nb] (status 0 in the tree, 1 left through an outlet)
    time : [B] s (advanced by TR)
    peak, ramp : [B, dim] T/m, s — this cycle's trapezoid (:func:`mrinav.nav.scanner.gradient_pulses`)
    cycle : :class:`mrinav.nav.scanner.Cycle` (TR, duty, tracking and propulsion sub-steps)
    tree : :class:`mrinav.nav.vessels.TreeArrays` (:func:`mrinav.nav.vessels.tree_arrays`)
    bodies : :class:`BodyParams` (:func:`body_params`); phys : :class:`Phys` (:func:`motion_plan`)
    wtab : [nb, S, N, 2] wall-factor table (:func:`wall_table`; build it once per tree and bodies)
    gvec : [dim] gravity [m/s²]; mdir : [dim] unit moment direction (B0)
    impulse : [B, dim] out — ∫G dt over the propulsion phase [T·s/m]

    Environments are independent: each runs all its sub-steps in turn (one compiled call
    per batch; a call per environment would pass ~20 arrays, whose reference counting costs
    more than the arithmetic).
    """
    nbatch, nb, dim = pos.shape
    advance_kernel(pos, vel, seg, status, time, peak, ramp, cycle, tree, bodies, phys, wtab, gvec, mdir, impulse,
                   np.zeros((nb, dim)), np.zeros(dim), np.zeros(dim))


@njit_kernel
def advance_kernel(pos, vel, seg, status, time, peak, ramp, cycle, tree, bodies, phys, wtab, gvec, mdir, impulse,
                   forces, radial, g):
    """:func:`advance_cycle` with its scratch ``forces [nb, dim]``, ``radial [dim]``, ``g [dim]``
    (compiled without reference counting, see :data:`mrinav.jit.njit_kernel`)."""
    nbatch, nb, dim = pos.shape
    n_sub = cycle.tracking_substeps + cycle.propulsion_substeps
    tp = cycle.duty_cycle * cycle.repetition_time
    for b in range(nbatch):
        for j in range(n_sub):
            _substep_env(b, j, pos, vel, seg, status, time, peak, ramp, cycle, tree, bodies, phys, wtab, gvec, mdir,
                         forces, radial, g)
        for k in range(dim):
            impulse[b, k] = pulse_integral(peak[b, k], ramp[b, k], tp, tp)
        time[b] = time[b] + cycle.repetition_time


# ---------------------------------------------------------------------------------------
# NumPy reference twin (batched over environments and bodies)
# ---------------------------------------------------------------------------------------


def _project_ref(p, seg, starts, dirs):
    rel = p - starts[seg]
    s = np.einsum("...d,...d->...", rel, dirs[seg])
    return s, rel - s[..., None] * dirs[seg]


def _clamp_ref(p, v, seg, a, starts, dirs, radii, inertial, active):
    s, radial = _project_ref(p, seg, starts, dirs)
    rn = np.linalg.norm(radial, axis=-1)
    lim = np.maximum(radii[seg] - a, 0.0)
    out = active & (rn > lim)
    f = np.where(out, lim / np.where(rn > 0, rn, 1.0), 1.0)
    p_new = starts[seg] + s[..., None] * dirs[seg] + radial * f[..., None]
    p = np.where(out[..., None], p_new, p)
    if inertial:
        rhat = radial / np.where(rn > 0, rn, 1.0)[..., None]
        vr = np.einsum("...d,...d->...", v, rhat)
        v = np.where((out & (vr > 0))[..., None], v - vr[..., None] * rhat, v)
    return p, v


def _substep_ref(pos, vel, seg, status, g, t, dt, tree, bodies, phys, wtab, gvec, mdir):
    """One sub-step for all environments: pos [B, nb, dim], g [B, dim], t [B]; ``tree``
    (:class:`mrinav.nav.vessels.TreeArrays`), ``bodies`` (:class:`BodyParams`), ``phys``
    (:class:`Phys`) as the kernel's. With ``wtab`` (:func:`wall_table`) the wall factor is
    interpolated as the kernel does inside the table's range; with ``None``, the law is
    evaluated everywhere."""
    starts, dirs, lens, radii, vmean = tree.starts, tree.dirs, tree.lens, tree.radii, tree.vmean
    children, parent, div_n, div_c = tree.children, tree.parent, tree.div_n, tree.div_c
    nbatch, nb, dim = pos.shape
    inertial = phys.inertial
    a_h = bodies.hydrodynamic_radius
    a = a_h[None, :]
    forces = bodies.moment[None, :, None] * g[:, None, :] + bodies.buoyant_mass[None, :, None] * gvec[None, None, :]
    active = status == 0
    cutoff = phys.dipole_cutoff
    if nb > 1 and cutoff > 0.0:
        for i in range(nb):
            for j in range(i + 1, nb):
                d = pos[:, i] - pos[:, j]
                r0 = np.linalg.norm(d, axis=-1)
                use = active[:, i] & active[:, j] & (r0 < cutoff) & (r0 > 0)
                rh = d / np.where(r0 > 0, r0, 1.0)[:, None]
                r = np.maximum(r0, a_h[i] + a_h[j])
                mi, mj = bodies.moment[i], bodies.moment[j]
                mi_r = mi * (rh @ mdir)
                mj_r = mj * (rh @ mdir)
                c_mj, c_mi, c_r = laws.dipole_force_coeffs(r, mi_r, mj_r, mi * mj)
                f = (c_mj * mj + c_mi * mi)[:, None] * mdir[None, :] + c_r[:, None] * rh
                f = np.where(use[:, None], f, 0.0)
                forces[:, i] += f
                forces[:, j] -= f
    s_, radial = _project_ref(pos, seg, starts, dirs)
    xi = np.linalg.norm(radial, axis=-1) / radii[seg]
    pulse = 1.0 + phys.pulsatility * np.sin(2.0 * np.pi * phys.frequency * t)[:, None]
    vm = vmean[seg] * pulse
    faxen = 1.0 if phys.faxen else 0.0
    if phys.pipe:
        uf = laws.poiseuille_pipe_speed(xi, 0.0, vm, 2.0) + faxen * laws.faxen_correction_pipe(vm, a / radii[seg])
    else:
        uf = laws.poiseuille_channel_speed(xi, vm, 2.0) + faxen * laws.faxen_correction_channel(vm, a / radii[seg])
    ufv = uf[..., None] * dirs[seg]
    lam = a / radii[seg]

    def coeff(speed):
        re = laws.particle_reynolds(speed, a, phys.fluid_density, phys.viscosity)
        f = laws.drag_correction(re) if phys.finite_re else 1.0
        w = laws.wall_factor_kdf(lam, re) if phys.wall else 1.0
        if wtab is not None and phys.wall:
            with np.errstate(divide="ignore"):
                lre = np.log(re)
            inside = (lre >= WALL_TABLE_X0) & (lre <= WALL_TABLE_X1)
            body_index = np.broadcast_to(np.arange(nb)[None, :], seg.shape)
            w = np.where(inside, _wall_lookup_ref(np.where(inside, lre, WALL_TABLE_X0), wtab, body_index, seg), w)
        return laws.stokes_drag(1.0, a, phys.viscosity) * f / w

    k_par, k_perp = bodies.drag_along_field[None, :], bodies.drag_across_field[None, :]
    iso = (k_par == k_perp)[..., None]
    mm = mdir[None, None, :]

    def split(x):
        """Components of x [B, nb, dim] along B0 (mdir) and across."""
        xm = np.einsum("...d,d->...", x, mdir)[..., None] * mm
        return xm, x - xm

    if inertial:
        c = coeff(np.linalg.norm(vel - ufv, axis=-1))
        m = bodies.effective_mass[None, :]
        ck = c * k_par
        v_iso = (vel + (dt / m)[..., None] * (forces + ck[..., None] * ufv)) / (1.0 + dt * ck / m)[..., None]
        u_par, _ = split(ufv)
        rhs = vel + (dt / m)[..., None] * (forces + (c * k_perp)[..., None] * ufv
                                           + (c * (k_par - k_perp))[..., None] * u_par)
        r_par, r_perp = split(rhs)
        v_aniso = r_par / (1.0 + dt * c * k_par / m)[..., None] + r_perp / (1.0 + dt * c * k_perp / m)[..., None]
        v_new = np.where(iso, v_iso, v_aniso)
    else:
        f_par, f_perp = split(forces)
        f_rel = np.where(iso, forces / k_par[..., None], f_par / k_par[..., None] + f_perp / k_perp[..., None])
        fn = np.linalg.norm(f_rel, axis=-1)
        u = fn / laws.stokes_drag(1.0, a, phys.viscosity)
        for _ in range(4):
            u = fn / coeff(u)
        scale = np.where(fn > 0, u / np.where(fn > 0, fn, 1.0), 0.0)
        v_new = ufv + f_rel * scale[..., None]
    vel = np.where(active[..., None], v_new, vel)
    pos = np.where(active[..., None], pos + vel * dt, pos)
    s, radial = _project_ref(pos, seg, starts, dirs)
    past = active & (s > lens[seg])
    c0, c1 = children[seg, 0], children[seg, 1]
    side0 = np.einsum("...d,...d->...", radial, div_n[seg]) > div_c[seg]
    child = np.where(c1 < 0, c0, np.where(side0, c0, c1))
    exit_ = past & (c0 < 0)
    status = np.where(exit_, 1, status)
    new_seg = np.where(past & ~exit_, child, seg)
    back = active & (s < 0.0)
    par = np.maximum(parent[seg], 0)
    s_par, _ = _project_ref(pos, par, starts, dirs)
    up = back & (parent[seg] >= 0) & (s_par < lens[par])
    new_seg = np.where(up, parent[seg], new_seg)
    at_inlet = back & (parent[seg] < 0)
    pos = np.where(at_inlet[..., None], pos - s[..., None] * dirs[seg], pos)
    if inertial:
        vn = np.einsum("...d,...d->...", vel, dirs[seg])
        vel = np.where((at_inlet & (vn < 0))[..., None], vel - vn[..., None] * dirs[seg], vel)
    seg = new_seg
    moving = status == 0
    pos, vel = _clamp_ref(pos, vel, seg, a, starts, dirs, radii, inertial, moving)
    if nb > 1:
        for i in range(nb):
            for j in range(i + 1, nb):
                d = pos[:, i] - pos[:, j]
                r = np.linalg.norm(d, axis=-1)
                gap = a_h[i] + a_h[j] - r
                use = moving[:, i] & moving[:, j] & (gap > 0) & (r > 0)
                shift = np.where(use, 0.5 * gap / np.where(r > 0, r, 1.0), 0.0)[:, None] * d
                pos[:, i] += shift
                pos[:, j] -= shift
        pos, vel = _clamp_ref(pos, vel, seg, a, starts, dirs, radii, inertial, moving)
    return pos, vel, seg, status


def advance_cycle_ref(pos, vel, seg, status, time, peak, ramp, cycle, tree, bodies, phys, wtab, gvec, mdir):
    """NumPy reference of :func:`advance_cycle` (the same arguments but ``impulse``; ``wtab``
    may be ``None``: the wall-factor law everywhere, see :func:`_substep_ref`). Inputs are
    not modified. Returns ``(pos, vel, seg, status, time, impulse)``."""
    tr, duty = cycle.repetition_time, cycle.duty_cycle
    n_t, n_p = cycle.tracking_substeps, cycle.propulsion_substeps
    t_track, tp = (1.0 - duty) * tr, duty * tr
    pos, vel, seg, status = pos.copy(), vel.copy(), seg.copy(), status.copy()
    g0 = np.zeros_like(peak)
    dt = t_track / n_t
    for j in range(n_t):
        pos, vel, seg, status = _substep_ref(pos, vel, seg, status, g0, time + (j + 0.5) * dt, dt, tree, bodies,
                                             phys, wtab, gvec, mdir)
    dt = tp / n_p
    for j in range(n_p):
        g = (pulse_integral_ref(peak, ramp, tp, (j + 1) * dt) - pulse_integral_ref(peak, ramp, tp, j * dt)) / dt
        pos, vel, seg, status = _substep_ref(pos, vel, seg, status, g, time + t_track + (j + 0.5) * dt, dt, tree,
                                             bodies, phys, wtab, gvec, mdir)
    return pos, vel, seg, status, time + tr, pulse_integral_ref(peak, ramp, tp, tp)


refresh_cache(globals(), ("mrinav.nav.scanner", "mrinav.laws", "mrinav.jit"))
