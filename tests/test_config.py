"""Configuration records: loading, units, and every validation error path."""

import pytest

from mrinav.config import ConfigError, load, parse_quantity
from mrinav.steerability import SteerabilityConfig


def test_defaults_and_overrides(tmp_path):
    cfg = load(SteerabilityConfig)
    assert cfg.model == "corrected" and cfg.duty_cycle == 0.5
    f = tmp_path / "s.toml"
    f.write_text('model = "paper"\nduty_cycle = 0.77\ngradients = ["45 mT/m", 0.45]\n'
                 'viscosity = "3 mPa s"\n')
    cfg = load(SteerabilityConfig, f, magnetic_fraction=0.3)
    assert cfg.model == "paper" and cfg.duty_cycle == 0.77 and cfg.magnetic_fraction == 0.3
    assert cfg.gradients == pytest.approx([0.045, 0.45])
    assert cfg.viscosity == pytest.approx(3e-3)


@pytest.mark.parametrize("text,value", [("45 mT/m", 0.045), ("200 nm", 2e-7), ("3 T", 3.0),
                                         ("5 cm/s", 0.05), ("2 µm", 2e-6), ("1.5e-3", 1.5e-3),
                                         ("200 GPa", 2e11), ("77 %", 0.77), ("3.5 cP", 3.5e-3)])
def test_units(text, value):
    assert parse_quantity(text) == pytest.approx(value)


def test_bad_unit():
    with pytest.raises(ConfigError, match="viscosity"):
        load(SteerabilityConfig, viscosity="3 furlongs")


@pytest.mark.parametrize("field,value,allowed", [
    ("duty_cycle", 1.5, "(0, 1]"), ("duty_cycle", 0.0, "(0, 1]"),
    ("magnetic_fraction", -0.1, "(0, 1]"), ("viscosity", 0.0, "(0, 1]"),
    ("n_lambda", 2, "[3, 100000]"), ("lambda_min", 1.0, "(0, 1)"),
    ("saturation_magnetization", 5e6, "(0, 2e+06]"),
])
def test_out_of_range_names_field_value_and_range(field, value, allowed):
    with pytest.raises(ConfigError) as err:
        load(SteerabilityConfig, **{field: value})
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{field} = {value!r}")
    assert allowed in msg


def test_bad_choice():
    with pytest.raises(ConfigError, match=r"model = 'papr'.*'paper'.*'corrected'"):
        load(SteerabilityConfig, model="papr")


def test_bad_type():
    with pytest.raises(ConfigError, match="duty_cycle = 'half'"):
        load(SteerabilityConfig, duty_cycle="half")


def test_bad_list_item():
    with pytest.raises(ConfigError, match=r"gradients.*\(0, 10\] T/m"):
        load(SteerabilityConfig, gradients=[0.045, 20.0])
    with pytest.raises(ConfigError, match="vessels"):
        load(SteerabilityConfig, vessels=["vein"])


def test_cross_field_rule():
    with pytest.raises(ConfigError, match="lambda_min = 0.5 must be below lambda_max = 0.4"):
        load(SteerabilityConfig, lambda_min=0.5, lambda_max=0.4)


def test_unknown_key_suggests_closest(tmp_path):
    with pytest.raises(ConfigError, match="unknown key 'dutycycle'.*did you mean 'duty_cycle'"):
        load(SteerabilityConfig, dutycycle=0.5)


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load(SteerabilityConfig, tmp_path / "missing.toml")
    f = tmp_path / "bad.toml"
    f.write_text("duty_cycle = = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load(SteerabilityConfig, f)


def test_records_are_frozen():
    cfg = load(SteerabilityConfig)
    with pytest.raises(Exception):
        cfg.duty_cycle = 0.9
