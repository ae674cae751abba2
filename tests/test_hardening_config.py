"""Units by pint with a dimension check on every quantity field (a wrong unit names the
expected one), every spelling the hand-written table accepted still read the same, and
property-based tests over every configuration record."""

import importlib
import math
import pkgutil

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import mrinav
from mrinav.cli import main
from mrinav.config import ConfigError, Record, load, parse_quantity, quantity_units

# every spelling the earlier hand-written table read, with its SI factor
_PREFIX = {"": 1.0, "k": 1e3, "c": 1e-2, "m": 1e-3, "u": 1e-6, "µ": 1e-6, "μ": 1e-6, "n": 1e-9, "p": 1e-12,
           "G": 1e9, "M": 1e6}
_BASE = {"m": 1.0, "s": 1.0, "T": 1.0, "Pa": 1.0, "g": 1e-3, "A": 1.0, "J": 1.0, "N": 1.0, "Hz": 1.0, "K": 1.0}
_SPECIAL = {"T/m": 1.0, "mT/m": 1e-3, "T/m/s": 1.0, "T/(m s)": 1.0, "m/s": 1.0, "cm/s": 1e-2, "mm/s": 1e-3,
            "um/s": 1e-6, "µm/s": 1e-6, "Pa s": 1.0, "Pa·s": 1.0, "mPa s": 1e-3, "mPa·s": 1e-3, "cP": 1e-3,
            "A/m": 1.0, "kA/m": 1e3, "kg/m3": 1.0, "kg/m^3": 1.0, "g/cm3": 1e3, "g/cm^3": 1e3, "emu/g": 1.0,
            "deg": math.pi / 180.0, "rad": 1.0, "%": 1e-2, "min": 60.0, "h": 3600.0, "1/s": 1.0, "s^-1": 1.0}
SPELLINGS = {**_SPECIAL, **{p + b: _PREFIX[p] * _BASE[b] for p in _PREFIX for b in _BASE}}


@pytest.mark.parametrize("unit", sorted(SPELLINGS))
def test_every_earlier_spelling_reads_the_same(unit):
    for number in (1.0, 45.0, -2.0, 3.5e-3):
        assert parse_quantity(f"{number} {unit}") == pytest.approx(number * SPELLINGS[unit], rel=1e-15)
    if not unit[0].isdigit():     # "451/s" is not "45 1/s"
        assert parse_quantity(f"45{unit}") == pytest.approx(45 * SPELLINGS[unit], rel=1e-15)


def test_decimal_factors_are_exact():
    # the shipped scenarios' values keep their bytes
    assert parse_quantity("200 nm") == 200 * 1e-9 and parse_quantity("5 cm/s") == 5 * 1e-2
    assert parse_quantity("45 mT/m") == 45 * 1e-3 and parse_quantity("1 g/cm3") == 1000.0
    assert parse_quantity("50 us") == 50 * 1e-6 and parse_quantity("3.5 cP") == 3.5 * 1e-3


def _records():
    for m in pkgutil.walk_packages(mrinav.__path__, "mrinav."):
        try:
            importlib.import_module(m.name)
        except ImportError:
            pass
    out, todo = set(), [Record]
    while todo:
        c = todo.pop()
        for s in c.__subclasses__():
            if s not in out:
                out.add(s)
                todo.append(s)
    return sorted(out, key=lambda c: f"{c.__module__}.{c.__qualname__}")


RECORDS = _records()
WITH_QUANTITIES = [c for c in RECORDS if c.__quantity_fields__]


def test_every_quantity_field_names_a_coherent_si_unit():
    """The field docstring's unit is what the dimension check uses; the stored value is SI,
    so that unit must be a coherent SI unit (factor 1 to base units)."""
    assert len(WITH_QUANTITIES) >= 10
    for cls in WITH_QUANTITIES:
        for name, unit in quantity_units(cls).items():
            if unit == "-":
                continue
            assert parse_quantity(f"1 {unit}") == 1.0, f"{cls.__name__}.{name}: [{unit}] is not coherent SI"


@pytest.mark.parametrize("data,match", [
    ({"particles": {"radius": "100 nT"}}, r"^particles\.radius = '100 nT': nT is a unit of magnetic flux density; "
                                          r"expected a length: m$"),
    ({"field": {"B0": ["3 m", 0, 0]}}, r"^field\.B0 = \['3 m', 0, 0\]: m is a unit of length; expected a magnetic "
                                       r"flux density: T$"),
    ({"t_end": "5 kg"}, r"^t_end = '5 kg': kg is a unit of mass; expected a time: s$"),
    ({"field": {"gradient": [["1 mT", 0, 0], [0, 0, 0], [0, 0, 0]]}}, r"^field\.gradient = .*expected a field "
                                                                       r"gradient: T/m$"),
    ({"forces": {"temperature": "3 s"}}, r"^forces\.temperature = '3 s':.*expected a temperature: K$"),
    ({"integrator": {"tolerance": "2 m"}}, r"^integrator\.tolerance = '2 m':.*expected a pure number"),
    ({"flow": {"kind": "shear", "rate": "3 m/s"}}, r"^flow\.rate = '3 m/s':.*expected a rate or frequency: 1/s$"),
])
def test_wrong_dimension_names_the_expected_unit(data, match):
    from mrinav.dem.scene import load_scene

    with pytest.raises(ConfigError, match=match):
        load_scene("chains-80", **data)


def test_wrong_dimension_other_records():
    from mrinav.nav.scanner import Scanner
    from mrinav.steerability import SteerabilityConfig

    with pytest.raises(ConfigError, match=r"^b0 = '3 m': .*expected a magnetic flux density: T$"):
        load(Scanner, b0="3 m")
    with pytest.raises(ConfigError, match=r"^gradients = .*'3 T'.*expected a field gradient: T/m$"):
        load(SteerabilityConfig, gradients=["45 mT/m", "3 T"])
    with pytest.raises(ConfigError, match=r"^viscosity = '3 furlongs': .*expected a viscosity: Pa·s$"):
        load(SteerabilityConfig, viscosity="3 furlongs")
    assert load(Scanner, slew_rate="0.2 T/(m ms)").slew_rate == pytest.approx(200.0)


def test_cli_t_end_of_the_wrong_unit_is_exit_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "three-particles", "--out", str(out), "--t-end", "5 kg", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err == "mrinav simulate: error: t_end = '5 kg': kg is a unit of mass; expected a time: s\n"
    assert not out.exists()
    assert main(["plan", "three-particles", "--tolerance", "2 m"]) == 2
    assert "pure number" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------
# property-based: any value for any field of any record loads or is one ConfigError line
# ------------------------------------------------------------------------------------------

def _defaults_ok(cls):
    try:
        load(cls)
        return True
    except Exception:
        return False


DEFAULTED = [c for c in RECORDS if _defaults_ok(c)]
UNITS = ["m", "nm", "um", "s", "us", "T", "mT", "T/m", "mT/m", "kg", "K", "Pa s", "cP", "%", "1/s", "Hz",
         "kg/m3", "A/m", "furlong", "blah", "m/s", "J", ""]
_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12), st.booleans(), st.none(),
    st.text(max_size=12),
    st.builds(lambda x, u: f"{x:g} {u}", st.floats(-1e6, 1e6, allow_nan=False), st.sampled_from(UNITS)),
    st.lists(st.floats(-10, 10) | st.sampled_from(["1 m", "2 T", "auto"]), max_size=4),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=2))


@pytest.mark.parametrize("cls", [c for c in DEFAULTED if c.model_fields], ids=lambda c: c.__name__)
def test_property_any_field_value_loads_or_is_one_config_error_line(cls):
    fields = sorted(cls.model_fields)

    @settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
    @given(name=st.sampled_from(fields + ["no_such_field"]), value=_values)
    def check(name, value):
        try:
            rec = load(cls, **{name: value})
        except ConfigError as err:
            msg = str(err)
            assert "\n" not in msg and msg
            assert name in msg, msg
        else:
            assert isinstance(rec, cls) and name in cls.model_fields
            again = load(cls, rec.model_dump())          # a loaded record reloads to itself
            assert again == rec

    check()
