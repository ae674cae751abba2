"""Structure analysis of particle configurations: clusters, chains, agglomerate properties.

Pure NumPy on positions and radii; no dependency on the simulator, so environments,
experiments and tests can use it on any configuration.

Definitions used throughout
---------------------------
- Two spheres are *bonded* when their centre distance is at most ``(a_i + a_j)(1 + tol)``
  (``tol`` the bond tolerance, default 5 %: touching spheres, softened-contact overlaps and
  a small gap all count).
- A *cluster* is a connected component of the bond graph; a single free sphere is a cluster
  of size 1.
- A *chain* is a cluster of two or more spheres (the source paper calls all its field-induced
  structures chains). A chain is *linear* when its bond graph is a simple path (no sphere
  has more than two bonds and there is no cycle).
- The *axis* of a cluster is the principal axis of its gyration tensor (largest
  eigenvalue); its *angle to the field* is the acute angle in [0°, 90°] between axis and
  ``B0``.
- The *bow* (sagitta) of a linear chain is the largest distance of a sphere centre from the
  straight line through its two end spheres, divided by the end-to-end distance.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

__all__ = [
    "bond_pairs", "cluster_labels", "clusters", "cluster_summary", "chain_statistics",
    "AgglomerateProperties", "agglomerate_properties", "hydrodynamic_radius",
    "radius_of_gyration", "principal_axis", "agglomerates", "HYDRODYNAMIC_METHODS", "positions_3d",
]


def positions_3d(positions, bad_shape=None) -> np.ndarray:
    """Sphere centres [N, 2] or [N, 3] as a float array [N, 3] (z = 0 added in 2-D), in the
    units given. Another shape raises ``bad_shape(shape)`` (an exception; default a
    ValueError naming the shape)."""
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        if bad_shape is not None:
            raise bad_shape(p.shape)
        raise ValueError(f"positions must have shape [N, 2] or [N, 3], got {p.shape}")
    if p.shape[1] == 2:
        p = np.column_stack([p, np.zeros(len(p))])
    return p


def _as_radii(radii, n: int) -> np.ndarray:
    r = np.broadcast_to(np.asarray(radii, dtype=float), (n,)).copy()
    if np.any(r <= 0):
        raise ValueError("radii must be > 0")
    return r


# ---------------------------------------------------------------------------------------
# Bond graph
# ---------------------------------------------------------------------------------------


def bond_pairs(positions, radii, tol: float = 0.05) -> np.ndarray:
    """Pairs of bonded spheres, centre distance ≤ (a_i + a_j)(1 + tol).

    A cell list in NumPy (cells of the largest bond length), so the cost is O(N) for
    dilute and moderately dense configurations.

    Parameters
    ----------
    positions : array [N, 2] or [N, 3], m
    radii : array [N] or scalar, m
    tol : float
        Relative bond tolerance [-], ≥ 0.

    Returns
    -------
    pairs : int array [P, 2]
        Index pairs ``i < j``, sorted lexicographically.
    """
    p = positions_3d(positions)
    n = len(p)
    a = _as_radii(radii, n)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    cell = 2.0 * a.max() * (1.0 + tol)
    lo = p.min(axis=0)
    idx = np.floor((p - lo) / cell).astype(np.int64)
    dims = idx.max(axis=0) + 3  # +1 margin each side for the neighbour offsets
    idx += 1
    key = (idx[:, 0] * dims[1] + idx[:, 1]) * dims[2] + idx[:, 2]
    order = np.argsort(key, kind="stable")
    skey = key[order]
    out_i, out_j = [], []
    offsets = [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)]
    for dx, dy, dz in offsets:
        nkey = ((idx[:, 0] + dx) * dims[1] + (idx[:, 1] + dy)) * dims[2] + (idx[:, 2] + dz)
        start = np.searchsorted(skey, nkey, side="left")
        stop = np.searchsorted(skey, nkey, side="right")
        counts = stop - start
        total = int(counts.sum())
        if total == 0:
            continue
        ii = np.repeat(np.arange(n), counts)
        first = np.repeat(start - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
        jj = order[first + np.arange(total)]
        keep = ii < jj
        out_i.append(ii[keep])
        out_j.append(jj[keep])
    if not out_i:
        return np.zeros((0, 2), dtype=np.int64)
    ii = np.concatenate(out_i)
    jj = np.concatenate(out_j)
    d = np.linalg.norm(p[ii] - p[jj], axis=1)
    keep = d <= (a[ii] + a[jj]) * (1.0 + tol)
    pairs = np.column_stack([ii[keep], jj[keep]])
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = np.unique(pairs, axis=0)
    return pairs


def cluster_labels(n: int, pairs: np.ndarray) -> np.ndarray:
    """Connected components of a graph with ``n`` nodes and edge list ``pairs`` [P, 2].

    Label propagation with pointer jumping. Labels are renumbered 0, 1, … in order of each
    component's smallest member, so they are deterministic.
    """
    labels = np.arange(n)
    if len(pairs):
        i, j = pairs[:, 0], pairs[:, 1]
        while True:
            m = np.minimum(labels[i], labels[j])
            new = labels.copy()
            np.minimum.at(new, i, m)
            np.minimum.at(new, j, m)
            while True:  # pointer jumping: label of my label
                jumped = new[new]
                if np.array_equal(jumped, new):
                    break
                new = jumped
            if np.array_equal(new, labels):
                break
            labels = new
    _, renum = np.unique(labels, return_inverse=True)
    return renum.astype(np.int64)


def clusters(positions, radii, tol: float = 0.05) -> np.ndarray:
    """Cluster label per sphere (connected components of the bond graph), int [N]."""
    p = positions_3d(positions)
    return cluster_labels(len(p), bond_pairs(p, radii, tol))


# ---------------------------------------------------------------------------------------
# Shape descriptors
# ---------------------------------------------------------------------------------------


def _volumes(radii: np.ndarray) -> np.ndarray:
    return (4.0 / 3.0) * math.pi * radii**3


def radius_of_gyration(positions, radii) -> float:
    """Radius of gyration of a rigid set of uniform spheres [m].

    ``Rg² = Σ V_i (|r_i − c|² + (3/5) a_i²) / Σ V_i`` with ``c`` the volume-weighted centre:
    the spheres' own moments (3/5 a²) are included, so one sphere gives ``Rg = √(3/5) a``.
    Overlaps of softened contacts are ignored (volumes add).
    """
    p = positions_3d(positions)
    a = _as_radii(radii, len(p))
    v = _volumes(a)
    c = (v[:, None] * p).sum(axis=0) / v.sum()
    d2 = ((p - c) ** 2).sum(axis=1)
    return float(math.sqrt(float((v * (d2 + 0.6 * a**2)).sum() / v.sum())))


def principal_axis(positions) -> tuple[np.ndarray, np.ndarray]:
    """Principal axes of the gyration tensor of the centres.

    Returns
    -------
    axis : array [3]
        Unit vector of the largest principal direction (sign: first non-zero component > 0).
    extents : array [3]
        Square roots of the eigenvalues, largest first [m].
    """
    p = positions_3d(positions)
    q = p - p.mean(axis=0)
    s = q.T @ q / max(len(p), 1)
    w, v = np.linalg.eigh(s)
    order = np.argsort(w)[::-1]
    w = np.clip(w[order], 0.0, None)
    axis = v[:, order[0]]
    nz = np.flatnonzero(np.abs(axis) > 1e-12)
    if len(nz) and axis[nz[0]] < 0:
        axis = -axis
    return axis, np.sqrt(w)


#: Methods of :func:`hydrodynamic_radius`.
HYDRODYNAMIC_METHODS = ("kirkwood", "rpy")


def hydrodynamic_radius(positions, radii, method: str = "kirkwood") -> float:
    """Equivalent hydrodynamic (Stokes) radius of a rigid set of spheres [m].

    ``method="kirkwood"`` (default) is the formula below. ``method="rpy"`` solves the rigid
    body's motion with Rotne–Prager–Yamakawa interactions between all its spheres
    (:func:`mrinav.hydrodynamics.rigid_mobility`; pure NumPy, O(N³)) and returns
    ``3 / (6πη tr μ)`` — the radius of the sphere with the body's orientation-averaged
    translational mobility. Kirkwood's formula is the same average taken *before* solving
    (pre-averaged interactions), which overestimates the mobility of compact bodies: for
    the 13-sphere cuboctahedron it gives 2.27 a against 2.48 a (−8 %); both agree for a
    dimer (4a/3).

    Kirkwood–Riseman double-sum approximation (Kirkwood & Riseman, J. Chem. Phys. 16, 565,
    1948; orientation-averaged Oseen interaction between beads)::

        1 / R_h = (1 / N²) · [ Σ_i 1/a_i + Σ_{i≠j} 1/r_ij ]

    so the body's orientation-averaged translational drag is ``6πη R_h``. It is exact for one
    sphere (``R_h = a``), gives ``4a/3`` for a touching dimer (exact value 1.38a, i.e. −3 %)
    and grows as ``N / (2 ln N)`` for long straight chains (slender-body scaling). Pairs
    closer than ``a_i + a_j`` (softened-contact overlaps) use ``r_ij`` as it is.
    """
    p = positions_3d(positions)
    n = len(p)
    a = _as_radii(radii, n)
    if method not in HYDRODYNAMIC_METHODS:
        raise ValueError(f"method = {method!r}: allowed one of {', '.join(HYDRODYNAMIC_METHODS)}")
    if method == "rpy":
        from mrinav.hydrodynamics import rigid_mobility
        mu = rigid_mobility(p, a, 1.0)
        return float(3.0 / (6.0 * math.pi * np.trace(mu)))
    s = float((1.0 / a).sum())
    if n > 1:
        # chunked to bound memory at O(chunk · N)
        chunk = max(1, 2_000_000 // n)
        for k in range(0, n, chunk):
            d = np.linalg.norm(p[k:k + chunk, None, :] - p[None, :, :], axis=2)
            rows = np.arange(k, min(k + chunk, n))
            d[rows - k, rows] = np.inf
            s += float((1.0 / d).sum())
    return float(n * n / s)


@dataclass(frozen=True)
class AgglomerateProperties:
    """Properties of one agglomerate (a rigid set of spheres). SI units.

    Attributes
    ----------
    n_particles : int
    volume : float
        Total solid volume Σ (4/3)π a³ [m³].
    magnetic_volume : float
        Total magnetic volume Σ V_m,i [m³].
    center : tuple of 3 floats
        Volume-weighted centre [m].
    radius_of_gyration : float
        See :func:`radius_of_gyration` [m].
    hydrodynamic_radius : float
        Equivalent Stokes radius by :func:`hydrodynamic_radius` (Kirkwood–Riseman unless
        ``hydrodynamics="rpy"``) [m].
    volume_equivalent_radius : float
        Radius of the sphere of the same solid volume, (Σ a³)^(1/3) [m].
    axis : tuple of 3 floats
        Principal axis of the centres (unit vector).
    length : float
        Extent along the axis, from outer surface to outer surface [m].
    width : float
        Largest extent perpendicular to the axis, surface to surface [m].
    """

    n_particles: int
    volume: float
    magnetic_volume: float
    center: tuple
    radius_of_gyration: float
    hydrodynamic_radius: float
    volume_equivalent_radius: float
    axis: tuple
    length: float
    width: float

    def to_dict(self) -> dict:
        return asdict(self)


def agglomerate_properties(positions, radii, magnetic_volumes, hydrodynamics: str = "kirkwood") -> AgglomerateProperties:
    """Properties of an agglomerate for use as a navigated body.

    Parameters
    ----------
    positions : array [N, 2] or [N, 3], m
        Sphere centres (all spheres of the agglomerate; no bond check is made).
    radii : array [N] or scalar, m
    magnetic_volumes : array [N] or scalar, m³
        Magnetic volume of each sphere (volume × magnetic fraction).
    hydrodynamics : {"kirkwood", "rpy"}
        Method of :func:`hydrodynamic_radius`.

    Returns
    -------
    AgglomerateProperties
    """
    p = positions_3d(positions)
    n = len(p)
    if n == 0:
        raise ValueError("an agglomerate needs at least one sphere")
    a = _as_radii(radii, n)
    vm = np.broadcast_to(np.asarray(magnetic_volumes, dtype=float), (n,))
    v = _volumes(a)
    c = (v[:, None] * p).sum(axis=0) / v.sum()
    axis, _ = principal_axis(p)
    along = (p - c) @ axis
    length = float((along + a).max() - (along - a).min())
    perp = (p - c) - along[:, None] * axis[None, :]
    width = float(2.0 * (np.linalg.norm(perp, axis=1) + a).max())
    return AgglomerateProperties(
        n_particles=n,
        volume=float(v.sum()),
        magnetic_volume=float(vm.sum()),
        center=tuple(float(x) for x in c),
        radius_of_gyration=radius_of_gyration(p, a),
        hydrodynamic_radius=hydrodynamic_radius(p, a, hydrodynamics),
        volume_equivalent_radius=float((a**3).sum() ** (1.0 / 3.0)),
        axis=tuple(float(x) for x in axis),
        length=length,
        width=width,
    )


# ---------------------------------------------------------------------------------------
# Cluster and chain statistics
# ---------------------------------------------------------------------------------------


def _is_path(members: np.ndarray, pairs: np.ndarray) -> tuple[bool, list[int]]:
    """Whether the bond graph on ``members`` is a simple path; if so the ordered members."""
    k = len(members)
    if k == 1:
        return True, [int(members[0])]
    inside = np.isin(pairs[:, 0], members) & np.isin(pairs[:, 1], members)
    e = pairs[inside]
    if len(e) != k - 1:
        return False, []
    deg = np.zeros(k, dtype=int)
    pos = {int(m): q for q, m in enumerate(members)}
    adj: list[list[int]] = [[] for _ in range(k)]
    for i, j in e:
        qi, qj = pos[int(i)], pos[int(j)]
        deg[qi] += 1
        deg[qj] += 1
        adj[qi].append(qj)
        adj[qj].append(qi)
    if deg.max() > 2:
        return False, []
    ends = np.flatnonzero(deg == 1)
    order = [int(ends[0])]
    prev = -1
    while len(order) < k:
        nxt = [q for q in adj[order[-1]] if q != prev]
        prev = order[-1]
        order.append(nxt[0])
    return True, [int(members[q]) for q in order]


def cluster_summary(positions, radii, field_direction=None, tol: float = 0.05,
                    magnetic_volumes=None) -> list[dict]:
    """One record per cluster, largest first.

    Each record: ``members`` (indices), ``size``, ``linear`` (bool), ``axis`` [3],
    ``angle_to_field_deg`` (None without a field), ``signed_tilt_deg`` (angle of the axis
    from the field direction within the x–y plane, sign by the right-hand rule about z,
    in (−90°, 90°]; None without a field), ``bow`` (sagitta over end-to-end length for
    linear chains of ≥ 3 spheres, else None), ``center`` [3] and, if ``magnetic_volumes`` is
    given, ``properties`` (:func:`agglomerate_properties` as a dict).
    """
    p = positions_3d(positions)
    n = len(p)
    a = _as_radii(radii, n)
    pairs = bond_pairs(p, a, tol)
    labels = cluster_labels(n, pairs)
    f = None
    if field_direction is not None:
        f = np.asarray(field_direction, dtype=float)
        f = np.concatenate([f, np.zeros(3 - len(f))]) if len(f) < 3 else f
        nf = np.linalg.norm(f)
        f = f / nf if nf > 0 else None
    out = []
    for lab in range(labels.max() + 1 if n else 0):
        members = np.flatnonzero(labels == lab)
        rec: dict = {"members": members.tolist(), "size": int(len(members))}
        linear, ordered = _is_path(members, pairs)
        rec["linear"] = bool(linear)
        q = p[members]
        rec["center"] = q.mean(axis=0).tolist()
        if len(members) >= 2:
            axis, _ = principal_axis(q)
        else:
            axis = np.full(3, np.nan)
        rec["axis"] = axis.tolist()
        if f is not None and len(members) >= 2:
            c = abs(float(axis @ f))
            rec["angle_to_field_deg"] = math.degrees(math.acos(min(1.0, c)))
            # signed in-plane tilt: rotation from the field direction to the axis about z
            cross_z = f[0] * axis[1] - f[1] * axis[0]
            dot = f[0] * axis[0] + f[1] * axis[1]
            ang = math.degrees(math.atan2(cross_z, dot))
            if ang > 90.0:
                ang -= 180.0
            elif ang <= -90.0:
                ang += 180.0
            rec["signed_tilt_deg"] = ang
        else:
            rec["angle_to_field_deg"] = None
            rec["signed_tilt_deg"] = None
        if linear and len(members) >= 3:
            ends = p[ordered[0]], p[ordered[-1]]
            span = ends[1] - ends[0]
            length = float(np.linalg.norm(span))
            if length > 0:
                u = span / length
                rel = q - ends[0]
                dist = np.linalg.norm(rel - np.outer(rel @ u, u), axis=1)
                rec["bow"] = float(dist.max() / length)
            else:
                rec["bow"] = None
        else:
            rec["bow"] = None
        if magnetic_volumes is not None:
            vm = np.broadcast_to(np.asarray(magnetic_volumes, dtype=float), (n,))
            rec["properties"] = agglomerate_properties(q, a[members], vm[members]).to_dict()
        out.append(rec)
    out.sort(key=lambda r: (-r["size"], r["members"][0]))
    return out


def chain_statistics(positions, radii, field_direction=None, tol: float = 0.05) -> dict:
    """Chain statistics of a configuration.

    Returns
    -------
    dict with
        ``n_clusters`` (all clusters, free spheres included), ``n_chains`` (clusters of ≥ 2),
        ``n_free`` (free spheres), ``fraction_in_chains`` (spheres in chains / N),
        ``mean_chain_length`` (mean number of spheres per chain; 0 if none),
        ``max_chain_length``, ``length_distribution`` ({size: count} over chains, as
        string keys for JSON), ``fraction_linear`` (linear chains / chains),
        ``mean_angle_to_field_deg`` (mean over chains of the acute angle between chain axis
        and field; None without a field or without chains), ``mean_bow`` (mean bow of linear
        chains of ≥ 3 spheres; None if none) and ``tilt_upper_deg`` / ``tilt_lower_deg``
        (mean signed in-plane tilt of chains whose centre has y > 0 / y < 0; opposite signs
        indicate the shear of a flow symmetric about y = 0; None if no such chains).
    """
    p = positions_3d(positions)
    n = len(p)
    recs = cluster_summary(p, radii, field_direction, tol)
    chains = [r for r in recs if r["size"] >= 2]
    sizes = [r["size"] for r in chains]
    dist: dict[str, int] = {}
    for s in sorted(sizes):
        dist[str(s)] = dist.get(str(s), 0) + 1
    angles = [r["angle_to_field_deg"] for r in chains if r["angle_to_field_deg"] is not None]
    bows = [r["bow"] for r in chains if r["bow"] is not None]
    up = [r["signed_tilt_deg"] for r in chains if r["signed_tilt_deg"] is not None and r["center"][1] > 0]
    lo = [r["signed_tilt_deg"] for r in chains if r["signed_tilt_deg"] is not None and r["center"][1] < 0]
    return {
        "n_clusters": len(recs),
        "n_chains": len(chains),
        "n_free": n - int(sum(sizes)),
        "fraction_in_chains": float(sum(sizes)) / n if n else 0.0,
        "mean_chain_length": float(np.mean(sizes)) if sizes else 0.0,
        "max_chain_length": int(max(sizes)) if sizes else 0,
        "length_distribution": dist,
        "fraction_linear": float(np.mean([r["linear"] for r in chains])) if chains else 0.0,
        "mean_angle_to_field_deg": float(np.mean(angles)) if angles else None,
        "mean_bow": float(np.mean(bows)) if bows else None,
        "tilt_upper_deg": float(np.mean(up)) if up else None,
        "tilt_lower_deg": float(np.mean(lo)) if lo else None,
    }


def agglomerates(positions, radii, magnetic_volumes, tol: float = 0.05,
                 min_size: int = 1) -> list[AgglomerateProperties]:
    """Properties of every cluster of at least ``min_size`` spheres, largest first.

    The bridge from a simulated configuration to navigated bodies: e.g.
    ``agglomerates(p, a, vm, min_size=2)[0]`` is the largest chain of a run.

    Parameters
    ----------
    positions : array [N, 2] or [N, 3], m
    radii : array [N] or scalar, m
    magnetic_volumes : array [N] or scalar, m³
    tol : float
        Bond tolerance (see :func:`bond_pairs`).
    min_size : int
        Smallest cluster size reported.
    """
    p = positions_3d(positions)
    n = len(p)
    a = _as_radii(radii, n)
    vm = np.broadcast_to(np.asarray(magnetic_volumes, dtype=float), (n,))
    labels = clusters(p, a, tol)
    out = []
    for lab in range(labels.max() + 1 if n else 0):
        m = np.flatnonzero(labels == lab)
        if len(m) >= min_size:
            out.append(agglomerate_properties(p[m], a[m], vm[m]))
    out.sort(key=lambda x: (-x.n_particles, x.center))
    return out
