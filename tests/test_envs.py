"""Navigate-v0: env checkers, determinism, single = vector = SB3 adapter, kernel = reference."""

import warnings

from mrinav.envs.navigate import ignore_v0_deprecation

import gymnasium as gym
import numpy as np
import pytest

import mrinav  # noqa: F401  (registers the environments)
from mrinav.envs._core import navigate_step_ref
from mrinav.envs.policies import push_policy, zero_policy
from mrinav.envs.sb3 import NavigateSB3VecEnv

from core_helpers import reset_ended


def test_gymnasium_check_env_no_warnings():
    from gymnasium.utils.env_checker import check_env
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ignore_v0_deprecation()     # v0 ids made on purpose
        for scn in ("phantom", "tree3d", "phantom_swarm"):
            env = gym.make("mrinav/Navigate-v0", scenario=scn)
            check_env(env.unwrapped)
            env.close()


def test_sb3_check_env_no_warnings():
    from stable_baselines3.common.env_checker import check_env
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ignore_v0_deprecation()     # v0 ids made on purpose
        check_env(gym.make("mrinav/Navigate-v0"), warn=True)
        check_env(gym.make("mrinav/Navigate-v0", scenario="tree3d").unwrapped, warn=True)


def _episode(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rews, infos = [], []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append(obs)
        rews.append(r)
        infos.append((term, trunc, info["reward_progress"], info["reward_terminal"]))
        if term or trunc:
            break
    return np.array(out), np.array(rews), infos


def test_same_seed_identical_episodes():
    env = gym.make("mrinav/Navigate-v0", scenario="phantom", tracking={"dropout_probability": 0.3})
    acts = np.random.default_rng(0).uniform(-1, 1, (400, 2)).astype(np.float32)
    a = _episode(env, 7, acts)
    b = _episode(env, 7, acts)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    c = _episode(env, 8, acts)
    assert not np.array_equal(a[0][1:5], c[0][1:5])  # another seed, another episode
    # reset() without a seed continues with new episodes, reproducibly after a re-seed
    env.reset(seed=3)
    o1, _ = env.reset()
    env.reset(seed=3)
    o2, _ = env.reset()
    np.testing.assert_array_equal(o1, o2)


@pytest.mark.parametrize("scn", ["phantom", "phantom_swarm", "tree3d"])
def test_vector_and_single_give_identical_transitions(scn):
    n = 3
    rng = np.random.default_rng(1)
    venv = gym.make_vec("mrinav/Navigate-v0", num_envs=n, vectorization_mode="vector_entry_point", scenario=scn,
                        target="random")
    singles = [gym.make("mrinav/Navigate-v0", scenario=scn, target="random") for _ in range(n)]
    vo, _ = venv.reset(seed=11)
    so = [s.reset(seed=11 + i)[0] for i, s in enumerate(singles)]
    np.testing.assert_array_equal(vo, np.array(so))
    pending = np.zeros(n, bool)  # vector env autoresets on the step after an episode end
    ends = 0
    for t in range(450):
        acts = rng.uniform(-1, 1, (n, venv.single_action_space.shape[0])).astype(np.float32)
        vo, vr, vt, vtr, vinfo = venv.step(acts)
        for i, s in enumerate(singles):
            if pending[i]:
                o, _ = s.reset()
                r, term, trunc = 0.0, False, False
            else:
                o, r, term, trunc, _ = s.step(acts[i])
            np.testing.assert_array_equal(vo[i], o)
            assert vr[i] == r and vt[i] == term and vtr[i] == trunc
            pending[i] = term or trunc
            ends += int(term or trunc)
    assert ends >= n  # the comparison crossed episode boundaries


def test_sb3_adapter_matches_single_env():
    n = 2
    v = NavigateSB3VecEnv(n, scenario="phantom")
    v.seed(5)
    vo = v.reset()
    singles = [gym.make("mrinav/Navigate-v0") for _ in range(n)]
    so = [s.reset(seed=5 + i)[0] for i, s in enumerate(singles)]
    np.testing.assert_array_equal(vo, np.array(so))
    rng = np.random.default_rng(2)
    ends = 0
    for t in range(300):
        acts = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        vo, vr, vd, vinfos = v.step(acts)
        for i, s in enumerate(singles):
            o, r, term, trunc, _ = s.step(acts[i])
            assert vr[i] == np.float32(r) and vd[i] == (term or trunc)
            if term or trunc:
                np.testing.assert_array_equal(vinfos[i]["terminal_observation"], o)
                o, _ = s.reset()
                ends += 1
            np.testing.assert_array_equal(vo[i], o)
    assert ends >= 1


@pytest.mark.parametrize("scn,kw", [("phantom", {}), ("phantom_swarm", {}), ("tree3d", {"privileged": True}),
                                    ("phantom", {"tracking": {"latency_cycles": 3, "dropout_probability": 0.4}}),
                                    ("phantom", {"tracking": {"latency_cycles": 2, "image_every": 3}})])
def test_kernel_step_equals_numpy_reference(scn, kw):
    venv = gym.make_vec("mrinav/Navigate-v0", num_envs=5, vectorization_mode="vector_entry_point", scenario=scn, **kw)
    venv.reset(seed=0)
    core = venv.unwrapped.core
    rng = np.random.default_rng(0)
    for t in range(150):
        acts = rng.uniform(-1, 1, (5, core.p.dim))
        ref = navigate_step_ref(core, acts)
        core.step(acts)
        for name in ("seg", "status", "decided", "k", "okbuf", "terminated"):
            np.testing.assert_array_equal(getattr(core, name), ref[name], err_msg=name)
        for name in ("pos", "vel", "x_est", "P_est", "x_lag", "rms", "progress", "parts", "impulse"):
            np.testing.assert_allclose(getattr(core, name), ref[name], rtol=1e-8, atol=1e-14, err_msg=name)
        np.testing.assert_allclose(core.obs, ref["obs"], rtol=1e-5, atol=1e-6)
        reset_ended(core)


def test_feasible_and_infeasible_presets_behave_as_the_physics_says():
    results = {}
    for scn in ("phantom", "arteriole_bead"):
        env = gym.make("mrinav/Navigate-v0", scenario=scn)
        u = env.unwrapped
        for name, pol in (("zero", zero_policy), ("push", push_policy)):
            wins = 0
            for seed in range(8):
                o, _ = env.reset(seed=seed)
                while True:
                    o, r, term, trunc, info = env.step(pol(o, u.params.dim, u.params.n_bodies))
                    if term or trunc:
                        break
                wins += info["success"]
            results[(scn, name)] = wins
        results[(scn, "feasible")] = u.scenario.feasibility()["feasible"]
    assert results[("phantom", "feasible")] and not results[("arteriole_bead", "feasible")]
    assert results[("phantom", "push")] == 8                     # steering works where feasible
    assert results[("arteriole_bead", "push")] == results[("arteriole_bead", "zero")]  # and changes nothing where not


def test_render_rgb_array():
    env = gym.make("mrinav/Navigate-v0", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.array([0.0, -1.0], np.float32))
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3 and img.std() > 0


def test_parallel_driver_equals_serial():
    kw = dict(num_envs=300, vectorization_mode="vector_entry_point", scenario="phantom_swarm")
    a = gym.make_vec("mrinav/Navigate-v0", parallel=False, **kw)
    b = gym.make_vec("mrinav/Navigate-v0", parallel=True, **kw)
    oa, _ = a.reset(seed=4)
    ob, _ = b.reset(seed=4)
    rng = np.random.default_rng(4)
    for _ in range(40):
        act = rng.uniform(-1, 1, (300, 2)).astype(np.float32)
        ra = a.step(act)
        rb = b.step(act)
        for x, y in zip(ra[:4], rb[:4]):
            np.testing.assert_array_equal(x, y)


def test_custom_tree_from_file(tmp_path):
    from mrinav.nav import vessels
    from mrinav.envs.scenarios import build_scenario
    vessels.save_tree(vessels.murray_tree(2, 1e-3, 15e-3, flow_split=0.4, angle=0.5), tmp_path / "t.json")
    tree = vessels.load_tree(tmp_path / "t.json")
    scn = build_scenario(tree, 0.01, target=int(tree.leaves[0]), tracking={"latency_cycles": 2})
    env = gym.make("mrinav/Navigate-v0", scenario=scn)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    while True:
        obs, r, term, trunc, info = env.step(push_policy(obs, u.params.dim))
        if term or trunc:
            break
    assert info["success"] and info["segment"][0] == tree.leaves[0]


def _vec(n, **kw):
    return gym.make_vec("mrinav/Navigate-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_are_refused_naming_the_action(bad):
    env = gym.make("mrinav/Navigate-v0")
    env.reset(seed=0)
    a = np.array([0.5, bad], dtype=np.float32)
    with pytest.raises(ValueError, match=r"^Navigate-v0\.step: action is not finite: \[0\.5, -?(nan|inf)\]; "
                                         r"NaN and ±inf are refused, finite values outside \[-1, 1\] are clipped$"):
        env.step(a)
    acts = np.zeros((3, 2), dtype=np.float32)
    acts[1, 0] = bad
    acts[2, 1] = bad
    venv = _vec(3)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"^Navigate-v0 \(vector\)\.step: action of sub-environment 1 is not "
                                         r"finite: \[-?(nan|inf), 0\.0\] \(sub-environments with non-finite "
                                         r"actions: \[1, 2\]\)"):
        venv.step(acts)
    sb = NavigateSB3VecEnv(3)
    sb.reset()
    with pytest.raises(ValueError, match=r"^NavigateSB3VecEnv\.step_async: action of sub-environment 1"):
        sb.step(acts)


def test_no_action_inside_or_outside_the_box_gives_non_finite_observations_or_rewards():
    """Random commands inside the box, on its faces, far outside (up to float32's largest) and
    signed zeros: every observation and reward stays finite in the single, vector and SB3
    environments; outside the box the command is clipped (same episode as the clipped one)."""
    rng = np.random.default_rng(4)
    big = np.finfo(np.float32).max
    pool = np.array([0.0, -0.0, 1.0, -1.0, 1.5, -7.0, 1e6, -1e30, big, -big, 1e-45], dtype=np.float32)

    def actions(shape):
        a = rng.uniform(-1, 1, shape).astype(np.float32)
        pick = rng.random(shape) < 0.5
        a[pick] = rng.choice(pool, size=int(pick.sum()))
        return a

    for scn in ("phantom", "tree3d"):
        env = gym.make("mrinav/Navigate-v0", scenario=scn)
        clipped = gym.make("mrinav/Navigate-v0", scenario=scn)
        d = env.action_space.shape[0]
        o, _ = env.reset(seed=1)
        oc, _ = clipped.reset(seed=1)
        for _ in range(120):
            a = actions(d)
            o, r, term, trunc, _ = env.step(a)
            oc, rc, tc, trc, _ = clipped.step(np.clip(a, -1, 1))
            assert np.isfinite(o).all() and np.isfinite(r)
            np.testing.assert_array_equal(o, oc)
            assert r == rc and term == tc
            if term or trunc:
                env.reset()
                clipped.reset()
        venv = _vec(3, scenario=scn)
        venv.reset(seed=2)
        sb = NavigateSB3VecEnv(3, scenario=scn)
        sb.seed(2)
        sb.reset()
        for _ in range(120):
            a = actions((3, d))
            vo, vr, *_ = venv.step(a)
            so, sr, *_ = sb.step(a)
            assert np.isfinite(vo).all() and np.isfinite(vr).all()
            assert np.isfinite(so).all() and np.isfinite(sr).all()
