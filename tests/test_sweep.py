"""The sweep engine (``mrinav sweep``, :mod:`mrinav.sweep`): sweep files, validation before
anything starts, resume, recorded errors, worker deaths, tables, and equal results serially,
on the process pool and on a Dask cluster."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import sweep_helpers  # noqa: F401  (registers the test kinds test_count and test_die)
from mrinav.cli import main
from mrinav.config import ConfigError
from mrinav.sweep import engine, load_sweep, prepare_tasks, run_sweep, run_tasks
from mrinav.sweep.spec import SweepSpec, expand

# small, fast, deterministic steerability tasks (about 0.1 s each)
STEER_BASE = {"observations": False, "overrides": {"n_lambda": 7, "vessels": ["arteriole"],
                                                   "gradients": [0.45]}}


def steer_specs(n: int = 4) -> list[dict]:
    return [{**STEER_BASE, "overrides": {**STEER_BASE["overrides"], "duty_cycle": d}}
            for d in np.linspace(0.25, 1.0, n).tolist()]


def results_text(rows) -> list[str]:
    """Each row's result as canonical JSON text (floats by repr: equal text = equal bits)."""
    return [json.dumps(r["result"], sort_keys=True) for r in rows]


def task_dirs(out: Path) -> list[Path]:
    return sorted(p for p in (out / "tasks").iterdir())


def assert_complete_task_dirs(out: Path, n: int) -> None:
    """Exactly ``n`` task folders, each with a parsable result.json; no leftover .part folder."""
    dirs = task_dirs(out)
    assert not [p.name for p in dirs if p.name.startswith(".")], "leftover .part folders"
    assert len(dirs) == n
    for p in dirs:
        row = json.loads((p / "result.json").read_text())
        assert row["task_id"] == p.name


# ---------------------------------------------------------------------------------------
# Sweep files
# ---------------------------------------------------------------------------------------


def test_grid_zip_and_generators_expand_in_order():
    spec = SweepSpec(kind="test_count", base={"log": "l", "overrides": {"a": 1}},
                     grid={"x": {"range": [0, 3]}, "overrides": {"b": [[1, 0], [2, 0]]}},
                     zip=[{"p": ["u", "v"], "q": {"linspace": [0.0, 1.0, 2]}}])
    specs, params, axes = expand(spec)
    assert axes == ["x", "overrides.b", "p", "q"]
    assert len(specs) == 3 * 2 * 2
    assert params[0] == {"x": 0, "overrides.b": [1, 0], "p": "u", "q": 0.0}
    assert params[1] == {"x": 0, "overrides.b": [1, 0], "p": "v", "q": 1.0}   # the last axis varies fastest
    assert params[-1] == {"x": 2, "overrides.b": [2, 0], "p": "v", "q": 1.0}
    assert specs[-1] == {"log": "l", "overrides": {"a": 1, "b": [2, 0]}, "x": 2, "p": "v", "q": 1.0}
    g = expand(SweepSpec(kind="k", grid={"y": {"geomspace": [1.0, 100.0, 3]}, "z": {"range": 2}}))[1]
    assert [p["y"] for p in g[::2]] == pytest.approx([1.0, 10.0, 100.0]) and [p["z"] for p in g[:2]] == [0, 1]


@pytest.mark.parametrize("grid,zips,message", [
    ({"x": 3}, [], "grid.x = 3: an axis must be a list"),
    ({"x": []}, [], "grid.x = []: an axis needs at least one value"),
    ({"x": {"range": [0, 2, 0]}}, [], "allowed a step other than 0"),
    ({"x": {"linspace": [0, 1]}}, [], "allowed [start, stop, num]"),
    ({}, [{"x": [1, 2], "log": ["a"]}], "zip[0]: axes of unequal length (x: 2, log: 1)"),
    ({"x": [1]}, [{"x": [2]}], "axis x is given twice"),
])
def test_bad_grids_fail_with_one_line(grid, zips, message):
    with pytest.raises(ConfigError) as e:
        load_sweep({"kind": "test_count", "grid": grid, "zip": zips})
    assert message in str(e.value) and "\n" not in str(e.value)


def test_tasks_are_named_by_the_hash_of_the_resolved_spec_and_seeded_from_it():
    specs = [{"x": 1, "log": "l"}, {"x": 2, "log": "l"}, {"x": 1, "log": "l"}]
    a = prepare_tasks("test_count", specs)
    b = prepare_tasks("test_count", specs[::-1])
    assert len(a) == 2                                   # the duplicate is merged
    assert {t.task_id: t.seed for t in a} == {t.task_id: t.seed for t in b}
    t = a[0]
    digest = engine.task_hash(engine.get_kind("test_count"), t.spec)
    assert t.task_id == digest[:16]
    assert t.seed == int(np.random.SeedSequence(int(digest, 16)).generate_state(1, dtype=np.uint32)[0])
    assert a[0].seed != a[1].seed
    # an explicit seed is used as given; unit strings are resolved before hashing
    nav = prepare_tasks("navigate", [{"scenario": "phantom", "policy": "push", "seed": 7}])[0]
    assert nav.seed == 7 and nav.spec["overrides"] == {}
    s1 = prepare_tasks("steerability", [{"overrides": {"gradients": ["45 mT/m"]}}])[0]
    s2 = prepare_tasks("steerability", [{"overrides": {"gradients": [0.045]}}])[0]
    assert s1.task_id == s2.task_id and s1.seed is None


def test_task_hash_includes_the_mrinav_version(tmp_path, monkeypatch):
    """An upgrade of mrinav names every task anew: results of another version are not reused."""
    import mrinav

    log = tmp_path / "log"
    spec = [{"x": 1, "log": str(log)}]
    new = prepare_tasks("test_count", spec)[0]
    assert new.mrinav_version == mrinav.__version__
    kind = engine.get_kind("test_count")
    assert new.task_id == engine.task_hash(kind, new.spec, mrinav.__version__)[:16]
    assert engine.task_hash(kind, new.spec, "0.0.1") != engine.task_hash(kind, new.spec, mrinav.__version__)
    monkeypatch.setattr(mrinav, "__version__", "0.0.1")
    old_rows = run_tasks("test_count", spec, tmp_path / "out", serial=True, log=None)
    assert old_rows[0]["task_id"] != new.task_id and old_rows[0]["mrinav_version"] == "0.0.1"
    assert old_rows[0]["seed"] != new.seed                      # the derived seed follows the hash
    monkeypatch.setattr(mrinav, "__version__", new.mrinav_version)
    rows = run_tasks("test_count", spec, tmp_path / "out", serial=True, log=None)
    assert rows.n_run == 1 and rows.n_skipped == 0 and rows[0]["task_id"] == new.task_id
    assert log.read_text().split() == ["1", "1"]                # run again, not reused
    assert rows[0]["mrinav_version"] == mrinav.__version__


def test_register_task_kind_rejects_lambdas_and_silent_replacement():
    from mrinav.sweep.registry import get_kind, register_task_kind

    with pytest.raises(ValueError, match="module-level function"):
        register_task_kind("test_lambda", lambda spec, seed, d: {}, sweep_helpers.validate_count)
    again = register_task_kind("test_count", sweep_helpers.run_count, sweep_helpers.validate_count,
                               description="tests only: count executions")   # the same functions: no-op
    assert get_kind("test_count") == again
    with pytest.raises(ValueError, match="already registered"):
        register_task_kind("test_count", sweep_helpers.run_die, sweep_helpers.validate_die)
    assert get_kind("test_count").run is sweep_helpers.run_count


# ---------------------------------------------------------------------------------------
# A bad spec: exit 2, one line, nothing written, no task started
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("toml,message", [
    ('kind = "navigat"\n', "kind = 'navigat': unknown task kind; did you mean 'navigate'?"),
    ('kind = "navigate"\ngrids = {}\n', "unknown key 'grids' in top level; did you mean 'grid'?"),
    ('kind = "navigate"\n[grid]\npolicy = ["zero", "pull"]\n',
     "task 2 of 2 (policy='pull'): policy = 'pull': allowed: 'zero' or 'push'"),
    ('kind = "navigate"\n[base]\nscenario = "phantom"\n[grid]\nseed = [1, 2]\noverrides.bodee = ["x"]\n',
     "unknown scenario option 'bodee'"),
    ('kind = "steerability"\n[grid]\n"overrides.duty_cycle" = [0.5, 2.0]\n',
     "task 2 of 2 (overrides.duty_cycle=2.0): overrides: duty_cycle = 2.0: allowed range (0, 1]"),
    ('kind = "simulate"\n[base]\nscene = "chains-80"\n[grid.overrides.field]\nB0 = [["1 T", 0, 0], ["1 X", 0, 0]]\n',
     "scene 'chains-80': field.B0"),
    ('kind = "train"\n[base]\nalgo = "ppo"\ntask = "phantom"\n[grid]\nseed = [0, 90]\n',
     "task 2 of 2 (seed=90): seed = 90: allowed range [0, 89]"),
    ('kind = "train"\n[base]\nalgo = "sac"\nseed = 0\n[grid]\ntask = ["phantom", "phantomx"]\n',
     "task 2 of 2 (task='phantomx'): task = 'phantomx': allowed mrinav/Navigate-phantom-v0"),
    ('kind = "train"\n[base]\nalgo = "ppo"\ntask = "phantom"\nseed = 0\n[grid]\n"hyperparameters.n_stepz" = [8]\n',
     "hyperparameters: unknown key 'n_stepz' in top level; did you mean 'n_steps'?"),
    ('kind = "train"\n[base]\nalgo = "ppo"\ntask = "phantom"\nseed = 0\n[grid]\n"hyperparameters.gamma" = [0.9, 1.5]\n',
     "task 2 of 2 (hyperparameters.gamma=1.5): hyperparameters: gamma = 1.5: allowed range (0, 1]"),
    ('kind = "bench_controllers"\n[base]\nscenario = "phantom"\nseed = 10000\n[grid]\ncontroller = ["push", "pusj"]\n',
     "task 2 of 2 (controller='pusj'): controller = 'pusj': allowed zero, constant, push"),
    ('kind = "bench_controllers"\n[base]\ncontroller = "push"\nseed = 10000\n[grid]\nscenario = ["mrinav/Navigate-phantom-v0"]\ncondition = ["flow+30"]\n',
     "condition = 'flow+30': allowed nominal, radius+20"),
    ('kind = "bench_controllers"\n[base]\ncontroller = "pid"\nscenario = "phantom"\n[grid]\nseed = [1]\n'
     '"controller_settings.reference_fraction" = [7]\n',
     "controller_settings: controller 'pid' settings: reference_fraction = 7: allowed range [0, 1]"),
    ('kind = "bench_controllers"\n[base]\ncontroller = "push"\nscenario = "phantom"\nseed = 1\n[grid]\nseeds = [[1, 2]]\n',
     "seed, seeds: give exactly one"),
])
def test_bad_spec_exits_2_before_anything_starts(tmp_path, capsys, toml, message):
    f = tmp_path / "bad.toml"
    f.write_text(toml)
    out = tmp_path / "out"
    assert main(["sweep", str(f), "--out", str(out), "--serial", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("mrinav sweep: error: ") and "\n" not in err
    assert message in err
    assert not out.exists()


def test_dry_run_lists_the_tasks_and_writes_nothing(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('kind = "navigate"\n[grid]\nscenario = ["phantom", "tree3d"]\nseed = {range = [5, 8]}\n')
    assert main(["sweep", str(f), "--dry-run", "--out", str(tmp_path / "out")]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 7 and lines[-1] == "sweep: 6 navigate tasks over axes scenario, seed; 0 finished in " \
        + str(tmp_path / "out")
    assert "todo  seed=5  scenario='phantom', seed=5" in lines[0]
    assert not (tmp_path / "out").exists()
    assert main(["sweep", "--list-kinds"]) == 0
    kinds = [ln.split()[0] for ln in capsys.readouterr().out.splitlines()]
    assert {"navigate", "simulate", "steerability", "train", "bench_controllers"} <= set(kinds)


def test_bad_runner_option_fails_before_anything_is_written(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match=r"jobs = 0: allowed an integer in \[1, 4096\]"):
        run_tasks("steerability", steer_specs(2), out, jobs=0)
    with pytest.raises(ConfigError, match="choose one runner: serial and workers"):
        run_tasks("steerability", steer_specs(2), out, serial=True, workers=2)
    assert not out.exists()


# ---------------------------------------------------------------------------------------
# Resume, recorded errors, Ctrl-C
# ---------------------------------------------------------------------------------------


def test_resume_skips_finished_tasks_and_records_errors(tmp_path):
    log = tmp_path / "executions.log"
    out = tmp_path / "out"
    specs = [{"x": x, "log": str(log), "fail": x == 3} for x in range(5)]
    # Ctrl-C during the fourth task (serial): three rows kept, nothing half-written
    with pytest.raises(KeyboardInterrupt):
        run_tasks("test_count", [*specs[:3], {**specs[3], "interrupt": True}, specs[4]], out, serial=True,
                  log=None)
    assert_complete_task_dirs(out, 3)
    first = run_tasks("test_count", specs, out, serial=True, log=None)
    assert first.n_skipped == 3 and first.n_run == 2
    assert [r["status"] for r in first] == ["ok", "ok", "ok", "error", "ok"]
    err = first[3]["error"]
    assert err["type"] == "ValueError" and err["message"] == "x = 3 is not allowed by this test kind"
    assert "Traceback" in err["traceback"] and first[3]["result"] is None
    assert (out / "tasks" / first[0]["task_id"] / "output.txt").read_text() == "0\n"
    executed = log.read_text().split()
    assert executed == ["0", "1", "2", "3", "3", "4"]      # 0-2, interrupted 3, then 3 and 4
    # a rerun runs nothing; a deleted result runs again; --retry-errors reruns the error
    again = run_tasks("test_count", specs, out, serial=True, log=None)
    assert again.n_run == 0 and again.n_skipped == 5 and results_text(again) == results_text(first)
    import shutil

    shutil.rmtree(out / "tasks" / first[1]["task_id"])
    third = run_tasks("test_count", specs, out, serial=True, log=None, retry_errors=True)
    assert third.n_run == 2 and log.read_text().split()[-2:] == ["1", "3"]
    assert results_text(third) == results_text(first)
    assert_complete_task_dirs(out, 5)


def test_table_has_one_row_per_task_with_provenance(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(f'kind = "test_count"\n[base]\nlog = "{tmp_path / "log"}"\n[grid]\nx = [1, 2, 3]\n'
                    '[[zip]]\nfail = [false, true]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--serial", "--no-progress"]) == 1   # errors: exit 1
    rows = json.loads((out / "results.json").read_text())
    assert len(rows) == 6 and sum(r["status"] == "error" for r in rows) == 3
    meta = json.loads((out / "results.meta.json").read_text())
    assert meta["n_tasks"] == 6 and meta["metadata"]["axes"] == ["x", "fail"]
    import csv

    with open(out / "results.csv") as fh:
        table = list(csv.DictReader(fh))
    assert [r["params.x"] for r in table] == ["1", "1", "2", "2", "3", "3"]
    assert table[0]["result.x2"] == "1" and table[1]["result.x2"] == "" and table[1]["error"].startswith("ValueError")
    for col in ("seed", "wall_s", "host", "mrinav", "numpy", "numba", "casadi", "torch", "python", "git_commit"):
        assert col in table[0]
    assert table[0]["numpy"] == np.__version__ and float(table[0]["wall_s"]) > 0
    pq = pytest.importorskip("pyarrow.parquet")
    t = pq.read_table(out / "results.parquet")
    assert t.num_rows == 6 and t.schema.field("result.x2").type == "int64"
    assert t.column("params.x").to_pylist() == [1, 1, 2, 2, 3, 3]


# ---------------------------------------------------------------------------------------
# Runners: serial = pool = Dask; worker deaths
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dask_client():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                       env=dict(engine.PIN_ENV))
    client = distributed.Client(cluster)
    yield client
    client.close()
    cluster.close()


def test_serial_pool_and_dask_give_bitwise_equal_results(tmp_path, dask_client):
    specs = steer_specs(4)
    rand = [{"x": x, "log": str(tmp_path / "log")} for x in range(4)]   # seeded random draws
    runs = {}
    for name, kw in (("serial", {"serial": True}), ("pool", {"jobs": 2}), ("dask", {"client": dask_client})):
        a = run_tasks("steerability", specs, tmp_path / name / "steer", log=None, **kw)
        b = run_tasks("test_count", rand, tmp_path / name / "rand", log=None, **kw)
        assert {r["provenance"]["runner"] for r in a + b} == {name}
        assert all(r["status"] == "ok" for r in a + b)
        runs[name] = results_text(a) + results_text(b)
        if name != "serial":
            assert len({r["provenance"]["pid"] for r in a + b}) >= 1
            assert all(r["provenance"]["pid"] != os.getpid() for r in a + b)
    assert runs["serial"] == runs["pool"] == runs["dask"]
    assert len(set(runs["serial"][4:])) == 4                  # distinct seeds, distinct draws


def test_a_killed_pool_worker_leaves_no_half_written_result_and_is_retried(tmp_path):
    markers = tmp_path / "markers"
    markers.mkdir()
    out = tmp_path / "out"
    specs = [{"x": x, "markers": str(markers)} for x in range(3)]
    rows = run_tasks("test_die", specs, out, jobs=2, log=None)
    assert [r["status"] for r in rows] == ["ok"] * 3
    assert sorted(p.name for p in markers.iterdir()) == ["0.died", "1.died", "2.died"]   # each died once
    assert_complete_task_dirs(out, 3)
    for r in rows:   # the folder holds the successful attempt only, not the killed one's file
        assert r["result"]["pid_file_count"] == 1
        assert len(list((out / "tasks" / r["task_id"]).glob("attempt-*.txt"))) == 1
    # a task that kills its worker every time is recorded as an error after MAX_DEATHS attempts
    bad = run_tasks("test_die", [{"x": 9, "markers": str(markers), "always": True}], tmp_path / "bad", jobs=1,
                    log=None)
    assert bad[0]["status"] == "error" and bad[0]["error"]["type"] == "WorkerDied"
    assert f"died {engine.MAX_DEATHS} times" in bad[0]["error"]["message"]
    assert_complete_task_dirs(tmp_path / "bad", 1)


def test_a_killed_dask_worker_is_retried(tmp_path, dask_client):
    markers = tmp_path / "markers"
    markers.mkdir()
    out = tmp_path / "out"
    rows = run_tasks("test_die", [{"x": x, "markers": str(markers)} for x in range(2)], out, client=dask_client,
                     log=None)
    assert [r["status"] for r in rows] == ["ok", "ok"] and [r["result"]["x"] for r in rows] == [0, 1]
    assert sorted(p.name for p in markers.iterdir()) == ["0.died", "1.died"]
    assert_complete_task_dirs(out, 2)   # the killed attempts' .part folders are removed


# ---------------------------------------------------------------------------------------
# The shipped kinds (in this process: the compiled kernels are shared with the other tests)
# ---------------------------------------------------------------------------------------


def test_navigate_kind_matches_the_episode_runner(tmp_path):
    from mrinav.envs.navigate_run import play_episode
    from mrinav.envs.scenarios import make_scenario

    rows = run_tasks("navigate", [{"scenario": "artery_clinical", "policy": p, "seed": 3} for p in ("zero", "push")],
                     tmp_path / "nav", serial=True, log=None)
    for r, pol in zip(rows, ("zero", "push")):
        ref, _, _ = play_episode(make_scenario("artery_clinical"), pol, seed=3)
        assert r["status"] == "ok" and r["seed"] == 3
        for key in ("success", "steps", "sim_time_s", "final_segment", "return", "tracking_error_m"):
            assert r["result"][key] == ref[key], key
    assert [r["result"]["policy"] for r in rows] == ["zero", "push"] and rows[1]["result"]["success"]


def test_navigate_kind_takes_the_fluid_and_records_it(tmp_path):
    from mrinav.sweep.kinds import validate_navigate

    spec = {"scenario": "phantom", "policy": "zero", "seed": 1, "max_steps": 3,
            "overrides": {"fluid": {"name": "glycerol_water", "mass_fraction": 0.6, "temperature": "20 degC"}}}
    rows = run_tasks("navigate", [spec], tmp_path / "nav", serial=True, log=None)
    assert rows[0]["status"] == "ok"
    fl = rows[0]["result"]["fluid"]
    assert fl["name"] == "glycerol_water_0.6" and fl["viscosity_pa_s"] == pytest.approx(0.0109, rel=0.01)
    with pytest.raises(ConfigError, match="fluid") as e:
        validate_navigate({"scenario": "phantom", "overrides": {"fluid": "honey"}})
    assert "\n" not in str(e.value)


def test_simulate_kind_writes_the_run_into_its_task_folder(tmp_path):
    spec = tmp_path / "sim.toml"
    spec.write_text('kind = "simulate"\n[base]\nscene = "three-particles"\n'
                    '[base.overrides]\nt_end = "2 us"\noutput = {frames = 3, xyz = false}\n'
                    '[grid.overrides.field]\nB0 = [["1 T", 0, 0], ["3 T", 0, 0]]\n')
    rows = run_sweep(spec, tmp_path / "out", serial=True, log=None)
    assert [r["status"] for r in rows] == ["ok", "ok"]
    for r in rows:
        d = tmp_path / "out" / "tasks" / r["task_id"]
        assert r["result"]["files"] == ["trajectory.npz", "summary.json"]
        summary = json.loads((d / "summary.json").read_text())
        assert r["result"]["n_steps"] == summary["n_steps"] and r["result"]["chains"] == summary["chains"]
        assert r["seed"] == 0 and "wall_s" not in r["result"]
    assert rows[0]["spec"]["scene"]["field"]["B0"] == [1.0, 0.0, 0.0]
    assert rows[0]["params"] == {"overrides.field.B0": ["1 T", 0, 0]}


# ---------------------------------------------------------------------------------------
# train and bench_controllers
# ---------------------------------------------------------------------------------------


def test_a_tiny_train_sweep_runs_each_training_in_its_task_folder(tmp_path):
    pytest.importorskip("stable_baselines3")
    spec = tmp_path / "train.toml"
    spec.write_text('kind = "train"\n[base]\nalgo = "ppo"\ntask = "phantom"\ntotal_steps = 1024\n'
                    '[base.hyperparameters]\nn_envs = 4\nn_steps = 128\nbatch_size = 256\nn_epochs = 1\n'
                    'eval_freq = 1024\neval_episodes = 2\nfinal_eval_episodes = 2\n'
                    '[grid]\nseed = [0, 1]\n')
    out = tmp_path / "out"
    rows = run_sweep(spec, out, serial=True, log=None)
    assert [r["status"] for r in rows] == ["ok", "ok"] and [r["seed"] for r in rows] == [0, 1]
    for r, first in zip(rows, (0, 100)):
        run = out / "tasks" / r["task_id"] / "run"
        for f in ("policy.zip", "best_policy.zip", "summary.json", "evaluations.json", "hyperparams.toml"):
            assert (run / f).exists(), f
        res = r["result"]
        assert res == json.loads((run / "summary.json").read_text())
        assert res["env_steps"] == 1024 and res["task"] == "mrinav/Navigate-phantom-v0" and res["out"] == "run"
        assert res["seeds"]["training_envs"] == [first, first + 3]
        assert res["hyperparameters"] == r["spec"]["hyperparameters"] and res["hyperparameters"]["n_envs"] == 4
        assert res["hyperparameters"]["gamma"] == 0.99                      # the packaged default, resolved
        assert res["command"].endswith(f"--seed {r['seed']} --out run --hyperparams hyperparams_in.toml")
        assert ".part" not in json.dumps(res)                              # no path of the unfinished folder
    assert rows[0]["task_id"] != rows[1]["task_id"]
    assert run_sweep(spec, out, serial=True, log=None).n_skipped == 2     # resume


BENCH_TIMING = {"decision_ms_median", "decision_ms_p99", "decision_ms_max", "decision_ms"}


def bench_numbers(report: dict) -> tuple[list, list]:
    """The report's cells and episodes without the decision times (the only wall-clock numbers)."""
    def strip(rows):
        return [json.dumps({k: v for k, v in r.items() if k not in BENCH_TIMING}, sort_keys=True) for r in rows]

    return strip(report["results"]), strip(report["episodes"])


def test_bench_controllers_gives_equal_results_serially_on_the_pool_and_on_dask(dask_client):
    from mrinav.bench import controllers as bc

    kw = dict(scenarios=["phantom"], controllers=["zero", "push"], episodes=3, seed=4, chunk=2, progress=False)
    reports = {"serial": bc.benchmark(**kw)[0], "pool": bc.benchmark(jobs=2, **kw)[0],
               "dask": bc.benchmark(client=dask_client, **kw)[0]}
    for name, rep in reports.items():
        assert rep["sweep"]["runner"] == name and rep["sweep"]["tasks"] == 4   # 2 controllers x 2 chunks
        assert [e["seed"] for e in rep["episodes"]] == [10_004, 10_005, 10_006] * 2
    assert bench_numbers(reports["serial"]) == bench_numbers(reports["pool"]) == bench_numbers(reports["dask"])
    cells = reports["serial"]["results"]
    assert [c["controller"] for c in cells] == ["zero", "push"] and cells[1]["successes"] == 3


def test_bench_controllers_cli_on_a_scheduler_with_resume(tmp_path, dask_client, capsys):
    out, tasks = tmp_path / "b.json", tmp_path / "tasks"
    argv = ["bench", "controllers", "--json", str(out), "--scenarios", "artery_clinical", "--controllers", "zero",
            "push", "--episodes", "2", "--no-plots", "--no-progress", "--scheduler", dask_client.scheduler.address,
            "--sweep-dir", str(tasks)]
    assert main(argv) == 0
    assert f"dask: 2 workers at {dask_client.scheduler.address}" in capsys.readouterr().err
    first = json.loads(out.read_text())
    assert first["sweep"]["runner"] == "dask" and first["sweep"]["run"] == first["sweep"]["tasks"] == 4
    assert len([p for p in (tasks / "tasks").iterdir()]) == 4
    assert main(argv) == 0                                            # resumed: every task reused
    again = json.loads(out.read_text())
    assert again["sweep"]["run"] == 0 and again["sweep"]["skipped"] == 4
    assert bench_numbers(again) == bench_numbers(first)
    assert again["results"] == first["results"]                       # decision times too: the same rows
