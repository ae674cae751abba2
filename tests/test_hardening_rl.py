"""rl: names: a bare name is only ever a shipped policy; a corrupt policy file is a one-line
error (exit 2, nothing written)."""

import json

import pytest

from mrinav.cli import main
from mrinav.config import ConfigError
from mrinav.rl.policy import resolve_path, shipped_dir, shipped_policies


def _plant(folder, name):
    (folder / f"{name}.zip").write_bytes(b"planted")
    (folder / f"{name}.json").write_text(json.dumps({"format": "mrinav-rl-policy/1", "algo": "ppo"}))


def test_shipped_names_resolve_only_to_the_package(tmp_path, monkeypatch):
    shipped = shipped_policies()
    assert "ppo_tree_lookahead" in shipped
    for name in shipped:
        _plant(tmp_path, name)
    _plant(tmp_path, "mine")
    monkeypatch.chdir(tmp_path)
    for name in shipped:
        p = resolve_path(name)
        assert p.parent == shipped_dir() and p.read_bytes() != b"planted"
    # a name that is not shipped is not looked up in the working folder
    with pytest.raises(ConfigError, match=r"no shipped policy.*rl:\./mine\.zip"):
        resolve_path("mine")
    # a path given as a path is the user's file
    assert resolve_path("./mine.zip").resolve() == (tmp_path / "mine.zip").resolve()
    assert resolve_path("./mine").resolve() == (tmp_path / "mine.zip").resolve()
    assert resolve_path(str(tmp_path / "mine.zip")) == tmp_path / "mine.zip"


def test_rl_shipped_expands_to_the_package_files(tmp_path, monkeypatch):
    from mrinav.bench.controllers import expand_controllers

    for name in shipped_policies():
        _plant(tmp_path, name)
    monkeypatch.chdir(tmp_path)
    names = expand_controllers(["rl:shipped"])
    assert names and all(resolve_path(n.removeprefix("rl:")).parent == shipped_dir() for n in names)


@pytest.mark.parametrize("content", [b"not a zip at all", b"PK\x03\x04garbage"])
def test_corrupt_policy_zip_is_one_line_exit_2(tmp_path, capsys, content):
    pytest.importorskip("stable_baselines3")
    bad = tmp_path / "bad.zip"
    bad.write_bytes(content)
    meta = json.loads((shipped_dir() / "ppo_phantom.json").read_text())
    (tmp_path / "bad.json").write_text(json.dumps(meta))
    out = tmp_path / "out" / "x.json"
    rc = main(["bench", "controllers", "--json", str(out), "--scenarios", "phantom", "--controllers",
               f"rl:{bad}", "--episodes", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and "bad.zip" in err and "Traceback" not in err
    assert not out.exists()


def test_corrupt_policy_record_is_a_config_error(tmp_path):
    pytest.importorskip("stable_baselines3")
    from mrinav.rl.policy import Policy

    (tmp_path / "p.zip").write_bytes((shipped_dir() / "ppo_phantom.zip").read_bytes())
    (tmp_path / "p.json").write_text("{not json")
    with pytest.raises(ConfigError, match="p.json"):
        Policy(tmp_path / "p.zip")
