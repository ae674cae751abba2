"""The navigated body: agglomerates carried by the flow and pushed by the MRI gradients.

A :class:`Body` is a rigid agglomerate reduced to what its motion depends on: particle count,
magnetic volume ``V_m``, solid volume and density, hydrodynamic radius ``a_h`` and the
saturation magnetisation ``M_s`` of its magnetic phase. It comes from a preset
(:data:`BODIES`), from :func:`compact_agglomerate`, or from a simulator result through
:func:`body_from_agglomerate` (which uses :func:`mrinav.analysis.agglomerate_properties`).

The dynamics (forces, motion, the compiled kernels and their NumPy twin) are in
:mod:`mrinav.nav.dynamics`; the bridge from simulator results to bodies in
:mod:`mrinav.nav.bridge`.

Preset names follow one convention: the kind, then the **diameter** (``agglomerate_300um``
is a compact agglomerate 300 µm across, hydrodynamic radius 150 µm; ``bead_200nm`` a bead
200 nm across). The names used before (radius-named ``agglomerate_150um``,
``agglomerate_50um``) are accepted by :func:`body` with a deprecation warning.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from pydantic import Field

from mrinav import laws
from mrinav.config import ConfigError, Quantity, Record, load
from mrinav.nav.scanner import (burst_gradients, command_amplitude, heat_of_load, pulse_impulse, sustained_gradient,
                                trapezoid_ramp)
from mrinav.constants import BLOOD, COMPOSITE_50, G_ACC, MAGNETITE, MATERIALS, Fluid, Material

PI = math.pi


class Body(Record):
    """One agglomerate as the navigation sees it. SI units."""

    name: str = "custom"
    """Preset or description."""
    n_particles: int = Field(1, ge=1)
    """Number of primary particles."""
    hydrodynamic_radius: Quantity = Field(..., gt=0.0, le=0.1)
    """Equivalent Stokes radius a_h [m] (drag 6πη a_h U)."""
    solid_volume: Quantity = Field(..., gt=0.0)
    """Volume of solid (particle) material V_s [m³]."""
    magnetic_volume: Quantity = Field(..., gt=0.0)
    """Magnetic volume V_m [m³] (solid volume × magnetic fraction)."""
    particle_density: Quantity = Field(COMPOSITE_50.density, gt=0.0, le=3e4)
    """Density of the solid material ρ_s [kg/m³]."""
    saturation_magnetization: Quantity = Field(MAGNETITE.saturation_magnetization, gt=0.0, le=2e6)
    """M_s of the magnetic phase [A/m]."""
    drag_along_field: float = Field(1.0, gt=0.0, le=10.0)
    """Drag of motion along B0 over the orientation-averaged drag ``6πη a_h`` [-] (1: an
    isotropic body; a chain held along B0 moves more easily along it, < 1)."""
    drag_across_field: float = Field(1.0, gt=0.0, le=10.0)
    """Drag of motion across B0 over ``6πη a_h`` [-] (a chain along B0: > 1)."""
    source: str = ""
    """Where the numbers come from."""

    @property
    def hydrodynamic_volume(self) -> float:
        """Volume of the hydrodynamic sphere (4/3)π a_h³ [m³] (≥ the solid volume)."""
        return max(4.0 / 3.0 * PI * self.hydrodynamic_radius**3, self.solid_volume)

    @property
    def moment(self) -> float:
        """Saturated magnetic moment M_s V_m [A·m²]."""
        return self.saturation_magnetization * self.magnetic_volume

    def mass(self, fluid: Fluid = BLOOD) -> float:
        """Mass of solid plus entrained fluid in the hydrodynamic sphere [kg]."""
        return self.solid_volume * self.particle_density + (self.hydrodynamic_volume - self.solid_volume) * fluid.density

    def effective_mass(self, fluid: Fluid = BLOOD) -> float:
        """Mass plus added mass ρ_f V_h / 2 [kg] (inertial mode)."""
        return self.mass(fluid) + 0.5 * fluid.density * self.hydrodynamic_volume


def compact_agglomerate(hydrodynamic_radius: float, particle_radius: float = 100e-9,
                        material: Material = COMPOSITE_50, packing: float = 0.6,
                        name: str | None = None) -> Body:
    """A compact (spherical) agglomerate of equal beads at solid fraction ``packing``.

    ``V_s = packing · (4/3)π a_h³``, ``N = V_s / ((4/3)π a³)``, ``V_m = φ V_s`` with φ the
    material's magnetic fraction. 0.6 is near random close packing of spheres (0.64).
    """
    if not 0.0 < packing <= 0.74:
        raise ConfigError(f"packing = {packing}: allowed range (0, 0.74]")
    vh = 4.0 / 3.0 * PI * hydrodynamic_radius**3
    vs = packing * vh
    n = max(1, int(round(vs / (4.0 / 3.0 * PI * particle_radius**3))))
    return Body(name=name or f"compact_{2 * hydrodynamic_radius * 1e6:g}um", n_particles=n,
                hydrodynamic_radius=hydrodynamic_radius, solid_volume=vs,
                magnetic_volume=material.magnetic_fraction * vs, particle_density=material.density,
                saturation_magnetization=material.saturation_magnetization,
                source=f"compact agglomerate of {material.name} beads (radius {particle_radius:g} m), packing {packing:g}")


def single_bead(radius: float, material: Material = COMPOSITE_50, name: str | None = None) -> Body:
    """One bead of ``material`` (the steerability analysis' particle)."""
    v = 4.0 / 3.0 * PI * radius**3
    return Body(name=name or f"bead_{2 * radius * 1e9:g}nm", n_particles=1, hydrodynamic_radius=radius,
                solid_volume=v, magnetic_volume=material.magnetic_fraction * v, particle_density=material.density,
                saturation_magnetization=material.saturation_magnetization,
                source=f"single {material.name} bead")


#: Presets, named by diameter: a compact agglomerate 300 µm across (hydrodynamic radius
#: 150 µm) of 200 nm composite beads (the size at which a clinical gradient can steer
#: across a slow millimetre vessel, see :func:`feasibility`), one 100 µm across, and a
#: single 200 nm composite bead (the source paper's particle).
BODIES: dict[str, Body] = {
    "agglomerate_300um": compact_agglomerate(150e-6, name="agglomerate_300um"),
    "agglomerate_100um": compact_agglomerate(50e-6, name="agglomerate_100um"),
    "bead_200nm": single_bead(100e-9, name="bead_200nm"),
}
#: Former, radius-based preset names and the presets they denote.
DEPRECATED_NAMES = {"agglomerate_150um": "agglomerate_300um", "agglomerate_50um": "agglomerate_100um"}


def body(name_or_record, **overrides) -> Body:
    """A :class:`Body` from a preset name, a dict or a record."""
    if isinstance(name_or_record, str):
        if name_or_record in DEPRECATED_NAMES:
            new = DEPRECATED_NAMES[name_or_record]
            warnings.warn(f"body preset {name_or_record!r} is now named {new!r} (presets are named by "
                          f"diameter)", DeprecationWarning, stacklevel=2)
            name_or_record = new
        if name_or_record not in BODIES:
            raise ConfigError(f"body = {name_or_record!r}: allowed {', '.join(BODIES)}")
        name_or_record = BODIES[name_or_record]
    return load(Body, name_or_record, **overrides)


# ---------------------------------------------------------------------------------------
# Speeds, the steerability numbers and the plan
# ---------------------------------------------------------------------------------------


def relative_speed(force, b: Body, vessel_radius, fluid: Fluid = BLOOD, wall: bool = True,
                   finite_re: bool = True, iterations: int = 30):
    """Speed relative to the fluid [m/s] under a steady force [N] (vectorised).

    Solves ``|F| = 6πη a_h U f(Re) / W(λ, Re)`` by fixed-point iteration on ``Re``.
    """
    a = b.hydrodynamic_radius
    lam = a / np.asarray(vessel_radius, dtype=float)
    f = np.asarray(force, dtype=float)
    u = f / laws.stokes_drag(1.0, a, fluid.viscosity)
    u0 = u.copy() if np.ndim(u) else u
    for _ in range(iterations):
        re = laws.particle_reynolds(u, a, fluid.density, fluid.viscosity)
        w = laws.wall_factor_kdf(lam, re) if wall else 1.0
        c = laws.drag_correction(re) if finite_re else 1.0
        u = u0 * w / c
    return u


def feasibility(b: Body, tree, flow, scanner, route: list[int], fluid: Fluid = BLOOD) -> dict:
    """Whether steering along ``route`` is physically possible (docs/physics.md §4).

    For each bifurcation on the route the body must cross the parent's lumen, about one
    radius ``R``, to the target side of the flow divider within the parent's transit time
    ``L/v̄``, while the magnet acts only a fraction ``D`` of the time. The lateral speed is
    ``v = relative_speed(V_m M_s G_eff)`` with ``G_eff`` the largest gradient the scanner can
    sustain (peak, capped by the RMS limit ``G_rms/√D``, reduced by the ramps). The ratio
    ``v · D · (L/v̄) / R`` > 1 means feasible.

    Returns a JSON-ready dict with per-junction numbers and ``feasible`` (all ratios > 1).
    """
    sp = scanner.params()
    d = sp.duty_cycle
    g_sus = float(sustained_gradient(sp.max_gradient, sp.rms_gradient, d))
    tp = d * sp.repetition_time
    g_eff = float(pulse_impulse(g_sus, trapezoid_ramp(g_sus, sp.slew_rate, tp), tp)) / tp
    f_m = laws.gradient_force(b.magnetic_volume, b.saturation_magnetization, g_eff)
    rows = []
    for s in route[:-1]:
        r, length, vbar = float(tree.radii[s]), float(tree.lengths[s]), float(flow.mean_speeds[s])
        v = float(relative_speed(f_m, b, r, fluid))
        transit = length / vbar
        lateral = v * d * transit
        rows.append({"segment": int(s), "radius_m": r, "length_m": length, "mean_speed_m_s": vbar,
                     "transit_time_s": transit, "lateral_speed_m_s": v, "lateral_travel_m": lateral,
                     "ratio": lateral / r,
                     "lambda": b.hydrodynamic_radius / r,
                     "particle_reynolds": float(laws.particle_reynolds(v, b.hydrodynamic_radius, fluid.density,
                                                                        fluid.viscosity))})
    return {"effective_gradient_T_per_m": g_eff, "magnetic_force_N": f_m, "junctions": rows,
            "min_ratio": min((r["ratio"] for r in rows), default=float("inf")),
            "feasible": all(r["ratio"] > 1.0 for r in rows)}


def _start_grid(dim: int, half_width: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic equal-weight points of the start distribution: uniform on
    ``[−h, h]`` (2-D) or in the disc of radius ``h`` (3-D, a polar grid equal in area);
    returns (offset along the divider normal, offset normal to it) [m]."""
    if dim == 2:
        u = (np.arange(n) + 0.5) / n
        return (2.0 * u - 1.0) * half_width, np.zeros(n)
    m = max(2, int(round(math.sqrt(n))))
    rr = half_width * np.sqrt((np.arange(m) + 0.5) / m)
    th = 2.0 * math.pi * (np.arange(2 * m) + 0.5) / (2 * m)
    r2, t2 = np.meshgrid(rr, th, indexing="ij")
    return (r2 * np.cos(t2)).ravel(), (r2 * np.sin(t2)).ravel()


def crossing_bound(b: Body, tree, flow, scanner, route: list[int], *, start_axial: float = 0.0,
                   start_spread: float = 1.0, heat_loads=(0.0,), fluid: Fluid = BLOOD, n_starts: int = 201,
                   substeps: int = 8, max_cycles: int = 20_000) -> dict:
    """The share of a rung's starts from which the body can reach the target side of the
    first divider on ``route`` before its junction (docs/physics.md §4), for the rung's own
    start distribution and coil-heat state: an upper bound on success.

    The start: ``start_axial`` [m] along the root, the lateral offset uniform in the segment
    (2-D) or disc (3-D) of radius ``start_spread · (R − a_h)`` (as the environment draws it).
    From each start the body is pushed at the full playable command toward the target side
    — the scanner's burst from the heat average ``load · G_rms²`` (``heat_loads``: the rung's
    heat states, each weighted equally; :func:`mrinav.nav.scanner.burst_gradients`), which
    from a cool coil stays at the full command before the heat limit derates it to the
    sustained level — while the flow carries it axially at the local Poiseuille speed
    ``2 v̄ (1 − ξ²)`` (the body centre held within ``R − a_h`` of the axis). A start counts as
    reachable if the body is on the target side (the divider plane of
    :func:`mrinav.nav.vessels.divider_geometry`) when it reaches the junction. Pushing at full
    toward the target side from the true start is the best a controller can do for this
    crossing (up to the axial speed along the path), so the share approximates an upper
    bound (within the simplifications below, not a strict one); the
    zero command's share (``chance``) is the lower reference. Not modelled: the flow's
    pulsation (mean flow), the Faxén correction and the imaging latency (the controller is
    granted the true start). Later junctions: the same push from anywhere in the child's
    lumen (``later``: share of entry positions, from the coolest heat state).

    Returns a JSON-ready dict: ``junction``, ``reachable`` (share over starts and heat
    states), ``reachable_by_heat`` ``{load: share}``, ``chance``, ``target_offset_m`` (the
    divider's offset toward the target side), ``start_half_width_m``, ``burst_travel_m`` (the
    lateral travel of a push from the axis at the coolest heat, axial speed v̄),
    ``later`` ``[{junction, reachable}]``.
    """
    from mrinav.nav.vessels import divider_geometry

    sp = scanner.params()
    tr, tp = sp.repetition_time, sp.duty_cycle * sp.repetition_time
    amp = float(command_amplitude(sp.max_gradient, sp.slew_rate, tp))
    dv = divider_geometry(tree, flow)
    a = b.hydrodynamic_radius
    loads = [float(x) for x in heat_loads]

    def lateral_speeds(seg: int, load: float, cycles: int) -> np.ndarray:
        g = burst_gradients(heat_of_load(load, sp.rms_gradient), sp, cycles, amp)
        f = laws.gradient_force(b.magnetic_volume, b.saturation_magnetization, g)
        return np.asarray(relative_speed(f, b, float(tree.radii[seg]), fluid), dtype=float)

    def reach(seg: int, child: int, x0: float, s0: np.ndarray, z0: np.ndarray, load: float | None) -> np.ndarray:
        r, length, vbar = float(tree.radii[seg]), float(tree.lengths[seg]), float(flow.mean_speeds[seg])
        sgn = 1.0 if child == int(tree.children[seg, 0]) else -1.0
        c_t = sgn * float(dv.offset[seg])
        free = max(r - a, 0.0)
        s, x = s0.astype(float).copy(), np.full(s0.shape, float(x0))
        done = x >= length
        fin = s.copy()
        # cycles until the slowest body (centre at R − a_h from the axis) reaches the junction
        slow = 2.0 * vbar * max(1.0 - (free / r) ** 2, 1e-9)
        n = int(min(max_cycles, math.ceil(max(length - x0, 0.0) / (slow * tr)) + 1))
        v = lateral_speeds(seg, load, n) if load is not None else np.zeros(n)
        h = tr / substeps
        for j in range(n):
            for _ in range(substeps):
                xi2 = (s * s + z0 * z0) / (r * r)
                x = x + 2.0 * vbar * np.maximum(1.0 - xi2, 0.0) * h
                s = np.minimum(s + v[j] * tp / substeps, free)
                now = (~done) & (x >= length)
                fin[now] = s[now]
                done |= now
            if done.all():
                break
        fin[~done] = s[~done]
        return fin > c_t

    root, child = int(route[0]), int(route[1])
    r0 = float(tree.radii[root])
    half = float(start_spread) * max(r0 - a, 0.0)
    s0, z0 = _start_grid(tree.dim, half, int(n_starts))
    by_heat = {ld: float(np.mean(reach(root, child, start_axial, s0, z0, ld))) for ld in loads}
    chance = float(np.mean(reach(root, child, start_axial, s0, z0, None)))
    sgn = 1.0 if child == int(tree.children[root, 0]) else -1.0
    transit = (float(tree.lengths[root]) - start_axial) / float(flow.mean_speeds[root])
    n_tr = max(1, int(math.ceil(transit / tr)))
    travel = float(np.sum(lateral_speeds(root, min(loads), n_tr)) * tp)
    later = []
    for seg, nxt in zip(route[1:-1], route[2:]):
        rs = float(tree.radii[seg])
        e0, ez = _start_grid(tree.dim, max(rs - a, 0.0), int(n_starts))
        later.append({"junction": int(seg), "reachable": float(np.mean(reach(int(seg), int(nxt), 0.0, e0, ez,
                                                                                min(loads))))})
    return {"junction": root, "reachable": float(np.mean(list(by_heat.values()))), "reachable_by_heat": by_heat,
            "chance": chance, "target_offset_m": sgn * float(dv.offset[root]), "start_half_width_m": half,
            "burst_travel_m": travel, "heat_loads": loads, "later": later}


def default_gravity(dim: int) -> np.ndarray:
    """Gravity vector [m/s²]: −z in 3-D; in 2-D the tree lies in a horizontal plane (zero
    in-plane component; the weight presses the body on the lower wall, not modelled)."""
    g = np.zeros(dim)
    if dim == 3:
        g[2] = -G_ACC
    return g


def material_preset(name: str) -> Material:
    """A material preset by name (:data:`mrinav.constants.MATERIALS`)."""
    if name not in MATERIALS:
        raise ConfigError(f"material = {name!r}: allowed {', '.join(MATERIALS)}")
    return MATERIALS[name]
