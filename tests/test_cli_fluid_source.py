"""``--fluid`` and ``--source`` where the command line builds a scenario (``navigate``,
``bench env``, ``bench controllers``, ``bench bolus``), and ``mrinav navigate --bolus N``:
units accepted, the fluid and the source recorded in the JSON, one-line errors naming the
option and the field (``mrinav train --fluid``: tests/test_rl.py)."""

from __future__ import annotations

import json

import pytest

from mrinav import fluids
from mrinav.cli import main
from mrinav.config import ConfigError, option_spec
from mrinav.nav.sources import source_option

GLY = "glycerol_water,mass_fraction=60 %,temperature=25 degC"
SRC = "static,max_gradient=40 mT/m,axial_field=3 T,command_period=30 ms"
#: bad --source values and what the one-line error names
BAD_SOURCES = (("static,max_gradient=200 T/m,axial_field=3 T", "(0, 100]"),
               ("static,max_gradient=40 mT/m", "axial_field"),
               ("static,max_gradient=40 mT/m,axial_field=3 T,command_period=1 us", "(0.0001, 10]"),
               ("permanent_magnet,shape=sphere,radius=4 mm,magnetization=20 kA/m", "--held-source"))


def test_option_spellings():
    assert option_spec("water", "--fluid") == "water"
    assert option_spec(GLY, "--fluid") == {"name": "glycerol_water", "mass_fraction": "60 %",
                                           "temperature": "25 degC"}
    assert option_spec('{"name": "water"}', "--fluid") == {"name": "water"}
    spec, rec = fluids.fluid_option(GLY)
    assert rec == fluids.glycerol_water(0.6, 298.15)
    spec, src = source_option("static,max_gradient=40 mT/m,axial_field=3 T,command_period=30 ms")
    assert spec["kind"] == "static" and src.max_gradient == pytest.approx(0.04) and src.command_period == 0.03
    for text, words in (("glycerol_water", "mass_fraction"), ("glycerol_water,mass_fraction=1.5", "[0, 1]"),
                        ("water,temperature=150 degC", "temperature"), ("water,temp=3", "unknown key 'temp'"),
                        ("oil,viscosity=5 m/s,density=900", "viscosity"), ("water,=3", "key=value"),
                        ("{bad", "JSON")):
        with pytest.raises(ConfigError, match=words) as err:
            fluids.fluid_option(text)
        assert str(err.value).startswith("--fluid") and "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="--source .*slew_rate") as err:
        source_option("static,max_gradient=40 mT/m,axial_field=3 T,slew_rate=1e6")
    assert "\n" not in str(err.value)


def test_bench_env_takes_a_fluid_and_records_it(tmp_path, capsys):
    f = tmp_path / "b.json"
    assert main(["bench", "env", "--json", str(f), "--sizes", "2", "--repeats", "1", "--seconds", "0.02",
                 "--no-compare", "--fluid", GLY]) == 0
    r = json.loads(f.read_text())
    assert r["fluid"]["name"] == "glycerol_water_0.6"
    assert r["fluid"]["viscosity_pa_s"] == pytest.approx(fluids.glycerol_water_viscosity(0.6, 298.15), rel=1e-12)
    assert r["fluid"]["spec"]["mass_fraction"] == "60 %"
    g = tmp_path / "bad.json"
    assert main(["bench", "env", "--json", str(g), "--sizes", "2", "--no-compare",
                 "--fluid", "water,temperature=500 K"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--fluid" in err and "temperature" in err and "[273.15, 373.15]" in err and "\n" not in err
    assert not g.exists()


def test_bench_controllers_takes_a_fluid(tmp_path, capsys):
    f = tmp_path / "c.json"
    assert main(["bench", "controllers", "--json", str(f), "--scenarios", "phantom", "--controllers", "zero",
                 "--episodes", "2", "--serial", "--max-steps", "3", "--no-plots", "--no-progress",
                 "--fluid", "water"]) == 0
    r = json.loads(f.read_text())
    assert r["protocol"]["fluid"]["name"] == "water"
    assert r["protocol"]["fluid"]["viscosity_pa_s"] == pytest.approx(fluids.water_viscosity(293.15), rel=1e-12)
    assert all(e["scenario_overrides"] == {"fluid": "water"} for e in r["episodes"])
    capsys.readouterr()
    g = tmp_path / "d.json"
    assert main(["bench", "controllers", "--json", str(g), "--scenarios", "phantom", "--controllers", "zero",
                 "--episodes", "1", "--serial", "--fluid", "honey"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--fluid 'honey'" in err and "\n" not in err and not g.exists()


def test_navigate_bolus_writes_fractions_and_figure(tmp_path, capsys):
    out = tmp_path / "bolus"
    assert main(["navigate", "--scenario", "phantom", "--out", str(out), "--bolus", "12", "--gradient", "0,20 mT/m",
                 "--fluid", "water", "--max-steps", "200", "--no-progress"]) == 0
    data = json.loads((out / "bolus.json").read_text())
    assert data["n"] == 12 and data["fluid"]["name"] == "water" and data["physics"] == "v0"
    assert sum(v["count"] for v in data["outlets"].values()) + data["unresolved"]["count"] == 12
    for v in data["outlets"].values():
        lo, hi = v["ci"]
        assert 0.0 <= lo <= v["fraction"] <= hi <= 1.0 and 0.0 < v["flow_split"] < 1.0
    assert (out / "bolus.png").stat().st_size > 0
    capsys.readouterr()
    for argv, words in ((["--bolus", "0"], "--bolus 0"), (["--bolus", "4", "--policy", "push"], "--policy"),
                        (["--bolus", "4", "--gradient", "0,1 T/m"], "allowed range"),
                        (["--gradient", "0,1 mT/m"], "--gradient")):
        target = tmp_path / f"bad{len(argv)}{argv[1]}"
        assert main(["navigate", "--out", str(target), "--no-progress", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert words in err and "\n" not in err, err
        assert not target.exists()


def test_navigate_and_bolus_take_a_static_source(tmp_path, capsys):
    src = "static,max_gradient=40 mT/m,axial_field=3 T,command_period=30 ms"
    out = tmp_path / "ep"
    assert main(["navigate", "--scenario", "phantom", "--out", str(out), "--source", src, "--frames", "2",
                 "--max-steps", "5", "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scanner"]["kind"] == "static" and summary["scanner"]["duty_cycle"] == 1.0
    b = tmp_path / "b.json"
    assert main(["bench", "bolus", "--json", str(b), "--scenario", "phantom", "--n", "8", "--physics", "v0",
                 "--source", src, "--gradient", "0,20 mT/m", "--max-cycles", "100", "--no-progress"]) == 0
    assert json.loads(b.read_text())["scanner"]["kind"] == "static"
    capsys.readouterr()
    assert main(["bench", "bolus", "--json", str(tmp_path / "c.json"), "--n", "4", "--no-progress",
                 "--source", "permanent_magnet,shape=sphere,radius=4 mm,magnetization=20 kA/m"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--held-source" in err and "\n" not in err
    assert main(["bench", "bolus", "--json", str(tmp_path / "d.json"), "--n", "4", "--no-progress", "--physics", "v0",
                 "--source", '{"kind": "maxwell_pair", "radius": "60 mm", "current": "180 A", "axis": [0, 1, 0]}']) == 2
    err = capsys.readouterr().err.strip()
    assert "v1 motion only" in err and "\n" not in err
    assert not (tmp_path / "c.json").exists() and not (tmp_path / "d.json").exists()


def test_bench_bolus_takes_a_held_magnet_and_records_it(tmp_path):
    magnet = ('{"kind": "permanent_magnet", "shape": "cylinder", "radius": "4 mm", "length": "8 mm", '
              '"magnetization": "20 kA/m", "centre": [0.025, 0.02, 0], "axis": [0, 1, 0]}')
    b = tmp_path / "m.json"
    assert main(["bench", "bolus", "--json", str(b), "--scenario", "phantom", "--n", "6", "--physics", "v1",
                 "--held-source", magnet, "--max-cycles", "150", "--no-progress"]) == 0
    rec = json.loads(b.read_text())["field_source"]
    assert rec["kind"] == "PermanentMagnet" and rec["held"] is True and rec["magnetization"] == 2e4


def test_bench_env_takes_a_source_and_records_it(tmp_path, capsys):
    """``bench env --source``: the default throughput (Navigate-v0 on --scenario) and ``--ids``
    (here a v1 id: the v1 motion at duty 1) time the environments with the static gradient as
    the actuator and record the spec and the played scanner record; bad values are refused
    in one line naming --source and the range, before anything is written."""
    f = tmp_path / "b.json"
    assert main(["bench", "env", "--json", str(f), "--sizes", "2", "--repeats", "1", "--seconds", "0.02",
                 "--no-compare", "--source", SRC]) == 0
    r = json.loads(f.read_text())
    assert r["source"]["spec"] == {"kind": "static", "max_gradient": "40 mT/m", "axial_field": "3 T",
                                   "command_period": "30 ms"}
    assert r["source"]["scanner"]["kind"] == "static" and r["source"]["scanner"]["duty_cycle"] == 1.0
    assert r["scanner"] == r["source"]["scanner"] and r["single"]["steps_per_s"] > 0
    g = tmp_path / "ids.json"
    assert main(["bench", "env", "--json", str(g), "--sizes", "2", "--repeats", "1", "--seconds", "0.02",
                 "--ids", "mrinav/Navigate-phantom-v1", "--source", SRC]) == 0
    r = json.loads(g.read_text())
    assert r["source"]["scanner"]["repetition_time"] == pytest.approx(0.03)
    assert r["ids"]["mrinav/Navigate-phantom-v1"]["vector"][0]["steps_per_s"] > 0
    f.unlink()
    assert main(["bench", "env", "--json", str(f), "--sizes", "2", "--repeats", "1", "--seconds", "0.02",
                 "--no-compare"]) == 0
    assert json.loads(f.read_text())["source"] is None
    capsys.readouterr()
    for text, words in BAD_SOURCES + (("static,max_gradient=40 mT/m,axial_field=3 T,bogus=1", "bogus"),):
        h = tmp_path / "bad.json"
        assert main(["bench", "env", "--json", str(h), "--sizes", "2", "--no-compare", "--source", text]) == 2
        err = capsys.readouterr().err.strip()
        assert f"--source {text!r}" in err and words in err and "\n" not in err, err
        assert not h.exists()
    assert main(["bench", "env", "--json", str(tmp_path / "k.json"), "--kernel", "--source", SRC]) == 2
    assert "--source: not available with --kernel" in capsys.readouterr().err


def test_bench_controllers_takes_a_source(tmp_path, capsys):
    """``bench controllers --source`` (with --fluid and --version v1 here): every rung's
    scenario plays the static gradient; protocol.source and each episode's
    scenario_overrides record it; bad values are refused in one line, nothing written."""
    f = tmp_path / "c.json"
    assert main(["bench", "controllers", "--json", str(f), "--scenarios", "phantom", "--controllers", "zero,push",
                 "--episodes", "2", "--serial", "--max-steps", "3", "--no-plots", "--no-progress",
                 "--source", SRC, "--fluid", "water", "--version", "v1"]) == 0
    r = json.loads(f.read_text())
    spec = {"kind": "static", "max_gradient": "40 mT/m", "axial_field": "3 T", "command_period": "30 ms"}
    assert r["protocol"]["source"]["spec"] == spec
    assert r["protocol"]["source"]["scanner"]["kind"] == "static"
    assert r["protocol"]["fluid"]["name"] == "water"
    assert r["protocol"]["physics"]["task_ids"] == ["mrinav/Navigate-phantom-v1"]
    assert len(r["episodes"]) == 4 and all(
        e["scenario_overrides"] == {"fluid": "water", "source": spec, "physics": "v1"} for e in r["episodes"])
    capsys.readouterr()
    for text, words in BAD_SOURCES:
        g = tmp_path / "d.json"
        assert main(["bench", "controllers", "--json", str(g), "--scenarios", "phantom", "--controllers", "zero",
                     "--episodes", "1", "--serial", "--source", text]) == 2
        err = capsys.readouterr().err.strip()
        assert f"--source {text!r}" in err and words in err and "\n" not in err, err
        assert not g.exists()
