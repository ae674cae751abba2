"""Scene configuration: loading, units, builders and every validation error path."""

import numpy as np
import pytest

from mrinav.config import ConfigError
from mrinav.dem.scene import (Scene, initial_positions, load_scene, rng_streams, scene_material,
                              sample_radii, scenario_names)

CHANNEL = {"dim": 2, "particles": {"count": 30, "radius": "200 nm"},
           "walls": {"kind": "channel", "width": "10 um"},
           "flow": {"kind": "poiseuille", "mean_speed": "5 cm/s"}, "field": {"B0": ["3 T", 0]}}


def test_units_and_defaults():
    s = load_scene(CHANNEL)
    assert isinstance(s, Scene)
    assert s.particles.radius == pytest.approx(2e-7)
    assert s.walls.width == pytest.approx(1e-5)
    assert s.flow.mean_speed == pytest.approx(0.05)
    assert s.field.B0 == pytest.approx((3.0, 0.0, 0.0))
    assert s.particles.material.preset == "magnetite"
    assert scene_material(s).saturation_magnetization == pytest.approx(4.8e5)


def test_material_overrides_and_table_form():
    s = load_scene({"particles": {"material": {"preset": "composite_50", "saturation_magnetization": "300 kA/m",
                                               "density": "2 g/cm3"}}})
    m = scene_material(s)
    assert m.saturation_magnetization == pytest.approx(3e5)
    assert m.density == pytest.approx(2000.0)
    assert m.magnetic_fraction == pytest.approx(0.5)


def test_shipped_scenarios_load():
    names = scenario_names()
    assert {"chains-80", "three-particles"} <= set(names)
    c = load_scene("chains-80")
    assert c.particles.count == 80 and c.particles.radius == pytest.approx(2e-7)
    assert c.field.B0 == pytest.approx((3.0, 0.0, 0.0)) and c.flow.mean_speed == pytest.approx(0.05)
    assert not np.any(np.array(c.field.gradient))
    t = load_scene("three-particles")
    assert t.particles.count == 3 and t.particles.radius == pytest.approx(1e-7)
    p = np.array(t.placement.positions)
    d = [np.linalg.norm(p[i] - p[j]) for i, j in ((0, 1), (1, 2), (0, 2))]
    assert np.allclose(d, d[0], rtol=1e-4)      # equilateral


@pytest.mark.parametrize("data,match", [
    ({"dim": 4}, r"^dim = 4: allowed: 2 or 3"),
    ({"particles": {"count": 0}}, r"^particles.count = 0: allowed range \[1, 2e\+06\]"),
    ({"particles": {"radius": "-2 nm"}}, r"^particles.radius = -2e-09: allowed range \(0, 0.001\]"),
    ({"particles": {"radus": 1e-7}}, r"unknown key 'radus' in particles; did you mean 'radius'\?"),
    ({"walls": {"kind": "tube"}}, r"^walls.kind = 'tube': allowed: 'none', 'channel' or 'pipe'"),
    ({"particles": {"material": "steel"}}, r"particles.material.preset = 'steel'"),
    ({"particles": {"material": {"Ms": 3}}}, r"unknown key 'Ms' in particles.material"),
    ({"field": {"B0": [1, 2, 3, 4]}}, r"^field.B0 = \[1, 2, 3, 4\]: needs 2 or 3 components"),
    ({"field": {"B0": ["30 T", 0, 0]}}, r"^field.B0 = .*outside the allowed range \[-20, 20\] T"),
    ({"forces": {"dipole_cutoff": 0.5}}, r"^forces.dipole_cutoff = 0.5: .*\[1, 10000\] diameters"),
    ({"forces": {"vdw": "maybe"}}, r"^forces.vdw = 'maybe': allowed: 'auto', 'on' or 'off'"),
    ({"integrator": {"dt": "-1 ns"}}, r"^integrator.dt = '-1 ns': .*\(0, 1\] s"),
    ({"t_end": "1 furlong"}, r"^t_end = '1 furlong': furlong is a unit of length; expected a time: s$"),
    ({"t_end": "1 furlongz"}, r"^t_end = '1 furlongz': unknown unit 'furlongz' \(expected a time: s\)$"),
    ({"flow": {"kind": "poiseuille", "mean_speed": 0.05}}, r"flow.kind = 'poiseuille': needs walls"),
    ({"walls": {"kind": "pipe", "width": 1e-5}}, r"walls.kind = 'pipe': needs dim = 3"),
    ({"walls": {"kind": "channel"}}, r"walls.width: required"),
    ({"placement": {"kind": "explicit", "positions": [[0, 0]]}, "particles": {"count": 2}},
     r"placement.positions: 1 positions given, particles.count = 2"),
    ({"placement": {"kind": "file"}}, r"placement.file: required"),
])
def test_validation_errors_are_one_line_naming_the_field(data, match):
    with pytest.raises(ConfigError, match=match) as err:
        load_scene(data)
    assert "\n" not in str(err.value)


def test_unknown_scenario_suggests_closest():
    with pytest.raises(ConfigError, match=r"scene 'chains-8': not a file and not a scenario; did you mean 'chains-80'"):
        load_scene("chains-8")


def test_random_placement_without_overlap_inside_walls_and_deterministic():
    s = load_scene(CHANNEL, placement={"min_gap": "50 nm"})
    r = sample_radii(s)
    p = initial_positions(s, r)
    assert p.shape == (30, 3) and np.all(p[:, 2] == 0)
    d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(30) * 1e9
    assert d.min() >= 2 * 2e-7 + 50e-9 - 1e-15
    assert np.all(np.abs(p[:, 1]) <= 5e-6 - 2e-7)
    assert np.array_equal(p, initial_positions(s, r))
    other = load_scene(CHANNEL, seed=7)
    assert not np.array_equal(p, initial_positions(other, sample_radii(other)))


def test_placement_that_cannot_fit_is_a_config_error():
    s = load_scene({"particles": {"count": 50, "radius": "1 um"},
                    "placement": {"size": ["4 um", "4 um", 0], "max_attempts": 5000}})
    with pytest.raises(ConfigError, match=r"placement: placed \d+ of 50 spheres"):
        initial_positions(s, sample_radii(s))


def test_pipe_placement_3d():
    s = load_scene({"dim": 3, "particles": {"count": 40, "radius": "200 nm"},
                    "walls": {"kind": "pipe", "width": "8 um"}})
    p = initial_positions(s, sample_radii(s))
    assert np.all(np.hypot(p[:, 1], p[:, 2]) <= 4e-6 - 2e-7)
    assert np.ptp(p[:, 2]) > 0


def test_lattice_placement():
    s = load_scene({"particles": {"count": 9, "radius": "100 nm"},
                    "placement": {"kind": "lattice", "spacing": "1 um", "size": ["3 um", "3 um", 0]}})
    p = initial_positions(s, sample_radii(s))
    d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(9)
    assert d.min() == pytest.approx(1e-6)
    assert len(np.unique(np.round(p[:, 0] * 1e9))) == 3 and len(np.unique(np.round(p[:, 1] * 1e9))) == 3
    with pytest.raises(ConfigError, match="placement.spacing"):
        initial_positions(s.with_(particles={"count": 30}), np.full(30, 1e-7))


def test_size_distributions():
    s = load_scene({"particles": {"count": 4000, "size_distribution": "lognormal", "radius_spread": 0.2}})
    r = sample_radii(s, rng_streams(s)["radii"])
    assert np.median(r) == pytest.approx(2e-7, rel=0.03)
    assert np.std(np.log(r)) == pytest.approx(0.2, rel=0.05)
    u = load_scene({"particles": {"count": 4000, "size_distribution": "uniform", "radius_spread": 0.5}})
    ru = sample_radii(u)
    assert ru.min() >= 1e-7 and ru.max() <= 3e-7


def test_explicit_overlap_and_wall_crossing_are_errors():
    s = load_scene({"particles": {"count": 2, "radius": "200 nm"},
                    "placement": {"kind": "explicit", "positions": [[0, 0], ["300 nm", 0]]}})
    with pytest.raises(ConfigError, match=r"spheres 0 and 1 overlap by 0.5 of a radius .*max_overlap = 0.02"):
        initial_positions(s, sample_radii(s))
    touching = load_scene({"particles": {"count": 2, "radius": "200 nm"},
                           "placement": {"kind": "explicit", "positions": [[0, 0], ["398 nm", 0]]}})
    assert initial_positions(touching, sample_radii(touching)).shape == (2, 3)   # 1 % overlap
    w = load_scene({"particles": {"count": 1, "radius": "200 nm"}, "walls": {"kind": "channel", "width": "1 um"},
                    "placement": {"kind": "explicit", "positions": [[0, "0.4 um"]]}})
    with pytest.raises(ConfigError, match="crosses the vessel wall"):
        initial_positions(w, sample_radii(w))


@pytest.mark.parametrize("suffix", [".npy", ".csv", ".xyz"])
def test_positions_from_file_relative_to_scene(tmp_path, suffix):
    from mrinav.viz.export import write_xyz

    pts = np.array([[0.0, 0.0, 0.0], [1e-6, 0.0, 0.0], [0.0, 2e-6, 0.0]])
    f = tmp_path / f"start{suffix}"
    if suffix == ".npy":
        np.save(f, pts)
    elif suffix == ".csv":
        np.savetxt(f, pts[:, :2], delimiter=",")
    else:
        write_xyz(f, [0.0], pts[None], np.full(3, 1e-7))
    toml = tmp_path / "scene.toml"
    toml.write_text(f'[particles]\ncount = 3\nradius = "100 nm"\n[placement]\nkind = "file"\nfile = "start{suffix}"\n')
    s = load_scene(toml)
    p = initial_positions(s, sample_radii(s))
    assert np.allclose(p, pts, atol=1e-15)
    bad = load_scene(toml, particles={"count": 4})
    with pytest.raises(ConfigError, match="holds 3 positions, particles.count = 4"):
        initial_positions(bad, sample_radii(bad))


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_scene(tmp_path / "nope.toml")
    f = tmp_path / "bad.toml"
    f.write_text("dim = [\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scene(f)
