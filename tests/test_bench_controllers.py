"""``mrinav bench controllers``: information flow, end-to-end run, statistics, determinism."""

import json

import numpy as np
import pytest

from mrinav.bench import controllers as bc
from mrinav.cli import main
from mrinav.controllers import Controller
from mrinav.nav.scanner import SCANNERS

from controller_helpers import temporary_controller

RESULT_KEYS = {"scenario", "controller", "episodes", "successes", "success_rate", "success_ci", "time_to_target_s",
               "gradient_rms_T_per_m", "derated_fraction", "tracking_error_rms_m", "decision_ms_median",
               "decision_ms_p99", "solver_failures"}


class Spy(Controller):
    """Records every call it receives (and pushes like `push`)."""

    name = "spy"
    calls: list = []

    def __init__(self, *args, **kwargs):
        Spy.calls.append(("init", args, kwargs))
        super().__init__(*args, **kwargs)

    def reset(self, *args, **kwargs):
        Spy.calls.append(("reset", args, kwargs))
        super().reset(*args, **kwargs)

    def act(self, *args, **kwargs):
        Spy.calls.append(("act", args, kwargs))
        return super().act(*args, **kwargs)

    def command(self, observation):
        from mrinav.envs.policies import push_policy
        return push_policy(observation, self.knowledge.dim, self.knowledge.n_bodies)


@pytest.fixture
def spy():
    Spy.calls = []
    with temporary_controller("spy", Spy):
        yield Spy


def test_controller_receives_the_observation_only(spy):
    from mrinav.envs.navigate import NavigateEnv
    from mrinav.envs.policies import push_policy
    from mrinav.envs.scenarios import Scenario

    res = bc.run_episode("phantom", "spy", 10_003)
    kinds = [c[0] for c in spy.calls]
    assert kinds[0] == "init" and kinds[1] == "reset" and kinds.count("act") == res["steps"] > 10
    _, args, kwargs = spy.calls[0]
    assert len(args) == 1 and isinstance(args[0], Scenario) and kwargs == {}    # built from the scenario
    # the controller's own seed, from a stream independent of the environment's: not the episode seed
    assert spy.calls[1][1] == (bc.controller_seed(10_003, 0),) and spy.calls[1][2] == {}
    assert spy.calls[1][1] != (10_003,) and res["controller_seed"] == spy.calls[1][1][0]
    n_obs = NavigateEnv("phantom").observation_space.shape[0]
    for kind, args, kwargs in spy.calls[2:]:
        assert kind == "act" and kwargs == {} and len(args) == 1
        (obs,) = args
        assert type(obs) is np.ndarray and obs.dtype == np.float32 and obs.shape == (n_obs,)
        assert not obs.flags.writeable
    # the observations it got are the environment's, step by step (same seed, same commands)
    env = NavigateEnv("phantom")
    o, _ = env.reset(seed=10_003)
    for kind, (obs,), _ in spy.calls[2:]:
        np.testing.assert_array_equal(obs, o)
        o, *_ = env.step(push_policy(obs, 2, 1))


def test_wilson_interval_known_values():
    # Wilson score 95 % intervals (z = 1.959964), e.g. Brown, Cai & DasGupta (2001) conventions
    assert bc.wilson_interval(0, 10) == pytest.approx((0.0, 0.27753), abs=5e-5)
    assert bc.wilson_interval(5, 10) == pytest.approx((0.23659, 0.76341), abs=5e-5)
    assert bc.wilson_interval(10, 10) == pytest.approx((0.72247, 1.0), abs=5e-5)
    assert bc.wilson_interval(1, 2) == pytest.approx((0.09453, 0.90547), abs=5e-5)
    assert bc.wilson_interval(45, 50) == pytest.approx((0.78641, 0.95653), abs=5e-5)
    with pytest.raises(ValueError):
        bc.wilson_interval(3, 2)


def test_seed_protocol():
    assert bc.evaluation_seeds(3, 5) == [10_005, 10_006, 10_007]
    assert min(bc.evaluation_seeds(50, 0)) >= bc.EVAL_SEED_BASE


def test_episode_is_deterministic():
    a = bc.run_episode("tree3d", "pid", 10_001)
    bc.run_episode("tree3d", "pid", 10_002)            # a different episode in between (cached objects)
    bc.run_episode("phantom", "lqr", 10_001)
    b = bc.run_episode("tree3d", "pid", 10_001)
    timing = {"decision_ms_median", "decision_ms_p99", "decision_ms_max"}
    assert {k: v for k, v in a.items() if k not in timing} == {k: v for k, v in b.items() if k not in timing}
    assert a["steps"] > 50


def test_metrics_measure_something():
    z = bc.run_episode("phantom", "zero", 10_000)
    assert z["gradient_rms_T_per_m"] == 0.0 and z["derated_fraction"] == 0.0
    assert z["tracking_error_rms_m"] > 0.0 and z["limit_violations"] == 0
    c = bc.run_episode("phantom", "constant", 10_000)
    # a full command on one axis: plateau 40 mT/m for ~half of every cycle
    assert 0.5 * 0.040 < c["gradient_rms_T_per_m"] < 0.040
    # coil heating: a scanner with a low RMS limit derates a constant full command
    hot = {"scanner": {**SCANNERS["clinical"].model_dump(), "rms_gradient": 0.01, "thermal_time_constant": 1.0}}
    d = bc.run_episode("phantom", "constant", 10_000, scenario_overrides=hot)
    assert d["derated_fraction"] > 0.5 and c["derated_fraction"] == 0.0


def test_end_to_end_tiny_grid(tmp_path, capsys):
    out = tmp_path / "bench.json"
    rc = main(["bench", "controllers", "--json", str(out), "--scenarios", "phantom,artery_clinical",
               "--controllers", "zero", "push", "--episodes", "2", "--seed", "7", "--no-progress"])
    assert rc == 0
    data = json.loads(out.read_text())
    assert len(data["results"]) == 4
    for r in data["results"]:
        assert RESULT_KEYS <= set(r)
        assert r["episodes"] == 2 and 0 <= r["successes"] <= 2
        lo, hi = r["success_ci"]
        assert 0.0 <= lo <= r["success_rate"] <= hi <= 1.0
        assert r["decision_ms_p99"] >= r["decision_ms_median"] > 0.0
    assert {s["name"] for s in data["scenarios"]} == {"phantom", "artery_clinical"}
    for s in data["scenarios"]:
        assert {"name", "feasibility_ratio", "explanation"} <= set(s)
        assert "ratio" in s["explanation"]
    art = next(s for s in data["scenarios"] if s["name"] == "artery_clinical")
    # worst case infeasible, yet its own starts can be won in part: the label says so, with the bound
    assert art["feasibility_ratio"] < 1 and not art["feasible"] and art["label"] == "partly feasible"
    assert art["chance"] + 0.1 < art["success_bound"] < 0.99 and "at most" in art["explanation"]
    # paired seeds, disjoint from tuning seeds
    seeds = {(e["scenario"], e["controller"]): [] for e in data["episodes"]}
    for e in data["episodes"]:
        seeds[(e["scenario"], e["controller"])].append(e["seed"])
    assert all(v == [10_007, 10_008] for v in seeds.values())
    md = out.with_suffix(".md").read_text()
    assert md.count("\n| phantom") == 2 and "artery_clinical" in md
    assert (tmp_path / "bench_success.png").stat().st_size > 1000
    assert (tmp_path / "bench_decision_ms.png").stat().st_size > 1000
    # the README table regenerates from the JSON alone
    import runpy
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- controller-table:start -->\nold\n<!-- controller-table:end -->\nrest\n")
    from pathlib import Path
    script = Path(__file__).resolve().parents[1] / "experiments" / "controller_table.py"
    import sys
    argv = sys.argv
    sys.argv = [str(script), str(out), "--readme", str(readme)]
    try:
        runpy.run_path(str(script), run_name="__main__")
    finally:
        sys.argv = argv
    text = readme.read_text()
    assert "old" not in text and text.startswith("intro") and text.endswith("rest\n")
    assert bc.markdown_table(data) in text


def test_bad_input_exits_2(tmp_path, capsys):
    out = tmp_path / "x.json"
    assert main(["bench", "controllers", "--json", str(out), "--controllers", "bogus"]) == 2
    err = capsys.readouterr().err
    assert "bogus" in err and "push" in err and "lqr" in err
    assert main(["bench", "controllers", "--json", str(out), "--scenarios", "nowhere"]) == 2
    assert "phantom" in capsys.readouterr().err
    assert main(["bench", "controllers", "--json", str(out), "--episodes", "0"]) == 2
    assert main(["bench", "controllers", "--json", str(out), "--settings", '{"pid": {"kq": 1}}']) == 2
    assert "kq" in capsys.readouterr().err
    for opt in ("--chunk", "--jobs", "--workers"):
        assert main(["bench", "controllers", "--json", str(out), opt, "0"]) == 2
        assert f"{opt} = 0: allowed an integer in [1, 4096]" in capsys.readouterr().err
    with pytest.raises(SystemExit) as ex:          # one runner at a time
        main(["bench", "controllers", "--json", str(out), "--jobs", "2", "--workers", "2"])
    assert ex.value.code == 2 and "not allowed with argument" in capsys.readouterr().err
    assert not out.exists()


class Boom(Controller):
    """Raises on its third decision (an episode that fails inside a sweep task)."""

    name = "boom"

    def on_reset(self, seed):
        self.n = 0

    def command(self, observation):
        self.n += 1
        if self.n == 3:
            raise FloatingPointError("boom: the third decision fails")
        return np.zeros(self.knowledge.dim)


def test_an_episode_that_raises_fails_the_benchmark_with_one_line(tmp_path, capsys):
    with temporary_controller("boom", Boom):
        out = tmp_path / "x.json"
        rc = main(["bench", "controllers", "--json", str(out), "--scenarios", "phantom", "--controllers", "zero",
                   "boom", "--episodes", "3", "--chunk", "2", "--no-progress", "--serial"])   # registered in-process
        assert rc == 1 and not out.exists()
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1] == ("mrinav bench controllers: 2 of 4 tasks raised; the first (boom on phantom, nominal, "
                           "seeds 10000–10001): FloatingPointError: boom: the third decision fails")
        assert any("Traceback" in line for line in err[:-1])     # the task's traceback above it


def test_episodes_do_not_depend_on_the_chunking():
    """Episodes are pure functions of their arguments: how the seeds are cut into sweep tasks
    (and the controllers reused between them) changes nothing but the decision times."""
    timing = {"decision_ms_median", "decision_ms_p99", "decision_ms_max"}

    def strip(report):
        return [{k: v for k, v in e.items() if k not in timing} for e in report["episodes"]]

    one, _ = bc.benchmark(["phantom"], ["push", "lqr"], 3, 3, chunk=1, progress=False)
    three, _ = bc.benchmark(["phantom"], ["push", "lqr"], 3, 3, chunk=3, progress=False)
    assert (one["sweep"]["tasks"], three["sweep"]["tasks"]) == (6, 2)
    assert strip(one) == strip(three) and len(strip(one)) == 6
    assert [e["seed"] for e in one["episodes"]] == [10_003, 10_004, 10_005] * 2


def test_help(capsys):
    for argv in (["bench", "--help"], ["bench", "controllers", "--help"]):
        with pytest.raises(SystemExit) as ex:
            main(argv)
        assert ex.value.code == 0
    out = capsys.readouterr().out
    assert "controllers" in out and "--episodes" in out and "10000 + S + i" in out


def test_controller_seeds_are_their_own_stream():
    from mrinav.bench.rollout import controller_seed

    seeds = [controller_seed(10_000 + i, j) for i in range(50) for j in range(16)]
    assert len(set(seeds)) == len(seeds) and all(0 <= x < 2**32 for x in seeds)
    assert controller_seed(10_000, 0) == controller_seed(10_000, 0)
    # not the environment's stream: the first draws differ from default_rng(seed)'s
    env_draw = np.random.default_rng(10_000).random(4)
    ctrl_draw = np.random.default_rng(controller_seed(10_000, 0)).random(4)
    assert not np.allclose(env_draw, ctrl_draw)
    assert controller_seed(10_000, 0) not in range(10_000, 10_000 + 100_000)


def test_each_bolus_of_a_train_resets_the_controller_with_its_own_seed(spy):
    eps = bc.run_train("bifurcation_heat", "spy", 10_001, 3, max_steps=3)
    resets = [c[1] for c in spy.calls if c[0] == "reset"]
    assert resets == [(bc.controller_seed(10_001, j),) for j in range(3)]
    assert [e["controller_seed"] for e in eps] == [r[0] for r in resets]


def _synthetic_report():
    """Three controllers on one rung, 4 trains of 4 boluses, outcomes by hand."""
    wins = {"a": [1, 1, 1, 1] * 4, "b": [1, 0, 1, 0] * 4, "o": [1] * 16}
    eps, results = [], []
    for c, w in wins.items():
        mine = [{"scenario": "r", "condition": "nominal", "controller": c, "seed": 10_000 + i // 4, "bolus": i % 4,
                 "success": bool(x)} for i, x in enumerate(w)]
        eps += mine
        results.append({"scenario": "r", "condition": "nominal", "controller": c, "privileged": c == "o",
                        "episodes": 16, "trains": 4, "success_rate": sum(w) / 16})
    return {"episodes": eps, "results": results, "controllers": {}}


def test_paired_tests_every_pair_with_holm_and_trains():
    rows = bc.paired_tests(_synthetic_report())
    assert [(r["a"], r["b"]) for r in rows] == [("a", "b"), ("a", "o"), ("b", "o")]
    ab = rows[0]
    assert ab["best_non_privileged"] == "a" and ab["vs_best"] and not rows[2]["vs_best"]
    assert (ab["pairs"], ab["only_a"], ab["only_b"]) == (16, 8, 0)
    assert ab["p_value"] == pytest.approx(2 / 2**8)
    assert ab["trains"] == {"clusters": 4, "only_a": 4, "only_b": 0, "ties": 0, "p_value": 0.125}
    assert rows[1]["p_value"] == 1.0 and rows[1]["trains"]["ties"] == 4
    assert rows[2]["p_value"] == ab["p_value"]          # b vs o: the same 8 discordant pairs
    assert ab["p_holm"] == rows[2]["p_holm"] == pytest.approx(3 * ab["p_value"])   # Holm: 3p, max(3p, 2p)


def test_rl_aggregates_need_two_training_seeds():
    rep = _synthetic_report()
    for c, seed, rate in (("rl:p0", 0, 0.8), ("rl:p1", 1, 0.9), ("rl:p2", 2, 0.7), ("rl:q", 0, 0.5)):
        cmd = (f"mrinav train --algo ppo --task r --seed {seed} --out runs/x{seed}" if c != "rl:q"
               else "mrinav train --algo sac --task r --seed 0")
        rep["controllers"][c] = {"design": {"r": {"command": cmd, "seed": seed}}}
        rep["results"].append({"scenario": "r", "condition": "nominal", "controller": c, "privileged": False,
                               "episodes": 16, "trains": 4, "success_rate": rate})
    rows = {r["recipe"]: r for r in bc.rl_aggregates(rep)}
    ppo = rows["mrinav train --algo ppo --task r"]
    assert ppo["training_seeds"] == [0, 1, 2] and ppo["metrics"]["runs"] == 3
    assert ppo["metrics"]["mean"]["value"] == pytest.approx(0.8)
    assert ppo["metrics"]["optimality_gap"]["value"] == pytest.approx(0.2)
    lo, hi = ppo["metrics"]["iqm"]["ci"]
    assert 0.7 - 1e-12 <= lo <= hi <= 0.9 + 1e-12
    sac = rows["mrinav train --algo sac --task r"]
    assert sac["metrics"] is None and "one training seed" in sac["note"]


def test_default_benchmark_is_the_whole_ladder_on_the_pool(monkeypatch, tmp_path, capsys):
    """`mrinav bench controllers --json F` alone: every rung, every registered controller and the
    shipped policies, on a process pool of one process per core, slow solvers on fewer seeds."""
    from mrinav.commands import bench_controllers as cmd
    from mrinav.envs.scenarios import SCENARIOS

    seen = {}

    def fake(scenarios, controllers, episodes, seed, **kw):
        seen.update(scenarios=scenarios, controllers=controllers, episodes=episodes, **kw)
        raise bc.BenchTaskError("stop here", [{}])

    monkeypatch.setattr(cmd, "benchmark", fake)
    monkeypatch.setattr("os.cpu_count", lambda: 3)
    assert main(["bench", "controllers", "--json", str(tmp_path / "b.json"), "--no-progress"]) == 1
    assert set(seen["scenarios"]) == {"phantom", "bifurcation_heat", "tree_lookahead", "tree_estimation", "tree3d",
                                      "artery_clinical", "arteriole_bead"} and set(seen["scenarios"]) <= set(SCENARIOS)
    assert seen["controllers"] is None and seen["jobs"] == 3 and seen["episodes"] == bc.DEFAULT_EPISODES
    names = bc.default_controllers()
    assert {"nmpc", "nmpc_ipopt", "nmpc_ekf", "oracle", "push", "lookahead"} <= set(names)
    assert any(n.startswith("rl:") for n in names)
    assert bc.resolve_episodes(100, names, None) == {"nmpc_ipopt": 10, "oracle_plan": 25}
    assert bc.resolve_episodes(5, names, None) == {}
    assert bc.resolve_episodes(100, names, {}) == {}


def test_fewer_episodes_for_a_controller_stay_paired():
    lines = []
    rep, _ = bc.benchmark(["phantom"], ["zero", "push"], 4, 0, progress=False, episodes_for={"push": 2},
                          log=lines.append)
    assert "push: the first 2" in lines[0] and "serially" in lines[0]      # the plan, printed
    by = {r["controller"]: r for r in rep["results"]}
    assert by["zero"]["episodes"] == 4 and by["push"]["episodes"] == 2
    assert rep["protocol"]["episodes_by_controller"] == {"zero": 4, "push": 2}
    pair = rep["paired"][0]
    assert pair["pairs"] == 2                    # the seeds both ran
    assert pair["best_non_privileged"] == "zero"   # push ran fewer seeds: not the reference
    with pytest.raises(bc.ConfigError if hasattr(bc, "ConfigError") else Exception, match="episodes-for"):
        bc.benchmark(["phantom"], ["push"], 4, 0, progress=False, episodes_for={"push": 0})
