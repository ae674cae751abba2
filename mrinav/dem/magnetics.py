"""Magnetisation of the spheres: saturated, linear (Eq. 12) and mutual induction (Eqs. 10–12).

- ``saturated``: ``m_i = M_s V_m B_ext(x_i)/|B_ext(x_i)|`` — every particle saturated along
  the external field (valid when |B0| ≫ the saturating field, e.g. 1.5–3 T; docs/physics.md §2).
- ``linear``: ``m_i = (4π/μ0) K a_i³ B_ext(x_i)``, capped at ``M_s V_m`` (external field only).
- ``mutual``: ``m_i = cap(χ_i (B_ext(x_i) + Σ_j B_ji(m_j)))`` solved for all moments.
  Without any particle at the cap the system is linear, ``(I − χD) m = χ B_ext``, solved
  matrix-free by GMRES (scipy) warm-started from the previous moments; one application of
  ``D`` is one dipole-field sweep. With saturated particles the map is nonlinear and is
  solved by a damped fixed-point iteration started from the capped GMRES solution.
  A plain fixed point ``m ← χ(B_ext + D m)`` converges only when the spectral radius of
  ``χD`` is < 1: two touching equal spheres along the field have ``ρ = 2K a³/r³ = K/4``,
  but overlapping spheres or long touching chains of large K approach or pass 1, so GMRES
  is the default.

Body torques. A superparamagnetic (or magnetically soft) sphere's moment lies along the
*local* field ``B_loc = B_ext + Σ_j B_ji``, so the magnetic torque on the body,
``m × B_loc``, vanishes; a chain turns towards the field through the dipole *forces* (their
moment about the pair's centre), not through body torques. ``mutual`` solves for moments
along ``B_loc`` and keeps both torque parts (``m × B_ext`` and ``m × B_dip``, which cancel to
the solve tolerance). ``saturated`` and ``linear`` place the moments along ``B_ext`` — an
approximation of their direction, off by ≈ |B_dip|/|B_ext| (≈ 1° for touching saturated
magnetite at 3 T) — and then ``m × B_ext = 0`` but ``m × B_dip ≠ 0``: a spurious torque as
large as a pair's restoring couple, which tangential contacts turn into a torque on the pair
(a touching dimer did not align: docs/engine.md, Magnetic body torques). For these two models
the dipole body torque is therefore dropped (reference and kernels alike), so the total
magnetic torque on each sphere is 0 as in the local-field picture; the field torque
``m × B_ext`` is still computed (0 for computed moments, nonzero for moments passed in).
The forces keep the along-``B_ext`` approximation (its force error against mutual
induction: docs/engine.md, Magnetic body torques).

Two-sphere closed form (used by the tests): equal spheres at distance r, field along the
line of centres: ``m = χB0/(1 − 2K a³/r³)``; perpendicular: ``m = χB0/(1 + K a³/r³)``.
"""

from __future__ import annotations

import numpy as np

from mrinav import laws

from mrinav.dem.model import Particles, Physics
from mrinav.dem.terms import switches


class MagnetizationError(RuntimeError):
    """The mutual-induction solve did not converge."""


def dipole_fields_ref(positions: np.ndarray, moments: np.ndarray, cutoff: float = np.inf) -> np.ndarray:
    """Field of all other dipoles at each particle (Eq. 10's sum), NumPy reference, O(N²).

    Parameters
    ----------
    positions : [N, 3] m
    moments : [N, 3] A·m²
    cutoff : m — pairs at centre distance ≥ cutoff are skipped.

    Returns
    -------
    [N, 3] T
    """
    n = positions.shape[0]
    out = np.zeros((n, 3))
    for start in range(0, n, 512):
        stop = min(n, start + 512)
        r = positions[start:stop, None, :] - positions[None, :, :]  # r_i - r_j  [b, N, 3]
        d = np.sqrt(np.einsum("abk,abk->ab", r, r))
        idx = np.arange(start, stop)
        d[idx - start, idx] = np.inf
        mask = d < cutoff
        dd = np.where(mask, d, 1.0)
        rhat = r / dd[..., None]
        mj_r = np.einsum("abk,bk->ab", rhat, moments)
        c_r, c_m = laws.dipole_field_coeffs(dd, mj_r)
        b = c_r[..., None] * rhat + c_m[..., None] * moments[None, :, :]
        out[start:stop] = np.einsum("ab,abk->ak", mask.astype(float), b)
    return out


def susceptibility(particles: Particles) -> np.ndarray:
    """Linear moment per unit field χ_i = (4π/μ0) K a³ [N] A·m²/T (Eq. 12)."""
    return laws.induced_moment_coefficient(particles.susceptibility_factor, particles.radius)


def cap(moments: np.ndarray, particles: Particles) -> np.ndarray:
    """Moments [N, 3] with magnitudes capped at M_s V_m (linear-then-clamped saturation)."""
    norm = np.sqrt(np.einsum("ik,ik->i", moments, moments))
    return moments * laws.saturation_scale(norm, particles.saturation_moment)[:, None]


def external_moments(positions, particles: Particles, physics: Physics) -> np.ndarray:
    """Moments [N, 3] A·m² for the ``saturated`` and ``linear`` models (external field only)."""
    b = physics.field_at(positions)
    if physics.magnetization == "saturated":
        norm = np.sqrt(np.einsum("ik,ik->i", b, b))
        return b * (particles.saturation_moment / np.maximum(norm, 1e-300))[:, None]
    return cap(b * susceptibility(particles)[:, None], particles)


def solve_mutual(positions, particles: Particles, physics: Physics, field_fn, warm=None,
                 rtol: float = 1e-10, maxiter: int = 500) -> np.ndarray:
    """Self-consistent moments with mutual induction and saturation (Eqs. 10–12).

    Parameters
    ----------
    positions : [N, 3] m
    field_fn : callable(moments [N, 3]) -> [N, 3] T
        The dipole-field sweep (reference or compiled) at ``positions`` with the cutoff.
    warm : [N, 3] or None — warm start (previous moments).
    rtol : relative tolerance on the moments.

    Raises
    ------
    MagnetizationError
        If neither GMRES nor the damped iteration converges.
    """
    from scipy.sparse.linalg import LinearOperator, gmres

    n = positions.shape[0]
    chi = susceptibility(particles)
    b_ext = physics.field_at(positions)
    dim3 = 3 * n

    def matvec(x):
        m = x.reshape(n, 3)
        return (m - chi[:, None] * field_fn(m)).ravel()

    rhs = (chi[:, None] * b_ext).ravel()
    x0 = None if warm is None or warm.shape != (n, 3) else np.asarray(warm, float).ravel()
    op = LinearOperator((dim3, dim3), matvec=matvec, dtype=np.float64)
    sol, info = gmres(op, rhs, x0=x0, rtol=rtol, atol=0.0, restart=min(dim3, 60), maxiter=maxiter)
    m = sol.reshape(n, 3)
    msat = particles.saturation_moment
    norm = np.sqrt(np.einsum("ik,ik->i", m, m))
    if info == 0 and np.all(norm <= msat * (1 + 1e-12)):
        return m
    # Nonlinear (capped) problem: damped fixed point from the capped linear solution.
    m = cap(m if np.all(np.isfinite(m)) else chi[:, None] * b_ext, particles)
    scale = max(float(np.max(msat)), 1e-300)
    omega = 0.5
    for _ in range(maxiter):
        new = cap(chi[:, None] * (b_ext + field_fn(m)), particles)
        step = new - m
        m = m + omega * step
        if np.max(np.abs(step)) <= rtol * scale * 10:
            return m
    raise MagnetizationError(
        f"mutual induction: damped iteration did not converge in {maxiter} iterations "
        f"(last change {np.max(np.abs(step)) / scale:.2e} of M_s V_m); use "
        f"magnetization='saturated' or separate overlapping particles")


def compute_moments(positions, particles: Particles, physics: Physics, warm=None, field_fn=None):
    """Moments [N, 3] A·m² for ``physics.magnetization``.

    ``field_fn`` (dipole-field sweep) is needed for ``mutual``; default: the O(N²) reference
    with ``physics.dipole_cutoff``.
    """
    if physics.magnetization in ("saturated", "linear"):
        return external_moments(positions, particles, physics)
    if field_fn is None:
        def field_fn(m):
            return dipole_fields_ref(positions, m, physics.dipole_cutoff)
    if not switches(physics.terms).dipole:
        return external_moments(positions, particles, physics.replace(magnetization="linear"))
    return solve_mutual(positions, particles, physics, field_fn, warm=warm)
