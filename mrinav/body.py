"""The navigated body: agglomerates carried by the flow and pushed by the MRI gradients.

A :class:`Body` is a rigid agglomerate reduced to what its motion depends on: particle count,
magnetic volume ``V_m``, solid volume and density, hydrodynamic radius ``a_h`` and the
saturation magnetisation ``M_s`` of its magnetic phase. It comes from a preset
(:data:`BODIES`), from :func:`compact_agglomerate`, or from a simulator result through
:func:`body_from_agglomerate` (which uses :func:`mrinav.analysis.agglomerate_properties`).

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
added mass ``ρ_f V_h/2``, integrated semi-implicitly so any step is stable); :func:`plan`
decides from the velocity relaxation time against the sub-step and says why.

Segments and junctions: a body belongs to one segment; when its axial coordinate passes the
segment end it enters the child on its side of the flow divider
(:func:`mrinav.vessels.divider_geometry`); passing a leaf's end it leaves the tree
(status 1) and stops. Moving upstream behind the parent's end returns it to the parent.

Kernels are batched over environments ``B`` and bodies ``nb`` (:func:`advance_cycle`);
:func:`advance_cycle_ref` is the NumPy reference twin the tests compare against.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from . import laws
from .config import ConfigError, Quantity, Record, load
from .constants import BLOOD, COMPOSITE_50, G_ACC, MAGNETITE, MATERIALS, MU0, Fluid, Material
from .mri import jit_law, njit, njit_kernel, pulse_integral, pulse_integral_ref, refresh_cache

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
    return Body(name=name or f"compact_{hydrodynamic_radius * 1e6:g}um", n_particles=n,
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


def body_from_agglomerate(positions, radii, magnetic_volumes, material: Material = COMPOSITE_50,
                          name: str = "simulated", hydrodynamics: str = "auto", field_direction=None) -> Body:
    """A :class:`Body` from a simulator configuration (one agglomerate's spheres).

    Uses :func:`mrinav.analysis.agglomerate_properties`: summed solid and magnetic volumes
    and the hydrodynamic radius by ``hydrodynamics``:

    - ``"rpy"``: the rigid body's orientation-averaged mobility with Rotne–Prager–Yamakawa
      interactions between its spheres (O(N³));
    - ``"kirkwood"``: the Kirkwood–Riseman (pre-averaged) formula, O(N²);
    - ``"auto"`` (default): ``rpy`` up to :data:`RPY_MAX_SPHERES` spheres, else ``kirkwood``.

    With ``field_direction`` (the direction of B0 in the frame of ``positions``, which the
    agglomerate keeps in the scanner) and the RPY method (``auto`` resolving to Kirkwood for
    a large body leaves it isotropic), the drag factors along and across
    B0 come from the rigid body's mobility tensor ``μ``: ``drag_along_field = a_∥/a_h`` with
    ``a_∥ = 1/(6πη b̂·μ·b̂)`` and ``drag_across_field = a_⊥/a_h`` with
    ``a_⊥ = 2/(6πη tr[(I − b̂b̂) μ])``; without it the body is isotropic.

    Against a rigid DEM run of the same agglomerate over a vessel segment
    (:mod:`mrinav.bench_reduced`), the RPY radius reproduces a compact 13-sphere cluster's
    lateral drift to 0.1 %; Kirkwood's is 8 % smaller and overestimates the drift by 8 %.
    """
    from .analysis import _as_positions, _as_radii, agglomerate_properties

    if hydrodynamics not in ("auto", "rpy", "kirkwood"):
        raise ConfigError(f"hydrodynamics = {hydrodynamics!r}: allowed auto, rpy, kirkwood")
    if field_direction is not None and hydrodynamics == "kirkwood":
        raise ConfigError("field_direction needs hydrodynamics = 'rpy' or 'auto' (got 'kirkwood')")
    p = _as_positions(positions)
    if hydrodynamics == "auto":
        hydrodynamics = "rpy" if len(p) <= RPY_MAX_SPHERES else "kirkwood"
    anisotropic = field_direction is not None and hydrodynamics == "rpy"
    # the RPY radius comes from the mobility tensor below when it is needed anyway
    props = agglomerate_properties(p, radii, magnetic_volumes,
                                   hydrodynamics="kirkwood" if anisotropic else hydrodynamics)
    a_h = props.hydrodynamic_radius
    k_par = k_perp = 1.0
    if anisotropic:
        from .dem.rigid import rigid_mobility

        bh = np.asarray(field_direction, dtype=float).reshape(-1)
        if bh.shape != (3,) or not np.isfinite(bh).all() or np.linalg.norm(bh) == 0:
            raise ConfigError(f"field_direction = {field_direction!r}: allowed a non-zero 3-vector")
        bh = bh / np.linalg.norm(bh)
        mu = rigid_mobility(p, _as_radii(radii, len(p)), 1.0)
        a_h = 3.0 / (6.0 * PI * float(np.trace(mu)))          # = hydrodynamic_radius(method="rpy")
        a_par = 1.0 / (6.0 * PI * float(bh @ mu @ bh))
        a_perp = 2.0 / (6.0 * PI * float(np.trace(mu) - bh @ mu @ bh))
        k_par, k_perp = a_par / a_h, a_perp / a_h
        if abs(k_par - k_perp) < 1e-9 * k_par:   # isotropic to rounding (e.g. a cubic cluster)
            k_par = k_perp = 1.0
    return Body(name=name, n_particles=props.n_particles, hydrodynamic_radius=a_h,
                solid_volume=props.volume, magnetic_volume=props.magnetic_volume,
                particle_density=material.density, saturation_magnetization=material.saturation_magnetization,
                drag_along_field=k_par, drag_across_field=k_perp,
                source=f"mrinav.analysis.agglomerate_properties of a simulator result ({hydrodynamics} radius"
                       + (", drag factors about B0)" if anisotropic else ")"))


def bodies_from_run(run_dir, count: int = 1, min_size: int = 1, frame: int = -1,
                    hydrodynamics: str = "auto", anisotropic: bool = True) -> list[Body]:
    """Navigated bodies from a ``mrinav simulate`` output directory (its ``trajectory.npz``).

    The ``count`` largest agglomerates (bonded clusters of at least ``min_size`` spheres,
    :func:`mrinav.analysis.clusters`) of frame ``frame`` (default: the last), each through
    :func:`body_from_agglomerate` with the scene's material; with ``anisotropic`` and the RPY
    method, their drag factors about the scene's B0 direction (agglomerates keep it).

    Raises
    ------
    ConfigError
        No ``trajectory.npz`` in ``run_dir``, or fewer agglomerates than asked for.
    """
    import json
    from pathlib import Path

    from .analysis import clusters
    from .dem.scene import load_scene
    from .dem.scene import material as scene_material

    path = Path(run_dir) / "trajectory.npz"
    if not path.exists():
        raise ConfigError(f"run_dir = {str(run_dir)!r}: no trajectory.npz there (the output of mrinav simulate)")
    with np.load(path) as d:
        pos = d["positions"][frame]
        radii = d["radii"]
        vm = d["magnetic_volume"]
        scene = load_scene(json.loads(str(d["scene_json"])))
    mat = scene_material(scene)
    labels = clusters(pos, radii)
    groups = sorted((np.flatnonzero(labels == g) for g in np.unique(labels)), key=lambda m: (-len(m), int(m[0])))
    groups = [m for m in groups if len(m) >= min_size]
    if len(groups) < count:
        raise ConfigError(f"count = {count}: the run has {len(groups)} agglomerates of at least {min_size} spheres")
    b0 = np.asarray(scene.field.B0, dtype=float)
    fd = b0 if (anisotropic and hydrodynamics != "kirkwood" and np.linalg.norm(b0) > 0) else None
    out = []
    for k, m in enumerate(groups[:count]):
        b = body_from_agglomerate(pos[m], radii[m], vm[m], mat, name=f"{scene.name} agglomerate {k} ({len(m)} spheres)",
                                  hydrodynamics=hydrodynamics, field_direction=fd)
        out.append(load(Body, b, source=f"{path} frame {frame}: " + b.source))
    return out


#: Largest agglomerate (spheres) whose radius ``body_from_agglomerate`` computes by RPY by
#: default (a dense (3N + 6)² solve: 1.4 s at 1000 spheres, 0.05 s at 300, on this machine).
RPY_MAX_SPHERES = 1000


#: Presets: a 150 µm compact agglomerate of 200 nm composite beads (the size at which a
#: clinical gradient can steer across a slow millimetre vessel, see :func:`feasibility`),
#: a 50 µm one, and a single 200 nm composite bead (the source paper's particle).
BODIES: dict[str, Body] = {
    "agglomerate_150um": compact_agglomerate(150e-6, name="agglomerate_150um"),
    "agglomerate_50um": compact_agglomerate(50e-6, name="agglomerate_50um"),
    "bead_200nm": single_bead(100e-9, name="bead_200nm"),
}


def body(name_or_record, **overrides) -> Body:
    """A :class:`Body` from a preset name, a dict or a record."""
    if isinstance(name_or_record, str):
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
    """Whether steering along ``route`` is physically possible (PHYSICS.md §4).

    For each bifurcation on the route the body must cross the parent's lumen, about one
    radius ``R``, to the target side of the flow divider within the parent's transit time
    ``L/v̄``, while the magnet acts only a fraction ``D`` of the time. The lateral speed is
    ``v = relative_speed(V_m M_s G_eff)`` with ``G_eff`` the largest gradient the scanner can
    sustain (peak, capped by the RMS limit ``G_rms/√D``, reduced by the ramps). The ratio
    ``v · D · (L/v̄) / R`` > 1 means feasible.

    Returns a JSON-ready dict with per-junction numbers and ``feasible`` (all ratios > 1).
    """
    d, tr = scanner.duty_cycle, scanner.repetition_time
    g_sus = min(scanner.max_gradient, scanner.rms_gradient / math.sqrt(d))
    tp = d * tr
    t_r = min(g_sus / scanner.slew_rate, tp / 2)
    g_eff = g_sus * (tp - t_r) / tp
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


#: Layout of the per-body parameter rows the kernels take (:func:`body_params`).
BODY_FIELDS = ("hydrodynamic_radius", "moment", "buoyant_mass", "effective_mass", "drag_along_field",
               "drag_across_field")
#: Layout of the physics vector (:func:`plan`).
PHYS_FIELDS = ("viscosity", "fluid_density", "pulsatility", "frequency", "inertial", "finite_re", "wall",
               "faxen", "pipe", "dipole_cutoff")


def body_params(bodies: list[Body], fluid: Fluid = BLOOD) -> np.ndarray:
    """[nb, 6] float64 rows: a_h [m], moment M_s V_m [A·m²], V_s(ρ_s−ρ_f) [kg], m_eff [kg], and
    the drag factors along and across B0 [-] (:data:`BODY_FIELDS`)."""
    return np.array([[b.hydrodynamic_radius, b.moment, b.solid_volume * (b.particle_density - fluid.density),
                      b.effective_mass(fluid), b.drag_along_field, b.drag_across_field] for b in bodies],
                    dtype=float)


def plan(bodies: list[Body], tree, flow, scanner, fluid: Fluid = BLOOD, substeps: int = 3,
         dipole_tolerance: float = 1e-3, inertial: bool | None = None) -> dict:
    """Decide which terms and approximations the body model uses, each with a reason.

    Returns ``{"phys": float array (PHYS_FIELDS), "reasons": {term: text}}``.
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
    phys = np.array([fluid.viscosity, fluid.density, flow.pulsatility, flow.frequency, float(inertial),
                     float(finite_re), float(wall), 1.0, 1.0 if tree.cross_section == "pipe" else 0.0, cutoff])
    return {"phys": phys, "reasons": reasons}


# ---------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------
#
# With numba's reference-counting runtime every view (``pos[b]``) and every array argument
# of a compiled call that is not inlined costs an atomic increment and decrement, executed
# per body and sub-step (about half of a sub-step's time, measured). The kernels here are
# compiled without it (:data:`mrinav.mri.njit_kernel`; scratch comes from the caller), index
# the state as ``pos[b, i, k]`` and advance one environment at a time.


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
    if phys[8] > 0.5:
        return _pipe_speed(xi, 0.0, vm, 2.0) + phys[7] * _faxen_pipe(vm, lam)
    return _chan_speed(xi, vm, 2.0) + phys[7] * _faxen_chan(vm, lam)


@njit_kernel
def _pulse_factor(t, phys):
    """Quasi-steady pulsatile factor of the mean flow at time ``t`` [s] (1 if steady)."""
    return 1.0 + phys[2] * math.sin(2.0 * PI * phys[3] * t) if phys[2] != 0.0 else 1.0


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
    re = _reynolds(speed, a, phys[1], phys[0])
    lre = math.log(re) if re > 0.0 else -math.inf   # exp(y · −inf) = 0 = 0^y
    f = _finite_re_factor(re, lre) if phys[5] > 0.5 else 1.0
    w = _kdf_factor(lre, lam) if phys[6] > 0.5 else 1.0
    return _stokes(1.0, a, phys[0]) * f / w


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


def wall_table(bodyp: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """KDF wall factor W(λ = a_i/R_s, Re) and dW/d(ln Re) of every body ``i`` in every
    segment ``s`` at the table's nodes: ``[nb, nseg, WALL_TABLE_N, 2]`` (from
    :func:`laws.wall_factor_kdf`; the derivative by central differences, step 1e-5)."""
    x = WALL_TABLE_X0 + _WT_DX * np.arange(WALL_TABLE_N)
    lam = (np.asarray(bodyp, dtype=float)[:, 0][:, None] / np.asarray(radii, dtype=float)[None, :])[..., None]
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
    re = _reynolds(speed, a, phys[1], phys[0])
    lre = math.log(re) if re > 0.0 else -math.inf
    f = _finite_re_factor(re, lre) if phys[5] > 0.5 else 1.0
    w = 1.0
    if phys[6] > 0.5:
        w = _wall_lookup(lre, wtab, i, sg) if WALL_TABLE_X0 <= lre <= WALL_TABLE_X1 else _kdf_factor(lre, lam)
    return _stokes(1.0, a, phys[0]) * f / w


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
def _pair_forces(pos, status, b, bodyp, mdir, cutoff, forces):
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
            r = max(r, bodyp[i, 0] + bodyp[j, 0])  # contact: the force of touching spheres
            mi, mj = bodyp[i, 1], bodyp[j, 1]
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
def _separate(pos, status, b, bodyp):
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
            gap = bodyp[i, 0] + bodyp[j, 0] - r
            if gap > 0.0 and r > 0.0:
                for k in range(dim):
                    d = 0.5 * gap * (pos[b, i, k] - pos[b, j, k]) / r
                    pos[b, i, k] += d
                    pos[b, j, k] -= d


@njit_kernel
def _substep_env(b, j, pos, vel, seg, status, time, peak, ramp, cyc, starts, dirs, lens, radii, vmean, children,
                 parent, div_n, div_c, bodyp, phys, wtab, gvec, mdir, forces, radial, g):
    """Sub-step ``j`` of the cycle (the first ``n_t`` in the tracking phase) of environment
    ``b``; ``forces [nb, dim]``, ``radial [dim]``, ``g [dim]`` are scratch."""
    nb, dim = pos.shape[1], pos.shape[2]
    inertial = phys[4] > 0.5
    tr, duty = cyc[0], cyc[1]
    n_t, n_p = int(cyc[2]), int(cyc[3])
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
            forces[i, k] = bodyp[i, 1] * g[k] + bodyp[i, 2] * gvec[k]  # M_s V_m G + V_s(ρ−ρ_f) g
    if nb > 1 and phys[9] > 0.0:
        _pair_forces(pos, status, b, bodyp, mdir, phys[9], forces)
    for i in range(nb):
        if status[b, i] != 0:
            continue
        sg = seg[b, i]
        a = bodyp[i, 0]
        lam = a / radii[sg]
        _project_at(pos, b, i, sg, starts, dirs, radial)
        uf = _flow_speed(_norm(radial) / radii[sg], vmean[sg] * pulse, lam, phys)
        if inertial:
            rel2 = 0.0
            for k in range(dim):
                d = vel[b, i, k] - uf * dirs[sg, k]
                rel2 += d * d
            c = _drag_coefficient_tab(math.sqrt(rel2), a, lam, phys, wtab, i, sg)
            m = bodyp[i, 3]
            k_par, k_perp = bodyp[i, 4], bodyp[i, 5]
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
            k_par, k_perp = bodyp[i, 4], bodyp[i, 5]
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
            c0 = _stokes(1.0, a, phys[0])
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
        _separate(pos, status, b, bodyp)
        for i in range(nb):
            if status[b, i] == 0:
                _clamp_at(pos, vel, b, i, seg[b, i], bodyp[i, 0], starts, dirs, radii, inertial, radial)


@njit
def advance_cycle(pos, vel, seg, status, time, peak, ramp, cyc, starts, dirs, lens, radii, vmean,
                  children, parent, div_n, div_c, bodyp, phys, gvec, mdir, impulse, wtab):
    """Move every body through one MRI cycle (tracking phase, then propulsion), in place.

    Parameters
    ----------
    pos, vel : [B, nb, dim] m, m/s
    seg, status : int64 [B, nb] (status 0 in the tree, 1 left through an outlet)
    time : [B] s (advanced by TR)
    peak, ramp : [B, dim] T/m, s — this cycle's trapezoid (:func:`mrinav.mri.plan_cycle`)
    cyc : [4] (TR [s], duty, tracking sub-steps, propulsion sub-steps)
    starts … div_c : tree arrays (:func:`mrinav.vessels.tree_arrays`)
    bodyp : [nb, 6] (:func:`body_params`); phys : (:data:`PHYS_FIELDS`)
    gvec : [dim] gravity [m/s²]; mdir : [dim] unit moment direction (B0)
    impulse : [B, dim] out — ∫G dt over the propulsion phase [T·s/m]
    wtab : [nb, S, N, 2] wall-factor table (:func:`wall_table`; build it once per tree and bodies)

    Environments are independent: each runs all its sub-steps in turn (one compiled call
    per batch; a call per environment would pass ~20 arrays, whose reference counting costs
    more than the arithmetic).
    """
    nbatch, nb, dim = pos.shape
    advance_kernel(pos, vel, seg, status, time, peak, ramp, cyc, starts, dirs, lens, radii, vmean,
                   children, parent, div_n, div_c, bodyp, phys, wtab, gvec, mdir, impulse, np.zeros((nb, dim)),
                   np.zeros(dim), np.zeros(dim))


@njit_kernel
def advance_kernel(pos, vel, seg, status, time, peak, ramp, cyc, starts, dirs, lens, radii, vmean,
                   children, parent, div_n, div_c, bodyp, phys, wtab, gvec, mdir, impulse, forces, radial, g):
    """:func:`advance_cycle` with its scratch ``forces [nb, dim]``, ``radial [dim]``, ``g [dim]``
    (compiled without reference counting, see :data:`mrinav.mri.njit_kernel`)."""
    nbatch, nb, dim = pos.shape
    n_sub = int(cyc[2]) + int(cyc[3])
    tp = cyc[1] * cyc[0]
    for b in range(nbatch):
        for j in range(n_sub):
            _substep_env(b, j, pos, vel, seg, status, time, peak, ramp, cyc, starts, dirs, lens, radii, vmean,
                         children, parent, div_n, div_c, bodyp, phys, wtab, gvec, mdir, forces, radial, g)
        for k in range(dim):
            impulse[b, k] = pulse_integral(peak[b, k], ramp[b, k], tp, tp)
        time[b] = time[b] + cyc[0]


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


def _substep_ref(pos, vel, seg, status, g, t, dt, tree, bodyp, phys, gvec, mdir, wtab=None):
    """One sub-step for all environments: pos [B, nb, dim], g [B, dim], t [B]. With
    ``wtab`` (:func:`wall_table`) the wall factor is interpolated as the kernel does inside
    the table's range; without, the law is evaluated everywhere."""
    starts, dirs, lens, radii, vmean, children, parent, div_n, div_c = tree
    nbatch, nb, dim = pos.shape
    inertial = phys[4] > 0.5
    a = bodyp[:, 0][None, :]
    forces = bodyp[None, :, 1, None] * g[:, None, :] + bodyp[None, :, 2, None] * gvec[None, None, :]
    active = status == 0
    if nb > 1 and phys[9] > 0.0:
        for i in range(nb):
            for j in range(i + 1, nb):
                d = pos[:, i] - pos[:, j]
                r0 = np.linalg.norm(d, axis=-1)
                use = active[:, i] & active[:, j] & (r0 < phys[9]) & (r0 > 0)
                rh = d / np.where(r0 > 0, r0, 1.0)[:, None]
                r = np.maximum(r0, bodyp[i, 0] + bodyp[j, 0])
                mi, mj = bodyp[i, 1], bodyp[j, 1]
                mi_r = mi * (rh @ mdir)
                mj_r = mj * (rh @ mdir)
                c_mj, c_mi, c_r = laws.dipole_force_coeffs(r, mi_r, mj_r, mi * mj)
                f = (c_mj * mj + c_mi * mi)[:, None] * mdir[None, :] + c_r[:, None] * rh
                f = np.where(use[:, None], f, 0.0)
                forces[:, i] += f
                forces[:, j] -= f
    s_, radial = _project_ref(pos, seg, starts, dirs)
    xi = np.linalg.norm(radial, axis=-1) / radii[seg]
    pulse = 1.0 + phys[2] * np.sin(2.0 * np.pi * phys[3] * t)[:, None]
    vm = vmean[seg] * pulse
    if phys[8] > 0.5:
        uf = laws.poiseuille_pipe_speed(xi, 0.0, vm, 2.0) + phys[7] * laws.faxen_correction_pipe(vm, a / radii[seg])
    else:
        uf = laws.poiseuille_channel_speed(xi, vm, 2.0) + phys[7] * laws.faxen_correction_channel(vm, a / radii[seg])
    ufv = uf[..., None] * dirs[seg]
    lam = a / radii[seg]

    def coeff(speed):
        re = laws.particle_reynolds(speed, a, phys[1], phys[0])
        f = laws.drag_correction(re) if phys[5] > 0.5 else 1.0
        w = laws.wall_factor_kdf(lam, re) if phys[6] > 0.5 else 1.0
        if wtab is not None and phys[6] > 0.5:
            with np.errstate(divide="ignore"):
                lre = np.log(re)
            inside = (lre >= WALL_TABLE_X0) & (lre <= WALL_TABLE_X1)
            body_index = np.broadcast_to(np.arange(nb)[None, :], seg.shape)
            w = np.where(inside, _wall_lookup_ref(np.where(inside, lre, WALL_TABLE_X0), wtab, body_index, seg), w)
        return laws.stokes_drag(1.0, a, phys[0]) * f / w

    k_par, k_perp = bodyp[None, :, 4], bodyp[None, :, 5]
    iso = (k_par == k_perp)[..., None]
    mm = mdir[None, None, :]

    def split(x):
        """Components of x [B, nb, dim] along B0 (mdir) and across."""
        xm = np.einsum("...d,d->...", x, mdir)[..., None] * mm
        return xm, x - xm

    if inertial:
        c = coeff(np.linalg.norm(vel - ufv, axis=-1))
        m = bodyp[None, :, 3]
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
        u = fn / laws.stokes_drag(1.0, a, phys[0])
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
                gap = bodyp[i, 0] + bodyp[j, 0] - r
                use = moving[:, i] & moving[:, j] & (gap > 0) & (r > 0)
                shift = np.where(use, 0.5 * gap / np.where(r > 0, r, 1.0), 0.0)[:, None] * d
                pos[:, i] += shift
                pos[:, j] -= shift
        pos, vel = _clamp_ref(pos, vel, seg, a, starts, dirs, radii, inertial, moving)
    return pos, vel, seg, status


def advance_cycle_ref(pos, vel, seg, status, time, peak, ramp, cyc, tree, bodyp, phys, gvec, mdir, wtab=None):
    """NumPy reference of :func:`advance_cycle`; ``tree`` is the tuple
    ``(starts, dirs, lens, radii, vmean, children, parent, div_n, div_c)``. Inputs are not
    modified. Returns ``(pos, vel, seg, status, time, impulse)``."""
    tr, duty = cyc[0], cyc[1]
    n_t, n_p = int(cyc[2]), int(cyc[3])
    t_track, tp = (1.0 - duty) * tr, duty * tr
    pos, vel, seg, status = pos.copy(), vel.copy(), seg.copy(), status.copy()
    g0 = np.zeros_like(peak)
    dt = t_track / n_t
    for j in range(n_t):
        pos, vel, seg, status = _substep_ref(pos, vel, seg, status, g0, time + (j + 0.5) * dt, dt, tree, bodyp, phys,
                                             gvec, mdir, wtab)
    dt = tp / n_p
    for j in range(n_p):
        g = (pulse_integral_ref(peak, ramp, tp, (j + 1) * dt) - pulse_integral_ref(peak, ramp, tp, j * dt)) / dt
        pos, vel, seg, status = _substep_ref(pos, vel, seg, status, g, time + t_track + (j + 0.5) * dt, dt, tree,
                                             bodyp, phys, gvec, mdir, wtab)
    return pos, vel, seg, status, time + tr, pulse_integral_ref(peak, ramp, tp, tp)


def default_gravity(dim: int) -> np.ndarray:
    """Gravity vector [m/s²]: −z in 3-D; in 2-D the tree lies in a horizontal plane (zero
    in-plane component; the weight presses the body on the lower wall, not modelled)."""
    g = np.zeros(dim)
    if dim == 3:
        g[2] = -G_ACC
    return g


def material(name: str) -> Material:
    """A material preset by name (:data:`mrinav.constants.MATERIALS`)."""
    if name not in MATERIALS:
        raise ConfigError(f"material = {name!r}: allowed {', '.join(MATERIALS)}")
    return MATERIALS[name]


refresh_cache(globals(), ("mrinav.mri", "mrinav.laws"))
