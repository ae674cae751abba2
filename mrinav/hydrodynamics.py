"""Low-Reynolds-number hydrodynamics of rigid sets of spheres (pure NumPy).

Sphere mobility matrices (free-draining or Rotne–Prager–Yamakawa, :mod:`mrinav.laws`),
the rigid-body velocity of a bonded set of spheres under given forces and torques, and the
rigid-body mobility tensor. Below the aggregation engine
in the layers (it needs only :mod:`mrinav.laws`), so that the rigid-agglomerate integrator
(:mod:`mrinav.dem.rigid`), the agglomerate analysis (:func:`mrinav.analysis.hydrodynamic_radius`)
and the navigated body's drag factors (:func:`mrinav.nav.bridge.body_from_agglomerate`) all
import it from here. ``mrinav.dem.hydrodynamics`` re-exports it.
The equations are those in :mod:`mrinav.dem.rigid`'s docstring.
"""

from __future__ import annotations

import numpy as np

from mrinav import laws

#: Sphere mobility models: free-draining, Rotne–Prager–Yamakawa.
HYDRODYNAMICS = ("free", "rpy")


def skew(r: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[r]×`` [n, 3, 3] of vectors r [n, 3] (``[r]× w = r × w``)."""
    s = np.zeros(r.shape[:-1] + (3, 3))
    s[..., 0, 1], s[..., 0, 2] = -r[..., 2], r[..., 1]
    s[..., 1, 0], s[..., 1, 2] = r[..., 2], -r[..., 0]
    s[..., 2, 0], s[..., 2, 1] = -r[..., 1], r[..., 0]
    return s


def mobility_matrix(positions, radii, viscosity: float, hydrodynamics: str = "rpy",
                    lambda_f: float = 1.0) -> np.ndarray:
    """Sphere mobility matrix ``M`` [3n, 3n] m/(N·s) of one body (velocity per force).

    ``free``: ``δ_ij I / (λ_f 6πη a_i)``. ``rpy``: self terms ``I / (6πη a_i)``, pair terms
    from :func:`mrinav.laws.rpy_pair_coeffs` (or the overlap form; a sphere inside another
    gets the larger sphere's self mobility).
    """
    p = np.asarray(positions, dtype=float)
    a = np.asarray(radii, dtype=float)
    n = len(p)
    if hydrodynamics not in HYDRODYNAMICS:
        raise ValueError(f"hydrodynamics = {hydrodynamics!r}: allowed one of {', '.join(HYDRODYNAMICS)}")
    eye = np.eye(3)
    if hydrodynamics == "free":
        m = np.zeros((n, 3, n, 3))
        for i in range(n):
            m[i, :, i, :] = eye / (lambda_f * laws.stokes_drag(1.0, a[i], viscosity))
        return m.reshape(3 * n, 3 * n)
    d = p[:, None, :] - p[None, :, :]                       # [n, n, 3]
    r = np.linalg.norm(d, axis=2)
    ai, aj = a[:, None] * np.ones((1, n)), np.ones((n, 1)) * a[None, :]
    rs = np.where(r > 0.0, r, 1.0)
    ci_far, crr_far = laws.rpy_pair_coeffs(rs, ai, aj, viscosity)
    with np.errstate(divide="ignore", invalid="ignore"):
        ci_ov, crr_ov = laws.rpy_overlap_coeffs(rs, ai, aj, viscosity)
    inside = 1.0 / laws.stokes_drag(1.0, np.maximum(ai, aj), viscosity)
    far = r >= ai + aj
    ov = (~far) & (r > np.abs(ai - aj))
    ci = np.where(far, ci_far, np.where(ov, ci_ov, inside))
    crr = np.where(far, crr_far, np.where(ov, crr_ov, 0.0))
    rh = d / rs[..., None]
    m = ci[:, :, None, None] * eye[None, None] + crr[:, :, None, None] * rh[..., :, None] * rh[..., None, :]
    idx = np.arange(n)
    m[idx, idx] = eye[None] / laws.stokes_drag(1.0, a, viscosity)[:, None, None]   # self terms
    m = m.transpose(0, 2, 1, 3)                              # [i, 3, j, 3]
    return m.reshape(3 * n, 3 * n)


def rigid_system(r: np.ndarray, mobility: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """The (3n + 6)² matrix of the unknowns (f, V, Ω) of one body (module docstring), with
    ``r`` [n, 3] the offsets from the centre and ``zeta`` [n] the rotational drags."""
    n = len(r)
    k = 3 * n
    A = np.zeros((k + 6, k + 6))
    A[:k, :k] = mobility
    sk = skew(r)                                            # [n, 3, 3], [r_i]×
    A[:k, k:k + 3] = np.tile(-np.eye(3), (n, 1))             # −V
    A[:k, k + 3:] = sk.reshape(k, 3)                         # −Ω × r_i = r_i × Ω
    A[k:k + 3, :k] = np.tile(np.eye(3), (1, n))              # Σ f_j
    A[k + 3:, :k] = sk.transpose(1, 0, 2).reshape(3, k)      # Σ r_j × f_j
    A[k + 3:, k + 3:] = zeta.sum() * np.eye(3)
    return A


def rigid_velocity(positions, radii, forces, torques, fluid_velocity, fluid_spin, viscosity: float,
                   hydrodynamics: str = "rpy", lambda_f: float = 1.0, lambda_m: float = 1.0,
                   mobility=None):
    """Velocity ``V`` [3] m/s and spin ``Ω`` [3] rad/s of one rigid body (see the module).

    Parameters
    ----------
    positions : [n, 3] m
    radii : [n] m
    forces, torques : [n, 3] N, N·m — non-hydrodynamic forces and torques on the spheres.
    fluid_velocity, fluid_spin : [n, 3] m/s, rad/s — u and Ω0 at the sphere centres.
    viscosity : Pa·s
    mobility : [3n, 3n] or None — :func:`mobility_matrix` (computed if None).

    Returns
    -------
    V, Omega, center : [3] each (``center`` the volume-weighted centre the spin is about).
    """
    p = np.asarray(positions, dtype=float)
    a = np.asarray(radii, dtype=float)
    n = len(p)
    vol = a**3
    c = (vol[:, None] * p).sum(axis=0) / vol.sum()
    r = p - c
    if mobility is None:
        mobility = mobility_matrix(p, a, viscosity, hydrodynamics, lambda_f)
    zeta = lambda_m * laws.rotational_drag(1.0, a, viscosity)
    k = 3 * n
    rhs = np.zeros(k + 6)
    rhs[:k] = -np.asarray(fluid_velocity, dtype=float).reshape(-1)
    rhs[k:k + 3] = forces.sum(axis=0)
    rhs[k + 3:] = np.cross(r, forces).sum(axis=0) + torques.sum(axis=0) + (zeta[:, None] * fluid_spin).sum(axis=0)
    sol = np.linalg.solve(rigid_system(r, mobility, zeta), rhs)
    return sol[k:k + 3], sol[k + 3:], c


def rigid_mobility(positions, radii, viscosity: float, hydrodynamics: str = "rpy") -> np.ndarray:
    """Translational mobility tensor ``μ`` [3, 3] m/(N·s) of a free rigid body in fluid at rest.

    ``V = μ F`` for a force ``F`` on the body without torque about its volume-weighted
    centre (loaded in proportion to the sphere volumes), with the spin the body takes up
    (translation–rotation coupling included): the system of :func:`rigid_velocity` solved
    for the three unit loads at once.
    """
    p = np.asarray(positions, dtype=float)
    a = np.asarray(radii, dtype=float)
    n = len(p)
    vol = a**3
    r = p - (vol[:, None] * p).sum(axis=0) / vol.sum()
    zeta = laws.rotational_drag(1.0, a, viscosity)
    k = 3 * n
    rhs = np.zeros((k + 6, 3))
    rhs[k:k + 3] = np.eye(3)      # unit total force; volume-proportional loads have no torque about c
    sol = np.linalg.solve(rigid_system(r, mobility_matrix(p, a, viscosity, hydrodynamics), zeta), rhs)
    return sol[k:k + 3]


__all__ = ["HYDRODYNAMICS", "skew", "mobility_matrix", "rigid_system", "rigid_velocity", "rigid_mobility"]
