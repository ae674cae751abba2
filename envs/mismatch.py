"""Model mismatch: a world that differs from the one the controllers were built or trained for.

A :class:`Perturbation` scales the physical world of a scenario — the body's hydrodynamic
radius, its magnetic volume, every mean flow speed, the tracking noise — and adds imaging
latency. :func:`world_params` builds the core's constant arrays of such a world **with the
tracker and the observation units of the nominal scenario** (the environments take it as
the constructor argument ``world=``: ``NavigateEnv(scenario, world=pert)``,
``NavigateSB3VecEnv(..., world=pert)``; :func:`mrinav.envs.navigate.core_params` builds the
records): the Kalman filter keeps the
nominal mobility, process and measurement noise (it was designed for the nominal body and
imaging chain), the observation is normalised by the nominal root radius, length and speed,
and controllers are built from the nominal scenario. What changes is what the simulator
integrates:

| field | perturbed | not perturbed |
|---|---|---|
| body radius ``a_h`` (``radius``) | drag, wall factors, lumen clearance, buoyant weight | solid and magnetic volume, the filter's mobility μ |
| magnetic volume ``V_m`` (``magnetic_volume``) | magnetic force ``M_s V_m G`` | the filter's μ |
| mean flow (``flow``) | every segment's Poiseuille flow (the inlet flow × factor; the network is linear) | the observation's speed unit v0 |
| tracking noise (``noise``) | measurement noise σ of every image | the filter's R = σ² |
| latency (``latency``) | imaging latency (cycles between image and estimate) | — |

Two consequences of sharing the kernel's arrays (documented caveats): the observation's
per-segment ``mean_speed`` field is computed from the integrated flow, so it shows the
perturbed mean speed (over the nominal unit: 1.2 under ``flow+20``), and the filter's
prior drift starts at the perturbed root speed; with ``latency+1`` the tracker's delay
buffer and its prediction through the latency follow the true latency (the imaging chain
knows its own delay), so the mismatch is for the controllers (designed for L cycles), not
for the tracker.

:data:`CONDITIONS` are the benchmark's mismatch conditions
(``mrinav bench controllers --conditions``); :class:`DomainRandomization` draws worlds
uniformly over the same ranges (``mrinav train --domain-randomization``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mrinav.config import ConfigError


@dataclasses.dataclass(frozen=True)
class Perturbation:
    """Factors on the nominal world (1, 0: nominal)."""

    radius: float = 1.0
    """Factor on the body's hydrodynamic radius a_h [-]."""
    magnetic_volume: float = 1.0
    """Factor on the body's magnetic volume V_m [-]."""
    flow: float = 1.0
    """Factor on every mean flow speed (the inlet flow) [-]."""
    noise: float = 1.0
    """Factor on the tracking noise standard deviation [-]."""
    latency: int = 0
    """Extra cycles of imaging latency [cycles]."""

    def __post_init__(self):
        for name in ("radius", "magnetic_volume", "flow", "noise"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigError(f"perturbation {name} = {v!r}: allowed (0, inf)")
        if int(self.latency) != self.latency or self.latency < 0:
            raise ConfigError(f"perturbation latency = {self.latency!r}: allowed integers >= 0")

    @property
    def nominal(self) -> bool:
        return self == Perturbation()

    def apply(self, scenario):
        """The scenario of the perturbed world (:func:`perturbed_scenario`)."""
        return perturbed_scenario(scenario, self)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


#: The benchmark's mismatch conditions: name → perturbation (``nominal`` first).
CONDITIONS: dict[str, Perturbation] = {
    "nominal": Perturbation(),
    "radius+20": Perturbation(radius=1.2),
    "radius-20": Perturbation(radius=0.8),
    "magvol+20": Perturbation(magnetic_volume=1.2),
    "magvol-20": Perturbation(magnetic_volume=0.8),
    "flow+20": Perturbation(flow=1.2),
    "flow-20": Perturbation(flow=0.8),
    "noise_x2": Perturbation(noise=2.0),
    "latency+1": Perturbation(latency=1),
}

#: One-line descriptions of :data:`CONDITIONS` (tables, docs).
CONDITION_TEXT = {
    "nominal": "the world the controllers were built for",
    "radius+20": "body hydrodynamic radius x1.2 (drag, wall factors; same magnetic volume)",
    "radius-20": "body hydrodynamic radius x0.8",
    "magvol+20": "magnetic volume x1.2 (magnetic force x1.2)",
    "magvol-20": "magnetic volume x0.8",
    "flow+20": "every mean flow speed x1.2",
    "flow-20": "every mean flow speed x0.8",
    "noise_x2": "tracking noise std x2 (the filter assumes the nominal noise)",
    "latency+1": "one more cycle of imaging latency",
}


def condition(name: str) -> Perturbation:
    """The perturbation of a named condition (ConfigError naming the allowed ones)."""
    if name not in CONDITIONS:
        raise ConfigError(f"condition = {name!r}: allowed {', '.join(CONDITIONS)}")
    return CONDITIONS[name]


def perturbed_scenario(scenario, pert: Perturbation):
    """A copy of ``scenario`` whose body, flow and tracking are perturbed (the world's
    record; :func:`world_params` keeps the nominal tracker)."""
    if pert.nominal:
        return scenario
    bodies = [b.with_(hydrodynamic_radius=b.hydrodynamic_radius * pert.radius,
                      magnetic_volume=b.magnetic_volume * pert.magnetic_volume) for b in scenario.bodies]
    f = scenario.flow
    k = float(pert.flow)
    flow = dataclasses.replace(f, pressures=f.pressures * k, flows=f.flows * k, mean_speeds=f.mean_speeds * k)
    tr = scenario.tracking
    tracking = tr.with_(noise_std=tr.noise_std * pert.noise, latency_cycles=tr.latency_cycles + int(pert.latency))
    return dataclasses.replace(scenario, bodies=bodies, flow=flow, tracking=tracking)


def world_params(scenario, pert: Perturbation, privileged: bool = False, nominal=None):
    """:class:`~mrinav.envs._core.CoreParams` of the perturbed world with the nominal
    tracker and observation units: ``core_params(scenario, privileged, world=pert)``
    (``nominal``: the nominal scenario's params, returned as they are for a nominal ``pert``)."""
    from .navigate import core_params

    if pert.nominal and nominal is not None:
        return nominal
    return core_params(scenario, privileged, world=pert)


def world_env(scenario, pert: Perturbation, privileged: bool = False, **kwargs):
    """``NavigateEnv(scenario, privileged=privileged, world=pert, **kwargs)``: a
    :class:`~mrinav.envs.navigate.NavigateEnv` of ``scenario`` (its spaces, its ``scenario``
    attribute: the nominal one) stepping the perturbed world."""
    from .navigate import NavigateEnv

    return NavigateEnv(scenario, privileged=privileged, world=pert, **kwargs)


@dataclasses.dataclass(frozen=True)
class DomainRandomization:
    """Uniform ranges of the world's factors (default: the benchmark's mismatch ranges).

    Each draw picks every factor independently: ``radius``, ``magnetic_volume`` and
    ``flow`` uniform in their ranges, ``noise`` uniform in its range, ``latency`` an integer
    uniform in ``[lo, hi]``.
    """

    radius: tuple[float, float] = (0.8, 1.2)
    magnetic_volume: tuple[float, float] = (0.8, 1.2)
    flow: tuple[float, float] = (0.8, 1.2)
    noise: tuple[float, float] = (1.0, 2.0)
    latency: tuple[int, int] = (0, 1)

    def __post_init__(self):
        for name in ("radius", "magnetic_volume", "flow", "noise", "latency"):
            lo, hi = getattr(self, name)
            if not (0 <= lo <= hi) or (name != "latency" and lo <= 0):
                raise ConfigError(f"domain randomisation {name} = {(lo, hi)!r}: allowed 0 < lo <= hi")

    def sample(self, rng: np.random.Generator) -> Perturbation:
        u = rng.uniform(size=4)
        lat = int(rng.integers(int(self.latency[0]), int(self.latency[1]) + 1))

        def mix(rng_, lohi):
            return float(lohi[0] + (lohi[1] - lohi[0]) * rng_)

        return Perturbation(radius=mix(u[0], self.radius), magnetic_volume=mix(u[1], self.magnetic_volume),
                            flow=mix(u[2], self.flow), noise=mix(u[3], self.noise), latency=lat)

    def as_dict(self) -> dict:
        return {k: list(v) for k, v in dataclasses.asdict(self).items()}


__all__ = ["Perturbation", "CONDITIONS", "CONDITION_TEXT", "condition", "perturbed_scenario", "world_params",
           "world_env", "DomainRandomization"]
