"""The force terms of the DEM engine: one registry of term objects.

Each :class:`Term` says what the term is and where each of its forms lives, in the spirit of
HOOMD-blue's force objects attached to an integrator and jax-md's energy functions (one
object per interaction, the simulation composes them):

- ``name`` — the term's name (``physics.terms``, the scene's ``forces.<name>`` switch, the
  keys of ``ForceResult.per_term`` / ``energies``, ``summary.json["plan"]["terms"]``);
- ``kind`` — how it is evaluated: ``one_body`` (each sphere alone in the external field or
  the gravity), ``pair`` (over the neighbour list), ``contact`` (over the touching pairs,
  with the tangential history), ``wall`` (each sphere against the vessel wall), ``fluid``
  (the Stokes drag: a force for the inertial integrators, the mobility of the overdamped
  ones) and ``noise`` (Brownian motion: random numbers the integrator draws);
- ``needs`` — what its evaluation reads beyond positions and velocities (:data:`NEEDS`);
- ``potential`` — whether it reports an energy (``compute_forces(..., energies=True)``);
- ``kernel`` / ``switch`` — the compiled kernel that computes it (``module:function``; the
  kernels are fused per kind, so several terms share one and are switched by the named
  argument) — its readable twin is ``reference`` (``module:function``: for a force term the
  function of :mod:`mrinav.dem.forces_ref` that computes the term alone; for the noise the
  integrators' NumPy draw);
- ``plan`` — the plan rule: ``plan(ctx) -> (auto_on, reason_on, reason_off)``, whether the
  term is needed for a scene whose switch is ``auto`` and why (one line each way;
  :func:`mrinav.dem.plan.make_plan` asks every term in registry order);
- ``smooth`` — the force varies on the scale of a radius (not over nanometres as the
  contacts and van der Waals do): the explicit, inertia-corrected part of
  :class:`mrinav.dem.integrators.OverdampedInertial`;
- ``time_scale`` — the entry of the plan's ``scales["dynamic_times_s"]`` the term sets (the
  Stokes number is taken against the time scales of the terms that are on).

Adding a term: write its law in :mod:`mrinav.laws`; its NumPy twin in
:mod:`mrinav.dem.forces_ref` (a function ``name_term(ctx)`` writing ``ctx.out[name]``, named
by ``reference``); its compiled form in a kernel of :mod:`mrinav.dem.kernels_*` behind a
switch argument, called from :func:`mrinav.dem.kernels.compute_forces_numba` (and from the
compiled loop of :mod:`mrinav.dem.multistep`, reading the term's field of
:class:`TermSwitches`, once the term is in its ``LOOP_TERMS``: until then the loop refuses
it); a :class:`Term` here with a plan rule; and a scene
switch ``forces.<name>`` (:class:`mrinav.dem.scene.ForcesSpec`). ``tests/test_dem_terms.py``
checks that every registered term has its twin, its kernel with the switch argument and a
scene switch, and compares the two forms term by term.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Callable

#: What a term's evaluation may need beyond positions and velocities.
NEEDS = {
    "moments": "the magnetic moments (saturated / linear / mutual law, mrinav.dem.magnetics)",
    "neighbours": "the neighbour list (pairs within the term's cutoff)",
    "contact_history": "the tangential displacement of each touching pair (ContactHistory)",
    "walls": "the vessel walls (Physics.walls)",
    "flow": "the carrier flow (Physics.flow) and the viscosity",
    "temperature": "the temperature and a random-number generator (drawn by the integrator)",
}

#: Kinds of :class:`Term`, in the order of the evaluation.
KINDS = ("one_body", "pair", "contact", "wall", "fluid", "noise")


@dataclass(frozen=True)
class PlanContext:
    """What a term's plan rule reads (all SI).

    Attributes
    ----------
    scene : mrinav.dem.scene.Scene
    scales : dict
        :func:`mrinav.dem.plan.scales` of the scene.
    n : int
        Number of spheres.
    tolerance : float
        The scene's ``forces.tolerance`` [-].
    magnetization : str
        The moment law already decided.
    magnetic : bool
        A field acts on magnetisable spheres.
    has_gradient : bool
        The field has a gradient.
    """

    scene: Any
    scales: dict
    n: int
    tolerance: float
    magnetization: str
    magnetic: bool
    has_gradient: bool


@dataclass(frozen=True)
class Term:
    """One force term (see the module docstring for each attribute)."""

    name: str
    kind: str
    needs: frozenset
    potential: bool
    kernel: str
    switch: str
    reference: str
    plan: Callable[[PlanContext], tuple]
    time_scale: str | None = None
    smooth: bool = False
    summary: str = ""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"Term.kind = {self.kind!r}: allowed one of {', '.join(KINDS)}")
        unknown = set(self.needs) - set(NEEDS)
        if unknown:
            raise ValueError(f"Term.needs = {sorted(unknown)}: allowed a subset of {', '.join(NEEDS)}")
        object.__setattr__(self, "needs", frozenset(self.needs))


# ---------------------------------------------------------------------------------------
# Plan rules: (auto_on, reason_on, reason_off) of a scene whose switch is "auto"
# ---------------------------------------------------------------------------------------


def _plan_field(c: PlanContext) -> tuple:
    sc = c.scales
    along = c.magnetization in ("saturated", "linear")
    return (c.magnetic and (c.has_gradient or not along),
            (f"field force ∇(m·B) = {sc['gradient_force_N']:.3g} N" if c.has_gradient else
             "field torque m × B0 (moments follow the local field, not only B0)"),
            ("no field: B0 = 0 and G = 0" if not c.magnetic else
             "no gradient, so ∇(m·B) = 0, and the moments lie along B0, so m × B0 = 0 "
             "(the moments still follow B0)"))


def _plan_dipole(c: PlanContext) -> tuple:
    return (c.magnetic and c.n >= 2,
            f"head-to-tail force at contact F_dd = {c.scales['dipole_contact_force_N']:.3g} N (Eqs. 10-11)",
            "single particle" if c.n < 2 else "no field: moments are zero")


def _plan_contact_normal(c: PlanContext) -> tuple:
    return (c.n >= 2, "Hertz contact with damping (Eq. 17) between touching spheres", "single particle")


def _plan_contact_tangential(c: PlanContext) -> tuple:
    mu = c.scene.forces.friction
    frictionless = mu is not None and mu == 0.0
    return (c.n >= 2 and not frictionless,
            "tangential spring-damper with contact history (Eqs. 15, 16, 18)"
            + (", no Coulomb limit (contacts never slide)" if mu is None else f", Coulomb cap μ = {mu:g}"),
            "single particle" if c.n < 2 else
            "frictionless contacts: Coulomb coefficient μ = 0 caps |F_t| ≤ μ|F_n| at 0 "
            "(dry friction neglected, as the paper)")


def _plan_wall(c: PlanContext) -> tuple:
    w = c.scene.walls
    return (w.kind != "none", (f"{w.kind} walls, width {w.width:.3g} m" if w.width else ""),
            "no walls term: unbounded")


def _plan_drag(c: PlanContext) -> tuple:
    return (True, f"Stokes drag and torque in the local flow (Eqs. 19-22), γ = 6πηa = "
            f"{c.scales['drag_coefficient_Ns_per_m']:.3g} N·s/m", "")


def _plan_gravity(c: PlanContext) -> tuple:
    sc, tol = c.scales, c.tolerance
    f_ref = max(sc["dipole_contact_force_N"], sc["gradient_force_N"], sc["vdw_contact_force_N"], 1e-300)
    g_ratio = sc["buoyant_weight_N"] / f_ref
    sed = sc["buoyant_weight_N"] / sc["drag_coefficient_Ns_per_m"] * c.scene.t_end / sc["radius_median_m"]
    return (sc["buoyant_weight_N"] > 0 and (g_ratio >= tol or sed >= 0.1),
            f"F_g/F_max = {g_ratio:.2g}, sedimentation over t_end = {sed:.2g} a",
            f"F_g/F_max = {g_ratio:.2g} < tolerance {tol:g} and sedimentation over t_end = {sed:.2g} a"
            if sc["buoyant_weight_N"] > 0 else "neutrally buoyant (or zero gravity)")


def _plan_vdw(c: PlanContext) -> tuple:
    sc, tol = c.scales, c.tolerance
    f_dd = sc["dipole_contact_force_N"]
    v_ratio = sc["vdw_contact_force_N"] / max(f_dd, sc["gradient_force_N"], 1e-300)
    return (sc["vdw_contact_force_N"] > 0 and c.n >= 2 and (v_ratio >= tol or f_dd == 0),
            f"F_vdw(δ = {c.scene.forces.vdw_min_gap:.2g} m)/F_dd = {v_ratio:.2g} (Eqs. 24-25)",
            "single particle" if c.n < 2 else
            ("Hamaker constant 0" if sc["vdw_contact_force_N"] == 0 else
             f"F_vdw(δ)/F_dd = {v_ratio:.2g} < tolerance {tol:g}"))


#: Brownian motion is dropped when the dipolar coupling exceeds this and the diffusion
#: length over the run is below 10 % of the radius.
BROWNIAN_MAX_COUPLING = 100.0


def _plan_brownian(c: PlanContext) -> tuple:
    sc = c.scales
    temp = c.scene.forces.temperature
    needed = (sc["dipolar_coupling"] < BROWNIAN_MAX_COUPLING
              or sc["diffusion_length_m"] >= 0.1 * sc["radius_median_m"])
    return (temp > 0 and needed,
            f"dipolar coupling λ = {sc['dipolar_coupling']:.3g}, diffusion length over t_end "
            f"{sc['diffusion_length_m'] / sc['radius_median_m']:.2g} a",
            f"Brownian off: dipolar coupling λ = {sc['dipolar_coupling']:.3g} ≥ "
            f"{BROWNIAN_MAX_COUPLING:g}, m|B0|/kT = {sc['zeeman_ratio']:.3g}, diffusion length over "
            f"t_end {sc['diffusion_length_m'] / sc['radius_median_m']:.2g} a < 0.1 a"
            if temp > 0 else "temperature 0 K")


# ---------------------------------------------------------------------------------------
# The registry
# ---------------------------------------------------------------------------------------

_BODY = "mrinav.dem.kernels_body:one_body_kernel"
_PAIRS = "mrinav.dem.kernels_pairs:pair_kernel"
_CONTACTS = "mrinav.dem.kernels_contacts:contact_kernel"
_REF = "mrinav.dem.forces_ref:"

#: The registered terms, in evaluation order (the order of :data:`TERMS`).
REGISTRY: dict[str, Term] = {t.name: t for t in (
    Term(name="field", kind="one_body", needs={"moments"}, potential=True, kernel=_BODY, switch="do_field",
         reference=_REF + "field_term", plan=_plan_field, time_scale="gradient_drift", smooth=True,
         summary="force ∇(m·B) = Gᵀ m and torque m × B of the external field (Eqs. 8-9)"),
    Term(name="dipole", kind="pair", needs={"moments", "neighbours"}, potential=True, kernel=_PAIRS,
         switch="do_dip", reference=_REF + "dipole_term", plan=_plan_dipole, time_scale="dipole_approach",
         smooth=True, summary="dipole-dipole force (and torque, mutual induction only) within the cutoff "
                              "(Eqs. 10-11)"),
    Term(name="contact_normal", kind="contact", needs={"neighbours"}, potential=True, kernel=_CONTACTS,
         switch="do_normal", reference=_REF + "contact_normal_term", plan=_plan_contact_normal,
         summary="Hertz normal contact with damping (Eq. 17)"),
    Term(name="contact_tangential", kind="contact", needs={"neighbours", "contact_history"}, potential=False,
         kernel=_CONTACTS, switch="do_tang", reference=_REF + "contact_tangential_term",
         plan=_plan_contact_tangential,
         summary="tangential spring-damper with history and Coulomb cap (Eqs. 15, 16, 18)"),
    Term(name="wall", kind="wall", needs={"walls", "contact_history"}, potential=True,
         kernel="mrinav.dem.kernels_contacts:wall_kernel", switch="kind", reference=_REF + "wall_term",
         plan=_plan_wall, summary="Hertz and tangential contact with the channel or pipe wall"),
    Term(name="drag", kind="fluid", needs={"flow"}, potential=False, kernel=_BODY, switch="do_drag",
         reference=_REF + "drag_term", plan=_plan_drag, time_scale="shear",
         summary="Stokes drag and torque in the local flow (Eqs. 19-22)"),
    Term(name="gravity", kind="one_body", needs=set(), potential=True, kernel=_BODY, switch="do_grav",
         reference=_REF + "gravity_term", plan=_plan_gravity, time_scale="sedimentation", smooth=True,
         summary="weight minus buoyancy (Eq. 23)"),
    Term(name="vdw", kind="pair", needs={"neighbours"}, potential=True, kernel=_PAIRS, switch="do_vdw",
         reference=_REF + "vdw_term", plan=_plan_vdw,
         summary="van der Waals sphere-sphere attraction held at the minimum gap (Eqs. 24-25)"),
    Term(name="brownian", kind="noise", needs={"temperature"}, potential=False,
         kernel="mrinav.dem.kernels_body:overdamped_update", switch="noise_v",
         reference="mrinav.dem.integrators:brownian_forces", plan=_plan_brownian,
         summary="thermal random force and torque, the fluctuation partner of the drag (drawn by the "
                 "integrator)"),
)}

#: Names of the force terms, in evaluation order.
TERMS = tuple(REGISTRY)


def names(*, kinds=None, needs=None, potential=None) -> frozenset:
    """Names of the registered terms of one of ``kinds``, needing any of ``needs``, and (if
    given) with or without an energy."""
    out = set()
    for t in REGISTRY.values():
        if kinds is not None and t.kind not in kinds:
            continue
        if needs is not None and not (t.needs & set(needs)):
            continue
        if potential is not None and t.potential != potential:
            continue
        out.add(t.name)
    return frozenset(out)


def ordered(terms) -> tuple:
    """``terms`` in registry order."""
    return tuple(t for t in TERMS if t in terms)


#: Terms that have a potential energy (reported by ``compute_forces(..., energies=True)``).
POTENTIAL_TERMS = ordered(names(potential=True))
#: Terms that need the moments (the moments are computed when one of them is on).
MAGNETIC_TERMS = names(needs=("moments",))
#: Terms evaluated over the neighbour list (pair laws and contacts): each divides by a
#: centre distance, so coincident spheres are refused when one is on.
PAIR_TERMS = names(kinds=("pair", "contact"))
#: Contact terms between spheres.
CONTACT_TERMS = names(kinds=("contact",))
#: Terms with a contact (pairs or wall): their tangential history and overlaps.
TOUCH_TERMS = names(kinds=("contact", "wall"))
#: The Stokes drag (the mobility of the overdamped integrators).
DRAG = "drag"
#: Brownian motion (drawn by the integrators, never a kernel's force).
BROWNIAN = "brownian"
#: Terms the overdamped integrators do not add as forces: the drag is their mobility, the
#: noise their random displacement.
MOBILITY_TERMS = names(kinds=("fluid", "noise"))
#: Smooth terms (no contact stiffness): the explicit part of the inertial-overdamped split.
SMOOTH_TERMS = frozenset(t.name for t in REGISTRY.values() if t.smooth)

#: One boolean per term (named by the term), the compiled kernels' switches.
TermSwitches = namedtuple("TermSwitches", TERMS)


def switches(terms) -> TermSwitches:
    """Which of the registered terms are in ``terms`` (a :class:`TermSwitches`)."""
    return _switches(terms if isinstance(terms, frozenset) else frozenset(terms))


@lru_cache(maxsize=256)
def _switches(terms: frozenset) -> TermSwitches:
    return TermSwitches(*(t in terms for t in TERMS))


def time_terms() -> dict:
    """``{time scale: term}``: the term whose pace each ``scales["dynamic_times_s"]`` entry is."""
    return {t.time_scale: t.name for t in REGISTRY.values() if t.time_scale is not None}


def plan_rule(name: str, ctx: PlanContext) -> tuple:
    """``(auto_on, reason_on, reason_off)`` of term ``name`` for the scene of ``ctx``."""
    return REGISTRY[name].plan(ctx)


def describe() -> list[str]:
    """One line per registered term: name, kind, needs, energy, summary."""
    return [f"{t.name:<20s} {t.kind:<9s} needs {', '.join(sorted(t.needs)) or '-':<36s} "
            f"{'energy' if t.potential else '':<7s} {t.summary}" for t in REGISTRY.values()]


__all__ = ["Term", "PlanContext", "REGISTRY", "TERMS", "NEEDS", "KINDS", "names", "ordered",
           "POTENTIAL_TERMS", "MAGNETIC_TERMS", "PAIR_TERMS", "CONTACT_TERMS", "TOUCH_TERMS", "DRAG",
           "BROWNIAN", "MOBILITY_TERMS", "SMOOTH_TERMS", "TermSwitches", "switches", "time_terms",
           "plan_rule", "describe", "BROWNIAN_MAX_COUPLING"]
