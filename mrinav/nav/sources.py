"""Magnetic gradient sources next to the MRI scanner: a static gradient, a Maxwell coil pair and
a permanent magnet.

The scanner (:mod:`mrinav.nav.scanner`) plays a commanded gradient in a tracking/propulsion
cycle. The sources here are what in-vitro set-ups use instead: a gradient held constant (a
gradient coil or an electromagnet driven by direct current — no duty cycle; imaging, if any,
by a separate tracker), a Maxwell (anti-Helmholtz) pair of coils, and a permanent magnet (a
uniformly magnetised sphere or an axially magnetised cylinder). Each is a validated record
(:class:`StaticGradient`, :class:`MaxwellPair`, :class:`PermanentMagnet`) with the same
methods:

- ``field(points)`` — the flux density ``B`` [T] at ``points`` [..., 3] (m), including the
  record's uniform ``bias_field`` (e.g. a scanner's B0 when a coil insert sits in the bore);
- ``gradient(points)`` — the tensor ``G_ij = ∂B_i/∂x_j`` [T/m] [..., 3, 3] (symmetric and
  traceless in the current-free region);
- ``force(points, saturation_moment, moment_coefficient=None)`` — the force [N] on a
  superparamagnetic bead whose moment follows the local field, ``F = ∇(m·B) = |m| ∇|B|``
  (:func:`mrinav.laws.aligned_moment_force`), with ``|m|`` the linear-then-saturated moment
  ``min(c |B|, m_sat)`` (:func:`mrinav.laws.capped_linear_moment`; ``moment_coefficient``
  c [A·m²/T], None: always saturated);
- ``params()`` — the :class:`SourceParams` record the compiled kernels read
  (:func:`field_gradient` is the kernel, :func:`field_gradient_ref` its NumPy twin).

The formulas are in :mod:`mrinav.laws` (:func:`~mrinav.laws.current_loop_field` — the exact
loop field by Bulirsch's complete elliptic integral :func:`~mrinav.laws.cel` —,
:func:`~mrinav.laws.maxwell_pair_field`, :func:`~mrinav.laws.cylinder_magnet_field` (Derby &
Olbert 2010), :func:`~mrinav.laws.dipole_field_coeffs` for the sphere). The gradient of the
loop and cylinder fields is their central difference with a step of 1e-5 of the source's
size (truncation error ~ (step/distance)², below 1e-8 at a tenth of the size from the
source); the static gradient, the linear Maxwell pair and the sphere have it in closed form.
All quantities SI; docs/physics.md §7.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
from pydantic import Field, field_validator

from mrinav import laws
from mrinav.config import ConfigError, Quantity, Record, load, option_spec, parse_quantity
from mrinav.dem.model import scanner_gradient
from mrinav.dem.scene import Vector
from mrinav.jit import jit_law, njit

#: Source kinds in :class:`SourceParams` (``kind``).
STATIC, MAXWELL_EXACT, MAXWELL_LINEAR, SPHERE, CYLINDER = 0, 1, 2, 3, 4
#: Central-difference step of the loop and cylinder gradients, in units of the source's size.
GRADIENT_STEP = 1e-5
#: A point closer than this (relative to the cylinder radius) to the cylinder's side line
#: ``ρ = a`` is evaluated this far off it (the elliptic algorithm needs ``ρ ≠ a``; the field is
#: continuous there outside the magnet).
RIM_OFFSET = 1e-9


class SourceParams(NamedTuple):
    """A source as the compiled kernels read it (SI, floats; :meth:`StaticGradient.params` …)."""

    kind: int               #: STATIC, MAXWELL_EXACT, MAXWELL_LINEAR, SPHERE or CYLINDER
    centre: np.ndarray      #: [3] centre of the source [m]
    axis: np.ndarray        #: [3] unit axis (coil axis, magnetisation direction) [-]
    bias: np.ndarray        #: [3] uniform bias field [T]
    tensor: np.ndarray      #: [3, 3] constant gradient tensor [T/m] (STATIC, MAXWELL_LINEAR)
    size: float             #: coil or magnet radius [m]
    half_length: float      #: half-separation (pair) or half-length (cylinder) [m]
    strength: float         #: ampere-turns N I [A] (pair) or magnetisation M [A/m] (magnets)


def _finite_vector(v, name: str, nonzero: bool = False):
    arr = np.asarray(v, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {tuple(v)}")
    if nonzero and float(np.linalg.norm(arr)) == 0.0:
        raise ValueError(f"{name} must be a non-zero vector")
    return v


def _unit(v) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    return a / np.linalg.norm(a)


class _Source(Record):
    """Common fields and methods of the sources."""

    centre: Vector = (0.0, 0.0, 0.0)
    """Centre of the source [m] (coil pair midpoint, magnet centre, static-gradient origin)."""
    axis: Vector = (0.0, 0.0, 1.0)
    """Axis [-] (normalised): coil axis, magnetisation direction, or a static gradient's field
    direction (the main field's, B0)."""
    bias_field: Vector = (0.0, 0.0, 0.0)
    """Uniform field added to the source's [T] (e.g. a scanner's B0 around a coil insert)."""
    source: str = ""
    """Where the numbers come from."""

    @field_validator("centre", "bias_field")
    @classmethod
    def _finite(cls, v, info):
        return _finite_vector(v, info.field_name)

    @field_validator("axis")
    @classmethod
    def _axis(cls, v):
        return _finite_vector(v, "axis", nonzero=True)

    # -- the public NumPy interface ------------------------------------------------------
    def field(self, points) -> np.ndarray:
        """Flux density ``B`` [T] at ``points`` [..., 3] (m)."""
        b, _ = field_gradient_ref(self.params(), self._points(points))
        return b

    def gradient(self, points) -> np.ndarray:
        """Gradient tensor ``G_ij = ∂B_i/∂x_j`` [T/m] at ``points`` [..., 3] (m); [..., 3, 3]."""
        _, g = field_gradient_ref(self.params(), self._points(points))
        return g

    def force(self, points, saturation_moment: float, moment_coefficient: float | None = None) -> np.ndarray:
        """Force [N] on a bead whose moment follows the local field, at ``points`` [..., 3] (m).

        ``saturation_moment`` ``M_s V_m`` [A·m²] (> 0); ``moment_coefficient`` c [A·m²/T] of the
        linear range ``m = c B`` (:func:`mrinav.laws.induced_moment_coefficient`), None for a
        bead saturated everywhere. ``F = |m| ∇|B|`` (module docstring).
        """
        ms = _positive(saturation_moment, "saturation_moment", "A·m²")
        c = None if moment_coefficient is None else _positive(moment_coefficient, "moment_coefficient", "A·m²/T")
        b, g = field_gradient_ref(self.params(), self._points(points))
        return bead_force_ref(b, g, ms, c)

    def _points(self, points) -> np.ndarray:
        p = np.asarray(points, dtype=float)
        if p.shape[-1:] != (3,):
            raise ConfigError(f"points: expected an array [..., 3] of positions [m], got shape {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ConfigError("points: positions must be finite")
        self._check_outside(p)
        return p

    def _check_outside(self, p: np.ndarray) -> None:
        """Refuse points where the source's field is not defined (inside a magnet, on a coil)."""

    def touches(self, points, clearance: float) -> np.ndarray:
        """Whether a sphere of radius ``clearance`` [m] centred at each of ``points`` [..., 3]
        reaches the source's body (a magnet, a coil winding; a static gradient has none)."""
        return np.zeros(np.asarray(points).shape[:-1], dtype=bool)

    def params(self) -> SourceParams:   # pragma: no cover - every source overrides it
        raise NotImplementedError


def _positive(v, name: str, unit: str) -> float:
    if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and v > 0.0):
        raise ConfigError(f"{name} = {v!r}: allowed range (0, inf) {unit}")
    return float(v)


class StaticGradient(_Source):
    """A constant gradient: the field ``B(x) = B_bias + |B_a| â + G (x − x_c)`` with the
    Maxwellian tensor ``G`` of a gradient coil set (:func:`mrinav.dem.model.scanner_gradient`:
    ``∇(B·â) = gradient`` and the concomitant terms), held without a duty cycle. A gradient
    coil driven by direct current, or the linear part of a Maxwell pair. The force on a
    saturated bead along ``â`` is ``M_s V_m · gradient`` at the centre, exactly the scanner's
    force at duty 1 (docs/physics.md §7). ``max_gradient`` bounds commanded gradients."""

    gradient_vector: Vector = (0.0, 0.0, 0.0)
    """The gradient ∇(B·â) of the field component along the axis [T/m] (the scanner's
    channels G_x, G_y, G_z for an axis along z)."""
    axial_field: Quantity = Field(0.0, ge=0.0, le=20.0)
    """Field along the axis at the centre |B_a| [T] (a scanner's B0; 0 for a coil pair alone),
    added to ``bias_field``."""
    max_gradient: Quantity = Field(1.0, gt=0.0, le=100.0)
    """Largest gradient per axis [T/m] a command may set (:meth:`commanded`)."""
    command_period: Quantity = Field(0.03, gt=1e-4, le=10.0)
    """Period at which a controller updates the command [s] (a separate tracker's frame
    period; the navigation environments' step, :meth:`as_scanner`)."""
    slew_rate: Quantity = Field(1e5, gt=0.0, le=1e5)
    """Rate at which the coil driver changes the gradient between commands [T/m/s]."""

    @field_validator("gradient_vector")
    @classmethod
    def _grad(cls, v):
        return _finite_vector(v, "gradient_vector")

    @field_validator("max_gradient")
    @classmethod
    def _within_max(cls, v, info):
        gv = info.data.get("gradient_vector")
        if gv is not None and float(np.max(np.abs(np.asarray(gv, dtype=float)))) > v:
            raise ValueError(f"gradient_vector {tuple(gv)} T/m exceeds max_gradient = {v:g} T/m on an axis")
        return v

    @property
    def tensor(self) -> np.ndarray:
        """The gradient tensor [3, 3] [T/m] (symmetric, traceless)."""
        return scanner_gradient(self.gradient_vector, _unit(self.axis))

    def commanded(self, action) -> "StaticGradient":
        """The same source with the gradient ``a · max_gradient`` per axis for a normalised
        command ``a ∈ [−1, 1]³`` (clipped), as the scanner maps actions."""
        a = np.clip(np.asarray(action, dtype=float).reshape(-1), -1.0, 1.0)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise ConfigError(f"action = {action!r}: expected 3 finite numbers in [-1, 1]")
        return self.with_(gradient_vector=tuple(float(x) for x in a * self.max_gradient))

    def as_scanner(self):
        """The navigation environments' actuator record for this source: a
        :class:`mrinav.nav.scanner.Scanner` of ``kind = "static"`` — duty 1 (no tracking
        phase), the command period as the cycle, ``max_gradient`` and ``slew_rate`` as the
        limits, no coil-heat derating (``G_rms = G_max``), ``B0 = axial_field`` along z. The
        environments' body model needs that saturating field along z: the axis must be z and
        ``axial_field`` > 0, and the uniform ``bias_field`` is not used there."""
        from mrinav.nav.scanner import Scanner

        axis = _unit(self.axis)
        if not np.allclose(axis, (0.0, 0.0, 1.0), rtol=0.0, atol=1e-12):
            raise ConfigError(f"axis = {tuple(self.axis)}: the navigation environments take a static gradient "
                              "along z (the scanner's B0 axis)")
        if self.axial_field <= 0.0:
            raise ConfigError("axial_field = 0: the navigation environments need a saturating field along z "
                              "(allowed range (0, 20] T)")
        return load(Scanner, dict(name=f"static_{self.max_gradient:g}T/m", kind="static", b0=self.axial_field,
                                  max_gradient=self.max_gradient, slew_rate=self.slew_rate,
                                  rms_gradient=min(self.max_gradient, 10.0), thermal_time_constant=10.0,
                                  repetition_time=self.command_period, duty_cycle=1.0,
                                  source=self.source or "static gradient (mrinav.nav.sources.StaticGradient)"))

    def params(self) -> SourceParams:
        bias = np.asarray(self.bias_field, dtype=float) + self.axial_field * _unit(self.axis)
        return SourceParams(STATIC, np.asarray(self.centre, dtype=float), _unit(self.axis), bias,
                            np.ascontiguousarray(self.tensor), 0.0, 0.0, 0.0)


class MaxwellPair(_Source):
    """Two coaxial circular coils of ``turns`` turns carrying opposite currents (anti-Helmholtz):
    zero field at the centre and an axial gradient ``∂B_z/∂z`` there
    (:func:`mrinav.laws.maxwell_pair_centre_gradient`; ``0.6413 μ0 N I/R²`` at the Maxwell
    spacing). ``model = "exact"`` evaluates the loops' exact field (elliptic integrals),
    ``"linear"`` the linear field about the centre ``B = G (−x/2, −y/2, z)`` (local
    coordinates, z along ``axis``). The coil at ``+h`` along ``axis`` carries ``+I``."""

    radius: Quantity = Field(..., gt=0.0, le=10.0)
    """Coil radius R [m]."""
    half_separation: Quantity | None = Field(None, gt=0.0, le=10.0)
    """Half the distance between the coils h [m]; None: the Maxwell spacing (√3/2) R."""
    current: Quantity = Field(..., ge=-1e5, le=1e5)
    """Current I [A] in each turn (sign: see the class docstring)."""
    turns: int = Field(1, ge=1, le=1_000_000)
    """Turns N per coil."""
    model: Literal["exact", "linear"] = "exact"
    """Field model: the exact loop field or its linearisation about the centre."""
    command_period: Quantity = Field(0.03, gt=1e-4, le=10.0)
    """As a navigation actuator (:meth:`as_scanner`): the period at which a controller sets the
    current [s] (a separate tracker's frame period: the environments' step)."""
    slew_rate: Quantity = Field(1e5, gt=0.0, le=1e5)
    """As a navigation actuator: the rate at which the driver changes the centre gradient
    between commands [T/m/s]."""

    @property
    def spacing(self) -> float:
        """Half-separation h [m] in use."""
        return float(self.half_separation if self.half_separation is not None
                     else laws.MAXWELL_HALF_SPACING * self.radius)

    @property
    def centre_gradient(self) -> float:
        """Axial gradient ∂B_z/∂z at the centre [T/m] (closed form)."""
        return float(laws.maxwell_pair_centre_gradient(self.radius, self.spacing, self.current * self.turns))

    @classmethod
    def for_gradient(cls, gradient: float, radius: float, turns: int = 1, **fields) -> "MaxwellPair":
        """The pair at the Maxwell spacing whose centre gradient is ``gradient`` [T/m] (numbers
        or unit strings: ``"443 mT/m"``, ``radius="20 mm"``)."""
        try:
            r = float(parse_quantity(radius, "m"))
            g = float(parse_quantity(gradient, "T/m"))
        except (TypeError, ValueError) as err:
            raise ConfigError(f"for_gradient: {err}") from None
        if not (math.isfinite(r) and 0.0 < r <= 10.0):
            raise ConfigError(f"radius = {radius!r}: allowed range (0, 10] m")
        if not (isinstance(turns, int) and turns >= 1):
            raise ConfigError(f"turns = {turns!r}: allowed range [1, 1e6] (an integer)")
        unit = float(laws.maxwell_pair_centre_gradient(r, laws.MAXWELL_HALF_SPACING * r, 1.0))
        return load(cls, dict(radius=r, current=g / (unit * turns), turns=turns, **fields))

    def as_scanner(self):
        """The navigation environments' actuator record for this pair commanded along its axis:
        a :class:`mrinav.nav.scanner.Scanner` of ``kind = "static"`` (duty 1, the command period
        as the cycle, ``slew_rate``) whose ``max_gradient`` is the centre gradient ``|G_c|`` at
        the record's current. The command's component along the axis, played as a gradient
        ``g(t)`` on that axis, sets the current ``I(t) = I g(t)/|G_c|``; the force at each body
        is the pair's (:func:`nav_source`)."""
        from mrinav.nav.scanner import Scanner

        gc = abs(self.centre_gradient)
        if not 0.0 < gc <= 100.0:
            raise ConfigError(f"current = {self.current!r}: the centre gradient {gc:g} T/m must lie in (0, 100] T/m "
                              "for the navigation actuator")
        b0 = float(np.linalg.norm(np.asarray(self.bias_field, dtype=float)))
        return load(Scanner, dict(name=f"maxwell_pair_{gc:g}T/m", kind="static", b0=min(max(b0, 1e-6), 20.0),
                                  max_gradient=gc, slew_rate=self.slew_rate, rms_gradient=min(gc, 10.0),
                                  thermal_time_constant=10.0, repetition_time=self.command_period, duty_cycle=1.0,
                                  source=self.source or "Maxwell pair (mrinav.nav.sources.MaxwellPair)"))

    def _check_outside(self, p: np.ndarray) -> None:
        if self.model == "linear":
            return
        local = _local(p, np.asarray(self.centre, dtype=float), _unit(self.axis))
        for zc in (self.spacing, -self.spacing):
            d = np.hypot(local[0] - self.radius, local[1] - zc)
            if np.any(d < 1e-6 * self.radius):
                i = int(np.argmin(d))
                raise ConfigError(f"points: position {np.reshape(p, (-1, 3))[i].tolist()} m lies on a coil "
                                  "winding (the field of a thin loop is singular there)")

    def touches(self, points, clearance: float) -> np.ndarray:
        local = _local(np.asarray(points, dtype=float), np.asarray(self.centre, dtype=float), _unit(self.axis))
        return ((np.hypot(local[0] - self.radius, local[1] - self.spacing) < clearance)
                | (np.hypot(local[0] - self.radius, local[1] + self.spacing) < clearance))

    def params(self) -> SourceParams:
        axis = _unit(self.axis)
        g = self.centre_gradient
        tensor = g * (np.outer(axis, axis) - 0.5 * (np.eye(3) - np.outer(axis, axis)))
        return SourceParams(MAXWELL_LINEAR if self.model == "linear" else MAXWELL_EXACT,
                            np.asarray(self.centre, dtype=float), axis, np.asarray(self.bias_field, dtype=float),
                            np.ascontiguousarray(tensor), float(self.radius), self.spacing,
                            float(self.current * self.turns))


class PermanentMagnet(_Source):
    """A permanent magnet uniformly magnetised along ``axis``: a sphere (outside, exactly the
    field of the dipole ``m = M V`` at its centre) or a cylinder of ``radius`` and ``length``
    magnetised along its axis (Derby & Olbert 2010: :func:`mrinav.laws.cylinder_magnet_field`).
    ``magnetization`` M = B_r/μ0 (sintered NdFeB grade N42: B_r ≈ 1.3 T, M ≈ 1.03e6 A/m;
    vendor data sheets). The field is evaluated outside the magnet only."""

    shape: Literal["sphere", "cylinder"] = "cylinder"
    """Magnet shape."""
    radius: Quantity = Field(..., gt=0.0, le=1.0)
    """Sphere or cylinder radius [m]."""
    length: Quantity | None = Field(None, gt=0.0, le=2.0)
    """Cylinder length [m] (required for a cylinder, not allowed for a sphere)."""
    magnetization: Quantity = Field(..., gt=0.0, le=2e6)
    """Magnetisation M [A/m] (remanence B_r = μ0 M)."""

    @field_validator("length")
    @classmethod
    def _length(cls, v, info):
        shape = info.data.get("shape")
        if shape == "cylinder" and v is None:
            raise ValueError("a cylinder needs its length [m]")
        if shape == "sphere" and v is not None:
            raise ValueError("a sphere has no length (give radius only)")
        return v

    @classmethod
    def from_remanence(cls, remanence: float, **fields) -> "PermanentMagnet":
        """The magnet of remanence ``B_r`` [T] (M = B_r/μ0)."""
        try:
            br = float(parse_quantity(remanence, "T"))
        except (TypeError, ValueError) as err:
            raise ConfigError(f"remanence: {err}") from None
        return load(cls, dict(magnetization=br / (4.0 * math.pi * laws.MU0_OVER_4PI), **fields))

    @property
    def moment(self) -> float:
        """Total moment M V [A·m²] (the far field's dipole)."""
        v = (4.0 / 3.0 * math.pi * self.radius**3 if self.shape == "sphere"
             else math.pi * self.radius**2 * self.length)
        return float(self.magnetization * v)

    def _check_outside(self, p: np.ndarray) -> None:
        local = _local(p, np.asarray(self.centre, dtype=float), _unit(self.axis))
        if self.shape == "sphere":
            inside = np.hypot(local[0], local[1]) <= self.radius
        else:
            inside = (local[0] <= self.radius) & (np.abs(local[1]) <= 0.5 * self.length)
        if np.any(inside):
            i = int(np.flatnonzero(np.reshape(inside, -1))[0])
            raise ConfigError(f"points: position {np.reshape(p, (-1, 3))[i].tolist()} m is inside the magnet "
                              "(the field is evaluated outside it only)")

    def touches(self, points, clearance: float) -> np.ndarray:
        rho, z = _local(np.asarray(points, dtype=float), np.asarray(self.centre, dtype=float), _unit(self.axis))
        if self.shape == "sphere":
            return np.hypot(rho, z) < self.radius + clearance
        # distance from the solid cylinder
        dr = np.maximum(rho - self.radius, 0.0)
        dz = np.maximum(np.abs(z) - 0.5 * self.length, 0.0)
        return np.hypot(dr, dz) < clearance

    def params(self) -> SourceParams:
        half = 0.5 * float(self.length) if self.shape == "cylinder" else 0.0
        return SourceParams(CYLINDER if self.shape == "cylinder" else SPHERE, np.asarray(self.centre, dtype=float),
                            _unit(self.axis), np.asarray(self.bias_field, dtype=float), np.zeros((3, 3)),
                            float(self.radius), half, float(self.magnetization))


#: Source kinds by name for :func:`source`.
SOURCES = {"static": StaticGradient, "maxwell_pair": MaxwellPair, "permanent_magnet": PermanentMagnet}


def source(spec) -> StaticGradient | MaxwellPair | PermanentMagnet:
    """A source from a record or a dict with ``kind`` (``static``, ``maxwell_pair``,
    ``permanent_magnet``) and the record's fields; one-line :class:`ConfigError` otherwise."""
    if isinstance(spec, (StaticGradient, MaxwellPair, PermanentMagnet)):
        return spec
    if not isinstance(spec, dict):
        raise ConfigError(f"source = {spec!r}: expected a source record or a dict with 'kind' "
                          f"({', '.join(SOURCES)})")
    d = dict(spec)
    kind = d.pop("kind", None)
    if kind not in SOURCES:
        raise ConfigError(f"source kind = {kind!r}: allowed {', '.join(SOURCES)}")
    return load(SOURCES[kind], d)


#: Help text of the command line's ``--source`` option (:func:`source_option`).
SOURCE_OPTION_HELP = ("a source in place of the scanner: a static gradient 'static,max_gradient=40 mT/m,axial_field=3 T,"
                      "command_period=30 ms[,slew_rate=1e5 T/m/s]' (mrinav.nav.sources.StaticGradient), or with "
                      "--physics v1 a Maxwell pair commanded along its axis '{\"kind\": \"maxwell_pair\", \"radius\": "
                      "\"60 mm\", \"current\": \"180 A\", \"axis\": [0, 1, 0], \"bias_field\": [0, 3, 0]}' "
                      "(MaxwellPair; vectors need the JSON form), or the static one as a JSON dict with 'kind'; "
                      "units are accepted on every value")
#: Help text of the command line's ``--held-source`` option (:func:`held_source_option`).
HELD_SOURCE_OPTION_HELP = ("with --physics v1: a permanent magnet or a Maxwell pair held at full strength beside the "
                           "commanded gradient, e.g. '{\"kind\": \"permanent_magnet\", \"radius\": \"4 mm\", "
                           "\"length\": \"8 mm\", \"magnetization\": \"20 kA/m\", \"centre\": [0.025, 0.02, 0]}' "
                           "(mrinav.nav.sources.PermanentMagnet, MaxwellPair)")


def source_option(text: str | None, flag: str = "--source"):
    """The source of a command-line value: ``(spec, record)``, ``spec`` a dict JSON can hold
    (None for None), ``record`` the validated source. ``text``: ``KIND,key=value,...`` or a
    JSON dict with ``kind``. Errors are one line starting with ``flag``."""
    if text is None:
        return None, None
    spec = option_spec(text, flag, "kind")
    if isinstance(spec, str):
        spec = {"kind": spec}
    try:
        return spec, source(spec)
    except ConfigError as e:
        raise ConfigError(f"{flag} {text!r}: {e}") from None


def navigation_source_option(text: str | None, flag: str = "--source"):
    """:func:`source_option` for the navigation environments' actuator: ``(spec, scanner)``,
    ``scanner`` the source's ``as_scanner()`` record (None for None): a static gradient, or a
    Maxwell pair commanded along its axis (the v1 motion; the scenario checks the physics). A
    magnet is not commanded (:func:`held_source_option`). Errors are one line starting with
    ``flag``."""
    spec, rec = source_option(text, flag)
    if rec is None:
        return None, None
    if isinstance(rec, PermanentMagnet):
        raise ConfigError(f"{flag} {text!r}: kind 'permanent_magnet': allowed kinds 'static', 'maxwell_pair' (a magnet "
                          "is held, not commanded: give it as --held-source)")
    try:
        return spec, rec.as_scanner()
    except ConfigError as e:
        raise ConfigError(f"{flag} {text!r}: {e}") from None


def held_source_option(text: str | None, flag: str = "--held-source"):
    """:func:`source_option` for a field source held beside the commanded gradient (the
    scenarios' ``held_source``): ``(spec, record)``, a permanent magnet or a Maxwell pair."""
    spec, rec = source_option(text, flag)
    if isinstance(rec, StaticGradient):
        raise ConfigError(f"{flag} {text!r}: kind 'static': allowed kinds 'permanent_magnet', 'maxwell_pair' (a uniform "
                          "gradient is the commanded source: --source)")
    return spec, rec


def source_record(spec, scanner) -> dict | None:
    """A ``--source`` as the commands' JSON records it: the spec as given and the scanner
    record the environments play (``kind = "static"``, duty 1); None for no source."""
    return None if spec is None else {"spec": spec, "scanner": scanner.model_dump()}


def _local(p: np.ndarray, centre: np.ndarray, axis: np.ndarray):
    """(ρ, z) of points about a centre and unit axis."""
    d = p - centre
    z = d @ axis
    r = d - z[..., None] * axis
    return np.sqrt(np.sum(r * r, axis=-1)), z


# ---------------------------------------------------------------------------------------
# Field and gradient: NumPy reference
# ---------------------------------------------------------------------------------------


def _axisymmetric_ref(sp: SourceParams, p: np.ndarray) -> np.ndarray:
    """Field [..., 3] of the loop-pair or cylinder source (without bias) at points ``p``."""
    d = p - sp.centre
    z = d @ sp.axis
    rv = d - z[..., None] * sp.axis
    rho = np.sqrt(np.sum(rv * rv, axis=-1))
    safe = np.where(rho > 0.0, rho, 1.0)
    rhat = np.where((rho > 0.0)[..., None], rv / safe[..., None], 0.0)
    if sp.kind == MAXWELL_EXACT:
        b_rho, b_z = laws.maxwell_pair_field(rho, z, sp.size, sp.half_length, sp.strength)
    else:
        near = np.abs(rho - sp.size) < RIM_OFFSET * sp.size
        rho_e = np.where(near, sp.size * (1.0 + RIM_OFFSET), rho)
        b_rho, b_z = laws.cylinder_magnet_field(rho_e, z, sp.size, sp.half_length, sp.strength)
    return b_rho[..., None] * rhat + b_z[..., None] * sp.axis


def field_gradient_ref(sp: SourceParams, points) -> tuple[np.ndarray, np.ndarray]:
    """NumPy reference of :func:`field_gradient`: ``(B [..., 3] T, G [..., 3, 3] T/m)`` at
    ``points`` [..., 3] (m), ``G_ij = ∂B_i/∂x_j``."""
    p = np.asarray(points, dtype=float)
    shape = p.shape[:-1]
    if sp.kind in (STATIC, MAXWELL_LINEAR):
        b = sp.bias + (p - sp.centre) @ sp.tensor.T
        return b, np.broadcast_to(sp.tensor, shape + (3, 3)).copy()
    if sp.kind == SPHERE:
        m = sp.strength * 4.0 / 3.0 * math.pi * sp.size**3 * sp.axis
        d = p - sp.centre
        r = np.sqrt(np.sum(d * d, axis=-1))
        rh = d / r[..., None]
        m_r = rh @ m
        c_r, c_m = laws.dipole_field_coeffs(r, m_r)
        b = sp.bias + c_r[..., None] * rh + c_m[..., None] * m
        c, cm = laws.dipole_gradient_coeffs(r, m_r)
        eye = np.eye(3)
        rr = rh[..., :, None] * rh[..., None, :]
        g = (cm[..., None, None] * (eye - 5.0 * rr)
             + c[..., None, None] * (m[:, None] * rh[..., None, :] + rh[..., :, None] * m[None, :]))
        return b, g
    b = sp.bias + _axisymmetric_ref(sp, p)
    h = GRADIENT_STEP * sp.size
    g = np.empty(shape + (3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        g[..., :, j] = (_axisymmetric_ref(sp, p + e) - _axisymmetric_ref(sp, p - e)) / (2.0 * h)
    return b, g


def bead_force_ref(b, g, saturation_moment: float, moment_coefficient: float | None) -> np.ndarray:
    """Force [N] ``|m| ∇|B|`` from the field ``b`` [..., 3] and gradient ``g`` [..., 3, 3]
    (NumPy; :func:`mrinav.laws.aligned_moment_force`)."""
    bn = np.sqrt(np.sum(b * b, axis=-1))
    m = (np.full_like(bn, saturation_moment) if moment_coefficient is None
         else laws.capped_linear_moment(bn, moment_coefficient, saturation_moment))
    gtb = np.einsum("...ij,...i->...j", g, b)
    return laws.aligned_moment_force(m[..., None], bn[..., None], gtb)


# ---------------------------------------------------------------------------------------
# Field and gradient: compiled kernel
# ---------------------------------------------------------------------------------------

_loop = jit_law(laws.current_loop_field)
_cyl = jit_law(laws.cylinder_magnet_field)
_dip_field = jit_law(laws.dipole_field_coeffs)
_dip_grad = jit_law(laws.dipole_gradient_coeffs)


@njit
def _axisym_at(sp, x0, x1, x2):
    """Field ``(B_0, B_1, B_2)`` of the loop-pair or cylinder source (no bias) at (x0, x1, x2)."""
    d0, d1, d2 = x0 - sp.centre[0], x1 - sp.centre[1], x2 - sp.centre[2]
    z = d0 * sp.axis[0] + d1 * sp.axis[1] + d2 * sp.axis[2]
    r0, r1, r2 = d0 - z * sp.axis[0], d1 - z * sp.axis[1], d2 - z * sp.axis[2]
    rho = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if sp.kind == MAXWELL_EXACT:
        bp_r, bp_z = _loop(rho, z - sp.half_length, sp.size, sp.strength)
        bm_r, bm_z = _loop(rho, z + sp.half_length, sp.size, sp.strength)
        b_rho, b_z = bp_r - bm_r, bp_z - bm_z
    else:
        rho_e = sp.size * (1.0 + RIM_OFFSET) if abs(rho - sp.size) < RIM_OFFSET * sp.size else rho
        b_rho, b_z = _cyl(rho_e, z, sp.size, sp.half_length, sp.strength)
    if rho > 0.0:
        return (b_rho * r0 / rho + b_z * sp.axis[0], b_rho * r1 / rho + b_z * sp.axis[1],
                b_rho * r2 / rho + b_z * sp.axis[2])
    return b_z * sp.axis[0], b_z * sp.axis[1], b_z * sp.axis[2]


@njit
def field_gradient_at(sp, x0, x1, x2):
    """Field and gradient of source ``sp`` (:class:`SourceParams`) at the point (x0, x1, x2) [m]
    as one tuple ``(B_0, B_1, B_2, G_00, G_01, …, G_22)`` [T, T/m] (row-major ``G_ij =
    ∂B_i/∂x_j``; scalars only, no array: callable from the navigation kernels)."""
    r = _field_gradient_raw(sp, x0, x1, x2)
    return (r[0] + sp.bias[0], r[1] + sp.bias[1], r[2] + sp.bias[2], r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10],
            r[11])


@njit
def _field_gradient_raw(sp, x0, x1, x2):
    """:func:`field_gradient_at` without the source's bias field."""
    kind = sp.kind
    x = (x0, x1, x2)
    if kind == STATIC or kind == MAXWELL_LINEAR:
        t = sp.tensor
        b = (t[0, 0] * (x0 - sp.centre[0]) + t[0, 1] * (x1 - sp.centre[1]) + t[0, 2] * (x2 - sp.centre[2]),
             t[1, 0] * (x0 - sp.centre[0]) + t[1, 1] * (x1 - sp.centre[1]) + t[1, 2] * (x2 - sp.centre[2]),
             t[2, 0] * (x0 - sp.centre[0]) + t[2, 1] * (x1 - sp.centre[1]) + t[2, 2] * (x2 - sp.centre[2]))
        return (b[0], b[1], b[2], t[0, 0], t[0, 1], t[0, 2], t[1, 0], t[1, 1], t[1, 2], t[2, 0], t[2, 1], t[2, 2])
    if kind == SPHERE:
        ms = sp.strength * 4.0 / 3.0 * math.pi * sp.size * sp.size * sp.size
        d0, d1, d2 = x[0] - sp.centre[0], x[1] - sp.centre[1], x[2] - sp.centre[2]
        r = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        rh = (d0 / r, d1 / r, d2 / r)
        m_r = ms * (rh[0] * sp.axis[0] + rh[1] * sp.axis[1] + rh[2] * sp.axis[2])
        c_r, c_m = _dip_field(r, m_r)
        c, cm = _dip_grad(r, m_r)
        a = sp.axis
        return (c_r * rh[0] + c_m * ms * a[0], c_r * rh[1] + c_m * ms * a[1], c_r * rh[2] + c_m * ms * a[2],
                cm * (1.0 - 5.0 * rh[0] * rh[0]) + c * ms * (a[0] * rh[0] + rh[0] * a[0]),
                cm * (0.0 - 5.0 * rh[0] * rh[1]) + c * ms * (a[0] * rh[1] + rh[0] * a[1]),
                cm * (0.0 - 5.0 * rh[0] * rh[2]) + c * ms * (a[0] * rh[2] + rh[0] * a[2]),
                cm * (0.0 - 5.0 * rh[1] * rh[0]) + c * ms * (a[1] * rh[0] + rh[1] * a[0]),
                cm * (1.0 - 5.0 * rh[1] * rh[1]) + c * ms * (a[1] * rh[1] + rh[1] * a[1]),
                cm * (0.0 - 5.0 * rh[1] * rh[2]) + c * ms * (a[1] * rh[2] + rh[1] * a[2]),
                cm * (0.0 - 5.0 * rh[2] * rh[0]) + c * ms * (a[2] * rh[0] + rh[2] * a[0]),
                cm * (0.0 - 5.0 * rh[2] * rh[1]) + c * ms * (a[2] * rh[1] + rh[2] * a[1]),
                cm * (1.0 - 5.0 * rh[2] * rh[2]) + c * ms * (a[2] * rh[2] + rh[2] * a[2]))
    b = _axisym_at(sp, x0, x1, x2)
    h = GRADIENT_STEP * sp.size
    p0, p1, p2 = _axisym_at(sp, x0 + h, x1, x2)
    m0, m1, m2 = _axisym_at(sp, x0 - h, x1, x2)
    q0, q1, q2 = _axisym_at(sp, x0, x1 + h, x2)
    n0, n1, n2 = _axisym_at(sp, x0, x1 - h, x2)
    s0, s1, s2 = _axisym_at(sp, x0, x1, x2 + h)
    t0, t1, t2 = _axisym_at(sp, x0, x1, x2 - h)
    e = 2.0 * h
    return (b[0], b[1], b[2],
            (p0 - m0) / e, (q0 - n0) / e, (s0 - t0) / e,
            (p1 - m1) / e, (q1 - n1) / e, (s1 - t1) / e,
            (p2 - m2) / e, (q2 - n2) / e, (s2 - t2) / e)


@njit
def field_gradient(sp, x, b, g):
    """Field ``b [3]`` [T] and gradient ``g [3, 3]`` [T/m] of source ``sp`` (:class:`SourceParams`)
    at the point ``x [3]`` [m] (:func:`field_gradient_at` into arrays). The kernel of
    :func:`field_gradient_ref`."""
    r = field_gradient_at(sp, x[0], x[1], x[2])
    for i in range(3):
        b[i] = r[i]
        for j in range(3):
            g[i, j] = r[3 + 3 * i + j]


def clear_of(sp, x, clearance):
    """Whether a sphere of radius ``clearance`` [m] at ``x [3]`` [m] stays clear of the body of
    source ``sp`` (:class:`SourceParams`): outside a magnet, off a coil winding (scalar
    arithmetic: runs in Python and compiled, :data:`clear_of_kernel`)."""
    if sp.kind == STATIC or sp.kind == MAXWELL_LINEAR:
        return True
    d0, d1, d2 = x[0] - sp.centre[0], x[1] - sp.centre[1], x[2] - sp.centre[2]
    z = d0 * sp.axis[0] + d1 * sp.axis[1] + d2 * sp.axis[2]
    r0, r1, r2 = d0 - z * sp.axis[0], d1 - z * sp.axis[1], d2 - z * sp.axis[2]
    rho = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if sp.kind == SPHERE:
        return math.sqrt(rho * rho + z * z) >= sp.size + clearance
    if sp.kind == CYLINDER:
        dr = max(rho - sp.size, 0.0)
        dz = max(abs(z) - sp.half_length, 0.0)
        return math.sqrt(dr * dr + dz * dz) >= clearance
    return (math.hypot(rho - sp.size, z - sp.half_length) >= clearance
            and math.hypot(rho - sp.size, z + sp.half_length) >= clearance)


clear_of_kernel = njit(clear_of)

_capped = jit_law(laws.capped_linear_moment)
_aligned = jit_law(laws.aligned_moment_force)


@njit
def bead_force_at(r, saturation_moment, moment_coefficient):
    """Force ``(F_0, F_1, F_2)`` [N] ``|m| ∇|B|`` from a :func:`field_gradient_at` tuple ``r``
    (``moment_coefficient`` ≤ 0: always saturated; scalars only)."""
    bn = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    m = saturation_moment if moment_coefficient <= 0.0 else _capped(bn, moment_coefficient, saturation_moment)
    return (_aligned(m, bn, r[3] * r[0] + r[6] * r[1] + r[9] * r[2]),
            _aligned(m, bn, r[4] * r[0] + r[7] * r[1] + r[10] * r[2]),
            _aligned(m, bn, r[5] * r[0] + r[8] * r[1] + r[11] * r[2]))


@njit
def bead_force(b, g, saturation_moment, moment_coefficient, out):
    """Force ``out [3]`` [N] ``|m| ∇|B|`` from ``b [3]``, ``g [3, 3]`` (kernel of
    :func:`bead_force_ref`; ``moment_coefficient`` ≤ 0: always saturated)."""
    r = (b[0], b[1], b[2], g[0, 0], g[0, 1], g[0, 2], g[1, 0], g[1, 1], g[1, 2], g[2, 0], g[2, 1], g[2, 2])
    f = bead_force_at(r, saturation_moment, moment_coefficient)
    out[0], out[1], out[2] = f[0], f[1], f[2]

# ---------------------------------------------------------------------------------------
# A source as the v1 navigation motion's force (mrinav.nav.dynamics_v1)
# ---------------------------------------------------------------------------------------


class NavSource(NamedTuple):
    """A source whose gradient varies in space, as the v1 motion's force reads it
    (:func:`nav_source`; :data:`NO_SOURCE`: none, the uniform commanded gradient alone). Flat
    (numbers and arrays, no nested record) so that :class:`mrinav.nav.dynamics.Phys` carries
    the same fields into every kernel, the parallel drivers' ``prange`` included.

    The field at a body at ``x`` (a 2-D tree's plane is ``z = 0``) is ``B = bias + s B_src(x)``
    and the force ``|m| ∇|B|`` (:func:`source_force`), with ``|m| = min(c |B|, M_s V_m)`` and
    ``c = M_s V_m / B_sat``. A commanded source (``source_axis_index`` ≥ 0, a coil pair) scales
    with the command, ``s = scale · g_axis(t)`` (``g`` the played gradient, ``scale = ±1/G_c``),
    and replaces the uniform force ``M_s V_m g``; a held source (``source_axis_index = −1``, a
    permanent magnet) has ``s = scale = 1`` and adds its force to the uniform commanded one."""

    source_kind: int = -1                   #: STATIC … CYLINDER of :class:`SourceParams`; −1: no source
    source_axis_index: int = -1             #: the command axis that scales the source; −1: held
    source_scale: float = 0.0               #: s per unit of that axis' played gradient [m/T] (held: s)
    source_saturation_field: float = 0.0    #: |B| at which the linear moment saturates [T] (0: always saturated)
    source_size: float = 0.0                #: coil or magnet radius [m]
    source_half_length: float = 0.0         #: half-separation (pair) or half-length (cylinder) [m]
    source_strength: float = 0.0            #: ampere-turns (pair) or magnetisation (magnet) [A, A/m]
    source_centre: np.ndarray = np.zeros(3)                 #: [3] centre [m]
    source_axis: np.ndarray = np.array([0.0, 0.0, 1.0])     #: [3] unit axis [-]
    source_bias: np.ndarray = np.zeros(3)                   #: [3] uniform field at the bodies [T]
    source_tensor: np.ndarray = np.zeros((3, 3))            #: [3, 3] constant gradient (linear pair) [T/m]


#: No source varying in space: the v1 force is the uniform ``M_s V_m g`` (every registered id).
NO_SOURCE = NavSource()


def saturation_field(bodies) -> float:
    """The field [T] above which navigation bodies' moment is saturated: the magnetic volume
    as one soft sphere in the high-permeability limit of Eq. 12 (``K = 1``: ``c = (4π/μ0) a_m³
    = 3 V_m/μ0``, :func:`mrinav.laws.induced_moment_coefficient`) reaches ``M_s V_m`` at
    ``μ0 M_s/3`` (0.2 T for magnetite). Every body must share ``M_s``."""
    ms = {float(b.saturation_magnetization) for b in bodies}
    if len(ms) != 1:
        raise ConfigError("bodies: a field source needs one saturation_magnetization for every body")
    b = bodies[0]
    a_m = (3.0 * float(b.magnetic_volume) / (4.0 * math.pi)) ** (1.0 / 3.0)
    return float(b.moment / laws.induced_moment_coefficient(1.0, a_m))


def nav_source(rec, bodies, dim: int, held: bool, bias=None) -> NavSource:
    """The :class:`NavSource` of a :class:`MaxwellPair` or :class:`PermanentMagnet` for
    navigation ``bodies`` in a ``dim``-D tree. ``held`` False: a pair commanded along its axis
    (a coordinate axis of the tree), ``held`` True: the field at full strength beside the
    commanded gradient. ``bias`` [3] the uniform field at the bodies [T] (default the record's
    ``bias_field``)."""
    if not isinstance(rec, (MaxwellPair, PermanentMagnet)):
        raise ConfigError(f"source kind {type(rec).__name__!r}: a field source is a MaxwellPair or a PermanentMagnet")
    sp = rec.params()
    b = np.asarray(rec.bias_field if bias is None else bias, dtype=float).copy()
    axis = _unit(rec.axis)
    if held:
        ax, scale = -1, 1.0
    else:
        if not isinstance(rec, MaxwellPair):
            raise ConfigError(f"source kind {type(rec).__name__!r}: only a Maxwell pair is commanded (a permanent "
                              "magnet is held: give it as held_source)")
        hits = [k for k in range(dim) if abs(abs(axis[k]) - 1.0) <= 1e-12]
        if not hits:
            raise ConfigError(f"axis = {tuple(rec.axis)}: a commanded Maxwell pair's axis must be a coordinate axis "
                              f"of the {dim}-D tree")
        ax = hits[0]
        scale = float(np.sign(axis[ax]) / rec.centre_gradient)
    return NavSource(source_kind=int(sp.kind), source_axis_index=int(ax), source_scale=float(scale),
                     source_saturation_field=saturation_field(bodies), source_size=float(sp.size),
                     source_half_length=float(sp.half_length), source_strength=float(sp.strength),
                     source_centre=np.ascontiguousarray(sp.centre, dtype=float),
                     source_axis=np.ascontiguousarray(sp.axis, dtype=float), source_bias=np.ascontiguousarray(b),
                     source_tensor=np.ascontiguousarray(sp.tensor, dtype=float))


def _source_params(ns) -> SourceParams:
    """The :class:`SourceParams` of a :class:`NavSource`'s fields (no bias: added by the caller)."""
    return SourceParams(ns.source_kind, ns.source_centre, ns.source_axis, _ZERO3, ns.source_tensor, ns.source_size,
                        ns.source_half_length, ns.source_strength)


_ZERO3 = np.zeros(3)


def source_force_ref(ns, x, g, saturation_moment) -> np.ndarray:
    """NumPy twin of :func:`source_force`: the force [N] (``dim`` components) on a body of
    moment ``saturation_moment`` [A·m²] at ``x [dim]`` [m] under the played gradient ``g [dim]``
    [T/m]; ``ns`` a :class:`NavSource` or a record with its fields (:class:`mrinav.nav.dynamics.Phys`)."""
    dim = len(x)
    s = ns.source_scale * g[ns.source_axis_index] if ns.source_axis_index >= 0 else ns.source_scale
    p = np.zeros(3)
    p[:dim] = x
    b_src, g_src = field_gradient_ref(_source_params(ns), p)
    b = ns.source_bias + s * b_src
    bs = ns.source_saturation_field
    f = bead_force_ref(b, s * g_src, saturation_moment, saturation_moment / bs if bs > 0.0 else None)
    return f[:dim]


@njit
def source_force(ns, x0, x1, x2, g_axis, saturation_moment):
    """Force ``(F_0, F_1, F_2)`` [N] of source ``ns`` (:class:`NavSource` fields; a
    :class:`mrinav.nav.dynamics.Phys` has them) on a body of moment ``saturation_moment``
    [A·m²] at ``(x0, x1, x2)`` [m], ``g_axis`` the played gradient on the command axis [T/m]
    (unused for a held source): ``|m| ∇|B|`` of ``B = bias + s B_src`` (scalars only: callable
    from the navigation kernels; twin :func:`source_force_ref`)."""
    s = ns.source_scale * g_axis if ns.source_axis_index >= 0 else ns.source_scale
    sp = SourceParams(ns.source_kind, ns.source_centre, ns.source_axis, ns.source_bias, ns.source_tensor,
                      ns.source_size, ns.source_half_length, ns.source_strength)
    r = _field_gradient_raw(sp, x0, x1, x2)
    bias = ns.source_bias
    t = (bias[0] + s * r[0], bias[1] + s * r[1], bias[2] + s * r[2],
         s * r[3], s * r[4], s * r[5], s * r[6], s * r[7], s * r[8], s * r[9], s * r[10], s * r[11])
    bs = ns.source_saturation_field
    return bead_force_at(t, saturation_moment, saturation_moment / bs if bs > 0.0 else 0.0)
