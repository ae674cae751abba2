"""Scenes of the aggregation simulator: validated configuration records and their builders.

A scene is a TOML file (or the same nested dict / :class:`Scene` record in Python) with the
tables below. Every quantity is SI; TOML may write it with a unit (``radius = "200 nm"``,
``B0 = ["3 T", 0, 0]``, ``mean_speed = "5 cm/s"``). Validation errors are one line naming
the field, the value and what is allowed (:class:`mrinav.config.ConfigError`).

.. code-block:: toml

    name = "example"
    dim = 2                      # 2 or 3
    seed = 1
    t_end = "200 us"

    [particles]
    count = 80
    radius = "200 nm"            # median radius
    size_distribution = "mono"   # mono | lognormal | uniform
    radius_spread = 0.0          # lognormal: σ of ln a; uniform: relative half-width
    material = "magnetite"       # preset, or a table {preset = "...", saturation_magnetization = ...}

    [placement]
    kind = "random"              # random | lattice | explicit | file
    center = [0, 0, 0]
    size = ["20 um", "8 um", 0]  # region edge lengths (omit to derive from `fraction`)
    fraction = 0.05              # area (2-D) / volume (3-D) fraction when `size` is omitted
    min_gap = "10 nm"            # random: smallest surface gap
    # spacing = "1 um"           # lattice: centre spacing ("auto": from the region)
    # positions = [[0, 0, 0], ["1 um", 0, 0]]   # explicit
    # file = "start.npy"         # file: .npy, .csv/.txt ([N, 2|3] in m) or .xyz (ours, nm)

    [fluid]
    preset = "blood"             # blood | plasma; viscosity / density override it

    [walls]
    kind = "channel"             # none | channel (planes y = ±width/2) | pipe (3-D)
    width = "10 um"

    [flow]
    kind = "poiseuille"          # none | uniform | poiseuille (along +x)
    mean_speed = "5 cm/s"

    [field]
    B0 = ["3 T", 0, 0]
    gradient = [[0, 0, 0], [0, 0, 0], [0, 0, 0]]   # G[i][j] = ∂B_i/∂x_j [T/m], symmetric, traceless

    [forces]                     # each term: "auto" (the plan decides), "on" or "off"
    vdw = "auto"
    magnetization = "auto"       # auto | saturated | linear | mutual
    dipole_cutoff = "auto"       # auto | "none" | centre distance in diameters

    [integrator]
    kind = "auto"                # auto | overdamped | newton_euler
    dt = "auto"

    [output]
    frames = 200

The builders (:func:`sample_radii`, :func:`initial_positions`, :func:`build_particles`)
turn a scene into arrays; all random draws come from :func:`rng_streams`, seeded by
``scene.seed``, so the same scene gives the same particles.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import BeforeValidator, Field, field_validator

from mrinav.analysis import positions_3d
from mrinav.config import QUANTITY, ConfigError, Quantity, Record, load, load_toml, parse_quantity
from mrinav.constants import FLUIDS, G_ACC, MATERIALS, T_BODY, VDW_MIN_GAP, Material
from mrinav.dem.guard import coincident_message, coincident_pair
from mrinav.dem.model import Particles, maxwell_message
from mrinav.dem.terms import TERMS

__all__ = [
    "Scene", "ParticlesSpec", "MaterialSpec", "PlacementSpec", "FluidSpec", "WallsSpec",
    "FlowSpec", "FieldSpec", "ForcesSpec", "IntegratorSpec", "OutputSpec",
    "load_scene", "check_scene", "scenario_names", "scenario_path", "scene_material", "rng_streams",
    "sample_radii", "initial_positions", "build_particles", "fluid_values", "TERM_SWITCHES",
]


def _auto_or_quantity(v: Any) -> Any:
    if isinstance(v, str) and v.strip().lower() == "auto":
        return "auto"
    return parse_quantity(v)


def _auto_none_or_quantity(v: Any) -> Any:
    if isinstance(v, str) and v.strip().lower() in ("auto", "none"):
        return v.strip().lower()
    return parse_quantity(v)


#: ``"auto"`` or a quantity (number or unit string).
AutoQuantity = Annotated[Union[Literal["auto"], float], BeforeValidator(_auto_or_quantity), QUANTITY]
#: ``"auto"``, ``"none"`` or a quantity.
AutoNoneQuantity = Annotated[Union[Literal["auto", "none"], float],
                             BeforeValidator(_auto_none_or_quantity), QUANTITY]
Switch = Literal["auto", "on", "off"]


def _vector(v: Any) -> Any:
    if isinstance(v, (list, tuple)):
        vals = [parse_quantity(x) for x in v]
        if len(vals) == 2:
            vals.append(0.0)
        if len(vals) != 3:
            raise ValueError(f"needs 2 or 3 components, got {len(vals)}")
        return vals
    raise ValueError("needs a list of 2 or 3 numbers")


Vector = Annotated[tuple[float, float, float], BeforeValidator(_vector), QUANTITY]


def _matrix(v: Any) -> Any:
    if isinstance(v, (list, tuple)) and len(v) == 3:
        return [_vector(row) for row in v]
    raise ValueError("needs a 3×3 list of lists [T/m]")


Matrix = Annotated[tuple[Vector, Vector, Vector], BeforeValidator(_matrix)]


def _check_range(name: str, v: float, lo: float, hi: float, lo_open=True, hi_open=False,
                 unit: str = "") -> None:
    ok_lo = v > lo if lo_open else v >= lo
    ok_hi = v < hi if hi_open else v <= hi
    if not (ok_lo and ok_hi and math.isfinite(v)):
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(f"{name} {v!r} outside the allowed range {lb}{lo:g}, {hi:g}{rb}{unit}")


def _auto_or_range(name: str, v, lo: float, hi: float, unit: str = ""):
    """``v`` unchanged if it is ``"auto"`` or in ``(lo, hi]`` (ValueError naming the field
    and the range otherwise)."""
    if v != "auto":
        _check_range(name, v, lo, hi, unit=unit)
    return v


# ---------------------------------------------------------------------------------------
# Records
# ---------------------------------------------------------------------------------------


class MaterialSpec(Record):
    """Particle material: a preset, optionally with fields overridden."""

    preset: Literal["magnetite", "composite_50"] = "magnetite"
    """Base material (:data:`mrinav.constants.MATERIALS`)."""
    relative_permeability: Quantity | None = Field(None, ge=1.0, le=1e6)
    """μ_r [-] of the particle (Eq. 12, K = (μ_r − 1)/(μ_r + 2)); None: the preset's."""
    saturation_magnetization: Quantity | None = Field(None, gt=0.0, le=2e6)
    """Saturation magnetisation of the magnetic phase M_s [A/m]; None: the preset's."""
    magnetic_fraction: float | None = Field(None, gt=0.0, le=1.0)
    """Magnetic volume fraction φ [-]; None: the preset's."""
    density: Quantity | None = Field(None, gt=0.0, le=3e4)
    """Particle density [kg/m³]; None: the preset's."""
    youngs_modulus: Quantity | None = Field(None, gt=0.0, le=2e12)
    """Young's modulus E [Pa]; None: the preset's."""
    poisson_ratio: float | None = Field(None, gt=-1.0, lt=0.5)
    """Poisson ratio ν [-]; None: the preset's."""
    hamaker_constant: Quantity | None = Field(None, ge=0.0, le=1e-18)
    """Hamaker constant across the fluid A [J]; None: the preset's."""


def _material_spec(v: Any) -> Any:
    if isinstance(v, str):
        return {"preset": v}
    return v


class ParticlesSpec(Record):
    """Number, size and material of the spheres."""

    count: int = Field(80, ge=1, le=2_000_000)
    """Number of spheres N."""
    radius: Quantity = Field(200e-9, gt=0.0, le=1e-3)
    """Median sphere radius a [m]."""
    size_distribution: Literal["mono", "lognormal", "uniform"] = "mono"
    """``mono``: all radii equal; ``lognormal``: ln a normal with median ``radius`` and
    standard deviation ``radius_spread``; ``uniform``: a uniform in
    ``radius·(1 ± radius_spread)``."""
    radius_spread: float = Field(0.0, ge=0.0, le=0.9)
    """Spread of the size distribution [-] (see ``size_distribution``)."""
    material: Annotated[MaterialSpec, BeforeValidator(_material_spec)] = MaterialSpec()
    """Material preset name, or a table with ``preset`` and field overrides."""


class PlacementSpec(Record):
    """Initial positions."""

    kind: Literal["random", "lattice", "explicit", "file"] = "random"
    """``random``: uniform without overlap in the region; ``lattice``: square (2-D) /
    cubic (3-D) lattice centred in the region; ``explicit``: ``positions``; ``file``:
    ``file``."""
    center: Vector = (0.0, 0.0, 0.0)
    """Centre of the region [m]."""
    size: Vector | None = None
    """Edge lengths of the (box) region [m]; None: a square/cube holding the spheres at
    ``fraction``, limited across the vessel by the walls."""
    fraction: float = Field(0.05, gt=0.0, le=0.5)
    """Area (2-D) or volume (3-D) fraction of the spheres in the region when ``size`` is
    omitted [-]."""
    min_gap: Quantity = Field(0.0, ge=0.0, le=1e-3)
    """Random placement: smallest surface gap between spheres and to the walls [m]."""
    max_attempts: int = Field(200_000, ge=1, le=100_000_000)
    """Random placement: total trial positions before giving up."""
    spacing: AutoQuantity = "auto"
    """Lattice: centre spacing [m]; ``auto``: the largest spacing that fits the region."""
    positions: list[Vector] | None = None
    """Explicit: one [x, y, z] per sphere [m] (2 components allowed, z = 0)."""
    file: str | None = None
    """File: ``.npy`` / ``.csv`` / ``.txt`` array [N, 2|3] in m, or an extended-XYZ file
    written by ``mrinav simulate`` (positions in nm; the last frame is used). A relative
    path is taken from the scene file's folder."""

    @field_validator("spacing")
    @classmethod
    def _spacing(cls, v):
        return _auto_or_range("spacing", v, 0.0, 1.0, unit=" m")


class FluidSpec(Record):
    """Carrier fluid."""

    preset: Literal["blood", "plasma"] = "blood"
    """Base fluid (:data:`mrinav.constants.FLUIDS`)."""
    viscosity: Quantity | None = Field(None, gt=0.0, le=10.0)
    """Dynamic viscosity η [Pa·s]; None: the preset's."""
    density: Quantity | None = Field(None, ge=0.0, le=2e4)
    """Density ρ_f [kg/m³]; None: the preset's."""


class WallsSpec(Record):
    """Vessel walls (the vessel axis is x)."""

    kind: Literal["none", "channel", "pipe"] = "none"
    """``none``: unbounded; ``channel``: planes y = ±width/2; ``pipe``: a cylinder of
    diameter ``width`` around the x axis (3-D only)."""
    width: Quantity | None = Field(None, gt=0.0, le=1.0)
    """Channel width / pipe diameter l [m] (required for channel and pipe)."""


class FlowSpec(Record):
    """Blood flow along +x."""

    kind: Literal["none", "uniform", "poiseuille", "shear", "extension"] = "none"
    """``uniform`` (plug) flow, or laminar ``poiseuille`` flow (needs walls); the unbounded
    linear flows of the aggregation studies (no walls): ``shear`` u = (v̄ + γ̇ y, 0, 0) and
    planar ``extension`` u = (v̄ + ε̇ x, −ε̇ y, 0), with γ̇ or ε̇ = ``rate``."""
    rate: Quantity = Field(0.0, ge=-1e9, le=1e9)
    """Shear rate γ̇ (``shear``) or strain rate ε̇ (``extension``) [1/s]."""
    mean_speed: Quantity = Field(0.0, ge=-10.0, le=10.0)
    """Cross-section mean speed v̄ [m/s]."""
    pulsatile_amplitude: float = Field(0.0, ge=0.0, le=1.0)
    """Relative amplitude of v̄(t) = v̄ (1 + A sin 2πft) (quasi-steady) [-]."""
    pulsatile_frequency: Quantity = Field(0.0, ge=0.0, le=1e4)
    """Pulsation frequency f [Hz]."""


class FieldSpec(Record):
    """Scanner field: ``B(x) = B0 + G x``."""

    B0: Vector = (0.0, 0.0, 0.0)
    """Uniform field [T] (3 components; 2 allowed, B_z = 0)."""
    gradient: Matrix = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    """Gradient G[i][j] = ∂B_i/∂x_j [T/m]; symmetric and traceless (∇×B = 0, ∇·B = 0),
    else refused with the offending entries and a completion (for scanner channels
    G_x, G_y, G_z along B0 = z: [[−G_z/2, 0, G_x], [0, −G_z/2, G_y], [G_x, G_y, G_z]],
    :func:`mrinav.dem.model.scanner_gradient`)."""

    @field_validator("B0")
    @classmethod
    def _b0(cls, v):
        for x in v:
            _check_range("B0 component", x, -20.0, 20.0, lo_open=False, unit=" T")
        return v

    @field_validator("gradient")
    @classmethod
    def _g(cls, v):

        for row in v:
            for x in row:
                _check_range("gradient component", x, -100.0, 100.0, lo_open=False, unit=" T/m")
        msg = maxwell_message(v, name=None)
        if msg:
            raise ValueError(msg)
        return v


#: Scene switch field for each force term: the registry's names (:data:`mrinav.dem.terms.TERMS`;
#: :class:`ForcesSpec` declares one switch per term, ``tests/test_dem_terms.py`` checks).
TERM_SWITCHES = TERMS


class ForcesSpec(Record):
    """Force-term switches and parameters. A switch ``auto`` lets the plan decide."""

    field: Switch = "auto"
    """External-field force and torque (Eqs. 8–9)."""
    dipole: Switch = "auto"
    """Dipole–dipole interaction (Eqs. 10–11)."""
    contact_normal: Switch = "auto"
    """Hertz normal contact with damping (Eq. 17)."""
    contact_tangential: Switch = "auto"
    """Tangential spring-damper with contact history (Eqs. 15, 16, 18)."""
    wall: Switch = "auto"
    """Particle–wall contact."""
    drag: Switch = "auto"
    """Stokes drag and torque in the local flow (Eqs. 19–22)."""
    gravity: Switch = "auto"
    """Weight minus buoyancy (Eq. 23)."""
    vdw: Switch = "auto"
    """Van der Waals attraction (Eqs. 24–25)."""
    brownian: Switch = "auto"
    """Thermal (Brownian) forces, overdamped Langevin."""
    tolerance: float = Field(1e-3, gt=0.0, le=0.5)
    """Relative force below which the plan drops an ``auto`` term, and the target error of
    the dipole cutoff [-]."""
    magnetization: Literal["auto", "saturated", "linear", "mutual"] = "auto"
    """Moment law: ``saturated`` |m| = M_s V_m along the field; ``linear`` Eq. 12 in the
    external field, capped; ``mutual`` Eqs. 10–12 coupled, capped; ``auto``: the plan."""
    dipole_cutoff: AutoNoneQuantity = "auto"
    """Centre-distance cutoff of the dipole sum in sphere diameters [-]; ``none``: all pairs;
    ``auto``: all pairs for N ≤ 2000, else the smallest of 4, 6, 8, 12 diameters whose
    estimated error is below ``tolerance``."""
    vdw_cutoff: AutoNoneQuantity = "auto"
    """Surface-gap cutoff of the van der Waals sum in sphere diameters [-]; ``auto``: where the
    force falls below ``tolerance`` of its contact value; ``none``: no cutoff."""
    hamaker_scale: float = Field(1.0, ge=0.0, le=1e3)
    """Multiplier on the material's Hamaker constant [-]."""
    vdw_min_gap: Quantity = Field(VDW_MIN_GAP, gt=0.0, le=1e-6)
    """Minimum surface gap δ of the vdW law [m] (paper: 0.4 nm)."""
    normal_damping: float = Field(0.3, ge=0.0, le=10.0)
    """Normal contact damping ratio ζ_n [-]."""
    tangential_stiffness: float = Field(0.84, ge=0.0, le=10.0)
    """k_t over the normal tangent stiffness [-] (Mindlin 2(1−ν)/(2−ν) ≈ 0.84)."""
    tangential_damping: float = Field(0.3, ge=0.0, le=10.0)
    """Tangential damping ratio ζ_t [-]."""
    friction: float | None = Field(None, ge=0.0, le=10.0)
    """Coulomb coefficient μ (|F_t| ≤ μ|F_n|); None: no dry friction (the paper)."""
    contact_stiffness_scale: AutoQuantity = "auto"
    """Multiplier s [-] on the Hertz constant (1 = real Hertz); ``auto``: the plan softens the
    contacts until the overlap under the largest dipole force reaches ``max_overlap``
    (never stiffer than real Hertz)."""
    max_overlap: float = Field(0.02, gt=0.0, le=0.2)
    """Target relative overlap ξ/a for ``contact_stiffness_scale = "auto"`` [-]."""
    temperature: Quantity = Field(T_BODY, ge=0.0, le=2000.0)
    """Temperature for Brownian motion [K]."""
    shielding_force: float = Field(1.0, gt=0.0, le=1.0)
    """Drag shielding factor λ_f (Eq. 19) [-]."""
    shielding_torque: float = Field(1.0, gt=0.0, le=1.0)
    """Drag-torque shielding factor λ_m (Eq. 20) [-]."""
    gravity_vector: Vector = (0.0, -G_ACC, 0.0)
    """Gravitational acceleration [m/s²] (default: −y, across a horizontal vessel)."""

    @field_validator("dipole_cutoff", "vdw_cutoff")
    @classmethod
    def _cutoff(cls, v):
        if v not in ("auto", "none"):
            _check_range("cutoff", v, 1.0, 1e4, lo_open=False, unit=" diameters")
        return v

    @field_validator("contact_stiffness_scale")
    @classmethod
    def _scale(cls, v):
        return _auto_or_range("contact_stiffness_scale", v, 0.0, 1.0)


class IntegratorSpec(Record):
    """Time integration."""

    kind: Literal["auto", "overdamped", "newton_euler", "rigid_overdamped", "drag_exact",
                  "overdamped_inertial"] = "auto"
    """``newton_euler``: the paper's explicit inertial scheme (Eqs. 6–7), the reference;
    ``overdamped``: inertia-free; ``auto``: overdamped when the Stokes number is small (or,
    with ``tolerance``, the fastest method measured within it);
    ``drag_exact``: Newton–Euler with the Stokes drag solved exactly (inertia kept, the step
    set by the contacts only); ``overdamped_inertial``: overdamped with the first-order
    inertial correction ``v = v₀ − τ_m Dv₀/Dt``;
    ``rigid_overdamped``: every bonded cluster at the start of each output interval moves
    as one rigid body (:mod:`mrinav.dem.rigid`, RPY hydrodynamics between its spheres), for
    the transport of agglomerates over distances far beyond their internal time scales."""
    dt: AutoQuantity = "auto"
    """Time step [s]; ``auto``: the guard's stable step times ``safety``."""
    safety: float = Field(0.5, gt=0.0, le=1.0)
    """Fraction of the stable step used by ``dt = "auto"`` [-]."""
    policy: Literal["refuse", "adapt"] = "adapt"
    """When the step guard finds a step unstable: ``refuse`` stops with its message,
    ``adapt`` halves the step (down to 1/1024 of it) and carries on."""
    max_steps: int = Field(20_000_000, ge=1, le=10**10)
    """Upper bound on the number of steps; a scene needing more is refused up front."""
    tolerance: Quantity | None = None
    """Largest relative error [-] the run may have (``"2%"`` or 0.02): with ``kind = "auto"``
    the plan picks the fastest method whose measured error on a matching benchmark scene
    (``mrinav bench dem``, shipped as ``mrinav/data/dem_accuracy.json``) is within it, and
    says why. ``None`` (default): the plan's physics rules alone."""

    @field_validator("tolerance")
    @classmethod
    def _tolerance(cls, v):
        if v is not None:
            _check_range("tolerance", v, 0.0, 1.0)
        return v

    @field_validator("dt")
    @classmethod
    def _dt(cls, v):
        return _auto_or_range("dt", v, 0.0, 1.0, unit=" s")


class OutputSpec(Record):
    """What ``mrinav simulate`` writes."""

    frames: int = Field(200, ge=2, le=100_000)
    """Trajectory frames, evenly spaced over [0, t_end] (the output interval is
    t_end/(frames − 1))."""
    snapshots: int = Field(6, ge=0, le=24)
    """Snapshots in ``snapshots.png`` (and one PNG each)."""
    animation: bool = True
    """Write ``animation.gif``."""
    animation_frames: int = Field(80, ge=2, le=1000)
    """Largest number of frames in the GIF."""
    xyz: bool = True
    """Write ``trajectory.xyz`` (extended XYZ)."""
    plots: bool = True
    """Write ``snapshots.png``, ``forces.png``, ``chains.png``."""
    force_history: bool = True
    """Record the force of every term on every sphere at each frame."""
    bond_tolerance: float = Field(0.05, ge=0.0, le=1.0)
    """Relative bond tolerance of the cluster analysis [-]."""
    checkpoint_every: Quantity = Field(10.0, gt=0.0, le=1e6)
    """Wall-clock seconds [s] between checkpoints (at frame boundaries)."""


class Scene(Record):
    """A complete scene of the aggregation simulator."""

    name: str = "scene"
    """Scene name (used in plots)."""
    description: str = ""
    """Free text."""
    dim: Literal[2, 3] = 2
    """2 (the paper's planar model, motion in x–y) or 3."""
    seed: int = Field(0, ge=0, le=2**63 - 1)
    """Seed of all random draws (radii, placement, Brownian forces)."""
    t_end: Quantity = Field(1e-4, gt=0.0, le=1e4)
    """Simulated duration [s]."""
    particles: ParticlesSpec = ParticlesSpec()
    placement: PlacementSpec = PlacementSpec()
    fluid: FluidSpec = FluidSpec()
    walls: WallsSpec = WallsSpec()
    flow: FlowSpec = FlowSpec()
    field: FieldSpec = FieldSpec()
    forces: ForcesSpec = ForcesSpec()
    integrator: IntegratorSpec = IntegratorSpec()
    output: OutputSpec = OutputSpec()


def check_scene(scene: Scene) -> Scene:
    """Cross-field checks of a scene; :class:`ConfigError` naming the field on failure."""
    w, f, p = scene.walls, scene.flow, scene.placement
    if w.kind != "none" and w.width is None:
        raise ConfigError(f"walls.width: required for walls.kind = {w.kind!r}")
    if w.kind == "pipe" and scene.dim != 3:
        raise ConfigError("walls.kind = 'pipe': needs dim = 3 (use 'channel' in 2-D)")
    if f.kind == "poiseuille" and w.kind == "none":
        raise ConfigError("flow.kind = 'poiseuille': needs walls.kind = 'channel' or 'pipe' "
                          "(the profile is set by the vessel width)")
    if f.kind in ("shear", "extension") and w.kind != "none":
        raise ConfigError(f"flow.kind = {f.kind!r}: an unbounded linear flow; needs walls.kind = 'none'")
    if p.kind == "explicit":
        if not p.positions:
            raise ConfigError("placement.positions: required for placement.kind = 'explicit'")
        if len(p.positions) != scene.particles.count:
            raise ConfigError(f"placement.positions: {len(p.positions)} positions given, "
                              f"particles.count = {scene.particles.count}")
    if p.kind == "file" and not p.file:
        raise ConfigError("placement.file: required for placement.kind = 'file'")
    if w.kind != "none" and 2.0 * scene.particles.radius >= w.width:
        raise ConfigError(f"walls.width = {w.width!r}: must exceed the sphere diameter "
                          f"{2 * scene.particles.radius:g} m")
    return scene


# ---------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------


def scenario_names() -> list[str]:
    """Names of the scenarios shipped in :mod:`mrinav.scenarios`."""
    root = resources.files("mrinav") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def scenario_path(name: str) -> Path:
    """Path of the shipped scenario ``name`` (:class:`ConfigError` if there is none)."""
    names = scenario_names()
    if name not in names:
        close = difflib.get_close_matches(name, names, n=1, cutoff=0.0)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"scene {name!r}: not a file and not a scenario{hint} "
                          f"(scenarios: {', '.join(names)})")
    return Path(str(resources.files("mrinav") / "scenarios" / f"{name}.toml"))


def load_scene(source: Any = None, /, **overrides: Any) -> Scene:
    """A validated :class:`Scene` from a TOML path, a scenario name, a dict or a Scene.

    Parameters
    ----------
    source : str, Path, Mapping, Scene or None
        A TOML file, the name of a shipped scenario (``"chains-80"``), a dict of fields, a
        Scene, or None (defaults).
    **overrides
        Fields replacing (nested dicts merging into) the source's.

    Raises
    ------
    ConfigError
        One line naming the offending field, value and allowed range.
    """
    base: Path | None = None
    if isinstance(source, (str, Path)) and not isinstance(source, Scene):
        p = Path(source)
        if p.suffix == ".toml" or p.exists():
            base = p.parent
            data = load_toml(p)
        else:
            path = scenario_path(str(source))
            base = path.parent
            data = load_toml(path)
        source = data
    scene = load(Scene, source, **overrides)
    f = scene.placement.file
    if f and base is not None and not Path(f).is_absolute():
        scene = load(Scene, scene, placement={"file": str((base / f).resolve())})
    return check_scene(scene)


# ---------------------------------------------------------------------------------------
# Builders
# ---------------------------------------------------------------------------------------


def scene_material(scene: Scene) -> Material:
    """The particles' :class:`mrinav.constants.Material` (preset with overrides)."""

    spec = scene.particles.material
    base = MATERIALS[spec.preset]
    changes = {k: v for k, v in spec.model_dump().items() if k != "preset" and v is not None}
    return replace(base, **changes) if changes else base


def fluid_values(scene: Scene) -> tuple[float, float]:
    """(viscosity [Pa·s], density [kg/m³]) of the scene's fluid."""
    base = FLUIDS[scene.fluid.preset]
    eta = scene.fluid.viscosity if scene.fluid.viscosity is not None else base.viscosity
    rho = scene.fluid.density if scene.fluid.density is not None else base.density
    return float(eta), float(rho)


def rng_streams(scene: Scene) -> dict[str, np.random.Generator]:
    """Independent generators for ``radii``, ``placement`` and ``dynamics``, from the seed."""
    children = np.random.SeedSequence(scene.seed).spawn(3)
    return {k: np.random.default_rng(s) for k, s in zip(("radii", "placement", "dynamics"), children)}


def sample_radii(scene: Scene, rng: np.random.Generator | None = None) -> np.ndarray:
    """Sphere radii [N] m drawn from the scene's size distribution."""
    sp = scene.particles
    n, a, s = sp.count, sp.radius, sp.radius_spread
    if rng is None:
        rng = rng_streams(scene)["radii"]
    if sp.size_distribution == "mono" or s == 0.0:
        return np.full(n, a)
    if sp.size_distribution == "lognormal":
        return a * np.exp(s * rng.standard_normal(n))
    return a * (1.0 + s * rng.uniform(-1.0, 1.0, n))


def _region(scene: Scene, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) corners [3] of the placement region for sphere centres."""
    pl, dim = scene.placement, scene.dim
    c = np.array(pl.center, dtype=float)
    amax = float(radii.max())
    if pl.size is not None:
        size = np.array(pl.size, dtype=float)
    else:
        solid = float(np.sum(math.pi * radii**2)) if dim == 2 else float(np.sum(4.0 / 3.0 * math.pi * radii**3))
        edge = (solid / pl.fraction) ** (1.0 / dim)
        size = np.full(3, edge)
        w = scene.walls
        if w.kind != "none":
            across = w.width - 2.0 * amax - 2.0 * pl.min_gap
            if dim == 2 and edge > across:
                size[1] = across
                size[0] = solid / pl.fraction / across
            elif dim == 3 and edge > across / math.sqrt(2.0):
                side = across / math.sqrt(2.0)  # a square inscribed in the pipe / channel
                size[1] = size[2] = side
                size[0] = solid / pl.fraction / side**2
    if dim == 2:
        size[2] = 0.0
        c[2] = 0.0
    return c - size / 2.0, c + size / 2.0


def _inside_walls(scene: Scene, p: np.ndarray, a: np.ndarray, gap: float) -> np.ndarray:
    w = scene.walls
    if w.kind == "none":
        return np.ones(len(p), dtype=bool)
    half = w.width / 2.0 - a - gap
    if w.kind == "channel":
        return np.abs(p[:, 1]) <= half
    return np.hypot(p[:, 1], p[:, 2]) <= half


def _random_positions(scene: Scene, radii: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    pl, dim, n = scene.placement, scene.dim, len(radii)
    lo, hi = _region(scene, radii)
    gap = pl.min_gap
    pos = np.zeros((n, 3))
    placed = 0
    attempts = 0
    order = np.argsort(-radii, kind="stable")  # large spheres first
    cell = 2.0 * float(radii.max()) + gap
    grid: dict[tuple, list[int]] = {}
    batch = 64
    while placed < n:
        if attempts >= pl.max_attempts:
            raise ConfigError(
                f"placement: placed {placed} of {n} spheres without overlap in "
                f"{pl.max_attempts} attempts; enlarge placement.size (or lower "
                f"placement.fraction / min_gap)")
        k = order[placed]
        cand = rng.uniform(lo, hi, size=(batch, 3))
        if dim == 2:
            cand[:, 2] = 0.0
        attempts += batch
        ok = _inside_walls(scene, cand, np.full(batch, radii[k]), gap)
        for q in np.flatnonzero(ok):
            x = cand[q]
            key = tuple(np.floor(x / cell).astype(int))
            clash = False
            rng3 = (-1, 0, 1)
            for dx in rng3:
                for dy in rng3:
                    for dz in (rng3 if dim == 3 else (0,)):
                        for j in grid.get((key[0] + dx, key[1] + dy, key[2] + dz), ()):
                            if np.linalg.norm(x - pos[j]) < radii[k] + radii[j] + gap:
                                clash = True
                                break
                        if clash:
                            break
                    if clash:
                        break
                if clash:
                    break
            if not clash:
                pos[k] = x
                grid.setdefault(key, []).append(int(k))
                placed += 1
                break
    return pos


def _lattice_positions(scene: Scene, radii: np.ndarray) -> np.ndarray:
    """A square (2-D) / cubic (3-D) lattice block centred in the region, filled row by row.

    The block's shape follows the region's: points are added along the axis with the most
    room left, so a 3 × 3 µm region with 1 µm spacing and 9 spheres gives a 3 × 3 block.
    """
    pl, dim, n = scene.placement, scene.dim, len(radii)
    lo, hi = _region(scene, radii)
    size = np.maximum(hi - lo, 0.0)[:dim]

    def shape(s: float) -> np.ndarray | None:
        cap = np.floor(size / s + 1e-9).astype(int) + 1
        counts = np.ones(dim, dtype=int)
        while np.prod(counts) < n:
            room = np.where(counts < cap, size / counts, -1.0)
            ax = int(np.argmax(room))
            if room[ax] < 0:
                return None
            counts[ax] += 1
        return counts

    if pl.spacing == "auto":
        s = float(np.prod(size)) ** (1.0 / dim) / max(n ** (1.0 / dim) - 1.0, 1.0) if np.all(size > 0) else 2.0 * float(radii.max())
        counts = shape(s)
        while counts is None:
            s *= 0.98
            counts = shape(s)
    else:
        s = float(pl.spacing)
        counts = shape(s)
        if counts is None:
            cap = np.floor(size / s + 1e-9).astype(int) + 1
            raise ConfigError(f"placement.spacing = {s!r}: a lattice in the region holds "
                              f"{int(np.prod(cap))} spheres, particles.count = {n}")
    if s < 2.0 * float(radii.max()) + pl.min_gap:
        raise ConfigError(f"placement: lattice spacing {s:.3g} m is below the sphere diameter "
                          f"{2 * radii.max():.3g} m; enlarge placement.size")
    axes = [np.arange(c) * s - (c - 1) * s / 2.0 for c in counts]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)[:n]
    centre = (lo + hi) / 2.0
    pts = np.zeros((n, 3))
    pts[:, :dim] = grid + centre[:dim]
    return pts


def _read_positions_file(path: str) -> np.ndarray:
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"placement.file = {path!r}: file not found")
    try:
        if p.suffix == ".npy":
            arr = np.load(p)
        elif p.suffix == ".xyz":
            from mrinav.viz.export import read_xyz

            frames = read_xyz(p)
            arr = frames[-1]["positions"]
        else:
            arr = np.loadtxt(p, delimiter="," if p.suffix == ".csv" else None, ndmin=2)
    except ConfigError:
        raise
    except Exception as err:  # noqa: BLE001 - any reader failure is a config error
        raise ConfigError(f"placement.file = {path!r}: cannot read positions ({err})") from None
    return positions_3d(arr, lambda shape: ConfigError(
        f"placement.file = {path!r}: needs an array [N, 2] or [N, 3], got {shape}"))


def initial_positions(scene: Scene, radii: np.ndarray,
                      rng: np.random.Generator | None = None) -> np.ndarray:
    """Initial sphere centres [N, 3] m (z = 0 in 2-D).

    Raises
    ------
    ConfigError
        If the spheres do not fit, a file is unreadable or its count differs from
        ``particles.count``, a position is not finite, two spheres are coincident
        (:func:`mrinav.dem.guard.coincident_pair`), or spheres overlap or cross a wall.
    """
    pl, n = scene.placement, scene.particles.count
    if rng is None:
        rng = rng_streams(scene)["placement"]
    if pl.kind == "random":
        pos = _random_positions(scene, radii, rng)
    elif pl.kind == "lattice":
        pos = _lattice_positions(scene, radii)
    elif pl.kind == "explicit":
        pos = np.array(pl.positions, dtype=float)
    else:
        pos = _read_positions_file(pl.file)
        if len(pos) != n:
            raise ConfigError(f"placement.file = {pl.file!r}: holds {len(pos)} positions, "
                              f"particles.count = {n}")
    if not np.all(np.isfinite(pos)):
        k = int(np.flatnonzero(~np.isfinite(pos).all(axis=1))[0])
        raise ConfigError(f"placement: sphere {k} has a non-finite position {pos[k].tolist()} m")
    if scene.dim == 2 and np.any(pos[:, 2] != 0.0):
        raise ConfigError("placement: 2-D scene with non-zero z coordinates")
    if n > 1:

        hit = coincident_pair(pos, radii)
        if hit is not None:
            raise ConfigError("placement: " + coincident_message(*hit, pos, radii)
                              + "; every pair force divides by their distance, move them apart")
    if not np.all(_inside_walls(scene, pos, radii, 0.0)):
        k = int(np.flatnonzero(~_inside_walls(scene, pos, radii, 0.0))[0])
        raise ConfigError(f"placement: sphere {k} at {pos[k].tolist()} m crosses the vessel wall "
                          f"(walls.width = {scene.walls.width})")
    if n > 1 and pl.kind in ("explicit", "file"):
        from mrinav.analysis import bond_pairs

        # touching spheres are allowed (e.g. a frame of an earlier run with softened
        # contacts), up to the overlap the contact softening targets
        pairs = bond_pairs(pos, radii, tol=0.0)
        if len(pairs):
            i_, j_ = pairs[:, 0], pairs[:, 1]
            d = np.linalg.norm(pos[i_] - pos[j_], axis=1)
            rel = (radii[i_] + radii[j_] - d) / np.minimum(radii[i_], radii[j_])
            lim = scene.forces.max_overlap
            if np.any(rel > lim):
                q = int(np.argmax(rel))
                raise ConfigError(f"placement: spheres {i_[q]} and {j_[q]} overlap by {rel[q]:.3g} "
                                  f"of a radius at the start (allowed up to forces.max_overlap "
                                  f"= {lim:g})")
    return pos


def build_particles(scene: Scene, radii: np.ndarray):
    """:class:`mrinav.dem.model.Particles` of the scene for the given radii [N] m."""

    return Particles.from_material(radii, scene_material(scene))
