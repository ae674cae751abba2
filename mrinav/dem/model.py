"""Data model of the DEM engine: particles, flow, walls, physics parameters, state.

All quantities SI. Arrays of per-particle vectors have shape ``[N, 3]``; 2-D scenes use the
same arrays with ``z = 0`` (integrators keep ``z = 0`` and the spin along ``z`` only).

API (the scene layer codes against this)
----------------------------------------
- :data:`TERMS` — names of the force terms (the registry :mod:`mrinav.dem.terms`: each
  term's kind, needs, kernel, reference twin and plan rule).
- :class:`Particles` — per-particle constants, :meth:`Particles.from_material`.
- :class:`Flow`, :class:`Walls`, :class:`Physics` — frozen parameter records, validated on
  construction (``ValueError`` naming the field and the allowed range);
  :meth:`Physics.from_scanner` / :func:`scanner_gradient` build the gradient tensor from a
  scanner's three channels with the concomitant (Maxwell) terms.
- :class:`State` — time, positions, velocities, spins, moments and contact history.
- :class:`ContactHistory` — tangential displacement per touching pair and per wall contact.
- :class:`ForceResult` — what :func:`mrinav.dem.compute_forces` returns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from mrinav import laws
from mrinav.constants import K_B, VDW_MIN_GAP, Material  # noqa: F401  (K_B re-exported)

# Force terms, in evaluation order (the registry's, mrinav.dem.terms); a Physics computes
# only ``physics.terms``. POTENTIAL_TERMS: those that report an energy.
from mrinav.dem.terms import POTENTIAL_TERMS, TERMS  # noqa: E402,F401  (re-exported)

MAGNETIZATIONS = ("saturated", "linear", "mutual")

#: Kinds of :class:`Flow`.
FLOW_KINDS = ("none", "uniform", "poiseuille", "shear", "extension")


def _check(cond: bool, name: str, allowed: str, value: Any) -> None:
    if not cond:
        raise ValueError(f"{name} = {value!r}: allowed {allowed}")


# ---------------------------------------------------------------------------------------
# Maxwell: the gradient tensor of a field in the bore (docs/physics.md §2)
# ---------------------------------------------------------------------------------------

#: Tolerance of "symmetric and traceless", relative to the tensor's Frobenius norm [-].
MAXWELL_TOL = 1e-9


def _fmt_matrix(g: np.ndarray, scale: float | None = None) -> str:
    """``g`` as nested lists of 6-digit numbers; entries below 1e-12 × ``scale`` (default:
    the largest |entry|) print as 0 (round-off of a completion, not a value)."""
    g = np.asarray(g, dtype=np.float64)
    tiny = 1e-12 * (float(np.max(np.abs(g))) if scale is None else float(scale))
    return "[" + ", ".join("[" + ", ".join(f"{0.0 if abs(x) <= tiny else x:.6g}" for x in row) + "]"
                           for row in g) + "]"


def complete_gradient(gradient) -> np.ndarray:
    """The symmetric, traceless tensor [3, 3] T/m nearest in intent to a partly entered one.

    Off the diagonal, an entry whose mirror is zero is copied onto it (``∂B_z/∂y`` given
    alone gets its partner ``∂B_y/∂z``); two different non-zero mirrors are averaged. The
    trace is removed from the diagonal entries that are zero (``∂B_z/∂z = G`` alone gives
    ``∂B_x/∂x = ∂B_y/∂y = −G/2``, the cylindrically symmetric z coil of
    :func:`scanner_gradient`), or equally from all three if none is zero. This is the
    completion the refusal of a non-Maxwellian tensor suggests; check it is what you meant.
    """
    g = np.array(gradient, dtype=np.float64).reshape(3, 3)
    out = g.copy()
    for i, j in ((0, 1), (0, 2), (1, 2)):
        a, b = g[i, j], g[j, i]
        v = b if a == 0.0 else a if b == 0.0 else 0.5 * (a + b)
        out[i, j] = out[j, i] = v
    tr = float(np.trace(out))
    if tr != 0.0:
        zero = [k for k in range(3) if g[k, k] == 0.0]
        idx = zero if zero else [0, 1, 2]
        for k in idx:
            out[k, k] -= tr / len(idx)
    return out


def maxwell_violations(gradient, tol: float = MAXWELL_TOL) -> list[str]:
    """The entries of ``gradient`` [3, 3] that break ∇×B = 0 or ∇·B = 0, as text; [] if none.

    ``G[i][j] = ∂B_i/∂x_j`` must be symmetric (curl-free) and traceless (divergence-free)
    to within ``tol`` × its Frobenius norm.
    """
    g = np.asarray(gradient, dtype=np.float64)
    scale = tol * float(np.linalg.norm(g))
    bad = []
    for i, j in ((0, 1), (0, 2), (1, 2)):
        if abs(g[i, j] - g[j, i]) > scale:
            bad.append(f"G[{i}][{j}] = {g[i, j]:.6g} ≠ G[{j}][{i}] = {g[j, i]:.6g} T/m")
    tr = float(np.trace(g))
    if abs(tr) > scale:
        bad.append(f"trace G[0][0] + G[1][1] + G[2][2] = {tr:.6g} T/m ≠ 0")
    return bad


def maxwell_message(gradient, name: str | None = "physics.gradient") -> str | None:
    """The one-line refusal of a tensor that is not symmetric and traceless, or None
    (``name`` prefixes it)."""
    bad = maxwell_violations(gradient)
    if not bad:
        return None
    return ((f"{name}: " if name else "")
            + "a field gradient must be symmetric (∇×B = 0) and traceless (∇·B = 0), "
            f"but {'; '.join(bad)}; did you mean "
            f"{_fmt_matrix(complete_gradient(gradient), scale=float(np.max(np.abs(np.asarray(gradient, float)))))} "
            "T/m? (scanner channels: mrinav.dem.scanner_gradient(channels, B0))")


def scanner_gradient(channels, b0) -> np.ndarray:
    """Gradient tensor [3, 3] T/m of a scanner's three gradient channels, with the
    concomitant (Maxwell) terms.

    An MRI gradient coil set is specified by the gradient of the field component along the
    main field, ``g = ∇B_∥`` with ``B_∥ = B·b̂``, ``b̂ = B0/|B0|`` (for ``B0`` along z, the
    channels are ``G_x = ∂B_z/∂x``, ``G_y = ∂B_z/∂y``, ``G_z = ∂B_z/∂z``). Maxwell's
    equations in the bore add the concomitant terms; with the convention of a cylindrically
    symmetric longitudinal coil (Bernstein et al., "Concomitant gradient terms in phase
    contrast MR: analysis and correction", Magn. Reson. Med. 39, 1998: for B0 along z,
    ``B_x = G_x z − G_z x/2``, ``B_y = G_y z − G_z y/2``)::

        G = b̂ gᵀ + g b̂ᵀ − (b̂·g) b̂ b̂ᵀ − ((b̂·g)/2) (I − b̂ b̂ᵀ)

    i.e. for B0 along z ``∂B_x/∂z = G_x``, ``∂B_y/∂z = G_y``,
    ``∂B_x/∂x = ∂B_y/∂y = −G_z/2``, ``∂B_x/∂y = 0``. The result is symmetric and traceless
    and ``Gᵀ b̂ = g``, so the force ``∇(m·B) = Gᵀ m`` on a moment along B0 is ``|m| g``.
    The tensor does not change under a rotation about ``b̂`` (the convention has no
    preferred transverse axis).

    Parameters
    ----------
    channels : [3] T/m
        ``(G_x, G_y, G_z)`` along the scene's x, y, z axes: ``G_k = ∂B_∥/∂x_k``.
    b0 : [3] T
        The main field (its direction is used; must be non-zero).
    """
    g = np.asarray(channels, dtype=np.float64).reshape(-1)
    b = np.asarray(b0, dtype=np.float64).reshape(-1)
    _check(g.shape == (3,) and bool(np.all(np.isfinite(g))), "channels",
           "a finite 3-vector [T/m]", channels)
    nb = float(np.linalg.norm(b)) if b.shape == (3,) else 0.0
    _check(nb > 0 and math.isfinite(nb), "b0", "a finite non-zero 3-vector [T]", b0)
    u = b / nb
    ug = float(u @ g)
    uu = np.outer(u, u)
    return np.outer(u, g) + np.outer(g, u) - ug * uu - 0.5 * ug * (np.eye(3) - uu)


@dataclass(frozen=True)
class Particles:
    """Per-particle constants, each an array of shape ``[N]``.

    Attributes
    ----------
    radius : [N] m
    mass : [N] kg
    inertia : [N] kg·m² (solid sphere, (2/5) m a²)
    magnetic_volume : [N] m³ (volume × magnetic fraction)
    saturation_magnetization : [N] A/m of the magnetic phase; saturation moment
        ``M_s V_m`` [A·m²]
    susceptibility_factor : [N] K = (μ_r − 1)/(μ_r + 2) [-] (Eq. 12)
    youngs_modulus : [N] Pa
    poisson_ratio : [N] -
    density : [N] kg/m³
    hamaker : [N] J (Hamaker constant across the fluid; pairs use √(A_i A_j))
    """

    radius: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    magnetic_volume: np.ndarray
    saturation_magnetization: np.ndarray
    susceptibility_factor: np.ndarray
    youngs_modulus: np.ndarray
    poisson_ratio: np.ndarray
    density: np.ndarray
    hamaker: np.ndarray

    def __post_init__(self):
        n = None
        for name in self.__dataclass_fields__:
            arr = np.ascontiguousarray(np.asarray(getattr(self, name), dtype=np.float64))
            if arr.ndim != 1:
                raise ValueError(f"Particles.{name}: must be a 1-D array [N], got shape {arr.shape}")
            n = arr.size if n is None else n
            if arr.size != n:
                raise ValueError(f"Particles.{name}: length {arr.size} differs from N = {n}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"Particles.{name}: must be finite")
            object.__setattr__(self, name, arr)
        for name in ("radius", "mass", "inertia", "youngs_modulus", "density"):
            if np.any(getattr(self, name) <= 0):
                raise ValueError(f"Particles.{name}: allowed > 0")
        if np.any((self.poisson_ratio <= -1.0) | (self.poisson_ratio >= 0.5)):
            raise ValueError("Particles.poisson_ratio: allowed range (-1, 0.5)")
        if np.any((self.susceptibility_factor < 0) | (self.susceptibility_factor >= 1)):
            raise ValueError("Particles.susceptibility_factor: allowed range [0, 1)")

    @property
    def n(self) -> int:
        """Number of particles N."""
        return self.radius.size

    @property
    def saturation_moment(self) -> np.ndarray:
        """Saturation moment ``M_s V_m`` [N] A·m²."""
        return self.saturation_magnetization * self.magnetic_volume

    @classmethod
    def from_material(cls, radii, material: Material) -> "Particles":
        """Spheres of the given radii [N] m made of ``material`` (a :class:`mrinav.constants.Material`)."""
        a = np.atleast_1d(np.asarray(radii, dtype=np.float64))
        vol = (4.0 / 3.0) * math.pi * a**3
        mass = material.density * vol
        mu_r = material.relative_permeability
        one = np.ones_like(a)
        return cls(radius=a, mass=mass, inertia=0.4 * mass * a**2,
                   magnetic_volume=material.magnetic_fraction * vol,
                   saturation_magnetization=material.saturation_magnetization * one,
                   susceptibility_factor=(mu_r - 1.0) / (mu_r + 2.0) * one,
                   youngs_modulus=material.youngs_modulus * one,
                   poisson_ratio=material.poisson_ratio * one,
                   density=material.density * one,
                   hamaker=material.hamaker_constant * one)

    def take(self, index) -> "Particles":
        """The subset ``index`` (any NumPy index) of the particles."""
        return Particles(**{k: getattr(self, k)[index] for k in self.__dataclass_fields__})


@dataclass(frozen=True)
class Flow:
    """Carrier-fluid velocity field along the x axis.

    Attributes
    ----------
    kind : {"none", "uniform", "poiseuille", "shear", "extension"}
        ``poiseuille``: 2-D channel ``u = (3/2) v̄ (1 − (2y/l)²)`` or 3-D pipe
        ``u = 2 v̄ (1 − (2r/l)²)`` (docs/physics.md §2, replacing the paper's Eqs. 21–22).
        ``shear``: unbounded simple shear ``u = (v̄ + γ̇ y, 0, 0)``, Ω0 = (0, 0, −γ̇/2);
        ``extension``: unbounded planar extension ``u = (v̄ + ε̇ x, −ε̇ y, 0)``, Ω0 = 0
        (the linear flows of the break-up and size studies, docs/aggregation.md).
    mean_speed : float
        Cross-section mean speed v̄ [m/s].
    width : float
        Channel width / pipe diameter l [m] (needed for poiseuille).
    pulsatile_amplitude : float
        Relative amplitude A [-] of ``v̄(t) = v̄ (1 + A sin 2πft)`` (quasi-steady), 0 ≤ A ≤ 1.
    pulsatile_frequency : float
        f [Hz].
    dim : int
        2 (channel) or 3 (pipe); set by :class:`Physics` to its own ``dim``.
    rate : float
        Shear rate γ̇ (``shear``) or strain rate ε̇ (``extension``) [1/s]; not modulated.
    """

    kind: str = "none"
    mean_speed: float = 0.0
    width: float = math.inf
    pulsatile_amplitude: float = 0.0
    pulsatile_frequency: float = 0.0
    dim: int = 3
    rate: float = 0.0

    def __post_init__(self):
        _check(self.kind in FLOW_KINDS, "flow.kind", "one of " + ", ".join(FLOW_KINDS), self.kind)
        _check(math.isfinite(self.rate), "flow.rate", "a finite value [1/s]", self.rate)
        _check(math.isfinite(self.mean_speed), "flow.mean_speed", "a finite value [m/s]",
               self.mean_speed)
        if self.kind == "poiseuille":
            _check(0 < self.width < math.inf, "flow.width", "> 0 and finite [m] for poiseuille",
                   self.width)
        _check(0 <= self.pulsatile_amplitude <= 1, "flow.pulsatile_amplitude", "[0, 1]",
               self.pulsatile_amplitude)
        _check(self.pulsatile_frequency >= 0, "flow.pulsatile_frequency", ">= 0 [Hz]",
               self.pulsatile_frequency)
        _check(self.dim in (2, 3), "flow.dim", "2 or 3", self.dim)

    def mean_speed_at(self, t: float) -> float:
        """Mean speed v̄(t) [m/s] including the pulsatile modulation."""
        return laws.pulsatile_mean_speed(self.mean_speed, self.pulsatile_amplitude, self.pulsatile_frequency, t)

    def velocity(self, positions: np.ndarray, t: float = 0.0) -> np.ndarray:
        """Fluid velocity u(p) [N, 3] m/s at positions [N, 3] m."""
        p = np.asarray(positions, dtype=np.float64)
        u = np.zeros_like(p)
        vbar = self.mean_speed_at(t)
        if self.kind == "uniform":
            u[:, 0] = vbar
        elif self.kind == "poiseuille":
            if self.dim == 2:
                u[:, 0] = laws.poiseuille_channel_speed(p[:, 1], vbar, self.width)
            else:
                u[:, 0] = laws.poiseuille_pipe_speed(p[:, 1], p[:, 2], vbar, self.width)
        elif self.kind == "shear":
            u[:, 0] = vbar + laws.simple_shear_speed(p[:, 1], self.rate)
        elif self.kind == "extension":
            ux, uy = laws.planar_extension_velocity(p[:, 0], p[:, 1], self.rate)
            u[:, 0] = vbar + ux
            u[:, 1] = uy
        return u

    def spin(self, positions: np.ndarray, t: float = 0.0) -> np.ndarray:
        """Fluid rotation Ω0 = ½∇×u [N, 3] rad/s at positions [N, 3] m."""
        p = np.asarray(positions, dtype=np.float64)
        w = np.zeros_like(p)
        if self.kind == "poiseuille":
            vbar = self.mean_speed_at(t)
            if self.dim == 2:
                w[:, 2] = laws.poiseuille_channel_spin(p[:, 1], vbar, self.width)
            else:
                w[:, 1], w[:, 2] = laws.poiseuille_pipe_spin(p[:, 1], p[:, 2], vbar, self.width)
        elif self.kind == "shear":
            w[:, 2] = laws.simple_shear_spin(self.rate)
        return w

    @property
    def linear(self) -> bool:
        """True for the linear flows (``shear``, ``extension``): u = v̄ x̂ + L x."""
        return self.kind in ("shear", "extension")

    def vorticity(self, positions: np.ndarray, t: float = 0.0) -> np.ndarray:
        """Vorticity ∇×u = 2 Ω0 [N, 3] 1/s."""
        return 2.0 * self.spin(positions, t)

    @property
    def max_speed(self) -> float:
        """Largest fluid speed [m/s] (centre line; pulsatile peak)."""
        peak = abs(self.mean_speed) * (1.0 + self.pulsatile_amplitude)
        if self.kind == "none":
            return 0.0
        if self.kind == "uniform":
            return peak
        if self.linear:
            return math.inf if self.rate else peak   # unbounded: |u| grows with distance
        return peak * (1.5 if self.dim == 2 else 2.0)


@dataclass(frozen=True)
class Walls:
    """Rigid vessel walls.

    Attributes
    ----------
    kind : {"none", "channel", "pipe"}
        ``channel``: planes y = ±width/2 (2-D or 3-D); ``pipe``: cylinder of radius
        width/2 around the x axis (3-D only).
    width : float
        Channel width / pipe diameter [m].
    """

    kind: str = "none"
    width: float = math.inf

    def __post_init__(self):
        _check(self.kind in ("none", "channel", "pipe"), "walls.kind",
               "one of none, channel, pipe", self.kind)
        if self.kind != "none":
            _check(0 < self.width < math.inf, "walls.width", "> 0 and finite [m]", self.width)


@dataclass(frozen=True)
class Physics:
    """Physical parameters and the set of force terms a simulation computes.

    Attributes
    ----------
    dim : int
        2 or 3.
    B0 : [3] T
        Uniform external field at the origin.
    gradient : [3, 3] T/m
        Uniform field gradient ``G[i, j] = ∂B_i/∂x_j``; ``B(x) = B0 + G x``. Must be
        symmetric and traceless (a field with ∇×B = 0, ∇·B = 0; relative tolerance
        :data:`MAXWELL_TOL`), else ``ValueError`` naming the entries and a completion; build
        it from scanner channels with :func:`scanner_gradient` or :meth:`from_scanner`.
        The field force is ``∇(m·B) = Gᵀ m``.
    viscosity : Pa·s
    fluid_density : kg/m³
    flow : Flow
    walls : Walls
    gravity : [3] m/s²
    hamaker_scale : float
        Multiplier on the particles' Hamaker constants [-] (1 = material value).
    vdw_min_gap : m
        Minimum surface gap δ; the vdW force is held at δ in contact (paper: 0.4 nm).
    vdw_cutoff : m
        Surface-gap cutoff of the vdW pair sum (the interaction decays as gap⁻¹ near contact
        and gap⁻⁶ far away); inf = no cutoff (the plan sets a finite one).
    normal_damping : float
        Damping ratio ζ_n [-] of the normal contact (``b_n = 2ζ_n√(m* dF/dξ)``); use
        :func:`mrinav.laws.damping_ratio_from_restitution` to set it from a restitution.
    tangential_stiffness : float
        Ratio k_t / (dF_n/dξ) [-] (Mindlin: 2(1−ν)/(2−ν) ≈ 0.84 for ν = 0.28).
    tangential_damping : float
        Damping ratio ζ_t [-] of the tangential spring.
    friction : float or None
        Coulomb coefficient μ (|F_t| ≤ μ|F_n|); None = no dry friction (the paper).
    magnetization : {"saturated", "linear", "mutual"}
        ``saturated``: |m| = M_s V_m along the external field at the particle;
        ``linear``: Eq. 12 in the external field only, capped at M_s V_m;
        ``mutual``: Eqs. 10–12 coupled (mutual induction), capped, solved iteratively.
        With ``saturated`` and ``linear`` the dipole body torques are not applied (the
        moments stand for moments along the local field, whose torque ``m × B_loc`` is 0;
        :mod:`mrinav.dem.magnetics`).
    dipole_cutoff : m
        Centre-distance cutoff of the dipole–dipole sum; inf = all pairs.
    contact_stiffness_scale : float
        Multiplier s on the Hertz constant k_n (1 = real Hertz; < 1 softens).
    temperature : K
        For the Brownian term.
    lambda_f, lambda_m : float
        Shielding factors of the drag force and torque [-] (Eqs. 19–20), 0 < λ ≤ 1.
    terms : frozenset[str]
        The force terms to compute, a subset of :data:`TERMS`.
    """

    dim: int = 3
    B0: Any = (0.0, 0.0, 0.0)
    gradient: Any = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    viscosity: float = 3.5e-3
    fluid_density: float = 1050.0
    flow: Flow = field(default_factory=Flow)
    walls: Walls = field(default_factory=Walls)
    gravity: Any = (0.0, 0.0, 0.0)
    hamaker_scale: float = 1.0
    vdw_min_gap: float = VDW_MIN_GAP
    vdw_cutoff: float = math.inf
    normal_damping: float = 0.3
    tangential_stiffness: float = 0.84
    tangential_damping: float = 0.3
    friction: float | None = None
    magnetization: str = "saturated"
    dipole_cutoff: float = math.inf
    contact_stiffness_scale: float = 1.0
    temperature: float = 310.15
    lambda_f: float = 1.0
    lambda_m: float = 1.0
    terms: frozenset = frozenset(TERMS) - {"brownian"}

    def __post_init__(self):
        _check(self.dim in (2, 3), "physics.dim", "2 or 3", self.dim)
        b0 = np.asarray(self.B0, dtype=np.float64).reshape(-1)
        _check(b0.shape == (3,) and np.all(np.isfinite(b0)), "physics.B0",
               "a finite 3-vector [T]", self.B0)
        g = np.asarray(self.gradient, dtype=np.float64)
        _check(g.shape == (3, 3) and np.all(np.isfinite(g)), "physics.gradient",
               "a finite 3x3 matrix [T/m]", self.gradient)
        msg = maxwell_message(g)
        if msg:
            raise ValueError(msg)
        grav = np.asarray(self.gravity, dtype=np.float64).reshape(-1)
        _check(grav.shape == (3,) and np.all(np.isfinite(grav)), "physics.gravity",
               "a finite 3-vector [m/s^2]", self.gravity)
        object.__setattr__(self, "B0", b0)
        object.__setattr__(self, "gradient", g)
        object.__setattr__(self, "_uniform_field", not bool(np.any(g)))
        object.__setattr__(self, "gravity", grav)
        for name in ("viscosity", "contact_stiffness_scale", "vdw_min_gap", "dipole_cutoff",
                     "vdw_cutoff"):
            v = getattr(self, name)
            _check(v > 0 and not math.isnan(v), f"physics.{name}", "> 0", v)
        for name in ("fluid_density", "hamaker_scale", "normal_damping", "tangential_stiffness",
                     "tangential_damping", "temperature"):
            v = getattr(self, name)
            _check(v >= 0 and math.isfinite(v), f"physics.{name}", ">= 0 and finite", v)
        _check(self.friction is None or (self.friction >= 0 and math.isfinite(self.friction)),
               "physics.friction", "None or >= 0", self.friction)
        for name in ("lambda_f", "lambda_m"):
            v = getattr(self, name)
            _check(0 < v <= 1, f"physics.{name}", "(0, 1]", v)
        _check(self.magnetization in MAGNETIZATIONS, "physics.magnetization",
               "one of " + ", ".join(MAGNETIZATIONS), self.magnetization)
        terms = frozenset(self.terms)
        unknown = terms - set(TERMS)
        _check(not unknown, "physics.terms", "a subset of " + ", ".join(TERMS), sorted(unknown))
        object.__setattr__(self, "terms", terms)
        if self.flow.dim != self.dim:
            object.__setattr__(self, "flow", replace(self.flow, dim=self.dim))
        if self.walls.kind == "pipe":
            _check(self.dim == 3, "walls.kind", "channel or none in 2-D (pipe needs dim = 3)",
                   self.walls.kind)

    @property
    def uniform_field(self) -> bool:
        """True when the gradient is zero (the field is B0 everywhere)."""
        return self._uniform_field

    @classmethod
    def from_scanner(cls, B0, channels, **kwargs) -> "Physics":
        """Physics with the gradient of scanner channels ``(G_x, G_y, G_z) = ∇B_∥`` [T/m]
        around the main field ``B0`` [T], concomitant terms included
        (:func:`scanner_gradient`); ``kwargs`` are the other fields."""
        return cls(B0=B0, gradient=scanner_gradient(channels, B0), **kwargs)

    def with_terms(self, terms) -> "Physics":
        """A copy computing only ``terms``."""
        return replace(self, terms=frozenset(terms))

    def replace(self, **changes) -> "Physics":
        """A copy with ``changes`` (validated again)."""
        return replace(self, **changes)

    def field_at(self, positions: np.ndarray) -> np.ndarray:
        """External field ``B0 + G x`` [N, 3] T at positions [N, 3] m."""
        return self.B0[None, :] + np.asarray(positions) @ self.gradient.T


def _empty_pairs():
    return np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3))


@dataclass
class ContactHistory:
    """Tangential contact history (Eq. 18's ζ) of the touching pairs and wall contacts.

    Attributes
    ----------
    pairs : [K, 2] int64
        Touching pairs (i < j), sorted lexicographically.
    zeta : [K, 3] m
        Tangential displacement of i relative to j since the contact began.
    wall_zeta : [N, 3] m
        Tangential displacement of each particle relative to the wall (zero when not touching).
    """

    pairs: np.ndarray = field(default_factory=lambda: _empty_pairs()[0])
    zeta: np.ndarray = field(default_factory=lambda: _empty_pairs()[1])
    wall_zeta: np.ndarray | None = None

    def copy(self) -> "ContactHistory":
        return ContactHistory(self.pairs.copy(), self.zeta.copy(),
                              None if self.wall_zeta is None else self.wall_zeta.copy())


@dataclass
class State:
    """Dynamic state.

    Attributes
    ----------
    t : float
        Time [s].
    positions, velocities, omegas, moments : [N, 3]
        m, m/s, rad/s, A·m². ``moments`` is the moment used by the last force evaluation
        (and the warm start of the mutual-induction solve).
    contacts : ContactHistory
    """

    t: float
    positions: np.ndarray
    velocities: np.ndarray
    omegas: np.ndarray
    moments: np.ndarray
    contacts: ContactHistory = field(default_factory=ContactHistory)

    @classmethod
    def at_rest(cls, positions, t: float = 0.0) -> "State":
        """A state at ``positions`` [N, 3] (or [N, 2], padded with z = 0) with zero velocities."""
        p = np.asarray(positions, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] not in (2, 3):
            raise ValueError(f"positions: shape [N, 3] or [N, 2] required, got {p.shape}")
        if p.shape[1] == 2:
            p = np.hstack([p, np.zeros((p.shape[0], 1))])
        z = np.zeros_like(p)
        return cls(t=float(t), positions=p.copy(), velocities=z.copy(), omegas=z.copy(),
                   moments=z.copy())

    @property
    def n(self) -> int:
        return self.positions.shape[0]

    def copy(self) -> "State":
        return State(self.t, self.positions.copy(), self.velocities.copy(), self.omegas.copy(),
                     self.moments.copy(), self.contacts.copy())

    def arrays(self) -> dict:
        """Plain arrays for checkpoints (``np.savez``); inverse :meth:`from_arrays`."""
        c = self.contacts
        out = dict(t=np.float64(self.t), positions=self.positions, velocities=self.velocities,
                   omegas=self.omegas, moments=self.moments, contact_pairs=c.pairs,
                   contact_zeta=c.zeta)
        if c.wall_zeta is not None:
            out["wall_zeta"] = c.wall_zeta
        return out

    @classmethod
    def from_arrays(cls, d) -> "State":
        wz = d["wall_zeta"] if "wall_zeta" in d else None
        return cls(float(d["t"]), np.array(d["positions"], dtype=np.float64),
                   np.array(d["velocities"], dtype=np.float64),
                   np.array(d["omegas"], dtype=np.float64), np.array(d["moments"], dtype=np.float64),
                   ContactHistory(np.array(d["contact_pairs"], dtype=np.int64).reshape(-1, 2),
                                  np.array(d["contact_zeta"], dtype=np.float64).reshape(-1, 3),
                                  None if wz is None else np.array(wz, dtype=np.float64)))


@dataclass
class ForceResult:
    """Forces on every particle.

    Attributes
    ----------
    force : [N, 3] N
    torque : [N, 3] N·m
    moments : [N, 3] A·m² — the moments used.
    per_term : dict name -> (force [N, 3], torque [N, 3]) or None
    energies : dict name -> float J (potential terms) or None
    contacts : ContactHistory — the pairs touching now with their tangential displacement
        (after the Coulomb cap); the integrator advances it by ``slip·dt``.
    slip : [K, 3] m/s — tangential slip velocity per touching pair (same order as
        ``contacts.pairs``); ``wall_slip`` [N, 3] for the wall contacts.
    max_overlap : float — largest relative overlap ξ/min(a_i, a_j) [-] (pairs and walls).
    """

    force: np.ndarray
    torque: np.ndarray
    moments: np.ndarray
    per_term: dict | None = None
    energies: dict | None = None
    contacts: ContactHistory | None = None
    slip: np.ndarray | None = None
    wall_slip: np.ndarray | None = None
    max_overlap: float = 0.0
