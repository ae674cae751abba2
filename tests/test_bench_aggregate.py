"""Size regulation: the agg_* controllers, their law, and `mrinav bench aggregate`."""

import json

import numpy as np
import pytest

from mrinav import laws


def test_kinetic_time_inverts_kinetic_size_and_capped_moment():
    for phi in (0.05, 0.15, 0.2):
        for size in (1.5, 3.0, 10.0):
            assert laws.kinetic_size(laws.kinetic_time(size, phi), phi) == pytest.approx(size, rel=1e-12)
    c, ms = 2e-15, 1e-15
    assert laws.capped_linear_moment(0.1, c, ms) == pytest.approx(2e-16)
    assert laws.capped_linear_moment(3.0, c, ms) == pytest.approx(ms)
    assert laws.capped_linear_moment(0.0, c, ms) == 0.0


def test_size_law_controller_design_from_the_laws_and_interface():
    from mrinav.config import ConfigError
    from mrinav.controllers import ControllerProtocol, make_controller
    from mrinav.controllers.aggregation import aggregate_scenario
    from mrinav.controllers.base import NotApplicable

    scn = aggregate_scenario("size")
    c = make_controller("agg_size_law", scn)
    assert isinstance(c, ControllerProtocol)
    k = c.knowledge
    d = c.design()
    # the law's time to the target at the chosen field is plan_fraction of the budget
    t_star = laws.kinetic_time(k.target_size, k.area_fraction) * k.magnetic_time(d["field_T"])
    assert t_star == pytest.approx(c.settings.plan_fraction * k.budget_steps * k.step_time, rel=1e-9)
    assert 0 < d["field_fraction"] < 1
    n = k.size_index
    obs = np.zeros(n + 4 + 4, np.float32)
    c.reset(0)
    a = c.act(obs)                                          # estimate ⟨N⟩ = 0: field on
    assert a.dtype == np.float32 and a[0] == pytest.approx(2 * d["field_fraction"] - 1, abs=1e-6)
    obs[n] = 1.0                                            # estimate at the target: off
    assert c.act(obs)[0] == -1.0
    obs[n] = 0.95                                           # within the band: stays off
    assert c.act(obs)[0] == -1.0
    with pytest.raises(NotApplicable):
        make_controller("agg_size_law", "phantom")          # a navigation scenario
    with pytest.raises(ConfigError, match="plan_fraction"):
        make_controller("agg_size_law", scn, plan_fraction=2.0)


def test_bench_aggregate_rows_paired_seeds_and_cli(tmp_path):
    from mrinav.bench import aggregate as ba
    from mrinav.bench.controllers import wilson_interval
    from mrinav.cli import main

    rep = ba.benchmark(["agg_off", "agg_size_law"], episodes=2, seed=0, keep_episodes=True, speed_rounds=0)
    assert rep["loop_speed"] is None
    rows = {r["controller"]: r for r in rep["results"]}
    for r in rows.values():
        for key in ("scenario", "controller", "episodes", "successes", "success_rate", "success_ci",
                    "decision_ms_median", "decision_ms_p99", "final_size_mean", "size_error_mean"):
            assert key in r
        assert r["success_ci"] == list(wilson_interval(r["successes"], r["episodes"]))
        assert r["seeds"] == rep["seeds"][::len(rep["seeds"]) - 1]
    assert rows["agg_off"]["successes"] == 0 and rows["agg_off"]["final_size_mean"] < 1.2
    assert rows["agg_size_law"]["successes"] >= 1
    assert [e["seed"] for e in rep["episodes"]["agg_off"]] == [e["seed"] for e in rep["episodes"]["agg_size_law"]]
    assert rep["paired"][0]["controller"] == "agg_off"
    md = ba.markdown_table(rep)
    assert "| agg_size_law |" in md and "Paired against agg_size_law" in md
    out = tmp_path / "agg.json"
    assert main(["bench", "aggregate", "--json", str(out), "--episodes", "1", "--controllers", "agg_off",
                 "--speed-rounds", "1"]) == 0
    data = json.loads(out.read_text())
    speed = {r["env"]: r for r in data["loop_speed"]}
    assert set(speed) == set(ba.SPEED_IDS)
    assert speed["mrinav/Aggregate-size-v1"]["neighbour_list"] and not speed["mrinav/Aggregate-size-v0"]["neighbour_list"]
    for r in speed.values():      # the same result: the backends agree after the same actions
        assert r["speedup"] > 0 and r["max_position_difference_radii_after_10_steps"] < 1e-9
    assert data["results"][0]["controller"] == "agg_off" and out.with_suffix(".md").exists()
