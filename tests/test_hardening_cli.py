"""Command line: every error one line with exit 2 and nothing written (an --out naming a
file, a negative seed), a run folder that holds a run refused unless --overwrite (which
removes the old run's files first) or --resume, a sweep into another sweep's folder
refused, and checkpoints that are never unpickled."""

import json
import pickle

import numpy as np
import pytest

from mrinav.cli import main
from mrinav.io import RUN_RECORD

TINY_TOML = """
name = "tiny"
dim = 2
seed = 3
t_end = "0.6 us"
[particles]
count = 4
radius = "200 nm"
[placement]
kind = "explicit"
positions = [[0, 0], ["0.5 um", 0], ["1.1 um", "0.3 um"], ["-0.6 um", "-0.9 um"]]
[field]
B0 = ["3 T", 0, 0]
[integrator]
dt = "2.5 ns"
[output]
frames = 5
checkpoint_every = 1e6
snapshots = 2
animation_frames = 3
"""

SWEEP = """
name = "{name}"
kind = "steerability"
[base]
observations = false
[base.overrides]
n_lambda = 5
[grid.overrides]
duty_cycle = {duties}
"""


def _one_line_exit_2(capsys, argv):
    capsys.readouterr()     # drop what earlier calls printed (a first-compile notice, a summary)
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith(f"mrinav {argv[0]}: error: ") and "Traceback" not in err, err
    return err


def _tree(path):
    return sorted(str(p.relative_to(path)) for p in path.rglob("*"))


@pytest.fixture
def scene(tmp_path):
    f = tmp_path / "tiny.toml"
    f.write_text(TINY_TOML)
    return str(f)


@pytest.mark.parametrize("cmd", ["simulate", "steerability", "navigate", "sweep", "demo"])
def test_out_naming_a_file_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, cmd, scene):
    f = tmp_path / "afile"
    f.write_text("mine")
    spec = tmp_path / "sw.toml"
    spec.write_text(SWEEP.format(name="a", duties="[0.5]"))
    pre = {"simulate": [scene], "sweep": [str(spec)]}.get(cmd, [])
    before = _tree(tmp_path)
    for out in (f, f / "below"):
        err = _one_line_exit_2(capsys, [cmd, *pre, "--out", str(out)])
        assert "is a file, not a folder" in err
    assert _tree(tmp_path) == before and f.read_text() == "mine"


def test_navigate_negative_seed_is_one_line_exit_2(tmp_path, capsys):
    out = tmp_path / "nav"
    err = _one_line_exit_2(capsys, ["navigate", "--out", str(out), "--seed", "-3"])
    assert "--seed -3" in err and not out.exists()
    for flag, v in (("--max-steps", "0"), ("--frames", "0")):
        _one_line_exit_2(capsys, ["navigate", "--out", str(out), flag, v])
    assert not out.exists()


def test_a_folder_holding_a_run_is_refused_unless_overwrite(tmp_path, capsys, scene):
    out = tmp_path / "run"
    assert main(["simulate", scene, "--out", str(out), "--no-progress"]) == 0
    assert (out / "animation.gif").exists()
    rec = json.loads((out / RUN_RECORD).read_text())
    assert rec["command"] == "simulate" and rec["complete"] and "animation.gif" in rec["files"]
    (out / "notes.txt").write_text("mine")
    before = {p: p.stat().st_mtime_ns for p in out.iterdir()}
    for cmd in (["simulate", scene], ["steerability"], ["navigate"]):
        err = _one_line_exit_2(capsys, [*cmd, "--out", str(out)])
        assert "already holds a mrinav simulate run" in err and "--overwrite" in err
    assert {p: p.stat().st_mtime_ns for p in out.iterdir()} == before
    # an overwrite removes the old run's files first (no stale GIF next to the new summary)
    assert main(["simulate", scene, "--out", str(out), "--no-progress", "--no-pictures", "--overwrite"]) == 0
    names = set(_tree(out))
    assert "animation.gif" not in names and not any(n.endswith(".png") for n in names)
    assert {"summary.json", "trajectory.npz", "notes.txt", RUN_RECORD} <= names
    # another command's overwrite removes the simulate run's files, keeps the user's
    assert main(["steerability", "--out", str(out), "--overwrite"]) == 0
    names = set(_tree(out))
    assert "trajectory.npz" not in names and "summary.json" not in names
    assert {"steerability.json", "notes.txt"} <= names
    # --resume continues a run of the same command only
    _one_line_exit_2(capsys, ["simulate", scene, "--out", str(out), "--resume"])


def test_a_legacy_run_folder_is_refused_and_overwritten(tmp_path, capsys):
    out = tmp_path / "old"
    out.mkdir()
    for name in ("summary.json", "episode.png", "episode.gif"):
        (out / name).write_text("{}")
    (out / "keep.txt").write_text("mine")
    err = _one_line_exit_2(capsys, ["navigate", "--out", str(out)])
    assert "earlier mrinav run" in err
    assert main(["navigate", "--out", str(out), "--no-progress", "--frames", "2", "--overwrite",
                 "--max-steps", "3"]) == 0
    assert (out / "keep.txt").read_text() == "mine" and json.loads((out / "summary.json").read_text())


def test_a_sweep_into_another_sweeps_folder_is_refused(tmp_path, capsys):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(SWEEP.format(name="a", duties="[0.5, 0.6]"))
    b.write_text(SWEEP.format(name="b", duties="[0.7]"))
    out = tmp_path / "sw"
    assert main(["sweep", str(a), "--out", str(out), "--serial", "--no-progress"]) == 0
    table = (out / "results.json").read_text()
    capsys.readouterr()
    err = _one_line_exit_2(capsys, ["sweep", str(b), "--out", str(out), "--serial", "--no-progress"])
    assert "another sweep ('a'" in err
    assert (out / "results.json").read_text() == table
    # the same sweep resumes (also grown by a value), a sweep into a command's run folder is refused
    a.write_text(SWEEP.format(name="a", duties="[0.5, 0.6, 0.8]"))
    assert main(["sweep", str(a), "--out", str(out), "--serial", "--no-progress"]) == 0
    assert "2 finished before" in capsys.readouterr().out
    assert main(["sweep", str(b), "--out", str(out), "--serial", "--no-progress", "--overwrite"]) == 0
    rows = json.loads((out / "results.json").read_text())
    assert len(rows) == 1 and len(list((out / "tasks").iterdir())) == 1
    st = tmp_path / "st"
    assert main(["steerability", "--out", str(st)]) == 0
    err = _one_line_exit_2(capsys, ["sweep", str(b), "--out", str(st), "--serial", "--no-progress"])
    assert "steerability run" in err


class _Marker:
    """Unpickling this touches a file: a planted checkpoint must never be unpickled."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        import pathlib

        return (pathlib.Path.touch, (pathlib.Path(self.path),))


def test_checkpoints_are_never_unpickled(tmp_path, capsys, scene):
    marker = tmp_path / "unpickled"
    out = tmp_path / "run"
    out.mkdir()
    (out / "checkpoint.pkl").write_bytes(pickle.dumps({"version": 1, "x": _Marker(marker)}))
    err = _one_line_exit_2(capsys, ["simulate", scene, "--out", str(out), "--resume"])
    assert "pickled checkpoint" in err and not marker.exists()
    (out / "checkpoint.pkl").unlink()
    # an .npz with a pickled object entry
    with open(out / "checkpoint.npz", "wb") as fh:
        np.savez(fh, meta=np.array([_Marker(marker)], dtype=object))
    err = _one_line_exit_2(capsys, ["simulate", scene, "--out", str(out), "--resume"])
    assert "not a readable checkpoint" in err and not marker.exists()
    # another scene's (or version's) checkpoint: refused on its JSON record alone
    with open(out / "checkpoint.npz", "wb") as fh:
        np.savez(fh, meta=np.array(json.dumps({"version": 2, "scene_digest": "0" * 64})),
                 state__positions=np.array([_Marker(marker)], dtype=object))
    err = _one_line_exit_2(capsys, ["simulate", scene, "--out", str(out), "--resume"])
    assert "different scene or version" in err and not marker.exists()
    (out / "checkpoint.npz").write_bytes(b"garbage")
    err = _one_line_exit_2(capsys, ["simulate", scene, "--out", str(out), "--resume"])
    assert "not a readable checkpoint" in err
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint.npz"]


def test_train_refuses_a_file_and_a_folder_holding_a_run(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    f = tmp_path / "afile"
    f.write_text("mine")
    args = ["--algo", "ppo", "--task", "phantom", "--total-steps", "8"]
    assert "is a file, not a folder" in _one_line_exit_2(capsys, ["train", *args, "--out", str(f)])
    st = tmp_path / "st"
    assert main(["steerability", "--out", str(st)]) == 0
    before = _tree(st)
    err = _one_line_exit_2(capsys, ["train", *args, "--out", str(st)])
    assert "already holds a mrinav steerability run" in err and _tree(st) == before
    # an invalid input with --overwrite still removes nothing
    err = _one_line_exit_2(capsys, ["train", "--algo", "ppo", "--task", "nowhere", "--out", str(st), "--overwrite"])
    assert _tree(st) == before


def test_a_legacy_overwrite_removes_only_the_known_outputs_at_their_places(tmp_path):
    from mrinav.io import claim_run_dir

    out = tmp_path / "o"
    (out / "chains-80").mkdir(parents=True)
    (out / "deep" / "er").mkdir(parents=True)
    for rel in ("summary.json", "chains-80/animation.gif", "deep/er/summary.json", "deep/episode.png", "mine.png"):
        (out / rel).write_text("x")
    run = claim_run_dir(out, "navigate", overwrite=True)
    assert (out / "summary.json").exists()          # nothing removed before start()
    run.start()
    left = set(_tree(out))
    assert "summary.json" not in left and "chains-80/animation.gif" not in left
    assert {"deep/er/summary.json", "deep/episode.png", "mine.png", RUN_RECORD} <= left


def test_resuming_an_earlier_versions_run_keeps_the_users_files_out_of_the_record(tmp_path):
    from mrinav.io import claim_run_dir, read_run_record

    out = tmp_path / "o"
    out.mkdir()
    (out / "checkpoint.npz").write_text("x")
    (out / "notes.txt").write_text("mine")
    run = claim_run_dir(out, "simulate", resume=True)
    run.start()
    (out / "summary.json").write_text("{}")
    run.finish()
    rec = read_run_record(out)
    assert rec["preexisting"] == ["notes.txt"] and "checkpoint.npz" in rec["files"] and "notes.txt" not in rec["files"]
