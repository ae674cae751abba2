"""Y and T junctions from their angles and widths: :class:`~mrinav.nav.vessels.VesselTree`
builders for phantoms and micro-channel chips.

A junction is a parent segment along +x that ends at the junction node and two daughters
that leave it at angles ``θ₀`` (toward +y) and ``θ₁`` (toward −y) from the parent axis, in
the x–y plane (2-D, or 3-D with z normal to the chip). Daughter widths are given, or follow
Murray's law ``r₀^k = r₁^k + r₂^k`` for a chosen flow split (Murray 1926, "The physiological
principle of minimum work", Proc. Natl. Acad. Sci. 12, 207), or equal the parent's (a
micro-channel chip etched at one width). Angles given as ``None`` take Murray's
minimum-work angles (:func:`mrinav.nav.vessels.murray_angles`).

- :func:`y_junction`: any two angles in (0°, 180°) — a symmetric Y, an asymmetric Y.
- :func:`t_junction`: ``"branch"`` (a straight run with a side branch at 90°: daughters at
  0° and 90°) or ``"split"`` (the flow meets the far wall and turns both ways: ±90°).

Every builder returns a tree the v1 motion accepts: its segments must be longer than the
junction blend and zone at both ends (:func:`mrinav.nav.dynamics_v1.check_tree`). The
default lengths (parent and daughters 20 of their radii) are checked; a length given too
short raises one line naming the segment and the length needed (:func:`check_v1`).
"""

from __future__ import annotations

import math
from typing import Literal, Sequence

import numpy as np

from mrinav.config import ConfigError
from mrinav.nav import vessels

#: Default segment length in units of its own radius (half-width) [-].
LENGTH_PER_RADIUS = 20.0


def _pair(value, name: str) -> tuple[float, float]:
    if np.ndim(value) == 0:
        return float(value), float(value)
    vals = tuple(float(v) for v in value)
    if len(vals) != 2:
        raise ConfigError(f"{name} = {value!r}: allowed one value or two (daughter 0, daughter 1)")
    return vals


def daughter_radii(parent_radius: float, rule: str | Sequence[float] = "murray", *, flow_split: float = 0.5,
                   exponent: float = 3.0) -> tuple[float, float]:
    """Radii (half-widths) of the two daughters [m].

    ``rule``: ``"murray"`` (``r_i = r₀ q_i^(1/k)``, ``q₀ = flow_split``, ``q₁ = 1 − q₀``,
    ``k = exponent``: the split Murray's law gives at equal pressure drops per radius),
    ``"equal"`` (both daughters as wide as the parent, as on a chip etched at one width), or
    two radii [m].
    """
    if not (math.isfinite(parent_radius) and parent_radius > 0):
        raise ConfigError(f"parent_radius = {parent_radius!r} m: allowed range (0, inf)")
    if isinstance(rule, str):
        if rule == "equal":
            return float(parent_radius), float(parent_radius)
        if rule != "murray":
            raise ConfigError(f"daughters = {rule!r}: allowed 'murray', 'equal' or two radii [m]")
        if not 0.0 < flow_split < 1.0:
            raise ConfigError(f"flow_split = {flow_split!r}: allowed range (0, 1)")
        if not 1.0 <= exponent <= 4.0:
            raise ConfigError(f"exponent = {exponent!r}: allowed range [1, 4] (Murray: 3)")
        return (parent_radius * flow_split ** (1.0 / exponent), parent_radius * (1.0 - flow_split) ** (1.0 / exponent))
    r = _pair(rule, "daughters")
    if not all(math.isfinite(x) and x > 0 for x in r):
        raise ConfigError(f"daughters = {rule!r}: radii must be finite and > 0 m")
    return r


def y_junction(parent_radius: float, angles: float | Sequence[float] | None = math.radians(30.0), *,
               daughters: str | Sequence[float] = "murray", flow_split: float = 0.5, exponent: float = 3.0,
               parent_length: float | None = None, daughter_lengths: float | Sequence[float] | None = None,
               dim: int = 2, cross_section: vessels.CrossSection = "pipe", depth: float = 1e-3,
               inlet_flow: float | None = None, name: str = "y_junction", check: bool = True) -> vessels.VesselTree:
    """A Y junction: parent along +x, daughter 0 at ``+θ₀`` and daughter 1 at ``−θ₁``.

    Parameters
    ----------
    parent_radius : float m
        Parent lumen radius (half-width for ``channel`` / ``rectangular``).
    angles : float, (θ₀, θ₁) or None  rad
        Angle of each daughter to the parent axis, each in [0, π) (0: straight on), not both 0;
        None: Murray's minimum-work angles of the daughter radii.
    daughters : "murray", "equal" or (r₀, r₁) m
        Daughter radii (:func:`daughter_radii`).
    flow_split, exponent : float
        Murray's law (``daughters="murray"``).
    parent_length, daughter_lengths : float m
        Default :data:`LENGTH_PER_RADIUS` radii each.
    dim : 2 or 3
        3-D junctions lie in the x–y plane.
    cross_section, depth : as :class:`~mrinav.nav.vessels.VesselTree`
    check : bool
        Refuse a tree the v1 motion cannot run (:func:`check_v1`).
    """
    if dim not in (2, 3):
        raise ConfigError(f"dim = {dim!r}: allowed 2 or 3")
    r1, r2 = daughter_radii(parent_radius, daughters, flow_split=flow_split, exponent=exponent)
    if angles is None:
        th = vessels.murray_angles(parent_radius, r1, r2)
    else:
        th = _pair(angles, "angles")
    for a in th:
        if not (math.isfinite(a) and 0.0 <= a < math.pi):
            raise ConfigError(f"angles = {angles!r}: each allowed in [0, pi) rad")
    if th[0] == 0.0 and th[1] == 0.0:
        raise ConfigError("angles: the two daughters cannot both continue straight on (0 rad)")
    lp = LENGTH_PER_RADIUS * parent_radius if parent_length is None else float(parent_length)
    lc = (LENGTH_PER_RADIUS * r1, LENGTH_PER_RADIUS * r2) if daughter_lengths is None else _pair(
        daughter_lengths, "daughter_lengths")
    for nm, v in (("parent_length", lp), ("daughter_lengths", min(lc))):
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"{nm} = {v!r} m: allowed range (0, inf)")
    j = np.zeros(dim)
    j[0] = lp
    nodes = [np.zeros(dim), j]
    for sgn, a, length in ((1.0, th[0], lc[0]), (-1.0, th[1], lc[1])):
        d = np.zeros(dim)
        d[0], d[1] = math.cos(a), sgn * math.sin(a)
        nodes.append(j + length * d)
    tree = vessels.VesselTree(np.array(nodes), np.array([(0, 1), (1, 2), (1, 3)]),
                              np.array([parent_radius, r1, r2]), cross_section=cross_section, depth=depth,
                              inlet_flow=inlet_flow, name=name)
    if check:
        check_v1(tree)
    return tree


def t_junction(parent_radius: float, kind: Literal["branch", "split"] = "branch", **kw) -> vessels.VesselTree:
    """A T junction: ``"branch"`` — daughter 0 straight on, daughter 1 at 90° (a side branch);
    ``"split"`` — both daughters at 90°, opposite ways. Other arguments as :func:`y_junction`
    (``daughters`` default ``"murray"``; ``"equal"`` for a chip of one width)."""
    if kind == "branch":
        angles = (0.0, math.pi / 2)
    elif kind == "split":
        angles = (math.pi / 2, math.pi / 2)
    else:
        raise ConfigError(f"kind = {kind!r}: allowed 'branch', 'split'")
    kw.setdefault("name", f"t_junction_{kind}")
    return y_junction(parent_radius, angles, **kw)


def check_v1(tree: vessels.VesselTree) -> None:
    """Refuse (one line, :class:`~mrinav.config.ConfigError`) a tree whose segments are too
    short for the v1 junction model (:func:`mrinav.nav.dynamics_v1.check_tree`), computed with
    a unit inlet flow (the blend and zone depend on the geometry and the flow split, not its
    magnitude)."""
    from mrinav.nav import dynamics_v1

    flow = vessels.solve_flow(tree, inlet_flow=1e-9)
    ta = vessels.tree_arrays(tree, flow)
    dynamics_v1.check_tree(ta, dynamics_v1.junction_arrays(ta))
