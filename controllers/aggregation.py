"""Controllers of the size-regulation task (``mrinav/Aggregate-size-v0``), in the controllers' interface.

The same :class:`mrinav.controllers.base.Controller` interface as the navigation
controllers — built from a scenario and settings, ``reset(seed)``, ``act(observation)``,
registered with :func:`mrinav.controllers.base.register_controller`
(names ``agg_*``; for a navigation scenario they raise
:class:`~mrinav.controllers.base.NotApplicable`, so the navigation benchmark skips them) —
but the scenario is an :class:`AggregateScenario` (the env's id and arguments) and the
prior knowledge is :class:`AggregateKnowledge`: what an operator of a pre-assembly magnet
knows before the run — the beads (radius, moment law), the fluid's viscosity, the
concentration (area fraction), the magnet's largest field, the time per command, the time
budget, the target and the observation layout. At run time a controller sees the
observation only: never ``info``, the reward or the simulator's state.

Controllers:

- ``agg_off``: field off (``a₀ = −1``), the no-stimulus baseline;
- ``agg_constant``: a constant field magnitude (setting ``field``, fraction of the largest,
  default 1);
- ``agg_size_law`` — the model-based controller. From the kinetic size law
  (``mrinav.laws.kinetic_size``, measured with the simulator, docs/aggregation.md §2) it
  plans the field: the law's time to reach the target,
  ``t* = kinetic_time(target, φ) · t_mag(B)`` (``laws.kinetic_time``, ``laws.magnetic_time``
  with the moment ``laws.capped_linear_moment(B)``), is set to ``plan_fraction`` of the
  budget, which fixes B (``t_mag ∝ 1/m(B)²``: bisection on B); if even the largest field is
  too slow, the largest. It holds that field and switches it off (the chains stop growing:
  no field, no attraction) when the *estimated* size (observation) reaches the target
  minus the growth the law predicts over the tracking latency plus one step, or when the
  planned time has run out (``feedback=False``: the time alone, open loop). It switches on
  again only if the estimate falls below ``target (1 − tolerance)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydantic import Field

from mrinav import laws
from mrinav.config import ConfigError, Record

from .base import Controller, NotApplicable, register_controller


@dataclass(frozen=True)
class AggregateScenario:
    """An aggregation task: a registered env id and its keyword arguments."""

    name: str = "size"
    env_id: str = "mrinav/Aggregate-size-v0"
    kwargs: dict = field(default_factory=dict)

    def make_env(self, **extra):
        import gymnasium as gym
        import mrinav  # noqa: F401  (registers the environments)
        return gym.make(self.env_id, **{**self.kwargs, **extra})

    def settings(self) -> dict:
        """The env's effective arguments (preset plus overrides)."""
        from mrinav.envs.aggregate import SIZE_TASK
        base = SIZE_TASK if self.env_id == "mrinav/Aggregate-size-v0" else {}
        return {**base, **self.kwargs}


#: The shipped aggregation scenarios.
AGGREGATE_SCENARIOS = {"size": AggregateScenario()}


def aggregate_scenario(name: str) -> AggregateScenario:
    try:
        return AGGREGATE_SCENARIOS[name]
    except KeyError:
        raise ConfigError(f"aggregation scenario = {name!r}: allowed {', '.join(AGGREGATE_SCENARIOS)}") from None


@dataclass(frozen=True)
class AggregateKnowledge:
    """What the size controller knows before the run (SI). Nothing depends on the seed."""

    n: int                      #: spheres
    dim: int                    #: 2 or 3
    radius: float               #: mean radius a [m]
    viscosity: float            #: η [Pa·s]
    moment_coefficient: float   #: linear moment per field c [A·m²/T] (laws.induced_moment_coefficient)
    saturation_moment: float    #: M_s V_m [A·m²]
    area_fraction: float        #: φ of the placement [-]
    b_max: float                #: the magnet's largest field [T]
    step_time: float            #: simulated time per command [s]
    budget_steps: int           #: commands per episode
    target_size: float          #: target ⟨N⟩
    size_tolerance: float       #: relative tolerance of the final size
    latency_steps: int          #: tracking latency [commands]
    n_actions: int
    stimuli: str

    @classmethod
    def from_scenario(cls, scn: AggregateScenario) -> "AggregateKnowledge":
        from mrinav.dem.simulate import prepare
        from mrinav.envs.aggregate_core import AggregateTracking, action_size

        s = scn.settings()
        if s.get("task") != "size":
            raise NotApplicable(f"aggregation scenario {scn.name!r} is not a size task")
        pr = prepare(s.get("scene", "three-particles"))
        p = pr.particles
        a = float(np.mean(p.radius))
        tracking = AggregateTracking.coerce(s.get("tracking"))
        frac = pr.scene.placement.fraction
        stimuli = s.get("stimuli", "direction")
        return cls(n=p.n, dim=int(pr.scene.dim), radius=a, viscosity=float(pr.plan.physics.viscosity),
                   moment_coefficient=float(np.mean(laws.induced_moment_coefficient(p.susceptibility_factor, p.radius))),
                   saturation_moment=float(np.mean(p.saturation_moment)), area_fraction=float(frac),
                   b_max=float(np.linalg.norm(pr.plan.physics.B0)),
                   step_time=float(s.get("steps_per_action", 250)) * float(pr.plan.dt),
                   budget_steps=int(s.get("time_budget_steps", 80)), target_size=float(s.get("target_size", 3.0)),
                   size_tolerance=float(s.get("size_tolerance", 0.15)),
                   latency_steps=int(tracking.latency_steps), n_actions=action_size(stimuli, int(pr.scene.dim)),
                   stimuli=stimuli)

    @property
    def limits(self) -> "AggregateLimits":
        """The command set (:class:`AggregateLimits`)."""
        return AggregateLimits(self.n_actions)

    @property
    def size_index(self) -> int:
        """Index of ⟨N⟩ / target in the observation."""
        return self.n * self.dim

    def magnetic_time(self, b: float) -> float:
        """t_mag [s] at field ``b`` [T] (laws.magnetic_time with the capped linear moment)."""
        m = laws.capped_linear_moment(b, self.moment_coefficient, self.saturation_moment)
        return float(laws.magnetic_time(self.viscosity, self.radius, max(m, 1e-300)))


@dataclass(frozen=True)
class AggregateLimits:
    """The aggregation task's command set: ``n_actions`` entries in [−1, 1] (non-finite
    entries become 0), float32."""

    n_actions: int

    def apply(self, command, previous=None) -> np.ndarray:
        a = np.asarray(command, dtype=np.float64)
        a = np.where(np.isfinite(a), a, 0.0)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def zero(self) -> np.ndarray:
        return np.zeros(self.n_actions, dtype=np.float32)

    def contains(self, action, previous=None, tol: float = 1e-6) -> bool:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        return a.shape[0] == self.n_actions and bool(np.all(np.isfinite(a))) and bool(np.all(np.abs(a) <= 1.0 + tol))


class AggregationController(Controller):
    """Base of the size-task controllers: the :class:`mrinav.controllers.base.Controller`
    interface with the aggregation task's scenario check, prior knowledge
    (:class:`AggregateKnowledge`) and command set (:class:`AggregateLimits`).

    ``cls(scenario, **settings)``; ``reset(seed)``; ``act(observation) -> float32 [n_actions]``
    in [−1, 1]; ``describe()``. The electromagnet layout: ``[magnitude, angle, gradient...]``.
    """

    name = "aggregation"
    privileged = False

    def check_scenario(self, scenario) -> None:
        if not isinstance(scenario, AggregateScenario):
            raise NotApplicable(f"controller {self.name!r} applies to the aggregation size task only")

    def prior_knowledge(self, scenario) -> "AggregateKnowledge":
        """:class:`AggregateKnowledge` of the task (keeps ``scenario`` as :attr:`scenario`)."""
        self.scenario = scenario
        k = AggregateKnowledge.from_scenario(scenario)
        if k.stimuli != "electromagnet":
            raise NotApplicable(f"controller {self.name!r} needs the electromagnet stimuli (a variable field magnitude)")
        return k

    def _field(self, fraction: float) -> np.ndarray:
        """The action for a field magnitude ``fraction`` of the largest, along x, no gradient."""
        a = np.zeros(self.knowledge.n_actions)
        a[0] = 2.0 * fraction - 1.0
        return a


class OffSettings(Record):
    pass


class FieldOff(AggregationController):
    """Field off throughout (the no-stimulus baseline)."""

    name = "agg_off"
    Settings = OffSettings

    def command(self, observation):
        return self._field(0.0)


class ConstantSettings(Record):
    field: float = Field(1.0, ge=0.0, le=1.0)
    """Field magnitude as a fraction of the magnet's largest [-]."""


class ConstantField(AggregationController):
    """A constant field magnitude (default the largest) along x."""

    name = "agg_constant"
    Settings = ConstantSettings

    def command(self, observation):
        return self._field(self.settings.field)


class SizeLawSettings(Record):
    plan_fraction: float = Field(0.6, gt=0.0, le=1.0)
    """Fraction of the budget at which the kinetic law should reach the target [-]."""
    feedback: bool = True
    """Switch off on the estimated size (True) or at the planned time only (False: open loop)."""


class SizeLaw(AggregationController):
    """The model-based size controller: inverts the kinetic size law for the field, then
    switches the field off on the estimated size (module docstring)."""

    name = "agg_size_law"
    Settings = SizeLawSettings

    def build(self):
        k = self.knowledge
        self.t_star_tmag = float(laws.kinetic_time(k.target_size, k.area_fraction))   # [t_mag]
        t_plan = self.settings.plan_fraction * k.budget_steps * k.step_time          # [s]
        # t* = kinetic_time · t_mag(B) = t_plan: t_mag falls with B, so bisection on B
        need = t_plan / self.t_star_tmag
        if k.magnetic_time(k.b_max) >= need:
            b = k.b_max
        else:
            lo, hi = 0.0, k.b_max
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if mid > 0 and k.magnetic_time(mid) <= need:
                    hi = mid
                else:
                    lo = mid
            b = hi
        self.b = b
        self.fraction = b / k.b_max
        self.t_mag = k.magnetic_time(b)
        self.stop_step = int(math.ceil(self.t_star_tmag * self.t_mag / k.step_time))
        # growth the law predicts over the latency plus the step in which the command acts
        t_now = self.t_star_tmag * self.t_mag
        dt = (k.latency_steps + 1) * k.step_time
        growth = (laws.kinetic_size((t_now + dt) / self.t_mag, k.area_fraction)
                  - laws.kinetic_size(t_now / self.t_mag, k.area_fraction))
        self.stop_size = max(1.0, k.target_size - float(growth))

    def on_reset(self, seed):
        self.step = 0
        self.on = True

    def command(self, observation):
        k = self.knowledge
        est = float(observation[k.size_index]) * k.target_size
        self.step += 1
        if self.settings.feedback:
            if self.on and est >= self.stop_size:
                self.on = False
            elif not self.on and est < k.target_size * (1.0 - k.size_tolerance):
                self.on = True
        else:
            self.on = self.step <= self.stop_step
        return self._field(self.fraction if self.on else 0.0)

    def design(self):
        return {"field_T": self.b, "field_fraction": self.fraction, "t_mag_s": self.t_mag,
                "law_time_to_target_tmag": self.t_star_tmag, "planned_stop_step": self.stop_step,
                "stop_size": self.stop_size}


class SizeLawOpen(SizeLaw):
    """``agg_size_law`` without feedback: switches off at the law's planned time."""

    name = "agg_size_law_open"

    def __init__(self, scenario, **settings):
        settings.setdefault("feedback", False)
        super().__init__(scenario, **settings)


#: Registered names, in table order.
AGGREGATION_CONTROLLERS = ("agg_off", "agg_constant", "agg_size_law_open", "agg_size_law")
for _cls in (FieldOff, ConstantField, SizeLawOpen, SizeLaw):
    register_controller(_cls.name, _cls, replace=True)

__all__ = ["AggregateScenario", "AGGREGATE_SCENARIOS", "aggregate_scenario", "AggregateKnowledge", "AggregateLimits",
           "AggregationController", "FieldOff", "ConstantField", "SizeLaw", "SizeLawOpen", "AGGREGATION_CONTROLLERS"]
