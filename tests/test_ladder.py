"""The task ladder: per-task ids and their limits, one task everywhere, rung-only behaviour."""

import warnings

from mrinav.envs.navigate import ignore_v0_deprecation

import gymnasium as gym
import numpy as np
import pytest

import mrinav  # noqa: F401  (registers the environments)
from mrinav._registration import TASK_STEPS, task_id
from mrinav.envs._core import navigate_step_ref, obs_fields, obs_size
from mrinav.envs.ladder import LadderOptions
from mrinav.envs.policies import push_policy
from mrinav.envs.scenarios import SCENARIOS, make_scenario

from core_helpers import reset_ended

OLD = ("phantom", "phantom_swarm", "tree3d", "artery_clinical", "arteriole_bead")
NEW = ("bifurcation_heat", "tree_lookahead")


def test_every_preset_has_a_task_id_with_its_own_limit():
    from mrinav._registration import NO_V0

    assert set(TASK_STEPS) == set(SCENARIOS)
    for name in SCENARIOS:
        steps = make_scenario(name).max_episode_steps
        assert TASK_STEPS[name] == steps
        tid = task_id(name, 1 if name in NO_V0 else 0)
        assert gym.spec(tid).max_episode_steps == steps
        env = gym.make(tid)
        assert env.spec.max_episode_steps == steps and env.unwrapped.scenario.name == name
        env.close()
        venv = gym.make_vec(tid, num_envs=2, vectorization_mode="vector_entry_point")
        assert venv.unwrapped.max_episode_steps == steps
        venv.close()


@pytest.mark.parametrize("name", ["phantom", "tree3d", "arteriole_bead", "tree_lookahead"])
def test_navigate_v0_uses_the_scenarios_limit(name):
    steps = make_scenario(name).max_episode_steps
    env = gym.make("mrinav/Navigate-v0", scenario=name)
    assert env.spec.max_episode_steps == steps
    venv = gym.make_vec("mrinav/Navigate-v0", num_envs=2, vectorization_mode="vector_entry_point", scenario=name)
    assert venv.unwrapped.max_episode_steps == steps
    if name == "arteriole_bead":   # decides within a few steps
        return
    # a scenario with a short limit of its own is truncated there
    env = gym.make("mrinav/Navigate-v0", scenario=make_scenario(name, max_episode_steps=5))
    env.reset(seed=0)
    n = 0
    while True:
        _, _, term, trunc, _ = env.step(np.zeros(env.action_space.shape, np.float32))
        n += 1
        if term or trunc:
            break
    assert trunc and not term and n == 5


def _gym_episode(env_id, seed, policy, **kw):
    env = gym.make(env_id, **kw)
    u = env.unwrapped
    obs, info = env.reset(seed=seed)
    segs, steps = [], 0
    while True:
        obs, r, term, trunc, info = env.step(policy(obs, u.params.dim, u.params.n_bodies))
        segs.append(info["segment"].copy())
        steps += 1
        if term or trunc:
            break
    return steps, bool(info["success"]), np.array(segs), [h["pos"] for h in u.history]


@pytest.mark.parametrize("name", ["phantom", "tree_lookahead"])
def test_gym_make_and_run_episode_run_the_same_task(name, tmp_path):
    from mrinav.envs.navigate_run import run_episode

    for seed in (0, 3):
        steps, success, segs, hist = _gym_episode(task_id(name), seed, push_policy)
        summary = run_episode(name, "push", tmp_path / f"{name}{seed}", seed=seed, frames=2, progress=False)
        assert summary["steps"] == steps and summary["success"] == success
        steps2, success2, _, hist2 = _gym_episode("mrinav/Navigate-v0", seed, push_policy, scenario=name)
        assert (steps2, success2) == (steps, success)
        np.testing.assert_array_equal(np.array(hist), np.array(hist2))


def test_existing_ids_unchanged():
    """Old presets: no ladder options, the old observation layout, the old reset state."""
    for name in OLD:
        scn = make_scenario(name)
        assert scn.ladder is None
        env = gym.make(task_id(name))
        u = env.unwrapped
        d, nb = u.params.dim, u.params.n_bodies
        assert env.observation_space.shape == (obs_size(d, nb, False),) == (nb * (6 * d + 8) + d,)
        obs, _ = env.reset(seed=5)
        assert np.all(u.core.rms == 0.0) and u.core.time[0] == 0.0
        obs2, _ = gym.make("mrinav/Navigate-v0", scenario=name).reset(seed=5)
        np.testing.assert_array_equal(obs, obs2)
        for _ in range(3):
            obs, *_ = env.step(push_policy(obs, d, nb))
        env.reset()                               # next episode: cold coil again
        assert np.all(u.core.rms == 0.0)


def _heat(env):
    return env.unwrapped.core.rms[0].copy()


def test_heat_carry_over_only_on_the_heat_rung():
    # the heat rung: episode 0 draws a warm coil, later episodes carry the heat over
    env = gym.make(task_id("bifurcation_heat"))
    u = env.unwrapped
    g2 = u.scenario.scanner.rms_gradient ** 2
    lo, hi = u.scenario.ladder.heat_initial
    for seed in range(5):
        env.reset(seed=seed)
        h0 = _heat(env)
        assert np.all(h0 >= lo * g2) and np.all(h0 <= hi * g2)
    env.reset(seed=1)
    h0 = _heat(env)
    env.reset(seed=1)
    np.testing.assert_array_equal(_heat(env), h0)          # same seed, same heat
    obs = env.reset(seed=1)[0]
    while True:
        obs, _, term, trunc, _ = env.step(push_policy(obs, 2))
        if term or trunc:
            break
    end = _heat(env)
    assert end[1] > h0[1]                                   # pushing along y heated that axis
    env.reset()
    tau, gap = u.scenario.scanner.thermal_time_constant, u.scenario.ladder.inter_bolus_s
    np.testing.assert_allclose(_heat(env), end * np.exp(-gap / tau))
    # a rung without heat options and an old preset start cold every episode
    for name in ("tree_lookahead", "phantom"):
        e = gym.make(task_id(name))
        obs = e.reset(seed=1)[0]
        assert np.all(_heat(e) == 0.0)
        for _ in range(5):
            obs, *_ = e.step(np.ones(2, np.float32))
        assert np.all(_heat(e) > 0.0)
        e.reset()
        assert np.all(_heat(e) == 0.0)


def test_heat_budget_field_in_range_and_consistent():
    env = gym.make(task_id("bifurcation_heat"))
    u = env.unwrapped
    f = obs_fields(2, 1, False, u.scenario.ladder)
    g2 = u.scenario.scanner.rms_gradient ** 2
    obs, _ = env.reset(seed=2)
    seen = []
    for ep in range(4):
        while True:
            b = obs[f["heat_budget"]]
            assert np.all(b >= 0.0) and np.all(b <= 1.0)
            np.testing.assert_allclose(b, np.clip(1 - u.core.rms[0] / g2, 0, 1), rtol=1e-6, atol=1e-6)
            seen.append(b.copy())
            obs, _, term, trunc, _ = env.step(np.ones(2, np.float32))
            if term or trunc:
                break
        obs, _ = env.reset()
    seen = np.array(seen)
    assert seen.min() < 0.05                                # full command used the budget up
    assert env.observation_space.contains(obs)


def test_route_ahead_field():
    env = gym.make(task_id("tree_lookahead"))
    u = env.unwrapped
    p = u.params
    f = obs_fields(2, 1, False, u.scenario.ladder)
    obs, _ = env.reset(seed=4)
    ti = int(u.core.target_idx[0])
    route = u.scenario.tree.route(int(p.route.leaves[ti]))
    n2 = obs[f["next2_divider_normal"][0]]
    # in the root: the divider after the next one is the one in the route's first child
    child, grandchild = route[1], route[2]
    div_n = p.tree[7]
    dirs = p.tree[1]
    sgn = 1.0 if dirs[grandchild] @ div_n[child] > 0 else -1.0
    np.testing.assert_allclose(n2, sgn * div_n[child], atol=1e-6)
    np.testing.assert_allclose(obs[f["next2_distance"][0]], p.tree[2][child] / p.scales[1], rtol=1e-6)
    assert env.observation_space.shape == (obs_size(2, 1, False) + 2 + 4,)


@pytest.mark.parametrize("name", NEW)
def test_new_rungs_pass_the_checkers_and_match_the_reference(name):
    from gymnasium.utils.env_checker import check_env
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ignore_v0_deprecation()     # v0 ids made on purpose
        env = gym.make(task_id(name))
        check_env(env.unwrapped)
    venv = gym.make_vec(task_id(name), num_envs=4, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    core = venv.unwrapped.core
    rng = np.random.default_rng(0)
    for _ in range(40):
        acts = rng.uniform(-1, 1, (4, 2))
        ref = navigate_step_ref(core, acts)
        core.step(acts)
        for k in ("pos", "rms", "x_est"):
            np.testing.assert_allclose(getattr(core, k), ref[k], rtol=1e-8, atol=1e-14, err_msg=k)
        np.testing.assert_allclose(core.obs, ref["obs"], rtol=1e-5, atol=1e-6)
        reset_ended(core)


@pytest.mark.parametrize("name", NEW)
def test_vector_and_single_agree_across_boluses(name):
    n = 2
    venv = gym.make_vec(task_id(name), num_envs=n, vectorization_mode="vector_entry_point")
    singles = [gym.make(task_id(name)) for _ in range(n)]
    vo, _ = venv.reset(seed=21)
    so = [s.reset(seed=21 + i)[0] for i, s in enumerate(singles)]
    np.testing.assert_array_equal(vo, np.array(so))
    pending = np.zeros(n, bool)
    ends = 0
    for _ in range(120):
        acts = np.tile(np.array([[0.3, -1.0]], np.float32), (n, 1))
        vo, vr, vt, vtr, _ = venv.step(acts)
        for i, s in enumerate(singles):
            if pending[i]:
                o, _ = s.reset()
                term = trunc = False
            else:
                o, r, term, trunc, _ = s.step(acts[i])
            np.testing.assert_array_equal(vo[i], o)
            pending[i] = term or trunc
            ends += int(term or trunc)
    assert ends >= n


def test_ladder_options_validate():
    with pytest.raises(ValueError):
        LadderOptions(heat_initial=(0.8, 0.2))
    with pytest.raises(ValueError):
        LadderOptions(inter_bolus_s=-1.0)


@pytest.mark.parametrize("name", ["tree_lookahead", "bifurcation_heat"])
def test_compiled_extras_equal_their_numpy_twin(name):
    """The core's compiled ladder columns (heat budget, divider after the next) equal
    :func:`mrinav.envs.ladder.extras` bitwise over random estimates, heat states and targets."""
    from mrinav.envs._core import NavigateCore
    from mrinav.envs.ladder import extras
    from mrinav.envs.navigate import core_params
    from mrinav.envs.scenarios import make_scenario

    scn = make_scenario(name)
    p = core_params(scn)
    core = NavigateCore(p, 256, True, 0, ladder=scn.ladder)
    rng = np.random.default_rng(11)
    seg = rng.integers(0, p.tree.lens.shape[0], (256, p.n_bodies))
    s = rng.uniform(-0.1, 1.1, seg.shape) * p.tree.lens[seg]
    lat = rng.normal(size=seg.shape + (p.dim,)) * p.tree.radii[seg][..., None]
    core.x_est[..., :p.dim] = p.tree.starts[seg] + s[..., None] * p.tree.dirs[seg] + lat
    core.rms[...] = rng.uniform(0.0, 1.3, core.rms.shape) * p.scanner.rms_gradient**2
    core.target_idx[...] = rng.integers(0, len(p.route.leaves), 256)
    core.write_extras()
    ext = extras(p, scn.ladder, core.x_est, core.rms, core.target_idx)
    assert ext.shape[1] > 0 and np.any(ext != 0)
    np.testing.assert_array_equal(core.obs[:, core.obs.shape[1] - ext.shape[1]:], ext)
