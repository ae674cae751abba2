"""Aggregate-v0: env checkers, determinism, the commanded field, gradient drive."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import mrinav  # noqa: F401


def test_checkers_no_warnings():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make("mrinav/Aggregate-v0", steps_per_action=10).unwrapped)
        sb3_check(gym.make("mrinav/Aggregate-v0", steps_per_action=10), warn=True)


def test_field_command_is_a_physical_gradient():
    env = gym.make("mrinav/Aggregate-v0").unwrapped
    rng = np.random.default_rng(0)
    for _ in range(10):
        a = rng.uniform(-1, 1, 3)
        ph = env._physics(a)
        G, b0 = ph.gradient, ph.B0
        u = b0 / np.linalg.norm(b0)
        assert np.linalg.norm(b0) == pytest.approx(np.linalg.norm(env.plan.physics.B0), rel=1e-14)
        assert abs(np.trace(G)) < 1e-15 and np.allclose(G, G.T)        # ∇·B = 0, ∇×B = 0
        np.testing.assert_allclose(G @ u, np.r_[a[1:] * env.max_gradient, 0.0], atol=1e-15)


def test_determinism_and_gradient_drive():
    def run(seed, action, n=4):
        env = gym.make("mrinav/Aggregate-v0", steps_per_action=40, max_gradient=1e3)
        obs = [env.reset(seed=seed)[0]]
        for _ in range(n):
            obs.append(env.step(np.asarray(action, np.float32))[0])
        return np.array(obs), env.unwrapped.state.positions.mean(axis=0)

    a, ca = run(1, [0.0, 1.0, 0.0])
    b, cb = run(1, [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(a, b)
    _, cm = run(1, [0.0, -1.0, 0.0])
    assert ca[0] > cm[0]                      # +x gradient pushes the spheres toward +x
    assert abs(ca[1] - cm[1]) < 1e-3 * abs(ca[0] - cm[0]) + 1e-18


def test_render():
    env = gym.make("mrinav/Aggregate-v0", steps_per_action=5, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    img = env.render()
    assert img.dtype == np.uint8 and img.shape[2] == 3


def test_non_finite_action_is_refused_naming_it():
    env = gym.make("mrinav/Aggregate-v0", steps_per_action=5)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"^Aggregate-v0\.step: action is not finite: \[0\.0, nan, 0\.0\]"):
        env.step(np.array([0.0, np.nan, 0.0], np.float32))
    obs, r, *_ = env.step(np.array([0.0, 40.0, -1e30], np.float32))     # finite: clipped
    assert np.isfinite(obs).all() and np.isfinite(r)


# -- the compiled loop, tracking, seeded Brownian motion, the step guard, the size task ----

def _episode(env_id="mrinav/Aggregate-v0", seed=3, n=5, actions_seed=0, **kw):
    env = gym.make(env_id, **kw)
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(actions_seed)
    out = [obs]
    rewards = []
    for _ in range(n):
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        out.append(obs)
        rewards.append(r)
    return np.array(out), np.array(rewards), env.unwrapped


def test_compiled_backend_equals_python_backend_with_brownian_motion():
    a, ra, ea = _episode(backend="compiled", brownian=True, steps_per_action=60)
    b, rb, eb = _episode(backend="python", brownian=True, steps_per_action=60)
    assert ea.backend == "compiled" and eb.backend == "python"
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)          # observations (radii)
    np.testing.assert_allclose(ra, rb, rtol=1e-12)
    np.testing.assert_allclose(ea.state.positions, eb.state.positions, rtol=0, atol=1e-9 * ea.radius)


def test_numpy_kernels_backend_equals_the_compiled_loop_on_the_size_task():
    # the Python path on the engine's NumPy force kernels (the speed comparisons' readable twin)
    a, ra, ea = _episode("mrinav/Aggregate-size-v1", n=3, backend="compiled")
    b, rb, eb = _episode("mrinav/Aggregate-size-v1", n=3, backend="numpy")
    assert ea.backend == "compiled" and eb.backend == "numpy" and eb.integrator.backend == "numpy"
    assert ea.state.contacts.pairs.shape[0] > 0                       # contacts were exercised
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ea.state.positions, eb.state.positions, rtol=0, atol=1e-9 * ea.radius)
    assert not np.array_equal(ea.state.positions, _episode("mrinav/Aggregate-size-v1", n=0)[2].state.positions)


def test_reset_seed_reproduces_brownian_episodes_from_the_env_generator():
    a, _, ea = _episode(brownian=True, steps_per_action=40)
    scene_rng = ea.prepared.rng.bit_generator.state
    b, _, eb = _episode(brownian=True, steps_per_action=40)
    np.testing.assert_array_equal(a, b)
    assert ea.prepared.rng.bit_generator.state == scene_rng        # the scene's generator is not used
    c, _, _ = _episode(seed=4, brownian=True, steps_per_action=40)
    assert not np.array_equal(a, c)
    # same env object, reset with the same seed: the same episode again
    env = gym.make("mrinav/Aggregate-v0", brownian=True, steps_per_action=40)
    runs = []
    for _ in range(2):
        obs = [env.reset(seed=9)[0]]
        for _ in range(4):
            obs.append(env.step(np.array([0.2, -0.5, 0.1], np.float32))[0])
        runs.append(np.array(obs))
    np.testing.assert_array_equal(runs[0], runs[1])
    # Brownian motion moved the spheres differently from the noiseless run
    d, _, _ = _episode(brownian=False, steps_per_action=40)
    assert not np.allclose(a, d)


def test_observation_is_a_tracking_estimate_unless_privileged():
    env = gym.make("mrinav/Aggregate-v0", steps_per_action=20, tracking={"noise_std": 0.2, "latency_steps": 0,
                                                                           "dropout_probability": 0.0}).unwrapped
    priv = gym.make("mrinav/Aggregate-v0", steps_per_action=20, privileged=True).unwrapped
    o, _ = env.reset(seed=1)
    p, _ = priv.reset(seed=1)
    n = env.particles.n * env.dim
    np.testing.assert_allclose(p[:n], ((priv.state.positions[:, :2] - priv.target[:2]) / priv.radius).ravel(), atol=1e-5)
    err = o[:n] - p[:n]
    assert 0.02 < np.sqrt(np.mean(err ** 2)) < 1.0                 # noisy estimate of the same spheres
    perfect = gym.make("mrinav/Aggregate-v0", steps_per_action=20,
                       tracking={"noise_std": 0.0, "latency_steps": 0, "dropout_probability": 0.0}).unwrapped
    q, _ = perfect.reset(seed=1)
    q2 = perfect.step(np.zeros(3, np.float32))[0]
    p2 = priv.step(np.zeros(3, np.float32))[0]
    np.testing.assert_allclose(q2, p2, atol=1e-5)                   # no noise, no lag: the truth


def test_tracking_settings_are_validated_naming_the_field():
    from mrinav.config import ConfigError
    with pytest.raises(ConfigError, match=r"^tracking\.noise_std = -1: allowed range \[0(\.0)?, 10(\.0)?\]"):
        gym.make("mrinav/Aggregate-v0", tracking={"noise_std": -1})
    with pytest.raises(ConfigError, match=r"^tracking\.dropout_probability = 1\.0: allowed range \[0, 1\)"):
        gym.make("mrinav/Aggregate-v0", tracking={"dropout_probability": 1.0})
    with pytest.raises(ConfigError, match="unknown key 'sigma'"):
        gym.make("mrinav/Aggregate-v0", tracking={"sigma": 1})
    with pytest.raises(ConfigError, match=r"^backend = 'gpu': allowed auto, compiled, python"):
        gym.make("mrinav/Aggregate-v0", backend="gpu")


def test_guard_refuses_an_unstable_commanded_field_with_its_message():
    env = gym.make("mrinav/Aggregate-v0", max_gradient=1e7, steps_per_action=5, guard="refuse")
    env.reset(seed=0)
    before = env.unwrapped.state.positions.copy()
    obs, r, term, trunc, info = env.step(np.array([0.0, 1.0, 0.0], np.float32))
    assert term and info["refused"]
    assert info["refusal"].startswith("time step dt = ") and "refused for overdamped: rule '" in info["refusal"]
    np.testing.assert_array_equal(env.unwrapped.state.positions, before)     # not applied
    # a weak command with the same env passes (the plan's step holds for it)
    env.reset(seed=0)
    *_, info = env.step(np.array([0.0, 1e-3, 0.0], np.float32))
    assert not info["refused"] and info["substeps"] == 1


def test_guard_substeps_a_strong_field_and_refuses_beyond_max_substeps():
    env = gym.make("mrinav/Aggregate-v0", max_gradient=1e8, steps_per_action=5)
    env.reset(seed=0)
    *_, info = env.step(np.array([0.0, 1.0, 0.0], np.float32))
    assert not info["refused"] and 2 <= info["substeps"] <= 16
    k = info["substeps"]
    from mrinav.dem.guard import stable_step
    u = env.unwrapped
    ph = u._physics(np.array([0.0, 1.0, 0.0]))
    dt_max = min(stable_step(u.particles, ph, u.method).values())
    assert u.dt / k <= dt_max < u.dt / (k - 1)                       # the smallest stable sub-step
    env2 = gym.make("mrinav/Aggregate-v0", max_gradient=1e8, steps_per_action=5, max_substeps=k - 1)
    env2.reset(seed=0)
    *_, info = env2.step(np.array([0.0, 1.0, 0.0], np.float32))
    assert info["refused"] and f"more than max_substeps = {k - 1}" in info["refusal"]


def test_guard_step_falls_with_the_gradient_norm_only():
    from mrinav.dem.guard import stable_step
    from mrinav.envs.aggregate_core import physical_gradient
    env = gym.make("mrinav/Aggregate-v0").unwrapped
    prev = np.inf
    for g in (0.0, 1e5, 1e6, 1e7, 1e8):
        u = np.array([1.0, 0.0, 0.0])
        dts = []
        for gv, b in ((np.array([0.0, g, 0.0]), 3.0), (np.array([g, 0.0, 0.0]) * np.sqrt(4 / 3), 0.5)):
            G = physical_gradient(u, gv)
            dts.append(min(stable_step(env.particles, env._physics0.replace(B0=b * u, gradient=G), "overdamped").values()))
        assert dts[0] == pytest.approx(dts[1], rel=1e-12)         # same ‖G‖, other field: same step
        assert dts[0] <= prev
        prev = dts[0]


def test_field_command_kernel_equals_numpy_twin():
    from mrinav.envs.aggregate_core import STIMULI, STIMULI_CODES, action_size, field_command, field_command_kernel
    rng = np.random.default_rng(0)
    for dim in (2, 3):
        for stim in STIMULI:
            for _ in range(20):
                a = rng.uniform(-1.2, 1.2, action_size(stim, dim))
                b0, g = field_command(a, stim, dim, 0.3, np.array([0.0, 0.0, 3.0]), 0.4)
                kb, kg = np.empty(3), np.empty((3, 3))
                field_command_kernel(a, STIMULI_CODES[stim], dim, 0.3, np.array([0.0, 0.0, 3.0]), 0.4, kb, kg)
                np.testing.assert_allclose(kb, b0, rtol=1e-14, atol=1e-16)
                np.testing.assert_allclose(kg, g, rtol=1e-12, atol=1e-15)
                assert abs(np.trace(g)) < 1e-14 and np.allclose(g, g.T)
                if stim == "scanner":
                    np.testing.assert_allclose(b0, [0, 0, 3.0])            # B0 fixed
                if stim == "electromagnet":
                    assert np.linalg.norm(b0) == pytest.approx(0.3 * (np.clip(a[0], -1, 1) + 1) / 2, abs=1e-15)


def test_cluster_kernel_equals_analysis_clusters():
    from mrinav.analysis import clusters
    from mrinav.envs.aggregate_core import Clusters
    rng = np.random.default_rng(2)
    for dim in (2, 3):
        for _ in range(20):
            n = int(rng.integers(1, 40))
            r = rng.uniform(0.8, 1.2, n)
            p = np.zeros((n, 3))
            p[:, :dim] = rng.uniform(0, 2.2 * n ** (1 / dim), (n, dim))
            lab = clusters(p[:, :dim], r, tol=0.1)
            c = Clusters(r, dim, 0.1)
            frac, centre, ncl, mean = c(p)
            np.testing.assert_array_equal(c.labels, lab)
            counts = np.bincount(lab)
            big = int(np.argmax(counts))
            m = lab == big
            np.testing.assert_allclose(centre, (p[m] * r[m, None] ** 3).sum(0) / (r[m] ** 3).sum(), rtol=1e-12, atol=1e-12)
            assert frac == counts[big] / n and ncl == len(counts) and mean == pytest.approx(n / len(counts))


def test_size_task_checkers_and_episode_end():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check
    # made outside the error filter: gymnasium warns that v0 has a newer version (v1)
    size = [gym.make(i, steps_per_action=5, time_budget_steps=20)
            for i in ("mrinav/Aggregate-size-v0", "mrinav/Aggregate-size-v0", "mrinav/Aggregate-size-v1")]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(size[0].unwrapped)
        sb3_check(size[1], warn=True)
        check_env(size[2].unwrapped)
        check_env(gym.make("mrinav/Aggregate-v0", steps_per_action=10, stimuli="scanner").unwrapped)
        check_env(gym.make("mrinav/Aggregate-v0", steps_per_action=10, stimuli="electromagnet", brownian=True).unwrapped)
    env = gym.make("mrinav/Aggregate-size-v0", steps_per_action=5, time_budget_steps=6)
    assert env.action_space.shape == (4,) and env.unwrapped.stimuli == "electromagnet"
    obs, _ = env.reset(seed=0)
    n = env.unwrapped.particles.n * 2
    assert obs[n] == pytest.approx(1.0 / 3.0, abs=0.1) and obs[n + 3] == 0.0
    for k in range(6):
        obs, r, term, trunc, info = env.step(np.array([-1.0, 0, 0, 0], np.float32))     # field off
        assert term == (k == 5) and not trunc
    assert obs[n + 3] == 1.0 and info["success"] is False          # size 1 is not the target 3
    assert info["reward_size"] == pytest.approx(-abs(info["mean_size"] - 3.0) / 3.0)
    # a seeded placement per episode
    a = env.reset(seed=1)[0]
    b = env.reset(seed=2)[0]
    assert not np.allclose(a[:n], b[:n])
