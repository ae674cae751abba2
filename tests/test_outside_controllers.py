"""Controllers from outside the repository: ``py:package.module:factory`` import paths and
entry points of the group ``mrinav.controllers``, through the CLI serially and on the
process pool; one-line errors for wrong import paths."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

from mrinav.bench import controllers as bc
from mrinav.cli import main
from mrinav.config import ConfigError
from mrinav.controllers import base as registry
from mrinav.controllers import controller_names, controller_source, get_factory

CONTROLLER_SOURCE = '''
import numpy as np
from pydantic import Field

from mrinav.config import Record
from mrinav.controllers import Controller, read_observation


class HalfPushSettings(Record):
    """Settings of HalfPush."""

    fraction: float = Field(0.5, ge=0.0, le=1.0)
    """Command toward the target side of the next divider [-]."""


class HalfPush(Controller):
    """A fraction of the full command toward the target side of the next divider."""

    name = "half_push"
    Settings = HalfPushSettings

    def command(self, observation):
        u = np.zeros(self.knowledge.dim)
        for b in read_observation(observation, self.knowledge):
            u += b.divider_normal * self.settings.fraction
        return u / self.knowledge.n_bodies


def make(scenario, **settings):
    return HalfPush(scenario, **settings)
'''


def _write_package(root, package: str):
    pkg = root / package
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "ctrl.py").write_text(CONTROLLER_SOURCE)
    return root


def _cli(args, pythonpath, tmp_path):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(pythonpath)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return subprocess.run([sys.executable, "-m", "mrinav.cli", *args], capture_output=True, text=True, env=env,
                          cwd=tmp_path, timeout=600)


def _rows(report):
    """Episode rows and cells without the wall-clock fields."""
    def strip(d):
        return {k: v for k, v in d.items() if not k.startswith("decision_ms")}
    return [strip(e) for e in report["episodes"]], [strip(r) for r in report["results"]]


TINY = ["--scenarios", "phantom", "--episodes", "2", "--max-steps", "30", "--chunk", "1", "--no-plots",
        "--no-progress"]


def test_import_path_controller_runs_on_the_pool_and_dask_as_serially(tmp_path):
    site = _write_package(tmp_path / "outside", "mrinav_test_outside_pkg")
    name = "py:mrinav_test_outside_pkg.ctrl:make"
    settings = json.dumps({name: {"fraction": 0.8}})
    out = {}
    runners = [("serial", ["--serial"]), ("pool", ["--jobs", "2"])]
    try:
        import distributed  # noqa: F401
        runners.append(("dask", ["--workers", "2"]))
    except ImportError:       # the sweep extra is not installed: pool and serial only
        pass
    for label, extra in runners:
        js = tmp_path / f"{label}.json"
        r = _cli(["bench", "controllers", "--json", str(js), "--controllers", name, "push", "--settings", settings,
                  *TINY, *extra], site, tmp_path)
        assert r.returncode == 0, r.stderr[-3000:]
        out[label] = json.loads(js.read_text())
    assert out["pool"]["sweep"]["runner"] == "pool" and out["serial"]["sweep"]["runner"] == "serial"
    assert _rows(out["pool"]) == _rows(out["serial"])
    if "dask" in out:
        assert out["dask"]["sweep"]["runner"] == "dask" and _rows(out["dask"]) == _rows(out["serial"])
    eps = [e for e in out["pool"]["episodes"] if e["controller"] == name]
    assert len(eps) == 2 and all(e["controller_settings"] == {"fraction": 0.8} for e in eps)
    src = out["pool"]["controllers"][name]["source"]
    assert src["kind"] == "import_path" and src["import_path"] == "mrinav_test_outside_pkg.ctrl:make"
    assert src["distribution"] is None and len(src["module_sha256"]) == 64
    # the settings hash is of the validated settings: it changes with them, and --settings reached the factory
    push_src = out["pool"]["controllers"]["push"]["source"]
    assert push_src["kind"] == "mrinav" and push_src["settings_sha256"] != src["settings_sha256"]
    assert out["pool"]["controllers"][name]["settings"] == {"fraction": 0.8}
    assert out["pool"]["provenance"]["mrinav"] == out["pool"]["protocol"]["mrinav_version"]


def _write_distribution(site, dist="mrinav_test_epdist", version="1.2.3", package="mrinav_test_ep_pkg",
                        entry="ep_half_push"):
    _write_package(site, package)
    info = site / f"{dist}-{version}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
    (info / "entry_points.txt").write_text(f"[mrinav.controllers]\n{entry} = {package}.ctrl:HalfPush\n")
    (info / "top_level.txt").write_text(package + "\n")
    return entry


@pytest.fixture
def installed(tmp_path, monkeypatch):
    site = tmp_path / "site"
    site.mkdir()
    entry = _write_distribution(site)
    monkeypatch.syspath_prepend(str(site))
    yield site, entry
    registry.unregister_controller(entry)
    registry._ENTRY_POINT_NAMES.discard(entry)
    bc._controller.cache_clear()


def test_entry_point_is_listed_and_runs(installed, tmp_path, capsys):
    site, entry = installed
    assert entry in controller_names()
    assert entry in bc._default_controllers(controller_names())          # in the default benchmark
    assert get_factory(entry).__name__ == "HalfPush"
    src = controller_source(entry)
    assert src["kind"] == "entry_point" and src["distribution"] == "mrinav_test_epdist" and src["version"] == "1.2.3"
    assert src["entry_point"] == f"{entry} = mrinav_test_ep_pkg.ctrl:HalfPush"
    # listed with its settings, default and range
    assert main(["bench", "controllers", "--list"]) == 0
    text = capsys.readouterr().out
    block = text[text.index(entry):].splitlines()
    assert "entry_point" in block[0] and "mrinav_test_epdist 1.2.3" in block[0]
    assert block[1].split() == ["fraction", "=", "0.5", "range", "[0,", "1]", "Command", "toward", "the", "target",
                                "side", "of", "the", "next", "divider", "[-]."]
    assert "pid" in text and "phase_margin_deg = 45.0  range [10, 89]" in text
    # runs through the CLI on the pool (fresh workers find it from the installed metadata)
    js = tmp_path / "ep.json"
    r = _cli(["bench", "controllers", "--json", str(js), "--controllers", entry, *TINY, "--jobs", "2"], site, tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads(js.read_text())
    assert [e["controller"] for e in rep["episodes"]] == [entry, entry]
    assert rep["controllers"][entry]["source"]["version"] == "1.2.3"
    # and in-process, serially, the same rows
    rep2, _ = bc.benchmark(["phantom"], [entry], 2, max_steps=30, chunk=1, progress=False)
    assert _rows(rep2) == _rows(rep)


@pytest.mark.parametrize("name, words", [
    ("py:mrinav_no_such_pkg.ctrl:make", ["no module named 'mrinav_no_such_pkg'"]),
    ("py:json:no_such_factory", ["module 'json' has no attribute 'no_such_factory'"]),
    ("py:json", ["allowed py:package.module:factory"]),
    ("py:json:__doc__", ["not a factory"]),
])
def test_wrong_import_path_is_one_line_with_exit_2(name, words, tmp_path, capsys):
    code = main(["bench", "controllers", "--json", str(tmp_path / "x.json"), "--controllers", name, *TINY])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert all(w in err[0] for w in words) and name in err[0]
    assert not (tmp_path / "x.json").exists()
    with pytest.raises(ConfigError):
        get_factory(name)


def test_wrong_import_path_through_the_command_exits_2(tmp_path):
    r = _cli(["bench", "controllers", "--json", str(tmp_path / "x.json"), "--controllers",
              "py:mrinav_no_such_pkg.ctrl:make", *TINY], tmp_path, tmp_path)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "mrinav_no_such_pkg" in lines[0], r.stderr


def test_a_broken_entry_point_is_one_line(tmp_path, monkeypatch):
    site = tmp_path / "site"
    site.mkdir()
    info = site / "mrinav_test_broken-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: mrinav_test_broken\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[mrinav.controllers]\nbroken_ep = mrinav_test_missing_mod:Thing\n")
    monkeypatch.syspath_prepend(str(site))
    assert "broken_ep" in controller_names()
    with pytest.raises(ConfigError) as err:
        get_factory("broken_ep")
    msg = str(err.value)
    assert "\n" not in msg and "broken_ep = mrinav_test_missing_mod:Thing" in msg and "mrinav_test_broken" in msg


def test_the_template_controller_runs(tmp_path):
    """experiments/my_controller.py, as its docstring benchmarks it (tiny)."""
    from pathlib import Path

    exp = Path(__file__).resolve().parents[1] / "experiments"
    js = tmp_path / "mine.json"
    r = _cli(["bench", "controllers", "--json", str(js), "--controllers", "py:my_controller:JustEnough", *TINY],
             exp, tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads(js.read_text())
    assert rep["results"][0]["episodes"] == 2 and rep["controllers"]["py:my_controller:JustEnough"]["settings"] == {
        "margin": 0.3, "safety": 2.0}


def test_json_output_path_checks(tmp_path, capsys):
    """--json naming a folder, or below a file, is one line with exit 2; an existing JSON is replaced."""
    (tmp_path / "afile").write_text("x")
    for bad, words in ((tmp_path, "is a folder"), (tmp_path / "afile" / "b.json", "is a file, not a folder")):
        assert main(["bench", "controllers", "--json", str(bad), "--controllers", "zero", *TINY]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], err
    out = tmp_path / "b.json"
    out.write_text("{}")
    assert main(["bench", "controllers", "--json", str(out), "--controllers", "zero", *TINY]) == 0
    assert json.loads(out.read_text())["results"][0]["controller"] == "zero"


def test_an_edited_outside_controller_is_a_new_task(tmp_path, monkeypatch):
    """With --sweep-dir, finished tasks are reused only while the factory's module is unchanged."""
    site = _write_package(tmp_path / "outside", "mrinav_test_edit_pkg")
    monkeypatch.syspath_prepend(str(site))
    name = "py:mrinav_test_edit_pkg.ctrl:make"
    kw = dict(max_steps=20, chunk=1, progress=False, sweep_dir=tmp_path / "tasks")
    try:
        first, _ = bc.benchmark(["phantom"], [name], 2, **kw)
        again, _ = bc.benchmark(["phantom"], [name], 2, **kw)
        assert (first["sweep"]["run"], again["sweep"]["run"], again["sweep"]["skipped"]) == (2, 0, 2)
        mod = site / "mrinav_test_edit_pkg" / "ctrl.py"
        mod.write_text(mod.read_text().replace("Field(0.5,", "Field(0.6,"))
        edited, _ = bc.benchmark(["phantom"], [name], 2, **kw)
        assert edited["sweep"]["run"] == 2 and edited["sweep"]["skipped"] == 0
        assert edited["controllers"][name]["source"]["module_sha256"] != first["controllers"][name]["source"][
            "module_sha256"]
    finally:
        bc._controller.cache_clear()
        sys.modules.pop("mrinav_test_edit_pkg.ctrl", None)
        sys.modules.pop("mrinav_test_edit_pkg", None)
