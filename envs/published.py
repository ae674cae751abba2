"""Published experiments as documented set-ups: each with its source, what the paper reports,
the model's prediction, and every parameter the paper does not give named with the range
swept (:data:`PUBLISHED`; ``experiments/published_experiments.py`` runs the sweeps and
docs/environments.md tabulates them).

- :func:`mathieu_martel_2007` — Mathieu & Martel, "Magnetic microparticle steering within the
  constraints of an MRI system: proof of concept of a novel targeting approach", Biomed.
  Microdevices 9, 801 (2007): 10.9 µm Fe₃O₄ microparticles steered in a Y-shaped 100 µm
  microchannel by a 443 mT/m Maxwell pair at the centre of an MRI bore, mean fluid speed
  0.525 m/s; the outcome is the share of particles retrieved at the targeted outlet. A
  bolus scenario (:func:`mrinav.envs.bolus.run_bolus`).
- :func:`folio_ferreira_2017` — Folio & Ferreira, "2D robust magnetic resonance navigation of
  a ferromagnetic microrobot using Pareto optimality", IEEE Trans. Robot. 33, 583 (2017): a
  750 µm steel bead navigated in a 2-D phantom network inside a clinical 3 T scanner with
  gradients up to 15 mT/m; reported mean speed about 4 mm/s. A bead on the phantom floor
  (:mod:`mrinav.nav.bead_wall` with a :class:`mrinav.nav.sources.StaticGradient`).

The held gradient of a Maxwell pair is played through the scanner path of the environments
(which has a duty cycle) as a scanner with TR 0.2 ms, duty 0.99 and the slew limit 1e5 T/m/s,
its plateau chosen so that the time-averaged gradient equals the pair's
(:func:`held_gradient_scanner`): the force is off 1 % of each 0.2 ms cycle and ramps over
4.4 µs; the lateral drift per cycle (≈ 0.3 µm at 443 mT/m) is far below the 50 µm radius.
The sweeps were measured so; a static gradient (``source=`` a
:class:`mrinav.nav.sources.StaticGradient`, the scanner path at duty 1) now plays a held
gradient without the 1 % gap, and the builders keep the held scanner so that their numbers
stay those of ``experiments/published_experiments.json``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mrinav.config import ConfigError

#: Scanner timing of :func:`held_gradient_scanner`.
HELD_TR, HELD_DUTY, HELD_SLEW = 2e-4, 0.99, 1e5


@dataclass(frozen=True)
class Published:
    """A published experiment: ``source`` (citation), ``setup`` (what the paper gives),
    ``reported`` (its outcome, as reported), ``unknowns`` ``{name: (low, high, unit, why)}``
    (parameters the paper does not give: the ranges the model is swept over), ``builder``."""

    name: str
    source: str
    setup: str
    reported: str
    unknowns: dict = field(default_factory=dict)
    builder: object = None


def held_gradient_scanner(gradient: float, b0: float, name: str, source: str,
                          repetition_time: float = HELD_TR) -> dict:
    """A scanner dict whose time-averaged gradient, at full command, is ``gradient`` [T/m]:
    TR ``repetition_time`` [s] (default :data:`HELD_TR`; choose it so that the drift over
    one cycle is small against the lumen: a longer TR makes slow flows cheaper), duty
    :data:`HELD_DUTY`, slew :data:`HELD_SLEW`, plateau ``G_p = gradient · TR / (D·TR − G_p/S)``
    (the trapezoid's impulse ``G_p (D·TR − G_p/S)`` over TR), solved in closed form; no
    coil-heating limit (RMS = plateau)."""
    tr = float(repetition_time)
    tp = HELD_DUTY * tr
    # G_p (tp − G_p/S) = g TR  →  G_p²/S − tp G_p + g TR = 0, the smaller root
    disc = tp * tp - 4.0 * gradient * tr / HELD_SLEW
    if disc < 0:
        raise ConfigError(f"gradient = {gradient:g} T/m: too large for a held gradient at slew {HELD_SLEW:g} T/m/s")
    gp = 0.5 * HELD_SLEW * (tp - math.sqrt(disc))
    return dict(name=name, b0=b0, max_gradient=gp, slew_rate=HELD_SLEW, rms_gradient=gp, thermal_time_constant=1e4,
                repetition_time=tr, duty_cycle=HELD_DUTY, source=source)


def magnetite_bead(diameter: float, saturation_magnetization: float = 4.8e5, density: float = 5170.0,
                   name: str | None = None):
    """A solid magnetite sphere as a navigation body (magnetic fraction 1)."""
    from mrinav.nav.body import Body

    v = math.pi / 6.0 * diameter**3
    return Body(name=name or f"fe3o4_{diameter * 1e6:g}um", n_particles=1, hydrodynamic_radius=0.5 * diameter,
                solid_volume=v, magnetic_volume=v, particle_density=density,
                saturation_magnetization=saturation_magnetization,
                source="solid Fe3O4 sphere (density 5170 kg/m3; bulk M_s 4.8e5 A/m, docs/physics.md §1)")


def mathieu_martel_2007(*, upstream_length: float = 10e-3, branch_angle: float = math.radians(45.0),
                        saturation_magnetization: float = 4.8e5, gradient: float = 0.443, fluid="water",
                        physics: str = "v1"):
    """The Y-channel bolus of Mathieu & Martel (2007) as a :class:`~mrinav.envs.scenarios.Scenario`.

    Given by the paper: channel diameter 100 µm (a 2-D tree of round tubes, daughters as wide
    as the parent), mean speed 0.525 m/s, particles 10.9 µm Fe₃O₄, gradient 443 mT/m from a
    Maxwell pair in the bore of a 1.5 T scanner (the particles saturated). Not given in the
    material available here (swept, :data:`PUBLISHED`): the length of channel under the
    gradient before the junction (``upstream_length`` [m]), the branch angle
    (``branch_angle`` [rad]), the particles' M_s (``saturation_magnetization`` [A/m]) and the
    carrier (``fluid``; water at 20 °C by default). The gradient is across the channel,
    toward daughter 0 (+y); pass ``gradient`` [T/m] to the bolus runner as ``[0, g]``.
    """
    from mrinav.nav import junctions

    from .scenarios import build_scenario

    if not 0.0 < upstream_length <= 0.1:
        raise ConfigError(f"upstream_length = {upstream_length!r} m: allowed range (0, 0.1]")
    r = 50e-6
    tree = junctions.y_junction(r, branch_angle, daughters="equal", parent_length=upstream_length,
                                daughter_lengths=2e-3, name="mathieu_martel_2007_y")
    scanner = held_gradient_scanner(gradient, 1.5, "maxwell_pair_443", "Maxwell pair dB/dz = 443 mT/m in a 1.5 T "
                                    "bore (Mathieu & Martel 2007), held; played as TR 0.2 ms, duty 0.99")
    body = magnetite_bead(10.9e-6, saturation_magnetization)
    return build_scenario(tree, 0.525, body=body, scanner=scanner, fluid=fluid, physics=physics,
                          start_axial=0.02 * upstream_length, max_episode_steps=2000, target=1,
                          name="mathieu_martel_2007",
                          description="Mathieu & Martel 2007: 10.9 um Fe3O4 in a 100 um Y channel at 0.525 m/s, "
                                      "443 mT/m Maxwell pair")


def steel_bead(diameter: float = 750e-6, saturation_magnetization: float = 1.4e6, friction: float = 0.3):
    """A chrome-steel bead (AISI 52100, density 7810 kg/m³) for :mod:`mrinav.nav.bead_wall`."""
    from mrinav.nav.bead_wall import Bead

    return Bead(name=f"steel_{diameter * 1e6:g}um", radius=0.5 * diameter, density=7810.0,
                saturation_magnetization=saturation_magnetization, magnetic_fraction=1.0,
                relative_permeability=1000.0, friction=friction,
                source="chrome steel AISI 52100: density 7810 kg/m3; M_s swept (not given by the paper)")


def folio_ferreira_2017(*, gradient: float = 0.015, duty: float = 0.5, fluid="water", friction: float = 0.3,
                        saturation_magnetization: float = 1.4e6, duration: float = 1.0) -> dict:
    """The floor speed of the 750 µm steel bead of Folio & Ferreira (2017) under a held
    horizontal gradient, in still fluid (:func:`mrinav.nav.bead_wall.simulate`).

    Given by the paper (as summarised in the team's notes): a 750 µm steel bead, a clinical
    3 T scanner (the bead saturated), gradients up to 15 mT/m, a 2-D phantom network; mean
    navigation speed about 4 mm/s. Not given here (swept): the carrier (``fluid``), the bead
    on the floor's Coulomb friction (``friction``), the propulsion duty cycle (``duty``: the
    force is applied as its time average ``duty × gradient``, the overdamped limit) and
    the steel's M_s (``saturation_magnetization`` [A/m]). Returns ``{"speed_m_s", "mode",
    "max_reynolds", "stokes_valid"}``: the steady speed along the floor over the second half
    of ``duration`` [s], the contact mode then (rolling/sliding/free) and whether the
    Stokes-flow resistances apply (Re ≲ 1).
    """
    from mrinav.nav import bead_wall
    from mrinav.nav.sources import StaticGradient

    bead = steel_bead(750e-6, saturation_magnetization, friction)
    g = duty * gradient
    src = StaticGradient(gradient_vector=(g, 0.0, 0.0), axial_field=3.0, max_gradient=max(g, 1e-9))
    a = bead.radius
    run = bead_wall.simulate(bead, duration, position=(0.0, 0.0, a * (1.0 + bead.contact_gap)), fluid=fluid,
                             source=src, tolerance=1e-6, max_steps=400_000)
    half = run.times >= 0.5 * duration
    dx = run.positions[half][-1, 0] - run.positions[half][0, 0]
    dt = run.times[half][-1] - run.times[half][0]
    mode = {0: "free", 1: "rolling", 2: "sliding"}[int(run.modes[-1])]
    return {"speed_m_s": float(dx / dt) if dt > 0 else float("nan"), "mode": mode,
            "max_reynolds": run.max_reynolds, "stokes_valid": bool(run.max_reynolds <= 1.0)}


PUBLISHED: dict[str, Published] = {
    "mathieu_martel_2007": Published(
        name="mathieu_martel_2007",
        source="Mathieu & Martel, Biomed. Microdevices 9, 801 (2007)",
        setup="10.9 um Fe3O4 microparticles, Y-shaped 100 um microchannel, mean fluid speed 0.525 m/s, Maxwell "
              "pair dB/dz = 443 mT/m at the centre of an MRI bore",
        reported="the share of particles retrieved at the targeted outlet; the authors state that their model gives "
                 "an order-of-magnitude estimate of the gradient required (abstract). The per-run percentages are "
                 "not in the material available to this project",
        unknowns={"upstream_length": (2e-3, 20e-3, "m", "channel length under the gradient before the junction"),
                  "branch_angle": (math.radians(30.0), math.radians(60.0), "rad", "Y branch angle"),
                  "saturation_magnetization": (3.0e5, 4.8e5, "A/m",
                                               "microparticle M_s (60-92 emu/g; bulk 4.8e5 A/m)"),
                  "fluid": ("water 20 degC", "water 37 degC", "-", "carrier and temperature")},
        builder=mathieu_martel_2007),
    "folio_ferreira_2017": Published(
        name="folio_ferreira_2017",
        source="Folio & Ferreira, IEEE Trans. Robot. 33, 583 (2017)",
        setup="750 um steel bead in a 2-D phantom network, clinical 3 T scanner, gradients up to 15 mT/m",
        reported="mean navigation speed about 4 mm/s; mean tracking error below 800 um",
        unknowns={"fluid": ("water", "glycerol-water 0.85", "-", "carrier (viscosity 1-100 mPa s)"),
                  "friction": (0.1, 0.5, "-", "Coulomb friction of the bead on the phantom floor"),
                  "duty": (0.3, 0.8, "-", "propulsion fraction of the MRI cycle"),
                  "saturation_magnetization": (1.2e6, 1.6e6, "A/m", "steel M_s")},
        builder=folio_ferreira_2017),
}


def sweep_grid(unknowns: dict, n: int = 3) -> list[dict]:
    """The corner-and-centre grid of the numeric unknowns (``n`` values each, endpoints
    included); non-numeric ones are left to the caller."""
    import itertools

    axes = {k: np.linspace(lo, hi, n).tolist() for k, (lo, hi, *_rest) in unknowns.items()
            if isinstance(lo, (int, float)) and isinstance(hi, (int, float))}
    keys = list(axes)
    return [dict(zip(keys, vals)) for vals in itertools.product(*(axes[k] for k in keys))]
