"""A heavy bead on a wall: settling onto it, rolling and sliding along it, in a viscous fluid.

Millimetre beads in phantoms sink to the floor and move in contact with it. This plant moves
one rigid sphere (:class:`Bead`) near a plane wall (:class:`Wall`) in a fluid at rest, with
inertia (mass plus the added mass ``ρ_f V/2``, moment of inertia ``(2/5) m a²``), under

- gravity and buoyancy (:func:`mrinav.laws.buoyant_weight`),
- a gradient source's force (:mod:`mrinav.nav.sources`: ``|m| ∇|B|`` on a linear-then-saturated
  moment that follows the local field) and an optional constant force,
- the Stokes resistance of a sphere near a plane wall (docs/physics.md §8): normal motion by
  Brenner's exact series (Brenner 1961; below ``h/a = 1e-3`` the Cox & Brenner 1967
  asymptote, within 1e-6 of it there), motion parallel to the wall by the lubrication
  asymptotes of Goldman, Cox & Brenner (1967) at small gaps and the far-field reflections
  away from it, spin about the normal by Jeffery's series (1915)
  (:func:`mrinav.laws.gcb_parallel_resistances` …),
- contact with the wall at the gap ``h_c = contact_gap · a`` (the roughness the lubrication
  film is cut at): inelastic (the normal velocity is removed on arrival), a normal reaction
  ``N ≥ 0``, and Coulomb friction at the contact point — rolling without slip while the
  friction it needs stays within ``μN``, sliding with ``μN`` against the slip otherwise.

**Modes and events.** The bead is *free* (0), *rolling* (1) or *sliding* (2). In contact the
normal velocity and the normal acceleration are zero (the reaction cancels the normal
load); rolling keeps the slip ``u_s = v_∥ − a ω × n̂`` at zero (the friction force that
does so is solved for); both constraints are linear in the state, which the Runge–Kutta
steps preserve. A mode ends at an event, located by bisection on the step fraction (the step
redone from its start): a free bead reaching ``h_c`` (contact), the reaction turning
negative (lift-off), the needed friction exceeding ``μN`` (rolling → sliding, slip
starting against the friction), the slip reversing (sliding → rolling, the state projected
onto rolling conserving ``m v_∥ + (I/a) ω × n̂``, which friction leaves unchanged).

**Integration.** The embedded Bogacki–Shampine 3(2) pair (Bogacki & Shampine 1989) with
local extrapolation, the step chosen so that the error estimate stays below ``tolerance``
in units of the radius (position), of the speed scale (velocity) and of the speed scale
over the radius (spin), and at most ``max_step``. :func:`simulate` is the entry point;
``backend="numba"`` runs the compiled kernel, ``"numpy"`` its readable NumPy twin (the same
step control and event logic, driven by the NumPy right-hand side :func:`rhs_ref`; tests
compare the two).
"""

from __future__ import annotations

import math
import types
from typing import NamedTuple

import numpy as np
from pydantic import Field, field_validator

from mrinav import laws
from mrinav.config import ConfigError, Quantity, Record, load
from mrinav.constants import G_ACC, Fluid
from mrinav.dem.scene import Vector
from mrinav.fluids import fluid as make_fluid
from mrinav.jit import jit_law, njit
from mrinav.nav import sources as src_mod
from mrinav.nav.sources import (SourceParams, bead_force, bead_force_ref, clear_of, clear_of_kernel, field_gradient,
                                field_gradient_ref)

PI = math.pi
#: Modes.
FREE, ROLLING, SLIDING = 0, 1, 2
#: Below this gap ratio the normal resistance is the Cox–Brenner asymptote.
NORMAL_ASYMPTOTE_GAP = 1e-3
#: Bisection iterations of an event (its time to 2^-44 of the step).
EVENT_ITERATIONS = 44
#: A slip below this fraction of the speed scale counts as none.
SLIP_RTOL = 1e-9
#: ``inertia="auto"`` moves a bead overdamped below this Stokes number (:func:`simulate`).
AUTO_STOKES = 1e-2
#: Allowed range of ``tolerance``.
TOLERANCE_RANGE = (1e-12, 1e-2)


class Bead(Record):
    """A rigid spherical bead. SI units."""

    name: str = "custom"
    """Description."""
    radius: Quantity = Field(..., gt=0.0, le=0.05)
    """Radius a [m]."""
    density: Quantity = Field(..., gt=0.0, le=3e4)
    """Density ρ_p [kg/m³] (uniform: moment of inertia (2/5) m a²)."""
    saturation_magnetization: Quantity = Field(0.0, ge=0.0, le=2e6)
    """Saturation magnetisation of the magnetic phase M_s [A/m] (0: not magnetic)."""
    magnetic_fraction: float = Field(1.0, ge=0.0, le=1.0)
    """Volume fraction of the magnetic phase [-]."""
    relative_permeability: float = Field(4.0, ge=1.0, le=1e6)
    """Initial relative permeability μ_r of the bead [-]: linear range ``m = (4π/μ0) K a³ B``,
    ``K = (μ_r − 1)/(μ_r + 2)`` (docs/physics.md §2), capped at ``M_s V_m``."""
    friction: float = Field(0.3, ge=0.0, le=10.0)
    """Coulomb friction coefficient μ of the bead on the wall [-]."""
    contact_gap: float = Field(1e-3, ge=1e-5, le=0.05)
    """Gap h/a at which the bead rests on the wall [-] (surface roughness over the radius; the
    lubrication film is cut there)."""
    source: str = ""
    """Where the numbers come from."""

    @property
    def volume(self) -> float:
        """Volume (4/3)π a³ [m³]."""
        return 4.0 / 3.0 * PI * self.radius ** 3

    @property
    def mass(self) -> float:
        """Mass [kg]."""
        return self.density * self.volume

    @property
    def moment_of_inertia(self) -> float:
        """(2/5) m a² [kg·m²]."""
        return 0.4 * self.mass * self.radius ** 2

    @property
    def saturation_moment(self) -> float:
        """M_s V_m [A·m²]."""
        return self.saturation_magnetization * self.magnetic_fraction * self.volume

    @property
    def moment_coefficient(self) -> float:
        """Linear moment per field (4π/μ0) K a³ [A·m²/T]."""
        k = (self.relative_permeability - 1.0) / (self.relative_permeability + 2.0)
        return float(laws.induced_moment_coefficient(k, self.radius))


class Wall(Record):
    """A plane wall: the fluid lies on the side its normal points to."""

    point: Vector = (0.0, 0.0, 0.0)
    """A point of the wall [m]."""
    normal: Vector = (0.0, 0.0, 1.0)
    """Normal into the fluid [-] (normalised)."""

    @field_validator("point", "normal")
    @classmethod
    def _finite(cls, v, info):
        a = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{info.field_name} must be finite")
        if info.field_name == "normal" and float(np.linalg.norm(a)) == 0.0:
            raise ValueError("normal must be a non-zero vector")
        return v


class WallParams(NamedTuple):
    """The plant as the kernels read it (SI; :func:`plant_params`)."""

    radius: float           #: a [m]
    mass: float             #: m + m_a [kg]
    inertia: float          #: I [kg·m²]
    viscosity: float        #: η [Pa·s]
    gap: float              #: contact gap h_c/a [-]
    friction: float         #: μ [-]
    saturation_moment: float    #: M_s V_m [A·m²]
    moment_coefficient: float   #: c [A·m²/T] (≤ 0: always saturated)
    point: np.ndarray       #: [3] wall point [m]
    normal: np.ndarray      #: [3] unit normal [-]
    weight: np.ndarray      #: [3] weight minus buoyancy [N]
    extra: np.ndarray       #: [3] constant extra force [N]
    source: SourceParams    #: the gradient source (a zero static gradient: none)
    slip_floor: float = 0.0     #: a slip below this [m/s] slides along the stored direction
    overdamped: bool = False    #: inertia-free motion (velocities from the force balance)


class Integrator(NamedTuple):
    """Step control of the plant."""

    tolerance: float        #: local error target [-]
    length_scale: float     #: position error unit [m] (the radius)
    speed_scale: float      #: velocity error unit [m/s]
    max_step: float         #: largest step [s]
    max_steps: int          #: accepted steps at most (records)


def plant_params(bead: Bead, fluid: Fluid, wall: Wall, gravity, source=None, extra_force=(0.0, 0.0, 0.0)) -> WallParams:
    """The :class:`WallParams` of a bead, fluid, wall, gravity [3] (m/s²), source (a
    :mod:`mrinav.nav.sources` record or None) and constant extra force [3] (N)."""
    g = np.asarray(gravity, dtype=float)
    ef = np.asarray(extra_force, dtype=float)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ConfigError(f"gravity = {gravity!r}: expected 3 finite numbers [m/s²]")
    if ef.shape != (3,) or not np.all(np.isfinite(ef)):
        raise ConfigError(f"extra_force = {extra_force!r}: expected 3 finite numbers [N]")
    sp = (src_mod.StaticGradient() if source is None else src_mod.source(source)).params()
    n = np.asarray(wall.normal, dtype=float)
    n = n / np.linalg.norm(n)
    mass = bead.mass + 0.5 * fluid.density * bead.volume
    coeff = bead.moment_coefficient if bead.relative_permeability > 1.0 else 0.0
    return WallParams(radius=float(bead.radius), mass=float(mass), inertia=float(bead.moment_of_inertia),
                      viscosity=float(fluid.viscosity), gap=float(bead.contact_gap), friction=float(bead.friction),
                      saturation_moment=float(bead.saturation_moment), moment_coefficient=float(coeff),
                      point=np.asarray(wall.point, dtype=float), normal=n,
                      weight=np.asarray(laws.buoyant_weight(bead.volume, bead.density, fluid.density, g), dtype=float),
                      extra=ef, source=sp)


# ---------------------------------------------------------------------------------------
# Right-hand side: NumPy reference
# ---------------------------------------------------------------------------------------


def _normal_resistance_ref(hr):
    if hr < NORMAL_ASYMPTOTE_GAP:
        return laws.cox_brenner_normal_resistance(hr)
    return laws.brenner_normal_resistance(hr)


def rhs_ref(s, mode, sdir, P: WallParams, ds, aux) -> None:
    """Time derivative ``ds [9]`` of the state ``s = [x, v, ω]`` (m, m/s, rad/s) in ``mode``
    (NumPy; the readable definition of the kernel's :func:`_rhs`). ``aux`` [12] receives the
    normal reaction N [N], the friction force's magnitude [N], the friction force [3] [N]
    (in contact; rolling: the force that keeps the slip at zero), the velocity [3] and the
    angular velocity [3] the overdamped balance gives, and 1 where it slides (else 0).

    Overdamped (``P.overdamped``): the velocities are the solution of the force and torque
    balance with the resistances, ``ds[0:3] = v`` and ``ds[3:9] = 0``. Written with the rolling
    velocity ``r = a ω × n̂``, the tangential balance is the same 2 × 2 system for every
    direction in the wall plane, ``K [v; r] = [F_∥ + f; −f]``,
    ``K = [[A f_tt, −A f_tr], [−B f_rt, B f_rr]]``, ``A = 6πηa``, ``B = 8πηa``: free, f = 0;
    rolling, v = r and ``f = −B (f_rr − f_rt) v``; sliding (when that f exceeds μN), f = −μN F̂_∥
    (the slip then lies along F_∥). Normal: ``v_n = F_n / (A λ)`` free, 0 in contact."""
    a, n = P.radius, P.normal
    x, v, w = s[0:3], s[3:6], s[6:9]
    hr = max((n @ (x - P.point) - a) / a, 0.5 * P.gap)
    b, g = field_gradient_ref(P.source, x)
    mc = None if P.moment_coefficient <= 0.0 else P.moment_coefficient
    applied = P.weight + P.extra + bead_force_ref(b, g, P.saturation_moment, mc)
    v_n, w_n = (v @ n) * n, (w @ n) * n
    v_t, w_t = v - v_n, w - w_n
    lam = _normal_resistance_ref(hr)
    f_tt, f_rt, f_tr, f_rr = laws.gcb_parallel_resistances(hr)
    f_spin = laws.jeffery_spin_resistance(hr)
    c6 = 6.0 * PI * P.viscosity * a
    c8 = 8.0 * PI * P.viscosity * a * a
    force = applied - c6 * (lam * v_n + f_tt * v_t - f_tr * a * np.cross(w_t, n))
    torque = -c8 * (f_rr * a * w_t - f_rt * np.cross(n, v_t)) - c8 * a * f_spin * w_n
    aux[:] = 0.0
    if P.overdamped:
        _overdamped_ref(mode, P, applied, ds, aux, lam, (f_tt, f_rt, f_tr, f_rr))
        return
    if mode == FREE:
        dv, dw = force / P.mass, torque / P.inertia
    else:
        normal_force = -(force @ n)
        f_t = force + normal_force * n
        t_t = torque - (torque @ n) * n
        if mode == ROLLING:
            fr = ((a / P.inertia) * np.cross(t_t, n) - f_t / P.mass) / (1.0 / P.mass + a * a / P.inertia)
        else:
            slip = v_t - a * np.cross(w_t, n)
            sn = float(np.linalg.norm(slip))
            # the slip's direction; the step's initial direction where the slip is below the
            # floor or has turned against it (a reversal ends the step as an event)
            d = slip / sn if (sn > P.slip_floor and slip @ sdir > 0.0) else np.asarray(sdir)
            fr = -P.friction * normal_force * d
        dv = (f_t + fr) / P.mass
        dw = (torque - a * np.cross(n, fr)) / P.inertia
        aux[0], aux[1], aux[2:5] = normal_force, float(np.linalg.norm(fr)), fr
    ds[0:3], ds[3:6], ds[6:9] = v, dv, dw


def _overdamped_ref(mode, P, force, ds, aux, lam, res):
    """The overdamped velocities (docstring of :func:`rhs_ref`) from the applied force
    ``force`` [3] (weight, extra, magnetic; no drag)."""
    a, n = P.radius, P.normal
    f_tt, f_rt, f_tr, f_rr = res
    big_a, big_b = 6.0 * PI * P.viscosity * a, 8.0 * PI * P.viscosity * a
    f_n = force @ n
    f_t = force - f_n * n
    det = big_a * f_tt * big_b * f_rr - big_a * f_tr * big_b * f_rt
    fr = np.zeros(3)
    sliding = 0.0
    if mode == FREE:
        v_n = f_n / (big_a * lam)
        v_t = (big_b * f_rr) / det * f_t
        r = (big_b * f_rt) / det * f_t
    else:
        v_n = 0.0
        aux[0] = -f_n
        v_t = f_t / (big_a * (f_tt - f_tr) + big_b * (f_rr - f_rt))
        fr = -big_b * (f_rr - f_rt) * v_t
        r = v_t
        cap = P.friction * max(-f_n, 0.0)
        if float(np.linalg.norm(fr)) > cap:
            ft_norm = float(np.linalg.norm(f_t))
            fr = -cap * f_t / ft_norm if ft_norm > 0.0 else np.zeros(3)
            # K [v; r] = [F_∥ + f; −f]
            v_t = (big_b * f_rr * (f_t + fr) - big_a * f_tr * fr) / det
            r = (big_b * f_rt * (f_t + fr) - big_a * f_tt * fr) / det
            sliding = 1.0
        aux[1], aux[2:5] = float(np.linalg.norm(fr)), fr
    v = v_t + v_n * n
    w = np.cross(n, r) / a
    ds[0:3], ds[3:9] = v, 0.0
    aux[5:8], aux[8:11], aux[11] = v, w, sliding


# ---------------------------------------------------------------------------------------
# Right-hand side: compiled kernel
# ---------------------------------------------------------------------------------------

_brenner = jit_law(laws.brenner_normal_resistance)
_cox = jit_law(laws.cox_brenner_normal_resistance)
_gcb = jit_law(laws.gcb_parallel_resistances)
_jeffery = jit_law(laws.jeffery_spin_resistance)


@njit
def _overdamped(mode, P, f0, f1, f2, ds, aux, lam, f_tt, f_rt, f_tr, f_rr):
    """Compiled :func:`_overdamped_ref` (applied force ``(f0, f1, f2)`` [N])."""
    a = P.radius
    n0, n1, n2 = P.normal[0], P.normal[1], P.normal[2]
    big_a, big_b = 6.0 * PI * P.viscosity * a, 8.0 * PI * P.viscosity * a
    fn = f0 * n0 + f1 * n1 + f2 * n2
    ft0, ft1, ft2 = f0 - fn * n0, f1 - fn * n1, f2 - fn * n2
    det = big_a * f_tt * big_b * f_rr - big_a * f_tr * big_b * f_rt
    fr0, fr1, fr2 = 0.0, 0.0, 0.0
    sliding = 0.0
    if mode == FREE:
        vn = fn / (big_a * lam)
        cv, cr = big_b * f_rr / det, big_b * f_rt / det
        v0, v1, v2 = cv * ft0, cv * ft1, cv * ft2
        r0, r1, r2 = cr * ft0, cr * ft1, cr * ft2
    else:
        vn = 0.0
        aux[0] = -fn
        c = 1.0 / (big_a * (f_tt - f_tr) + big_b * (f_rr - f_rt))
        v0, v1, v2 = c * ft0, c * ft1, c * ft2
        q = -big_b * (f_rr - f_rt)
        fr0, fr1, fr2 = q * v0, q * v1, q * v2
        r0, r1, r2 = v0, v1, v2
        cap = P.friction * max(-fn, 0.0)
        if math.sqrt(fr0 * fr0 + fr1 * fr1 + fr2 * fr2) > cap:
            ftn = math.sqrt(ft0 * ft0 + ft1 * ft1 + ft2 * ft2)
            if ftn > 0.0:
                fr0, fr1, fr2 = -cap * ft0 / ftn, -cap * ft1 / ftn, -cap * ft2 / ftn
            else:
                fr0, fr1, fr2 = 0.0, 0.0, 0.0
            v0 = (big_b * f_rr * (ft0 + fr0) - big_a * f_tr * fr0) / det
            v1 = (big_b * f_rr * (ft1 + fr1) - big_a * f_tr * fr1) / det
            v2 = (big_b * f_rr * (ft2 + fr2) - big_a * f_tr * fr2) / det
            r0 = (big_b * f_rt * (ft0 + fr0) - big_a * f_tt * fr0) / det
            r1 = (big_b * f_rt * (ft1 + fr1) - big_a * f_tt * fr1) / det
            r2 = (big_b * f_rt * (ft2 + fr2) - big_a * f_tt * fr2) / det
            sliding = 1.0
        aux[1] = math.sqrt(fr0 * fr0 + fr1 * fr1 + fr2 * fr2)
        aux[2], aux[3], aux[4] = fr0, fr1, fr2
    ds[0], ds[1], ds[2] = v0 + vn * n0, v1 + vn * n1, v2 + vn * n2
    for k in range(3, 9):
        ds[k] = 0.0
    aux[5], aux[6], aux[7] = ds[0], ds[1], ds[2]
    # ω = n̂ × r / a
    aux[8] = (n1 * r2 - n2 * r1) / a
    aux[9] = (n2 * r0 - n0 * r2) / a
    aux[10] = (n0 * r1 - n1 * r0) / a
    aux[11] = sliding


@njit
def _rhs(s, mode, sdir, P, ds, aux):
    """Compiled :func:`rhs_ref` (component arithmetic)."""
    a = P.radius
    n0, n1, n2 = P.normal[0], P.normal[1], P.normal[2]
    h = (s[0] - P.point[0]) * n0 + (s[1] - P.point[1]) * n1 + (s[2] - P.point[2]) * n2 - a
    hr = max(h / a, 0.5 * P.gap)
    b = np.empty(3)
    g = np.empty((3, 3))
    fm = np.empty(3)
    field_gradient(P.source, s, b, g)
    bead_force(b, g, P.saturation_moment, P.moment_coefficient, fm)
    lam = _cox(hr) if hr < NORMAL_ASYMPTOTE_GAP else _brenner(hr)
    f_tt, f_rt, f_tr, f_rr = _gcb(hr)
    f_spin = _jeffery(hr)
    c6 = 6.0 * PI * P.viscosity * a
    c8 = 8.0 * PI * P.viscosity * a * a
    vn = s[3] * n0 + s[4] * n1 + s[5] * n2
    wn = s[6] * n0 + s[7] * n1 + s[8] * n2
    vt0, vt1, vt2 = s[3] - vn * n0, s[4] - vn * n1, s[5] - vn * n2
    wt0, wt1, wt2 = s[6] - wn * n0, s[7] - wn * n1, s[8] - wn * n2
    # ω_t × n̂ and n̂ × v_t
    wx0, wx1, wx2 = wt1 * n2 - wt2 * n1, wt2 * n0 - wt0 * n2, wt0 * n1 - wt1 * n0
    nv0, nv1, nv2 = n1 * vt2 - n2 * vt1, n2 * vt0 - n0 * vt2, n0 * vt1 - n1 * vt0
    f0 = P.weight[0] + P.extra[0] + fm[0] - c6 * (lam * vn * n0 + f_tt * vt0 - f_tr * a * wx0)
    f1 = P.weight[1] + P.extra[1] + fm[1] - c6 * (lam * vn * n1 + f_tt * vt1 - f_tr * a * wx1)
    f2 = P.weight[2] + P.extra[2] + fm[2] - c6 * (lam * vn * n2 + f_tt * vt2 - f_tr * a * wx2)
    t0 = -c8 * (f_rr * a * wt0 - f_rt * nv0) - c8 * a * f_spin * wn * n0
    t1 = -c8 * (f_rr * a * wt1 - f_rt * nv1) - c8 * a * f_spin * wn * n1
    t2 = -c8 * (f_rr * a * wt2 - f_rt * nv2) - c8 * a * f_spin * wn * n2
    for k in range(12):
        aux[k] = 0.0
    if P.overdamped:
        _overdamped(mode, P, P.weight[0] + P.extra[0] + fm[0], P.weight[1] + P.extra[1] + fm[1],
                    P.weight[2] + P.extra[2] + fm[2], ds, aux, lam, f_tt, f_rt, f_tr, f_rr)
        return
    ds[0], ds[1], ds[2] = s[3], s[4], s[5]
    if mode == FREE:
        ds[3], ds[4], ds[5] = f0 / P.mass, f1 / P.mass, f2 / P.mass
        ds[6], ds[7], ds[8] = t0 / P.inertia, t1 / P.inertia, t2 / P.inertia
        return
    nf = -(f0 * n0 + f1 * n1 + f2 * n2)
    ft0, ft1, ft2 = f0 + nf * n0, f1 + nf * n1, f2 + nf * n2
    tn = t0 * n0 + t1 * n1 + t2 * n2
    tt0, tt1, tt2 = t0 - tn * n0, t1 - tn * n1, t2 - tn * n2
    if mode == ROLLING:
        den = 1.0 / P.mass + a * a / P.inertia
        q = a / P.inertia
        fr0 = (q * (tt1 * n2 - tt2 * n1) - ft0 / P.mass) / den
        fr1 = (q * (tt2 * n0 - tt0 * n2) - ft1 / P.mass) / den
        fr2 = (q * (tt0 * n1 - tt1 * n0) - ft2 / P.mass) / den
    else:
        u0, u1, u2 = vt0 - a * wx0, vt1 - a * wx1, vt2 - a * wx2
        un = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        if un > P.slip_floor and u0 * sdir[0] + u1 * sdir[1] + u2 * sdir[2] > 0.0:
            d0, d1, d2 = u0 / un, u1 / un, u2 / un
        else:
            d0, d1, d2 = sdir[0], sdir[1], sdir[2]
        c = -P.friction * nf
        fr0, fr1, fr2 = c * d0, c * d1, c * d2
    ds[3], ds[4], ds[5] = (ft0 + fr0) / P.mass, (ft1 + fr1) / P.mass, (ft2 + fr2) / P.mass
    # torque of the friction at the contact point −a n̂: (−a n̂) × f
    ds[6] = (t0 - a * (n1 * fr2 - n2 * fr1)) / P.inertia
    ds[7] = (t1 - a * (n2 * fr0 - n0 * fr2)) / P.inertia
    ds[8] = (t2 - a * (n0 * fr1 - n1 * fr0)) / P.inertia
    aux[0] = nf
    aux[1] = math.sqrt(fr0 * fr0 + fr1 * fr1 + fr2 * fr2)
    aux[2], aux[3], aux[4] = fr0, fr1, fr2


# ---------------------------------------------------------------------------------------
# Integrator and events (one source, run by the kernel and by the twin)
# ---------------------------------------------------------------------------------------


def _slip(s, P, out):
    """Slip velocity ``u_s = v_∥ − a ω × n̂`` of the contact point into ``out [3]``; returns |u_s|."""
    n = P.normal
    vn = s[3] * n[0] + s[4] * n[1] + s[5] * n[2]
    w0, w1, w2 = s[6], s[7], s[8]
    out[0] = s[3] - vn * n[0] - P.radius * (w1 * n[2] - w2 * n[1])
    out[1] = s[4] - vn * n[1] - P.radius * (w2 * n[0] - w0 * n[2])
    out[2] = s[5] - vn * n[2] - P.radius * (w0 * n[1] - w1 * n[0])
    return math.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2])


def _gap_ratio(s, P):
    n = P.normal
    return ((s[0] - P.point[0]) * n[0] + (s[1] - P.point[1]) * n[1] + (s[2] - P.point[2]) * n[2]
            - P.radius) / P.radius


def _onto_wall(s, P, mode):
    """In contact: the gap back to h_c and the normal velocity to zero; rolling: the tangential
    state onto rolling, conserving ``m v_∥ + (I/a²) a ω × n̂`` (friction leaves it unchanged)."""
    if mode == FREE:
        return
    n, a = P.normal, P.radius
    dh = (_gap_ratio(s, P) - P.gap) * a
    vn = s[3] * n[0] + s[4] * n[1] + s[5] * n[2]
    for k in range(3):
        s[k] -= dh * n[k]
        s[3 + k] -= vn * n[k]
    if mode == ROLLING:
        w0, w1, w2 = s[6], s[7], s[8]
        wn = w0 * n[0] + w1 * n[1] + w2 * n[2]
        r = (w1 * n[2] - w2 * n[1], w2 * n[0] - w0 * n[2], w0 * n[1] - w1 * n[0])   # ω × n̂ (ω_n drops out)
        ii = P.inertia / (a * a)
        u = np.empty(3)
        for k in range(3):
            u[k] = (P.mass * s[3 + k] + ii * a * r[k]) / (P.mass + ii)
        # v_∥ = u, ω_∥ = n̂ × u / a (then a ω × n̂ = u), ω_n kept
        s[3], s[4], s[5] = u[0], u[1], u[2]
        s[6] = (n[1] * u[2] - n[2] * u[1]) / a + wn * n[0]
        s[7] = (n[2] * u[0] - n[0] * u[2]) / a + wn * n[1]
        s[8] = (n[0] * u[1] - n[1] * u[0]) / a + wn * n[2]


def _contact_mode(s, P, sdir, ds, aux, slip_tol):
    """The mode of a bead on the wall (its gap at h_c): free if the reaction would pull,
    rolling if there is no slip and the friction it needs is within μN, sliding otherwise
    (``sdir`` set to the slip's direction, or to the direction against the needed friction)."""
    _rhs(s, ROLLING, sdir, P, ds, aux)
    if aux[0] < 0.0:
        return FREE
    if P.overdamped:            # rolling or sliding is decided by the force balance itself
        return ROLLING
    u = np.empty(3)
    un = _slip(s, P, u)
    if un <= slip_tol:
        if aux[1] <= P.friction * aux[0]:
            return ROLLING
        for k in range(3):
            sdir[k] = -aux[2 + k] / aux[1]
        return SLIDING
    for k in range(3):
        sdir[k] = u[k] / un
    return SLIDING


#: Bogacki–Shampine 3(2): rows of A (stages 2–4; the 4th is the third-order solution, FSAL)
#: and the error weights b − b̂.
_BS_A = ((0.5, 0.0, 0.0), (0.0, 0.75, 0.0), (2.0 / 9.0, 1.0 / 3.0, 4.0 / 9.0))
_BS_E = (-5.0 / 72.0, 1.0 / 12.0, 1.0 / 9.0, -1.0 / 8.0)


def _step(s, k, hh, mode, sdir, P, out, aux, scale):
    """One Bogacki–Shampine step of size ``hh`` from ``s`` (``k[0]`` its derivative): the new
    state into ``out``, its derivative into ``k[3]`` and ``aux``; returns the error norm."""
    tmp = np.empty(9)
    for q in range(3):
        for i in range(9):
            acc = s[i]
            for r in range(q + 1):
                acc += _BS_A[q][r] * hh * k[r, i]
            tmp[i] = acc
        if q < 2:
            _rhs(tmp, mode, sdir, P, k[q + 1], aux)
    for i in range(9):
        out[i] = tmp[i]
    _rhs(out, mode, sdir, P, k[3], aux)
    err = 0.0
    for i in range(9):
        e = hh * (_BS_E[0] * k[0, i] + _BS_E[1] * k[1, i] + _BS_E[2] * k[2, i] + _BS_E[3] * k[3, i])
        err = max(err, abs(e) * scale[i])
    return err


def _violated(s0, s1, aux1, mode, sdir, P, slip_tol):
    """The event at the end ``s1`` of a step from ``s0`` in ``mode``: 0 none, 1 contact,
    2 lift-off, 3 rolling → sliding, 4 sliding → rolling."""
    if mode == FREE:
        return 1 if _gap_ratio(s1, P) < P.gap else 0
    if aux1[0] < 0.0:
        return 2
    if P.overdamped:
        return 0
    if mode == ROLLING:
        return 3 if aux1[1] > P.friction * aux1[0] * (1.0 + 1e-12) + 1e-300 else 0
    u0 = np.empty(3)
    u1 = np.empty(3)
    n0 = _slip(s0, P, u0)
    _slip(s1, P, u1)
    ref0, ref1, ref2 = (u0[0] / n0, u0[1] / n0, u0[2] / n0) if n0 > slip_tol else (sdir[0], sdir[1], sdir[2])
    return 4 if u1[0] * ref0 + u1[1] * ref1 + u1[2] * ref2 <= 0.0 else 0


def _drive(s, mode, sdir, P, integ, t_end, times, states, modes, counters):
    """Integrate ``s`` (in place) from 0 to ``t_end`` [s]; record each accepted step into
    ``times``/``states``/``modes``. ``counters``: accepted, rejected, events, records.
    Returns the number of records (−1: ``max_steps`` reached; −2: the bead reached the
    source's body, :func:`mrinav.nav.sources.clear_of`)."""
    scale = np.empty(9)
    for i in range(3):
        scale[i] = 1.0 / (integ.tolerance * integ.length_scale)
        scale[3 + i] = 1.0 / (integ.tolerance * integ.speed_scale)
        scale[6 + i] = integ.length_scale / (integ.tolerance * integ.speed_scale)
    slip_tol = SLIP_RTOL * integ.speed_scale
    k = np.empty((4, 9))
    new = np.empty(9)
    trial = np.empty(9)
    aux = np.empty(12)
    aux_t = np.empty(12)
    t = 0.0
    nrec = 0
    times[0] = 0.0
    for i in range(9):
        states[0, i] = s[i]
    modes[0] = mode
    nrec = 1
    h = min(integ.max_step, 1e-3 * t_end)
    while t < t_end:
        if nrec >= times.shape[0]:
            return -1
        hh = min(h, t_end - t)
        if (t_end - t) - hh < 1e-12 * t_end:
            hh = t_end - t
        if mode == SLIDING:     # the step starts along the current slip
            un = _slip(s, P, trial)
            if un > slip_tol:
                for i in range(3):
                    sdir[i] = trial[i] / un
        _rhs(s, mode, sdir, P, k[0], aux)
        while True:
            err = _step(s, k, hh, mode, sdir, P, new, aux, scale)
            fac = 5.0 if err <= 0.0 else min(5.0, max(0.2, 0.9 * err ** (-1.0 / 3.0)))
            if err <= 1.0 or hh <= 1e-14 * t_end:
                counters[0] += 1
                break
            counters[1] += 1
            hh = hh * fac
        h_next = min(hh * fac, integ.max_step)
        ev = _violated(s, new, aux, mode, sdir, P, slip_tol)
        if ev != 0:
            counters[2] += 1
            lo, hi = 0.0, 1.0
            for _ in range(EVENT_ITERATIONS):
                mid = 0.5 * (lo + hi)
                _step(s, k, hh * mid, mode, sdir, P, trial, aux_t, scale)
                if _violated(s, trial, aux_t, mode, sdir, P, slip_tol) != 0:
                    hi = mid
                else:
                    lo = mid
            _step(s, k, hh * hi, mode, sdir, P, new, aux, scale)
            ev = _violated(s, new, aux, mode, sdir, P, slip_tol)
            t += hh * hi
            for i in range(9):
                s[i] = new[i]
            if ev == 1:             # contact: onto the wall (inelastic), then rolling or sliding
                _onto_wall(s, P, SLIDING)
                mode = _contact_mode(s, P, sdir, k[1], aux, slip_tol)
            elif ev == 4:           # the slip reversed: onto rolling, which may at once slide again
                _onto_wall(s, P, ROLLING)
                mode = _contact_mode(s, P, sdir, k[1], aux, slip_tol)
            elif ev == 2:           # lift-off
                mode = FREE
            elif ev == 3:           # rolling needs more than μN: slip starts against the friction
                for i in range(3):
                    sdir[i] = -aux[2 + i] / aux[1]
                mode = SLIDING
            h_next = max(hh * hi, 1e-9 * t_end)
        else:
            t += hh
            for i in range(9):
                s[i] = new[i]
        _onto_wall(s, P, mode)
        rec_mode = mode
        if P.overdamped:        # the velocities of the balance at the new state
            _rhs(s, mode, sdir, P, k[1], aux)
            for i in range(6):
                s[3 + i] = aux[5 + i]
            if mode != FREE and aux[11] > 0.0:
                rec_mode = SLIDING
        times[nrec] = t
        for i in range(9):
            states[nrec, i] = s[i]
        modes[nrec] = rec_mode
        nrec += 1
        h = h_next
        if not clear_of(P.source, s, P.radius):     # the bead reached the source's body
            counters[3] = nrec
            return -2
    counters[3] = nrec
    return nrec


def _build(rhs):
    """The integrator functions bound to the right-hand side ``rhs`` (plain Python)."""
    env = dict(globals())
    env["_rhs"] = rhs
    out = {}
    for name in ("_contact_mode", "_step", "_violated", "_drive"):
        f = globals()[name]
        out[name] = types.FunctionType(f.__code__, env, f.__name__, f.__defaults__)
        env[name] = out[name]
    return out


_REF = _build(rhs_ref)


def _compiled():
    """The same integrator functions compiled, with the compiled right-hand side :func:`_rhs`."""
    env = dict(globals())
    env["_rhs"] = _rhs
    env["clear_of"] = clear_of_kernel
    out = {}
    for name in ("_slip", "_gap_ratio", "_onto_wall", "_contact_mode", "_step", "_violated", "_drive"):
        f = globals()[name]
        fn = types.FunctionType(f.__code__, env, f.__name__, f.__defaults__)
        fn.__qualname__ = f"bead_wall_kernel{name}"
        out[name] = njit(fn)
        env[name] = out[name]
    return out


_KERNEL: dict = {}


def _kernel(name):
    if not _KERNEL:
        _KERNEL.update(_compiled())
    return _KERNEL[name]


# ---------------------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------------------


class BeadWallRun(NamedTuple):
    """A run of the plant: every accepted step."""

    times: np.ndarray       #: [n] s
    positions: np.ndarray   #: [n, 3] m
    velocities: np.ndarray  #: [n, 3] m/s
    spins: np.ndarray       #: [n, 3] angular velocity, rad/s
    modes: np.ndarray       #: [n] FREE 0, ROLLING 1, SLIDING 2
    accepted: int           #: accepted steps
    rejected: int           #: rejected steps
    events: int             #: located events
    gap_ratios: np.ndarray  #: [n] gap h/a to the wall
    max_reynolds: float     #: largest particle Reynolds number ρ_f |v| 2a/η of the run (the
    #: resistances are Stokes-flow results: valid for Re ≲ 1)


def simulate(bead, duration: float, *, position, velocity=(0.0, 0.0, 0.0), spin=(0.0, 0.0, 0.0), fluid="water",
             wall=None, gravity=(0.0, 0.0, -G_ACC), source=None, extra_force=(0.0, 0.0, 0.0),
             tolerance: float = 1e-6, max_step: float | None = None, max_steps: int = 200_000,
             speed_scale: float | None = None, inertia: str = "auto", backend: str = "numba") -> BeadWallRun:
    """Move a bead near a wall for ``duration`` [s] (module docstring).

    ``bead``: :class:`Bead` or dict; ``position`` [3] m (at least the contact gap above the
    wall), ``velocity`` [3] m/s, ``spin`` [3] rad/s; ``fluid``: :func:`mrinav.fluids.fluid`
    spelling (default water at 20 °C); ``wall``: :class:`Wall` or dict (default the plane
    z = 0, fluid above); ``gravity`` [3] m/s² (tilt it for an incline); ``source``: a gradient
    source of :mod:`mrinav.nav.sources` (record or dict) or None; ``extra_force`` [3] N;
    A bead that reaches the source's body (a magnet, a coil) is refused after the run, naming
    the time. ``tolerance``: local error target (1e-12 to 1e-2) in units of the radius and of
    ``speed_scale`` [m/s] (default: from the initial speed and forces); ``max_step`` [s]
    (default duration/50); ``max_steps`` accepted steps at most; ``inertia``: ``"on"``
    (Newton–Euler), ``"off"`` (overdamped: the velocities of the force balance; the given
    velocity and spin are then ignored) or ``"auto"`` (off when the Stokes number
    ``τ U/a`` of the velocity relaxation time ``τ = (m + m_a)/(6πηa)`` at the speed scale U
    is below :data:`AUTO_STOKES`: the explicit steps would be bounded by τ, and by
    ``τ h/a`` near the wall); ``backend``: ``"numba"`` (compiled) or ``"numpy"`` (the
    reference twin, slow).
    """
    b = bead if isinstance(bead, Bead) else load(Bead, bead)
    fl = make_fluid(fluid)
    w = wall if isinstance(wall, Wall) else load(Wall, wall or {})
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0.0):
        raise ConfigError(f"duration = {duration!r}: allowed range (0, inf) s")
    lo, hi = TOLERANCE_RANGE
    if not (isinstance(tolerance, (int, float)) and lo <= tolerance <= hi):
        raise ConfigError(f"tolerance = {tolerance!r}: allowed range [{lo:g}, {hi:g}]")
    if inertia not in ("auto", "on", "off"):
        raise ConfigError(f"inertia = {inertia!r}: allowed auto, on, off")
    if backend not in ("numba", "numpy"):
        raise ConfigError(f"backend = {backend!r}: allowed numba, numpy")
    if not (isinstance(max_steps, int) and max_steps >= 1):
        raise ConfigError(f"max_steps = {max_steps!r}: allowed range [1, inf) (an integer)")
    max_step = duration / 50.0 if max_step is None else max_step
    if not (isinstance(max_step, (int, float)) and math.isfinite(max_step) and max_step > 0.0):
        raise ConfigError(f"max_step = {max_step!r}: allowed range (0, inf) s")
    s = np.zeros(9)
    for name, val, sl in (("position", position, slice(0, 3)), ("velocity", velocity, slice(3, 6)),
                          ("spin", spin, slice(6, 9))):
        arr = np.asarray(val, dtype=float)
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise ConfigError(f"{name} = {val!r}: expected 3 finite numbers")
        s[sl] = arr
    P = plant_params(b, fl, w, gravity, source, extra_force)
    hr = _gap_ratio(s, P)
    if hr < P.gap * (1.0 - 1e-9):
        raise ConfigError(f"position = {tuple(position)}: the bead's gap to the wall is {hr:.3g} radii; allowed "
                          f">= the contact gap {P.gap:g} radii")
    if speed_scale is None:
        bf, gf = field_gradient_ref(P.source, s[:3])
        mc = None if P.moment_coefficient <= 0.0 else P.moment_coefficient
        f0 = float(np.linalg.norm(P.weight + P.extra + bead_force_ref(bf, gf, P.saturation_moment, mc)))
        drift = f0 / (6.0 * PI * P.viscosity * P.radius)
        fall = math.sqrt(2.0 * f0 * P.radius / P.mass)
        speed_scale = max(float(np.linalg.norm(s[3:6])), P.radius * float(np.linalg.norm(s[6:9])),
                          min(drift, fall), P.radius / duration)
    elif not (isinstance(speed_scale, (int, float)) and math.isfinite(speed_scale) and speed_scale > 0.0):
        raise ConfigError(f"speed_scale = {speed_scale!r}: allowed range (0, inf) m/s")
    integ = Integrator(float(tolerance), float(P.radius), float(speed_scale), float(max_step), int(max_steps))
    tau = P.mass / (6.0 * PI * P.viscosity * P.radius)
    overdamped = inertia == "off" or (inertia == "auto" and tau * speed_scale / P.radius < AUTO_STOKES)
    P = P._replace(slip_floor=SLIP_RTOL * float(speed_scale), overdamped=bool(overdamped))
    fns = _REF if backend == "numpy" else {n: _kernel(n) for n in ("_contact_mode", "_drive")}
    sdir = np.zeros(3)
    mode = FREE
    if hr <= P.gap * (1.0 + 1e-9):
        _onto_wall(s, P, SLIDING)
        mode = fns["_contact_mode"](s, P, sdir, np.empty(9), np.empty(12), SLIP_RTOL * speed_scale)
        _onto_wall(s, P, mode)
    if overdamped:
        aux = np.empty(12)
        (rhs_ref if backend == "numpy" else _rhs)(s, mode, sdir, P, np.empty(9), aux)
        s[3:9] = aux[5:11]
    times = np.empty(max_steps + 1)
    states = np.empty((max_steps + 1, 9))
    modes = np.empty(max_steps + 1, dtype=np.int64)
    counters = np.zeros(4, dtype=np.int64)
    n = fns["_drive"](s, mode, sdir, P, integ, float(duration), times, states, modes, counters)
    if n == -1:
        raise ConfigError(f"max_steps = {max_steps}: reached before t = {duration:g} s (raise max_steps, or "
                          "loosen tolerance / max_step)")
    if n == -2:
        t_hit = float(times[int(counters[3]) - 1])
        raise ConfigError(f"source: the bead reaches the source's body at t = {t_hit:.6g} s (the plant does not "
                          "model that contact; shorten duration or move the source)")
    st = states[:n]
    gaps = ((st[:, :3] - P.point) @ P.normal - P.radius) / P.radius
    return BeadWallRun(times=times[:n].copy(), positions=st[:, :3].copy(), velocities=st[:, 3:6].copy(),
                       spins=st[:, 6:9].copy(), modes=modes[:n].copy(), accepted=int(counters[0]),
                       rejected=int(counters[1]), events=int(counters[2]), gap_ratios=gaps,
                       max_reynolds=float(laws.particle_reynolds(np.max(np.linalg.norm(st[:, 3:6], axis=1)),
                                                                 P.radius, fl.density, fl.viscosity)))
