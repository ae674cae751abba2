"""Vessel trees: geometry, generators, network flow and point queries (2-D and 3-D).

A :class:`VesselTree` is a directed tree of straight segments, root to leaves. Each segment
``s`` runs from node ``edges[s, 0]`` to node ``edges[s, 1]`` with lumen radius
``radii[s]``; a segment has at most two children (bifurcations; a single child is a
continuation). All lengths in metres.

Cross-sections (``cross_section``):

- ``"pipe"`` (default, 2-D and 3-D): round tubes. In 2-D the tree is the mid-plane of a
  planar phantom of round tubes; flow uses tube Poiseuille resistances and the in-plane
  profile ``u = 2v̄(1 − (r/R)²)``.
- ``"channel"`` (2-D only): plane slits of width ``2R`` and depth ``depth`` (the source
  paper's 2-D setting), profile ``u = 1.5 v̄ (1 − (y/R)²)``.
- ``"rectangular"`` (2-D and planar 3-D): micro-channels of width ``2R`` and depth ``depth``
  with the no-slip walls of all four sides: the series solution of laminar duct flow for
  the profile (:func:`mrinav.laws.rectangular_duct_speed`), the conductance
  (:func:`mrinav.laws.poiseuille_conductance_rectangular`) and the flow divider
  (:func:`mrinav.laws.rectangular_duct_flow_fraction`). The depth runs along z: a 3-D tree
  must lie in a plane of constant z (its nodes' z is mid-depth); a 2-D tree is the
  mid-depth plane. The navigation kernels assume round tubes or slits and refuse these
  trees (envs.scenarios); the geometry and the flow are complete.

Flow (:func:`solve_flow`): nodal pressures from Kirchhoff's law with Poiseuille
conductances, with a given inlet flow or inlet pressure and outlet pressures at the leaves.
Pulsatility is quasi-steady: the network is linear, so every flow scales with the inlet
waveform ``1 + A sin(2π f t)``; :func:`womersley_numbers` says where that is justified
(α ≲ 1).

The flow divider (:func:`divider_geometry`, :func:`divider_child`): the plane through the
parent axis that separates the streamlines that go into each child. Its normal ``n`` is the
part of ``d₁ − d₂`` (child directions) normal to the parent axis; its signed offset
``c`` from the axis makes the Poiseuille flow through ``{x·n > c}`` equal to the first
child's share ``Q₁/Q₀``. A body that reaches the junction on the ``x·n > c`` side enters
child 1.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, NamedTuple, Sequence

import numpy as np

from mrinav import laws
from mrinav.config import ConfigError
from mrinav.constants import BLOOD, PAPER_VESSELS, TYPICAL_VESSELS, Fluid

CrossSection = Literal["pipe", "channel", "rectangular"]


# ---------------------------------------------------------------------------------------
# The tree
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class VesselTree:
    """A tree of straight vessel segments.

    Parameters
    ----------
    nodes : array [K, dim] m
        Node positions, dim 2 or 3.
    edges : int array [S, 2]
        (from node, to node) of each segment, directed from the root to the leaves.
    radii : array [S] m
        Lumen radius of each segment (half-width for ``channel`` and ``rectangular``).
    cross_section : "pipe", "channel" or "rectangular"
    depth : float m
        Depth of a ``channel`` or ``rectangular`` tree (ignored for pipes).
    inlet_flow : float or None m³/s
        Suggested operating inlet flow (generators from vessel classes set it).
    name : str

    Derived attributes (read-only): ``dim``, ``starts [S, dim]``, ``ends``,
    ``directions [S, dim]`` (unit), ``lengths [S]``, ``parent [S]`` (−1 at the root),
    ``children [S, 2]`` (−1 where absent), ``root`` (segment index), ``leaves``.
    """

    nodes: np.ndarray
    edges: np.ndarray
    radii: np.ndarray
    cross_section: CrossSection = "pipe"
    depth: float = 1e-3
    inlet_flow: float | None = None
    name: str = "tree"
    dim: int = field(init=False)
    starts: np.ndarray = field(init=False)
    ends: np.ndarray = field(init=False)
    directions: np.ndarray = field(init=False)
    lengths: np.ndarray = field(init=False)
    parent: np.ndarray = field(init=False)
    children: np.ndarray = field(init=False)
    root: int = field(init=False)
    leaves: np.ndarray = field(init=False)

    def __post_init__(self):
        nodes = np.array(self.nodes, dtype=float)
        edges = np.array(self.edges, dtype=np.int64)
        radii = np.array(self.radii, dtype=float)
        if nodes.ndim != 2 or nodes.shape[1] not in (2, 3):
            raise ConfigError(f"nodes: shape {nodes.shape}: allowed [K, 2] or [K, 3]")
        if edges.ndim != 2 or edges.shape[1] != 2 or edges.shape[0] < 1:
            raise ConfigError(f"edges: shape {edges.shape}: allowed [S, 2] with S ≥ 1")
        k, s = nodes.shape[0], edges.shape[0]
        if edges.min() < 0 or edges.max() >= k:
            raise ConfigError(f"edges: node index out of range [0, {k - 1}]")
        if radii.shape != (s,) or not np.all(radii > 0) or not np.all(np.isfinite(radii)):
            raise ConfigError(f"radii: need {s} finite values > 0")
        if self.cross_section not in ("pipe", "channel", "rectangular"):
            raise ConfigError(f"cross_section = {self.cross_section!r}: allowed 'pipe', 'channel', 'rectangular'")
        if self.cross_section == "channel" and nodes.shape[1] != 2:
            raise ConfigError("cross_section = 'channel': allowed only for 2-D trees")
        if self.cross_section != "pipe" and not (math.isfinite(self.depth) and self.depth > 0):
            raise ConfigError(f"depth = {self.depth!r} m: allowed range (0, inf) for cross_section "
                              f"{self.cross_section!r}")
        if self.cross_section == "rectangular" and nodes.shape[1] == 3 and np.ptp(nodes[:, 2]) > 1e-12 * max(
                float(np.ptp(nodes[:, 0]) + np.ptp(nodes[:, 1])), 1e-300):
            raise ConfigError("cross_section = 'rectangular': a 3-D tree must lie in a plane of constant z "
                              "(the depth runs along z)")
        starts, ends = nodes[edges[:, 0]], nodes[edges[:, 1]]
        vec = ends - starts
        lengths = np.linalg.norm(vec, axis=1)
        if not np.all(lengths > 0):
            raise ConfigError(f"edges: segment {int(np.argmin(lengths))} has zero length")
        incoming = {}
        for i, (a, b) in enumerate(edges):
            if b in incoming:
                raise ConfigError(f"edges: node {b} has two incoming segments (not a tree)")
            incoming[int(b)] = i
        parent = np.array([incoming.get(int(a), -1) for a in edges[:, 0]], dtype=np.int64)
        roots = np.flatnonzero(parent < 0)
        if roots.size != 1:
            raise ConfigError(f"edges: {roots.size} root segments; allowed exactly 1")
        children = -np.ones((s, 2), dtype=np.int64)
        for i, p in enumerate(parent):
            if p >= 0:
                slot = 0 if children[p, 0] < 0 else 1
                if children[p, slot] >= 0:
                    raise ConfigError(f"edges: segment {p} has more than 2 children; allowed ≤ 2")
                children[p, slot] = i
        # reachability (no cycles): walk from the root
        seen, stack = set(), [int(roots[0])]
        while stack:
            c = stack.pop()
            seen.add(c)
            stack.extend(int(x) for x in children[c] if x >= 0)
        if len(seen) != s:
            raise ConfigError("edges: not all segments are reachable from the root")
        for name, val in (("nodes", nodes), ("edges", edges), ("radii", radii)):
            val.setflags(write=False)
            object.__setattr__(self, name, val)
        derived = dict(dim=nodes.shape[1], starts=starts, ends=ends, directions=vec / lengths[:, None],
                       lengths=lengths, parent=parent, children=children, root=int(roots[0]),
                       leaves=np.flatnonzero(children[:, 0] < 0))
        for name, val in derived.items():
            if isinstance(val, np.ndarray):
                val.setflags(write=False)
            object.__setattr__(self, name, val)

    @property
    def n_segments(self) -> int:
        return int(self.edges.shape[0])

    def route(self, target: int) -> list[int]:
        """Segments from the root to ``target`` (inclusive), in order."""
        if not 0 <= target < self.n_segments:
            raise ConfigError(f"target = {target}: allowed segment index [0, {self.n_segments - 1}]")
        out = [int(target)]
        while self.parent[out[-1]] >= 0:
            out.append(int(self.parent[out[-1]]))
        return out[::-1]

    def generation(self) -> np.ndarray:
        """Number of bifurcations between the root and each segment [S]."""
        gen = np.zeros(self.n_segments, dtype=np.int64)
        for s in self._topological():
            if self.parent[s] >= 0:
                gen[s] = gen[self.parent[s]] + 1
        return gen

    def _topological(self) -> list[int]:
        order, stack = [], [self.root]
        while stack:
            c = stack.pop()
            order.append(c)
            stack.extend(int(x) for x in self.children[c][::-1] if x >= 0)
        return order

    def to_dict(self) -> dict:
        """Plain-data form, the JSON file format of :func:`load_tree`."""
        return {"name": self.name, "cross_section": self.cross_section, "depth": self.depth,
                "inlet_flow": self.inlet_flow, "nodes": self.nodes.tolist(),
                "edges": [{"from": int(a), "to": int(b), "radius": float(r)}
                          for (a, b), r in zip(self.edges, self.radii)]}

    def area(self) -> np.ndarray:
        """Lumen cross-section area of each segment [S] m²."""
        if self.cross_section == "pipe":
            return math.pi * self.radii**2
        return 2.0 * self.radii * self.depth

    def conductance(self, viscosity: float) -> np.ndarray:
        """Poiseuille conductance of each segment [S] m³/(s·Pa) (the series solution for
        ``rectangular``)."""
        if self.cross_section == "pipe":
            return laws.poiseuille_conductance_pipe(self.radii, self.lengths, viscosity)
        if self.cross_section == "rectangular":
            return laws.poiseuille_conductance_rectangular(2.0 * self.radii, self.depth, self.lengths, viscosity)
        return laws.poiseuille_conductance_channel(self.radii, self.lengths, viscosity, self.depth)


# ---------------------------------------------------------------------------------------
# Generators
# ---------------------------------------------------------------------------------------


def _rotate2(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _perpendicular(d: np.ndarray) -> np.ndarray:
    """A unit vector normal to the unit vector ``d`` (3-D)."""
    trial = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    p = trial - d * (trial @ d)
    return p / np.linalg.norm(p)


def murray_angles(r0: float, r1: float, r2: float) -> tuple[float, float]:
    """Branching angles [rad] of minimum work for radii obeying Murray's law.

    ``cos θ₁ = (r0⁴ + r1⁴ − r2⁴) / (2 r0² r1²)`` and symmetrically for θ₂ (Murray 1926,
    "The physiological principle of minimum work applied to the angle of branching of
    arteries", J. Gen. Physiol. 9). Symmetric children: θ = 37.5°.
    """
    c1 = (r0**4 + r1**4 - r2**4) / (2.0 * r0**2 * r1**2)
    c2 = (r0**4 + r2**4 - r1**4) / (2.0 * r0**2 * r2**2)
    return math.acos(max(-1.0, min(1.0, c1))), math.acos(max(-1.0, min(1.0, c2)))


def murray_tree(depth: int, root_radius: float, root_length: float, *, dim: int = 2,
                flow_split: float = 0.5, angle: float | Sequence[float] | None = None,
                length_per_radius: float | None = None, exponent: float = 3.0,
                cross_section: CrossSection = "pipe", inlet_flow: float | None = None,
                name: str | None = None) -> VesselTree:
    """A bifurcating tree that obeys Murray's law ``r0^k = r1^k + r2^k`` (k = ``exponent``).

    Parameters
    ----------
    depth : int
        Number of bifurcation levels (0: a single segment; 1: a Y). ``2^(depth+1) − 1``
        segments.
    root_radius, root_length : float m
    dim : 2 or 3
        In 3-D, each generation's bifurcation plane is turned 90° about the parent axis.
    flow_split : float in (0, 1)
        Share of the parent's flow carried by the first child under Murray's law, which
        sets ``r1 = r0 q^(1/k)``, ``r2 = r0 (1 − q)^(1/k)``. 0.5 is symmetric
        (``r1 = 2^(−1/3) r0 = 0.794 r0``).
    angle : float, (θ1, θ2) or None  rad
        Angle of each child to the parent axis. None: Murray's minimum-work angles
        (:func:`murray_angles`).
    length_per_radius : float or None
        Child length = this × child radius; None keeps the root's ratio.
    """
    if depth < 0 or depth > 12:
        raise ConfigError(f"depth = {depth}: allowed range [0, 12]")
    if not 0.0 < flow_split < 1.0:
        raise ConfigError(f"flow_split = {flow_split}: allowed range (0, 1)")
    if dim not in (2, 3):
        raise ConfigError(f"dim = {dim}: allowed 2 or 3")
    if root_radius <= 0 or root_length <= 0:
        raise ConfigError("root_radius and root_length: allowed range (0, inf)")
    lpr = root_length / root_radius if length_per_radius is None else float(length_per_radius)
    q = flow_split
    f1, f2 = q ** (1.0 / exponent), (1.0 - q) ** (1.0 / exponent)
    if angle is None:
        th1, th2 = murray_angles(1.0, f1, f2)
    elif np.ndim(angle) == 0:
        th1 = th2 = float(angle)
    else:
        th1, th2 = (float(a) for a in angle)
    d0 = np.zeros(dim)
    d0[0] = 1.0
    nodes = [np.zeros(dim), d0 * root_length]
    edges, radii = [(0, 1)], [root_radius]
    # frontier entries: (segment index, direction, in-plane normal (3-D), generation)
    frontier = [(0, d0, np.array([0.0, 1.0, 0.0]) if dim == 3 else None, 0)]
    while frontier:
        seg, d, plane, gen = frontier.pop(0)
        if gen >= depth:
            continue
        end = edges[seg][1]
        r0 = radii[seg]
        for rr, th in ((f1 * r0, th1), (f2 * r0, -th2)):
            if dim == 2:
                dc, pc = _rotate2(d, th), None
            else:
                # ``plane``: unit vector normal to d in this bifurcation's plane
                dc = math.cos(th) * d + math.sin(th) * plane
                pc = np.cross(d, plane)  # next plane turned 90° about the parent axis
                pc /= np.linalg.norm(pc)
            nodes.append(nodes[end] + dc * lpr * rr)
            edges.append((end, len(nodes) - 1))
            radii.append(rr)
            frontier.append((len(edges) - 1, dc, pc, gen + 1))
    return VesselTree(np.array(nodes), np.array(edges), np.array(radii), cross_section=cross_section,
                      inlet_flow=inlet_flow, name=name or f"murray_d{depth}_{dim}d")


def y_bifurcation(parent_radius: float = 1e-3, parent_length: float = 20e-3, *, dim: int = 2,
                  child_radii: tuple[float, float] | None = None, child_length: float | None = None,
                  angle: float = math.radians(30.0), cross_section: CrossSection = "pipe",
                  inlet_flow: float | None = None, name: str = "y_bifurcation") -> VesselTree:
    """A single Y bifurcation, like a microfluidic or glass phantom.

    Children leave at ±``angle`` [rad] from the parent axis (in the x–y plane). Default
    child radii follow Murray's law symmetrically (``2^(−1/3)`` of the parent); default
    child length equals the parent length.
    """
    if child_radii is None:
        child_radii = (parent_radius * 2 ** (-1 / 3),) * 2
    lc = parent_length if child_length is None else child_length
    d0 = np.zeros(dim)
    d0[0] = 1.0
    j = d0 * parent_length
    dirs = []
    for th in (angle, -angle):
        v = np.zeros(dim)
        v[0], v[1] = math.cos(th), math.sin(th)
        dirs.append(v)
    nodes = np.array([np.zeros(dim), j, j + dirs[0] * lc, j + dirs[1] * lc])
    return VesselTree(nodes, np.array([(0, 1), (1, 2), (1, 3)]),
                      np.array([parent_radius, *child_radii]), cross_section=cross_section,
                      inlet_flow=inlet_flow, name=name)


def vessel_class_tree(vessel: str, depth: int = 1, *, source: Literal["typical", "paper"] = "typical",
                      dim: int = 2, flow_split: float = 0.5, angle: float | None = None) -> VesselTree:
    """A symmetric (or asymmetric) Murray tree whose root is one of the paper's vessel classes.

    Root diameter, length and mean speed from :data:`mrinav.constants.TYPICAL_VESSELS`
    (docs/physics.md §5) or the paper's Table 1 (:data:`mrinav.constants.PAPER_VESSELS`; the
    small artery has no printed length, 20 diameters is used). ``inlet_flow`` is set to
    ``v̄ π R²``.
    """
    table = TYPICAL_VESSELS if source == "typical" else PAPER_VESSELS
    if vessel not in table:
        raise ConfigError(f"vessel = {vessel!r}: allowed {', '.join(table)}")
    v = table[vessel]
    r = 0.5 * v.diameter
    length = v.length if v.length is not None else 20.0 * v.diameter
    return murray_tree(depth, r, length, dim=dim, flow_split=flow_split, angle=angle,
                       inlet_flow=v.mean_speed * math.pi * r * r, name=f"{vessel}_{source}_d{depth}")


# ---------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------


def load_tree(path: str | Path, edges_path: str | Path | None = None) -> VesselTree:
    """Load a tree from a JSON file, or from a nodes CSV and an edges CSV.

    JSON: ``{"nodes": [[x, y(, z)], ...], "edges": [{"from": i, "to": j, "radius": r}, ...]
    (or [[i, j, r], ...]), "cross_section": "pipe", "depth": ..., "inlet_flow": ...,
    "name": ...}`` (the output of :meth:`VesselTree.to_dict`). CSV: ``path`` has a header
    ``x,y[,z]`` (row order = node index, an optional ``id`` column must equal the row
    number); ``edges_path`` has ``from,to,radius``. Metres.
    """
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"vessel tree file not found: {path}")
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ConfigError(f"{path}: not valid JSON: {err}") from None
        known = {"nodes", "edges", "cross_section", "depth", "inlet_flow", "name"}
        extra = set(data) - known
        if extra:
            raise ConfigError(f"{path}: unknown key {sorted(extra)[0]!r} (known keys: {', '.join(sorted(known))})")
        for key in ("nodes", "edges"):
            if key not in data:
                raise ConfigError(f"{path}: {key}: required field missing")
        rows = data["edges"]
        try:
            if rows and isinstance(rows[0], dict):
                edges = [(int(e["from"]), int(e["to"])) for e in rows]
                radii = [float(e["radius"]) for e in rows]
            else:
                edges = [(int(e[0]), int(e[1])) for e in rows]
                radii = [float(e[2]) for e in rows]
        except (KeyError, IndexError, TypeError, ValueError) as err:
            raise ConfigError(f"{path}: edges: each needs from, to, radius ({err})") from None
        return VesselTree(np.array(data["nodes"], dtype=float), np.array(edges), np.array(radii),
                          cross_section=data.get("cross_section", "pipe"),
                          depth=float(data.get("depth", 1e-3)), inlet_flow=data.get("inlet_flow"),
                          name=data.get("name", path.stem))
    if edges_path is None:
        raise ConfigError(f"{path}: a CSV tree needs the edges file too (edges_path)")
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols = [c for c in ("x", "y", "z") if rows and c in rows[0]]
    if len(cols) < 2:
        raise ConfigError(f"{path}: nodes CSV needs columns x,y[,z]")
    for i, r in enumerate(rows):
        if "id" in r and int(r["id"]) != i:
            raise ConfigError(f"{path}: row {i}: id = {r['id']} must equal the row number")
    nodes = np.array([[float(r[c]) for c in cols] for r in rows])
    with Path(edges_path).open(newline="") as fh:
        erows = list(csv.DictReader(fh))
    try:
        edges = np.array([(int(r["from"]), int(r["to"])) for r in erows])
        radii = np.array([float(r["radius"]) for r in erows])
    except KeyError as err:
        raise ConfigError(f"{edges_path}: edges CSV needs columns from,to,radius (missing {err})") from None
    return VesselTree(nodes, edges, radii, name=path.stem)


def save_tree(tree: VesselTree, path: str | Path) -> None:
    """Write ``tree`` as JSON (atomically)."""
    from mrinav.io import atomic_write_json

    atomic_write_json(path, tree.to_dict())


# ---------------------------------------------------------------------------------------
# Flow
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class NetworkFlow:
    """Steady flow on a tree.

    Attributes
    ----------
    pressures : array [K] Pa
        Node pressures.
    flows : array [S] m³/s
        Volume flow of each segment (positive root → leaves).
    mean_speeds : array [S] m/s
        ``flows / area``.
    viscosity, fluid_density : float
    pulsatility : float
        Relative amplitude A of the inlet waveform ``1 + A sin(2π f t)`` (0: steady).
    frequency : float Hz
    """

    pressures: np.ndarray
    flows: np.ndarray
    mean_speeds: np.ndarray
    viscosity: float
    fluid_density: float
    pulsatility: float = 0.0
    frequency: float = 1.2

    def pulse_factor(self, t):
        """Quasi-steady factor of every flow at time ``t`` [s]: ``1 + A sin(2π f t)``."""
        return 1.0 + self.pulsatility * np.sin(2.0 * math.pi * self.frequency * np.asarray(t, dtype=float))


def solve_flow(tree: VesselTree, *, inlet_flow: float | None = None, inlet_pressure: float | None = None,
               outlet_pressure: float | Sequence[float] = 0.0, fluid: Fluid = BLOOD,
               pulsatility: float = 0.0, frequency: float = 1.2) -> NetworkFlow:
    """Solve Poiseuille flow on the network (Kirchhoff's current law at every node).

    Give either ``inlet_flow`` [m³/s] (default: ``tree.inlet_flow``) or ``inlet_pressure``
    [Pa] at the root's upstream node. ``outlet_pressure`` [Pa] is one value or one per leaf
    (in ``tree.leaves`` order). ``pulsatility`` A ∈ [0, 1) and ``frequency`` f [Hz] (default
    1.2 Hz, 72 beats/min) set the quasi-steady inlet waveform.
    """
    if (inlet_flow is None) == (inlet_pressure is None):
        if inlet_flow is None and inlet_pressure is None and tree.inlet_flow is not None:
            inlet_flow = tree.inlet_flow
        else:
            raise ConfigError("solve_flow: give exactly one of inlet_flow, inlet_pressure")
    if inlet_flow is not None and not inlet_flow > 0:
        raise ConfigError(f"inlet_flow = {inlet_flow}: allowed range (0, inf) m³/s")
    if not 0.0 <= pulsatility < 1.0:
        raise ConfigError(f"pulsatility = {pulsatility}: allowed range [0, 1)")
    k = tree.nodes.shape[0]
    g = tree.conductance(fluid.viscosity)
    lap = np.zeros((k, k))
    a, b = tree.edges[:, 0], tree.edges[:, 1]
    np.add.at(lap, (a, a), g)
    np.add.at(lap, (b, b), g)
    np.add.at(lap, (a, b), -g)
    np.add.at(lap, (b, a), -g)
    rhs = np.zeros(k)
    outlets = tree.edges[tree.leaves, 1]
    p_out = np.broadcast_to(np.asarray(outlet_pressure, dtype=float), outlets.shape)
    fixed = {int(n): float(p) for n, p in zip(outlets, p_out)}
    inlet = int(tree.edges[tree.root, 0])
    if inlet_pressure is not None:
        fixed[inlet] = float(inlet_pressure)
    else:
        rhs[inlet] += inlet_flow
    free = np.array([i for i in range(k) if i not in fixed], dtype=np.int64)
    fix_idx = np.array(list(fixed), dtype=np.int64)
    fix_val = np.array(list(fixed.values()))
    p = np.zeros(k)
    p[fix_idx] = fix_val
    if free.size:
        a_ff = lap[np.ix_(free, free)]
        p[free] = np.linalg.solve(a_ff, rhs[free] - lap[np.ix_(free, fix_idx)] @ fix_val)
    flows = g * (p[a] - p[b])
    return NetworkFlow(pressures=p, flows=flows, mean_speeds=flows / tree.area(), viscosity=fluid.viscosity,
                fluid_density=fluid.density, pulsatility=pulsatility, frequency=frequency)


def junction_imbalance(tree: VesselTree, flow: NetworkFlow) -> np.ndarray:
    """Inflow minus outflow at every interior node [m³/s] (zero by Kirchhoff's law)."""
    k = tree.nodes.shape[0]
    net = np.zeros(k)
    np.add.at(net, tree.edges[:, 1], flow.flows)
    np.add.at(net, tree.edges[:, 0], -flow.flows)
    interior = np.setdiff1d(np.arange(k), np.concatenate([tree.edges[tree.leaves, 1], [tree.edges[tree.root, 0]]]))
    return net[interior]


def womersley_numbers(tree: VesselTree, flow: NetworkFlow) -> np.ndarray:
    """Womersley number of each segment at the pulse frequency [S]."""
    return laws.womersley_number(tree.radii, 2.0 * math.pi * flow.frequency, flow.fluid_density,
                                 flow.viscosity)


# ---------------------------------------------------------------------------------------
# Point queries
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Location:
    """Where points are: ``segment [P]`` (−1 outside every lumen), axial coordinate
    ``axial [P]`` m from the segment start, radial offset ``radial [P, dim]`` m from the
    axis, ``xi [P]`` = |radial| / R (``rectangular``: of its in-plane part, across the width),
    and ``inside [P]``."""

    segment: np.ndarray
    axial: np.ndarray
    radial: np.ndarray
    xi: np.ndarray
    inside: np.ndarray


def project(tree: VesselTree, points: np.ndarray, segments: np.ndarray):
    """Axial coordinate [P] and radial offset [P, dim] of ``points`` on given ``segments``."""
    rel = points - tree.starts[segments]
    s = np.einsum("pd,pd->p", rel, tree.directions[segments])
    radial = rel - s[:, None] * tree.directions[segments]
    return s, radial


def locate(tree: VesselTree, points) -> Location:
    """The segment each point lies in (the one whose axis is nearest in units of its radius).

    Parameters
    ----------
    points : array [P, dim] m
    """
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    rel = pts[:, None, :] - tree.starts[None]                                    # [P, S, d]
    s = np.einsum("psd,sd->ps", rel, tree.directions)
    sc = np.clip(s, 0.0, tree.lengths[None])
    off = rel - sc[..., None] * tree.directions[None]
    if tree.cross_section == "rectangular" and tree.dim == 3:
        # a box: in-plane half-width R, depth h along z
        dist = np.maximum(np.linalg.norm(off[..., :2], axis=2) / tree.radii[None],
                          np.abs(off[..., 2]) / (0.5 * tree.depth))
    else:
        dist = np.linalg.norm(off, axis=2) / tree.radii[None]
    seg = np.argmin(dist, axis=1)
    ax, radial = project(tree, pts, seg)
    lateral = radial[:, :2] if tree.cross_section == "rectangular" else radial
    xi = np.linalg.norm(lateral, axis=1) / tree.radii[seg]
    inside = (dist[np.arange(pts.shape[0]), seg] <= 1.0)
    return Location(np.where(inside, seg, -1), ax, radial, xi, inside)


def wall_distance(tree: VesselTree, points) -> np.ndarray:
    """Distance from each point to the wall of its segment [P] m (negative outside)."""
    loc = locate(tree, points)
    seg = np.where(loc.segment >= 0, loc.segment, 0)
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    # for points outside, measure against the nearest segment (also found by locate)
    rel = pts[:, None, :] - tree.starts[None]
    s = np.clip(np.einsum("psd,sd->ps", rel, tree.directions), 0.0, tree.lengths[None])
    d = np.linalg.norm(rel - s[..., None] * tree.directions[None], axis=2)
    nearest = np.argmin(d / tree.radii[None], axis=1)
    seg = np.where(loc.segment >= 0, loc.segment, nearest)
    return tree.radii[seg] - d[np.arange(pts.shape[0]), seg]


def profile_speed(tree: VesselTree, mean_speed, xi, zeta=0.0, radius=None):
    """Axial Poiseuille speed at ``xi = r/R`` for this tree's cross-section [m/s].

    ``rectangular`` trees: ``xi`` = y/R across the width, ``zeta`` [m] the offset from mid-depth
    and ``radius`` R [m] the half-width (required: the profile depends on the aspect ratio).
    """
    if tree.cross_section == "pipe":
        return laws.poiseuille_pipe_speed(xi, 0.0, mean_speed, 2.0)
    if tree.cross_section == "rectangular":
        if radius is None:
            raise ConfigError("profile_speed: a rectangular tree needs the segment half-width (radius=)")
        r = np.asarray(radius, dtype=float)
        return laws.rectangular_duct_speed(np.asarray(xi) * r, zeta, mean_speed, 2.0 * r, tree.depth)
    return laws.poiseuille_channel_speed(xi, mean_speed, 2.0)


def flow_velocity(tree: VesselTree, flow: NetworkFlow, points, t: float = 0.0) -> np.ndarray:
    """Local fluid velocity [P, dim] m/s at ``points`` (Poiseuille profile; zero outside).

    ``t`` [s] applies the quasi-steady pulsatile factor.
    """
    loc = locate(tree, points)
    seg = np.where(loc.segment >= 0, loc.segment, 0)
    xi = np.minimum(loc.xi, 1.0)
    if tree.cross_section == "rectangular":
        zeta = loc.radial[:, 2] if tree.dim == 3 else 0.0
        zeta = np.clip(zeta, -0.5 * tree.depth, 0.5 * tree.depth)
        speed = profile_speed(tree, flow.mean_speeds[seg] * flow.pulse_factor(t), xi, zeta, tree.radii[seg])
    else:
        speed = profile_speed(tree, flow.mean_speeds[seg] * flow.pulse_factor(t), loc.xi)
    speed = np.where(loc.inside, speed, 0.0)
    return speed[:, None] * tree.directions[seg]


def divider_fraction(xi_c, cross_section: CrossSection = "pipe", aspect: float = 1.0):
    """Share of a Poiseuille flow on the side ``x > ξ_c R`` of a plane through the lumen [-].

    Pipe: ``∫_{ξc}^1 (1−ξ²)^{3/2} dξ / (3π/8)`` (the profile integrated over the chord);
    channel: ``∫_{ξc}^1 (1−ξ²) dξ / (4/3)``; rectangular: the series solution integrated
    over ``y > ξ_c w/2`` (:func:`mrinav.laws.rectangular_duct_flow_fraction`) with
    ``aspect`` = width / depth [-].
    """
    x = np.clip(np.asarray(xi_c, dtype=float), -1.0, 1.0)
    if cross_section == "rectangular":
        return laws.rectangular_duct_flow_fraction(0.5 * aspect * x, float(aspect), 1.0)
    if cross_section == "channel":
        return (2.0 / 3.0 - x + x**3 / 3.0) / (4.0 / 3.0)
    w = np.sqrt(1.0 - x * x)
    anti = x * w**3 / 4.0 + 3.0 / 8.0 * (x * w + np.arcsin(x))
    return (3.0 * math.pi / 16.0 - anti) / (3.0 * math.pi / 8.0)


@dataclass(frozen=True)
class Dividers:
    """Flow dividers of every segment's end junction.

    ``normal [S, dim]`` (unit, normal to the parent axis, pointing toward child 0; zero
    where the segment does not bifurcate), ``offset [S]`` m (signed position of the
    dividing plane along ``normal``), ``share [S]`` (child 0's share of the flow)."""

    normal: np.ndarray
    offset: np.ndarray
    share: np.ndarray


def divider_geometry(tree: VesselTree, flow: NetworkFlow) -> Dividers:
    """The flow divider of each bifurcation (see the module docstring)."""
    s_n = tree.n_segments
    normal = np.zeros((s_n, tree.dim))
    offset = np.zeros(s_n)
    share = np.ones(s_n)
    for p in range(s_n):
        c0, c1 = tree.children[p]
        if c1 < 0:
            continue
        dp = tree.directions[p]
        v = tree.directions[c0] - tree.directions[c1]
        v = v - dp * (v @ dp)
        nv = np.linalg.norm(v)
        if nv < 1e-12:
            v = _perpendicular(dp) if tree.dim == 3 else np.array([-dp[1], dp[0]])
            nv = 1.0
        normal[p] = v / nv
        q = flow.flows[c0] / (flow.flows[c0] + flow.flows[c1])
        share[p] = q
        lo, hi = -1.0, 1.0
        aspect = 2.0 * float(tree.radii[p]) / tree.depth
        for _ in range(60):  # divider_fraction decreases in ξ_c
            mid = 0.5 * (lo + hi)
            if divider_fraction(mid, tree.cross_section, aspect) > q:
                lo = mid
            else:
                hi = mid
        offset[p] = 0.5 * (lo + hi) * tree.radii[p]
    return Dividers(normal, offset, share)


def divider_child(tree: VesselTree, dividers: Dividers, segment, points) -> np.ndarray:
    """The child each body enters at the end of ``segment`` given its position [P].

    ``segment`` [P] (int), ``points`` [P, dim] m. Returns the child's segment index (the
    segment itself if it has one child or none: −1 where it is a leaf).
    """
    seg = np.atleast_1d(np.asarray(segment, dtype=np.int64))
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    _, radial = project(tree, pts, seg)
    side0 = np.einsum("pd,pd->p", radial, dividers.normal[seg]) > dividers.offset[seg]
    c0, c1 = tree.children[seg, 0], tree.children[seg, 1]
    return np.where(c1 < 0, c0, np.where(side0, c0, c1))


class TreeArrays(NamedTuple):
    """The tree as flat arrays for the compiled kernels and their NumPy twins (a record:
    numba takes it as one argument and reads a field as ``tree.radii``; :func:`tree_arrays`).

    ``S`` segments, ``dim`` axes; float64 unless noted."""

    starts: np.ndarray      #: [S, dim] segment start points [m]
    dirs: np.ndarray        #: [S, dim] unit axis directions
    lens: np.ndarray        #: [S] lengths [m]
    radii: np.ndarray       #: [S] lumen radii [m]
    vmean: np.ndarray       #: [S] mean flow speeds [m/s]
    children: np.ndarray    #: [S, 2] int64 child segments (−1: none)
    parent: np.ndarray      #: [S] int64 parent segment (−1: the root)
    div_n: np.ndarray       #: [S, dim] flow-divider normal (:func:`divider_geometry`)
    div_c: np.ndarray       #: [S] flow-divider offset from the axis [m]


def tree_arrays(tree: VesselTree, flow: NetworkFlow, dividers: Dividers | None = None) -> TreeArrays:
    """The :class:`TreeArrays` record of a tree and its flow (copies, C-contiguous)."""
    if dividers is None:
        dividers = divider_geometry(tree, flow)
    return TreeArrays(starts=np.ascontiguousarray(tree.starts), dirs=np.ascontiguousarray(tree.directions),
                      lens=tree.lengths.copy(), radii=tree.radii.copy(), vmean=flow.mean_speeds.copy(),
                      children=tree.children.copy(), parent=tree.parent.copy(), div_n=dividers.normal.copy(),
                      div_c=dividers.offset.copy())
