"""The estimation rung (``mrinav/Navigate-tree_estimation-v1``): the ECG-gating observation,
the per-episode body drawn from the mobility range, and its determinism."""

import math

import numpy as np
import pytest

import mrinav  # noqa: F401  (registers the ids)
from mrinav.config import ConfigError

ID = "mrinav/Navigate-tree_estimation-v1"


def _env(**kw):
    import gymnasium as gym

    return gym.make(ID, **kw)


def test_sized_bodies_are_the_compact_agglomerates_of_the_scaled_radius():
    from mrinav.envs.ladder import sized_bodies
    from mrinav.nav.body import BODIES, compact_agglomerate
    from mrinav.nav.dynamics import body_params

    nominal = BODIES["agglomerate_300um"]
    f = np.array([0.7, 0.93, 1.0, 1.3])
    bank = sized_bodies(body_params([nominal]), f)
    for j, fj in enumerate(f):
        ref = body_params([compact_agglomerate(nominal.hydrodynamic_radius * math.sqrt(fj))])
        for name in ref._fields:
            np.testing.assert_allclose(getattr(bank, name)[j], getattr(ref, name), rtol=1e-12, err_msg=name)


def test_registration_and_options():
    import gymnasium as gym

    from mrinav.envs.scenarios import make_scenario

    assert ID in gym.registry and "mrinav/Navigate-tree_estimation-v0" not in gym.registry
    scn = make_scenario("tree_estimation")
    assert scn.physics == "v1" and scn.tracking.latency_cycles == 3
    assert scn.ladder.mobility_range == (0.7, 1.3) and scn.ladder.cardiac_obs
    with pytest.raises(ConfigError, match="physics"):
        make_scenario("tree_estimation", physics="v0")
    from mrinav.envs.navigate import ignore_v0_deprecation

    import warnings

    with warnings.catch_warnings():
        ignore_v0_deprecation()
        with pytest.raises(ConfigError, match="Navigate-tree_estimation-v1"):
            gym.make("mrinav/Navigate-v0", scenario="tree_estimation")
    env = gym.make("mrinav/Navigate-v1", scenario="tree_estimation")
    assert env.unwrapped.core.bank is not None
    from mrinav.controllers import PriorKnowledge

    assert PriorKnowledge.from_scenario(scn).mobility_range == (0.7, 1.3)
    assert PriorKnowledge.from_scenario(make_scenario("tree_lookahead")).mobility_range is None


def test_cardiac_phase_field_is_public_and_reads_the_flow_phase():
    env = _env()
    u = env.unwrapped
    lay = u.observation_layout
    f = lay["cardiac_phase"]
    assert not f.privileged and f.size == 2 and "cardiac_phase" not in lay.privileged_fields
    assert f.slice(0).start == lay["last_action"].slice(0).stop      # right after the command
    freq = u.params.phys.frequency
    phases = []
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(4):
            ph = 2 * math.pi * freq * info["sim_time_s"]
            np.testing.assert_allclose(lay.value(obs, "cardiac_phase"), [math.sin(ph), math.cos(ph)], atol=1e-6)
            obs, _, term, trunc, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        phases.append(info["sim_time_s"])
    assert len(set(np.round(phases, 6))) == 3        # the phase at release differs per episode


def test_body_drawn_per_episode_and_it_moves_as_its_mobility_says():
    env = _env()
    core = env.unwrapped.core
    drawn = set()
    for seed in range(12):
        env.reset(seed=seed)
        drawn.add(int(core.size_index[0]))
    assert len(drawn) >= 6 and all(0 <= j < 61 for j in drawn)
    # same episode, the smallest and the largest body: the lateral drift under a constant
    # lateral command scales with the mobility factor (0.7 vs 1.3; wall and finite-Re
    # corrections make it approximate)
    drift = []
    for j in (0, 60):
        env.reset(seed=0)
        core.size_index[0] = j
        x0 = core.pos[0, 0].copy()
        for _ in range(3):
            core.step(np.array([[0.0, 1.0]]))
        drift.append(core.pos[0, 0, 1] - x0[1])
    assert 0.7 / 1.3 * 0.8 < drift[0] / drift[1] < 0.7 / 1.3 * 1.25


def test_step_equals_reference_with_the_episode_body():
    from mrinav.envs._core import navigate_step_ref

    env = _env()
    env.reset(seed=5)
    core = env.unwrapped.core
    core.size_index[0] = 3
    rng = np.random.default_rng(5)
    for _ in range(10):
        a = rng.uniform(-1, 1, (1, core.p.dim))
        ref = navigate_step_ref(core, a)
        core.step(a)
        np.testing.assert_allclose(core.pos, ref["pos"], rtol=0, atol=1e-10 * core.motion.integ.length_scale)
        np.testing.assert_array_equal(core.seg, ref["seg"])
        np.testing.assert_allclose(core.obs, ref["obs"], rtol=1e-5, atol=1e-6)


def test_vector_env_equals_single_env_and_state_round_trip():
    import gymnasium as gym

    venv = gym.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point")
    obs_v, _ = venv.reset(seed=20)
    singles = [_env() for _ in range(3)]
    obs_s = [e.reset(seed=20 + i)[0] for i, e in enumerate(singles)]
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(obs_v, np.stack(obs_s))
    for _ in range(25):      # until the first episode end (the vector env then autoresets)
        a = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        obs_v, _, term_v, _, _ = venv.step(a)
        out = [e.step(a[i]) for i, e in enumerate(singles)]
        np.testing.assert_array_equal(obs_v, np.stack([o[0] for o in out]))
        np.testing.assert_array_equal(term_v, [o[2] for o in out])
        if term_v.any():
            break
    np.testing.assert_array_equal(venv.unwrapped.core.size_index, [e.unwrapped.core.size_index[0] for e in singles])
    # get_state / set_state carries the episode's body
    e = singles[0].unwrapped
    e.reset(seed=21)
    st = e.get_state()
    a = rng.uniform(-1, 1, (5, 2)).astype(np.float32)
    first = [e.step(x)[0] for x in a]
    e.core.size_index[0] = (e.core.size_index[0] + 7) % 61
    e.set_state(st)
    np.testing.assert_array_equal(np.stack([e.step(x)[0] for x in a]), np.stack(first))
