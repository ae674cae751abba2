"""The observation layout of the navigation environments, public (``mrinav.envs.ObservationLayout``).

An observation is a float32 vector: per body a block of fields describing the Kalman
estimate and the vessel segment it lies in, then the last applied command, then the
fields a scenario adds (the task ladder's cardiac phase, heat budget and route lookahead, a swarm's
per-slot visibility and dose share). :class:`ObservationLayout` names every field with its
slices, its unit and whether it is *privileged* (the true state, appended only with
``privileged=True``, for oracle rows and ablations). The environment builds it
(``env.observation_layout``); the compiled observation kernel
(:func:`mrinav.envs._core._observe_batch`) writes the fields in this order, the tests check
the two against each other; controllers, the RL code, wrappers and the documentation read
observations through it.

Units (:attr:`ObservationField.unit`): ``-`` a pure number or a unit vector; ``R`` the
radius of the segment the block's estimate lies in (the block's own ``radius`` field ×
``R0``); ``L`` that segment's length; ``R0``, ``L0``, ``v0`` the root's radius, length and
mean flow speed (:attr:`ObservationLayout.scales`); ``R_true``/``L_true`` the true
segment's radius and length (privileged fields; the true segment itself is not observed);
``G_rms²`` the scanner's heating limit. :meth:`ObservationLayout.si` converts a field to SI
where its unit is known from the observation and the scales.

:data:`INFO_FIELDS` documents the ``info`` keys of a step and which of them a controller
may see (:class:`mrinav.envs.wrappers.ObservableInfo` passes only those).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np


class ObservationScales(NamedTuple):
    """The observation's reference scales (the root segment's)."""

    root_radius: float      #: R0 [m]
    root_length: float      #: L0 [m]
    reference_speed: float  #: v0, the root's mean flow speed [m/s]


@dataclass(frozen=True)
class ObservationField:
    """One named field of the observation."""

    name: str
    size: int
    """Entries per block [-]."""
    unit: str
    """What the entries are divided by (see the module docstring)."""
    description: str
    per_body: bool
    """One block per body (else one for the whole observation)."""
    privileged: bool
    """Part of the true state: present only in the privileged observation."""
    slices: tuple
    """One slice per body (``per_body``) or a single slice."""
    group: str = "core"
    """Where the field comes from: ``core``, ``ladder`` (task-ladder options) or ``swarm``."""

    def slice(self, body: int = 0) -> slice:
        """The slice of ``body``'s entries (the only one for a global field)."""
        return self.slices[body if self.per_body else 0]


#: (name, size in units of dim or int, unit, description) of the per-body core block, in
#: the kernel's order; a size of ``"dim"`` is the spatial dimension.
BODY_FIELDS = (
    ("axial", 1, "L", "axial position of the estimate in its segment s/L (clipped to [-1, 2])"),
    ("lateral", "dim", "R", "lateral offset of the estimate from the segment axis"),
    ("velocity", "dim", "v0", "estimated drift velocity"),
    ("position_std", "dim", "R", "position standard deviation per axis"),
    ("velocity_std", "dim", "v0", "velocity standard deviation per axis"),
    ("direction", "dim", "-", "unit axis direction of the segment"),
    ("radius", 1, "R0", "radius R of the segment"),
    ("mean_speed", 1, "v0", "mean flow speed of the segment"),
    ("length", 1, "L0", "length L of the segment"),
    ("on_route", 1, "-", "the segment is on the route to the target (0/1)"),
    ("divider_normal", "dim", "-", "unit normal of the next flow divider toward the route's child (zeros: none)"),
    ("divider_offset", 1, "R", "divider offset toward that side (target side: lateral · n > offset)"),
    ("to_segment_end", 1, "L0", "distance from the estimate to the segment end"),
    ("route_remaining", 1, "-", "remaining fraction of the route (1 off the route)"),
)
#: The privileged fields appended to each body block (the true state).
PRIVILEGED_FIELDS = (
    ("true_axial", 1, "L_true", "true axial position in the true segment s/L"),
    ("true_lateral", "dim", "R_true", "true lateral offset from the true segment's axis"),
    ("true_on_route", 1, "-", "the true segment is on the route (0/1)"),
)

#: The ``info`` keys of a navigation step: (description, whether a controller may see it).
#: A controller acts on the observation alone; :class:`mrinav.envs.wrappers.ObservableInfo`
#: keeps the visible keys.
INFO_FIELDS: dict[str, tuple[str, bool]] = {
    "target_segment": ("the target leaf segment", True),
    "sim_time_s": ("the scanner's clock [s]", True),
    "gradient_T_per_m": ("the gradient plateau the scanner played this cycle [T/m] (its own output)", True),
    "segment": ("the true segment of each body", False),
    "success": ("whether every body arrived (the outcome)", False),
    "reward_progress": ("reward part: route progress (from the true positions)", False),
    "reward_terminal": ("reward part: arrival bonus / wrong-branch penalty", False),
    "reward_effort": ("reward part: effort penalty", False),
    "true_position": ("true positions [m] (privileged environments only)", False),
    "delivered_fraction": ("swarm: share of the dose delivered", False),
    "lost_fraction": ("swarm: share of the dose lost", False),
    "units": ("swarm: units per body slot", False),
    "merges": ("swarm: merges so far", False),
    "breaks": ("swarm: breaks so far", False),
}
#: The ``info`` keys a controller may see.
OBSERVABLE_INFO = tuple(k for k, (_, visible) in INFO_FIELDS.items() if visible)


def _n(size, dim: int) -> int:
    return dim if size == "dim" else int(size)


@dataclass(frozen=True)
class ObservationLayout:
    """Names, slices, units and visibility of every observation field (see the module docstring).

    Build with :meth:`build` (the environment's is ``env.observation_layout``). ``layout[name]``
    is the :class:`ObservationField`; :meth:`value` and :meth:`si` read a field of an
    observation; :meth:`slices` gives ``{name: [slice per body] or slice}``.
    """

    dim: int
    n_bodies: int
    privileged: bool
    size: int
    """Length of the observation vector."""
    fields: dict = field(repr=False)
    """``{name: ObservationField}`` in the order of the vector."""
    scales: ObservationScales | None = None
    """R0, L0, v0 (None: a layout built without a scenario; :meth:`si` then refuses)."""
    body_size: int = 0
    """Entries of one body block (core and privileged fields)."""

    @classmethod
    def build(cls, dim: int, n_bodies: int, privileged: bool, ladder=None, swarm=None,
              scales=None) -> "ObservationLayout":
        """The layout of ``n_bodies`` bodies in ``dim`` dimensions; ``ladder``: the
        scenario's :class:`~mrinav.envs.ladder.LadderOptions`, ``swarm`` its
        :class:`~mrinav.nav.swarm.SwarmOptions` (their fields are appended), ``scales`` the
        (R0, L0, v0) of the scenario (e.g. :class:`mrinav.envs._core.Scales`)."""
        dim, nb = int(dim), int(n_bodies)
        specs = list(BODY_FIELDS) + (list(PRIVILEGED_FIELDS) if privileged else [])
        per = sum(_n(s, dim) for _, s, _, _ in specs)
        fields: dict = {}
        for name, size, unit, desc in specs:
            n = _n(size, dim)
            o = sum(_n(s, dim) for nm, s, _, _ in specs[:[x[0] for x in specs].index(name)])
            fields[name] = ObservationField(name, n, unit, desc, True, name.startswith("true_"),
                                            tuple(slice(i * per + o, i * per + o + n) for i in range(nb)))
        o = nb * per
        fields["last_action"] = ObservationField("last_action", dim, "-", "the last applied (clipped) command, "
                                                 "a fraction of G_max per axis", False, False, (slice(o, o + dim),))
        o += dim
        if ladder is not None and getattr(ladder, "cardiac_obs", False):
            fields["cardiac_phase"] = ObservationField(
                "cardiac_phase", 2, "-", "sin φ, cos φ of the flow's cardiac phase φ = 2π f t (pulsatile factor "
                "1 + A sin φ): the ECG-gating signal", False, False, (slice(o, o + 2),), "ladder")
            o += 2
        if ladder is not None and ladder.heat_obs:
            fields["heat_budget"] = ObservationField(
                "heat_budget", dim, "-", "remaining coil-heating budget per axis 1 − ⟨G²⟩_τ/G_rms² in [0, 1]",
                False, False, (slice(o, o + dim),), "ladder")
            o += dim
        if ladder is not None and ladder.route_obs:
            blk = dim + 2
            for name, off, n, unit, desc in (
                    ("next2_divider_normal", 0, dim, "-", "unit normal of the divider after the next one, toward "
                                                         "the route's child (zeros: none)"),
                    ("next2_divider_offset", dim, 1, "R_next", "its offset toward that side / its segment's R"),
                    ("next2_distance", dim + 1, 1, "L0", "its distance from the next junction")):
                fields[name] = ObservationField(name, n, unit, desc, True, False,
                                                tuple(slice(o + i * blk + off, o + i * blk + off + n)
                                                      for i in range(nb)), "ladder")
            o += nb * blk
        if swarm is not None:
            fields["visible"] = ObservationField("visible", 1, "-", "the slot holds a live body in the tree (0/1)",
                                                 True, False, tuple(slice(o + 2 * i, o + 2 * i + 1)
                                                                    for i in range(nb)), "swarm")
            fields["magnetic_fraction"] = ObservationField(
                "magnetic_fraction", 1, "-", "the slot's share of the dose (magnetic volume fraction)", True, False,
                tuple(slice(o + 2 * i + 1, o + 2 * i + 2) for i in range(nb)), "swarm")
            o += 2 * nb
        sc = None if scales is None else ObservationScales(float(scales[0]), float(scales[1]), float(scales[2]))
        return cls(dim=dim, n_bodies=nb, privileged=bool(privileged), size=o, fields=fields, scales=sc,
                   body_size=per)

    # -- queries ---------------------------------------------------------------------
    def __getitem__(self, name: str) -> ObservationField:
        return self.fields[name]

    def __contains__(self, name) -> bool:
        return name in self.fields

    def __iter__(self):
        return iter(self.fields)

    def body_block(self, body: int) -> slice:
        """The slice of ``body``'s core block (its core and privileged fields)."""
        return slice(body * self.body_size, (body + 1) * self.body_size)

    @property
    def privileged_fields(self) -> tuple[str, ...]:
        """Names of the fields a controller may not see (present only when privileged)."""
        return tuple(n for n, f in self.fields.items() if f.privileged)

    def slices(self) -> dict:
        """``{name: [slice per body]}`` for per-body fields, ``{name: slice}`` otherwise."""
        return {n: (list(f.slices) if f.per_body else f.slices[0]) for n, f in self.fields.items()}

    def value(self, obs, name: str, body: int = 0) -> np.ndarray:
        """The entries of field ``name`` (of ``body``) of the observation ``obs`` [..., size]."""
        return np.asarray(obs)[..., self.fields[name].slice(body)]

    def si(self, obs, name: str, body: int = 0) -> np.ndarray:
        """Field ``name`` of ``body`` in SI units (float64): × R0, L0 or v0, × the block's
        own segment radius R (``radius`` × R0) or length L (``length`` × L0); pure numbers
        unchanged. Fields in units of a segment that is not observed (``R_true``,
        ``L_true``, ``R_next``) raise ``ValueError``."""
        o = np.asarray(obs, dtype=np.float64)
        f = self.fields[name]
        v = o[..., f.slice(body)]
        if f.unit == "-":
            return v
        if self.scales is None:
            raise ValueError(f"ObservationLayout.si({name!r}): this layout was built without scales")
        r0, l0, v0 = self.scales
        if f.unit == "R0":
            return v * r0
        if f.unit == "L0":
            return v * l0
        if f.unit == "v0":
            return v * v0
        if f.unit == "R":
            return v * (o[..., self.fields["radius"].slice(body)] * r0)
        if f.unit == "L":
            return v * (o[..., self.fields["length"].slice(body)] * l0)
        raise ValueError(f"ObservationLayout.si({name!r}): unit {f.unit!r} is relative to a segment the "
                         "observation does not describe; read the value instead")

    def markdown(self) -> str:
        """The layout as a Markdown table (docs)."""
        rows = ["| field | entries | slice (body 0) | unit | privileged | meaning |", "|---|---|---|---|---|---|"]
        for n, f in self.fields.items():
            s = f.slice(0)
            rows.append(f"| `{n}` | {f.size}{' per body' if f.per_body else ''} | {s.start}:{s.stop} | {f.unit} | "
                        f"{'yes' if f.privileged else 'no'} | {f.description} |")
        return "\n".join(rows)


__all__ = ["ObservationLayout", "ObservationField", "ObservationScales", "BODY_FIELDS", "PRIVILEGED_FIELDS",
           "INFO_FIELDS", "OBSERVABLE_INFO"]
