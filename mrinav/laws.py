"""Physical laws, each one small function and the single place its formula lives.

Every law here is written with arithmetic and the NumPy functions ``np.sqrt``, ``np.log``,
``np.exp``, ``np.maximum``, ``np.minimum`` only, so that the same function serves

- NumPy arrays (the readable reference implementations),
- scalars inside ``numba.njit`` kernels (numba compiles these NumPy calls on scalars), and
- casadi ``SX``/``MX`` symbols (casadi implements NumPy's ufunc protocol, so
  ``np.sqrt(SX)`` is ``sqrt(SX)`` and ``np.maximum`` is ``fmax``) for the nonlinear MPC.

Nothing here branches on the value of an argument (no ``if x < c``), which would break the
array and symbolic uses. All quantities SI.
"""

from __future__ import annotations

import numpy as np

PI = 3.141592653589793

# ---------------------------------------------------------------------------------------
# Wall factors: U/U∞ for a sphere moving along the axis of a circular tube
# ---------------------------------------------------------------------------------------

#: Parameters of the wall factor as printed in the source paper (Eq. 3).
PAPER_WALL_P = 1.5
PAPER_WALL_LAMBDA0 = 0.29


def wall_factor_paper(lam, p=PAPER_WALL_P, lambda0=PAPER_WALL_LAMBDA0):
    """Wall factor U/U∞ exactly as printed in the source paper, Eq. 3.

    ``(1 − λ^p) / (1 + λ/λ0)`` with p = 1.5, λ0 = 0.29. The printed form lacks the exponent
    ``p`` on the denominator's ``λ/λ0`` that the cited correlation has (see
    :func:`wall_factor_kdf`).

    Parameters
    ----------
    lam : float or array
        Diameter ratio λ = d/l (particle over vessel diameter) [-], 0 ≤ λ ≤ 1.
    """
    return (1.0 - lam**p) / (1.0 + lam / lambda0)


def kdf_parameters(reynolds):
    """Reynolds dependence of the Kehlenbeck–Di Felice wall-factor parameters.

    ``p = (1.44 + 0.5466 Re^0.434) / (1 + 0.2555 Re^0.434)`` and
    ``λ0 = (0.283 + 0.041 Re^0.524) / (1 + 0.0254 Re^0.524)`` (Kehlenbeck & Di Felice,
    Chem. Eng. Technol. 22, 1999, as reported in PHYSICS.md — coefficients *unverified*
    against the original). At Re → 0 this gives the Stokes values p = 1.44, λ0 = 0.283; at
    Re → ∞, p → 2.14 and λ0 → 1.61 (weaker wall effect at high Re).

    Parameters
    ----------
    reynolds : float or array
        Particle Reynolds number ρ U∞ d / η [-], ≥ 0.

    Returns
    -------
    (p, lambda0)
    """
    r1 = reynolds**0.434
    r2 = reynolds**0.524
    p = (1.44 + 0.5466 * r1) / (1.0 + 0.2555 * r1)
    lambda0 = (0.283 + 0.041 * r2) / (1.0 + 0.0254 * r2)
    return p, lambda0


def wall_factor_kdf(lam, reynolds=0.0):
    """Kehlenbeck–Di Felice wall factor U/U∞ with Reynolds dependence.

    ``(1 − λ^p) / (1 + (λ/λ0)^p)`` with ``p, λ0`` from :func:`kdf_parameters`. The
    correlation claims validity for λ ≤ 0.9 and 0.01 < Re < 1000 (the "corrected" form of
    the source paper's Eq. 3).

    Parameters
    ----------
    lam : float or array
        Diameter ratio λ = d/l [-].
    reynolds : float or array
        Particle Reynolds number based on U∞ [-].
    """
    p, lambda0 = kdf_parameters(reynolds)
    return (1.0 - lam**p) / (1.0 + (lam / lambda0) ** p)


def wall_factor_haberman(lam):
    """Haberman–Sayre (1958) wall factor U/U∞ for a sphere on the axis of a tube, Stokes flow.

    ``(1 − 2.1050λ + 2.0865λ³ − 1.7068λ⁵ + 0.72603λ⁶) / (1 − 0.75857λ⁵)``. Accurate to a
    few per cent for λ ≲ 0.6 (David Taylor Model Basin report 1143, 1958); the Stokes-flow
    reference for tests.
    """
    num = 1.0 - 2.1050 * lam + 2.0865 * lam**3 - 1.7068 * lam**5 + 0.72603 * lam**6
    return num / (1.0 - 0.75857 * lam**5)


# ---------------------------------------------------------------------------------------
# Drag on a sphere
# ---------------------------------------------------------------------------------------


def particle_reynolds(speed, radius, fluid_density, viscosity):
    """Particle Reynolds number ``Re = ρ_f |U| 2a / η`` [-]."""
    return fluid_density * speed * 2.0 * radius / viscosity


def stokes_drag(speed, radius, viscosity):
    """Stokes drag ``F = 6πηaU`` [N] (source paper Eq. 2, with the radius ``a``)."""
    return 6.0 * PI * viscosity * radius * speed


def drag_correction(reynolds):
    """Finite-Re drag over Stokes drag, ``F/(6πηaU) = C_d Re / 24`` [-].

    Schiller–Naumann ``C_d = 24/Re (1 + 0.15 Re^0.687)`` (Schiller & Naumann, Z. Ver. Dtsch.
    Ing. 77, 1933) for Re < ~1000, and the Newton regime ``C_d = 0.44`` above. The two are
    joined as the maximum of the two corrections, ``max(1 + 0.15 Re^0.687, 0.44 Re / 24)``,
    which is continuous; the two curves cross at Re ≈ 990, so this departs from the literal
    piecewise switch at Re = 1000 only for 990 < Re < 1000, by < 0.5 %.
    """
    return np.maximum(1.0 + 0.15 * reynolds**0.687, 0.44 * reynolds / 24.0)


def sphere_drag(speed, radius, viscosity, fluid_density):
    """Drag on a sphere at any Re: ``6πηaU · drag_correction(Re)`` [N].

    Equals :func:`stokes_drag` as Re → 0 and ``½ ρ C_d π a² U²`` with C_d = 0.44 at high Re.
    """
    re = particle_reynolds(speed, radius, fluid_density, viscosity)
    return stokes_drag(speed, radius, viscosity) * drag_correction(re)


def drag_coefficient(reynolds):
    """Sphere drag coefficient ``C_d = 24/Re · drag_correction(Re)`` [-] (Re > 0)."""
    return 24.0 / reynolds * drag_correction(reynolds)


# ---------------------------------------------------------------------------------------
# Magnetophoresis
# ---------------------------------------------------------------------------------------


def gradient_force(magnetic_volume, saturation_magnetization, gradient):
    """Force on a saturated magnetic body in a gradient, ``F = V_m M_s ∂B/∂x`` [N] (Eq. 1).

    Parameters
    ----------
    magnetic_volume : float or array
        Volume of magnetic material V_m [m³].
    saturation_magnetization : float
        M_s [A/m].
    gradient : float or array
        Gradient of the field magnitude ∂|B|/∂x [T/m].
    """
    return magnetic_volume * saturation_magnetization * gradient


# =======================================================================================
# Vessel flow and navigated-body laws — section owned by the navigation engineer
# (mrinav.vessels, mrinav.body, mrinav.envs). Same rules as above: arithmetic and
# np.sqrt/np.log/np.exp/np.maximum/np.minimum only, no value branches.
# =======================================================================================


def poiseuille_conductance_pipe(radius, length, viscosity):
    """Hydraulic conductance of a round tube, ``Q/Δp = π R⁴ / (8 η L)`` [m³/(s·Pa)].

    Hagen–Poiseuille (PHYSICS.md §5). radius R [m], length L [m], viscosity η [Pa·s].
    """
    return PI * radius**4 / (8.0 * viscosity * length)


def poiseuille_conductance_channel(half_width, length, viscosity, depth):
    """Conductance of a plane slit of width 2h and depth w, ``Q/Δp = (2h)³ w / (12 η L)``.

    Plane Poiseuille flow [m³/(s·Pa)]; h [m], L [m], η [Pa·s], w [m].
    """
    return 8.0 * half_width**3 * depth / (12.0 * viscosity * length)


def poiseuille_speed_pipe(mean_speed, xi):
    """Axial speed in a round tube at ``ξ = r/R``: ``u = 2 v̄ (1 − ξ²)`` [m/s] (PHYSICS §2)."""
    return 2.0 * mean_speed * (1.0 - xi * xi)


def poiseuille_speed_channel(mean_speed, xi):
    """Axial speed in a plane channel at ``ξ = y/h``: ``u = (3/2) v̄ (1 − ξ²)`` [m/s]."""
    return 1.5 * mean_speed * (1.0 - xi * xi)


def faxen_speed_pipe(mean_speed, xi, radius_ratio):
    """Free-sphere speed in tube Poiseuille flow by Faxén's law, ``U = u + (a²/6)∇²u``.

    With ``u = 2v̄(1 − ξ²)``, ``∇²u = −8v̄/R²``: ``U = 2v̄(1 − ξ² − (2/3)(a/R)²)`` [m/s].
    ``xi = r/R`` of the sphere centre, ``radius_ratio = a/R``. Faxén (1922); valid while the
    sphere is small against R (the wall hindrance of confined motion is separate:
    :func:`wall_factor_kdf`).
    """
    return 2.0 * mean_speed * (1.0 - xi * xi - (2.0 / 3.0) * radius_ratio * radius_ratio)


def faxen_speed_channel(mean_speed, xi, radius_ratio):
    """Free-sphere speed in plane Poiseuille flow by Faxén's law [m/s].

    ``u = 1.5v̄(1 − ξ²)``, ``∇²u = −3v̄/h²``: ``U = 1.5v̄(1 − ξ² − (1/3)(a/h)²)``.
    """
    return 1.5 * mean_speed * (1.0 - xi * xi - (1.0 / 3.0) * radius_ratio * radius_ratio)


def womersley_number(radius, angular_frequency, fluid_density, viscosity):
    """Womersley number ``α = R √(ωρ/η)`` [-]; flow is quasi-steady for α ≲ 1 (PHYSICS §5)."""
    return radius * np.sqrt(angular_frequency * fluid_density / viscosity)


def wall_shear_rate_pipe(mean_speed, diameter):
    """Wall shear rate of tube Poiseuille flow ``8 v̄ / D`` [1/s] (PHYSICS §5)."""
    return 8.0 * mean_speed / diameter


def buoyant_weight(volume, density, fluid_density, g):
    """Gravity minus buoyancy on a body, ``V (ρ − ρ_f) g`` [N] (source paper Eq. 23).

    ``g`` may be a scalar or a gravity vector component [m/s²].
    """
    return volume * (density - fluid_density) * g
