"""A template controller to copy into your own package and rank with ``mrinav bench controllers``.

``JustEnough`` pushes each body across the next flow divider with just the command it needs
to get there before the junction. It reads the observation through the public layout
(:class:`mrinav.envs.ObservationLayout`, ``self.knowledge.layout``: field names, per-body
slices, units; ``layout.si`` converts a field to SI) and uses the prior knowledge every
controller is built with (:class:`mrinav.controllers.PriorKnowledge`: the scanner's cycle,
the nominal body's travel per full command). Benchmark it against the shipped controllers
on the same paired seeds (docs/controllers.md, "Benchmark your own controller")::

    PYTHONPATH=experiments mrinav bench controllers --json out/mine.json --scenarios phantom tree3d \\
        --controllers py:my_controller:JustEnough push pid lqr --episodes 50 --jobs 4
    PYTHONPATH=experiments mrinav bench controllers --json out/mine_m05.json --scenarios phantom \\
        --controllers py:my_controller:JustEnough --settings '{"py:my_controller:JustEnough": {"margin": 0.5}}'
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from mrinav.config import Record
from mrinav.controllers import Controller


class JustEnoughSettings(Record):
    """Settings of :class:`JustEnough` (validated; ``--settings`` sets them)."""

    margin: float = Field(0.3, ge=0.0, le=1.0)
    """Where to bring the estimate: this fraction of the lumen radius past the divider [-]."""
    safety: float = Field(2.0, ge=1.0, le=20.0)
    """Factor on the command that would just arrive in time [-]."""


class JustEnough(Controller):
    """Command toward the target side of the next divider, sized to cross it before the junction."""

    name = "just_enough"
    Settings = JustEnoughSettings

    def build(self) -> None:
        k = self.knowledge
        self.step_m = k.displacement_per_command()   # lateral travel of one cycle at full command [m]
        self.tr = k.cycle_time                       # one observation and one command per TR [s]

    def command(self, observation: np.ndarray) -> np.ndarray:
        k, s, lay = self.knowledge, self.settings, self.knowledge.layout
        u = np.zeros(k.dim)
        for i in range(k.n_bodies):
            n = lay.value(observation, "divider_normal", i)        # unit normal toward the route's child
            if not np.any(n):                                      # no junction ahead: let the flow carry it
                continue
            radius = float(lay.si(observation, "radius", i)[0])   # [m]
            gap = (float(lay.si(observation, "divider_offset", i)[0]) + s.margin * radius
                   - float(lay.si(observation, "lateral", i) @ n))                         # [m] still to cross
            ahead = float(lay.si(observation, "to_segment_end", i)[0])                     # [m]
            speed = float(lay.si(observation, "mean_speed", i)[0])                         # [m/s]
            cycles = max(ahead / max(speed * self.tr, 1e-12), 1.0)
            u += n * np.clip(s.safety * gap / (cycles * self.step_m), 0.0, 1.0)
        return np.clip(u / k.n_bodies, -1.0, 1.0) * k.limits.amplitude
