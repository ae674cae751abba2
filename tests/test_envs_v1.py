"""The v1 ids through every front end: single = vector = SB3 adapter = parallel driver (bitwise),
the step's history rows and ``info`` against the state, the layout through the env."""

import gymnasium as gym
import numpy as np
import pytest

import mrinav  # noqa: F401  (registers the environments)
from mrinav.envs import INFO_FIELDS, ObservationLayout
from mrinav.envs.sb3 import NavigateSB3VecEnv

V1_IDS = ["mrinav/Navigate-v1", "mrinav/Navigate-tree_lookahead-v1"]


@pytest.mark.parametrize("env_id", V1_IDS)
def test_v1_vector_and_single_give_identical_transitions(env_id):
    n = 3
    rng = np.random.default_rng(1)
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", target="random",
                        max_episode_steps=60)
    singles = [gym.make(env_id, target="random", max_episode_steps=60) for _ in range(n)]
    vo, _ = venv.reset(seed=11)
    so = [s.reset(seed=11 + i)[0] for i, s in enumerate(singles)]
    np.testing.assert_array_equal(vo, np.array(so))
    pending = np.zeros(n, bool)
    ends = 0
    for _ in range(150):
        acts = rng.uniform(-1.2, 1.2, (n, venv.single_action_space.shape[0])).astype(np.float32)
        vo, vr, vt, vtr, vinfo = venv.step(acts)
        for i, s in enumerate(singles):
            if pending[i]:
                o, _ = s.reset()
                r, term, trunc = 0.0, False, False
            else:
                o, r, term, trunc, info = s.step(acts[i])
                assert vinfo["sim_time_s"][i] == info["sim_time_s"]
                assert vinfo["success"][i] == info["success"]
                np.testing.assert_array_equal(vinfo["segment"][i], info["segment"])
            np.testing.assert_array_equal(vo[i], o)
            assert vr[i] == r and vt[i] == term and vtr[i] == trunc
            pending[i] = term or trunc
            ends += int(term or trunc)
    assert ends >= n   # the comparison crossed episode boundaries


@pytest.mark.parametrize("env_id", V1_IDS)
def test_v1_sb3_adapter_matches_single_env(env_id):
    n = 2
    scenario = gym.spec(env_id).kwargs.get("scenario", "phantom")
    v = NavigateSB3VecEnv(n, scenario=scenario, physics="v1", max_episode_steps=50)
    v.seed(5)
    vo = v.reset()
    singles = [gym.make(env_id, max_episode_steps=50) for _ in range(n)]
    so = [s.reset(seed=5 + i)[0] for i, s in enumerate(singles)]
    np.testing.assert_array_equal(vo, np.array(so))
    rng = np.random.default_rng(2)
    ends = 0
    for _ in range(120):
        acts = rng.uniform(-1, 1, (n, v.action_space.shape[0])).astype(np.float32)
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


@pytest.mark.parametrize("env_id", V1_IDS)
def test_v1_parallel_driver_equals_serial(env_id):
    from mrinav.envs._core import PARALLEL_MIN_ENVS

    kw = dict(num_envs=PARALLEL_MIN_ENVS + 7, vectorization_mode="vector_entry_point", target="random")
    a = gym.make_vec(env_id, parallel=False, **kw)
    b = gym.make_vec(env_id, parallel=True, **kw)
    assert b.unwrapped.core.parallel
    oa, _ = a.reset(seed=4)
    ob, _ = b.reset(seed=4)
    np.testing.assert_array_equal(oa, ob)
    rng = np.random.default_rng(4)
    for _ in range(12):
        act = rng.uniform(-1, 1, (kw["num_envs"], a.single_action_space.shape[0])).astype(np.float32)
        ra, rb = a.step(act), b.step(act)
        for x, y in zip(ra[:4], rb[:4]):
            np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.unwrapped.core.counters, b.unwrapped.core.counters)


@pytest.mark.parametrize("env_id", V1_IDS + ["mrinav/Navigate-tree3d-v0"])
def test_history_and_info_are_the_state(env_id):
    import warnings

    from mrinav.envs.navigate import ignore_v0_deprecation

    with warnings.catch_warnings():
        ignore_v0_deprecation()
        env = gym.make(env_id, privileged=True)
    u = env.unwrapped
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    c, d = u.core, u.params.dim
    steps = 0
    for _ in range(25):
        _, r, term, _, info = env.step(rng.uniform(-1, 1, d).astype(np.float32))
        steps += 1
        h = u.history[-1]
        assert len(u.history) == steps + 1
        assert h["t"] == float(c.time[0]) and type(h["t"]) is float
        for key, arr in (("pos", c.pos[0]), ("est", c.x_est[0, :, :d]), ("cov", c.P_est[0, :, :d, :d]),
                         ("action", c.last_action[0]), ("gradient", c.peak[0]), ("segment", c.seg[0])):
            np.testing.assert_array_equal(h[key], arr, err_msg=key)
            assert h[key].dtype == arr.dtype and h[key].shape == arr.shape
        assert set(info) <= set(INFO_FIELDS)
        assert info["success"] is bool((c.decided[0] == 1).all())
        assert info["target_segment"] == int(u.params.route.leaves[c.target_idx[0]])
        assert type(info["target_segment"]) is int and type(info["sim_time_s"]) is float
        assert info["sim_time_s"] == float(c.time[0])
        np.testing.assert_array_equal(info["true_position"], c.pos[0])
        parts = c.parts[0]
        assert (info["reward_progress"], info["reward_terminal"], info["reward_effort"]) == tuple(parts.tolist())
        assert r == parts[0] + parts[1] + parts[2]
        if term:
            env.reset()
            c, steps = u.core, 0


def test_layout_through_the_env_and_the_spec():
    from mrinav.envs import layout_of

    env = gym.make("mrinav/Navigate-tree_lookahead-v1")
    lay = env.unwrapped.observation_layout
    assert isinstance(lay, ObservationLayout)
    assert env.metadata["observation_layout"] is lay          # reaches through the wrappers
    assert layout_of("mrinav/Navigate-tree_lookahead-v1") == lay
    assert layout_of("mrinav/Navigate-v1", privileged=True) == gym.make("mrinav/Navigate-v1",
                                                                         privileged=True).unwrapped.observation_layout
    venv = gym.make_vec("mrinav/Navigate-v1", num_envs=2, vectorization_mode="vector_entry_point")
    assert venv.metadata["observation_layout"] == venv.observation_layout == layout_of("mrinav/Navigate-v1")
    assert type(env.metadata) is dict and "observation_layout" not in type(env.unwrapped).metadata


@pytest.mark.parametrize("scenario", ["tree_lookahead", "bifurcation_heat", "tree_estimation"])
def test_compiled_ladder_reset_equals_its_numpy_twin(scenario):
    """navigate_reset's ladder rules (cardiac phase, heat carried between boluses) against
    mrinav.envs.ladder.reset_ladder applied after a reset without them."""
    from mrinav.envs._core import LadderReset, NavigateCore, navigate_reset
    from mrinav.envs.ladder import reset_ladder
    from mrinav.envs.navigate import core_params
    from mrinav.envs.scenarios import make_scenario

    scn = make_scenario(scenario)
    p = core_params(scn)
    a, b = (NavigateCore(p, 6, True, 0, ladder=scn.ladder) for _ in range(2))
    none = LadderReset(False, 1.0, False, 0.0, 0.0, False, 0.0)
    rng = np.random.default_rng(0)
    for episode in range(3):
        for c in (a, b):
            c.keys[:] = np.arange(6, dtype=np.uint64) * np.uint64(7919) + np.uint64(13)
            c.episode[:] = np.uint64(episode)
            c.rms[:] = rng.uniform(0, 1, c.rms.shape)[0] * p.scanner.rms_gradient ** 2 if episode else 0.0
        b.rms[:] = a.rms
        mask = np.array([True, False, True, True, False, True])
        a.reset(mask)
        before = b.rms.copy()
        b._mask[...] = mask
        navigate_reset(b._mask, b.random_target, b.target_index, p, b.state, none, b.scratch)
        reset_ladder(b, mask, before)
        b.write_extras()
        for name in ("time", "rms", "pos", "x_est", "obs", "size_index"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert scn.ladder.random_cardiac_phase or scn.ladder.heat_state
