"""Step guard: time-step rules, and refusal or adaptation of unstable steps.

:func:`stable_step` evaluates every rule that applies to a method and returns
``{rule: dt_max [s]}``; :func:`check_step` compares a step with the smallest and either
refuses it (:class:`StepRefused`, whose message names the rule and a stable step) or
returns the stable step (``policy="adapt"``). :func:`check_state` catches what slipped
through at run time (non-finite values, exploding overlaps).

Scales used by the rules (worst case over the particles, SI):

- force scale ``F*``: head-to-tail dipole force of two saturated spheres in contact
  ``6 μ0/(4π) (M_s V_m)² / (2a)⁴`` (if ``dipole``), the gradient force ``|G| M_s V_m``
  (``field``), the van der Waals force at the minimum gap (``vdw``), the buoyant weight
  (``gravity``);
- impact speed ``v* = F*/(6πηa λ_f) + 2a·γ̇_max`` (magnetophoretic approach plus shear);
- Hertz constant ``k_n = s (4/3) E* √R*`` with the softening ``s``; equilibrium overlap
  under ``F*``: ``ξ* = (F*/k_n)^{2/3}``; tangent stiffness there
  ``k* = (3/2) k_n √ξ* = (3/2) k_n^{2/3} F*^{1/3}``.

Rules (safety factors in parentheses):

- ``collision`` (explicit): Hertz collision time at ``v*`` over 15 (the paper's 10–20
  steps per collision);
- ``rayleigh`` (explicit): Rayleigh time of the (softened) material × 0.2;
- ``inertial`` (explicit): inertial relaxation ``m/(6πηa)`` and ``I/(8πηa³)``, × 1 (the
  explicit-Euler stability limit is 2×);
- ``contact_relaxation`` (overdamped): ``1/(k* μ*)`` with the pair mobility
  ``μ* = max(2/γ, κ(2/γ + 2a²/γ_r))`` (limit 2/(k* μ*));
- ``contact_entry`` (overdamped): a particle arriving at ``v*`` must not move more than the
  equilibrium overlap in one step: ``ξ*/v*``;
- ``drift`` (overdamped): ``0.1 a / v*`` — at most a tenth of a radius per step;
- ``implicit_drift`` (``overdamped_implicit``, instead of the contact rules):
  ``0.025 a / v*``, a quarter of ``drift`` (why: docs/engine.md, Step guard).
- ``drag_exact_contact`` (``drag_exact``): a linear spring k between two spheres whose drag
  is solved exactly and whose spring force is explicit is stable for
  ``dt·tanh(dt/(2τ)) < 2/(k μ)`` (the amplification matrix of the step has determinant
  ``E = exp(−dt/τ)`` and trace ``1 + E − (1 − E) k μ dt``), with τ and μ the momentum
  relaxation time and the mobility of the pair mode: normal ``τ = m/γ``, ``μ = 2/γ``;
  tangential ``μ = κ(2/γ + 2a²/γ_r)``, ``τ = (2/γ + 2a²/γ_r)/(2/m + 2a²/I)``. The rule takes
  the tangent stiffness ``k*`` at the equilibrium overlap with the same safety factor 2 as
  ``contact_relaxation`` (to which it reduces for dt ≫ τ; for dt ≪ τ it is ``ω dt < √2``);
  the step solves ``dt·tanh(dt/(2τ)) = 1/(k* μ)``. With it ``contact_entry`` and ``drift``;
  not ``collision``/``rayleigh``/``inertial`` (the collision is not resolved in time; the
  drag is exact);
- ``drag_exact_damper`` (``drag_exact``): the explicit contact damper ``b = 2ζ√(m* k)`` with
  the exact drag is stable for ``b μ tanh(dt/(2τ)) < 1`` (no limit if ``b μ ≤ 1``);
- ``rigid_drift`` (``rigid_overdamped``, :mod:`mrinav.dem.rigid`): ``0.1 a / v_ext`` with the
  speed of a sphere under the external forces only (gradient, gravity; the dipole, contact
  and vdW forces inside a rigid body cancel) plus the shear;
- ``rigid_alignment`` (``rigid_overdamped`` with ``dipole``): 0.1 × the time a touching
  pair of saturated spheres takes to turn back to the field,
  ``28πηa³ / (6 μ0/(4π) (M_s V_m)² / (2a)³)`` (rotational drag of the pair over the
  stiffness of its dipole shape torque); contacts between bodies keep the overdamped
  ``contact_relaxation`` and ``contact_entry`` rules.

States entering the engine: :func:`check_positions` refuses non-finite positions (rule
``non-finite``) and, when a pair term is on, coincident spheres (rule ``coincident``:
centres closer than :data:`COINCIDENT_TOL` of the smaller radius, where every pair law would
divide by a zero distance — undefined under the pair kernels' fast-math flags, NaN in the
NumPy twin). It
runs at the entry of :func:`mrinav.dem.compute_forces`, and the scene builder and the
checkpoint loader make the same check (as configuration errors). The test sorts the centres
by their projection on a fixed axis with rationally independent components (no lattice
aligned with the coordinate axes projects two distinct points together) and compares only
neighbours within the tolerance in that order: O(N log N) for a new state, O(N) from step
to step (the previous order, kept on the neighbour list, is re-sorted by insertion).
"""

from __future__ import annotations

import math

import numpy as np

from mrinav import laws
from mrinav.jit import jit

import mrinav.dem.terms as _terms
from mrinav.dem.model import Particles, Physics

EXPLICIT = ("newton_euler",)
OVERDAMPED = ("overdamped", "overdamped_implicit", "overdamped_inertial")
#: inertial methods with the Stokes drag solved exactly (:class:`mrinav.dem.integrators.DragExact`)
DRAG_EXACT = ("drag_exact",)
#: methods whose contact forces are implicit: the contact rules do not apply
IMPLICIT_CONTACTS = ("overdamped_implicit",)
#: rigid agglomerates (:mod:`mrinav.dem.rigid`): forces inside a body cancel, so only the
#: external forces set the drift; contacts between bodies keep the overdamped contact rules
RIGID = ("rigid_overdamped",)

RULE_TEXT = {
    "collision": "Hertz collision time / 15 (10-20 steps per collision)",
    "rayleigh": "0.2 x Rayleigh time of the (softened) particle material",
    "inertial": "inertial relaxation time m/(6 pi eta a) and I/(8 pi eta a^3) of explicit integration",
    "contact_relaxation": "overdamped contact relaxation time drag/stiffness",
    "contact_entry": "equilibrium contact overlap / impact speed (overlap entered in one step)",
    "drift": "0.1 radius / drift speed",
    "implicit_drift": "0.025 radius / drift speed (implicit contacts: at 0.1 radius bound "
                      "pairs broke apart in the accuracy benchmark)",
    "drag_exact_contact": "contact spring with the Stokes drag solved exactly: dt tanh(dt/(2 tau)) "
                          "<= 1/(k* mu) for the normal and the tangential pair mode (tau their "
                          "momentum relaxation time, mu their mobility)",
    "drag_exact_damper": "explicit contact damper b with the drag solved exactly: "
                         "tanh(dt/(2 tau)) < 1/(b mu)",
    "rigid_drift": "0.1 radius / drift speed of a sphere under the external forces (gradient, "
                   "gravity) and the shear (rigid bodies: internal forces cancel)",
    "rigid_alignment": "0.1 x the time in which a touching pair of saturated spheres turns back "
                       "to the field, 28 pi eta a^3 / (6 mu0/(4 pi) m^2/(2a)^3) (the dipole "
                       "shape torque of a rigid body)",
}


class StepRefused(ValueError):
    """A time step was refused as unstable. Attributes: ``rule``, ``dt``, ``dt_max``."""

    def __init__(self, message: str, rule: str, dt: float, dt_max: float):
        super().__init__(message)
        self.rule = rule
        self.dt = dt
        self.dt_max = dt_max


def scales(particles: Particles, physics: Physics) -> dict:
    """Force, speed, stiffness and overlap scales used by the rules (see module docstring)."""
    on = _terms.switches(physics.terms)
    a = particles.radius
    msat = particles.saturation_moment
    gam = physics.lambda_f * laws.stokes_drag(1.0, a, physics.viscosity)
    f = np.zeros_like(a)
    if on.dipole:
        f = f + 6.0 * laws.MU0_OVER_4PI * np.max(msat) ** 2 / (2.0 * np.min(a)) ** 4
    if on.field:
        f = f + np.linalg.norm(physics.gradient) * msat
    if on.vdw:
        ham = physics.hamaker_scale * particles.hamaker
        f = f + np.abs(laws.vdw_sphere_force(2 * a + physics.vdw_min_gap, a, a, ham,
                                             physics.vdw_min_gap))
    if on.gravity:
        f = f + np.abs(laws.buoyant_weight((4.0 / 3.0) * np.pi * a**3, particles.density, physics.fluid_density,
                                           np.linalg.norm(physics.gravity)))
    fl = physics.flow
    shear = 0.0
    if fl.kind == "poiseuille":
        peak = abs(fl.mean_speed) * (1.0 + fl.pulsatile_amplitude)
        shear = (6.0 if physics.dim == 2 else 8.0) * peak / fl.width  # wall shear rate
    v = f / gam + 2.0 * a * shear
    v = np.maximum(v, 1e-12)
    e_star = laws.effective_modulus(particles.youngs_modulus, particles.poisson_ratio,
                                    particles.youngs_modulus, particles.poisson_ratio)
    if physics.walls.kind != "none":
        e_star = np.maximum(e_star, laws.wall_effective_modulus(particles.youngs_modulus,
                                                                 particles.poisson_ratio))
    r_star = 0.5 * a
    k_n = physics.contact_stiffness_scale * laws.hertz_stiffness(e_star, r_star)
    f_eff = np.maximum(f, 1e-30)
    xi_eq = (f_eff / k_n) ** (2.0 / 3.0)
    k_eq = laws.hertz_contact_stiffness(k_n, xi_eq)
    return dict(force=f, speed=v, k_n=k_n, e_star=e_star, r_star=r_star, overlap=xi_eq,
                stiffness=k_eq, drag=gam)


def stable_step(particles: Particles, physics: Physics, method: str) -> dict:
    """Largest stable step of each rule that applies to ``method`` [s].

    Parameters
    ----------
    method : {"newton_euler", "drag_exact", "overdamped", "overdamped_implicit",
              "overdamped_inertial", "rigid_overdamped"}

    Returns
    -------
    dict rule -> dt_max [s] (see the module docstring for the rules)
    """
    allowed = EXPLICIT + OVERDAMPED + RIGID + DRAG_EXACT
    if method not in allowed:
        raise ValueError(f"method = {method!r}: allowed {', '.join(allowed)}")
    if method in RIGID:
        return _rigid_rules(particles, physics)
    s = scales(particles, physics)
    a = particles.radius
    contacts = not _terms.TOUCH_TERMS.isdisjoint(physics.terms)
    out = {}
    gam = s["drag"]
    gam_r = physics.lambda_m * laws.rotational_drag(1.0, a, physics.viscosity)
    if method in EXPLICIT:
        if contacts:
            m_eff = 0.5 * particles.mass
            tc = laws.hertz_collision_time(m_eff, s["r_star"],
                                           physics.contact_stiffness_scale * s["e_star"], s["speed"])
            out["collision"] = float(np.min(tc) / 15.0)
            tr = laws.rayleigh_time(a, particles.density,
                                    physics.contact_stiffness_scale * particles.youngs_modulus,
                                    particles.poisson_ratio)
            out["rayleigh"] = float(0.2 * np.min(tr))
        if _terms.DRAG in physics.terms:
            out["inertial"] = float(min(np.min(particles.mass / gam), np.min(particles.inertia / gam_r)))
    elif method in DRAG_EXACT:
        if contacts:
            out.update(_drag_exact_contact_rules(particles, physics, s, gam, gam_r))
            out["contact_entry"] = float(np.min(s["overlap"] / s["speed"]))
        out["drift"] = float(np.min(0.1 * a / s["speed"]))
    else:
        if contacts and method not in IMPLICIT_CONTACTS:
            mob = np.maximum(2.0 / gam, physics.tangential_stiffness * (2.0 / gam + 2.0 * a * a / gam_r))
            out["contact_relaxation"] = float(np.min(1.0 / (s["stiffness"] * mob)))
            out["contact_entry"] = float(np.min(s["overlap"] / s["speed"]))
        out["drift"] = float(np.min(0.1 * a / s["speed"]))
        if method in IMPLICIT_CONTACTS and contacts:
            out["implicit_drift"] = float(np.min(0.025 * a / s["speed"]))
    return out


def drag_exact_step_limit(bound, relaxation_time):
    """The step dt [s] with ``dt·tanh(dt/(2τ)) = bound`` (elementwise; bisection in log dt).

    ``dt·tanh(dt/(2τ))`` grows monotonically from 0, like ``dt²/(2τ)`` for dt ≪ τ and like
    dt for dt ≫ τ, so the root lies between ``bound`` and ``bound + √(2τ·bound)``.
    """
    c = np.asarray(bound, dtype=float)
    tau = np.asarray(relaxation_time, dtype=float)
    lo = np.log(np.maximum(c, 1e-300))
    hi = np.log(c + np.sqrt(2.0 * tau * c) + 1e-300)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        dt = np.exp(mid)
        big = dt * np.tanh(dt / (2.0 * tau)) > c
        hi = np.where(big, mid, hi)
        lo = np.where(big, lo, mid)
    return np.exp(lo)


def _drag_exact_contact_rules(particles: Particles, physics: Physics, s: dict, gam, gam_r) -> dict:
    """``drag_exact_contact`` and ``drag_exact_damper`` (module docstring)."""
    a = particles.radius
    m = particles.mass
    inertia = particles.inertia
    k = s["stiffness"]
    kappa = physics.tangential_stiffness
    modes = [("normal", 2.0 / gam, m / gam, 1.0, physics.normal_damping)]
    if kappa > 0 and (_terms.names(needs=("contact_history",)) & physics.terms):
        mu_slip = 2.0 / gam + 2.0 * a * a / gam_r
        modes.append(("tangential", kappa * mu_slip, mu_slip / (2.0 / m + 2.0 * a * a / inertia),
                      kappa, physics.tangential_damping))
    spring = np.inf
    damper = np.inf
    m_eff = 0.5 * m
    for _, mu, tau, stiff_ratio, zeta in modes:
        spring = min(spring, float(np.min(drag_exact_step_limit(1.0 / (k * mu), tau))))
        b = laws.contact_damping_coefficient(zeta, m_eff, stiff_ratio * k)
        bmu = b * mu / stiff_ratio if stiff_ratio != 1.0 else b * mu
        # tangential: the damper acts on the slip, whose mobility is mu / kappa
        over = bmu > 1.0
        if np.any(over):
            damper = min(damper, float(np.min(2.0 * tau[over] * np.arctanh(1.0 / bmu[over]))))
    out = {"drag_exact_contact": spring}
    if np.isfinite(damper):
        out["drag_exact_damper"] = damper
    return out


def _rigid_rules(particles: Particles, physics: Physics) -> dict:
    """Rules of ``rigid_overdamped``: the drift under the external forces only, the dipole
    alignment of a body's shape (if ``dipole``) and, if contacts are on, the overdamped
    contact rules for contacts between bodies (their scales as for single spheres)."""
    a = particles.radius
    ext = physics.with_terms(physics.terms & _terms.names(kinds=("one_body", "fluid")))
    s_ext = scales(particles, ext)
    out = {"rigid_drift": float(np.min(0.1 * a / s_ext["speed"]))}
    if _terms.switches(physics.terms).dipole:
        msat = particles.saturation_moment
        kappa = 6.0 * laws.MU0_OVER_4PI * msat * msat / (2.0 * a) ** 3
        # rotational drag of a touching pair about its centre: two spheres at lever arm a plus
        # their own rotation, 2 (6πηa a² + 8πηa³) = 28πηa³
        zeta = 2.0 * (laws.stokes_drag(1.0, a, physics.viscosity) * a * a
                      + laws.rotational_drag(1.0, a, physics.viscosity))
        out["rigid_alignment"] = float(np.min(0.1 * zeta / np.maximum(kappa, 1e-300)))
    if not _terms.TOUCH_TERMS.isdisjoint(physics.terms):
        over = stable_step(particles, physics, "overdamped")
        out["contact_relaxation"] = over["contact_relaxation"]
        out["contact_entry"] = over["contact_entry"]
    return out


def check_step(particles: Particles, physics: Physics, dt: float, method: str,
               policy: str = "refuse") -> float:
    """Check a step ``dt`` [s] against :func:`stable_step`.

    Parameters
    ----------
    policy : {"refuse", "adapt"}
        ``refuse``: raise :class:`StepRefused` if ``dt`` exceeds a rule; ``adapt``: return
        the largest stable step instead.

    Returns
    -------
    float — ``dt`` if stable, else (``adapt``) the stable step.
    """
    if policy not in ("refuse", "adapt"):
        raise ValueError(f"policy = {policy!r}: allowed refuse, adapt")
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt = {dt!r}: allowed > 0 and finite [s]")
    rules = stable_step(particles, physics, method)
    if not rules:
        return dt
    rule = min(rules, key=rules.get)
    dt_max = rules[rule]
    if dt <= dt_max:
        return dt
    if policy == "adapt":
        return dt_max
    raise StepRefused(
        f"time step dt = {dt:.3g} s refused for {method}: rule '{rule}' "
        f"({RULE_TEXT[rule]}) allows at most {dt_max:.3g} s; use dt <= {dt_max:.3g} s"
        + ("" if method in OVERDAMPED + RIGID + DRAG_EXACT else " or an overdamped integrator"),
        rule, dt, dt_max)


def check_state(state, result=None, max_overlap: float = 0.5, dt: float | None = None,
                method: str = "") -> None:
    """Raise :class:`StepRefused` if the state is non-finite or overlaps exploded.

    ``result`` is the last :class:`ForceResult` (its ``max_overlap`` ξ/a is checked
    against ``max_overlap``).
    """
    arrays = (state.positions, state.velocities, state.omegas)
    if not all(np.all(np.isfinite(x)) for x in arrays):
        raise StepRefused(f"state at t = {state.t:.3g} s is not finite ({method}, dt = {dt}): "
                          "rule 'non-finite'; reduce the time step", "non-finite",
                          dt or 0.0, 0.0)
    if result is not None and result.max_overlap > max_overlap:
        raise StepRefused(f"overlap {result.max_overlap:.3g} of a radius at t = {state.t:.3g} s "
                          f"exceeds {max_overlap} ({method}, dt = {dt}): rule 'overlap'; "
                          "reduce the time step or stiffen the contacts", "overlap",
                          dt or 0.0, 0.0)


# ---------------------------------------------------------------------------------------
# States entering the engine: non-finite and coincident positions
# ---------------------------------------------------------------------------------------

#: Centres closer than this fraction of the smaller radius count as coincident [-]. Far
#: below any overlap a valid state can have (the guard refuses 0.5 of a radius), far above
#: the distances at which the pair laws' 1/r powers overflow.
COINCIDENT_TOL = 1e-6

#: The force terms that divide by a centre distance (coincident spheres are refused when one
#: of them is on): the registry's pair and contact terms.
PAIR_TERMS = _terms.PAIR_TERMS

#: Sorting axis of the coincidence test, (1, √2, √3)/√6.
_AXIS = (0.4082482904638631, 0.5773502691896258, 0.7071067811865476)


def coincident_pair(positions, radii, tol: float = COINCIDENT_TOL):
    """The first pair of coincident centres, ``(i, j, distance [m])`` with ``i < j``, or None.

    NumPy reference of the compiled test in :func:`check_positions` (same axis, same
    tolerance: ``|x_i − x_j| ≤ tol · min(a_i, a_j)``); deterministic (stable sort).
    Positions must be finite.
    """
    pos = np.asarray(positions, dtype=np.float64)
    a = np.asarray(radii, dtype=np.float64)
    n = pos.shape[0]
    if n < 2:
        return None
    s = pos[:, 0] * _AXIS[0] + pos[:, 1] * _AXIS[1] + pos[:, 2] * _AXIS[2]
    order = np.argsort(s, kind="stable")
    ss = s[order]
    h = tol * float(a.max())
    for k in np.flatnonzero(ss[1:] - ss[:-1] <= h):
        i = int(order[k])
        m = k + 1
        while m < n and ss[m] - ss[k] <= h:
            j = int(order[m])
            d = float(np.linalg.norm(pos[i] - pos[j]))
            if d <= tol * min(a[i], a[j]):
                return min(i, j), max(i, j), d
            m += 1
    return None


@jit
def _scan_positions(pos, rad, order, tol, pairs):
    """0: fine; 1: a non-finite position; 2: two centres closer than ``tol·min(a_i, a_j)``
    (only looked for if ``pairs``).

    ``order`` [N] int64, a permutation, is left sorted by the projection on ``_AXIS``
    (insertion from the order given, so O(N) when it is nearly sorted; a full merge sort
    when that would take more than ~8N moves). The answer does not depend on the order
    given: every pair within the tolerance is compared from the first of the two.
    """
    n = pos.shape[0]
    p = np.empty(n)
    amax = 0.0
    for i in range(n):
        x = pos[i, 0]
        y = pos[i, 1]
        z = pos[i, 2]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            return 1
        p[i] = x * 0.4082482904638631 + y * 0.5773502691896258 + z * 0.7071067811865476
        if rad[i] > amax:
            amax = rad[i]
    if n < 2 or not pairs:
        return 0
    q = np.empty(n)                 # the projections in the order given (contiguous)
    for k in range(n):
        q[k] = p[order[k]]
    budget = 8 * n + 64
    moves = 0
    for k in range(1, n):
        v = order[k]
        pv = q[k]
        m = k - 1
        while m >= 0 and q[m] > pv:
            order[m + 1] = order[m]
            q[m + 1] = q[m]
            m -= 1
            moves += 1
        order[m + 1] = v
        q[m + 1] = pv
        if moves > budget:
            order[:] = np.argsort(p, kind="mergesort")
            for kk in range(n):
                q[kk] = p[order[kk]]
            break
    h = tol * amax
    for k in range(n - 1):
        if q[k + 1] - q[k] > h:
            continue
        i = order[k]
        m = k + 1
        while m < n and q[m] - q[k] <= h:
            j = order[m]
            dx = pos[i, 0] - pos[j, 0]
            dy = pos[i, 1] - pos[j, 1]
            dz = pos[i, 2] - pos[j, 2]
            lim = tol * min(rad[i], rad[j])
            if dx * dx + dy * dy + dz * dz <= lim * lim:
                return 2
            m += 1
    return 0


def check_positions(positions, radii, t: float = 0.0, cache=None, pairs: bool = True) -> None:
    """Refuse positions [N, 3] m that are not finite or hold coincident spheres.

    Raises :class:`StepRefused` with rule ``non-finite`` or ``coincident`` (the latter
    names the pair). ``pairs``: whether a pair term is on (:data:`PAIR_TERMS`); without one
    nothing divides by a centre distance, so coincident spheres (non-interacting, e.g. a
    Brownian ideal gas started at one point) are allowed and only finiteness is checked.
    ``cache``: any object (the run's neighbour list) on which the sorted order is kept
    between calls, which makes the test O(N); it never changes the answer. Measured cost:
    docs/engine.md ("States entering the engine").
    """
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    rad = np.ascontiguousarray(radii, dtype=np.float64)
    n = pos.shape[0]
    if pos.ndim != 2 or pos.shape[1] != 3 or rad.shape != (n,):
        raise ValueError(f"positions {pos.shape} and radii {rad.shape}: need [N, 3] and [N]")
    order = getattr(cache, "coincidence_order", None)
    if order is None or order.shape[0] != n:
        order = np.arange(n, dtype=np.int64)
        if cache is not None:
            cache.coincidence_order = order
    code = _scan_positions(pos, rad, order, COINCIDENT_TOL, bool(pairs))
    if code == 0:
        return
    if code == 1:
        bad = int(np.count_nonzero(~np.isfinite(pos).all(axis=1)))
        raise StepRefused(f"{bad} of {n} particle positions are not finite at t = {t:.6g} s "
                          "(rule 'non-finite'): the step before was unstable; reduce the time "
                          "step (mrinav.dem.guard.stable_step)", "non-finite",
                          float("nan"), float("nan"))
    i, j, d = coincident_pair(pos, rad)
    raise StepRefused(coincident_message(i, j, d, pos, rad) + f" at t = {t:.6g} s (rule "
                      "'coincident'): every pair force divides by their distance; move them "
                      "apart", "coincident", float("nan"), float("nan"))


def coincident_message(i: int, j: int, d: float, positions, radii) -> str:
    """``spheres i and j are coincident (...)`` — the shared part of the refusals."""
    a = min(float(radii[i]), float(radii[j]))
    return (f"spheres {i} and {j} are coincident (centres {d:.3g} m apart at "
            f"{np.asarray(positions[i]).tolist()} m, within {COINCIDENT_TOL:g} of the smaller "
            f"radius {a:.3g} m)")
