"""Carrier fluids (mrinav.fluids): the correlations against reference values, units at the
edges, one-line errors, and the fluid reaching the navigation physics."""

import math

import numpy as np
import pytest

from mrinav import fluids
from mrinav.config import ConfigError
from mrinav.constants import BLOOD, PLASMA

# Viscosity of aqueous glycerol at 20 °C [mPa·s], Segur & Oberstar (1951), as tabulated by
# the Glycerine Producers' Association (1963); the correlation is Cheng (2008).
SEGUR_20C = {0.1: 1.31, 0.3: 2.50, 0.5: 6.00, 0.6: 10.8, 0.8: 60.1, 0.9: 219.0, 1.0: 1410.0}
# Density of aqueous glycerol at 20 °C [kg/m³], same tables.
GPA_DENSITY_20C = {0.5: 1126.3, 0.8: 1208.5, 1.0: 1261.1}


def test_water_at_20C_is_1_00_mPa_s_within_1_percent():
    # IAPWS (2008) formulation: 1.0016 mPa·s at 20 °C, 0.6913 mPa·s at 37 °C
    assert fluids.water_viscosity(293.15) == pytest.approx(1.0016e-3, rel=0.01)
    assert fluids.water(310.15).viscosity == pytest.approx(0.6913e-3, rel=0.01)
    assert fluids.water_density(293.15) == pytest.approx(998.2, abs=0.5)
    # maximum density near 4 °C
    assert fluids.water_density(277.13) > fluids.water_density(273.15) and \
        fluids.water_density(277.13) > fluids.water_density(283.15)


@pytest.mark.parametrize("fraction,table", sorted(SEGUR_20C.items()))
def test_glycerol_water_viscosity_against_segur_table(fraction, table):
    # Cheng (2008) states agreement within a few per cent of these tables
    assert fluids.glycerol_water_viscosity(fraction, 293.15) * 1e3 == pytest.approx(table, rel=0.03)


@pytest.mark.parametrize("fraction,table", sorted(GPA_DENSITY_20C.items()))
def test_glycerol_water_density_against_table(fraction, table):
    assert fluids.glycerol_water_density(fraction, 293.15) == pytest.approx(table, rel=2e-3)


def test_mixture_limits_are_the_pure_fluids():
    for t in (278.15, 293.15, 323.15, 353.15):
        assert fluids.glycerol_water_viscosity(0.0, t) == pytest.approx(fluids.water_viscosity(t), rel=1e-12)
        assert fluids.glycerol_water_viscosity(1.0, t) == pytest.approx(fluids.glycerol_viscosity(t), rel=1e-12)
        assert fluids.glycerol_water_density(0.0, t) == pytest.approx(fluids.water_density(t), rel=1e-12)
        assert fluids.glycerol_water_density(1.0, t) == pytest.approx(fluids.glycerol_density(t), rel=1e-12)


def test_viscosity_grows_with_glycerol_and_falls_with_temperature():
    c = np.linspace(0.0, 1.0, 21)
    eta = [fluids.glycerol_water_viscosity(x, 293.15) for x in c]
    assert np.all(np.diff(eta) > 0)
    temps = np.linspace(274.0, 372.0, 15)
    for x in (0.0, 0.4, 0.8):
        eta_t = [fluids.glycerol_water_viscosity(x, t) for t in temps]
        assert np.all(np.diff(eta_t) < 0)


def test_fluid_spellings_and_units():
    assert fluids.fluid(None) is BLOOD and fluids.fluid("blood") is BLOOD and fluids.fluid("plasma") is PLASMA
    assert fluids.fluid("water").viscosity == fluids.water_viscosity(293.15)
    a = fluids.fluid({"name": "glycerol_water", "mass_fraction": "60 %", "temperature": "25 degC"})
    b = fluids.glycerol_water(0.6, 298.15)
    assert a.viscosity == pytest.approx(b.viscosity, rel=1e-12) and a.density == pytest.approx(b.density, rel=1e-12)
    c = fluids.fluid({"name": "oil", "viscosity": "50 cP", "density": "0.9 g/cm^3"})
    assert c.viscosity == pytest.approx(0.05) and c.density == pytest.approx(900.0)


@pytest.mark.parametrize("spec,words", [
    ("honey", "allowed blood, plasma, water, glycerol_water"),
    ({"name": "glycerol_water"}, "mass_fraction"),
    ({"name": "glycerol_water", "mass_fraction": 1.5}, "mass_fraction = 1.5: allowed range [0, 1]"),
    ({"name": "water", "temperature": "150 degC"}, "allowed range [273.15, 373.15] K"),
    ({"name": "water", "temperature": "3 m"}, "temperature"),
    ({"name": "water", "salinity": 0.1}, "unknown key 'salinity'"),
    ({"name": "oil", "viscosity": "1 m"}, "Pa"),
    ({"name": "oil", "viscosity": 1e-3}, "density"),
])
def test_bad_fluids_are_one_line_errors(spec, words):
    with pytest.raises(ConfigError) as e:
        fluids.fluid(spec)
    msg = str(e.value)
    assert words in msg and "\n" not in msg


def test_scenario_fluid_reaches_the_body_physics():
    from mrinav.envs.scenarios import apply_overrides, make_scenario

    blood = make_scenario("phantom")
    water = make_scenario("phantom", fluid="water")
    assert blood.fluid is BLOOD and water.fluid.name == "water"
    # drag ∝ η: in water (≈ 1 mPa·s) the same force moves the body ≈ 3.5× faster than in blood
    ratio = water.mobility() / blood.mobility()
    assert 2.5 < ratio < 3.6
    # a built scenario takes the override too, and nothing else changes
    w2 = apply_overrides(blood, fluid="water")
    assert w2.fluid == water.fluid and w2.tree is blood.tree and w2.bodies == blood.bodies
    with pytest.raises(ConfigError):
        make_scenario("phantom", fluid="honey")


def test_env_in_water_differs_from_blood_and_is_deterministic():
    import gymnasium as gym

    import mrinav  # noqa: F401

    def run(**kw):
        env = gym.make("mrinav/Navigate-v0", **kw)
        obs, _ = env.reset(seed=5)
        out = [obs]
        for _ in range(20):
            obs, *_ = env.step(np.array([0.0, 1.0], dtype=np.float32))
            out.append(obs)
        return np.array(out)

    a, b, c = run(), run(fluid="water"), run(fluid="water")
    assert np.array_equal(b, c)
    assert not np.array_equal(a, b)
    assert math.isfinite(float(np.abs(b).max()))


def test_navigate_cli_takes_a_fluid(tmp_path, capsys):
    import json

    from mrinav.cli import main

    out = tmp_path / "water"
    assert main(["navigate", "--out", str(out), "--no-progress", "--frames", "2", "--max-steps", "5",
                 "--fluid", '{"name": "glycerol_water", "mass_fraction": 0.5, "temperature": "20 degC"}']) == 0
    fl = json.loads((out / "summary.json").read_text())["fluid"]
    assert fl["name"] == "glycerol_water_0.5"
    assert fl["viscosity_pa_s"] == pytest.approx(fluids.glycerol_water_viscosity(0.5), rel=1e-12)
    for bad in ("honey", "{not json"):
        target = tmp_path / f"bad{len(bad)}"
        assert main(["navigate", "--out", str(target), "--no-progress", "--fluid", bad]) == 2
        assert not target.exists()
        err = capsys.readouterr().err.strip()
        assert "fluid" in err and "\n" not in err
