"""Scenario presets of ``mrinav/Navigate-v0``: vessel tree, flow, bodies, scanner, tracking.

Each preset is a function of keyword overrides returning a :class:`Scenario`. The physics
that makes a preset feasible or not is computed, not asserted: :meth:`Scenario.feasibility`
runs :func:`mrinav.nav.body.feasibility` (docs/physics.md §4: lateral magnetophoretic travel
``v · D · L/v̄`` against the lumen radius to cross, per junction on the route).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mrinav.nav import vessels
from mrinav.nav.body import BODIES, Body, body as make_body, default_gravity, relative_speed
from mrinav.nav.dynamics import motion_plan
from mrinav.nav.body import crossing_bound, feasibility as body_feasibility
from mrinav._registration import TASK_STEPS
from mrinav.config import ConfigError, load
from mrinav.constants import BLOOD, Fluid
from mrinav.fluids import fluid as make_fluid
from mrinav.nav.scanner import Scanner, scanner as make_scanner
from mrinav.nav.sources import MaxwellPair, PermanentMagnet, StaticGradient, source as make_source
from mrinav.nav.tracking import TrackingConfig


@dataclass
class Scenario:
    """Everything one navigation task needs (SI units)."""

    name: str
    description: str
    tree: vessels.VesselTree
    flow: vessels.NetworkFlow
    bodies: list[Body]
    scanner: Scanner
    tracking: TrackingConfig
    target: int | str            # leaf segment index or "random"
    start_axial: float           # m from the root inlet
    start_spacing: float         # m between successive bodies along the axis
    start_spread: float          # lateral start offset, fraction of (R − a_h)
    max_episode_steps: int
    substeps: tuple[int, int]    # (tracking, propulsion) sub-steps per cycle
    inertial: bool | None = None
    arrival_fraction: float = 0.5  # how far into the target leaf counts as arrival
    fluid: Fluid = BLOOD
    gravity: np.ndarray = field(default=None)
    ladder: object = None        # mrinav.envs.ladder.LadderOptions: rung-only behaviour (None: off)
    swarm: object = None         # mrinav.nav.swarm.SwarmOptions: bodies merge and break (None: off)
    physics: str = "v0"          # body motion: "v0" (fixed sub-steps) or "v1" (mrinav.nav.dynamics_v1)
    tolerance: float | None = None  # v1 local error target (None: dynamics_v1.DEFAULT_TOLERANCE)
    field_source: object = None  # a MaxwellPair or PermanentMagnet whose gradient varies in space (v1; None: none)
    field_source_held: bool = False  # True: held at full strength beside the commanded gradient (held_source)

    def __post_init__(self):
        if self.gravity is None:
            self.gravity = default_gravity(self.tree.dim)
        if self.tree.cross_section == "rectangular":
            raise ConfigError("tree: cross_section 'rectangular': the navigation kernels assume round tubes or "
                              "plane slits (use 'pipe' or 'channel'; the rectangular flow is in mrinav.nav.vessels)")
        a = max(b.hydrodynamic_radius for b in self.bodies)
        if a >= float(self.tree.radii.min()):
            raise ConfigError(f"body: hydrodynamic radius {a:g} m does not fit the narrowest vessel "
                              f"({float(self.tree.radii.min()):g} m)")
        check_physics(self.physics, self.tolerance)
        if self.field_source is not None:
            check_field_source(self.field_source, self.field_source_held, self.physics, self.tree, self.bodies)
        if self.target != "random" and int(self.target) not in set(self.tree.leaves.tolist()):
            raise ConfigError(f"target = {self.target!r}: allowed 'random' or a leaf segment "
                              f"{self.tree.leaves.tolist()}")

    @property
    def target_leaf(self) -> int:
        return int(self.tree.leaves[-1]) if self.target == "random" else int(self.target)

    def heat_loads(self) -> tuple[float, ...]:
        """The coil's heat states at a seeded reset, as loads of ``G_rms²`` [-]: ten equally
        spaced midpoints of the ladder's ``heat_initial`` range, else ``(0.0,)`` (a cold coil)."""
        lad = self.ladder
        if lad is None or getattr(lad, "heat_initial", None) is None:
            return (0.0,)
        lo, hi = lad.heat_initial
        return tuple(float(lo + (hi - lo) * (i + 0.5) / 10) for i in range(10))

    def feasibility(self) -> dict:
        """Steerability numbers of the route to the (default) target (docs/physics.md §4).

        The worst-case numbers (:func:`mrinav.nav.body.feasibility`: ``min_ratio``,
        ``feasible`` — from anywhere in the lumen at the sustained gradient) and, under
        ``bound``, the bound for this rung's own start distribution and heat state
        (:func:`mrinav.nav.body.crossing_bound` from ``start_axial``, ``start_spread`` and
        :meth:`heat_loads`; with heat carried between boluses also ``bound_heat_limit``, a
        bolus that starts at the heat limit). ``success_bound``: the share of starts that
        can be won at all; ``chance``: the zero command's share; ``label``: ``infeasible``
        (the bound within 0.02 of chance: nobody beats the zero command), ``partly
        feasible`` (a bound below 0.99), ``feasible with the heat budget`` (every start at
        the reset's heat, not a bolus that starts at the heat limit) or ``feasible``. The
        label is the first junction's: later junctions' ``bound["later"]`` shares are from
        any entry position, which a controller that pre-positions in the parent chooses, so
        they do not bound success.
        """
        route = self.tree.route(self.target_leaf)
        out = body_feasibility(self.bodies[0], self.tree, self.flow, self.scanner, route, self.fluid)
        if len(route) < 2:
            return out
        kw = dict(start_axial=self.start_axial, start_spread=self.start_spread, fluid=self.fluid)
        bound = crossing_bound(self.bodies[0], self.tree, self.flow, self.scanner, route,
                               heat_loads=self.heat_loads(), **kw)
        out["bound"] = bound
        lad = self.ladder
        if lad is not None and getattr(lad, "inter_bolus_s", None) is not None:
            out["bound_heat_limit"] = crossing_bound(self.bodies[0], self.tree, self.flow, self.scanner, route,
                                                     heat_loads=(1.0,), **kw)
        out["success_bound"], out["chance"] = bound["reachable"], bound["chance"]
        hot = out.get("bound_heat_limit")
        if bound["reachable"] - bound["chance"] <= 0.02:
            out["label"] = "infeasible"
        elif bound["reachable"] < 0.99:
            out["label"] = "partly feasible"
        elif hot is not None and hot["reachable"] < 0.99:
            out["label"] = "feasible with the heat budget"
        else:
            out["label"] = "feasible"
        return out

    def motion_plan(self) -> dict:
        """The body model's plan (:func:`mrinav.nav.dynamics.motion_plan`) for this scenario."""
        return motion_plan(self.bodies, self.tree, self.flow, self.scanner, self.fluid,
                    substeps=sum(self.substeps), inertial=self.inertial)

    def mobility(self) -> float:
        """Nominal magnetophoretic mobility of the first body in the root [m/s per T/m]."""
        b = self.bodies[0]
        g = self.scanner.max_gradient
        return float(relative_speed(b.moment * g, b, float(self.tree.radii[self.tree.root]), self.fluid)) / g


def check_physics(physics, tolerance) -> None:
    """Validate the ``physics`` and ``tolerance`` options (one-line errors naming the field)."""
    from mrinav.nav.dynamics_v1 import TOLERANCE_RANGE

    if physics not in ("v0", "v1"):
        raise ConfigError(f"physics = {physics!r}: allowed 'v0', 'v1'")
    if tolerance is not None:
        lo, hi = TOLERANCE_RANGE
        if physics != "v1":
            raise ConfigError(f"tolerance = {tolerance!r}: applies only with physics = 'v1' (the v1 ids)")
        if not isinstance(tolerance, (int, float)) or not lo <= float(tolerance) <= hi:
            raise ConfigError(f"tolerance = {tolerance!r}: allowed range [{lo:g}, {hi:g}]")


def _inlet(tree: vessels.VesselTree, mean_speed: float) -> float:
    return mean_speed * float(tree.area()[tree.root])


def check_field_source(rec, held: bool, physics: str, tree, bodies) -> None:
    """A field source (a Maxwell pair or a magnet) drives the v1 motion only, a commanded one
    along a coordinate axis (:func:`mrinav.nav.sources.nav_source`), and the tree's lumens
    (sampled along each segment's axis every half radius) must stay clear of its body."""
    from mrinav.nav.sources import nav_source

    if physics != "v1":
        raise ConfigError(f"source kind {type(rec).__name__!r}: a gradient varying in space drives the v1 motion "
                          "only (physics = 'v1', the -v1 ids)")
    nav_source(rec, bodies, tree.dim, held)
    for j in range(len(tree.radii)):
        r = float(tree.radii[j])
        n = max(2, int(np.ceil(float(tree.lengths[j]) / (0.5 * r))) + 1)
        s = np.linspace(0.0, float(tree.lengths[j]), n)
        pts = np.zeros((n, 3))
        d = tree.dim
        pts[:, :d] = np.asarray(tree.starts[j])[None, :] + s[:, None] * np.asarray(tree.directions[j])[None, :]
        hit = rec.touches(pts, r)
        if np.any(hit):
            p = pts[int(np.flatnonzero(hit)[0])]
            raise ConfigError(f"source: segment {j}'s lumen at {p.tolist()} m reaches the {type(rec).__name__}'s "
                              "body (move its centre)")


def _actuator(o: dict):
    """Pop ``scanner``, ``source`` and ``held_source`` from overrides ``o``: ``(scanner, field,
    held)`` — the scanner to use (a static gradient or a commanded Maxwell pair becomes its
    ``as_scanner()``; None: the preset's), the field source whose gradient varies in space (a
    Maxwell pair commanded, or the ``held_source``; None: none) and whether it is held."""
    sc, src, held = o.pop("scanner", None), o.pop("source", None), o.pop("held_source", None)
    field = None
    if src is not None:
        if sc is not None:
            raise ConfigError("scanner and source: give one actuator (a scanner, or a source)")
        rec = make_source(src)
        if isinstance(rec, PermanentMagnet):
            raise ConfigError("source kind 'PermanentMagnet': a magnet is not commanded; give it as held_source "
                              "(its field beside the scanner's or a static gradient's)")
        sc = rec.as_scanner()
        field = rec if isinstance(rec, MaxwellPair) else None
    if held is not None:
        if field is not None:
            raise ConfigError("source (a Maxwell pair) and held_source: one field varying in space at a time")
        hrec = make_source(held)
        if isinstance(hrec, StaticGradient):
            raise ConfigError("held_source kind 'StaticGradient': a uniform gradient is the commanded source "
                              "(give it as source); held_source is a MaxwellPair or a PermanentMagnet")
        return sc, hrec, True
    return sc, field, False


def _build(name, description, tree, mean_speed, body, scanner, tracking, target, start_axial, max_steps,
           substeps=(1, 2), n_bodies=1, spacing=None, spread=0.5, overrides=None) -> Scenario:
    o = dict(overrides or {})
    sc, field, held = _actuator(o)
    scanner = make_scanner(sc if sc is not None else scanner)
    bd = o.pop("body", None)
    body = make_body(bd if bd is not None else body)
    n_bodies = int(o.pop("n_bodies", None) or n_bodies)
    if not 1 <= n_bodies <= 16:
        raise ConfigError(f"n_bodies = {n_bodies}: allowed range [1, 16]")
    pulsatility = float(o.pop("pulsatility", 0.0) or 0.0)
    flow = vessels.solve_flow(tree, inlet_flow=_inlet(tree, mean_speed), pulsatility=pulsatility)
    r0, l0 = float(tree.radii[tree.root]), float(tree.lengths[tree.root])
    tr_defaults = dict(tracking, process_noise=mean_speed**3 / l0, initial_position_std=0.5 * r0,
                       initial_velocity_std=mean_speed)
    trk = o.pop("tracking", None) or {}
    tracking_cfg = load(TrackingConfig, tr_defaults, **(trk.model_dump() if isinstance(trk, TrackingConfig) else trk))
    tgt = o.pop("target", None)
    target = target if tgt is None else tgt
    subs = o.pop("substeps", None)
    substeps = tuple(int(x) for x in (subs if subs is not None else substeps))
    if len(substeps) != 2 or min(substeps) < 1 or max(substeps) > 64:
        raise ConfigError(f"substeps = {substeps!r}: allowed (tracking, propulsion) each in [1, 64]")
    inertial = o.pop("inertial", None)
    physics = o.pop("physics", "v0") or "v0"
    tolerance = o.pop("tolerance", None)
    check_physics(physics, tolerance)
    arrival = float(o.pop("arrival_fraction", 0.5))
    if not 0.0 <= arrival <= 1.0:
        raise ConfigError(f"arrival_fraction = {arrival}: allowed range [0, 1]")
    max_steps = int(o.pop("max_episode_steps", None) or max_steps)
    carrier = make_fluid(o.pop("fluid", None))
    if o:
        raise ConfigError(f"unknown scenario option {sorted(o)[0]!r} (known: scanner, source, held_source, body, "
                          f"n_bodies, "
                          f"tracking, target, substeps, pulsatility, inertial, arrival_fraction, max_episode_steps, "
                          f"fluid, physics, tolerance)")
    spacing = 4.0 * body.hydrodynamic_radius if spacing is None else spacing
    return Scenario(name=name, description=description, tree=tree, flow=flow, bodies=[body] * n_bodies,
                    scanner=scanner, tracking=tracking_cfg, target=target, start_axial=start_axial,
                    start_spacing=spacing, start_spread=spread, max_episode_steps=max_steps, substeps=substeps,
                    inertial=inertial, arrival_fraction=arrival, fluid=carrier, physics=physics,
                    tolerance=None if tolerance is None else float(tolerance), field_source=field,
                    field_source_held=held)


def build_scenario(tree: vessels.VesselTree, mean_speed: float, *, body="agglomerate_300um", scanner="clinical",
                   tracking: dict | None = None, target: int | str | None = None, start_axial: float | None = None,
                   max_episode_steps: int = 400, name: str = "custom", description: str = "", **overrides) -> Scenario:
    """A scenario on any tree (e.g. one from :func:`mrinav.nav.vessels.load_tree`).

    ``mean_speed`` [m/s] is the root's mean speed (the inlet flow follows); ``body`` and
    ``scanner`` are preset names, dicts or records; ``tracking`` a dict of
    :class:`~mrinav.nav.tracking.TrackingConfig` fields; ``target`` a leaf segment (default the
    last leaf) or ``"random"``; further ``overrides`` as for the presets (``n_bodies``,
    ``substeps``, ``pulsatility``, ``inertial``, ``arrival_fraction``, ``fluid`` — a name,
    dict or record of :func:`mrinav.fluids.fluid`, default whole blood —, ``source`` — a static
    gradient of :mod:`mrinav.nav.sources` in place of the scanner). Pass the result
    as ``gym.make("mrinav/Navigate-v0", scenario=...)``.
    """
    tgt = int(tree.leaves[-1]) if target is None else target
    ax = 0.05 * float(tree.lengths[tree.root]) if start_axial is None else start_axial
    return _build(name, description or f"custom tree {tree.name}", tree, mean_speed, body, scanner,
                  dict(tracking or {}), target=tgt, start_axial=ax, max_steps=max_episode_steps,
                  overrides=overrides)


def phantom(**o) -> Scenario:
    """2-D Y phantom (feasible with a clinical 40 mT/m scanner).

    Parent tube 2 mm diameter, 20 mm long, mean speed 1 cm/s; Murray children (1.59 mm)
    at ±30°, 20 mm long. A compact agglomerate 300 µm across drifts laterally at ~6 mm/s under
    40 mT/m (50 % duty): ~6 mm of lateral travel during the ~2 s parent transit, against a
    1 mm radius to cross (ratio ≈ 6, see ``feasibility()``).
    """
    tree = vessels.y_bifurcation(1e-3, 20e-3, dim=2, angle=math.radians(30.0), name="phantom_y")
    return _build("phantom", "2-D Y phantom, 2 mm tube at 1 cm/s, 300 um agglomerate, clinical 40 mT/m",
                  tree, 0.01, "agglomerate_300um", "clinical", {"noise_std": 50e-6, "latency_cycles": 1,
                                                                  "dropout_probability": 0.05},
                  target=2, start_axial=1e-3, max_steps=TASK_STEPS["phantom"], overrides=o)


def phantom_swarm(**o) -> Scenario:
    """The phantom with three agglomerates interacting by dipole forces (feasible)."""
    o.setdefault("n_bodies", 3)
    o.setdefault("max_episode_steps", TASK_STEPS["phantom_swarm"])
    s = phantom(**o)
    s.name, s.description = "phantom_swarm", s.description + ", 3 agglomerates (dipole pairs)"
    return s


def tree3d(**o) -> Scenario:
    """3-D Murray tree of depth 2 with gravity (feasible with a 400 mT/m insert).

    Root 2 mm diameter, 15 mm long, 5 mm/s; bifurcation planes turned by 90°; gravity along
    −z. At 400 mT/m the gradient force (8e-7 N) exceeds the agglomerate's buoyant weight
    (1.7e-7 N), so the body can also be lifted to the upper child.
    """
    tree = vessels.murray_tree(2, 1e-3, 15e-3, dim=3, angle=math.radians(30.0), name="murray3d_d2")
    return _build("tree3d", "3-D Murray tree depth 2, 2 mm root at 5 mm/s, gravity, 300 um agglomerate, "
                  "400 mT/m insert", tree, 0.005, "agglomerate_300um", "insert",
                  {"noise_std": 50e-6, "latency_cycles": 1, "dropout_probability": 0.05},
                  target=int(tree.leaves[-1]), start_axial=1e-3, max_steps=TASK_STEPS["tree3d"], overrides=o)


def artery_clinical(**o) -> Scenario:
    """An artery bifurcation at clinical gradients (infeasible in the worst case, partly feasible
    for its own starts: ``feasibility()["success_bound"]`` ≈ 0.80).

    Root 4 mm diameter, 15 cm, 45 cm/s (docs/physics.md §5). The parent transit of 0.33 s gives
    the 300 µm agglomerate ~1 mm of lateral travel at 40 mT/m against a 2 mm radius.
    """
    tree = vessels.vessel_class_tree("artery", depth=1)
    return _build("artery_clinical", "artery 4 mm at 45 cm/s, 300 um agglomerate, clinical 40 mT/m",
                  tree, 0.45, "agglomerate_300um", "clinical",
                  {"noise_std": 200e-6, "latency_cycles": 1, "dropout_probability": 0.05},
                  target=int(tree.leaves[-1]), start_axial=5e-3, max_steps=TASK_STEPS["artery_clinical"], substeps=(2, 3),
                  overrides=o)


def arteriole_bead(**o) -> Scenario:
    """A single 200 nm bead in an arteriole at 400 mT/m (hopeless: lateral travel ~1 nm)."""
    tree = vessels.vessel_class_tree("arteriole", depth=1)
    return _build("arteriole_bead", "arteriole 50 um at 5 cm/s, single 200 nm bead, 400 mT/m insert",
                  tree, 0.05, "bead_200nm", "insert",
                  {"noise_std": 5e-6, "latency_cycles": 1, "dropout_probability": 0.05},
                  target=int(tree.leaves[-1]), start_axial=0.1e-3, max_steps=TASK_STEPS["arteriole_bead"], substeps=(4, 4),
                  overrides=o)


SCENARIOS = {"phantom": phantom, "phantom_swarm": phantom_swarm, "tree3d": tree3d,
             "artery_clinical": artery_clinical, "arteriole_bead": arteriole_bead}


# ---------------------------------------------------------------------------------------
# The task ladder's middle and hard rungs (mrinav.envs.ladder has the options they enable)
# ---------------------------------------------------------------------------------------
#
# Shared physiology (a 2 mm artery fed through a microcatheter):
#
# - lumen 2 mm diameter at the root (the phantom's tube; small arteries such as distal
#   hepatic or cerebral branches);
# - mean speed 8 cm/s at the root: with Murray's law (r³ splitting, Murray 1926, PNAS 12,
#   207) the wall shear stress 4ηv̄/R is the same in every generation, and 4 × 3.5 mPa·s
#   × 0.08 m/s / 1 mm = 1.1 Pa sits in the 1–1.5 Pa mean arterial wall shear stress
#   measured in humans (Reneman, Arts & Hoeks 2006, J. Vasc. Res. 43, 251);
# - pulsatile inlet 1 + A sin(2π f t) with A = 0.4, f = 1.2 Hz (72 beats/min): Gosling's
#   pulsatility index (v_max − v_min)/v̄ = 2A = 0.8, within the 0.6–1.1 normally measured
#   by transcranial Doppler in medium arteries (Gosling & King 1974, Proc. R. Soc. Med. 67,
#   447; normal ranges e.g. Bude & Rubin 1999, Radiology 211, 411). Womersley α ≈ 1.5 at
#   R = 1 mm (vessels.womersley_numbers): the quasi-steady waveform is an approximation.
#   Each bolus is released at a cardiac phase drawn per episode (injection not gated to the
#   ECG; LadderOptions.random_cardiac_phase);
# - Murray's minimum-work branch angle for a symmetric split, 37.5° (vessels.murray_angles);
#   child segments 20 radii (10 diameters) long, the phantom's aspect ratio;
# - clinical scanner 40 mT/m, 200 T/m/s, TR 30 ms, duty 0.5 (mrinav.nav.scanner.SCANNERS["clinical"]);
#   150 µm compact agglomerate (mrinav.nav.body.BODIES); tracking noise 50 µm and 5 % dropout as
#   the phantom;
# - 64 + 64 integration sub-steps per cycle: at 8 cm/s a body on the axis moves up to
#   22 cm/s (systole), and with the presets' 1 + 2 sub-steps it would overshoot a junction
#   by more than a child radius in one sub-step and be clamped into the child at a position
#   set by the step size (the junction hand-over of mrinav.nav.body keeps the overshoot along
#   the parent axis). Measured on tree_lookahead: lookahead-oracle success 350/400 at
#   16 + 16, 379/400 at 32 + 32, 197/200 at 64 + 64 (push: 51 %, 51 %, 50 %).

_LADDER_SPEED = 0.08
_LADDER_PULSATILITY = 0.4
_LADDER_TRACKING = {"noise_std": 50e-6, "latency_cycles": 2, "dropout_probability": 0.05}
_LADDER_SOURCES = ("root 2 mm, v = 8 cm/s (Murray 1926; wall shear 1.1 Pa, Reneman et al. 2006); "
                   "pulsatility A = 0.4 at 1.2 Hz (Gosling index 0.8; Gosling & King 1974); Murray angle "
                   "37.5 deg; clinical 40 mT/m, 200 T/m/s")


def _ladder_build(name, description, tree, o, defaults):
    o = dict(o)
    if o.get("source") is not None and o.get("scanner") is not None:
        raise ConfigError("scanner and source: give one actuator (a scanner, or a static gradient source)")
    for k, v in defaults.items():
        o.setdefault(k, v)
    return _build(name, description, tree, _LADDER_SPEED, o.pop("body", "agglomerate_300um"),
                  o.pop("scanner", "clinical"), dict(_LADDER_TRACKING), target=o.pop("target", None),
                  start_axial=1e-3, max_steps=o.pop("max_episode_steps"), substeps=(64, 64), overrides=o)


def bifurcation_heat(**o) -> Scenario:
    """Middle rung: a pulsatile 2 mm Y fed a train of boluses, coil heating binding.

    Tree: a Y whose parent is the 30 mm from the catheter tip to the bifurcation (2 mm
    lumen), Murray children (1.59 mm) at ±37.5°, 15.9 mm (20 radii) long; flow, pulsatility,
    body, tracking (latency 2 cycles) and their sources as in the block comment above.

    Scanner: the clinical preset (40 mT/m, 200 T/m/s, vendor figures) with a sustained
    per-axis RMS gradient G_rms = 10 mT/m and a thermal time constant τ = 30 s. Full command
    at duty 0.5 has an RMS of 28 mT/m, so once the thermal average reaches G_rms² the
    scanner derates full command to G_rms/√D ≈ 14 mT/m (0.35 G_max; worst-case feasibility ratio
    0.36, against ≈ 1 at full gradient). Below the heat limit the scanner plays bursts of full
    command, so for this rung's starts and reset heat nearly every start can be won
    (``feasibility()["success_bound"]``), a bolus that starts at the heat limit much less
    (``bound_heat_limit``). Vendors publish peak amplitude and slew but not the
    sustained RMS of long simultaneous propulsion pulses; G_rms = 10 mT/m and τ = 30 s are
    this rung's assumptions (unsourced; override ``scanner`` to vary them).

    Boluses in a row (:class:`mrinav.envs.ladder.LadderOptions`): episode 0 (a seeded reset)
    starts with a heat state uniform in [0.5, 1] × G_rms² per axis (a procedure in
    progress); every further episode (``reset()`` without a seed, the vector env's
    autoreset) is the next bolus, released as soon as the previous one is decided
    (``inter_bolus_s = 0``), with the coil's heat carried over. The remaining heating budget
    per axis is in the observation. Evaluate it as a train: one seeded reset, then K
    boluses (experiments/ladder_rungs.py ``--boluses``). A controller that pushes at full
    command for every whole bolus drives the coil into derating; one that pushes only
    until the body is safely past the divider keeps budget for the boluses that need it.
    """
    from .ladder import LadderOptions

    tree = vessels.y_bifurcation(1e-3, 30e-3, dim=2, angle=vessels.murray_angles(1.0, 2 ** (-1 / 3),
                                                                                 2 ** (-1 / 3))[0],
                                 child_length=20 * 1e-3 * 2 ** (-1 / 3), name="ladder_y")
    sc = dict(name="clinical_rms10", b0=3.0, max_gradient=0.040, slew_rate=200.0, rms_gradient=0.010,
              thermal_time_constant=30.0, repetition_time=0.030, duty_cycle=0.5,
              source="clinical 40 mT/m, 200 T/m/s (vendor data sheets, see SCANNERS['clinical']); "
                     "sustained RMS 10 mT/m and tau 30 s: assumptions of the bifurcation_heat rung (unsourced)")
    s = _ladder_build("bifurcation_heat", "pulsatile 2 mm Y at 8 cm/s, clinical 40 mT/m with a binding "
                      "coil-heating limit (G_rms 10 mT/m, tau 30 s), heat carried over between boluses", tree, o,
                      {"scanner": sc, "target": 2, "pulsatility": _LADDER_PULSATILITY,
                       "max_episode_steps": TASK_STEPS["bifurcation_heat"]})
    s.ladder = LadderOptions(heat_initial=(0.5, 1.0), inter_bolus_s=0.0, heat_obs=True, random_cardiac_phase=True,
                             source=_LADDER_SOURCES + "; heat: procedure in progress (U[0.5, 1] x G_rms^2), "
                             "boluses back to back (assumptions)")
    return s


def tree_lookahead(**o) -> Scenario:
    """Hard rung: a depth-3 Murray tree, random target leaf, latency 2, pulsatile flow.

    Tree: :func:`mrinav.nav.vessels.murray_tree` of depth 3 (8 leaves), root 2 mm lumen and
    30 mm from the catheter tip to the first bifurcation, children 20 radii long, Murray's
    symmetric split (radii × 2^(−1/3) per generation) and minimum-work angle 37.5°; flow,
    pulsatility, scanner, body and tracking as in the block comment above; imaging latency
    2 cycles (60 ms); the target leaf is drawn per episode and the route ahead is in the
    observation (:class:`mrinav.envs.ladder.LadderOptions` ``route_obs``; also the heating
    budget, which does not bind here: the clinical preset's G_rms).

    Steerability (``feasibility()``): ratio ≈ 1.0 in the root and ≈ 0.75 in the two
    generations below — a child segment alone is too short to cross its lumen, so a body
    pushed to the wall for one junction cannot reach the other side for an alternating
    next turn. Winning requires pre-positioning for the *next* junction while still in the
    current segment (far to the wall for a same-side turn, just past the divider for an
    alternating one).
    """
    from .ladder import LadderOptions

    tree = vessels.murray_tree(3, 1e-3, 30e-3, dim=2, angle=None, length_per_radius=20.0, name="ladder_murray_d3")
    s = _ladder_build("tree_lookahead", "depth-3 Murray tree, 2 mm root at 8 cm/s, pulsatile, random target, "
                      "latency 2, clinical 40 mT/m", tree, o,
                      {"target": "random", "pulsatility": _LADDER_PULSATILITY,
                       "max_episode_steps": TASK_STEPS["tree_lookahead"]})
    s.ladder = LadderOptions(heat_obs=True, route_obs=True, random_cardiac_phase=True, source=_LADDER_SOURCES)
    return s


#: Imaging of the estimation rung: latency 3 cycles (90 ms at TR 30 ms: an image is
#: acquired, reconstructed and localised while the next ones are played) and 10 % of the
#: images lost. Both are this rung's assumptions, chosen within the range the task asks for
#: (2–3 cycles of latency) — no published per-frame latency or loss rate of an MR tracking
#: sequence at this repetition time was found to cite; override ``tracking`` to vary them.
_ESTIMATION_TRACKING = {"noise_std": 50e-6, "latency_cycles": 3, "dropout_probability": 0.10}
#: The body's mobility is known to ±30 %: the agglomerate's size after aggregation is uncertain.
_ESTIMATION_MOBILITY = (0.7, 1.3)


def tree_estimation(**o) -> Scenario:
    """Estimation rung: the hard rung's tree with late, lossy images, an unknown cardiac phase
    read from the ECG, and a body whose mobility is known only to ±30 % (v1 body motion).

    Tree, flow, pulsatility, scanner, body (nominal) and random target leaf as
    :func:`tree_lookahead` (depth-3 Murray tree, 2 mm root at 8 cm/s, A = 0.4 at 1.2 Hz,
    clinical 40 mT/m; sources in the block comment above). What changes:

    - imaging: latency 3 cycles (90 ms) and 10 % of the images lost (``tracking``;
      both assumptions of this rung, see :data:`_ESTIMATION_TRACKING`), noise 50 µm;
    - the cardiac phase at release is drawn per episode (as on the other rungs) and is
      observable: the observation carries ``sin φ, cos φ`` of the flow's phase
      (``cardiac_phase``; :class:`mrinav.envs.ladder.LadderOptions` ``cardiac_obs``), what a
      scanner with prospective ECG gating knows;
    - the body: each episode's agglomerate is the nominal one (``agglomerate_300um``, the
      tracker's and every controller's model) with its hydrodynamic radius scaled by
      ``√f`` and its volumes with it, ``f`` uniform in [0.7, 1.3] (``mobility_range``,
      61 values): the Stokes mobility known to ±30 % (an agglomerate's size after
      aggregation is uncertain). :attr:`mrinav.controllers.PriorKnowledge.mobility_range`
      states the range.

    The per-episode body needs the v1 motion: the preset's default ``physics`` is ``"v1"``
    and it has no v0 id (``mrinav/Navigate-tree_estimation-v1``).
    """
    from .ladder import LadderOptions

    o = dict(o)
    o.setdefault("physics", "v1")
    tracking = {**_ESTIMATION_TRACKING, **dict(o.pop("tracking", None) or {})}
    tree = vessels.murray_tree(3, 1e-3, 30e-3, dim=2, angle=None, length_per_radius=20.0, name="ladder_murray_d3")
    s = _ladder_build("tree_estimation", "depth-3 Murray tree, 2 mm root at 8 cm/s, pulsatile with the phase from "
                      "the ECG, random target, latency 3, 10 % lost images, mobility known to +-30 %, clinical "
                      "40 mT/m", tree, o,
                      {"target": "random", "pulsatility": _LADDER_PULSATILITY, "tracking": tracking,
                       "max_episode_steps": TASK_STEPS["tree_estimation"]})
    if s.physics != "v1":
        raise ConfigError(f"physics = {s.physics!r}: tree_estimation allows 'v1' only (a per-episode body)")
    s.ladder = LadderOptions(heat_obs=True, route_obs=True, random_cardiac_phase=True, cardiac_obs=True,
                             mobility_range=_ESTIMATION_MOBILITY,
                             source=_LADDER_SOURCES + "; latency 3 cycles and 10 % lost images (assumptions); "
                             "cardiac phase from ECG gating; mobility uniform in [0.7, 1.3] x nominal (size "
                             "after aggregation uncertain, an assumption)")
    return s


SCENARIOS.update({"bifurcation_heat": bifurcation_heat, "tree_lookahead": tree_lookahead,
                  "tree_estimation": tree_estimation})


# ---------------------------------------------------------------------------------------
# Swarm tasks: bodies that merge and break (mrinav.nav.swarm)
# ---------------------------------------------------------------------------------------


def swarm_injection(**o) -> Scenario:
    """A bolus of eight 100 µm agglomerates injected together into the phantom Y; they merge
    and may break on the way; deliver as much magnetic volume as possible to the target leaf.

    Tree, flow, scanner and tracking as :func:`phantom` (2-D Y, 2 mm parent at 1 cm/s, Murray
    children at ±30°; clinical 40 mT/m, 200 T/m/s, TR 30 ms, duty 0.5; tracking noise 50 µm,
    latency 1 cycle, 5 % dropouts). Bodies: ``n_bodies`` = 8 units, the preset
    ``agglomerate_100um`` (:data:`mrinav.nav.body.BODIES`: compact agglomerates 100 µm
    across of 200 nm composite beads at packing 0.6), released 1 mm into the parent 200 µm
    apart along the axis (4 unit radii, the presets' spacing) with random lateral offsets
    within half the free radius: a bolus from a catheter tip. Eight units and their spacing
    are this task's assumptions (no source; dose and catheter geometry vary).

    What the physics gives (numbers from the laws, not tuned): one unit alone cannot be steered
    here — lateral travel over the parent transit 0.58 R (``feasibility()``: travel ∝ a_h²)
    against 5.2 R for the 300 µm preset; at 200–400 µm apart the head-to-tail dipole force
    between two units (10⁻⁷ N) is ~30–500× their gradient force, so they chain along B0
    within the first cycles, and a chain of k units moves k times the moment against a drag
    that grows slower (rigid-body RPY mobility of the chain, :mod:`mrinav.nav.swarm`): merged,
    the dose becomes steerable. Break-up: the unit Mason number at this vessel's wall shear
    rate (8 v̄/D = 40 1/s, :func:`mrinav.laws.wall_shear_rate_pipe`) is 1.9e-4, and the
    measured law (:data:`mrinav.laws.CHAIN_BREAKUP_SHEAR`, docs/aggregation.md §3) holds
    chains up to 142 units there — with eight units nothing breaks in shear in this vessel
    (a chain of 8 needs γ̇ ≈ 1.2e4 1/s); wall impacts at the gradient-driven approach speeds
    are far below the extensional threshold. Break-up is on, as the physics says, and
    happens only in harsher flows (tests and experiments/swarm_validation.py).

    Reward and success: every body counts by its magnetic volume (units over 8): route
    progress, +10 × the fraction arriving in the target leaf, −10 × the fraction entering a
    wrong branch; ``info["delivered_fraction"]``; success (``info["success"]``) when at least
    half the dose (:attr:`mrinav.nav.swarm.SwarmOptions.success_fraction` = 0.5) arrives.
    """
    from mrinav.nav.swarm import SwarmOptions

    o.setdefault("n_bodies", 8)
    o.setdefault("substeps", (4, 8))
    tree = vessels.y_bifurcation(1e-3, 20e-3, dim=2, angle=math.radians(30.0), name="phantom_y")
    s = _build("swarm_injection", "2-D Y phantom, 2 mm tube at 1 cm/s, bolus of 8 x 100 um agglomerates that "
               "merge and break, clinical 40 mT/m", tree, 0.01, "agglomerate_100um", "clinical",
               {"noise_std": 50e-6, "latency_cycles": 1, "dropout_probability": 0.05},
               target=2, start_axial=1e-3, max_steps=TASK_STEPS["swarm_injection"], overrides=o)
    if not s.tree.cross_section == "pipe":
        raise ConfigError("swarm_injection: the shear law needs round tubes (cross_section 'pipe')")
    s.swarm = SwarmOptions(source="chain break-up: laws.CHAIN_BREAKUP_SHEAR / CHAIN_BREAKUP_EXTENSION "
                                  "(docs/aggregation.md §3); merged shape: rigid-body RPY mobility of the chain")
    return s


SCENARIOS.update({"swarm_injection": swarm_injection})


#: The overrides :func:`apply_overrides` can apply to a built :class:`Scenario`.
SCENARIO_OPTIONS = ("scanner", "source", "held_source", "body", "n_bodies", "tracking", "target", "substeps", "pulsatility", "inertial",
                    "arrival_fraction", "max_episode_steps", "fluid", "physics", "tolerance")


def apply_overrides(scn: Scenario, **overrides) -> Scenario:
    """A copy of the built scenario ``scn`` with the preset overrides applied (``None``
    values are ignored, as in :func:`make_scenario`).

    ``scanner`` or ``source`` (a static gradient, :class:`mrinav.nav.sources.StaticGradient`
    record or dict, played as its :meth:`~mrinav.nav.sources.StaticGradient.as_scanner`),
    ``body`` (every body replaced by it), ``n_bodies`` (copies of the first body),
    ``tracking`` (fields merged into the scenario's :class:`~mrinav.nav.tracking.TrackingConfig`),
    ``target``, ``substeps``, ``pulsatility`` (the solved flow's amplitude; the network is
    linear, so the steady flows are unchanged), ``inertial``, ``arrival_fraction``,
    ``max_episode_steps`` and ``fluid`` (:func:`mrinav.fluids.fluid`: the same volume flows in
    another carrier). Any other key raises :class:`~mrinav.config.ConfigError` naming it
    (nothing is silently dropped).
    """
    import dataclasses

    o = {k: v for k, v in overrides.items() if v is not None}
    bad = sorted(set(o) - set(SCENARIO_OPTIONS))
    if bad:
        raise ConfigError(f"scenario option {bad[0]!r} cannot apply to a built Scenario (applicable: "
                          f"{', '.join(SCENARIO_OPTIONS)})")
    ch: dict = {}
    if "scanner" in o or "source" in o or "held_source" in o:
        commanded = "scanner" in o or "source" in o
        sc, field, held = _actuator(o)
        if commanded:
            ch["scanner"] = make_scanner(sc)
        if held:
            if not commanded and scn.field_source is not None and not scn.field_source_held:
                raise ConfigError("source (a Maxwell pair) and held_source: one field varying in space at a time")
            ch["field_source"], ch["field_source_held"] = field, True
        elif field is not None or not scn.field_source_held:
            ch["field_source"], ch["field_source_held"] = field, False
    bodies = list(scn.bodies)
    if "body" in o:
        bodies = [make_body(o["body"])] * len(bodies)
    if "n_bodies" in o:
        nb = int(o["n_bodies"])
        if not 1 <= nb <= 16:
            raise ConfigError(f"n_bodies = {nb}: allowed range [1, 16]")
        bodies = [bodies[0]] * nb
    if "body" in o or "n_bodies" in o:
        ch["bodies"] = bodies
        if "body" in o and scn.start_spacing == 4.0 * scn.bodies[0].hydrodynamic_radius:
            ch["start_spacing"] = 4.0 * bodies[0].hydrodynamic_radius   # the presets' default spacing
    if "tracking" in o:
        trk = o["tracking"]
        ch["tracking"] = load(TrackingConfig, scn.tracking,
                              **(trk.model_dump() if isinstance(trk, TrackingConfig) else dict(trk)))
    if "target" in o:
        ch["target"] = o["target"]
    if "substeps" in o:
        subs = tuple(int(x) for x in o["substeps"])
        if len(subs) != 2 or min(subs) < 1 or max(subs) > 64:
            raise ConfigError(f"substeps = {o['substeps']!r}: allowed (tracking, propulsion) each in [1, 64]")
        ch["substeps"] = subs
    if "pulsatility" in o:
        ch["flow"] = dataclasses.replace(scn.flow, pulsatility=float(o["pulsatility"]))
    if "inertial" in o:
        ch["inertial"] = o["inertial"]
    if "arrival_fraction" in o:
        arrival = float(o["arrival_fraction"])
        if not 0.0 <= arrival <= 1.0:
            raise ConfigError(f"arrival_fraction = {arrival}: allowed range [0, 1]")
        ch["arrival_fraction"] = arrival
    if "max_episode_steps" in o:
        ch["max_episode_steps"] = int(o["max_episode_steps"])
    if "fluid" in o:
        ch["fluid"] = make_fluid(o["fluid"])
    if "physics" in o or "tolerance" in o:
        physics = o.get("physics", scn.physics)
        tol = o.get("tolerance", scn.tolerance if physics == scn.physics else None)
        check_physics(physics, tol)
        ch["physics"], ch["tolerance"] = physics, None if tol is None else float(tol)
    return dataclasses.replace(scn, **ch) if ch else scn


def resolve_scenario(scenario: str | Scenario, overrides: dict) -> Scenario:
    """The environments' ``scenario`` argument: a preset name with overrides
    (:func:`make_scenario`) or a built :class:`Scenario` with overrides
    (:func:`apply_overrides`; an override that cannot apply is an error naming it)."""
    if isinstance(scenario, Scenario):
        return apply_overrides(scenario, **overrides)
    return make_scenario(scenario, **overrides)


def make_scenario(name: str = "phantom", **overrides) -> Scenario:
    """The preset ``name`` with keyword overrides (see :func:`_build` for the keys)."""
    if name not in SCENARIOS:
        raise ConfigError(f"scenario = {name!r}: allowed {', '.join(SCENARIOS)}")
    return SCENARIOS[name](**{k: v for k, v in overrides.items() if v is not None})


__all__ = ["Scenario", "SCENARIOS", "make_scenario", "build_scenario", "apply_overrides", "resolve_scenario", "BODIES"]
