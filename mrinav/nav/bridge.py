"""From simulator results to navigated bodies: the one bridge between the DEM and navigation.

:func:`body_from_agglomerate` reduces one agglomerate's spheres (positions, radii, magnetic
volumes) to a :class:`mrinav.nav.body.Body` — hydrodynamic radius by Kirkwood–Riseman or by
the rigid-body Rotne–Prager–Yamakawa mobility (:mod:`mrinav.hydrodynamics`), drag
factors along and across B0 for elongated bodies; :func:`bodies_from_run` does it for the
largest agglomerates of a ``mrinav simulate`` run directory.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from mrinav.analysis import _as_radii, agglomerate_properties, clusters, positions_3d
from mrinav.config import ConfigError, load
from mrinav.constants import COMPOSITE_50, Material
from mrinav.dem.scene import load_scene, scene_material
from mrinav.hydrodynamics import rigid_mobility
from mrinav.nav.body import Body

PI = math.pi


#: Largest agglomerate (spheres) whose radius ``body_from_agglomerate`` computes by RPY by
#: default (a dense (3N + 6)² solve: 1.4 s at 1000 spheres, 0.05 s at 300, on this machine).
RPY_MAX_SPHERES = 1000


def body_from_agglomerate(positions, radii, magnetic_volumes, material: Material = COMPOSITE_50,
                          name: str = "simulated", hydrodynamics: str = "auto", field_direction=None) -> Body:
    """A :class:`Body` from a simulator configuration (one agglomerate's spheres).

    Uses :func:`mrinav.analysis.agglomerate_properties`: summed solid and magnetic volumes
    and the hydrodynamic radius by ``hydrodynamics``:

    - ``"rpy"``: the rigid body's orientation-averaged mobility with Rotne–Prager–Yamakawa
      interactions between its spheres (O(N³));
    - ``"kirkwood"``: the Kirkwood–Riseman (pre-averaged) formula, O(N²);
    - ``"auto"`` (default): ``rpy`` up to :data:`RPY_MAX_SPHERES` spheres, else ``kirkwood``.

    With ``field_direction`` (the direction of B0 in the frame of ``positions``, which the
    agglomerate keeps in the scanner) and the RPY method (``auto`` resolving to Kirkwood for
    a large body leaves it isotropic), the drag factors along and across
    B0 come from the rigid body's mobility tensor ``μ``: ``drag_along_field = a_∥/a_h`` with
    ``a_∥ = 1/(6πη b̂·μ·b̂)`` and ``drag_across_field = a_⊥/a_h`` with
    ``a_⊥ = 2/(6πη tr[(I − b̂b̂) μ])``; without it the body is isotropic.

    Against a rigid DEM run of the same agglomerate over a vessel segment
    (:mod:`mrinav.bench.reduced`), the RPY radius reproduces a compact 13-sphere cluster's
    lateral drift to 0.1 %; Kirkwood's is 8 % smaller and overestimates the drift by 8 %.
    """
    if hydrodynamics not in ("auto", "rpy", "kirkwood"):
        raise ConfigError(f"hydrodynamics = {hydrodynamics!r}: allowed auto, rpy, kirkwood")
    if field_direction is not None and hydrodynamics == "kirkwood":
        raise ConfigError("field_direction needs hydrodynamics = 'rpy' or 'auto' (got 'kirkwood')")
    p = positions_3d(positions)
    if hydrodynamics == "auto":
        hydrodynamics = "rpy" if len(p) <= RPY_MAX_SPHERES else "kirkwood"
    anisotropic = field_direction is not None and hydrodynamics == "rpy"
    # the RPY radius comes from the mobility tensor below when it is needed anyway
    props = agglomerate_properties(p, radii, magnetic_volumes,
                                   hydrodynamics="kirkwood" if anisotropic else hydrodynamics)
    a_h = props.hydrodynamic_radius
    k_par = k_perp = 1.0
    if anisotropic:
        bh = np.asarray(field_direction, dtype=float).reshape(-1)
        if bh.shape != (3,) or not np.isfinite(bh).all() or np.linalg.norm(bh) == 0:
            raise ConfigError(f"field_direction = {field_direction!r}: allowed a non-zero 3-vector")
        bh = bh / np.linalg.norm(bh)
        mu = rigid_mobility(p, _as_radii(radii, len(p)), 1.0)
        a_h = 3.0 / (6.0 * PI * float(np.trace(mu)))          # = hydrodynamic_radius(method="rpy")
        a_par = 1.0 / (6.0 * PI * float(bh @ mu @ bh))
        a_perp = 2.0 / (6.0 * PI * float(np.trace(mu) - bh @ mu @ bh))
        k_par, k_perp = a_par / a_h, a_perp / a_h
        if abs(k_par - k_perp) < 1e-9 * k_par:   # isotropic to rounding (e.g. a cubic cluster)
            k_par = k_perp = 1.0
    return Body(name=name, n_particles=props.n_particles, hydrodynamic_radius=a_h,
                solid_volume=props.volume, magnetic_volume=props.magnetic_volume,
                particle_density=material.density, saturation_magnetization=material.saturation_magnetization,
                drag_along_field=k_par, drag_across_field=k_perp,
                source=f"mrinav.analysis.agglomerate_properties of a simulator result ({hydrodynamics} radius"
                       + (", drag factors about B0)" if anisotropic else ")"))


def bodies_from_run(run_dir, count: int = 1, min_size: int = 1, frame: int = -1,
                    hydrodynamics: str = "auto", anisotropic: bool = True) -> list[Body]:
    """Navigated bodies from a ``mrinav simulate`` output directory (its ``trajectory.npz``).

    The ``count`` largest agglomerates (bonded clusters of at least ``min_size`` spheres,
    :func:`mrinav.analysis.clusters`) of frame ``frame`` (default: the last), each through
    :func:`body_from_agglomerate` with the scene's material; with ``anisotropic`` and the RPY
    method, their drag factors about the scene's B0 direction (agglomerates keep it).

    Raises
    ------
    ConfigError
        No ``trajectory.npz`` in ``run_dir``, or fewer agglomerates than asked for.
    """
    path = Path(run_dir) / "trajectory.npz"
    if not path.exists():
        raise ConfigError(f"run_dir = {str(run_dir)!r}: no trajectory.npz there (the output of mrinav simulate)")
    with np.load(path) as d:
        pos = d["positions"][frame]
        radii = d["radii"]
        vm = d["magnetic_volume"]
        scene = load_scene(json.loads(str(d["scene_json"])))
    mat = scene_material(scene)
    labels = clusters(pos, radii)
    groups = sorted((np.flatnonzero(labels == g) for g in np.unique(labels)), key=lambda m: (-len(m), int(m[0])))
    groups = [m for m in groups if len(m) >= min_size]
    if len(groups) < count:
        raise ConfigError(f"count = {count}: the run has {len(groups)} agglomerates of at least {min_size} spheres")
    b0 = np.asarray(scene.field.B0, dtype=float)
    fd = b0 if (anisotropic and hydrodynamics != "kirkwood" and np.linalg.norm(b0) > 0) else None
    out = []
    for k, m in enumerate(groups[:count]):
        b = body_from_agglomerate(pos[m], radii[m], vm[m], mat, name=f"{scene.name} agglomerate {k} ({len(m)} spheres)",
                                  hydrodynamics=hydrodynamics, field_direction=fd)
        out.append(load(Body, b, source=f"{path} frame {frame}: " + b.source))
    return out
