"""Typed, validated configuration records.

Every configuration in mrinav is a :class:`Record` (a frozen pydantic model with a
docstring on each field). Records load from TOML files, from dicts and from keyword
arguments, through :func:`load`. Validation failures raise :class:`ConfigError` whose
message is one line that names the field, the value and the allowed range, or, for an
unknown key, the closest known key.

Quantities are SI. In TOML files a number may also be written as a string with an explicit
unit, e.g. ``gradient = "45 mT/m"`` or ``radius = "200 nm"``; see :func:`parse_quantity`.
Units are read by pint, and a unit of the wrong dimension (``radius = "100 nT"``) is refused
with a message naming the field's unit, the one its docstring names (``[m]``).
"""

from __future__ import annotations

import difflib
import functools
import re
import tomllib
import typing
from pathlib import Path
from typing import Annotated, Any, ClassVar, Mapping, TypeVar

from pydantic import BaseModel, BeforeValidator, ConfigDict, ValidationError, model_validator
from pydantic_core import PydanticCustomError

__all__ = ["Record", "ConfigError", "load", "load_toml", "parse_quantity", "Quantity", "QUANTITY", "doc_unit",
           "quantity_units"]


class ConfigError(ValueError):
    """A configuration value is invalid. ``str(err)`` is a single line naming the field."""


# ---------------------------------------------------------------------------------------
# Units
# ---------------------------------------------------------------------------------------

_NUM_UNIT = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")
_DOC_UNIT = re.compile(r"\[([^\[\]]+)\]")
_SUPERSCRIPTS = str.maketrans({"²": "**2", "³": "**3", "⁻": "**-", "¹": "1"})


class _QuantityMarker:
    """Marks an annotation as a quantity: a :class:`Record` converts ``"<number> <unit>"``
    strings given for it to the unit its field docstring names (``[m]``, ``[T/m]`` …),
    refusing a unit of another dimension."""

    def __repr__(self) -> str:
        return "QUANTITY"


#: Put in an ``Annotated[...]`` to make the field a quantity (see :data:`Quantity`).
QUANTITY = _QuantityMarker()


@functools.lru_cache(maxsize=1)
def _ureg():
    """The unit registry (pint), built on first use (importing pint costs ~0.3 s)."""
    import pint

    ureg = pint.UnitRegistry(autoconvert_offset_to_baseunit=True)
    ureg.define("emu = 1e-3 * ampere * meter ** 2")   # CGS magnetic moment (emu/g = A m²/kg)
    return ureg


def _pint_expr(unit: str) -> str:
    """A unit as written in mrinav (``kg/m3``, ``mPa·s``, ``m²/s³``, ``T/(m s)``, ``%``, ``-``)
    in pint's syntax."""
    u = unit.strip().replace("·", " ").replace("^", "**").translate(_SUPERSCRIPTS)
    u = re.sub(r"(?<=[A-Za-zµμ])(\d+)", r"**\1", u)   # m3 → m**3
    u = u.replace("%", "percent")
    return "dimensionless" if u in ("", "-", "1") else u


@functools.lru_cache(maxsize=512)
def _units(unit: str):
    """pint units of ``unit`` (ValueError naming it if pint does not know it)."""
    try:
        return _ureg().parse_units(_pint_expr(unit))
    except Exception:   # pint raises UndefinedUnitError, DefinitionSyntaxError, AssertionError …
        raise ValueError(f"unknown unit {unit!r}") from None


#: Names of the dimensions mrinav's fields have (for messages), by a unit of each.
_DIMENSION_NAMES = {
    "m": "length", "s": "time", "kg": "mass", "K": "temperature", "A": "current", "T": "magnetic flux density",
    "T/m": "field gradient", "T/m/s": "gradient slew rate", "Pa": "pressure", "Pa s": "viscosity",
    "kg/m**3": "density", "A/m": "magnetisation", "J": "energy", "N": "force", "1/s": "rate or frequency",
    "m/s": "speed", "m/s**2": "acceleration", "m**2": "area", "m**3": "volume", "m**2/s**3": "m²/s³",
    "A m**2/kg": "specific magnetisation", "-": "pure number",
}


@functools.lru_cache(maxsize=256)
def _dimension_text(units) -> str:
    dim = units.dimensionality
    for ref, name in _DIMENSION_NAMES.items():
        if _units(ref).dimensionality == dim:
            return name
    return str(dim)


def _expected(target: str) -> str:
    """``"a length: m"``, ``"a pure number (no unit, or %)"``."""
    if _pint_expr(target) == "dimensionless":
        return "a pure number (no unit, or %)"
    name = _dimension_text(_units(target))
    return f"{'an' if name[0] in 'aeiou' else 'a'} {name}: {target}"


@functools.lru_cache(maxsize=1024)
def _affine(unit: str, target: str) -> tuple[float, float]:
    """``(factor, offset)`` that convert a number in ``unit`` to ``target``: ``x·factor +
    offset`` (offset 0 but for offset scales such as °C). ValueError if the two differ in
    dimension, naming the expected unit. Factors that are a short decimal up to rounding
    (``g/cm3`` → 999.9999999999999) snap to it (1000.0)."""
    src, dst = _units(unit), _units(target)
    if src.dimensionality != dst.dimensionality:
        raise ValueError(f"{unit} is a unit of {_dimension_text(src)}; expected {_expected(target)}")
    Q = _ureg().Quantity
    offset = float(Q(0.0, src).to(dst).magnitude)
    f = float(Q(1.0, src).to(dst).magnitude) - offset
    r = float(f"{f:.15g}")
    if r != f and len(f"{r:.15g}".lstrip("-").replace(".", "").strip("0")) <= 6 and abs(r - f) <= 1e-14 * abs(f):
        f = r
    return f, offset


def parse_quantity(value: Any, unit: str | None = None) -> Any:
    """Convert ``"45 mT/m"``-style strings to floats; numbers pass through unchanged.

    Units are read by pint (any unit it knows, with prefixes: ``nm``, ``µm``, ``um``, ``ms``,
    ``mT``, ``GPa``, ``kHz``, ``T/m``, ``mT/m``, ``T/m/s``, ``T/(m s)``, ``cm/s``, ``Pa s``,
    ``mPa·s``, ``cP``, ``kA/m``, ``kg/m3``, ``g/cm^3``, ``emu/g``, ``deg``, ``%``, ``min``,
    ``h``, ``1/s``, ``s^-1`` …). With ``unit`` (the field's unit, e.g. ``"m"``) the value is
    converted to it and a unit of another dimension raises ``ValueError`` naming the
    expected one; without it the value is converted to SI base units (kg, m, s, A, K, rad).
    A bare number is taken as already in ``unit`` (SI).
    """
    if isinstance(value, str):
        m = _NUM_UNIT.match(value)
        if not m:
            raise ValueError(f"cannot read {value!r} as a number with a unit")
        number, u = float(m.group(1)), m.group(2)
        if not u:
            return number
        if unit is None:
            unit = str(_ureg().Quantity(1.0, _units(u)).to_base_units().units)
        factor, offset = _affine(u, unit)
        return number * factor + offset if offset else number * factor
    return value


def doc_unit(description: str | None) -> str | None:
    """The unit a field docstring names: its first ``[...]`` that is a unit (``[m]``,
    ``[T/m]``, ``[kg/m³]``, ``[-]`` for a pure number); None if there is none."""
    for m in _DOC_UNIT.finditer(description or ""):
        text = m.group(1).strip()
        if text in ("-", "1"):
            return "-"
        if re.fullmatch(r"[A-Za-zµμΩ°%·/*^()\s²³⁻¹0-9.-]+", text) and not re.search(r"\d\s*,|,", text):
            try:
                _units(text)
            except ValueError:
                continue
            return text
    return None


def _is_quantity(ann: Any) -> bool:
    if any(m is QUANTITY for m in getattr(ann, "__metadata__", ())):
        return True
    return any(_is_quantity(a) for a in typing.get_args(ann))


#: A float field that also accepts ``"<number> <unit>"`` strings, converted to the unit its
#: docstring names (a unit of another dimension is refused, naming the expected one).
Quantity = Annotated[float, BeforeValidator(parse_quantity), QUANTITY]
# (the SI value: every field unit is a coherent SI unit, so the base-unit conversion of
# :func:`parse_quantity` is the field's unit; tests/test_config.py checks this)


def _check_dimension(value: Any, unit: str, field: str) -> None:
    """Refuse a unit string in ``value`` (a string, or nested lists of them) whose dimension
    is not that of ``unit``; strings that are no number (``"auto"``) are left for the field's
    own validator, which converts the rest to SI."""
    if isinstance(value, str):
        if not _NUM_UNIT.match(value):
            return
        try:
            parse_quantity(value, unit)
        except ValueError as err:
            msg = str(err)
            if msg.startswith("unknown unit"):
                msg += f" (expected {_expected(unit)})"
            raise PydanticCustomError("quantity_unit", "{msg}", {"field": field, "msg": msg}) from None
    elif isinstance(value, (list, tuple)):
        for v in value:
            _check_dimension(v, unit, field)


# ---------------------------------------------------------------------------------------
# Records
# ---------------------------------------------------------------------------------------


class Record(BaseModel):
    """Base of all configuration records: frozen, unknown keys rejected, defaults checked."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True,
                              use_attribute_docstrings=True, arbitrary_types_allowed=False)

    #: Quantity fields of this record → the unit their docstring names (filled at class creation).
    __quantity_fields__: ClassVar[dict[str, str | None]] = {}

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        cls.__quantity_fields__ = {
            name: None for name, f in cls.model_fields.items()
            if _is_quantity(f.rebuild_annotation())}

    @model_validator(mode="before")
    @classmethod
    def _quantity_dimensions(cls, data: Any) -> Any:
        """Unit strings of quantity fields must have the dimension of the field's unit (the
        fields' own validators then convert them to SI)."""
        q = cls.__quantity_fields__
        if q and isinstance(data, dict):
            for name in q:
                v = data.get(name)
                if isinstance(v, (str, list, tuple)):
                    _check_dimension(v, _field_unit(cls, name), name)
        return data

    def with_(self, **changes: Any):
        """A validated copy with ``changes`` applied (nested dicts merge)."""
        data = _deep_merge(self.model_dump(), changes)
        return load(type(self), data)


R = TypeVar("R", bound=Record)


def _field_unit(cls: type[Record], name: str) -> str:
    unit = cls.__quantity_fields__.get(name)
    if unit is None:
        unit = doc_unit(cls.model_fields[name].description)
        if unit is None:
            raise TypeError(f"{cls.__name__}.{name}: a quantity field whose docstring names no unit "
                            "([m], [-] …)")
        cls.__quantity_fields__[name] = unit
    return unit


def quantity_units(cls: type[Record]) -> dict[str, str]:
    """Quantity fields of ``cls`` → their unit (as the docstring writes it)."""
    return {name: _field_unit(cls, name) for name in cls.__quantity_fields__}


def _deep_merge(base: dict, extra: Mapping) -> dict:
    out = dict(base)
    for k, v in extra.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def _model_at(model: type[BaseModel], loc: tuple) -> type[BaseModel] | None:
    """The record class that owns the field at ``loc[:-1]`` (for key suggestions)."""
    cur: Any = model
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        if not (isinstance(cur, type) and issubclass(cur, BaseModel)) or part not in cur.model_fields:
            return None
        ann = cur.model_fields[part].annotation
        cur = _first_model(ann)
    return cur if isinstance(cur, type) and issubclass(cur, BaseModel) else None


def _first_model(ann: Any) -> Any:
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for a in getattr(ann, "__args__", ()) or ():
        found = _first_model(a)
        if found is not None:
            return found
    return None


_RANGE_WORDS = {
    "greater_than": ">", "greater_than_equal": "≥", "less_than": "<", "less_than_equal": "≤",
}


def _describe_range(model: type[BaseModel] | None, name: str) -> str:
    if model is None or name not in model.model_fields:
        return ""
    field = model.model_fields[name]
    lo = hi = None
    lo_s = hi_s = ""
    for meta in field.metadata:
        for attr, sym in (("gt", "("), ("ge", "[")):
            if getattr(meta, attr, None) is not None:
                lo, lo_s = getattr(meta, attr), sym
        for attr, sym in (("lt", ")"), ("le", "]")):
            if getattr(meta, attr, None) is not None:
                hi, hi_s = getattr(meta, attr), sym
    if lo is None and hi is None:
        return ""
    lo_txt = f"{lo_s}{lo:g}" if lo is not None else "(-inf"
    hi_txt = f"{hi:g}{hi_s}" if hi is not None else "inf)"
    return f"{lo_txt}, {hi_txt}"


def format_validation_error(err: ValidationError, model: type[BaseModel], prefix: str = "") -> str:
    """One line for the first error of ``err``: field path, value, and what is allowed."""
    e = err.errors()[0]
    loc = tuple(e["loc"])
    path = ".".join(str(p) for p in loc)
    if prefix:
        path = f"{prefix}.{path}" if path else prefix
    kind = e["type"]
    if kind == "extra_forbidden":
        owner = _model_at(model, loc)
        known = list(owner.model_fields) if owner else []
        close = difflib.get_close_matches(str(loc[-1]), known, n=1, cutoff=0.0)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        where = ".".join(str(p) for p in loc[:-1]) or "top level"
        return f"unknown key {loc[-1]!r} in {where}{hint} (known keys: {', '.join(known)})"
    value = e.get("input")
    owner = _model_at(model, loc)
    rng = _describe_range(owner, str(loc[-1])) if loc else ""
    allowed = f"allowed range {rng}" if rng else e["msg"][:1].lower() + e["msg"][1:]
    if kind == "value_error":
        allowed = e["msg"].removeprefix("Value error, ")
    if kind in ("literal_error", "enum"):
        allowed = e["msg"].replace("Input should be", "allowed:")
    if kind == "missing":
        return f"{path}: required field missing"
    if kind == "quantity_unit":
        ctx = e.get("ctx") or {}
        path = ".".join(p for p in (path, str(ctx.get("field", ""))) if p)
        value = (value or {}).get(ctx.get("field")) if isinstance(value, dict) else value
        return f"{path} = {value!r}: {ctx.get('msg', e['msg'])}"
    return f"{path} = {value!r}: {allowed}"


def load(model: type[R], source: str | Path | Mapping | R | None = None, /, **overrides: Any) -> R:
    """Build a validated record from a TOML file, a dict or a record, plus keyword overrides.

    Parameters
    ----------
    model : Record subclass
    source : path, mapping, record or None
        A TOML file path, a mapping of fields, an existing record, or None for defaults.
    **overrides
        Fields that replace (or, for nested records given as dicts, merge into) the source.

    Raises
    ------
    ConfigError
        With a one-line message naming the offending field.
    """
    if source is None:
        data: dict = {}
    elif isinstance(source, BaseModel):
        data = source.model_dump()
    elif isinstance(source, Mapping):
        data = dict(source)
    else:
        data = load_toml(source)
    data = _deep_merge(data, overrides)
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err, model)) from None


def load_toml(path: str | Path) -> dict:
    """Read a TOML file to a dict, with a one-line :class:`ConfigError` on failure."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"configuration file not found: {p}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{p}: not valid TOML: {err}") from None


def option_spec(text: str, flag: str, head: str = "name") -> str | dict:
    """A command-line value as a spec: a JSON dict, ``HEAD,key=value,...`` (a dict with
    ``head`` set to HEAD; values are numbers, or strings such as quantities with units:
    ``glycerol_water,mass_fraction=0.6,temperature=20 degC``) or a bare name (returned as the
    string). One-line :class:`ConfigError` starting with ``flag`` on a malformed value."""
    s = str(text).strip()
    if s.startswith("{"):
        import json

        try:
            spec = json.loads(s)
        except json.JSONDecodeError as e:
            raise ConfigError(f"{flag} {text!r}: not a JSON dict ({e.msg})") from None
        if not isinstance(spec, dict):
            raise ConfigError(f"{flag} {text!r}: not a JSON dict")
        return spec
    if "," not in s and "=" not in s:
        return s
    name, *items = (p.strip() for p in s.split(","))
    if "=" in name:
        raise ConfigError(f"{flag} {text!r}: start with the {head} (e.g. '{head}_value,key=value')")
    spec = {head: name}
    for it in items:
        key, sep, val = (x.strip() for x in it.partition("="))
        if not sep or not key or not val:
            raise ConfigError(f"{flag} {text!r}: {it!r} is not key=value")
        try:
            spec[key] = float(val)
        except ValueError:
            spec[key] = val
    return spec
