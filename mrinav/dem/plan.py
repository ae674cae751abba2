"""The plan: which force terms and approximations a scene needs, each with its reason.

:func:`make_plan` looks at a scene (and its particles and initial positions) and decides,
with a one-line reason for each decision,

- which of the force terms (:data:`mrinav.dem.model.TERMS`) run,
- the moment law (saturated / linear / mutual induction),
- the dipole and van der Waals cutoffs and their estimated errors,
- the integrator (overdamped when the Stokes number is small, else Newton–Euler),
- the contact-stiffness softening and the time step.

Every ``auto`` switch of the scene is decided here; an explicit ``on``/``off`` (or a
number) is taken as given and the reason says so. ``mrinav plan SCENE`` prints
:meth:`Plan.lines`; the simulation uses :attr:`Plan.physics`, :attr:`Plan.integrator` and
:attr:`Plan.dt`; ``summary.json`` records :meth:`Plan.to_dict` under ``"plan"``.

Characteristic scales (computed in :func:`scales`, all SI)
----------------------------------------------------------
- saturation field ``B_sat = M_s V_m / χ``, ``χ = (4π/μ0) K a³`` (Eq. 12, capped at
  ``M_s V_m``): the field above which the linear law would exceed saturation;
- head-to-tail dipole force at contact ``F_dd = 6 μ0 m² / (4π (2a)⁴)``;
- van der Waals force at the minimum gap δ (Eq. 25);
- buoyant weight (Eq. 23) and gradient force ``|G m|``;
- Stokes drag coefficient ``γ = 6πηa`` and the inertial relaxation time ``τ_p = m/γ``;
- fastest overdamped time ``τ_fast = min(a / v_dd, 1/γ̇_wall, a / v_flow-slip)``, with
  ``v_dd = 2 F_dd / γ`` the relative approach speed of two spheres at contact and ``γ̇_wall`` the wall shear rate;
  the Stokes number is ``St = τ_p / τ_fast``;
- dipolar coupling ``λ = μ0 m² / (4π (2a)³ k_B T)`` and the Zeeman ratio ``m|B0| / k_B T``.
"""

from __future__ import annotations

import math
import json
from importlib import resources
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mrinav import laws
from mrinav.config import ConfigError
from mrinav.io import atomic_write_json
from mrinav.constants import K_B, MU0, sphere_volume
from mrinav.dem.guard import RULE_TEXT, stable_step
from mrinav.dem.model import TERMS, Flow, Physics, Walls
from mrinav.dem.scene import (Scene, build_particles, check_scene, fluid_values, initial_positions,
                              load_scene, rng_streams, sample_radii)
from mrinav.dem.terms import BROWNIAN_MAX_COUPLING, REGISTRY, PlanContext, switches, time_terms

__all__ = ["Decision", "Plan", "make_plan", "scales", "dipole_cutoff_error",
           "OVERDAMPED_MAX_STOKES", "EXACT_DIPOLE_MAX_N", "load_accuracy_table",
           "write_accuracy_table", "accuracy_match", "ACCURACY_MATCH_RULES"]

#: Largest equilibrium contact overlap [radii] a softened contact may have under the contact
#: load: the plan refuses a softer contact (where the limit comes from: docs/engine.md,
#: Step guard).
MAX_SOFT_OVERLAP = 0.2

#: The term whose time scale each entry of ``scales["dynamic_times_s"]`` is (the registry's
#: ``time_scale`` of each term).
_TIME_TERMS = time_terms()

#: The overdamped integrator is chosen below this Stokes number (its error is O(St)).
OVERDAMPED_MAX_STOKES = 0.1
#: Largest strain γ̇·dt (or ε̇·dt) of a linear flow (``shear``, ``extension``) per step.
FLOW_STRAIN_PER_STEP = 0.01
#: ``dipole_cutoff = "auto"`` sums all pairs up to this N (cheap and exact).
EXACT_DIPOLE_MAX_N = 2000
#: Candidate dipole cutoffs [sphere diameters] for ``dipole_cutoff = "auto"``.
CUTOFF_CANDIDATES = (4.0, 6.0, 8.0, 12.0, 16.0, 24.0)
#: The measured run-time-vs-error table the ``tolerance`` choice reads (package data; written
#: by ``mrinav bench dem --only accuracy --write-table FILE``).
ACCURACY_TABLE = "dem_accuracy.json"
#: A scene's Stokes number may differ from the benchmark scene's by at most this factor.
STOKES_MATCH_FACTOR = 3.0
#: What "a matching benchmark scene" means (recorded in the table and in the plan's reason).
ACCURACY_MATCH_RULES = {
    "dim": "the same dimension",
    "brownian": "Brownian motion off (the benchmark scene has none)",
    "magnetization": "moments along the field (saturated or linear), as in the benchmark",
    "terms": "dipole and normal contacts on (the benchmark's mechanism: dipolar collapse "
             "into contacts)",
    "fastest_time": "the dipole approach is the fastest dynamic time (shear, gradient drift "
                    "and sedimentation slower), as in the benchmark",
    "stokes_number": f"Stokes number of the dipole approach within a factor "
                     f"{STOKES_MATCH_FACTOR:g} of the benchmark's (the inertial error is O(St))",
}


def worst_error(row: dict) -> float:
    """The error a tolerance is checked against: the worst of the position errors at every
    measured horizon (0.5, 2, 10 µs) and the chain-statistics error of a benchmark row."""
    errs = [float(v) for v in (row.get("positions_error") or {}).values() if v is not None]
    errs.append(float(row.get("chain_error") or 0.0))
    errs.append(float(row["max_error"]))
    return max(errs)


@dataclass(frozen=True)
class Decision:
    """One decision of the plan.

    Attributes
    ----------
    name : str
        ``term:<name>`` for a force term, or ``magnetization``, ``dipole_cutoff``,
        ``vdw_cutoff``, ``integrator``, ``contact_stiffness_scale``, ``dt``, ``note``.
    value : Any
        The decided value (JSON-serialisable).
    reason : str
        One line: why.
    """

    name: str
    value: Any
    reason: str


@dataclass(frozen=True)
class Plan:
    """What a simulation of a scene computes.

    Attributes
    ----------
    physics : mrinav.dem.model.Physics
        Parameters and the set of terms to compute.
    integrator : str
        ``overdamped`` or ``newton_euler``.
    dt : float
        Time step [s].
    n_steps : int
        Steps to reach ``t_end``.
    decisions : tuple of Decision
    scales : dict
        The characteristic numbers behind the decisions (SI; see the module docstring).
    """

    physics: Any
    integrator: str
    dt: float
    n_steps: int
    decisions: tuple
    scales: dict = field(default_factory=dict)

    @property
    def terms(self) -> frozenset:
        return self.physics.terms

    def to_dict(self) -> dict:
        """JSON-ready record (``summary.json["plan"]``)."""
        ph = self.physics
        return {
            "terms": [t for t in TERMS if t in ph.terms],
            "terms_off": [t for t in TERMS if t not in ph.terms],
            "integrator": self.integrator,
            "dt_s": self.dt,
            "n_steps": self.n_steps,
            "magnetization": ph.magnetization,
            "dipole_cutoff_m": None if math.isinf(ph.dipole_cutoff) else ph.dipole_cutoff,
            "vdw_cutoff_m": None if math.isinf(ph.vdw_cutoff) else ph.vdw_cutoff,
            "contact_stiffness_scale": ph.contact_stiffness_scale,
            "decisions": [{"name": d.name, "value": d.value, "reason": d.reason}
                          for d in self.decisions],
            "scales": self.scales,
        }

    def lines(self) -> list[str]:
        """Human-readable lines, one per decision."""
        out = []
        for d in self.decisions:
            out.append(f"{d.name:<30s} {_fmt(d.value):<12s} {d.reason}")
        return out


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "on" if v else "off"
    if isinstance(v, float):
        return f"{v:.3g}"
    if v is None:
        return "-"
    return str(v)


# ---------------------------------------------------------------------------------------
# Characteristic scales
# ---------------------------------------------------------------------------------------


def _shear_rate(scene: Scene) -> float:
    """Wall shear rate of the scene's flow [1/s] (Poiseuille), |γ̇| or |ε̇| of a linear flow,
    else 0."""
    f, w = scene.flow, scene.walls
    if f.kind in ("shear", "extension"):
        return abs(float(f.rate))
    if f.kind != "poiseuille":
        return 0.0
    vbar = abs(f.mean_speed) * (1.0 + f.pulsatile_amplitude)
    return (6.0 if scene.dim == 2 else 8.0) * vbar / w.width


def dipole_cutoff_error(cutoff_diameters: float, area_or_volume_fraction: float, dim: int) -> dict:
    """Estimated relative force error of a dipole cutoff at ``k`` diameters.

    Two estimates, relative to the head-to-tail contact force ``F_dd`` (pair force
    ``F(r) = F_dd (2a/r)⁴`` at most):

    - ``random``: RMS of the neglected pair forces for spheres uniformly spread at fraction
      φ beyond the cutoff ``r_c = 2ak``. 3-D: ``√(768 φ / (5 (2k)⁵))``; 2-D:
      ``√(256 φ / (3 (2k)⁶))`` (integrals of ``n F(r)²`` over the far region);
    - ``chain``: the one-sided tail of a straight head-to-tail chain, ``Σ_{j>k} j⁻⁴ ≈
      1/(3k³)`` (coherent, the worst case for the end sphere of a long chain).

    Returns ``{"random": x, "chain": y, "max": max(x, y)}``.
    """
    k = float(cutoff_diameters)
    phi = float(area_or_volume_fraction)
    x = 2.0 * k  # r_c / a
    if dim == 3:
        rnd = math.sqrt(768.0 * phi / (5.0 * x**5))
    else:
        rnd = math.sqrt(256.0 * phi / (3.0 * x**6))
    chain = 1.0 / (3.0 * k**3)
    return {"random": rnd, "chain": chain, "max": max(rnd, chain)}


def scales(scene: Scene, particles, positions: np.ndarray) -> dict:
    """Characteristic numbers of a scene (SI). See the module docstring."""
    eta, rho_f = fluid_values(scene)
    a = particles.radius
    n = particles.n
    amin, amax, amed = float(a.min()), float(a.max()), float(np.median(a))
    k_med = int(np.argmin(np.abs(a - amed)))
    msat = particles.saturation_moment
    chi = laws.induced_moment_coefficient(particles.susceptibility_factor, a)
    with np.errstate(divide="ignore"):
        bsat = np.where(chi > 0, msat / np.maximum(chi, 1e-300), np.inf)
    b0 = np.array(scene.field.B0, dtype=float)
    g = np.array(scene.field.gradient, dtype=float)
    b_ext = b0[None, :] + positions @ g.T
    bnorm = np.linalg.norm(b_ext, axis=1)
    # moment magnitude actually reached in the external field (linear, capped)
    m_ext = np.minimum(chi * bnorm, msat)
    m_ref = float(np.max(m_ext)) if n else 0.0
    d = 2.0 * amed
    f_dd = 6.0 * MU0 / (4.0 * math.pi) * m_ref**2 / d**4
    # largest reduction of the local field by saturated side-by-side neighbours at contact
    n_side = 2 if scene.dim == 2 else 4
    db_side = n_side * MU0 / (4.0 * math.pi) * float(np.max(msat)) / (2.0 * amin) ** 3
    ham = scene.forces.hamaker_scale * float(np.max(particles.hamaker))
    f_vdw = abs(float(laws.vdw_sphere_force(2 * amed + scene.forces.vdw_min_gap, amed, amed,
                                            ham, scene.forces.vdw_min_gap)))
    grav = np.array(scene.forces.gravity_vector, dtype=float)
    # weight minus buoyancy (Eq. 23)
    f_g = float(np.max(np.abs(laws.buoyant_weight(sphere_volume(a), particles.density, rho_f,
                                                  float(np.linalg.norm(grav))))))
    f_grad = float(np.max(np.linalg.norm(m_ext[:, None] * (b_ext / np.maximum(bnorm, 1e-300)[:, None]) @ g, axis=1))) if n else 0.0
    gam = laws.stokes_drag(1.0, amed, eta)
    tau_p = float(particles.mass[k_med]) / gam
    shear = _shear_rate(scene)
    v_dd = 2.0 * f_dd / gam      # relative approach speed of two spheres at contact
    times = {}
    if f_dd > 0 and n > 1:
        times["dipole_approach"] = amed / v_dd
    if shear > 0:
        times["shear"] = 1.0 / shear
    if f_grad > 0:
        times["gradient_drift"] = amed / (f_grad / gam)
    if f_g > 0:
        times["sedimentation"] = amed / (f_g / gam)
    tau_fast = min(times.values()) if times else math.inf
    kt = K_B * scene.forces.temperature
    coupling = (MU0 / (4.0 * math.pi) * m_ref**2 / d**3 / kt) if kt > 0 else math.inf
    zeeman = (m_ref * float(np.max(bnorm)) / kt) if kt > 0 else math.inf
    diff_len = math.sqrt(2.0 * scene.dim * kt / gam * scene.t_end) if kt > 0 else 0.0
    # Hertz constant of two median spheres
    e_star = laws.effective_modulus(particles.youngs_modulus[k_med], particles.poisson_ratio[k_med],
                                    particles.youngs_modulus[k_med], particles.poisson_ratio[k_med])
    k_n = float(laws.hertz_stiffness(e_star, laws.effective_radius(amed, amed)))
    # area/volume fraction of the initial configuration (bounding box of the centres + a)
    span = positions.max(axis=0) - positions.min(axis=0) + 2.0 * amax if n else np.zeros(3)
    if scene.dim == 2:
        region = float(span[0] * span[1])
        solid = float(np.sum(math.pi * a**2))
    else:
        region = float(np.prod(span))
        solid = float(np.sum(4.0 / 3.0 * math.pi * a**3))
    fraction = min(1.0, solid / region) if region > 0 else 1.0
    return {
        "n": n, "radius_min_m": amin, "radius_max_m": amax, "radius_median_m": amed,
        "B0_T": float(np.linalg.norm(b0)), "B_ext_min_T": float(bnorm.min()) if n else 0.0,
        "B_ext_max_T": float(bnorm.max()) if n else 0.0,
        "saturation_field_T": float(np.max(bsat)) if n else math.inf,
        "saturation_moment_Am2": float(np.max(msat)) if n else 0.0,
        "moment_Am2": m_ref, "neighbour_field_reduction_T": db_side,
        "dipole_contact_force_N": f_dd, "vdw_contact_force_N": f_vdw,
        "buoyant_weight_N": f_g, "gradient_force_N": f_grad,
        "drag_coefficient_Ns_per_m": gam, "inertial_time_s": tau_p,
        "wall_shear_rate_per_s": shear, "dynamic_times_s": times, "fastest_time_s": tau_fast,
        "stokes_number": tau_p / tau_fast if tau_fast > 0 else math.inf,
        "dipolar_coupling": coupling, "zeeman_ratio": zeeman, "diffusion_length_m": diff_len,
        "hertz_constant_N_per_m1.5": k_n, "susceptibility_factor": float(np.max(particles.susceptibility_factor)),
        "fraction": fraction, "viscosity_Pa_s": eta, "fluid_density_kg_m3": rho_f,
    }


# ---------------------------------------------------------------------------------------
# Decisions
# ---------------------------------------------------------------------------------------


def _switch(scene: Scene, term: str) -> str:
    return getattr(scene.forces, term)


def load_accuracy_table(path=None) -> dict:
    """The measured run-time-vs-error table (``path``, or the shipped
    ``mrinav/data/dem_accuracy.json``): ``{"scenes": [{"scene": {...}, "methods": [...]}],
    "machine": {...}, "command": str}``. Each method row has ``integrator``,
    ``contact_stiffness_scale``, ``overlap_a`` (equilibrium overlap under the contact load,
    in radii), ``step_factor`` (of the guard's stable step), ``speedup_cost`` and
    ``speedup_vs_reference`` (against Newton–Euler with real Hertz contacts),
    ``positions_error`` by horizon, ``chain_error`` and ``max_error``."""

    if path is None:
        text = (resources.files("mrinav") / "data" / ACCURACY_TABLE).read_text()
    else:
        with open(path) as fh:
            text = fh.read()
    table = json.loads(text)
    if "scenes" not in table and "accuracy_scene" in table:      # a raw bench JSON
        table = _table_from_bench(table)
    return table


def _table_from_bench(result: dict) -> dict:
    scene = {k: v for k, v in result["accuracy_scene"].items() if k != "methods"}
    return {"scenes": [{"scene": scene, "methods": result["accuracy_scene"]["methods"]}],
            "machine": result.get("machine", {}), "quick": result.get("quick", False),
            "command": "mrinav bench dem --only accuracy"}


def write_accuracy_table(result: dict, path) -> None:
    """Write the table :func:`load_accuracy_table` reads from a ``mrinav bench dem`` result."""
    atomic_write_json(path, _table_from_bench(result))


def accuracy_match(bench: dict, scene: Scene, sc: dict, on: set, magnetization: str) -> list:
    """The criteria of :data:`ACCURACY_MATCH_RULES` that ``scene`` fails against the
    benchmark scene record ``bench`` (an empty list: it matches)."""
    fails = []
    if scene.dim != bench.get("dim"):
        fails.append(f"dim {scene.dim} (benchmark: {bench.get('dim')})")
    if "brownian" in on:
        fails.append("Brownian motion on")
    if magnetization not in ("saturated", "linear"):
        fails.append(f"magnetization {magnetization!r}")
    if not {"dipole", "contact_normal"} <= on:
        fails.append("dipole or normal contacts off")
    times = {k: v for k, v in sc["dynamic_times_s"].items() if _TIME_TERMS[k] in on}
    if times and min(times, key=times.get) != "dipole_approach":
        fails.append(f"fastest time is {min(times, key=times.get)}, not the dipole approach")
    st, st_b = sc.get("stokes_number_on", 0.0), bench.get("stokes_number", 0.0)
    if not (st_b > 0 and st > 0 and 1.0 / STOKES_MATCH_FACTOR <= st / st_b <= STOKES_MATCH_FACTOR):
        fails.append(f"Stokes number {st:.2g} (benchmark {st_b:.2g}, allowed within a factor "
                     f"{STOKES_MATCH_FACTOR:g})")
    return fails


def _accuracy_choice(scene: Scene, sc: dict, on: set, magnetization: str, tol: float,
                     table_path=None) -> tuple[dict | None, str]:
    """The fastest measured method within ``tol`` on a matching benchmark scene, and why."""
    try:
        table = load_accuracy_table(table_path)
    except (OSError, ValueError, KeyError) as err:
        return None, f"tolerance {tol:.3g}: no measured table ({err}); the physics rules decide"
    best_fails = None
    for entry in table["scenes"]:
        bench = entry["scene"]
        fails = accuracy_match(bench, scene, sc, on, magnetization)
        if fails:
            best_fails = best_fails or fails
            continue
        rows = [dict(r, worst_error=worst_error(r)) for r in entry["methods"] if r.get("max_error") is not None]
        key = "speedup_cost" if all("speedup_cost" in r for r in rows) else "speedup_vs_reference"
        ok = [r for r in rows if r["worst_error"] <= tol]
        if not ok:
            return None, (f"tolerance {tol:.3g}: no measured method is within it on the "
                          "matching benchmark scene; the physics rules decide")
        ok.sort(key=lambda r: (-r[key], r["worst_error"]))
        pick = ok[0]
        h = bench.get("horizons_s", [bench.get("t_short_s"), bench.get("t_long_s")])
        pos_all = list(pick["positions_error"].items())
        pos = pos_all[0][1]
        later = ", ".join(f"{v:.2g} at {k.replace('us', ' us')}" for k, v in pos_all[1:])
        runner = (f"; next: {ok[1]['method']} ({ok[1][key]:.3g}x, {ok[1]['worst_error']:.2g})"
                  if len(ok) > 1 else "")
        faster = [r for r in rows if r[key] > pick[key]]
        beyond = (f"; faster but outside it: " + ", ".join(
            f"{r['method']} ({r[key]:.3g}x, {r['worst_error']:.2g})"
            for r in sorted(faster, key=lambda r: -r[key])[:3])) if faster else ""
        why = (f"tolerance {tol:.3g}: fastest of {len(ok)} of {len(rows)} measured methods within "
               f"it on the benchmark scene ({bench.get('n')} spheres of {bench.get('radius_m', 0) * 1e9:.0f} nm, "
               f"{bench.get('volume_fraction', 0):.0%}, {bench.get('B0_T')} T, St = "
               f"{bench.get('stokes_number', 0):.2g}; this scene St = {sc.get('stokes_number_on', 0):.2g}): "
               f"{pick['method']}, {pick[key]:.3g}x faster than Newton-Euler with real Hertz "
               f"contacts, position error {pos:.2g} at {h[0] * 1e6:g} us"
               + (f" ({later})" if later else "")
               + f", chain statistics {pick['chain_error']:.2g} at {h[-1] * 1e6:g} us{runner}{beyond}")
        if scene.walls.kind != "none" or scene.flow.kind != "none":
            why += ("; walls and flow are not in the benchmark scene (extrapolated: the dipole "
                    "approach sets the pace here too)")
        return pick, why
    return None, (f"tolerance {tol:.3g}: no benchmark scene matches ("
                  + "; ".join(best_fails or ["empty table"]) + "); the physics rules decide")


def make_plan(scene: Scene | Any, particles=None, positions: np.ndarray | None = None,
              dt_override: float | None = None, tolerance: float | None = None,
              accuracy_table=None) -> Plan:
    """Decide the terms, approximations, integrator and step of ``scene``.

    Parameters
    ----------
    scene : Scene, or anything :func:`mrinav.dem.scene.load_scene` accepts
    particles : mrinav.dem.model.Particles or None
        Built from the scene (seeded) if None.
    positions : [N, 3] m or None
        Initial positions; built from the scene (seeded) if None.
    dt_override : float or None
        Use this step [s] instead of the scene's (tests, benchmarks).
    tolerance : float or None
        Largest relative error [-] (overrides ``scene.integrator.tolerance``): with
        ``integrator.kind = "auto"`` the plan picks the fastest method measured within it
        on a matching benchmark scene (:func:`load_accuracy_table`), with its softening
        (as an overlap) and step fraction.
    accuracy_table : path or None
        The measured table to read (default: the shipped one).

    Raises
    ------
    ConfigError
        If the scene is inconsistent with what it asks for (e.g. drag off with the
        overdamped integrator) or needs more than ``integrator.max_steps`` steps.
    """
    scene = check_scene(scene) if isinstance(scene, Scene) else load_scene(scene)
    particles, positions = _particles_and_positions(scene, particles, positions)
    sc = scales(scene, particles, positions)
    dec: list[Decision] = []
    magnetization = _decide_magnetization(scene, particles, sc, dec)
    on = _decide_terms(scene, particles, sc, magnetization, dec)
    cutoff, vdw_cut = _decide_cutoffs(scene, particles, sc, on, dec)
    integrator, choice = _decide_integrator(scene, sc, on, magnetization, tolerance, accuracy_table, dec)
    s = _decide_softening(scene, sc, on, choice, dec)
    physics = _physics(scene, sc, magnetization, cutoff, vdw_cut, s, on)
    dt, n_steps = _decide_step(scene, particles, positions, physics, integrator, choice, dt_override, dec)
    _notes(scene, sc, magnetization, on, dec)
    return Plan(physics=physics, integrator=integrator, dt=dt, n_steps=n_steps,
                decisions=tuple(dec), scales=_jsonable(sc))


def _particles_and_positions(scene: Scene, particles, positions):
    """The scene's particles and initial positions (seeded) where not given."""
    if particles is None or positions is None:
        streams = rng_streams(scene)
        radii = sample_radii(scene, streams["radii"])
        if particles is None:
            particles = build_particles(scene, radii)
        if positions is None:
            positions = initial_positions(scene, particles.radius, streams["placement"])
    return particles, positions


def _magnetic(sc: dict, particles) -> bool:
    """A field acts on magnetisable spheres."""
    return (sc["B_ext_max_T"] > 0) and float(np.max(particles.saturation_moment)) > 0


def _decide_magnetization(scene: Scene, particles, sc: dict, dec: list) -> str:
    """The moment law (saturated / linear / mutual induction), with its reason."""
    fs = scene.forces
    tol = fs.tolerance
    n = particles.n
    b0 = sc["B0_T"]
    magnetic = _magnetic(sc, particles)
    bsat = sc["saturation_field_T"]
    b_low = sc["B_ext_min_T"] - sc["neighbour_field_reduction_T"]
    k_fac = sc["susceptibility_factor"]
    if fs.magnetization != "auto":
        magnetization = fs.magnetization
        dec.append(Decision("magnetization", magnetization,
                            f"scene forces.magnetization = {magnetization!r}"))
    elif not magnetic:
        magnetization = "saturated"
        dec.append(Decision("magnetization", "saturated", "irrelevant: no field, no magnetic term"))
    elif b_low >= bsat:
        magnetization = "saturated"
        dec.append(Decision("magnetization", "saturated",
                            f"mutual induction off: all particles saturated at |B0| = {b0:.3g} T "
                            f"(saturation field M_s V_m/χ = {bsat:.3g} T; neighbours lower the local "
                            f"field by at most {sc['neighbour_field_reduction_T']:.2g} T)"))
    elif k_fac / 4.0 * 2.0 < tol or n == 1:
        magnetization = "linear"
        why = "single particle" if n == 1 else (
            f"induced neighbour field at contact ≤ K/2 = {k_fac / 2:.2g} of the applied field, "
            f"below tolerance {tol:g}")
        dec.append(Decision("magnetization", "linear",
                            f"mutual induction off: {why}; linear Eq. 12 in B0 + G x, capped at M_s V_m"))
    else:
        magnetization = "mutual"
        dec.append(Decision("magnetization", "mutual",
                            f"mutual induction on: |B| down to {max(b_low, 0):.3g} T is below the "
                            f"saturation field {bsat:.3g} T and a neighbour at contact adds up to "
                            f"K/2 = {k_fac / 2:.2g} of the applied field (Eqs. 10-12, GMRES)"))

    return magnetization


def _decide_terms(scene: Scene, particles, sc: dict, magnetization: str, dec: list):
    """The terms that run (a :class:`mrinav.dem.terms.TermSwitches`): each registered term's
    scene switch, or its plan rule when the switch is ``auto``, with the reason."""
    g = np.array(scene.field.gradient, dtype=float)
    ctx = PlanContext(scene=scene, scales=sc, n=particles.n, tolerance=scene.forces.tolerance,
                      magnetization=magnetization, magnetic=_magnetic(sc, particles),
                      has_gradient=bool(np.any(g != 0.0)))
    on = set()
    for name, term in REGISTRY.items():
        sw = _switch(scene, name)
        if sw == "off":
            dec.append(Decision(f"term:{name}", False, f"off (scene forces.{name} = 'off')"))
            continue
        auto_on, reason_on, reason_off = term.plan(ctx)
        if sw == "on":
            on.add(name)
            dec.append(Decision(f"term:{name}", True, f"on (scene forces.{name} = 'on'); {reason_on}"))
        elif auto_on:
            on.add(name)
            dec.append(Decision(f"term:{name}", True, reason_on))
        else:
            dec.append(Decision(f"term:{name}", False, reason_off))
    return switches(on)


def _decide_cutoffs(scene: Scene, particles, sc: dict, on, dec: list) -> tuple:
    """``(dipole cutoff, vdW surface-gap cutoff)`` [m] (inf = none), with their errors."""
    fs = scene.forces
    tol = fs.tolerance
    n = particles.n
    dmax = 2.0 * sc["radius_max_m"]
    cutoff = math.inf
    if on.dipole:
        if fs.dipole_cutoff == "none" or (fs.dipole_cutoff == "auto" and n <= EXACT_DIPOLE_MAX_N):
            why = ("scene forces.dipole_cutoff = 'none'" if fs.dipole_cutoff == "none" else
                   f"N = {n} ≤ {EXACT_DIPOLE_MAX_N}")
            dec.append(Decision("dipole_cutoff", None,
                                f"no cutoff: all {n * (n - 1) // 2} pairs ({why})"))
        else:
            if fs.dipole_cutoff == "auto":
                k = next((c for c in CUTOFF_CANDIDATES
                          if dipole_cutoff_error(c, sc["fraction"], scene.dim)["max"] <= tol),
                         CUTOFF_CANDIDATES[-1])
                src = f"smallest candidate with estimated error ≤ {tol:g}"
            else:
                k = float(fs.dipole_cutoff)
                src = "scene forces.dipole_cutoff"
            err = dipole_cutoff_error(k, sc["fraction"], scene.dim)
            cutoff = k * dmax
            dec.append(Decision("dipole_cutoff", f"{k:g} d",
                                f"dipole cutoff {k:g} d = {cutoff:.3g} m ({src}): far-field error "
                                f"{err['random']:.2g} F_dd (random, fraction {sc['fraction']:.2g}), "
                                f"{err['chain']:.2g} F_dd (straight-chain tail)"))
    vdw_cut = math.inf
    if on.vdw:
        if fs.vdw_cutoff == "none":
            dec.append(Decision("vdw_cutoff", None, "no cutoff (scene forces.vdw_cutoff = 'none')"))
        else:
            a = sc["radius_median_m"]
            ham = scene.forces.hamaker_scale * float(np.max(particles.hamaker))
            if fs.vdw_cutoff == "auto":
                gaps = a * np.logspace(-3, 3, 601)
                fr = np.abs(laws.vdw_sphere_force(2 * a + gaps, a, a, ham, fs.vdw_min_gap))
                below = np.flatnonzero(fr <= tol * fr[0] if fr[0] > 0 else fr >= 0)
                gap = float(gaps[below[0]]) if len(below) else float(gaps[-1])
                k = max(0.5, math.ceil(gap / (2 * a) * 2) / 2)  # in half diameters
                src = f"where the pair force falls below {tol:g} of its contact value"
            else:
                k = float(fs.vdw_cutoff)
                src = "scene forces.vdw_cutoff"
            vdw_cut = k * dmax
            rel = abs(float(laws.vdw_sphere_force(2 * a + vdw_cut, a, a, ham, fs.vdw_min_gap))) / max(
                sc["vdw_contact_force_N"], 1e-300)
            dec.append(Decision("vdw_cutoff", f"{k:g} d",
                                f"vdW surface-gap cutoff {k:g} d = {vdw_cut:.3g} m ({src}); pair force "
                                f"there {rel:.2g} of contact"))

    return cutoff, vdw_cut


def _decide_integrator(scene: Scene, sc: dict, on, magnetization: str, tolerance, accuracy_table,
                       dec: list) -> tuple:
    """``(integrator, measured choice or None)``: the scene's, the measured one within the
    tolerance, or the one the Stokes number of the terms that are on calls for."""
    time_terms = _TIME_TERMS
    on_names = {t for t in TERMS if getattr(on, t)}
    # the Stokes number against the time scales of the terms that are on (a scale of a term
    # switched off, e.g. the dipole approach with forces.dipole = 'off', sets no pace)
    times = {k: v for k, v in sc["dynamic_times_s"].items() if time_terms[k] in on_names}
    if times:
        fastest = min(times, key=times.get)
        st = sc["inertial_time_s"] / times[fastest]
        sc["fastest_time_on_s"] = times[fastest]
    else:
        fastest, st = "none", 0.0
    sc["stokes_number_on"] = st
    tol_acc = tolerance if tolerance is not None else scene.integrator.tolerance
    choice = None
    if tol_acc is not None:
        if scene.integrator.kind != "auto":
            dec.append(Decision("tolerance", tol_acc, f"tolerance {tol_acc:.3g} not used: the scene "
                                f"fixes integrator.kind = {scene.integrator.kind!r}"))
        else:
            choice, why = _accuracy_choice(scene, sc, on_names, magnetization, float(tol_acc),
                                           accuracy_table)
            dec.append(Decision("tolerance", tol_acc, why))
    if scene.integrator.kind != "auto":
        integrator = scene.integrator.kind
        dec.append(Decision("integrator", integrator,
                            f"scene integrator.kind = {integrator!r} (Stokes number {st:.2g})"))
    elif choice is not None:
        integrator = choice["integrator"]
        dec.append(Decision("integrator", integrator,
                            f"the measured choice within tolerance {tol_acc:.3g} "
                            f"({choice['method']}); Stokes number {st:.2g}"))
    elif st < OVERDAMPED_MAX_STOKES:
        integrator = "overdamped"
        dec.append(Decision("integrator", "overdamped",
                            f"inertia off (overdamped): Stokes number τ_p/τ_{fastest} = {st:.2g} < "
                            f"{OVERDAMPED_MAX_STOKES:g} (τ_p = {sc['inertial_time_s']:.2g} s, "
                            f"τ_{fastest} = {times.get(fastest, math.inf):.2g} s); error O(St)"))
    else:
        integrator = "newton_euler"
        dec.append(Decision("integrator", "newton_euler",
                            f"inertia on (Newton-Euler, Eqs. 6-7): Stokes number {st:.2g} ≥ "
                            f"{OVERDAMPED_MAX_STOKES:g}"))
    if integrator in ("drag_exact", "overdamped_inertial") and on.brownian:
        raise ConfigError(f"forces.brownian = 'on': integrator.kind = {integrator!r} has no Brownian "
                          "motion (set forces.brownian = 'off' or use overdamped)")
    if integrator in ("overdamped", "rigid_overdamped", "drag_exact", "overdamped_inertial") \
            and not on.drag:
        raise ConfigError(f"forces.drag = 'off': the {integrator} integrator needs the drag "
                          "(set integrator.kind = 'newton_euler')")
    if integrator == "rigid_overdamped" and on.brownian:
        raise ConfigError("forces.brownian = 'on': integrator.kind = 'rigid_overdamped' has no Brownian "
                          "motion (set forces.brownian = 'off')")

    return integrator, choice


def _decide_softening(scene: Scene, sc: dict, on, choice, dec: list) -> float:
    """The contact-stiffness scale s (1 = real Hertz), with the equilibrium overlap it gives."""
    fs = scene.forces
    f_dd = sc["dipole_contact_force_N"]
    a = sc["radius_median_m"]
    k_n = sc["hertz_constant_N_per_m1.5"]
    f_load = max(f_dd + (sc["vdw_contact_force_N"] if on.vdw else 0.0),
                 sc["gradient_force_N"], sc["buoyant_weight_N"])
    gam = sc["drag_coefficient_Ns_per_m"]
    if fs.contact_stiffness_scale != "auto":
        s = float(fs.contact_stiffness_scale)
        src = "scene forces.contact_stiffness_scale"
    elif f_load <= 0 or not on.contact_normal:
        s = 1.0
        src = "no sustained contact load"
    elif choice is not None and choice["contact_stiffness_scale"] >= 1.0:
        s = 1.0
        src = f"real Hertz stiffness, as in the measured method {choice['method']}"
    elif choice is not None:
        xi_t = choice["overlap_a"] * a
        s = min(1.0, f_load / (k_n * xi_t**1.5))
        src = (f"overlap under the contact load {f_load:.3g} N set to {choice['overlap_a']:.2g} a, "
               f"as in the measured method {choice['method']}")
    else:
        xi_t = fs.max_overlap * a
        s = min(1.0, f_load / (k_n * xi_t**1.5))
        src = f"overlap under the contact load {f_load:.3g} N set to {fs.max_overlap:g} a"
    if on.contact_normal and f_load > 0:
        xi_real = (f_load / k_n) ** (2.0 / 3.0)
        xi_soft = (f_load / (s * k_n)) ** (2.0 / 3.0)
        kt_real = float(laws.hertz_contact_stiffness(k_n, xi_real))
        kt_soft = float(laws.hertz_contact_stiffness(s * k_n, xi_soft))
        tc_real, tc_soft = gam / kt_real, gam / kt_soft
        reason = (f"×{s:.3g} ({src}): equilibrium overlap {xi_real / a:.2g} a → {xi_soft / a:.2g} a, "
                  f"overdamped contact time γ/k' {tc_real:.2g} s → {tc_soft:.2g} s")
        sc["contact_time_real_s"] = tc_real
        sc["contact_time_soft_s"] = tc_soft
        sc["overlap_soft"] = xi_soft / a
        if xi_soft > MAX_SOFT_OVERLAP * a:
            raise ConfigError(
                f"forces.contact_stiffness_scale = {s:.3g}: the equilibrium overlap under the contact load "
                f"{f_load:.3g} N would be {xi_soft / a:.2g} a (allowed up to {MAX_SOFT_OVERLAP:g} a); contacts this "
                "soft do not hold the spheres' dipole attraction and the overlapping dipoles collapse into each "
                f"other (measured: compact clusters blow up at any step); use a scale >= "
                f"{f_load / (k_n * (MAX_SOFT_OVERLAP * a) ** 1.5):.3g} or 'auto'")
    else:
        reason = f"×{s:.3g} ({src})"
    dec.append(Decision("contact_stiffness_scale", s, reason))

    return s


def _physics(scene: Scene, sc: dict, magnetization: str, cutoff: float, vdw_cut: float, s: float, on):
    """The :class:`mrinav.dem.model.Physics` of the decisions."""
    fs = scene.forces
    names = {t for t in TERMS if getattr(on, t)}
    eta, rho_f = sc["viscosity_Pa_s"], sc["fluid_density_kg_m3"]
    w = scene.walls
    width = w.width if w.width is not None else math.inf
    flow = Flow(kind=scene.flow.kind, mean_speed=scene.flow.mean_speed,
                width=width, pulsatile_amplitude=scene.flow.pulsatile_amplitude,
                pulsatile_frequency=scene.flow.pulsatile_frequency, dim=scene.dim,
                rate=scene.flow.rate)
    physics = Physics(
        dim=scene.dim, B0=scene.field.B0, gradient=scene.field.gradient, viscosity=eta,
        fluid_density=rho_f, flow=flow, walls=Walls(kind=w.kind, width=width),
        gravity=scene.forces.gravity_vector, hamaker_scale=fs.hamaker_scale,
        vdw_min_gap=fs.vdw_min_gap, vdw_cutoff=vdw_cut, normal_damping=fs.normal_damping,
        tangential_stiffness=fs.tangential_stiffness, tangential_damping=fs.tangential_damping,
        friction=fs.friction, magnetization=magnetization, dipole_cutoff=cutoff,
        contact_stiffness_scale=s, temperature=fs.temperature,
        lambda_f=fs.shielding_force, lambda_m=fs.shielding_torque,
        terms=frozenset(t for t in TERMS if t in names))

    return physics


def _decide_step(scene: Scene, particles, positions, physics, integrator: str, choice, dt_override,
                 dec: list) -> tuple:
    """``(dt [s], number of steps to t_end)``."""
    if dt_override is not None:
        dt = float(dt_override)
        dec.append(Decision("dt", dt, "given by the caller"))
    elif scene.integrator.dt != "auto":
        dt = float(scene.integrator.dt)
        dec.append(Decision("dt", dt, "scene integrator.dt"))
    else:
        safety = None
        if choice is not None and "safety" not in scene.integrator.model_fields_set:
            safety = float(choice.get("step_factor", 1.0))
        dt, why = _auto_step(scene, particles, positions, physics, integrator, safety)
        if safety is not None:
            why += " (the step fraction at which the chosen method was measured)"
        dec.append(Decision("dt", dt, why))
    n_steps = max(1, int(math.ceil(scene.t_end / dt - 1e-9)))
    if n_steps > scene.integrator.max_steps:
        raise ConfigError(f"integrator: t_end = {scene.t_end:g} s needs {n_steps} steps of dt = "
                          f"{dt:.3g} s, above integrator.max_steps = {scene.integrator.max_steps} "
                          f"(shorten t_end, soften contacts or raise max_steps)")

    return dt, n_steps


def _notes(scene: Scene, sc: dict, magnetization: str, on, dec: list) -> None:
    """Notes on the approximations that stay (pulsatile profile, saturated torques, walls)."""
    w = scene.walls
    eta, rho_f = sc["viscosity_Pa_s"], sc["fluid_density_kg_m3"]
    if scene.flow.pulsatile_amplitude > 0 and scene.flow.pulsatile_frequency > 0 and w.width:
        alpha = float(laws.womersley_number(w.width / 2.0, 2 * math.pi * scene.flow.pulsatile_frequency,
                                            rho_f, eta))
        dec.append(Decision("note", "pulsatile",
                            f"quasi-steady pulsatile profile: Womersley α = {alpha:.2g}"
                            + (" < 1, quasi-steady is accurate" if alpha < 1 else
                               " ≥ 1: the quasi-steady profile is an approximation")))
    if magnetization == "saturated" and on.contact_tangential and on.dipole:
        dec.append(Decision("note", "saturated torques",
                            "saturated moments are placed along B0 (an approximation of the "
                            "local field's direction), so their dipole body torques m × B_dip "
                            "are dropped: a moment along the local field feels no torque "
                            "(m × B_local = 0). With them, tangential contacts slowed chain "
                            "alignment ~25x (engine docs, docs/engine.md)"))
    if w.kind != "none":
        lam = 2 * sc["radius_max_m"] / w.width
        dec.append(Decision("note", "wall hydrodynamics",
                            f"wall drag correction not applied: λ = d/l = {lam:.2g}"
                            + (" (negligible, < 0.05)" if lam < 0.05 else " (not negligible)")))



def _auto_step(scene: Scene, particles, positions, physics, integrator: str,
               safety: float | None = None) -> tuple[float, str]:
    """The guard's stable step times ``safety`` (default ``integrator.safety``), with the
    limiting rule."""

    safety = scene.integrator.safety if safety is None else safety

    rules = stable_step(particles, physics, integrator)
    if physics.flow.linear and physics.flow.rate:
        # the guard's approach speed counts the Poiseuille wall shear only: bound the strain
        # of a linear flow per step (neighbours at 2a move by ≤ 0.02 a relative to each other)
        rules["flow_strain"] = FLOW_STRAIN_PER_STEP / abs(physics.flow.rate)
    if not rules:
        dt = scene.t_end / 1000.0
        return dt, "no step rule applies: t_end / 1000"
    rule = min(rules, key=rules.get)
    dt_stable = rules[rule]
    dt = safety * dt_stable
    others = ", ".join(f"{k} {v:.2g} s" for k, v in sorted(rules.items(), key=lambda kv: kv[1]))
    text = RULE_TEXT.get(rule, rule) if rule != "flow_strain" else (
        f"strain of the linear flow per step ≤ {FLOW_STRAIN_PER_STEP:g}")
    return dt, (f"{safety:g} × stable step {dt_stable:.3g} s, limiting rule "
                f"'{rule}' ({text}); all rules: {others}")


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out[k] = _jsonable(v)
        elif isinstance(v, (np.floating, np.integer)):
            out[k] = v.item()
        elif isinstance(v, float) and not math.isfinite(v):
            out[k] = None
        else:
            out[k] = v
    return out
