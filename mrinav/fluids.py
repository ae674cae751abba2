"""Carrier fluids of in-vitro and in-vivo experiments: water, glycerol–water mixtures, plasma,
whole blood.

Every fluid is a :class:`mrinav.constants.Fluid` (viscosity η [Pa·s], density ρ_f [kg/m³]);
:func:`fluid` builds one from a name, a record or a dict, so scenarios, scenes and the command
line accept the same spellings.

Correlations (temperature ``T`` in °C inside the formulas, taken in K at the interface):

- **Water viscosity** — Cheng (2008), "Formula for the viscosity of a glycerol–water
  mixture", Ind. Eng. Chem. Res. 47, 3285: ``η_w = 1.790 exp((−1230 − T) T / (36100 + 360 T))``
  mPa·s (0–100 °C; 1.0049 mPa·s at 20 °C against the IAPWS value 1.0016).
- **Glycerol viscosity** — the same paper: ``η_g = 12100 exp((−1233 + T) T / (9900 + 70 T))``
  mPa·s.
- **Mixture viscosity** — the same paper: ``η = η_w^α η_g^(1−α)`` with
  ``α = 1 − c_m + a b c_m (1 − c_m) / (a c_m + b (1 − c_m))``, ``a = 0.705 − 0.0017 T``,
  ``b = (4.9 + 0.036 T) a^2.5`` and ``c_m`` the glycerol mass fraction. Cheng reports it within
  a few per cent of the tables of Segur & Oberstar (1951) over 0–100 °C and 0–100 wt%.
- **Densities** — Volk & Kähler (2018), "Density model for aqueous glycerol solutions",
  Exp. Fluids 59:75: ``ρ_w = 1000 (1 − |(T − 3.98)/615|^1.71)``, ``ρ_g = 1273 − 0.612 T``,
  the ideal (volume-additive) mixture ``1/ρ_id = c_m/ρ_g + (1 − c_m)/ρ_w`` times the
  contraction factor ``κ = 1 + A sin(c_m^1.31 π)^0.81`` with
  ``A = 1.78e-6 T² − 1.82e-4 T + 1.41e-2``.
- **Plasma** and **whole blood** — the presets of :mod:`mrinav.constants` (their sources are
  given there): plasma 1.2 mPa·s, 1025 kg/m³; blood 3.5 mPa·s, 1050 kg/m³ (Newtonian
  approximations at 37 °C; blood's apparent viscosity depends on tube diameter and shear rate).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from mrinav.config import ConfigError, option_spec, parse_quantity
from mrinav.constants import BLOOD, PLASMA, Fluid

#: 0 °C [K].
ZERO_CELSIUS = 273.15
#: Range of the Cheng (2008) and Volk & Kähler (2018) correlations [K].
TEMPERATURE_RANGE = (ZERO_CELSIUS, ZERO_CELSIUS + 100.0)
#: Room temperature, the default of the water and glycerol–water fluids [K].
ROOM_TEMPERATURE = ZERO_CELSIUS + 20.0

#: Names :func:`fluid` accepts.
FLUID_NAMES = ("blood", "plasma", "water", "glycerol_water")


def _celsius(temperature: float) -> float:
    lo, hi = TEMPERATURE_RANGE
    if not (isinstance(temperature, (int, float)) and math.isfinite(temperature) and lo <= temperature <= hi):
        raise ConfigError(f"temperature = {temperature!r} K: allowed range [{lo:g}, {hi:g}] K (0–100 °C, "
                          "the range of the viscosity and density correlations)")
    return float(temperature) - ZERO_CELSIUS


def _fraction(mass_fraction: float) -> float:
    if not (isinstance(mass_fraction, (int, float)) and math.isfinite(mass_fraction)
            and 0.0 <= mass_fraction <= 1.0):
        raise ConfigError(f"mass_fraction = {mass_fraction!r}: allowed range [0, 1] (glycerol mass fraction)")
    return float(mass_fraction)


def water_viscosity(temperature: float = ROOM_TEMPERATURE) -> float:
    """Dynamic viscosity of water [Pa·s] at ``temperature`` [K] (Cheng 2008)."""
    t = _celsius(temperature)
    return 1.790e-3 * math.exp((-1230.0 - t) * t / (36100.0 + 360.0 * t))


def glycerol_viscosity(temperature: float = ROOM_TEMPERATURE) -> float:
    """Dynamic viscosity of pure glycerol [Pa·s] at ``temperature`` [K] (Cheng 2008)."""
    t = _celsius(temperature)
    return 12100e-3 * math.exp((-1233.0 + t) * t / (9900.0 + 70.0 * t))


def water_density(temperature: float = ROOM_TEMPERATURE) -> float:
    """Density of water [kg/m³] at ``temperature`` [K] (Volk & Kähler 2018)."""
    t = _celsius(temperature)
    return 1000.0 * (1.0 - abs((t - 3.98) / 615.0) ** 1.71)


def glycerol_density(temperature: float = ROOM_TEMPERATURE) -> float:
    """Density of pure glycerol [kg/m³] at ``temperature`` [K] (Volk & Kähler 2018)."""
    return 1273.0 - 0.612 * _celsius(temperature)


def glycerol_water_viscosity(mass_fraction: float, temperature: float = ROOM_TEMPERATURE) -> float:
    """Dynamic viscosity [Pa·s] of a glycerol–water mixture of glycerol ``mass_fraction`` [-]
    at ``temperature`` [K] (Cheng 2008)."""
    cm, t = _fraction(mass_fraction), _celsius(temperature)
    a = 0.705 - 0.0017 * t
    b = (4.9 + 0.036 * t) * a ** 2.5
    den = a * cm + b * (1.0 - cm)
    alpha = 1.0 - cm + (a * b * cm * (1.0 - cm) / den if den > 0.0 else 0.0)
    return water_viscosity(temperature) ** alpha * glycerol_viscosity(temperature) ** (1.0 - alpha)


def glycerol_water_density(mass_fraction: float, temperature: float = ROOM_TEMPERATURE) -> float:
    """Density [kg/m³] of a glycerol–water mixture of glycerol ``mass_fraction`` [-] at
    ``temperature`` [K] (Volk & Kähler 2018)."""
    cm, t = _fraction(mass_fraction), _celsius(temperature)
    ideal = 1.0 / (cm / glycerol_density(temperature) + (1.0 - cm) / water_density(temperature))
    amp = 1.78e-6 * t * t - 1.82e-4 * t + 1.41e-2
    kappa = 1.0 + amp * math.sin(cm ** 1.31 * math.pi) ** 0.81
    return kappa * ideal


def water(temperature: float = ROOM_TEMPERATURE) -> Fluid:
    """Water at ``temperature`` [K]."""
    return Fluid(name="water", viscosity=water_viscosity(temperature), density=water_density(temperature))


def glycerol_water(mass_fraction: float, temperature: float = ROOM_TEMPERATURE) -> Fluid:
    """A glycerol–water mixture of glycerol ``mass_fraction`` [-] at ``temperature`` [K]."""
    return Fluid(name=f"glycerol_water_{mass_fraction:g}",
                 viscosity=glycerol_water_viscosity(mass_fraction, temperature),
                 density=glycerol_water_density(mass_fraction, temperature))


def _temperature(value) -> float:
    try:
        return float(parse_quantity(value, "K"))
    except (TypeError, ValueError) as e:
        raise ConfigError(f"temperature = {value!r}: {e} (a temperature, e.g. 293.15, '293.15 K' or '20 degC')") from None


def fluid(spec: str | Fluid | Mapping | None = None) -> Fluid:
    """A :class:`~mrinav.constants.Fluid` from a name, a record or a dict.

    - ``None`` or ``"blood"``: whole blood; ``"plasma"``: plasma (37 °C presets);
    - ``"water"``: water at 20 °C; ``"glycerol_water"`` needs a dict;
    - a dict ``{"name": "water" | "glycerol_water", "temperature": 293.15 | "20 degC",
      "mass_fraction": 0.6}`` (mass fraction of glycerol [-], only for ``glycerol_water``), or
      ``{"name": ..., "viscosity": "1 mPa s", "density": "1000 kg/m3"}`` for any other Newtonian
      fluid (both values required);
    - a :class:`~mrinav.constants.Fluid` passes through.

    Unknown names or keys raise :class:`~mrinav.config.ConfigError` in one line naming them.
    """
    if spec is None:
        return BLOOD
    if isinstance(spec, Fluid):
        return spec
    if isinstance(spec, str):
        if spec == "glycerol_water":
            raise ConfigError("fluid 'glycerol_water': mass_fraction (glycerol, [0, 1]) is required (a dict, or "
                              "'glycerol_water,mass_fraction=0.6' on the command line)")
        presets = {"blood": BLOOD, "plasma": PLASMA, "water": None}
        if spec not in presets:
            raise ConfigError(f"fluid = {spec!r}: allowed {', '.join(FLUID_NAMES)} (glycerol_water as a dict "
                              "with mass_fraction), a Fluid record or a dict")
        return water() if spec == "water" else presets[spec]
    if not isinstance(spec, Mapping):
        raise ConfigError(f"fluid = {spec!r}: expected a name, a Fluid record or a dict")
    d = dict(spec)
    name = d.pop("name", None)
    if not isinstance(name, str) or not name:
        raise ConfigError("fluid: a dict needs a 'name'")
    if name in ("water", "glycerol_water"):
        allowed = {"temperature"} | ({"mass_fraction"} if name == "glycerol_water" else set())
        extra = sorted(set(d) - allowed)
        if extra:
            raise ConfigError(f"fluid {name!r}: unknown key {extra[0]!r} (allowed: {', '.join(sorted(allowed))})")
        temp = _temperature(d["temperature"]) if "temperature" in d else ROOM_TEMPERATURE
        if name == "water":
            return water(temp)
        if "mass_fraction" not in d:
            raise ConfigError("fluid 'glycerol_water': mass_fraction (glycerol, [0, 1]) is required")
        mf = d["mass_fraction"]
        try:
            mf = float(parse_quantity(mf, "-")) if isinstance(mf, str) else mf
        except (TypeError, ValueError) as e:
            raise ConfigError(f"mass_fraction = {d['mass_fraction']!r}: {e} (allowed range [0, 1])") from None
        return glycerol_water(mf, temp)
    if name in ("blood", "plasma") and not d:
        return fluid(name)
    extra = sorted(set(d) - {"viscosity", "density"})
    if extra or set(d) != {"viscosity", "density"}:
        raise ConfigError(f"fluid {name!r}: give exactly 'viscosity' [Pa·s] and 'density' [kg/m³]"
                          + (f" (unknown key {extra[0]!r})" if extra else ""))
    try:
        eta = float(parse_quantity(d["viscosity"], "Pa*s"))
        rho = float(parse_quantity(d["density"], "kg/m^3"))
    except (TypeError, ValueError) as e:
        raise ConfigError(f"fluid {name!r}: {e}") from None
    if not (math.isfinite(eta) and 0.0 < eta <= 10.0):
        raise ConfigError(f"fluid {name!r}: viscosity = {eta!r} Pa·s: allowed range (0, 10] Pa·s")
    if not (math.isfinite(rho) and 0.0 < rho <= 2e4):
        raise ConfigError(f"fluid {name!r}: density = {rho!r} kg/m³: allowed range (0, 2e4] kg/m³")
    return Fluid(name=name, viscosity=eta, density=rho)


#: Help text of the command line's ``--fluid`` option (:func:`fluid_option`).
FLUID_OPTION_HELP = ("carrier fluid: blood (the default), plasma, water (20 °C), "
                     "'glycerol_water,mass_fraction=0.6,temperature=20 degC', "
                     "'water,temperature=37 degC', 'NAME,viscosity=1 mPa s,density=1000 kg/m3', "
                     "or the same as a JSON dict (mrinav.fluids.fluid); units are accepted on every value")


def fluid_option(text: str | None, flag: str = "--fluid"):
    """The fluid of a command-line value: ``(spec, record)`` with ``spec`` what a scenario's
    ``fluid=`` takes and JSON can hold (None, a name or a dict) and ``record`` the validated
    :class:`~mrinav.constants.Fluid` (None for None: the scenario's own fluid).

    ``text``: a name (``water``), ``NAME,key=value,...`` (values are numbers or quantities with
    units: ``glycerol_water,mass_fraction=60 %,temperature=20 degC``) or a JSON dict. Errors are
    one line starting with ``flag`` and naming the field and its allowed range.
    """
    if text is None:
        return None, None
    spec = option_spec(text, flag, "name")
    try:
        return spec, fluid(spec)
    except ConfigError as e:
        raise ConfigError(f"{flag} {text!r}: {e}") from None


def fluid_summary(f: Fluid) -> dict:
    """A fluid as the commands' JSON records it: ``name``, ``viscosity_pa_s``, ``density_kg_m3``."""
    return {"name": f.name, "viscosity_pa_s": float(f.viscosity), "density_kg_m3": float(f.density)}
