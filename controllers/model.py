"""Prediction model of the NMPC: one MRI cycle of a navigated body, as casadi functions.

One call of :attr:`CycleModel.cycle` advances a single body through one MRI cycle exactly
as the environment does (:func:`mrinav.nav.dynamics.advance_cycle` / its NumPy twin
:func:`mrinav.nav.dynamics.advance_cycle_ref`): ``n_t`` tracking sub-steps of ``(1 − D)·TR / n_t``
without gradient, then ``n_p`` propulsion sub-steps of ``D·TR / n_p`` whose gradient is
the mean of the cycle's trapezoid over the sub-step; each sub-step evaluates the flow at
the sub-step's mid time, updates the velocity (inertial: semi-implicit drag; overdamped:
the 4-iteration fixed point on the drag's Reynolds number), moves the body and projects
it back into the lumen (centre at least ``a_h`` from the wall; inertial mode removes the
outward velocity).

Every physical formula is a call of :mod:`mrinav.laws` on casadi symbols
(:func:`laws.poiseuille_pipe_speed`, :func:`laws.faxen_correction_pipe`,
:func:`laws.particle_reynolds`, :func:`laws.drag_correction`, :func:`laws.wall_factor_kdf`,
:func:`laws.stokes_drag`; the body constants come from :func:`mrinav.nav.dynamics.body_params`,
i.e. :func:`laws.gradient_force`'s ``M_s V_m`` and :func:`laws.buoyant_weight`'s
``V_s (ρ_s − ρ_f)``). The environment's kernel interpolates the Kehlenbeck–Di Felice wall
factor from a table (:func:`mrinav.nav.dynamics.wall_table`, < 1e-8 relative to the law); this
model evaluates the law itself. The scanner's waveform and limits are the NumPy twins
:func:`mrinav.nav.scanner.pulse_integral_ref` and :func:`mrinav.nav.scanner.gradient_pulses_ref` evaluated on
casadi symbols (casadi's NumPy mode dispatches ``np.clip``/``np.where``/``np.maximum``).

Scope and what the model does *not* do (it is exact only while none of these occurs
during the predicted cycle):

- one body, one segment: the segment's geometry is a parameter (:data:`PARAM_FIELDS`);
  passing the segment end (junction) or the root inlet is not modelled — the segment is
  continued as a straight tube. An OCP switches geometry between cycles by parameters;
- no dipole pairs (single body).

The route model (:func:`build_route_model`) follows a chain of segments across junctions,
with the junction of either body motion: v0's (:mod:`mrinav.nav.dynamics`) or v1's
(:mod:`mrinav.nav.dynamics_v1`: the kernel's field through the kernel's own laws — in the
plane the junction stream functions :func:`laws.junction_stream_2d` with the arguments of
:func:`mrinav.nav.dynamics_v1.junction_stream_args` and :func:`laws.segment_stream_2d`; in 3-D
:func:`mrinav.nav.dynamics_v1.junction_blend`, :func:`~mrinav.nav.dynamics_v1.outside_blend`,
:func:`~mrinav.nav.dynamics_v1.children_flow`, :func:`~mrinav.nav.dynamics_v1.children_scalar_terms`;
its blends and zones from :func:`mrinav.nav.dynamics_v1.junction_arrays`; no walls).

Decision variable
-----------------
``u`` [dim] is the *played* plateau gradient per axis as a fraction of ``G_max`` [-], i.e.
the output of the scanner's limiter (:func:`mrinav.nav.scanner.gradient_pulses`), not the raw action.
When ``u`` satisfies the scanner constraints of :class:`ScannerModel` (``|u_i| ≤ u_max``:
saturation and the slew-limited triangle; ``rms_margin ≥ 0``: coil heating), the
environment's limiter leaves the action ``a = u`` unchanged, so sending ``a = u`` makes
the environment play exactly the predicted pulse. :attr:`ScannerModel.plan` (the limiter
itself, non-smooth) maps any raw action to the played ``u`` for simulation and tests.

State
-----
``x = [position (dim) [m], velocity (dim) [m/s]]`` in inertial mode, ``x = position`` in
overdamped mode (the velocity is then a function of position, force and time).

Parameters ``p`` (per cycle, :data:`PARAM_FIELDS`)
--------------------------------------------------
``t0`` cycle start time [s] (the pulsatile phase ``2π f t``), the segment's radius ``R``
[m] and mean speed ``v̄`` [m/s] (steady part; the pulsatile factor ``1 + A sin(2π f t)``
of the scenario's flow multiplies it), its start [m], unit direction, and an orthonormal
lateral basis (``dim − 1`` unit vectors ⊥ the direction; the flow profile is evaluated
on the lateral coordinates in it, which is smooth on the axis where ``|radial|`` is not).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mrinav import laws

from mrinav.nav import vessels
from mrinav.nav.dynamics import body_params
from mrinav.nav.dynamics_v1 import (JUNCTION_EDGE, children_flow, children_scalar_terms, junction_arrays,
                                    junction_blend, junction_stream_args, outside_blend)
from mrinav.nav.scanner import (ScannerParams, command_amplitude, gradient_pulses_ref, heat_budget, heat_of_load,
                                heat_update, heat_weight, pulse_integral_ref, pulse_mean_square, ramp_time,
                                rectangular_mean_square)
from mrinav.symbolic import casadi_module

ca = casadi_module()

#: Layout of the parameter vector (``dim`` entries for vectors; ``lateral`` holds
#: ``dim − 1`` unit vectors, one after the other).
PARAM_FIELDS = ("t0", "radius", "mean_speed", "start", "direction", "lateral")


def param_size(dim: int) -> int:
    """Length of the parameter vector for ``dim`` = 2 or 3 (:data:`PARAM_FIELDS`)."""
    return 3 + dim * (dim + 1)


def lateral_basis(direction) -> np.ndarray:
    """Orthonormal lateral basis ``[dim − 1, dim]`` of a unit ``direction`` (2-D: its left
    normal; 3-D: the same construction as the environment's start offsets)."""
    d = np.asarray(direction, dtype=float)
    if d.shape == (2,):
        return np.array([[-d[1], d[0]]])
    t = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = t - (t @ d) * d
    e1 /= np.linalg.norm(e1)
    return np.array([e1, np.cross(d, e1)])


def _sx(x):
    """casadi's NumPy mode returns ``ArrayInterfaceSX`` from some NumPy calls: back to SX."""
    return x if isinstance(x, ca.SX) else ca.SX(x)


@dataclass(frozen=True)
class ScannerModel:
    """The scanner's limits as casadi functions for an OCP (decision ``u`` = played plateau
    gradient per axis / ``G_max``, ``e`` = per-axis heating average [T²/m²]).

    The environment's limiter (:func:`mrinav.nav.scanner.gradient_pulses`) is: clip the action to
    [−1, 1] (saturation ``|G| ≤ G_max``), cap ``G² D`` at the heating budget
    ``e + (G_rms² − e)/k`` with ``k = min(1, TR/τ)`` (the exponential moving average with
    the thermal time constant τ), cap ``|G|`` at the slew-limited triangle ``S T_p/2``,
    then update ``e ← e + (G²(T_p − 4 t_r/3)/TR − e) k`` with the ramp ``t_r = |G|/S``.
    """

    dim: int
    gmax: float
    """Per-axis gradient limit G_max [T/m]."""
    u_max: float
    """Bound on |u_i| [-]: min(1, S T_p / (2 G_max)) (saturation and slew-limited triangle)."""
    k: float
    """Weight of one cycle in the heating average, min(1, TR/τ) [-]."""
    plan: object
    """casadi Function ``(a[dim], e[dim]) -> (u[dim], e_next[dim])``: the limiter itself
    (:func:`mrinav.nav.scanner.gradient_pulses_ref` on symbols; non-smooth, for simulation/tests)."""
    rms_next: object
    """casadi Function ``(e[dim], u[dim]) -> e_next[dim]`` [T²/m²]: heating-average update
    for a played ``u`` (the trapezoid's true mean square)."""
    rms_margin: object
    """casadi Function ``(e[dim], u[dim]) -> m[dim]`` [T²/m²]: heating budget minus the
    rectangular bound ``G² D``; ``m ≥ 0`` ⇔ the limiter does not derate ``u``."""


@dataclass(frozen=True)
class CycleModel:
    """One MRI cycle of one body as casadi functions (see the module docstring).

    Iterating gives ``(cycle, param)`` (the ``build_cycle_model(...) -> (Function,
    param_fn)`` form)."""

    dim: int
    nx: int
    """State size: 2·dim (inertial) or dim (overdamped)."""
    inertial: bool
    cycle: object
    """casadi Function ``(x[nx], u[dim], p[np]) -> x_next[nx]``."""
    scanner: ScannerModel
    tree_arrays: dict
    """:func:`mrinav.nav.vessels.tree_arrays` of the scenario (numeric segment geometry)."""
    repetition_time: float
    """TR [s]."""
    hydrodynamic_radius: float
    """a_h of the modelled body [m] (lumen: centre at most R − a_h from the axis)."""

    def param(self, segment: int, t0: float) -> np.ndarray:
        """Numeric parameter vector [np] of ``segment`` for a cycle starting at ``t0`` [s]."""
        ta = self.tree_arrays
        d = ta.dirs[segment]
        return np.concatenate([[t0, ta.radii[segment], ta.vmean[segment]], ta.starts[segment], d,
                               lateral_basis(d).reshape(-1)])

    def state(self, pos, vel=None) -> np.ndarray:
        """State vector [nx] from a position [m] and (inertial) velocity [m/s]."""
        pos = np.asarray(pos, dtype=float).reshape(-1)
        if not self.inertial:
            return pos.copy()
        vel = np.zeros(self.dim) if vel is None else np.asarray(vel, dtype=float).reshape(-1)
        return np.concatenate([pos, vel])

    def __iter__(self):
        return iter((self.cycle, self.param))


def build_scanner_model(scanner_params: ScannerParams, dim: int) -> ScannerModel:
    """:class:`ScannerModel` from :meth:`mrinav.nav.scanner.Scanner.params`: the scanner's
    own laws (:func:`mrinav.nav.scanner.limit_pulse` and its parts) on casadi symbols."""
    sp = ScannerParams(*(float(getattr(scanner_params, f)) for f in ScannerParams._fields))
    gmax, tr, duty = sp.max_gradient, sp.repetition_time, sp.duty_cycle
    tp = duty * tr
    k = float(heat_weight(tr, sp.thermal_time_constant))
    u_max = float(command_amplitude(gmax, sp.slew_rate, tp))
    a = ca.SX.sym("a", dim)
    e = ca.SX.sym("e", dim)
    u = ca.SX.sym("u", dim)
    g, ramp, e_new = gradient_pulses_ref(a, sp, e)
    plan = ca.Function("scanner_plan", [a, e], [_sx(g) / gmax, _sx(e_new)], ["a", "e"], ["u", "e_next"])
    # the played u through the same limiter is u itself when feasible: its update
    _, _, e_u = gradient_pulses_ref(u, sp, e)
    gu = u * gmax
    # heating update of a feasible u (limiter inactive): the limiter's laws without its clips
    e_next = heat_update(e, pulse_mean_square(gu, ramp_time(gu, sp.slew_rate), tp, tr), k)
    margin = heat_budget(e, sp.rms_gradient, k) - rectangular_mean_square(gu, duty)
    rms_next = ca.Function("rms_next", [e, u], [e_next], ["e", "u"], ["e_next"])
    rms_margin = ca.Function("rms_margin", [e, u], [margin], ["e", "u"], ["margin"])
    # the clip-free update must equal the limiter's on feasible inputs (checked once here)
    grms2 = float(heat_of_load(1.0, sp.rms_gradient))
    chk = ca.Function("chk", [e, u], [_sx(e_u) - e_next])
    if float(ca.norm_inf(chk(np.full(dim, 0.1 * grms2), np.full(dim, 0.5 * u_max)))) > 1e-12 * grms2:
        raise RuntimeError("scanner model: heating update differs from mrinav.nav.scanner.gradient_pulses_ref")
    return ScannerModel(dim=dim, gmax=gmax, u_max=u_max, k=k, plan=plan, rms_next=rms_next, rms_margin=rms_margin)


#: ξ² offset under the square root of the v1 model's profiles (the profile is smooth in ξ², the
#: square root is not at the axis: ``sqrt(ξ² + ε²)`` keeps the derivatives finite; 1e-18 in ξ²).
_XI2_EPS = 1e-18


def _poiseuille_v1(pos, start, direc, R, vbar, pipe):
    """One segment's Poiseuille speed [m/s] at ``pos`` (0 outside its lumen; unit pulse factor),
    its ``ξ² = (r/R)²`` and the axial coordinate [m] (casadi expressions)."""
    rel = pos - start
    s = ca.dot(rel, direc)
    rad = rel - s * direc
    xi2 = ca.dot(rad, rad) / (R * R)
    xi = ca.sqrt(ca.fmin(xi2, 1.0) + _XI2_EPS)
    prof = laws.poiseuille_pipe_speed(xi, 0.0, 1.0, 2.0) if pipe else laws.poiseuille_channel_speed(xi, 1.0, 2.0)
    return ca.fmax(prof, 0.0) * vbar, xi2, s


def _plane_velocity(gx, gy, h):
    """``u = (∂ψ/∂y, −∂ψ/∂x) / h`` [m/s] from a plane stream function's gradient and depth
    (0 where ``h = 0``, as the v1 kernel; finite derivatives there)."""
    pos_h = h > 0.0
    hh = ca.if_else(pos_h, h, 1.0)
    return ca.if_else(pos_h, ca.vertcat(gy / hh, -gx / hh), ca.vertcat(0.0, 0.0))


def _v1_flow_plane(pos, geo, pipe):
    """The v1 kernel's plane field (``_field`` for a 2-D tree, unit pulse factor) at ``pos``
    for a body in the slot ``geo``: the junction stream function of the segment's end
    junction (:func:`mrinav.laws.junction_stream_2d` with the slot's ``end_stream``, the
    arguments of :func:`mrinav.nav.dynamics_v1.junction_stream_args`) past ``L − ℓ`` when it
    has children, else that of its start junction (``start_stream``, the parent's end) before
    ``plain``, else its own Poiseuille flow (:func:`mrinav.laws.segment_stream_2d`);
    ``h u = ∇ψ × e_z``. Returns ``(u, scalars)`` as :func:`_v1_flow`."""
    st, dr, L, R = geo["start"], geo["direc"], geo["L"], geo["R"]
    pf = 1.0 if pipe else 0.0
    s = ca.dot(pos - st, dr)
    at_end = ca.logic_and(geo["has_children"] > 0.5, s > L - geo["blend"])
    at_start = ca.logic_and(ca.logic_not(at_end), ca.logic_and(geo["has_parent"] > 0.5, s < geo["plain"]))
    f_end = ca.if_else(at_end, 1.0, 0.0)
    f_start = ca.if_else(at_start, 1.0, 0.0)

    def junction(args, node, speeds, flag):
        a = [args[i] for i in range(20)]
        _psi, gx, gy, h, wp, wl, wr = laws.junction_stream_2d(pos[0] - node[0], pos[1] - node[1], *a,
                                                              JUNCTION_EDGE, pf)
        u = _plane_velocity(_sx(gx), _sx(gy), _sx(h))
        segs = [(wp, a[2], speeds[0], ca.vertcat(a[0], a[1])), (wl, a[7], speeds[1], ca.vertcat(a[5], a[6])),
                (wr, a[12], speeds[2], ca.vertcat(a[10], a[11]))]
        return u, [(flag * _sx(w), Rj, vj, dj) for w, Rj, vj, dj in segs]

    u_end, sc_end = junction(geo["end_stream"], st + L * dr, geo["end_speeds"], f_end)
    u_start, sc_start = junction(geo["start_stream"], geo["p_start"] + geo["p_L"] * geo["p_direc"],
                                 geo["start_speeds"], f_start)
    _psi, gx, gy, h = laws.segment_stream_2d(pos[0] - st[0], pos[1] - st[1], dr[0], dr[1], R, geo["flux"], 0.0, pf)
    u_seg = _plane_velocity(_sx(gx), _sx(gy), _sx(h))
    u = ca.if_else(at_end, u_end, ca.if_else(at_start, u_start, u_seg))
    return u, sc_end + sc_start + [(1.0 - f_end - f_start, R, geo["vbar"], dr)]


def _v1_flow(pos, geo, pipe, free_radius=None):
    """The v1 kernel's flow (:func:`mrinav.nav.dynamics_v1` ``_field``, unit pulse factor) at
    ``pos`` for a body in the slot ``geo`` (:func:`select_slot` of a ``junction="v1"`` route
    model), on casadi symbols, through the kernel's own laws: ``(u [dim] [m/s], scalars)``
    with ``scalars`` the list of ``(weight, R_j, v̄_j, d_j)`` of the segments whose wall
    factor and Faxén correction the kernel blends. ``free_radius``: the field is evaluated
    at the point projected into the slot's cylinder of radius ``R − free_radius`` (the flow
    at the wall for a body the model moved past it).

    In the plane (2-D) the junction stream functions (:func:`_v1_flow_plane`). In 3-D the
    segment ``k`` (the slot's), its parent ``p`` and sibling, and its two children: ``u =
    (1 − σ_k)[(1 − h_p) P_k + h_p((1 − σ_p) P_p + σ_p W_p)] + σ_k W_k`` (``σ`` the blend
    fractions, :func:`mrinav.nav.dynamics_v1.junction_blend`; ``σ_p`` raised to 1 outside
    the parent's lumen, :func:`~mrinav.nav.dynamics_v1.outside_blend`; ``h_p`` 1 when ``k``
    has a parent, ``W`` the children's speed-weighted fields,
    :func:`~mrinav.nav.dynamics_v1.children_flow`, their scalars' weights
    :func:`~mrinav.nav.dynamics_v1.children_scalar_terms`)."""
    st, dr, L, R, vb = geo["start"], geo["direc"], geo["L"], geo["R"], geo["vbar"]
    end = st + L * dr
    if free_radius is not None:     # the flow at the wall for a body the model moved past it
        rel = pos - st
        sa = ca.dot(rel, dr)
        rad = rel - sa * dr
        rn = ca.sqrt(ca.dot(rad, rad) + (1e-9 * R) ** 2)
        pos = st + sa * dr + rad * ca.fmin(1.0, (R - free_radius) / rn)
    if pos.shape[0] == 2:
        return _v1_flow_plane(pos, geo, pipe)
    hp, hs, hc, h1 = geo["has_parent"], geo["has_sibling"], geo["has_children"], geo["has_c1"]
    pk, xk, sk = _poiseuille_v1(pos, st, dr, R, vb, pipe)
    pp, xp, sp = _poiseuille_v1(pos, geo["p_start"], geo["p_direc"], geo["p_R"], geo["p_vbar"], pipe)
    ps, xs, _ = _poiseuille_v1(pos, st, geo["s_direc"], geo["s_R"], geo["s_vbar"], pipe)
    p0, x0, _ = _poiseuille_v1(pos, end, geo["c0_direc"], geo["c0_R"], geo["c0_vbar"], pipe)
    p1, x1, _ = _poiseuille_v1(pos, end, geo["c1_direc"], geo["c1_R"], geo["c1_vbar"], pipe)
    ps, p1 = hs * ps, h1 * p1
    far = 1e6           # ξ² of an absent neighbour: weight 0 (beyond XI_CUT)
    xs, x1 = xs + (1.0 - hs) * far, x1 + (1.0 - h1) * far
    sig_k = hc * junction_blend(sk, L, geo["blend"])
    sig_p = hp * outside_blend(junction_blend(sp, geo["p_L"], geo["p_blend"]), xp)
    keep = 1.0 - sig_k
    w_p = children_flow(1.0, pk, ps, dr, geo["s_direc"])
    w_k = children_flow(1.0, p0, p1, geo["c0_direc"], geo["c1_direc"])
    u = keep * ((1.0 - hp) * pk * dr + hp * ((1.0 - sig_p) * pp * geo["p_direc"] + sig_p * w_p)) + sig_k * w_k
    ek, es = children_scalar_terms(xk, xs)
    e0, e1 = children_scalar_terms(x0, x1)
    fp = keep * hp * sig_p
    scalars = [(keep * (1.0 - hp), R, vb, dr), (keep * hp * (1.0 - sig_p), geo["p_R"], geo["p_vbar"], geo["p_direc"]),
               (fp * ek / (ek + es), R, vb, dr), (fp * es / (ek + es), geo["s_R"], geo["s_vbar"], geo["s_direc"]),
               (sig_k * e0 / (e0 + e1), geo["c0_R"], geo["c0_vbar"], geo["c0_direc"]),
               (sig_k * e1 / (e0 + e1), geo["c1_R"], geo["c1_vbar"], geo["c1_direc"])]
    return u, scalars


def _body_substep(scenario, body_index: int = 0, clamp: bool = True, speed_eps: float = 0.0,
                  pulsatility: float | None = None, force_scale=None, v1_wall: bool = True):
    """The environment's sub-step of one body on symbols: ``(substep, consts)``.

    ``substep(pos, vel, g, t, dt, geo) -> (pos, vel)`` advances the body by ``dt`` under the
    plateau-averaged gradient ``g`` [T/m] at mid time ``t`` in the segment geometry ``geo``
    (a dict of casadi expressions: ``start`` [dim], ``direc`` [dim], ``lat`` (list of dim − 1
    unit vectors), ``R``, ``vbar``). ``consts`` holds the scenario numbers the callers need.
    ``pulsatility`` replaces the scenario's pulsatile amplitude A (None: the scenario's; a
    casadi symbol: a parameter). ``force_scale`` (None, or a casadi symbol): a factor on the
    magnetic force ``M_s V_m G`` (the model's mobility relative to the nominal body's).
    """
    tree = scenario.tree
    dim = tree.dim
    ph = scenario.motion_plan()["phys"]
    eta, rho, puls, freq = float(ph.viscosity), float(ph.fluid_density), float(ph.pulsatility), float(ph.frequency)
    if pulsatility is not None:
        puls = pulsatility if isinstance(pulsatility, ca.SX) else float(pulsatility)
    inertial, finite_re, wall, faxen, pipe = (bool(ph.inertial), bool(ph.finite_re), bool(ph.wall), float(ph.faxen),
                                              bool(ph.pipe))
    bp = body_params([scenario.bodies[body_index]], scenario.fluid)
    a_h, moment, buoy = float(bp.hydrodynamic_radius[0]), float(bp.moment[0]), float(bp.buoyant_mass[0])
    m_eff, k_par, k_perp = float(bp.effective_mass[0]), float(bp.drag_along_field[0]), float(bp.drag_across_field[0])
    gvec = np.asarray(scenario.gravity, dtype=float)
    mdir = np.zeros(dim)
    mdir[-1] = 1.0
    c_stokes = laws.stokes_drag(1.0, a_h, eta)
    mm = ca.DM(mdir)

    def norm_eps(v, eps):
        return ca.sqrt(ca.dot(v, v) + eps * eps) if eps > 0.0 else ca.norm_2(v)

    def substep(pos, vel, g, t, dt, geo):
        start, direc, lat, R = geo["start"], geo["direc"], geo["lat"], geo["R"]
        lam = a_h / R
        v1 = "blend" in geo
        if v1:      # the v1 junction: the blended field and the scalars' segment weights
            u_unit, scalars = _v1_flow(pos, geo, pipe, a_h if v1_wall else None)

        def coeff(speed):
            """Drag per relative speed c = 6πηa f(Re)/W(λ, Re) [N·s/m] (the env's _drag_coefficient;
            v1: the wall factor blended over the segments' weights)."""
            re = laws.particle_reynolds(speed, a_h, rho, eta)
            f = laws.drag_correction(re) if finite_re else 1.0
            if not wall:
                w = 1.0
            elif v1:
                w = sum(wt * laws.wall_factor_kdf(a_h / Rj, re) for wt, Rj, _, _ in scalars)
            else:
                w = laws.wall_factor_kdf(lam, re)
            return c_stokes * f / w

        if force_scale is None:
            forces = moment * g + buoy * ca.DM(gvec)           # M_s V_m G + V_s(ρ_s − ρ_f) g
        else:
            forces = moment * force_scale * g + buoy * ca.DM(gvec)
        rel = pos - start
        yz = [ca.dot(rel, e) / R for e in lat]
        symbolic = isinstance(puls, ca.SX)
        pulse = 1.0 + puls * _sx(np.sin(2.0 * math.pi * freq * t)) if symbolic or puls != 0.0 else 1.0
        vm = geo["vbar"] * pulse
        if v1:      # the kernel's u = field × pulse + Σ_j w_j Faxén(v̄_j × pulse, a/R_j) d_j
            fax = laws.faxen_correction_pipe if pipe else laws.faxen_correction_channel
            ufv = u_unit * pulse
            for wt, Rj, vj, dj in scalars:
                ufv = ufv + wt * faxen * fax(vj * pulse, a_h / Rj) * dj
        elif pipe:
            uf = laws.poiseuille_pipe_speed(yz[0], yz[1] if dim == 3 else 0.0, vm, 2.0) \
                + faxen * laws.faxen_correction_pipe(vm, lam)
            ufv = uf * direc
        else:
            xi = yz[0] if dim == 2 else ca.sqrt(yz[0] ** 2 + yz[1] ** 2)
            uf = laws.poiseuille_channel_speed(xi, vm, 2.0) + faxen * laws.faxen_correction_channel(vm, lam)
            ufv = uf * direc
        if inertial:
            c = coeff(norm_eps(vel - ufv, speed_eps))
            if k_par == k_perp:
                ck = c * k_par
                v_new = (vel + dt / m_eff * (forces + ck * ufv)) / (1.0 + dt * ck / m_eff)
            else:
                um = ca.dot(ufv, mm)
                rhs = vel + dt / m_eff * (forces + c * k_perp * ufv + c * (k_par - k_perp) * um * mm)
                rm = ca.dot(rhs, mm)
                v_new = rm * mm / (1.0 + dt * c * k_par / m_eff) + (rhs - rm * mm) / (1.0 + dt * c * k_perp / m_eff)
        else:
            if k_par == k_perp:
                f_rel = forces / k_par
            else:
                fm = ca.dot(forces, mm)
                f_rel = fm * mm / k_par + (forces - fm * mm) / k_perp
            fn = norm_eps(f_rel, speed_eps * c_stokes)
            sp = fn / c_stokes
            for _ in range(3):
                sp = fn / coeff(sp)
            # the env's 4th iterate u4 = fn/c(u3) and scale u4/fn: the scale is 1/c(u3)
            v_new = ufv + f_rel / coeff(sp)
        vel = v_new
        pos = pos + vel * dt
        if clamp:
            rel = pos - start
            s = ca.dot(rel, direc)
            radial = rel - s * direc
            r2 = ca.dot(radial, radial)
            lim = ca.fmax(R - a_h, 0.0)
            out = r2 > lim * lim
            rn = ca.sqrt(ca.fmax(r2, 1e-300))
            pos = ca.if_else(out, start + s * direc + radial * (lim / rn), pos)
            if inertial:
                vr = ca.dot(vel, radial) / rn
                vel = ca.if_else(ca.logic_and(out, vr > 0.0), vel - vr * radial / rn, vel)
        return pos, vel

    def relax_time(R, speed):
        """Velocity relaxation time m_eff / (c k⊥) [s] at a relative ``speed`` in a segment of radius ``R``."""
        lam = a_h / R
        re = laws.particle_reynolds(speed, a_h, rho, eta)
        f = laws.drag_correction(re) if finite_re else 1.0
        w = laws.wall_factor_kdf(lam, re) if wall else 1.0
        return m_eff * w / (c_stokes * f * k_perp)

    sc = scenario.scanner
    n_t, n_p = (int(v) for v in scenario.substeps)
    consts = dict(dim=dim, inertial=bool(inertial), a_h=a_h, gmax=sc.max_gradient, slew=sc.slew_rate,
                  tr=sc.repetition_time, duty=sc.duty_cycle, n_t=n_t, n_p=n_p, pulsatility=puls, frequency=freq,
                  relax_time=relax_time)
    return substep, consts


def _cycle_substeps(substep, consts, pos, vel, u, t0, geo_fn, after=None):
    """Run one cycle's ``n_t`` tracking and ``n_p`` propulsion sub-steps; ``geo_fn()`` gives
    the geometry of the next sub-step, ``after(pos_old, pos_new, vel, dt) -> (pos, vel)`` is
    applied after each."""
    n_t, n_p = consts["n_t"], consts["n_p"]
    tr, duty = consts["tr"], consts["duty"]
    t_track, tp = (1.0 - duty) * tr, duty * tr
    zero = ca.DM.zeros(consts["dim"])
    dt = t_track / n_t
    for j in range(n_t):
        old = pos
        pos, vel = substep(pos, vel, zero, t0 + (j + 0.5) * dt, dt, geo_fn())
        if after is not None:
            pos, vel = after(old, pos, vel, dt)
    peak = u * consts["gmax"]
    ramp = ramp_time(peak, consts["slew"])
    dt = tp / n_p
    for j in range(n_p):
        g = _sx(pulse_integral_ref(peak, ramp, tp, (j + 1) * dt) - pulse_integral_ref(peak, ramp, tp, j * dt)) / dt
        old = pos
        pos, vel = substep(pos, vel, g, t0 + t_track + (j + 0.5) * dt, dt, geo_fn())
        if after is not None:
            pos, vel = after(old, pos, vel, dt)
    return pos, vel


def build_cycle_model(scenario, *, body_index: int = 0, clamp: bool = True, speed_eps: float = 0.0) -> CycleModel:
    """The one-cycle model of body ``body_index`` of ``scenario`` (an
    :class:`mrinav.envs.scenarios.Scenario`), with the scenario's plan (inertia, finite-Re
    drag, wall factor, Faxén; :meth:`Scenario.plan`), sub-steps, scanner, fluid, gravity
    and B0 direction (the last axis, as :func:`mrinav.envs.navigate.core_params`).

    Parameters
    ----------
    clamp : bool
        Project the body back into the lumen after each sub-step as the environment does
        (exact; non-smooth at the wall). An OCP that keeps the body inside by constraints
        may switch it off.
    speed_eps : float
        Regularisation [m/s] of the norms the drag's Reynolds number depends on
        (``|v − u_f|`` inertial, ``|F_rel|/(6πηa)`` overdamped): ``sqrt(|·|² + ε²)`` keeps
        derivatives finite at zero relative speed. 0 (default) is the environment's model;
        1e-9 m/s changes a mm/s speed by ~1e-13 relative.
    """
    tree = scenario.tree
    dim = tree.dim
    ta = vessels.tree_arrays(tree, scenario.flow)
    substep, k = _body_substep(scenario, body_index, clamp, speed_eps)
    inertial = k["inertial"]
    nx = 2 * dim if inertial else dim
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", dim)
    p = ca.SX.sym("p", param_size(dim))
    geo = {"R": p[1], "vbar": p[2], "start": p[3:3 + dim], "direc": p[3 + dim:3 + 2 * dim],
           "lat": [p[3 + 2 * dim + j * dim:3 + 2 * dim + (j + 1) * dim] for j in range(dim - 1)]}
    pos = x[:dim]
    vel = x[dim:] if inertial else ca.SX.zeros(dim)
    pos, vel = _cycle_substeps(substep, k, pos, vel, u, p[0], lambda: geo)
    x_next = ca.vertcat(pos, vel) if inertial else pos
    cycle = ca.Function("cycle", [x, u, p], [x_next], ["x", "u", "p"], ["x_next"])
    sc = scenario.scanner
    return CycleModel(dim=dim, nx=nx, inertial=bool(inertial), cycle=cycle,
                      scanner=build_scanner_model(sc.params(), dim), tree_arrays=ta, repetition_time=sc.repetition_time,
                      hydrodynamic_radius=k["a_h"])


# ---------------------------------------------------------------------------------------
# The route model: one cycle along a chain of segments (across junctions)
# ---------------------------------------------------------------------------------------

#: Per-slot fields of the route model's parameter vector (``dim`` entries for vectors,
#: ``lateral`` ``dim − 1`` unit vectors): radius [m], mean speed [m/s], length [m], start
#: [m], direction, lateral basis, the slot's divider normal toward the next slot's segment,
#: its offset [m], and ``active`` (1: the slot holds a segment; 0: unused).
ROUTE_SLOT_FIELDS = ("radius", "mean_speed", "length", "start", "direction", "lateral", "divider_normal",
                     "divider_offset", "active")


#: Per-slot fields the route model of the v1 junction (``junction="v1"``) appends to
#: :data:`ROUTE_SLOT_FIELDS`: the segment's junction blend half-length ℓ [m], its junction
#: zone radius [m] (:func:`mrinav.nav.dynamics_v1.junction_arrays`), ``has_children``
#: (1: not a leaf); its parent's start [m], direction, radius [m], mean speed [m/s], length [m],
#: blend ℓ [m] and ``has_parent``; its sibling's (the parent's other child) direction, radius,
#: mean speed and ``has_sibling``; its children's directions, radii and mean speeds and
#: ``has_child1`` (the children are the tree's, not only the route's: the blended field of a
#: junction depends on both).
ROUTE_SLOT_FIELDS_V1 = ("blend", "zone", "has_children", "parent_start", "parent_direction", "parent_radius",
                        "parent_mean_speed", "parent_length", "parent_blend", "has_parent", "sibling_direction",
                        "sibling_radius", "sibling_mean_speed", "has_sibling", "child0_direction", "child0_radius",
                        "child0_mean_speed", "child1_direction", "child1_radius", "child1_mean_speed", "has_child1")

#: Per-slot fields a plane (2-D) route model of the v1 junction appends to
#: :data:`ROUTE_SLOT_FIELDS_V1`: the axial coordinate [m] from which the start junction's
#: field is the segment's own (``junc.plain``), the segment's flux for its stream function
#: (pipe: Q [m³/s]; channel: Q per unit depth [m²/s]); its end junction's arguments of
#: :func:`mrinav.laws.junction_stream_2d` after the point and before ``edge, pipe`` (20
#: numbers, :func:`mrinav.nav.dynamics_v1.junction_stream_args`: the parent's, left and right
#: child's direction, radius, flux and base, the divider normal toward the left child and
#: offset [m], the divider band and blend half-widths [m]) and the mean speeds [m/s] of its
#: parent, left and right child; the same of its start junction (the parent's end).
ROUTE_SLOT_FIELDS_PLANE = ("plain", "flux", "end_stream", "end_speeds", "start_stream", "start_speeds")

#: The junction models of :func:`build_route_model`.
JUNCTIONS = ("v0", "v1")


def route_slot_size(dim: int, junction: str = "v0") -> int:
    """Length of one slot of the route model's parameter vector (:data:`ROUTE_SLOT_FIELDS`,
    and :data:`ROUTE_SLOT_FIELDS_V1` for ``junction="v1"``, then in the plane
    :data:`ROUTE_SLOT_FIELDS_PLANE`)."""
    base = 3 + dim + dim + (dim - 1) * dim + dim + 2
    if junction != "v1":
        return base
    return base + 5 * dim + 16 + (2 + 2 * (_N_STREAM + 3) if dim == 2 else 0)


@dataclass(frozen=True)
class RouteModel:
    """One MRI cycle of one body along a chain of ``n_slots`` segments (the route ahead).

    The body starts in slot ``sidx`` (a state, 0 … n_slots − 1, stored as a float); when,
    after a sub-step, its axial coordinate passes the end of its slot's segment and the
    next slot is active, it moves on to the next slot (the environment's junction rule for
    the child on the route; the side of the divider is not checked here — the crossing
    *side* is recorded instead): ``z_j`` (state) is the side of slot ``j``'s divider
    ``(radial·n_j − c_j)/R_j`` at the crossing, interpolated linearly within the crossing
    sub-step to the point where the axial coordinate equals the length (the environment
    decides at its own, much finer, sub-step). Before a crossing ``z_j`` keeps its initial
    value (:meth:`state` sets :data:`Z_UNCROSSED`).

    State ``x = [position (dim), velocity (dim, inertial only), sidx, z_0 … z_{n_slots−2}]``;
    parameters ``p = [t0, A, slot 0, slot 1, …]`` (``A`` the pulsatile amplitude;
    :data:`ROUTE_SLOT_FIELDS`). The physics of a
    sub-step is the environment's (:func:`_body_substep`, the same code as
    :attr:`CycleModel.cycle`); the sub-step counts are the model's own (``substeps``).
    """

    dim: int
    nx: int
    inertial: bool
    n_slots: int
    cycle: object
    """casadi Function ``(x[nx], u[dim], p[np]) -> x_next[nx]``."""
    scanner: ScannerModel
    tree_arrays: dict
    repetition_time: float
    hydrodynamic_radius: float
    substeps: tuple
    pulsatility: float
    """Default pulsatile amplitude A of :meth:`param` (the model takes A as a parameter;
    0: mean flow)."""
    frequency: float
    mobility_param: bool = False
    """The last parameter is a factor on the magnetic force (the body's mobility relative
    to the nominal one; :meth:`param` sets it to 1)."""
    junction: str = "v0"
    """The junction model (:func:`build_route_model`): ``"v0"`` or ``"v1"``."""
    junction_arrays: object = None
    """``"v1"``: :func:`mrinav.nav.dynamics_v1.junction_arrays` of the tree (blends and zones)."""
    pipe: bool = True
    """The flow profile: a pipe's (its mid-plane in 2-D), else a plane channel's."""

    @property
    def n_param(self) -> int:
        return 2 + self.n_slots * route_slot_size(self.dim, self.junction) + (1 if self.mobility_param else 0)

    @property
    def pos_slice(self) -> slice:
        return slice(0, self.dim)

    @property
    def sidx_index(self) -> int:
        return 2 * self.dim if self.inertial else self.dim

    def state(self, pos, vel=None, sidx: int = 0) -> np.ndarray:
        """State vector [nx] (``z`` uncrossed)."""
        pos = np.asarray(pos, dtype=float).reshape(-1)
        parts = [pos]
        if self.inertial:
            parts.append(np.zeros(self.dim) if vel is None else np.asarray(vel, dtype=float).reshape(-1))
        parts.append([float(sidx)])
        parts.append(np.full(self.n_slots - 1, Z_UNCROSSED))
        return np.concatenate(parts)

    def slot(self, segment: int | None, normal=None, offset: float = 0.0) -> np.ndarray:
        """One slot's numeric parameters; ``segment`` None: an inactive slot. ``normal``:
        the divider normal toward the next slot's segment (zeros: none)."""
        d = self.dim
        if segment is None:
            out = np.zeros(route_slot_size(d, self.junction))
            out[0], out[2] = 1.0, 1.0       # harmless radius and length
            if self.junction == "v1":
                out[route_slot_size(d):] = self._v1_slot(None)
            return out
        ta = self.tree_arrays
        dr = ta.dirs[segment]
        nrm = np.zeros(d) if normal is None else np.asarray(normal, dtype=float)
        out = np.concatenate([[ta.radii[segment], ta.vmean[segment], ta.lens[segment]],
                              ta.starts[segment], dr, lateral_basis(dr).reshape(-1), nrm, [offset, 1.0]])
        return np.concatenate([out, self._v1_slot(segment)]) if self.junction == "v1" else out

    def _v1_slot(self, segment: int | None) -> np.ndarray:
        """The :data:`ROUTE_SLOT_FIELDS_V1` of ``segment`` (None: an inactive slot). Absent
        neighbours get harmless stand-ins (unit lengths and blends, the segment's own
        radius) and a 0 flag."""
        d, ta, jn = self.dim, self.tree_arrays, self.junction_arrays
        if segment is None:
            one = np.ones(d) / math.sqrt(d)
            out = np.concatenate([[1.0, 0.0, 0.0], np.zeros(d), one, [1.0, 0.0, 1.0, 1.0, 0.0], one, [1.0, 0.0, 0.0],
                                  one, [1.0, 0.0], one, [1.0, 0.0, 0.0]])
            if d != 2:
                return out
            stand_in = _stream_stand_in(one, 1.0)
            return np.concatenate([out, [0.0, 0.0], stand_in, np.zeros(3), stand_in, np.zeros(3)])
        sg = int(segment)
        R = float(ta.radii[sg])
        kids = [int(c) for c in ta.children[sg] if c >= 0]
        par = int(ta.parent[sg])
        sib = int(jn.sibling[sg])
        own = [float(jn.blend[sg]) if kids else 1.0, float(jn.zone[sg]), 1.0 if kids else 0.0]
        if par >= 0:
            pr = [ta.starts[par], ta.dirs[par], [ta.radii[par], ta.vmean[par], ta.lens[par], jn.blend[par], 1.0]]
        else:
            pr = [ta.starts[sg], ta.dirs[sg], [R, 0.0, 1.0, 1.0, 0.0]]
        sb = [ta.dirs[sib], [ta.radii[sib], ta.vmean[sib], 1.0]] if sib >= 0 else [ta.dirs[sg], [R, 0.0, 0.0]]
        ch = []
        for j in range(2):
            c = kids[j] if j < len(kids) else (kids[0] if kids else sg)
            ch += [ta.dirs[c], [ta.radii[c], ta.vmean[c] if j < len(kids) else 0.0]]
        ch.append([1.0 if len(kids) > 1 else 0.0])
        out = np.concatenate([np.asarray(own, dtype=float)] + [np.asarray(v, dtype=float).ravel()
                                                               for v in pr + sb + ch])
        if d != 2:
            return out
        plane = [[float(jn.plain[sg]), float(jn.flux[sg, 0 if self.pipe else 1])]]
        for j in (sg, par):         # the end junction, then the start junction (the parent's end)
            if j >= 0 and not jn.leaf[j]:
                plane += [self._stream(j), [ta.vmean[j], *self._stream_children_speeds(j)]]
            else:
                plane += [_stream_stand_in(ta.dirs[sg], R), np.zeros(3)]
        return np.concatenate([out] + [np.asarray(v, dtype=float).ravel() for v in plane])

    def _stream(self, p: int) -> np.ndarray:
        """The arguments of :func:`mrinav.laws.junction_stream_2d` after the point and before
        ``edge, pipe`` for the junction at the end of segment ``p``."""
        args = junction_stream_args(self.tree_arrays, self.junction_arrays, p, self.pipe)
        if args[_N_STREAM:] != (JUNCTION_EDGE, 1.0 if self.pipe else 0.0):
            raise RuntimeError("route model: junction_stream_args no longer ends with (edge, pipe)")
        return np.asarray(args[:_N_STREAM], dtype=float)

    def _stream_children_speeds(self, p: int) -> list[float]:
        """Mean speeds [m/s] of the left and right child of the junction at ``p``'s end (the
        order of :func:`mrinav.nav.dynamics_v1.junction_stream_args`; one child: both)."""
        ta, jn = self.tree_arrays, self.junction_arrays
        c0, c1 = (int(c) for c in ta.children[p])
        lc = int(jn.left[p])
        rc = (c1 if lc == c0 else c0) if c1 >= 0 else lc
        return [float(ta.vmean[lc]), float(ta.vmean[rc])]

    def param(self, segments, t0: float = 0.0, pulsatility: float | None = None) -> np.ndarray:
        """Parameters for the route ``segments`` (list of segment indices, at most
        ``n_slots``); the divider of each slot is the one toward the next listed segment;
        the pulsatile factor ``1 + A sin(2π f t)`` at ``t = t0 + ...`` with ``A =
        pulsatility`` (None: :attr:`pulsatility`)."""
        ta = self.tree_arrays
        slots = []
        for j in range(self.n_slots):
            if j < len(segments):
                sg = int(segments[j])
                nrm, off = None, 0.0
                if j + 1 < len(segments):
                    n = ta.div_n[sg]
                    sgn = 1.0 if float(ta.dirs[int(segments[j + 1])] @ n) > 0.0 else -1.0
                    nrm, off = sgn * n, sgn * float(ta.div_c[sg])
                slots.append(self.slot(sg, nrm, off))
            else:
                slots.append(self.slot(None))
        a = self.pulsatility if pulsatility is None else float(pulsatility)
        return np.concatenate([[t0, a], *slots] + ([[1.0]] if self.mobility_param else []))


#: Initial value of the crossing sides ``z_j`` of :class:`RouteModel` (no crossing yet).
Z_UNCROSSED = 1.0


#: Keys of the v1 fields in :func:`route_slots`' dicts (:data:`ROUTE_SLOT_FIELDS_V1`, in order;
#: vectors of ``dim`` entries where the field is a direction or a start).
_V1_KEYS = (("blend", 1), ("zone", 1), ("has_children", 1), ("p_start", "d"), ("p_direc", "d"), ("p_R", 1),
            ("p_vbar", 1), ("p_L", 1), ("p_blend", 1), ("has_parent", 1), ("s_direc", "d"), ("s_R", 1),
            ("s_vbar", 1), ("has_sibling", 1), ("c0_direc", "d"), ("c0_R", 1), ("c0_vbar", 1), ("c1_direc", "d"),
            ("c1_R", 1), ("c1_vbar", 1), ("has_c1", 1))

#: Number of :func:`mrinav.laws.junction_stream_2d` arguments a slot carries per junction
#: (after the point, before ``edge`` and ``pipe``).
_N_STREAM = 20

#: Keys and sizes of the plane fields (:data:`ROUTE_SLOT_FIELDS_PLANE`, in order).
_PLANE_KEYS = (("plain", 1), ("flux", 1), ("end_stream", _N_STREAM), ("end_speeds", 3),
               ("start_stream", _N_STREAM), ("start_speeds", 3))


def _stream_stand_in(direction, radius: float) -> np.ndarray:
    """Harmless :func:`mrinav.laws.junction_stream_2d` arguments for an absent junction (its
    weight is 0): every segment along ``direction`` with ``radius``, no flux."""
    dx, dy = float(direction[0]), float(direction[1])
    R = float(radius)
    return np.array([dx, dy, R, 0.0, 0.0, dx, dy, R, 0.0, 0.0, dx, dy, R, 0.0, 0.0, -dy, dx, 0.0, R, R])


def route_slots(p, dim: int, n_slots: int, junction: str = "v0") -> list[dict]:
    """The slots of a route parameter vector ``p = [t0, A, slot 0, …]`` (symbols or numbers) as
    dicts ``R, vbar, L, start, direc, lat, n, c, active`` (:data:`ROUTE_SLOT_FIELDS`; with
    ``junction="v1"`` also the keys of :data:`ROUTE_SLOT_FIELDS_V1`)."""
    ns = route_slot_size(dim, junction)
    out = []
    for j in range(n_slots):
        q = p[2 + j * ns:2 + (j + 1) * ns]
        o = 3
        start = q[o:o + dim]
        o += dim
        direc = q[o:o + dim]
        o += dim
        lat = [q[o + i * dim:o + (i + 1) * dim] for i in range(dim - 1)]
        o += (dim - 1) * dim
        nrm = q[o:o + dim]
        o += dim
        slot = {"R": q[0], "vbar": q[1], "L": q[2], "start": start, "direc": direc, "lat": lat,
                "n": nrm, "c": q[o], "active": q[o + 1]}
        o += 2
        if junction == "v1":
            for key, size in _V1_KEYS + (_PLANE_KEYS if dim == 2 else ()):
                k = dim if size == "d" else size
                slot[key] = q[o:o + k] if k > 1 else q[o]
                o += k
        out.append(slot)
    return out


def select_slot(slots: list[dict], sidx) -> dict:
    """The geometry of slot ``round(sidx)`` as expressions (one-hot weights ``w`` on
    ``sidx``), with ``active_next`` (1: a next slot exists), ``direc_next`` and ``R_next``
    (the next slot's direction and radius; the last slot's own)."""
    n = len(slots)
    w = [ca.if_else(ca.fabs(sidx - j) < 0.5, 1.0, 0.0) for j in range(n)]
    keys = ("R", "vbar", "L", "start", "direc", "c", "n") + tuple(k for k, _ in _V1_KEYS + _PLANE_KEYS
                                                                  if k in slots[0])
    out = {key: sum(w[j] * slots[j][key] for j in range(n)) for key in keys}
    out["lat"] = [sum(w[j] * slots[j]["lat"][i] for j in range(n)) for i in range(len(slots[0]["lat"]))]
    out["w"] = w
    out["active_next"] = sum(w[j] * slots[j + 1]["active"] for j in range(n - 1))
    out["direc_next"] = sum(w[j] * slots[j + 1]["direc"] for j in range(n - 1)) + w[-1] * slots[-1]["direc"]
    out["R_next"] = sum(w[j] * slots[j + 1]["R"] for j in range(n - 1)) + w[-1] * slots[-1]["R"]
    return out


def build_route_model(scenario, *, n_slots: int = 3, substeps: tuple | None = None, inertial: bool | None = None,
                      pulsatility: float | None = None, clamp: bool = False, speed_eps: float = 1e-9,
                      turn: bool = True, drift_speed: float = 1.0 / 3.0, body_index: int = 0,
                      mobility_param: bool = False, junction: str | None = None, zone: bool = True) -> RouteModel:
    """The :class:`RouteModel` of ``scenario`` with the model's own choices: ``substeps``
    (tracking, propulsion) per cycle (None: the scenario's), ``inertial`` (None: the
    scenario's plan), ``pulsatility`` (None: the scenario's A; 0: mean flow), ``clamp``
    (the lumen projection, as :func:`build_cycle_model`) and ``turn``.

    ``turn``: a coarse sub-step carries the body up to a sub-step's travel straight on past
    a junction, along the parent's axis. With ``turn`` the part of the sub-step's
    displacement past the crossing point is advected along the child's axis instead, and
    (inertial) the velocity the body brings from the parent relaxes to the child's flow
    over the rest of the sub-step: a drift ``(v − v')·τ(1 − e^{−Δt/τ})`` (``v'`` the
    velocity turned into the child's axis, ``τ`` the relaxation time of
    :func:`laws.drag_correction` and :func:`laws.wall_factor_kdf` in the child), which is
    the limit the semi-implicit step itself takes. At the environment's fine sub-steps
    (Δt → 0) this is the environment's hand-over (the body keeps its velocity); with
    ``turn=False`` the model *is* the environment's hand-over at any sub-step.
    ``drift_speed``: τ is evaluated at this fraction of the initial relative speed (the
    relative speed decays during the relaxation, and the finite-Re drag with it); 1/3 is
    calibrated against the environment's 64 + 64 sub-steps on the hard rung
    (``experiments/nmpc_model_mismatch.py``: crossing side of the second divider within
    0.03 R at 1 + 1 sub-steps, against 0.08 R at 1 and 0.05 R at 0).
    ``mobility_param``: one more parameter, last, a factor on the magnetic force
    (:attr:`RouteModel.mobility_param`; False: the model is exactly the one without it).

    ``junction``: the junction of the body motion the model predicts (None: the scenario's
    ``physics``). ``"v0"`` (:mod:`mrinav.nav.dynamics`): each segment its own straight tube
    up to its end plane, the divider side at that plane decides the branch. ``"v1"``
    (:mod:`mrinav.nav.dynamics_v1`): the kernel's field (:func:`_v1_flow`: in the plane the
    junction stream functions of the segment's end and start junctions and its own
    Poiseuille stream function; in 3-D the parent's Poiseuille field blended into the
    children's over one blend half-length either side of the end plane, raised to the
    children's outside the parent's lumen; the wall factor and Faxén's correction blended
    with it; the tree's children, the route's and its sibling, enter each slot's parameters,
    :data:`ROUTE_SLOT_FIELDS_V1`, :data:`ROUTE_SLOT_FIELDS_PLANE`), and the branch follows the divider side inside the
    junction zone: ``z_j`` is the side where the body leaves the zone of slot ``j``'s end
    node (interpolated linearly within the sub-step in the distance from the node; the side
    at the end plane when it crosses the plane outside the zone), and the v1 rule for
    inertial motion (:func:`mrinav.nav.dynamics_v1.inertial_v1`) when ``inertial`` is None
    and the scenario sets none (``zone=False``: the v1 field with the side at the end plane
    deciding, as v0). Beyond the last slot the route is not known: that slot's
    end is modelled without its junction only when it has no children (a leaf); otherwise
    with the tree's children, the route's among them unknown (the last ``z`` is not kept).
    """
    import dataclasses

    junction = ("v1" if getattr(scenario, "physics", "v0") == "v1" else "v0") if junction is None else junction
    if junction not in JUNCTIONS:
        from mrinav.config import ConfigError

        raise ConfigError(f"junction = {junction!r}: allowed {', '.join(JUNCTIONS)}")
    scn = scenario
    if junction == "v1" and inertial is None and scenario.inertial is None:
        from mrinav.nav import dynamics_v1

        bp = body_params(list(scenario.bodies), scenario.fluid)
        inertial = dynamics_v1.inertial_v1(bp, float(scenario.fluid.viscosity), scenario.scanner.repetition_time)[0]
    if substeps is not None or inertial is not None:
        scn = dataclasses.replace(scenario, substeps=tuple(substeps or scenario.substeps),
                                  inertial=scenario.inertial if inertial is None else bool(inertial))
    dim = scn.tree.dim
    ph = scn.motion_plan()["phys"]
    a_default = float(ph.pulsatility) if pulsatility is None else float(pulsatility)
    x = ca.SX.sym("x", (2 * dim if bool(ph.inertial) else dim) + n_slots)
    p = ca.SX.sym("p", 2 + n_slots * route_slot_size(dim, junction) + (1 if mobility_param else 0))
    substep, k = _body_substep(scn, body_index, clamp, speed_eps, p[1],
                               force_scale=p[p.shape[0] - 1] if mobility_param else None)
    inert = k["inertial"]
    nx = (2 * dim if inert else dim) + 1 + (n_slots - 1)
    u = ca.SX.sym("u", dim)
    slots = route_slots(p, dim, n_slots, junction)
    nv = 2 * dim if inert else dim
    st = {"pos": x[:dim], "vel": x[dim:nv] if inert else ca.SX.zeros(dim), "sidx": x[nv],
          "z": [x[nv + 1 + j] for j in range(n_slots - 1)]}

    def geo():
        out = select_slot(slots, st["sidx"])
        st["geo"] = out
        return out

    def rotate(v, a, b):
        """``v`` turned by the rotation that takes unit ``a`` to unit ``b``."""
        c = ca.dot(a, b)
        if dim == 2:
            sn = a[0] * b[1] - a[1] * b[0]
            return ca.vertcat(c * v[0] - sn * v[1], sn * v[0] + c * v[1])
        kx = ca.cross(a, b)
        return c * v + ca.cross(kx, v) + kx * ca.dot(kx, v) / (1.0 + c)

    def after(old, new, vel, dt):
        g = st["geo"]
        s_old = ca.dot(old - g["start"], g["direc"])
        s_new = ca.dot(new - g["start"], g["direc"])
        side_old = (ca.dot(old - g["start"], g["n"]) - g["c"]) / g["R"]   # n ⊥ direction: radial·n
        side_new = (ca.dot(new - g["start"], g["n"]) - g["c"]) / g["R"]
        cross = ca.logic_and(s_new > g["L"], g["active_next"] > 0.5)
        f = ca.fmin(ca.fmax((g["L"] - s_old) / ca.fmax(s_new - s_old, 1e-12), 0.0), 1.0)
        zc = side_old + f * (side_new - side_old)
        for j in range(n_slots - 1):
            st["z"][j] = ca.if_else(ca.logic_and(cross, g["w"][j] > 0.5), zc, st["z"][j])
        st["sidx"] = st["sidx"] + ca.if_else(cross, 1.0, 0.0)
        if not turn:
            if junction == "v1" and zone:
                zone_sides(old, new)
            return new, vel
        pc = old + f * (new - old)
        dn = g["direc_next"]
        pos_t = pc + rotate(new - pc, g["direc"], dn)
        if inert:
            vt = rotate(vel, g["direc"], dn)
            dv = vel - vt
            tau = k["relax_time"](g["R_next"], drift_speed * ca.sqrt(ca.dot(dv, dv) + speed_eps**2))
            decay = ca.exp(-(1.0 - f) * dt / tau)
            pos_t = pos_t + dv * tau * (1.0 - decay)
            vel = ca.if_else(cross, vt + dv * decay, vel)
        new = ca.if_else(cross, pos_t, new)
        if junction == "v1" and zone:
            zone_sides(old, new)
        return new, vel

    def zone_sides(old, new):
        """v1: inside the junction zone of slot ``j``'s end node (past its end plane) the
        branch follows the divider side; ``z_j`` becomes the side where the sub-step leaves
        the zone (or its end, still inside)."""
        for j in range(n_slots - 1):
            sl = slots[j]
            node = sl["start"] + sl["L"] * sl["direc"]
            d_old = ca.norm_2(old - node)
            d_new = ca.norm_2(new - node)
            a_old = ca.dot(old - sl["start"], sl["direc"]) - sl["L"]
            a_new = ca.dot(new - sl["start"], sl["direc"]) - sl["L"]
            f_plane = ca.fmin(ca.fmax(-a_old / ca.fmax(a_new - a_old, 1e-12 * sl["R"]), 0.0), 1.0)
            f_exit = ca.if_else(d_new < sl["zone"], 1.0,
                                ca.fmin(ca.fmax((sl["zone"] - d_old) / ca.fmax(d_new - d_old, 1e-12 * sl["R"]), 0.0), 1.0))
            f = ca.fmax(f_plane, f_exit)
            side_old = (ca.dot(old - sl["start"], sl["n"]) - sl["c"]) / sl["R"]
            side_new = (ca.dot(new - sl["start"], sl["n"]) - sl["c"]) / sl["R"]
            passed = ca.logic_and(st["sidx"] > j + 0.5, a_new >= 0.0)
            inside = ca.logic_or(d_old < sl["zone"], d_new < sl["zone"])
            st["z"][j] = ca.if_else(ca.logic_and(passed, inside), side_old + f * (side_new - side_old), st["z"][j])

    pos, vel = _cycle_substeps(substep, k, st["pos"], st["vel"], u, p[0], geo, after)
    parts = [pos] + ([vel] if inert else []) + [st["sidx"]] + st["z"]
    x_next = ca.vertcat(*parts)
    cycle = ca.Function("route_cycle", [x, u, p], [x_next], ["x", "u", "p"], ["x_next"])
    sc = scn.scanner
    ta = vessels.tree_arrays(scn.tree, scn.flow)
    return RouteModel(dim=dim, nx=nx, inertial=bool(inert), n_slots=n_slots, cycle=cycle,
                      scanner=build_scanner_model(sc.params(), dim), tree_arrays=ta,
                      repetition_time=sc.repetition_time, hydrodynamic_radius=k["a_h"],
                      substeps=(k["n_t"], k["n_p"]), pulsatility=a_default, frequency=k["frequency"],
                      mobility_param=bool(mobility_param), junction=junction,
                      junction_arrays=junction_arrays(ta) if junction == "v1" else None, pipe=bool(ph.pipe))


__all__ = ["CycleModel", "ScannerModel", "RouteModel", "PARAM_FIELDS", "ROUTE_SLOT_FIELDS", "ROUTE_SLOT_FIELDS_V1",
           "ROUTE_SLOT_FIELDS_PLANE", "Z_UNCROSSED",
           "build_cycle_model", "build_route_model", "build_scanner_model", "lateral_basis", "param_size",
           "route_slot_size", "route_slots", "select_slot"]
