"""`mrinav bench env --convergence`: the v1 convergence study's pieces (few seeds, a tiny horizon)."""

import json

import numpy as np
import pytest

from mrinav.bench import convergence as cv
from mrinav.bench import rollout
from mrinav.cli import main
from mrinav.config import ConfigError
from mrinav.controllers.baselines import ZeroController

from controller_helpers import temporary_controller


def _rec(outcome, arrival=None, path=0.0, cpu=10.0, steps=5, seed=0):
    return {"outcome": outcome, "arrival_s": arrival, "steps": steps, "cpu_us_per_step": cpu,
            "controller_cpu_us_per_step": 1.0, "env_cpu_us_per_step": cpu - 1.0, "accepted_steps_per_cycle": 3.0,
            "rejected_steps_per_cycle": 0.0, "path_diff_max_radii": path, "seed": seed}


def test_compare_counts_agreement_arrival_and_path():
    refs = [_rec("target", 1.0, seed=1), _rec("target", 2.0, seed=2), _rec("wrong_branch", seed=3),
            _rec("timeout", seed=4)]
    runs = [_rec("target", 1.1, 0.2, seed=1), _rec("target", 2.0, 0.1, seed=2), _rec("target", 3.0, 5.0, seed=3),
            _rec("timeout", None, 0.3, seed=4)]
    c = cv.compare(runs, refs)
    assert c["seeds"] == 4 and c["agreeing"] == 3 and c["agreement"] == 0.75
    assert c["disagreeing_seeds"] == [2] and c["disagreeing_seed_values"] == [3]
    from mrinav.stats import wilson_interval
    assert c["agreement_ci"] == list(wilson_interval(3, 4))
    assert c["arrivals_compared"] == 2
    assert c["arrival_diff_median"] == pytest.approx(0.05) and c["arrival_diff_max"] == pytest.approx(0.1)
    assert c["path_diff_max_radii"] == 5.0 and c["path_diff_max_radii_agreeing"] == 0.3
    assert c["outcomes"] == {"target": 3, "timeout": 1} and c["success"] == 0.75


def test_path_difference_ignores_cycles_outside_the_tree():
    a = {"path": np.array([[[0.0, 0.0]], [[1.0, 0.0]], [[np.nan, np.nan]]]), "root_radius": 2.0}
    b = {"path": np.array([[[0.0, 0.0]], [[0.0, 0.0]], [[9.0, 9.0]], [[9.0, 9.0]]]), "root_radius": 2.0}
    assert cv.path_difference(a, b) == 0.5
    c = {"path": np.full((2, 1, 2), np.nan), "root_radius": 1.0}
    assert cv.path_difference(c, b) == 0.0


def _report(agree):
    """A report with two tolerances: ``agree[(task, ctrl, tol)]`` = (agreement, arrival diff)."""
    rep = {"tolerances": [1e-2, 1e-3], "tasks": {}}
    for (task, ctrl, tol), (a, d) in agree.items():
        rep["tasks"].setdefault(task, {}).setdefault(ctrl, {})[cv.tol_key(tol)] = {
            "agreement": a, "agreeing": int(a * 400), "seeds": 400, "arrival_diff_median": d}
    return rep


def test_choose_tolerance_is_the_loosest_meeting_every_row():
    good = {(t, c, tol): (1.0, 0.0) for t in ("A", "B") for c in cv.REQUIRED for tol in (1e-2, 1e-3)}
    assert cv.choose_tolerance(_report(good))["tolerance"] == 1e-2
    bad = dict(good)
    bad[("B", "push", 1e-2)] = (0.99, 0.0)           # 4 of 400 disagree: fails 0.995
    ch = cv.choose_tolerance(_report(bad))
    assert ch["tolerance"] == 1e-3 and "B push" in ch["failing"]["0.01"][0]
    slow = dict(good)
    slow[("A", "nmpc", 1e-2)] = (1.0, 0.02)           # median arrival 2 % late
    assert cv.choose_tolerance(_report(slow))["tolerance"] == 1e-3
    none = dict(bad)
    none[("A", "zero", 1e-3)] = (0.99, 0.0)
    assert cv.choose_tolerance(_report(none))["tolerance"] is None
    gap = {k: v for k, v in good.items() if k[1] != "nmpc" or k[0] != "A"}
    ch = cv.choose_tolerance(_report(gap))
    assert ch["tolerance"] is None and ch["missing"] == ["A nmpc"]
    rep = _report(gap)                                # the NMPC refused task A: not required there
    rep["tasks"]["mrinav/Navigate-A-v1"] = rep["tasks"].pop("A")
    rep["skipped"] = [{"scenario": "A", "controller": "nmpc", "reason": "ValueError: single-body scenarios only"}]
    ch = cv.choose_tolerance(rep)
    assert ch["tolerance"] == 1e-2 and ch["missing"] == []


def test_ppo_resolves_to_the_shipped_policy_of_the_task():
    assert cv.resolve_controller("ppo", "tree_lookahead") == "rl:ppo_tree_lookahead_v1"   # the v1 task's own
    assert cv.resolve_controller("ppo", "phantom") == "rl:ppo_phantom"       # the v0 task's, as a transfer
    assert cv.resolve_controller("ppo", "tree3d") is None
    assert cv.resolve_controller("push", "tree3d") == "push"


@pytest.mark.parametrize("field,value", [("scenario", "swarm_injection"), ("tolerances", [0.5]),
                                         ("reference", 0.0), ("seeds", [1, 1]), ("max_steps", 0),
                                         ("colour", "red")])
def test_task_validation_names_the_field(field, value):
    spec = {"scenario": "phantom", "controller": "zero", "seeds": [10_000], "tolerances": [1e-2],
            "reference": 1e-4, "max_steps": 2}
    spec[field] = value
    with pytest.raises(ConfigError, match=field):
        cv.validate_convergence_task(spec)


class _Watch(ZeroController):
    """Records what ``act`` receives."""

    name = "watch"
    seen: list = []

    def act(self, observation, *args, **kwargs):
        _Watch.seen.append((type(observation), observation.flags.writeable, args, kwargs))
        return super().act(observation)


@pytest.fixture
def watch():
    _Watch.seen = []
    with temporary_controller("watch", _Watch):
        yield _Watch


def test_controller_sees_the_read_only_observation_only(watch):
    r = cv.play("phantom", "watch", 10_000, 1e-2, max_steps=3)
    assert r["steps"] == 3 and r["outcome"] == "timeout" and len(watch.seen) == 3
    assert all(t is np.ndarray and not w and a == () and k == {} for t, w, a, k in watch.seen)
    assert r["path"].shape[0] == 4


def test_tiny_study_is_paired_and_deterministic():
    kw = dict(tolerances=(1e-2,), seeds=2, reference=1e-4, max_steps=3, progress=None)
    a = cv.study(["tree_lookahead"], ("zero", "push"), **kw)
    b = cv.study(["tree_lookahead"], ("zero", "push"), **kw)
    task = a["tasks"]["mrinav/Navigate-tree_lookahead-v1"]
    assert set(task) == {"zero", "push"} and set(task["push"]) == {"reference", "0.01"}
    ref = task["push"]["reference"]
    assert ref["agreement"] == 1.0 and ref["path_diff_max_radii"] == 0.0 and ref["seeds"] == 2
    assert a["seed0"] == 10_000 and a["reference_tolerance"] == 1e-4 and a["run"]["tasks"] == 2
    drop = ("cpu_us_per_step", "controller_cpu_us_per_step", "env_cpu_us_per_step", "cpu_s_per_episode")
    for c in ("zero", "push"):
        for k in ("reference", "0.01"):
            x, y = ({q: v for q, v in r[c][k].items() if q not in drop}
                    for r in (task, b["tasks"]["mrinav/Navigate-tree_lookahead-v1"]))
            assert x == y
    # the reference row is the reference episode, played on its own
    solo = cv.play("tree_lookahead", "push", 10_001, 1e-4, max_steps=3)
    spec = cv.validate_convergence_task({"scenario": "tree_lookahead", "controller": "push", "seeds": [10_001],
                                         "tolerances": [1e-2], "reference": 1e-4, "max_steps": 3})
    row = cv.run_convergence_task(spec, None, None)["seeds"][0]
    assert row["reference"]["outcome"] == solo["outcome"] and row["reference"]["steps"] == solo["steps"]
    assert row["runs"]["0.01"]["path_diff_max_radii"] == pytest.approx(
        cv.path_difference(cv.play("tree_lookahead", "push", 10_001, 1e-2, max_steps=3), solo))


def test_cli_writes_json_and_figure(tmp_path):
    f = tmp_path / "conv.json"
    assert main(["bench", "env", "--convergence", "--json", str(f), "--tasks", "mrinav/Navigate-phantom-v1",
                 "--controllers", "zero,ppo", "--tolerances", "1e-2", "--seeds", "2", "--max-steps", "2",
                 "--seeds-for", "ppo=1", "--serial", "--no-progress"]) == 0
    r = json.loads(f.read_text())
    rows = r["tasks"]["mrinav/Navigate-phantom-v1"]
    assert set(rows) == {"zero", "rl:ppo_phantom"} and rows["zero"]["0.01"]["seeds"] == 2
    assert rows["rl:ppo_phantom"]["0.01"]["seeds"] == 1 and r["seeds_by_controller"] == {"zero": 2, "ppo": 1}
    for key in ("reference_tolerance", "tolerances", "seed0", "tasks", "command", "choice", "run", "skipped"):
        assert key in r
    assert r["choice"]["missing"] == ["mrinav/Navigate-phantom-v1 push", "mrinav/Navigate-phantom-v1 nmpc"]
    assert (tmp_path / "conv.png").stat().st_size > 0


@pytest.mark.parametrize("argv,needle", [(["--tasks", "swarm_injection"], "--tasks"),
                                         (["--tolerances", "1e-2,abc"], "--tolerances"),
                                         (["--tolerances", "1e-2", "--reference", "1e-1"], "--reference"),
                                         (["--seeds", "0"], "--seeds"),
                                         (["--controllers", "nosuch"], "nosuch"),
                                         (["--controllers", "zero", "--seeds-for", "push=3"], "--seeds-for")])
def test_cli_bad_input_is_one_line(tmp_path, capsys, argv, needle):
    f = tmp_path / "c.json"
    assert main(["bench", "env", "--convergence", "--json", str(f), "--serial", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err and not f.exists()


def test_bench_controllers_runs_the_v1_tasks(tmp_path):
    f = tmp_path / "b.json"
    assert main(["bench", "controllers", "--json", str(f), "--scenarios", "tree_lookahead", "--controllers", "zero",
                 "--episodes", "2", "--max-steps", "2", "--serial", "--no-plots", "--no-progress", "--version", "v1",
                 "--tolerance", "1e-3"]) == 0
    r = json.loads(f.read_text())
    assert r["results"][0]["scenario_overrides"] == {"physics": "v1", "tolerance": 1e-3}
    assert r["protocol"]["physics"] == {"version": "v1", "task_ids": ["mrinav/Navigate-tree_lookahead-v1"],
                                        "tolerance": 1e-3}
    # the episode ran the v1 motion at that tolerance, not v0's
    e = r["episodes"][0]
    v1 = rollout.run_episode("tree_lookahead", "zero", e["seed"], max_steps=2,
                             scenario_overrides={"physics": "v1", "tolerance": 1e-3})
    v0 = rollout.run_episode("tree_lookahead", "zero", e["seed"], max_steps=2)
    assert e["tracking_error_rms_m"] == v1["tracking_error_rms_m"] != v0["tracking_error_rms_m"]
    assert e["return"] == v1["return"]


@pytest.mark.parametrize("argv,needle", [(["--tolerance", "1e-3"], "--tolerance"),
                                         (["--version", "v1", "--scenarios", "swarm_injection"], "swarm_injection"),
                                         (["--version", "v1", "--tolerance", "1.0"], "tolerance")])
def test_bench_controllers_version_bad_input(tmp_path, capsys, argv, needle):
    f = tmp_path / "b.json"
    assert main(["bench", "controllers", "--json", str(f), "--serial", "--episodes", "1", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err and not f.exists()
