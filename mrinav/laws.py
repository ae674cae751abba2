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

import math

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


#: Kehlenbeck–Di Felice coefficients (c0, c1, c2, exponent) of ``p`` and ``λ0``,
#: ``(c0 + c1 Re^e) / (1 + c2 Re^e)`` (:func:`kdf_parameters`).
KDF_P = (1.44, 0.5466, 0.2555, 0.434)
KDF_LAMBDA0 = (0.283, 0.041, 0.0254, 0.524)


def kdf_parameters(reynolds):
    """Reynolds dependence of the Kehlenbeck–Di Felice wall-factor parameters.

    ``p = (1.44 + 0.5466 Re^0.434) / (1 + 0.2555 Re^0.434)`` and
    ``λ0 = (0.283 + 0.041 Re^0.524) / (1 + 0.0254 Re^0.524)`` (Kehlenbeck & Di Felice,
    Chem. Eng. Technol. 22, 1999, as reported in docs/physics.md — coefficients *unverified*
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
    p0, p1, p2, pe = KDF_P
    l0, l1, l2, le = KDF_LAMBDA0
    r1 = reynolds**pe
    r2 = reynolds**le
    p = (p0 + p1 * r1) / (1.0 + p2 * r1)
    lambda0 = (l0 + l1 * r2) / (1.0 + l2 * r2)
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


#: Schiller–Naumann coefficient and exponent, ``1 + 0.15 Re^0.687``; Newton-regime C_d.
SCHILLER_NAUMANN = (0.15, 0.687)
NEWTON_CD = 0.44


def drag_correction(reynolds):
    """Finite-Re drag over Stokes drag, ``F/(6πηaU) = C_d Re / 24`` [-].

    Schiller–Naumann ``C_d = 24/Re (1 + 0.15 Re^0.687)`` (Schiller & Naumann, Z. Ver. Dtsch.
    Ing. 77, 1933) for Re < ~1000, and the Newton regime ``C_d = 0.44`` above. The two are
    joined as the maximum of the two corrections, ``max(1 + 0.15 Re^0.687, 0.44 Re / 24)``,
    which is continuous; the two curves cross at Re ≈ 990, so this departs from the literal
    piecewise switch at Re = 1000 only for 990 < Re < 1000, by < 0.5 %.
    """
    return np.maximum(1.0 + SCHILLER_NAUMANN[0] * reynolds ** SCHILLER_NAUMANN[1], NEWTON_CD * reynolds / 24.0)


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
# DEM (aggregation simulator) laws — section owned by the physics-engine engineer.
#
# Pair laws are written on scalars derived from the pair geometry (centre distance, dot
# products) and return coefficients or magnitudes, so that the NumPy reference
# (mrinav.dem.forces_ref), the numba kernels (mrinav.dem.kernels, which jit these very
# functions) and a casadi model evaluate one formula. Conventions: for a pair (i, j),
# ``r = r_i − r_j``, ``rhat = r/|r|``; a positive radial magnitude pushes i away from j.
# =======================================================================================

#: μ0/(4π) [T·m/A]; from CODATA 2018 μ0 (mrinav.constants.MU0).
MU0_OVER_4PI = 1.25663706212e-6 / (4.0 * PI)


def dipole_field_coeffs(r, mj_rhat):
    """Field of a point dipole j at distance r (source paper Eq. 11, corrected).

    ``B_ji = μ0/(4π) [3 rhat (m_j·rhat) − m_j] / r³`` returned as the coefficients
    ``(c_rhat, c_mj)`` with ``B = c_rhat·rhat + c_mj·m_j`` [T].

    Parameters
    ----------
    r : float or array
        Centre distance |r_i − r_j| [m], > 0.
    mj_rhat : float or array
        m_j·rhat [A·m²].
    """
    inv_r = 1.0 / r
    inv_r3 = inv_r * inv_r * inv_r
    return 3.0 * MU0_OVER_4PI * mj_rhat * inv_r3, -MU0_OVER_4PI * inv_r3


def dipole_force_coeffs(r, mi_rhat, mj_rhat, mi_mj):
    """Force on point dipole i from point dipole j, ``F_i = ∇(m_i·B_j)``.

    ``F_i = 3μ0/(4π r⁴) [(m_i·rhat) m_j + (m_j·rhat) m_i + (m_i·m_j − 5 (m_i·rhat)(m_j·rhat)) rhat]``
    returned as ``(c_mj, c_mi, c_rhat)`` with ``F_i = c_mj m_j + c_mi m_i + c_rhat rhat`` [N].
    Head-to-tail (both moments along rhat): ``−6μ0m²/(4πr⁴)`` rhat (attraction);
    side by side: ``+3μ0m²/(4πr⁴)`` rhat (repulsion). ``F_j = −F_i``.
    """
    inv_r = 1.0 / r
    inv_r2 = inv_r * inv_r
    c = 3.0 * MU0_OVER_4PI * inv_r2 * inv_r2
    return c * mi_rhat, c * mj_rhat, c * (mi_mj - 5.0 * mi_rhat * mj_rhat)


def dipole_pair_energy(r, mi_rhat, mj_rhat, mi_mj):
    """Interaction energy of two point dipoles ``U = μ0/(4π r³) [m_i·m_j − 3(m_i·rhat)(m_j·rhat)]`` [J]."""
    return MU0_OVER_4PI / (r * r * r) * (mi_mj - 3.0 * mi_rhat * mj_rhat)


def induced_moment_coefficient(susceptibility_factor, radius):
    """Linear induced moment per unit field (source paper Eq. 12) ``m/B = (4π/μ0) K a³`` [A·m²/T].

    Eq. 12 prints ``(4π/μ0) K (d³/8)``; with d = 2a this is ``(4π/μ0) K a³``.
    ``K = (μ_r − 1)/(μ_r + 2)`` [-].
    """
    return susceptibility_factor * radius * radius * radius / MU0_OVER_4PI


def saturation_scale(moment_norm, saturation_moment):
    """Factor that caps a moment's magnitude at ``M_s V_m``: ``min(1, m_sat/|m|)`` [-].

    Linear-then-clamped saturation: the direction is kept, the magnitude is limited.
    A zero moment gives 1 (a tiny floor avoids 0/0).
    """
    return np.minimum(1.0, saturation_moment / np.maximum(moment_norm, 1e-300))


def effective_modulus(e_i, nu_i, e_j, nu_j):
    """Hertz effective modulus ``E* = 1 / ((1−ν_i²)/E_i + (1−ν_j²)/E_j)`` [Pa]."""
    return 1.0 / ((1.0 - nu_i * nu_i) / e_i + (1.0 - nu_j * nu_j) / e_j)


def wall_effective_modulus(e_i, nu_i):
    """Effective modulus of a sphere against a rigid wall, ``E_i/(1−ν_i²)`` [Pa]."""
    return e_i / (1.0 - nu_i * nu_i)


def effective_radius(a_i, a_j):
    """Hertz effective radius ``R* = a_i a_j/(a_i + a_j)`` [m] (a wall: R* = a_i)."""
    return a_i * a_j / (a_i + a_j)


def hertz_stiffness(e_star, r_star):
    """Hertz constant ``k_n = (4/3) E* √R*`` [N/m^1.5] (source paper Eq. 17)."""
    return (4.0 / 3.0) * e_star * np.sqrt(r_star)


def hertz_energy(k_n, overlap):
    """Elastic energy of a Hertz contact ``(2/5) k_n ξ^{5/2}`` [J]; ξ ≤ 0 gives 0."""
    xi = np.maximum(overlap, 0.0)
    return 0.4 * k_n * xi * xi * np.sqrt(xi)


def hertz_contact_stiffness(k_n, overlap):
    """Tangent stiffness of a Hertz contact ``dF/dξ = (3/2) k_n √ξ`` [N/m]."""
    return 1.5 * k_n * np.sqrt(np.maximum(overlap, 0.0))


def contact_damping_coefficient(damping_ratio, mass_eff, stiffness):
    """Viscous contact damping ``b = 2 ζ √(m* k)`` [N·s/m] for damping ratio ζ [-].

    With the Hertz tangent stiffness ``k = (3/2) k_n √ξ`` this is the Tsuji-type damper
    ``b ∝ ξ^{1/4}``, whose restitution coefficient does not depend on the impact speed.
    ``m* = m_i m_j/(m_i + m_j)`` [kg].
    """
    return 2.0 * damping_ratio * np.sqrt(mass_eff * stiffness)


def damping_ratio_from_restitution(restitution):
    """Damping ratio of a linear spring-dashpot with restitution coefficient e (0 < e ≤ 1).

    ``ζ = −ln e / √(π² + ln² e)``. For the Hertz–Tsuji damper this is approximate; the
    measured restitution is reported by the tests.
    """
    le = np.log(restitution)
    return -le / np.sqrt(PI * PI + le * le)


def normal_contact_force(k_n, b_n, overlap, overlap_rate):
    """Normal contact force magnitude (source paper Eq. 17) ``k_n ξ^{3/2} + b_n ξ̇`` [N].

    Positive pushes the spheres apart. Not clipped at zero (the damper may pull during
    separation), as printed. ξ ≤ 0 gives no elastic force.
    """
    xi = np.maximum(overlap, 0.0)
    return k_n * xi * np.sqrt(xi) + b_n * overlap_rate


def tangential_spring_force(k_t, b_t, zeta, slip):
    """Tangential spring-damper on one component (source paper Eq. 18) ``−(k_t ζ + b_t ζ̇)`` [N].

    ``zeta`` is the tangential displacement accumulated since contact began [m], ``slip``
    the tangential relative velocity of the contact points ζ̇ [m/s]. The force on i
    opposes the slip of i relative to j.
    """
    return -(k_t * zeta + b_t * slip)


def coulomb_scale(tangential_norm, friction, normal_force):
    """Factor capping the tangential force at Coulomb's ``μ|F_n|``: ``min(1, μ|F_n|/|F_t|)`` [-]."""
    return np.minimum(1.0, friction * np.abs(normal_force) / np.maximum(tangential_norm, 1e-300))


def vdw_sphere_energy(r, a_i, a_j, hamaker, min_gap):
    """Hamaker sphere–sphere van der Waals energy (source paper Eq. 24, general radii) [J].

    ``V = −(A/6) [2a_ia_j/(r²−(a_i+a_j)²) + 2a_ia_j/(r²−(a_i−a_j)²) + ln((r²−(a_i+a_j)²)/(r²−(a_i−a_j)²))]``
    (Hamaker, Physica 4, 1937); equal radii give the paper's Eq. 24.

    Inside the minimum gap (``r < r_δ = a_i + a_j + δ``, contact) the force is held at its
    value ``F_δ`` at ``r_δ`` (:func:`vdw_sphere_force`), and the energy is its conjugate
    there: ``V(r) = V(r_δ) + F_δ (r_δ − r)``, continued linearly, so ``F = −dV/dr`` at every
    distance and the vdW term conserves energy with the others (docs/physics.md §2). For
    ``r ≥ r_δ`` the added term is exactly zero.
    """
    r_min = a_i + a_j + min_gap
    rr = np.maximum(r, r_min)
    r2 = rr * rr
    s = (a_i + a_j) * (a_i + a_j)
    d = (a_i - a_j) * (a_i - a_j)
    p = 2.0 * a_i * a_j
    v = -(hamaker / 6.0) * (p / (r2 - s) + p / (r2 - d) + np.log((r2 - s) / (r2 - d)))
    # F_δ = −dV/dr at r_δ (the formula of vdw_sphere_force, inlined: the laws call no laws)
    m2 = r_min * r_min
    f_min = (hamaker / 6.0) * 2.0 * r_min * (-p / ((m2 - s) * (m2 - s)) - p / ((m2 - d) * (m2 - d))
                                             + 1.0 / (m2 - s) - 1.0 / (m2 - d))
    return v + f_min * (rr - r)


def vdw_sphere_force(r, a_i, a_j, hamaker, min_gap):
    """Radial van der Waals force magnitude ``−dV/dr`` (source paper Eq. 25) [N].

    Negative = attraction (on i towards j). Evaluated at ``max(r, a_i + a_j + δ)``: held at
    the minimum gap δ in contact, where :func:`vdw_sphere_energy` continues linearly so that
    the two stay conjugate.
    """
    rr = np.maximum(r, a_i + a_j + min_gap)
    r2 = rr * rr
    s = (a_i + a_j) * (a_i + a_j)
    d = (a_i - a_j) * (a_i - a_j)
    p = 2.0 * a_i * a_j
    dvdr = -(hamaker / 6.0) * 2.0 * rr * (-p / ((r2 - s) * (r2 - s)) - p / ((r2 - d) * (r2 - d))
                                          + 1.0 / (r2 - s) - 1.0 / (r2 - d))
    return -dvdr


def rotational_drag(omega, radius, viscosity):
    """Stokes drag torque ``8πηa³ Ω`` [N·m] (source paper Eq. 20 with the radius, not 2a)."""
    return 8.0 * PI * viscosity * radius * radius * radius * omega



# ---------------------------------------------------------------------------------------
# Hydrodynamic interaction between spheres (rigid agglomerates, mrinav.dem.rigid)
# ---------------------------------------------------------------------------------------


def rpy_pair_coeffs(r, a_i, a_j, viscosity):
    """Rotne–Prager–Yamakawa pair mobility of two non-overlapping spheres (r ≥ a_i + a_j).

    ``M_ij = c_I I + c_rr r̂r̂`` [m/(N·s)], the velocity of sphere i per force on sphere j
    (Rotne & Prager, J. Chem. Phys. 50, 4831, 1969; unequal radii: Zuk, Wajnryb, Mizerski &
    Szymczak, J. Fluid Mech. 741, R5, 2014)::

        c_I  = (1 + (a_i² + a_j²)/(3 r²)) / (8πη r)
        c_rr = (1 − (a_i² + a_j²)/r²) / (8πη r)

    Returns ``(c_I, c_rr)``.
    """
    s = (a_i * a_i + a_j * a_j) / (r * r)
    k = 1.0 / (8.0 * PI * viscosity * r)
    return k * (1.0 + s / 3.0), k * (1.0 - s)


def rpy_overlap_coeffs(r, a_i, a_j, viscosity):
    """RPY pair mobility of two overlapping spheres, |a_i − a_j| < r < a_i + a_j.

    Zuk et al. (2014); with ``d = a_i − a_j``::

        c_I  = (16 r³ (a_i + a_j) − (d² + 3 r²)²) / (32 r³) / (6πη a_i a_j)
        c_rr = 3 (d² − r²)² / (32 r³) / (6πη a_i a_j)

    For equal radii ``c_I = (1 − 9r/(32a))/(6πηa)``, ``c_rr = (3r/(32a))/(6πηa)``; both
    forms meet :func:`rpy_pair_coeffs` at contact. Returns ``(c_I, c_rr)``.
    """
    d2 = (a_i - a_j) * (a_i - a_j)
    r3 = r * r * r
    k = 1.0 / (6.0 * PI * viscosity * a_i * a_j)
    t = d2 + 3.0 * r * r
    return k * (16.0 * r3 * (a_i + a_j) - t * t) / (32.0 * r3), k * 3.0 * (d2 - r * r) ** 2 / (32.0 * r3)


def pulsatile_mean_speed(mean_speed, amplitude, frequency, t):
    """Mean speed of a quasi-steady pulsatile flow ``v̄(t) = v̄ (1 + A sin 2πft)`` [m/s]
    (``mean_speed`` v̄ [m/s], ``amplitude`` A [-], ``frequency`` f [Hz], ``t`` [s], scalars)."""
    return mean_speed * (1.0 + amplitude * math.sin(2.0 * math.pi * frequency * t))


def poiseuille_channel_speed(y, mean_speed, width):
    """Plane Poiseuille profile ``u(y) = (3/2) v̄ (1 − (2y/l)²)`` [m/s], walls at y = ±l/2."""
    q = 2.0 * y / width
    return 1.5 * mean_speed * (1.0 - q * q)


def poiseuille_channel_spin(y, mean_speed, width):
    """Fluid rotation ``Ω0_z = ½(∇×u)_z = −½ du/dy = 6 v̄ y / l²`` [rad/s] in the channel."""
    return 6.0 * mean_speed * y / (width * width)


def poiseuille_pipe_speed(y, z, mean_speed, width):
    """Pipe Poiseuille profile ``u(r) = 2 v̄ (1 − (2r/l)²)`` [m/s], r² = y² + z², diameter l."""
    q2 = 4.0 * (y * y + z * z) / (width * width)
    return 2.0 * mean_speed * (1.0 - q2)


def poiseuille_pipe_spin(y, z, mean_speed, width):
    """Fluid rotation ``Ω0 = ½∇×u = (0, −8 v̄ z/l², 8 v̄ y/l²)`` [rad/s] in the pipe; returns (Ω_y, Ω_z)."""
    c = 8.0 * mean_speed / (width * width)
    return -c * z, c * y


def hertz_collision_time(mass_eff, r_star, e_star, impact_speed):
    """Duration of an elastic Hertz collision ``2.868 (m*² / (R* E*² v))^{1/5}`` [s].

    Hertz (1882); the constant is 2·(15/16)^{2/5}·∫₀¹ dx/√(1−x^{5/2}) = 2.8683
    (e.g. Johnson, "Contact Mechanics", 1985, §11.4).
    """
    return 2.8683 * (mass_eff * mass_eff / (r_star * e_star * e_star * impact_speed)) ** 0.2


def rayleigh_time(radius, density, youngs_modulus, poisson_ratio):
    """Rayleigh-wave time ``π a √(ρ/G) / (0.1631ν + 0.8766)`` [s], G = E/(2(1+ν))."""
    shear = youngs_modulus / (2.0 * (1.0 + poisson_ratio))
    return PI * radius * np.sqrt(density / shear) / (0.1631 * poisson_ratio + 0.8766)


# ---------------------------------------------------------------------------------------
# Inertia against the Stokes drag (integrators beyond the overdamped limit)
# ---------------------------------------------------------------------------------------


def momentum_relaxation_time(mass, drag_coefficient):
    """Momentum relaxation time ``τ_m = m/γ`` [s] of a sphere of mass m [kg] under the linear
    drag ``γ`` [N·s/m] (``6πηaλ_f``; rotation: ``I/(8πηa³λ_m)``). The Stokes number of a motion
    of time scale T is ``τ_m/T``."""
    return mass / drag_coefficient


def drag_decay_factor(dt, relaxation_time):
    """``E = exp(−dt/τ_m)`` [-]: the fraction of a velocity left after ``dt`` under linear drag."""
    return np.exp(-dt / relaxation_time)


def drag_exact_velocity(velocity, terminal_velocity, decay):
    """Velocity after a step of ``m v̇ = F + γ(u − v)`` with F and u held constant [m/s].

    ``v(t + dt) = E v(t) + (1 − E) v∞`` with ``v∞ = u + F/γ`` and ``E`` =
    :func:`drag_decay_factor` — the exact solution of the linear-drag ODE, for any dt
    (dt ≫ τ_m gives the overdamped ``v = v∞``, dt ≪ τ_m Newton–Euler's ``v + (F_net/m) dt``).
    """
    return decay * velocity + (1.0 - decay) * terminal_velocity


def drag_exact_displacement(velocity, terminal_velocity, dt, relaxation_time):
    """Exact displacement over ``dt`` of the same ODE [m]:
    ``Δx = v∞ dt + (v − v∞) τ_m (1 − E)`` (the integral of :func:`drag_exact_velocity`)."""
    return (terminal_velocity * dt + (velocity - terminal_velocity) * relaxation_time
            * (1.0 - np.exp(-dt / relaxation_time)))


def inertial_drift_velocity(drift, drift_rate, relaxation_time):
    """First-order inertial correction of the overdamped velocity [m/s]:
    ``v = v₀ − τ_m Dv₀/Dt``.

    ``v₀ = u + F/γ`` is the inertia-free (overdamped) velocity and ``Dv₀/Dt`` its rate of
    change along the sphere's path; the expansion of ``m v̇ = γ(v₀ − v)`` in the Stokes
    number (the equilibrium-Eulerian velocity of Ferry & Balachandar, Int. J. Multiphase
    Flow 27, 2001, with the drift ``v₀`` in place of the fluid velocity) is exact to
    O(St²) and valid where the local Stokes number ``τ_m |∇v₀|`` is small.
    """
    return drift - relaxation_time * drift_rate


# =======================================================================================
# Vessel flow and navigated-body laws — section owned by the navigation engineer
# (mrinav.nav.vessels, mrinav.nav.body, mrinav.envs). Same rules as above: arithmetic and
# np.sqrt/np.log/np.exp/np.maximum/np.minimum only, no value branches.
# =======================================================================================


def poiseuille_conductance_pipe(radius, length, viscosity):
    """Hydraulic conductance of a round tube, ``Q/Δp = π R⁴ / (8 η L)`` [m³/(s·Pa)].

    Hagen–Poiseuille (docs/physics.md §5). radius R [m], length L [m], viscosity η [Pa·s].
    """
    return PI * radius**4 / (8.0 * viscosity * length)


def poiseuille_conductance_channel(half_width, length, viscosity, depth):
    """Conductance of a plane slit of width 2h and depth w, ``Q/Δp = (2h)³ w / (12 η L)``.

    Plane Poiseuille flow [m³/(s·Pa)]; h [m], L [m], η [Pa·s], w [m].
    """
    return 8.0 * half_width**3 * depth / (12.0 * viscosity * length)


#: Odd terms of the rectangular-duct series kept by default (:func:`rectangular_duct_speed`):
#: the truncation error of the speed is below 1e-6 of the mean speed.
RECT_DUCT_TERMS = 200


def rectangular_duct_shape_factor(aspect, terms=RECT_DUCT_TERMS):
    """Flow-rate factor of a rectangular duct, ``Q = (h³ w Δp / 12 η L) · φ`` [-].

    ``φ = 1 − (192/π⁵)(h/w) Σ_{n odd} tanh(nπw/2h)/n⁵`` with ``aspect = w/h``, w the width
    and h the depth (Bruus, *Theoretical Microfluidics*, Oxford 2008, §4.5.2); φ → 1 for a wide
    slit, 0.4217 for a square duct. ``terms`` odd terms are summed.
    """
    acc = 0.0
    for k in range(terms):
        n = 2.0 * k + 1.0
        e = np.exp(-n * PI * aspect)        # tanh(x) = (1 − e^{−2x})/(1 + e^{−2x}), x = nπw/2h
        acc = acc + (1.0 - e) / (1.0 + e) / n**5
    return 1.0 - 192.0 / PI**5 / aspect * acc


def rectangular_duct_speed(y, z, mean_speed, width, depth, terms=RECT_DUCT_TERMS):
    """Axial speed of laminar flow in a rectangular duct [m/s], the series solution.

    Centred coordinates ``−w/2 ≤ y ≤ w/2`` (``width`` w [m]) and ``−h/2 ≤ z ≤ h/2`` (``depth``
    h [m]); ``mean_speed`` v̄ [m/s]. With ``∇²u = −Δp/(ηL)`` and no slip on the four walls,
    ``u = (4h²Δp/π³ηL) Σ_{n odd} n⁻³ [1 − cosh(nπy/h)/cosh(nπw/2h)] sin(nπ(z + h/2)/h)``
    (Bruus 2008, Eq. 4.47), normalised here by the mean speed of the same series
    (:func:`rectangular_duct_shape_factor`). The cosh ratio is evaluated as
    ``e^{a−b}(1 + e^{−2a})/(1 + e^{−2b})`` so that no term overflows.
    """
    ay = np.sqrt(y * y)
    acc = 0.0
    sign = 1.0
    for k in range(terms):
        n = 2.0 * k + 1.0
        a = n * PI * ay / depth
        b = n * PI * width / (2.0 * depth)
        ratio = np.exp(a - b) * (1.0 + np.exp(-2.0 * a)) / (1.0 + np.exp(-2.0 * b))
        # sin(nπ(z + h/2)/h) = (−1)^k cos(nπz/h) for odd n = 2k + 1
        acc = acc + sign * (1.0 - ratio) * np.cos(n * PI * z / depth) / n**3
        sign = -sign
    mean_shape = depth * depth / 12.0 * rectangular_duct_shape_factor(width / depth, terms)
    return mean_speed * (4.0 * depth * depth / PI**3) * acc / mean_shape


def poiseuille_conductance_rectangular(width, depth, length, viscosity, terms=RECT_DUCT_TERMS):
    """Hydraulic conductance of a rectangular duct ``Q/Δp = h³ w φ / (12 η L)`` [m³/(s·Pa)]
    (:func:`rectangular_duct_shape_factor`); width w [m], depth h [m] (any order: the series is
    summed over the smaller side as h), L [m], η [Pa·s]."""
    h = np.minimum(width, depth)
    w = np.maximum(width, depth)
    return h**3 * w * rectangular_duct_shape_factor(w / h, terms) / (12.0 * viscosity * length)


def rectangular_duct_flow_fraction(y_c, width, depth, terms=RECT_DUCT_TERMS):
    """Share of the flow of a rectangular duct on the side ``y > y_c`` of a plane across its
    width [-] (the flow divider of a micro-channel junction).

    ``−w/2 ≤ y_c ≤ w/2`` [m] (``width`` w, ``depth`` h [m], as :func:`rectangular_duct_speed`).
    The series of :func:`rectangular_duct_speed` integrated over ``y_c ≤ y ≤ w/2`` and the
    depth: ``Σ n⁻⁴ [(w/2 − y_c) − (sinh(k w/2) − sinh(k y_c)) / (k cosh(k w/2))]``, ``k = nπ/h``,
    over the same sum at ``y_c = −w/2`` (n odd). The hyperbolic ratios are written with
    non-positive exponents so that no term overflows.
    """
    num = 0.0
    den = 0.0
    for k in range(terms):
        n = 2.0 * k + 1.0
        kk = n * PI / depth
        e = np.exp(-kk * width)
        tanh_half = (1.0 - e) / (1.0 + e)                                        # tanh(k w/2)
        sinh_ratio = (np.exp(kk * y_c - 0.5 * kk * width) - np.exp(-kk * y_c - 0.5 * kk * width)) / (1.0 + e)
        num = num + ((0.5 * width - y_c) - (tanh_half - sinh_ratio) / kk) / n**4
        den = den + (width - 2.0 * tanh_half / kk) / n**4
    return num / den


# ---------------------------------------------------------------------------------------
# A divergence-free flow through a planar junction (stream-function blend)
# ---------------------------------------------------------------------------------------


def smoothstep5(u):
    """Quintic smoothstep ``S(u) = 10u³ − 15u⁴ + 6u⁵`` on [0, 1], 0 below and 1 above (C²)."""
    v = np.minimum(np.maximum(u, 0.0), 1.0)
    return v * v * v * (v * (6.0 * v - 15.0) + 10.0)


def smoothstep5_slope(u):
    """``dS/du = 30 u² (1 − u)²`` on [0, 1], 0 outside (:func:`smoothstep5`)."""
    v = np.minimum(np.maximum(u, 0.0), 1.0)
    return 30.0 * v * v * (1.0 - v) * (1.0 - v)


def flux_fraction_channel(eta):
    """Share of a plane Poiseuille flow between the wall ``η = −1`` and ``η`` [-],
    ``(2 + 3η − η³)/4`` (0 below, 1 above the lumen; ``η = y/h`` with h the half-width)."""
    e = np.minimum(np.maximum(eta, -1.0), 1.0)
    return (2.0 + 3.0 * e - e * e * e) / 4.0


def flux_fraction_channel_slope(eta):
    """``d/dη`` of :func:`flux_fraction_channel`, ``(3/4)(1 − η²)`` (0 outside the lumen)."""
    e = np.minimum(np.maximum(eta, -1.0), 1.0)
    return 0.75 * (1.0 - e * e)


def _chord_half(e):
    """``w = √(1 − e²)`` for ``|e| ≤ 1`` [-] (0 at ``|e| = 1``), with finite derivatives on
    casadi symbols at ``|e| = 1`` (where ``√`` has none, and a clamped ``e`` gives ∞ × 0):
    the root of ``1 − e² + [w² ≤ 0]`` times ``[w² > 0]``, the same numbers as
    ``√(max(1 − e², 0))``."""
    m = np.maximum(1.0 - e * e, 0.0)
    inside = m > 0.0
    return np.sqrt(m + (m <= 0.0)) * inside


def _arcsin_clamped(e):
    """``arcsin e`` for ``|e| ≤ 1`` [rad], with finite derivatives on casadi symbols at
    ``|e| = 1`` (±π/2 there, as ``arcsin``; see :func:`_chord_half`)."""
    inside = 1.0 - e * e > 0.0
    return np.arcsin(e * inside) + (1.0 - inside) * (PI / 2.0) * e


def flux_fraction_pipe(eta):
    """Share of a pipe's Poiseuille flow on the side ``y < ηR`` of a plane through the axis [-]:
    ``(3π/16 + η w³/4 + (3/8)(η w + arcsin η)) / (3π/8)``, ``w = √(1 − η²)`` (the profile
    integrated over the chord; 0 below, 1 above the lumen)."""
    e = np.minimum(np.maximum(eta, -1.0), 1.0)
    w = _chord_half(e)
    return (3.0 * PI / 16.0 + e * w * w * w / 4.0 + 0.375 * (e * w + _arcsin_clamped(e))) / (3.0 * PI / 8.0)


def flux_fraction_pipe_slope(eta):
    """``d/dη`` of :func:`flux_fraction_pipe`, ``(1 − η²)^{3/2} / (3π/8)`` (0 outside)."""
    e = np.minimum(np.maximum(eta, -1.0), 1.0)
    w = _chord_half(e)
    return w * w * w / (3.0 * PI / 8.0)


def midplane_depth_pipe(eta, radius):
    """Effective depth ``h = (4/3) R √(1 − η²)`` [m] of a pipe's mid-plane: the profile
    ``2v̄(1 − η² − ζ²)`` integrated across the chord is ``h`` × its mid-plane value."""
    e = np.minimum(np.maximum(eta, -1.0), 1.0)
    return (4.0 / 3.0) * radius * _chord_half(e)


def segment_stream_2d(x, y, dir_x, dir_y, radius, flux, base, pipe):
    """Stream function of one segment's Poiseuille flow in the plane, from a point on its axis.

    ``(x, y)`` [m] the point relative to a point of the axis, ``(dir_x, dir_y)`` the unit axis,
    ``radius`` R [m], ``flux`` q (pipe: the flow Q [m³/s]; channel: Q per unit depth [m²/s]),
    ``base`` [q's unit] the stream function on the right-hand wall (seen along the flow),
    ``pipe`` 1.0 (the pipe's mid-plane) or 0.0 (a plane channel). With ``η = (x, y)·m/R``,
    ``m = (−dir_y, dir_x)``, the stream function is ``ψ = base + q F(η)`` (``F`` the flux
    share up to ``η``) and the effective depth ``h`` (pipe: :func:`midplane_depth_pipe`;
    channel: 1), so that ``h u = ∇ψ × e_z = (∂ψ/∂y, −∂ψ/∂x)`` is the Poiseuille profile.
    Returns ``(ψ, ∂ψ/∂x, ∂ψ/∂y, h)``.
    """
    mx, my = -dir_y, dir_x
    eta = (x * mx + y * my) / radius
    f = pipe * flux_fraction_pipe(eta) + (1.0 - pipe) * flux_fraction_channel(eta)
    fs = pipe * flux_fraction_pipe_slope(eta) + (1.0 - pipe) * flux_fraction_channel_slope(eta)
    g = flux * fs / radius
    return base + flux * f, g * mx, g * my, pipe * midplane_depth_pipe(eta, radius) + (1.0 - pipe)


def _child_membership_2d(x, y, dir_x, dir_y, radius, edge):
    """Smooth membership of a point (relative to the junction node) in a child's lumen: 1
    inside it from its start on, 0 beyond ``(1 + edge) R`` from its axis or ``edge R``
    behind its start. Returns ``(μ, ∂μ/∂x, ∂μ/∂y)``."""
    s = x * dir_x + y * dir_y
    eta = (-x * dir_y + y * dir_x) / radius
    k = (1.0 + edge) * (1.0 + edge) - 1.0
    qr = (eta * eta - 1.0) / k
    mr = 1.0 - smoothstep5(qr)
    gr = -smoothstep5_slope(qr) * 2.0 * eta / (k * radius)
    qa = (s + edge * radius) / (edge * radius)
    ma = smoothstep5(qa)
    ga = smoothstep5_slope(qa) / (edge * radius)
    return (mr * ma, gr * (-dir_y) * ma + mr * ga * dir_x, gr * dir_x * ma + mr * ga * dir_y)


def junction_stream_2d(x, y, dpx, dpy, rp, qp, bp, dlx, dly, rl, ql, bl, drx, dry, rr, qr, br,
                       nx, ny, offset, band, blend, edge, pipe):
    """Stream function of the flow through a planar junction: a divergence-free blend of the
    parent's and the children's Poiseuille flows (2-D channel, or a pipe's mid-plane).

    ``(x, y)`` [m] the point relative to the junction node ``J`` (the parent's end, the
    children's start). Parent: unit axis ``(dpx, dpy)``, radius ``rp`` [m], flux ``qp`` and
    base ``bp`` (:func:`segment_stream_2d`); the left child (on the side ``m_p = (−dpy, dpx)``
    of the divider) ``dl*, rl, ql, bl = bp + qr``; the right child ``dr*, rr, qr, br = bp``,
    ``ql + qr = qp``. ``(nx, ny)`` the divider normal toward the left child and ``offset`` [m]
    the dividing streamline's distance from the parent axis along it; ``band`` [m] the half
    width of the divider transition (within the lumen), ``blend`` ℓ [m] the half length of
    the parent's blend, ``edge`` [-] the children's membership margin, ``pipe`` 1.0 or 0.0.

    ``ψ = (1 − σ) ψ_p + σ (χ ψ_l + (1 − χ) ψ_r)`` with ``σ = 1 − (1 − S((s_p + ℓ)/2ℓ)) μ_p``
    (``μ_p`` 1 inside the parent's lumen, 0 beyond ``(1 + edge) R_p`` from its axis),
    ``χ = D + μ_l(1 − μ_r)(1 − D) − μ_r(1 − μ_l) D`` (``μ`` the children's smooth lumen
    memberships, ``D`` a smoothstep across the divider); the depth ``h`` blended alike. Any
    such blend of stream functions gives ``h u = ∇ψ × e_z`` with ``∇·(h u) = 0`` exactly;
    ``ψ`` is C¹, so ``u`` is continuous; away from the junction it is each segment's
    Poiseuille flow, and the flux between two walls is the difference of their ψ: ``ql``
    through the left child, ``qr`` through the right one.

    Returns ``(ψ, ∂ψ/∂x, ∂ψ/∂y, h, w_p, w_l, w_r)`` (``w`` the segment weights
    ``1 − σ``, ``σχ``, ``σ(1 − χ)`` for the segment scalars).
    """
    psp, gpx, gpy, hp = segment_stream_2d(x, y, dpx, dpy, rp, qp, bp, pipe)
    psl, glx, gly, hl = segment_stream_2d(x, y, dlx, dly, rl, ql, bl, pipe)
    psr, grx, gry, hr = segment_stream_2d(x, y, drx, dry, rr, qr, br, pipe)
    # parent weight: axial smoothstep over the blend, and 0 outside the parent's lumen
    sp = x * dpx + y * dpy
    ua = (sp + blend) / (2.0 * blend)
    sa, ga = smoothstep5(ua), smoothstep5_slope(ua) / (2.0 * blend)
    eta = (-x * dpy + y * dpx) / rp
    k = (1.0 + edge) * (1.0 + edge) - 1.0
    qo = (eta * eta - 1.0) / k
    mo = 1.0 - smoothstep5(qo)
    go = -smoothstep5_slope(qo) * 2.0 * eta / (k * rp)
    sig = 1.0 - (1.0 - sa) * mo
    sgx = ga * dpx * mo - (1.0 - sa) * go * (-dpy)
    sgy = ga * dpy * mo - (1.0 - sa) * go * dpx
    # children: memberships and the divider side
    ml, mlx, mly = _child_membership_2d(x, y, dlx, dly, rl, edge)
    mr, mrx, mry = _child_membership_2d(x, y, drx, dry, rr, edge)
    ud = (x * nx + y * ny - offset) / (2.0 * band) + 0.5
    dd, gd = smoothstep5(ud), smoothstep5_slope(ud) / (2.0 * band)
    chi = dd + ml * (1.0 - mr) * (1.0 - dd) - mr * (1.0 - ml) * dd
    c_d = 1.0 - ml * (1.0 - mr) - mr * (1.0 - ml)
    c_l = (1.0 - mr) * (1.0 - dd) + mr * dd
    c_r = -ml * (1.0 - dd) - (1.0 - ml) * dd
    cgx = c_d * gd * nx + c_l * mlx + c_r * mrx
    cgy = c_d * gd * ny + c_l * mly + c_r * mry
    psc = chi * psl + (1.0 - chi) * psr
    gcx = chi * glx + (1.0 - chi) * grx + cgx * (psl - psr)
    gcy = chi * gly + (1.0 - chi) * gry + cgy * (psl - psr)
    hc = chi * hl + (1.0 - chi) * hr
    psi = (1.0 - sig) * psp + sig * psc
    gx = (1.0 - sig) * gpx + sig * gcx + sgx * (psc - psp)
    gy = (1.0 - sig) * gpy + sig * gcy + sgy * (psc - psp)
    h = (1.0 - sig) * hp + sig * hc
    return psi, gx, gy, h, 1.0 - sig, sig * chi, sig * (1.0 - chi)


def faxen_correction_pipe(mean_speed, radius_ratio):
    """Faxén correction ``(a²/6)∇²u`` of a sphere's speed in tube Poiseuille flow [m/s].

    ``∇²u = −8v̄/R²`` for ``u = 2v̄(1 − (r/R)²)`` (:func:`poiseuille_pipe_speed`), so the
    correction is ``−(4/3) v̄ (a/R)²``, ``radius_ratio = a/R`` (Faxén 1922). A free sphere
    moves at ``u(r) + correction``; wall hindrance of confined motion is separate
    (:func:`wall_factor_kdf`).
    """
    return -(4.0 / 3.0) * mean_speed * radius_ratio * radius_ratio


def faxen_correction_channel(mean_speed, radius_ratio):
    """Faxén correction in plane Poiseuille flow, ``−(1/2) v̄ (a/h)²`` [m/s].

    ``∇²u = −3v̄/h²`` for ``u = 1.5v̄(1 − (y/h)²)`` (:func:`poiseuille_channel_speed`),
    ``radius_ratio = a/h`` with h the half-width.
    """
    return -0.5 * mean_speed * radius_ratio * radius_ratio


def womersley_number(radius, angular_frequency, fluid_density, viscosity):
    """Womersley number ``α = R √(ωρ/η)`` [-]; flow is quasi-steady for α ≲ 1 (docs/physics.md §5)."""
    return radius * np.sqrt(angular_frequency * fluid_density / viscosity)


def wall_shear_rate_pipe(mean_speed, diameter):
    """Wall shear rate of tube Poiseuille flow ``8 v̄ / D`` [1/s] (docs/physics.md §5)."""
    return 8.0 * mean_speed / diameter


def buoyant_weight(volume, density, fluid_density, g):
    """Gravity minus buoyancy on a body, ``V (ρ − ρ_f) g`` [N] (source paper Eq. 23).

    ``g`` may be a scalar or a gravity vector component [m/s²]. For a sphere of radius a,
    ``volume = (4/3)π a³``. The one formula for gravity in mrinav (DEM and navigated body).
    """
    return volume * (density - fluid_density) * g


# =======================================================================================
# Aggregation laws — section owned by the aggregation study (mrinav.aggregation,
# experiments/aggregation_size.py, experiments/aggregation_breakup.py, docs/aggregation.md).
# Linear flows of the break-up and size studies, the Mason number and aggregation
# parameter as defined there, and the laws measured with the simulator (each with its
# measurement as documented source). Same rules as above: arithmetic and np functions only.
# =======================================================================================


def simple_shear_speed(y, shear_rate):
    """x-velocity of unbounded simple shear ``u = (γ̇ y, 0, 0)`` [m/s] (flow kind ``shear``)."""
    return shear_rate * y


def simple_shear_spin(shear_rate):
    """Fluid rotation Ω0 = ½∇×u of simple shear, its z component ``−γ̇/2`` [rad/s]."""
    return -0.5 * shear_rate


def planar_extension_velocity(x, y, strain_rate):
    """``(u_x, u_y) = (ε̇ x, −ε̇ y)`` [m/s] of planar extension (flow kind ``extension``;
    u_z = 0, no rotation). The stretching axis is x, the compression axis y."""
    return strain_rate * x, -strain_rate * y


def dipole_contact_force(moment, radius):
    """Head-to-tail force of two touching equal dipoles ``F_dd = 6 μ0 m² / (4π (2a)⁴)`` [N]."""
    d = 2.0 * radius
    return 6.0 * MU0_OVER_4PI * moment * moment / (d * d * d * d)


def magnetic_time(viscosity, radius, moment):
    """``t_mag = 6πηa² / F_dd`` [s]: the time F_dd takes to drag a sphere by one radius."""
    return 6.0 * PI * viscosity * radius * radius / dipole_contact_force(moment, radius)


def mason_number(viscosity, rate, radius, moment):
    """Mason number ``Mn = 6πηa² γ̇ / F_dd = γ̇ t_mag`` [-] (docs/aggregation.md §1).

    Viscous force on a sphere at one radius from the centre of a pair, ``6πηa·γ̇a``, over
    the head-to-tail dipole force at contact. ``rate`` is γ̇ (shear) or ε̇ (extension).
    For saturated spheres (m = M V) it is ``36 η γ̇ / (μ0 M²)``
    (:func:`mason_number_magnetization`), independent of the radius; the convention
    ``Mn₈ = 8 η γ̇ / (μ0 M²)`` is 2/9 of it, and with linear moments ``m = 4π a³ β H``
    (β the Clausius–Mossotti factor, M = 3βH) it is ``4 η γ̇ / (μ0 β² H²)``.
    """
    return rate * magnetic_time(viscosity, radius, moment)


def mason_number_magnetization(viscosity, rate, magnetization):
    """``Mn = 36 η γ̇ / (μ0 M²)`` [-], M the sphere's magnetisation m/V [A/m] (equal to
    :func:`mason_number` for m = M·(4/3)πa³)."""
    return 36.0 * viscosity * rate / (4.0 * PI * MU0_OVER_4PI * magnetization * magnetization)


def magnetic_coupling(moment, radius, thermal_energy):
    """Magnetic coupling parameter ``Γ = μ0 m² / (2π d³ k_B T)``, d = 2a [-]: the depth of the
    head-to-tail pair energy over k_B T (Andreu, Camacho & Faraudo, Soft Matter 7, 2336,
    2011). Twice the plan's dipolar coupling λ = μ0 m²/(4π d³ k_B T)."""
    d = 2.0 * radius
    return 2.0 * MU0_OVER_4PI * moment * moment / (d * d * d * thermal_energy)


def aggregation_parameter(volume_fraction, coupling):
    """Aggregation parameter ``N* = √(φ0 e^(Γ−1))`` [-] (Andreu et al. 2011): chains form
    at equilibrium for N* > 1, free spheres dominate for N* < 1."""
    return np.sqrt(volume_fraction * np.exp(coupling - 1.0))


def isodesmic_mean_size(n_star):
    """Number-average aggregate size ``⟨N⟩ = (1 + √(1 + 4 N*²)) / 2`` [-] of linear
    aggregates at equilibrium with association constant e^(Γ−1) (mass action; the
    self-assembly theory behind N*, Andreu et al. 2011)."""
    return 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * n_star * n_star))


# ---------------------------------------------------------------------------------------
# Break-up laws measured with the simulator.
# Source: experiments/aggregation_breakup.py → experiments/aggregation_breakup.json
# (docs/aggregation.md §3). Overdamped free-draining DEM (Stokes drag per sphere, no
# hydrodynamic interaction), saturated moments along the field, frictionless softened
# Hertz contacts; critical Mason number (mason_number) of a structure of n spheres, by
# bisection between a held and a broken run 4.4 % apart. Fits log Mn_c = log A + b log n.
# ---------------------------------------------------------------------------------------

#: ζ(3): the attraction across a bond of a long straight saturated chain, in F_dd.
ZETA3 = 1.2020569031595942

#: Chains in planar extension, field along the stretching axis, no vdW (Λ = 0): fit over
#: n = 4–64, b = −1.984 ± 0.012 (95 %). The DEM threshold lies within [1.00, 1.044] of the
#: free-draining rigid-chain model at every n = 2–64 (mrinav.aggregation).
CHAIN_BREAKUP_EXTENSION = (4.64, -1.984)
#: Chains in simple shear, field along the velocity-gradient axis, Λ = 0: fit over n = 4–32,
#: b = −1.973 ± 0.020 (95 %); 0.76–0.86 of the rigid-chain model for n ≥ 4 (the
#: frictionless chain bends).
CHAIN_BREAKUP_SHEAR = (3.42, -1.973)
#: The same with the van der Waals cohesion of composite_50 beads of a = 100 nm
#: (Λ = F_vdw(0.4 nm)/F_dd = 4.5): fit over n = 4–32, b = −2.000 ± 0.016 (95 %).
CHAIN_BREAKUP_SHEAR_VDW = (37.6, -2.000)
#: 2-D hexagonal patches (7, 19, 37, 61 spheres, rows along the field), Λ = 4.5:
#: extension b = −0.99 ± 0.17, shear b = −0.98 ± 0.02 (95 %). 3-D fcc clusters of 13 and 55
#: spheres (Λ = 4.5): extension 0.59 and 0.22, shear 5.8 and 2.0; without vdW they fall
#: apart in the field alone (side-by-side dipoles repel).
COMPACT_BREAKUP_2D_EXTENSION_VDW = (14.1, -0.987)
COMPACT_BREAKUP_2D_SHEAR_VDW = (27.3, -0.976)


def breakup_mason(n, coeffs):
    """Critical Mason number ``A n^b`` of a structure of n spheres, ``coeffs = (A, b)``
    (one of the measured tuples above) [-]."""
    return coeffs[0] * n ** coeffs[1]


def chain_breakup_mason_extension(n, vdw_ratio=0.0):
    """Critical Mason number (strain rate ε̇) of a straight chain of n spheres in planar
    extension along it, ``A (1 + Λ/ζ(3)) n^b`` with (A, b) = CHAIN_BREAKUP_EXTENSION and
    Λ = F_vdw/F_dd: the cohesion of a bond is ζ(3) F_dd + F_vdw. Measured for Λ = 0
    (n = 2–64) and checked at Λ = 4.5 (n = 2–32: within 2.5 % of the measured values)."""
    return CHAIN_BREAKUP_EXTENSION[0] * (1.0 + vdw_ratio / ZETA3) * n ** CHAIN_BREAKUP_EXTENSION[1]


def chain_breakup_mason_shear(n, coeffs=CHAIN_BREAKUP_SHEAR):
    """Critical Mason number of a straight chain of n spheres in simple shear, field along
    the velocity gradient (CHAIN_BREAKUP_SHEAR: Λ = 0; CHAIN_BREAKUP_SHEAR_VDW: Λ = 4.5).
    With the field along the flow a chain does not break (held at Mn = 3, n = 8)."""
    return coeffs[0] * n ** coeffs[1]


def largest_stable_size(mason, coeffs, cohesion_factor=1.0):
    """Largest n that holds at Mason number ``mason``: the inverse ``(Mn/(f A))^(1/b)`` of
    :func:`breakup_mason` (``cohesion_factor`` f = 1 + Λ/ζ(3) for chains in extension)."""
    return (mason / (cohesion_factor * coeffs[0])) ** (1.0 / coeffs[1])


# ---------------------------------------------------------------------------------------
# Size laws measured with the simulator.
# Source: experiments/aggregation_size.py → experiments/aggregation_size.json
# (docs/aggregation.md §2). 2-D, 200 random spheres, saturated moments, frictionless
# softened contacts, no vdW (Λ = 0), no Brownian motion (Γ ≈ 6e3 for the beads).
# ---------------------------------------------------------------------------------------

#: Shear-limited number-average cluster size (free spheres included) in simple shear with
#: the field along the velocity gradient, plateau over strains 8–20: ⟨N⟩ = A Mn^b φ^c,
#: fitted on Mn = 0.03–1, φ = 0.1 and 0.2 (19 shear-limited points, 2 seeds each):
#: b = −0.507 [−0.536, −0.476], c = 0.18 [0.11, 0.25] (95 %, bootstrap). Per φ: b = −0.48
#: [−0.52, −0.45] (φ = 0.1), −0.53 [−0.56, −0.49] (φ = 0.2).
SHEAR_SIZE = (1.90, -0.507, 0.184)
#: The exponent b of SHEAR_SIZE (the published chain-length law has −1/2).
SHEAR_SIZE_EXPONENT = SHEAR_SIZE[1]
#: Growth without flow (kinetic regime): ⟨N⟩ − 1 = A (t/t_mag · φ^β)^z, fitted on
#: t = 1–300 t_mag, φ = 0.05–0.2 (2 seeds each): z = 0.668 (per-φ fits 0.61–0.71),
#: β = 2.02 [1.90, 2.14] (95 %, bootstrap over correlated frames: optimistic).
KINETIC_SIZE = (2.09, 0.668, 2.02)


def shear_limited_size(mason, area_fraction=0.1):
    """Steady number-average cluster size ⟨N⟩ = A Mn^b φ^c in simple shear, field along
    the velocity gradient (SHEAR_SIZE; measured for Mn = 0.03–1, φ = 0.1–0.2). With the
    field along the flow the shear does not limit the size (chains do not break)."""
    return SHEAR_SIZE[0] * mason ** SHEAR_SIZE[1] * area_fraction ** SHEAR_SIZE[2]


def kinetic_size(t_over_tmag, area_fraction):
    """Number-average cluster size after ``t_over_tmag`` magnetic times without flow,
    ⟨N⟩ = 1 + A (t φ^β)^z (KINETIC_SIZE; measured for t = 1–300 t_mag, φ = 0.05–0.2)."""
    a, z, beta = KINETIC_SIZE
    return 1.0 + a * (t_over_tmag * area_fraction ** beta) ** z


# ---------------------------------------------------------------------------------------
# Size regulation: inverses of the size laws and the moment below saturation, used by the
# model-based size controller (mrinav.controllers.aggregation, docs/aggregation.md
# "Size regulation"). Derived from kinetic_size and induced_moment_coefficient above; no
# new measurement.
# ---------------------------------------------------------------------------------------


def kinetic_time(size, area_fraction):
    """Time [t_mag] after which the kinetic law reaches the number-average size ``size``
    (> 1) without flow: the inverse of :func:`kinetic_size`,
    ``t/t_mag = ((⟨N⟩ − 1)/A)^(1/z) / φ^β`` (KINETIC_SIZE)."""
    a, z, beta = KINETIC_SIZE
    return ((size - 1.0) / a) ** (1.0 / z) / area_fraction ** beta


def capped_linear_moment(field, coefficient, saturation_moment):
    """Moment magnitude [A·m²] of a sphere in a field ``field`` [T] with the linear law
    ``m = c B`` (``c`` = :func:`induced_moment_coefficient` [A·m²/T]) capped at the
    saturation moment ``M_s V_m`` (the DEM's ``linear`` magnetisation)."""
    m = coefficient * field
    return m * saturation_scale(m, saturation_moment)


# =======================================================================================
# Merge and break of navigated bodies — section owned by the navigation model's
# aggregation (mrinav.nav.swarm, experiments/swarm_validation.py, docs/aggregation.md §8).
# What the navigation takes from the measured laws above when bodies merge and break
# while they are steered. Same rules: arithmetic and np functions only (no branches).
# ---------------------------------------------------------------------------------------


def poiseuille_pipe_shear_rate(radial_fraction, mean_speed, diameter):
    """Local shear rate |du/dr| of tube Poiseuille flow at ``r = ξ R`` [1/s]:
    ``(8 v̄ / D) ξ`` — the wall shear rate (:func:`wall_shear_rate_pipe`) times ξ (the
    profile ``u = 2 v̄ (1 − ξ²)`` has ``du/dr = −4 v̄ ξ / R``)."""
    return wall_shear_rate_pipe(mean_speed, diameter) * radial_fraction


def impact_strain_rate(normal_speed, half_length):
    """Strain rate of a body stopped by a wall, ``v_n / ℓ`` [1/s]: its approach speed
    ``v_n`` [m/s] brought to zero across its half-length ``ℓ`` [m] along the impact.
    An assumption of the navigation model (no measured impact law), used with the
    extensional break-up law (:func:`chain_breakup_mason_extension`): the wall loads the
    body as an extensional flow of that rate would."""
    return normal_speed / half_length


#: The pieces a chain breaks into: at its middle bond (measured: n = 8 → 4 + 4 in
#: extension, n = 96 → 48 + 48 in shear; docs/aggregation.md §3), i.e. ⌊n/2⌋ and ⌈n/2⌉.
CHAIN_BREAK_FRACTION = 0.5


def chain_break_pieces(n):
    """Sizes ``(⌊n/2⌋, n − ⌊n/2⌋)`` of the two pieces of a chain of ``n`` units that breaks
    (:data:`CHAIN_BREAK_FRACTION`: the middle bond; integer arithmetic)."""
    first = n // 2
    return first, n - first


# =======================================================================================
# Magnetic field sources next to the scanner and a sphere at a plane wall — section owned
# by the gradient sources (mrinav.nav.sources) and the bead-on-a-wall plant
# (mrinav.nav.bead_wall); docs/physics.md §7 and §8. Same rules as above: arithmetic and
# np.sqrt/np.log/np.exp/np.abs/np.maximum/np.minimum only, no branch on a value, loops of
# a fixed count.
# =======================================================================================

#: Iterations of Bulirsch's algorithm in :func:`cel`: it converges quadratically (as the
#: arithmetic–geometric mean), to round-off within 6–10 iterations for ``k_c`` down to 1e-16;
#: the extra iterations leave the result unchanged (tested against quadrature).
CEL_ITERATIONS = 12


def cel(kc, p, c, s, iterations=CEL_ITERATIONS):
    """Bulirsch's generalised complete elliptic integral ``C(k_c, p, c, s)`` [-].

    ``C = ∫₀^{π/2} (c cos²φ + s sin²φ) / ((cos²φ + p sin²φ) √(cos²φ + k_c² sin²φ)) dφ``
    (Bulirsch, Numer. Math. 13, 1969), evaluated by his AGM-type iteration for ``p > 0`` as
    given by Derby & Olbert ("Cylindrical magnets and ideal solenoids", Am. J. Phys. 78, 229,
    2010), with a fixed number of iterations so that it evaluates on arrays, in numba and on
    casadi symbols. ``K(k) = C(k_c, 1, 1, 1)``, ``E(k) = C(k_c, 1, 1, k_c²)`` and
    ``(K − E)/k² = C(k_c, 1, 0, 1)`` with ``k_c = √(1 − k²)``. Requires ``k_c ≠ 0``, ``p > 0``.
    """
    k = np.abs(kc)
    pp = np.sqrt(p)
    ss = s / pp
    em = 1.0
    f = c
    cc = c + ss / pp
    g = k / pp
    ss = 2.0 * (ss + f * g)
    pp = g + pp
    em = k + em
    kk = k
    for _ in range(iterations):
        k = 2.0 * np.sqrt(kk)
        kk = k * em
        f = cc
        cc = cc + ss / pp
        g = kk / pp
        ss = 2.0 * (ss + f * g)
        pp = g + pp
        em = k + em
    return 0.5 * PI * (ss + cc * em) / (em * (em + pp))


def current_loop_field(rho, z, radius, current):
    """Field ``(B_ρ, B_z)`` [T] of a circular loop of ``radius`` R [m] carrying ``current`` I
    [A] (``N`` turns: pass ``N I``), at cylindrical coordinates ``ρ`` [m] (≥ 0) and ``z`` [m]
    from its centre along its axis (the Biot–Savart law; e.g. Jackson, *Classical
    Electrodynamics*, 3rd ed., §5.5), with ``Q² = (R + ρ)² + z²``, ``q² = (R − ρ)² + z²``,
    ``k² = 4Rρ/Q²``::

        B_z = μ0 I/(2π Q) [K + (R² − ρ² − z²)/q² E]
        B_ρ = μ0 I z/(π Q) · R [E/q² − 2 D/Q²],   D = (K − E)/k²

    The second line is the usual ``μ0 I z/(2π ρ Q) [−K + (R² + ρ² + z²)/q² E]`` with the
    ``1/ρ`` divided out analytically, so it is regular on the axis (``B_ρ = 0`` there).
    Singular on the wire (``ρ = R, z = 0``). Positive ``I`` circulates counter-clockwise
    about +z (field +z at the centre, ``μ0 I/(2R)``).
    """
    qp2 = (radius + rho) * (radius + rho) + z * z
    qm2 = (radius - rho) * (radius - rho) + z * z
    kc = np.sqrt(qm2 / qp2)
    kk = cel(kc, 1.0, 1.0, 1.0)
    ee = cel(kc, 1.0, 1.0, kc * kc)
    dd = cel(kc, 1.0, 0.0, 1.0)
    q = np.sqrt(qp2)
    c = 2.0 * MU0_OVER_4PI * current          # μ0 I / (2π)
    b_z = c / q * (kk + (radius * radius - rho * rho - z * z) / qm2 * ee)
    b_rho = 2.0 * c * z / q * radius * (ee / qm2 - 2.0 * dd / qp2)
    return b_rho, b_z


def current_loop_axial_field(z, radius, current):
    """On-axis field of a current loop ``B_z = μ0 I R² / (2 (R² + z²)^{3/2})`` [T]."""
    r2 = radius * radius + z * z
    return 2.0 * PI * MU0_OVER_4PI * current * radius * radius / (r2 * np.sqrt(r2))


#: Half-separation over radius of a Maxwell (anti-Helmholtz) pair: √3/2, the spacing at
#: which the third axial derivative of the gradient vanishes (Maxwell, *A Treatise on
#: Electricity and Magnetism*, 1873, §715).
MAXWELL_HALF_SPACING = 0.8660254037844386


def maxwell_pair_field(rho, z, radius, half_separation, ampere_turns):
    """Field ``(B_ρ, B_z)`` [T] of two coaxial loops of ``radius`` R [m] at ``z = ±h``
    (``half_separation`` h [m]) carrying opposite currents, ``+N I`` at ``+h`` and ``−N I``
    at ``−h`` (``ampere_turns`` N I [A]): zero field at the centre, a gradient
    ``∂B_z/∂z > 0`` there (:func:`maxwell_pair_centre_gradient`). Exact (elliptic
    integrals, :func:`current_loop_field`)."""
    br_p, bz_p = current_loop_field(rho, z - half_separation, radius, ampere_turns)
    br_m, bz_m = current_loop_field(rho, z + half_separation, radius, ampere_turns)
    return br_p - br_m, bz_p - bz_m


def maxwell_pair_centre_gradient(radius, half_separation, ampere_turns):
    """Axial gradient at the centre of a Maxwell pair ``∂B_z/∂z = 3 μ0 N I R² h / (R² + h²)^{5/2}``
    [T/m] (the derivative of :func:`current_loop_axial_field` at ``z = ∓h``, twice); at
    ``h = (√3/2) R`` it is ``(48√3/49√7) μ0 N I / R² = 0.6413 μ0 N I / R²``. Near the centre
    the field is linear, ``B ≈ G (−x/2, −y/2, z)``."""
    r2 = radius * radius + half_separation * half_separation
    return (3.0 * 4.0 * PI * MU0_OVER_4PI * ampere_turns * radius * radius * half_separation
            / (r2 * r2 * np.sqrt(r2)))


def cylinder_magnet_field(rho, z, radius, half_length, magnetization):
    """Field ``(B_ρ, B_z)`` [T] of a cylinder of ``radius`` a [m] and length ``2b``
    (``half_length`` b [m]) uniformly magnetised along its axis (``magnetization`` M [A/m];
    remanence ``B_r = μ0 M``), at ``ρ ≥ 0``, ``z`` [m] from its centre — the field of an ideal
    solenoid of surface current M (Derby & Olbert, Am. J. Phys. 78, 229, 2010, Eqs. 3–4;
    Caciagli, Baars, Philipse & Kuipers, J. Magn. Magn. Mater. 456, 423, 2018), with
    ``z± = z ± b``, ``α± = a/√(z±² + (ρ + a)²)``, ``β± = z± α±/a``, ``γ = (a − ρ)/(a + ρ)``,
    ``k± = √((z±² + (a − ρ)²)/(z±² + (a + ρ)²))`` and :func:`cel`::

        B_ρ = (μ0 M/π) [α₊ C(k₊, 1, 1, −1) − α₋ C(k₋, 1, 1, −1)]
        B_z = (μ0 M/π) a/(a + ρ) [β₊ C(k₊, γ², 1, γ) − β₋ C(k₋, γ², 1, γ)]

    Valid inside and outside; singular on the two rims. ``ρ = a`` exactly (``γ = 0``) is
    outside the algorithm's ``p > 0``: callers evaluate there a relative 1e-9 off it
    (:mod:`mrinav.nav.sources`). On the axis it is :func:`cylinder_magnet_axial_field`.
    """
    b0 = 4.0 * MU0_OVER_4PI * magnetization     # μ0 M / π
    gam = (radius - rho) / (radius + rho)
    zp = z + half_length
    zm = z - half_length
    dp = np.sqrt(zp * zp + (rho + radius) * (rho + radius))
    dm = np.sqrt(zm * zm + (rho + radius) * (rho + radius))
    kp = np.sqrt(zp * zp + (radius - rho) * (radius - rho)) / dp
    km = np.sqrt(zm * zm + (radius - rho) * (radius - rho)) / dm
    b_rho = b0 * radius * (cel(kp, 1.0, 1.0, -1.0) / dp - cel(km, 1.0, 1.0, -1.0) / dm)
    b_z = b0 * radius / (radius + rho) * (zp / dp * cel(kp, gam * gam, 1.0, gam)
                                          - zm / dm * cel(km, gam * gam, 1.0, gam))
    return b_rho, b_z


def cylinder_magnet_axial_field(z, radius, half_length, magnetization):
    """On-axis field of an axially magnetised cylinder [T]:
    ``B_z = (μ0 M/2) [(z + b)/√((z + b)² + a²) − (z − b)/√((z − b)² + a²)]`` (``z`` from its
    centre; outside, ``z > b``, the familiar ``(B_r/2)[(d + L)/√((d + L)² + a²) − d/√(d² + a²)]``
    with ``d = z − b`` the distance to the face and ``L = 2b``)."""
    zp = z + half_length
    zm = z - half_length
    return (2.0 * PI * MU0_OVER_4PI * magnetization
            * (zp / np.sqrt(zp * zp + radius * radius) - zm / np.sqrt(zm * zm + radius * radius)))


def dipole_gradient_coeffs(r, m_rhat):
    """Gradient ``G_ij = ∂B_i/∂x_j`` of a point dipole's field (:func:`dipole_field_coeffs`) at
    distance ``r`` [m] (``m_rhat`` = m·r̂ [A·m²]) as coefficients of
    ``G = c_d (m·r̂)(I − 5 r̂r̂ᵀ) + c_d (m r̂ᵀ + r̂ mᵀ)``: returns ``c_d = 3μ0/(4π r⁴)`` and
    ``c_d (m·r̂)`` [T/(m·A·m²), T/m]. Symmetric and traceless. The field outside a uniformly
    magnetised sphere is exactly that of the dipole ``m = M V`` at its centre."""
    inv_r = 1.0 / r
    c = 3.0 * MU0_OVER_4PI * inv_r * inv_r * inv_r * inv_r
    return c, c * m_rhat


def aligned_moment_force(moment_norm, field_norm, field_gradient_along):
    """Force ``F = ∇(m·B) = (m·∇)B`` [N] on a moment that follows the local field
    (``m = |m| B̂``, a superparamagnetic bead) in a curl-free field: ``(B̂·∇)B = ∇|B|``, so
    ``F = |m| ∇|B|``. Pass ``field_gradient_along`` = ``Gᵀ B`` [T²/m] component-wise
    (``G_ij = ∂B_i/∂x_j``); returns ``|m| (GᵀB)/|B|`` (a tiny floor keeps ``|B| = 0`` finite).
    ``moment_norm`` from :func:`capped_linear_moment` (linear-then-saturated)."""
    return moment_norm * field_gradient_along / np.maximum(field_norm, 1e-300)


# ---------------------------------------------------------------------------------------
# A sphere at a plane wall: Stokes resistance, gravity and buoyancy, contact
# ---------------------------------------------------------------------------------------

#: Terms of Brenner's series kept by default (:func:`brenner_normal_resistance`): for a gap
#: ``h/a`` ≥ 1e-3 the truncated tail is below 1e-9 of the sum (tested against 4× the terms).
BRENNER_TERMS = 400


def brenner_normal_resistance(gap_ratio, terms=BRENNER_TERMS):
    """Drag on a sphere moving normal to a plane wall over Stokes' ``6πηaU`` [-], exact in
    Stokes flow (Brenner, Chem. Eng. Sci. 16, 242, 1961, Eq. 2.19):

    ``λ = (4/3) sinh α Σ_{n≥1} n(n+1)/((2n − 1)(2n + 3)) [(2 sinh(2n+1)α + (2n+1) sinh 2α) /
    (4 sinh²(n + ½)α − (2n+1)² sinh² α) − 1]``, ``cosh α = z/a = 1 + h/a``

    (``gap_ratio`` = h/a, the surface gap over the radius, > 0). Each bracket is evaluated
    divided through by ``e^{(2n+1)α}`` so that nothing overflows. λ → 1 + (9/8)(a/z) far
    from the wall (Lorentz) and → a/h at contact (:func:`cox_brenner_normal_resistance`).
    """
    x = 1.0 + gap_ratio
    alpha = np.log(x + np.sqrt(x * x - 1.0))
    sh = np.sqrt(x * x - 1.0)                  # sinh α
    sh2a = 2.0 * sh * x                        # sinh 2α
    acc = 0.0
    for k in range(terms):
        n = k + 1.0
        nn = 2.0 * n + 1.0
        e1 = np.exp(-nn * alpha)
        e2 = e1 * e1
        den = 1.0 + e2 - 2.0 * e1 - nn * nn * sh * sh * e1
        num_minus_den = -2.0 * e2 + nn * sh2a * e1 + 2.0 * e1 + nn * nn * sh * sh * e1
        acc = acc + n * (n + 1.0) / ((2.0 * n - 1.0) * (2.0 * n + 3.0)) * num_minus_den / den
    return 4.0 / 3.0 * sh * acc


def cox_brenner_normal_resistance(gap_ratio):
    """Small-gap asymptote of :func:`brenner_normal_resistance`,
    ``λ ≈ (a/h)[1 + (1/5)(h/a) ln(a/h) + 0.971 (h/a)]`` [-] (Cox & Brenner, Chem. Eng. Sci.
    22, 1753, 1967)."""
    return (1.0 + 0.2 * gap_ratio * np.log(1.0 / gap_ratio) + 0.971 * gap_ratio) / gap_ratio


def faxen_parallel_resistance(gap_ratio):
    """Drag on a sphere translating parallel to a plane wall over ``6πηaU`` far from it [-]:
    ``1 / (1 − (9/16)x + (1/8)x³ − (45/256)x⁴ − (1/16)x⁵)``, ``x = a/z = 1/(1 + h/a)``
    (Faxén's reflection result, as quoted by Goldman, Cox & Brenner, Chem. Eng. Sci. 22,
    637, 1967)."""
    x = 1.0 / (1.0 + gap_ratio)
    return 1.0 / (1.0 - 9.0 / 16.0 * x + x**3 / 8.0 - 45.0 / 256.0 * x**4 - x**5 / 16.0)


#: Goldman, Cox & Brenner (1967) lubrication coefficients ``(c, d)`` of a sphere near a plane
#: wall, ``f = c ln(h/a) + d`` per motion (the small-gap forms of their Part I, "Motion
#: through a quiescent fluid"):
#: force of translation, torque of translation, force of rotation, torque of rotation.
#: Lorentz reciprocity ties the two couplings: 6 × (2/15, 0.2526) = 8 × (1/10, 0.1895).
GCB_LUBRICATION = ((-8.0 / 15.0, 0.9588), (-1.0 / 10.0, 0.1895), (-2.0 / 15.0, 0.2526), (-2.0 / 5.0, 0.3817))


#: Gap band ``(h/a)`` over which :func:`gcb_parallel_resistances` passes from the
#: lubrication asymptotes to the far-field reflections.
GCB_JOIN = (0.05, 0.5)


def gcb_parallel_resistances(gap_ratio):
    """Stokes resistance of a sphere moving parallel to a plane wall, normalised [-]:
    ``(f_tt, f_rt, f_tr, f_rr)`` with (``v`` the velocity parallel to the wall, ``ω`` the
    angular velocity about an axis parallel to it, ``n̂`` the wall normal into the fluid)

        F = −6πηa [f_tt v − f_tr (a ω × n̂)]
        T = −8πηa² [f_rr a ω − f_rt (n̂ × v)]

    (``a ω × n̂ = v`` is rolling without slip on the wall). Small gaps ``h/a`` use the
    lubrication asymptotes of Goldman, Cox & Brenner (1967), :data:`GCB_LUBRICATION`
    (``f_tt = −(8/15) ln(h/a) + 0.9588`` …); far from the wall the reflection results
    ``f_tt`` = :func:`faxen_parallel_resistance`, ``f_rr = 1 + (5/16)x³``, ``f_tr = (1/8)x⁴``,
    ``f_rt = (3/32)x⁴`` (``x = a/z``). The two are joined by a quintic smoothstep in
    ``ln(h/a)`` between ``h/a`` = :data:`GCB_JOIN` — an interpolation, not a result of either
    paper: in the join (0.05 < h/a < 0.5) the values carry an error of order 10 %
    (docs/physics.md §8). Both couplings are positive: a sphere translating near a wall turns
    in the rolling sense, and one turning in the rolling sense is pushed forward.
    """
    lh = np.log(gap_ratio)
    x = 1.0 / (1.0 + gap_ratio)
    (c0, d0), (c1, d1), (c2, d2), (c3, d3) = GCB_LUBRICATION
    lo, hi = np.log(GCB_JOIN[0]), np.log(GCB_JOIN[1])
    u = np.minimum(np.maximum((lh - lo) / (hi - lo), 0.0), 1.0)
    w = u * u * u * (u * (6.0 * u - 15.0) + 10.0)
    f_tt = (1.0 - w) * (c0 * lh + d0) + w * faxen_parallel_resistance(gap_ratio)
    f_rt = (1.0 - w) * (c1 * lh + d1) + w * (3.0 / 32.0 * x**4)
    f_tr = (1.0 - w) * (c2 * lh + d2) + w * (x**4 / 8.0)
    f_rr = (1.0 - w) * (c3 * lh + d3) + w * (1.0 + 5.0 / 16.0 * x**3)
    return f_tt, f_rt, f_tr, f_rr



def rolling_acceleration(buoyant_weight_along, mass, added_mass, moment_of_inertia, radius):
    """Acceleration [m/s²] of a sphere rolling without slip down a slope with no drag:
    ``F_∥ / (m + m_a + I/a²)`` (``buoyant_weight_along`` F_∥ [N] the weight minus buoyancy
    along the slope, ``mass`` m, ``added_mass`` m_a [kg], ``moment_of_inertia`` I [kg·m²],
    ``radius`` a [m]). A solid sphere in vacuum: ``(5/7) g sin θ``."""
    return buoyant_weight_along / (mass + added_mass + moment_of_inertia / (radius * radius))


def sliding_acceleration(buoyant_weight_along, buoyant_weight_normal, friction, mass, added_mass):
    """Acceleration [m/s²] of a sphere sliding down a slope (Coulomb friction ``μ``, no drag):
    ``(F_∥ − μ F_⊥)/(m + m_a)``; in vacuum ``g (sin θ − μ cos θ)``."""
    return (buoyant_weight_along - friction * buoyant_weight_normal) / (mass + added_mass)


def rolling_friction_limit(mass, added_mass, moment_of_inertia, radius):
    """Smallest Coulomb coefficient at which a sphere rolls down a slope without slipping,
    as a multiple of ``tan θ`` [-]: ``μ ≥ tan θ · (I/a²)/(m + m_a + I/a²)`` (buoyancy, which
    scales the along- and normal loads alike, cancels); a solid sphere in vacuum rolls for
    ``μ ≥ (2/7) tan θ``, i.e. slides for ``tan θ > (7/2) μ``."""
    inertia = moment_of_inertia / (radius * radius)
    return inertia / (mass + added_mass + inertia)


def jeffery_spin_resistance(gap_ratio, terms=BRENNER_TERMS):
    """Torque on a sphere spinning about the wall normal over Stokes' ``8πηa³Ω`` [-], exact in
    Stokes flow (Jeffery, Proc. London Math. Soc. 14, 327, 1915):
    ``Σ_{n≥1} (sinh α / sinh nα)³``, ``cosh α = 1 + h/a``; → ζ(3) = 1.202 at contact and
    1 + (1/8)(a/z)³ far away. Each ratio is evaluated as
    ``e^{−(n−1)α}(1 − e^{−2α})/(1 − e^{−2nα})``."""
    x = 1.0 + gap_ratio
    alpha = np.log(x + np.sqrt(x * x - 1.0))
    e2 = np.exp(-2.0 * alpha)
    acc = 0.0
    for k in range(terms):
        n = k + 1.0
        r = np.exp(-(n - 1.0) * alpha) * (1.0 - e2) / (1.0 - np.exp(-2.0 * n * alpha))
        acc = acc + r * r * r
    return acc

