"""``oracle_plan``: the planning reference on the true plant (mrinav.controllers.planner)."""

from __future__ import annotations

import numpy as np
import pytest

from mrinav.bench.rollout import _controller, _env, _key, run_episode
from mrinav.controllers import controller_names, is_privileged, make_controller
from mrinav.controllers.base import NotApplicable
from mrinav.envs.scenarios import make_scenario

V1 = {"physics": "v1"}
SMALL = {"population": 24, "iterations": 3}


def test_registered_privileged_and_refuses_to_act_without_the_plant():
    assert "oracle_plan" in controller_names() and is_privileged("oracle_plan")
    scn = make_scenario("tree_lookahead", **V1)
    ctrl = make_controller("oracle_plan", scn, **SMALL)
    assert ctrl.privileged and ctrl.plant_access
    ctrl.reset(1)
    env = _env("tree_lookahead", _key(V1), True)
    obs, _ = env.reset(seed=5001)
    with pytest.raises(RuntimeError, match="bind_plant"):
        ctrl.act(obs)
    with pytest.raises(Exception, match="elites"):
        make_controller("oracle_plan", scn, population=8, elites=8)
    with pytest.raises(NotApplicable, match="one body"):
        make_controller("oracle_plan", make_scenario("phantom_swarm"))


def test_plant_view_is_a_copy():
    env = _env("tree_lookahead", _key(V1), True)
    env.reset(seed=5002)
    view = env.unwrapped.plant_view()
    st = view.state()
    before = env.unwrapped.core.pos.copy()
    st["pos"][...] += 1.0
    assert np.array_equal(env.unwrapped.core.pos, before)
    assert view.params is env.unwrapped.params and view.max_steps == env.unwrapped.scenario.max_episode_steps


def test_rollouts_predict_the_plant_and_the_episode_is_deterministic():
    """Every played command takes the plant exactly where the planner's rollout said (the
    plant is deterministic; the rollouts draw their own measurement noise), and a rerun of the
    seed gives the same episode."""
    r1 = run_episode("tree_lookahead", "oracle_plan", 5001, scenario_overrides=V1, controller_settings=SMALL)
    ctrl = _controller("oracle_plan", _key(SMALL), "tree_lookahead", _key(V1))
    st = dict(ctrl.stats)
    assert st["searches"] >= 1 and st["rollouts"] > 0 and st["prediction_mismatches"] == 0
    env = _env("tree_lookahead", _key(V1), True)
    core = next(iter(ctrl._cores.values()))[1]
    assert core.keys[0] != env.unwrapped.core.keys[0]        # not the episode's noise
    r2 = run_episode("tree_lookahead", "oracle_plan", 5001, scenario_overrides=V1, controller_settings=SMALL)
    for k in ("success", "outcome", "steps", "return", "sim_time_s"):
        assert r1[k] == r2[k]
    if r1["success"]:
        assert st["winning_plan_cycle"] is not None
    else:
        assert st["best"]["outcome"] != 1
