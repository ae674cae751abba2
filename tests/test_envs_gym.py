"""The environments as Gymnasium users expect them: wrappers, reset options, state save and
restore, rendering, reward weights, overrides on a built scenario, registration thresholds,
figure sheets as grids."""

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest

import mrinav  # noqa: F401  (registers the ids)
from mrinav._registration import REWARD_THRESHOLD, TASK_STEPS, task_id
from mrinav.envs.navigate import ignore_v0_deprecation
from mrinav.config import ConfigError
from mrinav.envs.navigate import NavigateEnv
from mrinav.envs.scenarios import make_scenario
from mrinav.envs.vector import NavigateVectorEnv
from mrinav.envs.wrappers import ObservableInfo, PhysicalUnitsAction, SavedNormalizeObservation


def _actions(n, dim, seed=1):
    return np.random.default_rng(seed).uniform(-1, 1, (n, dim))


def _roll(env, actions, reset_seed=None, reset=True):
    out = []
    if reset:
        obs, info = env.reset(seed=reset_seed)
        out.append(obs)
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, info.get("reward_progress"), info.get("reward_terminal"), info.get("reward_effort")))
        if term or trunc:
            obs, _ = env.reset()
            out.append(obs)
    return out


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        if isinstance(x, tuple):
            np.testing.assert_array_equal(x[0], y[0])
            assert x[1:] == y[1:]
        else:
            np.testing.assert_array_equal(x, y)


# -- reward weights ---------------------------------------------------------------------------

def test_reward_weights_default_bitwise_and_rescaled():
    acts = _actions(200, 2)
    env = NavigateEnv("phantom")
    assert env._w is None
    ref = _roll(env, acts, 3)
    # the multiply path with unit multipliers gives the same rewards bitwise
    ones = NavigateEnv("phantom")
    ones._w = np.ones(3)
    _same(ref, _roll(ones, acts, 3))
    # explicit defaults are the defaults
    assert NavigateEnv("phantom", progress_weight=1.0, terminal_reward=10.0, effort_weight=0.01)._w is None
    w = NavigateEnv("phantom", progress_weight=2.0, terminal_reward=5.0, effort_weight=0.1)
    got = _roll(w, acts, 3)
    for x, y in zip(ref, got):
        if isinstance(x, tuple):
            np.testing.assert_array_equal(x[0], y[0])     # same episodes
            assert y[3] == pytest.approx(2.0 * x[3], abs=1e-15)
            assert y[4] == pytest.approx(0.5 * x[4], abs=1e-15)
            assert y[5] == pytest.approx(10.0 * x[5], abs=1e-15)
            assert y[1] == pytest.approx(2.0 * x[3] + 0.5 * x[4] + 10.0 * x[5], abs=1e-12)
    with pytest.raises(ValueError, match="effort_weight"):
        NavigateEnv("phantom", effort_weight=float("nan"))


def test_vector_reward_weights():
    acts = _actions(60, 2)
    v = NavigateVectorEnv(2, scenario="phantom", terminal_reward=20.0)
    v0 = NavigateVectorEnv(2, scenario="phantom")
    v.reset(seed=0)
    v0.reset(seed=0)
    for a in acts:
        _, r, *_, info = v.step(np.tile(a, (2, 1)))
        _, r0, *_, info0 = v0.step(np.tile(a, (2, 1)))
        np.testing.assert_array_equal(info["reward_terminal"], 2.0 * info0["reward_terminal"])
        np.testing.assert_array_equal(info["reward_progress"], info0["reward_progress"])


# -- overrides on a built scenario --------------------------------------------------------------

def test_scenario_object_overrides_apply_or_raise():
    acts = _actions(80, 2)
    a = NavigateEnv(make_scenario("phantom"), body="agglomerate_100um", arrival_fraction=0.3)
    b = NavigateEnv("phantom", body="agglomerate_100um", arrival_fraction=0.3)
    assert a.scenario.arrival_fraction == 0.3
    assert a.scenario.bodies[0].hydrodynamic_radius == b.scenario.bodies[0].hydrodynamic_radius
    _same(_roll(a, acts, 5), _roll(b, acts, 5))
    assert NavigateEnv(make_scenario("phantom"), tracking={"latency_cycles": 3}).params.latency == 3
    assert NavigateEnv(make_scenario("phantom"), pulsatility=0.2).scenario.flow.pulsatility == 0.2
    with pytest.raises(ConfigError, match="'colour'"):
        NavigateEnv(make_scenario("phantom"), colour="red")
    with pytest.raises(ConfigError, match="target"):
        NavigateEnv(make_scenario("phantom"), target=0)     # not a leaf
    with pytest.raises(ConfigError, match="'colour'"):
        NavigateVectorEnv(2, scenario=make_scenario("phantom"), colour="red")
    from mrinav.envs.sb3 import NavigateSB3VecEnv
    with pytest.raises(ConfigError, match="'colour'"):
        NavigateSB3VecEnv(2, scenario=make_scenario("phantom"), colour="red")
    assert NavigateSB3VecEnv(2, scenario=make_scenario("phantom"), arrival_fraction=0.3).scenario.arrival_fraction == 0.3


# -- reset options ------------------------------------------------------------------------------

def test_reset_option_target_and_validation():
    env = NavigateEnv("phantom")
    _, info = env.reset(seed=0, options={"target": 1})
    assert info["target_segment"] == 1
    _, info = env.reset(seed=0)
    assert info["target_segment"] == 2
    _, info = env.reset(seed=0, options={})       # empty options: as none
    assert info["target_segment"] == 2
    with pytest.raises(ValueError, match=r"options\['target'\] = 0: allowed a leaf segment index \[1, 2\]"):
        env.reset(options={"target": 0})
    with pytest.raises(ValueError, match="unknown reset option 'goal'"):
        env.reset(options={"goal": 1})
    with pytest.raises(ValueError, match="start_offset"):
        env.reset(options={"start_offset": 1.5})
    with pytest.raises(ValueError, match="start_offset"):
        env.reset(options={"start_offset": [0.1, 0.2]})   # one body in phantom
    with pytest.raises(ValueError, match="body"):
        env.reset(options={"body": "no_such_body"})


def test_reset_option_target_keeps_other_draws():
    a, b = NavigateEnv("phantom"), NavigateEnv("phantom")
    a.reset(seed=4)
    b.reset(seed=4, options={"target": 1})
    np.testing.assert_array_equal(a.core.pos, b.core.pos)
    assert b.history[0]["pos"].tolist() == a.history[0]["pos"].tolist()


@pytest.mark.parametrize("scn,off", [("phantom", 0.7), ("phantom_swarm", [0.5, -0.5, 0.0]), ("tree3d", [[0.3, -0.4]])])
def test_reset_option_start_offset(scn, off):
    env = NavigateEnv(scn)
    env.reset(seed=0, options={"start_offset": off})
    tree = env.scenario.tree
    root = tree.root
    nb, d = env.params.n_bodies, env.params.dim
    f = np.asarray(off, dtype=float)
    f = f[:, None] if (d == 2 and f.shape == (nb,)) else f
    f = np.broadcast_to(f, (nb, d - 1))
    for i in range(nb):
        p = env.core.pos[0, i] - tree.starts[root]
        lat = p - (p @ tree.directions[root]) * tree.directions[root]
        free = tree.radii[root] - env.scenario.bodies[i].hydrodynamic_radius
        assert np.linalg.norm(lat) == pytest.approx(np.linalg.norm(f[i]) * free, rel=1e-12, abs=1e-15)
    if d == 2 and nb == 1:   # sign: along the lateral basis (−d_y, d_x)
        dr = tree.directions[root]
        assert lat @ np.array([-dr[1], dr[0]]) > 0


def test_reset_option_body_equals_env_built_with_it_and_reverts():
    acts = _actions(100, 2)
    ref = _roll(NavigateEnv("phantom", body="agglomerate_100um"), acts, 2)
    env = NavigateEnv("phantom")
    base = _roll(NavigateEnv("phantom"), acts, 2)
    obs, _ = env.reset(seed=2, options={"body": "agglomerate_100um"})
    got = [obs]
    for a in acts:
        o, r, term, trunc, info = env.step(a)
        got.append((o, r, term, info["reward_progress"], info["reward_terminal"], info["reward_effort"]))
        if term:
            break
    _same(ref[:len(got)], got)
    assert env.core is not env._base[1]
    env.reset(seed=2)                  # no body: the scenario's own again
    assert env.core is env._base[1]
    _same(base, _roll(env, acts, 2))


def test_vector_reset_options():
    v = NavigateVectorEnv(3, scenario="phantom")
    v.reset(seed=0, options={"target": 1, "start_offset": -0.25})
    assert (v.core.target_idx == 0).all()          # leaf 1 is leaves[0]
    s = NavigateEnv("phantom")
    for i in range(3):
        o, _ = s.reset(seed=i, options={"target": 1, "start_offset": -0.25})
        np.testing.assert_array_equal(o, v.core.obs[i])
        np.testing.assert_array_equal(s.core.pos[0], v.core.pos[i])
    with pytest.raises(ValueError, match="body"):
        v.reset(options={"body": "agglomerate_100um"})


# -- state save and restore ---------------------------------------------------------------------

@pytest.mark.parametrize("scn", ["phantom", "phantom_swarm", "tree3d"])
def test_get_set_state_reproduces_rollout_bitwise(scn):
    env = NavigateEnv(scn)
    d = env.params.dim
    env.reset(seed=11)
    for a in _actions(25, d, 2):
        env.step(a)
    st = env.get_state()
    fut = _actions(300, d, 3)          # long enough to cross an episode end (reset without a seed)
    first = _roll(env, fut, reset=False)
    env.set_state(st)
    _same(first, _roll(env, fut, reset=False))
    other = NavigateEnv(scn)          # another instance, restored from the copy
    other.set_state(st)
    _same(first, _roll(other, fut, reset=False))
    assert len(other.history) == len(env.history)


def test_get_state_is_a_copy_and_body_state_restores():
    env = NavigateEnv("phantom")
    env.reset(seed=0, options={"body": "agglomerate_100um"})
    st = env.get_state()
    pos = st["core"]["pos"].copy()
    env.step(np.ones(2))
    np.testing.assert_array_equal(st["core"]["pos"], pos)
    fut = _actions(30, 2, 9)
    a = _roll(env, fut, reset=False)
    env.reset(seed=1)                  # back to the scenario's body
    env.set_state(st)                  # restores the episode's body as well
    assert env._episode_body is not None
    b = _roll(env, np.vstack([np.ones((1, 2)), fut]), reset=False)[1:]
    _same(a, b)


def test_vector_get_set_state():
    v = NavigateVectorEnv(4, scenario="phantom")
    v.reset(seed=0)
    acts = np.random.default_rng(0).uniform(-1, 1, (250, 4, 2))
    for a in acts[:20]:
        v.step(a)
    st = v.get_state()
    one = [v.step(a) for a in acts[20:]]
    v.set_state(st)
    two = [v.step(a) for a in acts[20:]]
    for x, y in zip(one, two):
        for p, q in zip(x[:4], y[:4]):
            np.testing.assert_array_equal(p, q)


# -- rendering ----------------------------------------------------------------------------------

def test_rgb_array_reuses_one_figure():
    env = NavigateEnv("phantom", render_mode="rgb_array")
    env.reset(seed=0)
    f0 = env.render()
    fig = env._renderer.fig
    for _ in range(3):
        env.step(np.array([0.0, -1.0]))
        f = env.render()
    assert f.shape == f0.shape and f.dtype == np.uint8
    assert env._renderer.fig is fig
    assert not np.array_equal(f, f0)
    env.close()


def test_human_render_headless_agg():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    before = set(plt.get_fignums())
    env = NavigateEnv("phantom", render_mode="human")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert env.reset(seed=0)[0] is not None      # reset draws the first frame
        fig = env._renderer.fig
        for _ in range(4):
            env.step(np.array([0.0, -1.0]))
            assert env.render() is None
    assert env._renderer.fig is fig
    assert len(set(plt.get_fignums()) - before) == 1
    img = np.asarray(fig.canvas.buffer_rgba())
    assert img.shape[2] == 4 and img.std() > 0
    env.close()
    assert set(plt.get_fignums()) == before


def test_vector_renders_each_env_with_history():
    v = NavigateVectorEnv(3, scenario="phantom", render_mode="rgb_array", render_envs=[0, 2])
    v.reset(seed=0)
    for _ in range(5):
        v.step(np.tile([0.0, -1.0], (3, 1)))
    frames = v.render()
    assert isinstance(frames, tuple) and len(frames) == 2
    assert len(v.history(2)) == 6
    assert not np.array_equal(frames[0], frames[1])
    s = NavigateEnv("phantom", render_mode="rgb_array")
    s.reset(seed=2)
    for _ in range(5):
        s.step(np.array([0.0, -1.0]))
    np.testing.assert_array_equal(frames[1], s.render())
    with pytest.raises(ValueError, match="render_envs"):
        NavigateVectorEnv(3, scenario="phantom", render_envs=[3])
    v.close()


# -- wrappers -----------------------------------------------------------------------------------

def test_observable_info():
    env = ObservableInfo(gym.make(task_id("phantom")))
    _, info = env.reset(seed=0)
    assert sorted(info) == ["gradient_T_per_m", "sim_time_s", "target_segment"]
    _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert "segment" not in info and "reward_progress" not in info
    with pytest.raises(ValueError, match="privileged"):
        ObservableInfo(gym.make("mrinav/Navigate-v0", privileged=True))
    env = ObservableInfo(gym.make("mrinav/Navigate-v0", privileged=True), keep=("true_position",),
                         allow_privileged=True)
    assert list(env.reset(seed=0)[1]) == ["true_position"]


def test_physical_units_action():
    env = PhysicalUnitsAction(gym.make(task_id("phantom")))
    g = env.unwrapped.scenario.scanner.max_gradient
    assert env.action_space.high[0] == np.float32(g) and env.action_space.low[0] == np.float32(-g)
    base = gym.make(task_id("phantom"))
    acts = _actions(50, 2, 4) * g
    env.reset(seed=0)
    base.reset(seed=0)
    for a in acts:
        o, r, *_ = env.step(a)
        o0, r0, *_ = base.step(np.asarray(a) / g)
        np.testing.assert_array_equal(o, o0)
        assert r == r0
    np.testing.assert_allclose(env.reverse_action([0.5, -1.0]), [0.5 * g, -g])
    with pytest.raises(ValueError, match="max_gradient"):
        PhysicalUnitsAction(gym.make(task_id("phantom")), max_gradient=-1.0)


@pytest.mark.parametrize("suffix", [".npz", ".json"])
def test_saved_normalize_observation_round_trip(tmp_path, suffix):
    env = SavedNormalizeObservation(gym.make(task_id("phantom")))
    env.reset(seed=0)
    for a in _actions(30, 2):
        env.step(a)
    path = tmp_path / f"stats{suffix}"
    env.save(path)
    ev = SavedNormalizeObservation(gym.make(task_id("phantom")))
    ev.load(path)
    assert ev.update_running_mean is False
    np.testing.assert_array_equal(ev.obs_rms.mean, env.obs_rms.mean)
    np.testing.assert_array_equal(ev.obs_rms.var, env.obs_rms.var)
    assert ev.obs_rms.count == env.obs_rms.count and ev.obs_rms.mean.dtype == env.obs_rms.mean.dtype
    env.update_running_mean = False
    o1, _ = env.reset(seed=5)
    o2, _ = ev.reset(seed=5)
    np.testing.assert_array_equal(o1, o2)
    if suffix == ".json":
        assert set(json.loads(path.read_text())) >= {"mean", "var", "count", "epsilon"}
    with pytest.raises(ValueError, match="suffixes"):
        env.save(tmp_path / "stats.txt")


def test_gymnasium_check_env_wrapped_and_options():
    from gymnasium.utils.env_checker import check_env
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ignore_v0_deprecation()     # v0 ids made on purpose
        check_env(gym.make("mrinav/Navigate-v0", terminal_reward=5.0).unwrapped)
        check_env(gym.make(task_id("phantom"), render_mode="rgb_array").unwrapped)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make("mrinav/Navigate-v1", terminal_reward=5.0).unwrapped)
        check_env(gym.make(task_id("tree_lookahead", 1)).unwrapped)


# -- registration and figures -------------------------------------------------------------------

def test_reward_thresholds_registered():
    assert gym.spec("mrinav/Navigate-v0").reward_threshold == REWARD_THRESHOLD == 8.0
    from mrinav._registration import TASK_THRESHOLDS

    from mrinav._registration import NO_V0

    for name in TASK_STEPS:
        spec = gym.spec(task_id(name, 1 if name in NO_V0 else 0))
        assert spec.reward_threshold == TASK_THRESHOLDS.get(name, REWARD_THRESHOLD)
        assert spec.max_episode_steps == TASK_STEPS[name]
    assert set(TASK_THRESHOLDS) <= set(TASK_STEPS)


def test_snapshot_sheet_is_a_grid(tmp_path):
    from PIL import Image

    from mrinav.viz.plotting import grid_shape
    from mrinav.viz.snapshots import plot_snapshots

    assert grid_shape(6, 0.86) == (2, 3)
    assert grid_shape(1) == (1, 1)
    assert grid_shape(4, 1.0) == (2, 2)
    rng = np.random.default_rng(0)
    pos = rng.uniform(-1e-6, 1e-6, (10, 3, 3))
    plot_snapshots(tmp_path / "s.png", np.linspace(0, 1e-5, 10), pos, np.full(3, 1e-7), np.zeros((10, 3), int))
    w, h = Image.open(tmp_path / "s.png").size
    assert w > h
