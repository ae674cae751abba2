"""The NMPC with the delay-aware EKF (``nmpc_ekf``): the filter, the model's mobility
parameter, the ECG phase, the settings record; ``nmpc`` itself unchanged."""

import math

import numpy as np
import pytest

import mrinav  # noqa: F401
from mrinav.config import ConfigError


def test_delay_ekf_recovers_the_mobility_of_a_linear_plant():
    from mrinav.controllers.nmpc_ekf import DelayEKF

    rng = np.random.default_rng(0)
    theta_true, sigma = 1.25, 20e-6
    f = DelayEKF(np.zeros(2), [1e-4, 1e-4], 1.0, 0.17, 1e-7, 0.0, (0.7, 1.3))
    p = np.zeros(2)
    for _ in range(60):
        imp = rng.uniform(-150e-6, 150e-6, 2)
        flow = np.array([3e-3, 0.0])
        p = p + flow + theta_true * imp
        f.predict(flow, imp)
        f.update(p + rng.normal(0, sigma, 2), sigma)
    assert abs(f.theta - theta_true) < 0.03
    assert math.sqrt(f.P[2, 2]) < 0.03
    # the estimate stays inside the prior range
    g = DelayEKF(np.zeros(2), [1e-4, 1e-4], 1.0, 0.17, 0.0, 0.0, (0.7, 1.3))
    for _ in range(20):
        g.predict(np.zeros(2), np.array([1e-4, 0.0]))
        g.update(g.pos + np.array([5e-4, 0.0]), 1e-6)
    assert g.theta == pytest.approx(1.3)


def test_route_model_mobility_parameter():
    from mrinav.controllers.model import build_route_model
    from mrinav.envs.scenarios import make_scenario

    scn = make_scenario("tree_lookahead")
    m0 = build_route_model(scn, substeps=(1, 1))
    m1 = build_route_model(scn, substeps=(1, 1), mobility_param=True)
    assert not m0.mobility_param and m1.n_param == m0.n_param + 1
    route = [0, 1, 3]
    x = m0.state(m0.tree_arrays.starts[0] + np.array([5e-3, 1e-4]))
    u = np.array([0.0, 0.8])
    p0, p1 = m0.param(route), m1.param(route)
    assert p1[-1] == 1.0
    a = np.asarray(m0.cycle(x, u, p0)).ravel()
    b = np.asarray(m1.cycle(x, u, p1)).ravel()
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    p2 = p1.copy()
    p2[-1] = 2.0
    c = np.asarray(m1.cycle(x, u, p2)).ravel()
    y0 = x[1]
    assert 1.7 < (c[1] - y0) / (a[1] - y0) < 2.3      # twice the force, about twice the drift


def test_nmpc_ekf_on_the_estimation_rung_reads_the_ecg_phase():
    import gymnasium as gym

    from mrinav.controllers import make_controller
    from mrinav.envs.scenarios import make_scenario

    scn = make_scenario("tree_estimation")
    ctrl = make_controller("nmpc_ekf", scn)
    nm = make_controller("nmpc", scn)
    assert not nm.core.model.mobility_param and ctrl.core.model.mobility_param
    env = gym.make("mrinav/Navigate-tree_estimation-v1")
    obs, info = env.reset(seed=3)
    ctrl.reset(1)
    lay = env.unwrapped.observation_layout
    core = ctrl.core
    for _ in range(12):
        a = ctrl.act(obs)
        assert np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
        s, c = lay.value(obs, "cardiac_phase")
        amp, off = core.pulse_model()        # the offset on the clock of the controller's cycle counter
        assert amp == pytest.approx(core.amplitude)
        assert math.sin(2 * math.pi * core.frequency * (core.k * core.tr + off)) == pytest.approx(float(s), abs=1e-5)
        obs, r, term, trunc, info = env.step(a)
        if term:
            break
    est = core.estimate()
    assert 0.7 <= est["theta"] <= 1.3 and est["theta_std"] <= 0.6 / math.sqrt(12) + 1e-12


def test_ekf_settings_are_validated():
    from mrinav.controllers import make_controller
    from mrinav.envs.scenarios import make_scenario

    scn = make_scenario("tree_estimation")
    for bad in ({"ekf_process_std": -1.0}, {"ekf_wall_fraction": 0.0}, {"ekf_position_std": 1.0},
                {"ekf_axial_fraction": 11.0}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            make_controller("nmpc_ekf", scn, **bad)
