"""Controller interface, registry and baselines: limits, information, designs."""

import sys
import textwrap

import numpy as np
import pytest

from mrinav.config import ConfigError
from mrinav.controllers import (CommandLimits, Controller, controller_names, get_factory, make_controller,
                                register_controller, unregister_controller)
from mrinav.controllers import base as cbase
from mrinav.controllers.baselines import BASELINES, design_pid, pid_transfer_functions
from mrinav.envs.navigate import NavigateEnv
from mrinav.envs.policies import push_policy
from mrinav.envs.scenarios import make_scenario
from mrinav.nav.scanner import SCANNERS, gradient_pulses_ref


def _slow_slew_phantom():
    """The phantom on a clinical scanner with a 2 T/m/s slew rate: S T_p / 2 = 15 mT/m < G_max."""
    return make_scenario("phantom", scanner={**SCANNERS["clinical"].model_dump(), "slew_rate": 2.0})


def _rollout(ctrl, scn, seed=3, steps=None):
    env = NavigateEnv(scn, privileged=ctrl.privileged)
    obs, _ = env.reset(seed=seed)
    ctrl.reset(seed)
    acts, done, n = [], False, 0
    limit = steps or scn.max_episode_steps
    while not done and n < limit:
        a = ctrl.act(obs)
        acts.append(a)
        obs, _, done, _, _ = env.step(a)
        n += 1
    return env, np.array(acts)


def _assert_playable(acts, scn):
    """Each command within ±1 and unchanged by the scanner's slew stage (fresh coil state)."""
    sc = scn.scanner
    amp = min(1.0, 0.5 * sc.slew_rate * sc.propulsion_time / sc.max_gradient)
    assert acts.dtype == np.float32
    assert np.all(np.isfinite(acts))
    assert np.all(np.abs(acts.astype(np.float64)) <= amp + 1e-12)
    peak, _, _ = gradient_pulses_ref(acts.astype(np.float64), sc.params(), np.zeros_like(acts, dtype=np.float64))
    np.testing.assert_allclose(peak, acts.astype(np.float64) * sc.max_gradient, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("name", BASELINES)
@pytest.mark.parametrize("scenario", ["phantom", "tree3d", "slow_slew"])
def test_commands_respect_saturation_and_slew(name, scenario):
    scn = _slow_slew_phantom() if scenario == "slow_slew" else make_scenario(scenario)
    ctrl = make_controller(name, scn)
    _, acts = _rollout(ctrl, scn, steps=250)
    _assert_playable(acts, scn)
    if scenario == "slow_slew" and name not in ("zero",):
        # the slew bound (0.375 of G_max) is reached: the limit is active, not vacuous
        assert np.max(np.abs(acts)) == pytest.approx(0.375, rel=1e-6)


@pytest.mark.parametrize("name", BASELINES)
def test_commands_respect_limits_on_arbitrary_observations(name):
    """Fuzz: observations drawn from the whole observation space (and NaNs) still give
    playable commands."""
    scn = _slow_slew_phantom()
    ctrl = make_controller(name, scn)
    env = NavigateEnv(scn, privileged=ctrl.privileged)
    env.observation_space.seed(0)
    ctrl.reset(0)
    acts = []
    for i in range(200):
        obs = env.observation_space.sample()
        if i % 10 == 0:
            obs[i % obs.shape[0]] = np.nan
        acts.append(ctrl.act(obs))
    _assert_playable(np.array(acts), scn)


def test_rate_limit_option():
    lim = CommandLimits.from_scanner(SCANNERS["clinical"], 2, max_change=0.1)
    a = lim.apply([1.0, -1.0], previous=[0.0, 0.0])
    np.testing.assert_allclose(a, [0.1, -0.1], rtol=1e-6)
    assert lim.contains(a, [0.0, 0.0]) and not lim.contains([0.5, 0.0], [0.0, 0.0])
    ctrl = make_controller("push", "phantom")
    assert ctrl.limits.max_change is None
    pid = make_controller("pid", "phantom", max_change=0.05)
    _, acts = _rollout(pid, make_scenario("phantom"), steps=60)
    assert np.max(np.abs(np.diff(np.vstack([np.zeros(2), acts]), axis=0))) <= 0.05 + 1e-6


def test_push_equals_todays_policy():
    scn = make_scenario("phantom")
    ctrl = make_controller("push", scn)
    env = NavigateEnv(scn)
    obs, _ = env.reset(seed=7)
    ctrl.reset(7)
    done = False
    while not done:
        a = ctrl.act(obs)
        np.testing.assert_array_equal(a, push_policy(obs, 2, 1))
        obs, _, done, _, _ = env.step(a)


def test_constant_is_decided_from_the_map():
    scn = make_scenario("tree3d")
    ctrl = make_controller("constant", scn)
    normals = ctrl.knowledge.target_side_normals()
    assert len(normals) == 2          # two bifurcations on the route
    _, acts = _rollout(ctrl, scn, steps=50)
    assert np.all(acts == acts[0])    # no feedback
    expect = normals.sum(axis=0) / np.max(np.abs(normals.sum(axis=0)))
    np.testing.assert_allclose(acts[0], expect, rtol=1e-6, atol=1e-7)
    # the map's target-side normals are what the observation shows on each route segment
    from mrinav.envs._core import obs_fields
    f = obs_fields(3, 1, False)
    obs, _ = NavigateEnv(scn).reset(seed=1)     # starts in the root: its divider
    np.testing.assert_allclose(obs[f["divider_normal"][0]], normals[0], atol=1e-6)


def test_push_oracle_finds_the_true_segment():
    scn = make_scenario("tree3d")
    ctrl = make_controller("push_oracle", scn)
    assert ctrl.privileged
    env = NavigateEnv(scn, privileged=True)
    from mrinav.controllers.base import read_observation
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        ctrl.reset(seed)
        done, n = False, 0
        while not done:
            v = read_observation(obs, ctrl.knowledge)[0]
            assert ctrl.true_segment(v) == int(env.core.seg[0, 0])
            obs, _, done, _, _ = env.step(ctrl.act(obs))
            n += 1
        assert n > 100


def test_push_oracle_learns_a_random_targets_route():
    """With a target drawn at reset (tree_lookahead) the route is not known at build time:
    push_oracle learns it from the observation and pushes toward the true segment's route
    child (it used to command zero on this rung)."""
    scn = make_scenario("tree_lookahead")
    assert scn.target == "random"
    ctrl = make_controller("push_oracle", scn)
    env = NavigateEnv(scn, privileged=True)
    from mrinav.controllers.base import read_observation
    for seed in (3, 4):
        obs, _ = env.reset(seed=seed)
        ctrl.reset(seed)
        done, commanded, checked = False, 0, 0
        while not done:
            v = read_observation(obs, ctrl.knowledge)[0]
            a = ctrl.act(obs)
            commanded += bool(np.any(a != 0.0))
            seg = int(env.core.seg[0, 0])
            if seg in ctrl._next:      # a learned route step is the tree's own route step
                leaf = int(env.params.route.leaves[env.core.target_idx[0]])
                route = [int(s) for s in scn.tree.route(leaf)]
                assert seg in route and ctrl._next[seg] == route[route.index(seg) + 1]
                checked += 1
            assert ctrl.true_segment(v) == seg or not v.on_route
            obs, _, term, trunc, _ = env.step(a)
            done = term or trunc
        assert commanded > 0 and checked > 0


def test_registry_names_errors_and_lazy_modules(tmp_path, monkeypatch):
    names = controller_names()
    for n in BASELINES:
        assert n in names
    assert "nmpc" in controller_names(include_unavailable=True)
    with pytest.raises(ConfigError, match="allowed zero, constant, push"):
        make_controller("nope", "phantom")
    if "nmpc" not in names:
        with pytest.raises(ConfigError, match="mrinav.controllers.nmpc"):
            get_factory("nmpc")
    with pytest.raises(ValueError, match="already registered"):
        register_controller("push", lambda scn, **kw: None)
    # a lazily loaded module registers its names on first use
    (tmp_path / "fake_nmpc_mod.py").write_text(textwrap.dedent("""
        import numpy as np
        from mrinav.controllers import Controller, register_controller
        class Fake(Controller):
            name = "fake_lazy"
            def command(self, obs):
                return np.full(self.knowledge.dim, 0.25)
        register_controller("fake_lazy", Fake)
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(cbase.LAZY_MODULES, "fake_lazy", "fake_nmpc_mod")
    try:
        assert "fake_lazy" in controller_names()
        c = make_controller("fake_lazy", "phantom")
        np.testing.assert_allclose(c.act(np.zeros(48, dtype=np.float32)), [0.25, 0.25])
    finally:
        unregister_controller("fake_lazy")
        sys.modules.pop("fake_nmpc_mod", None)


def test_settings_are_validated_documented_records():
    with pytest.raises(ConfigError, match="unknown key 'kpp'.*did you mean 'kp'"):
        make_controller("pid", "phantom", kpp=1.0)
    with pytest.raises(ConfigError, match="reference_fraction"):
        make_controller("lqr", "phantom", reference_fraction=2.0)
    c = make_controller("pid", "phantom", kp=0.3)
    assert c.design()["kp"] == 0.3
    with pytest.raises(Exception):
        c.settings.kp = 1.0                       # frozen
    for name in BASELINES:
        cls = get_factory(name)
        for fname, fld in cls.Settings.model_fields.items():
            assert fld.description, f"{name}.{fname} has no docstring"


@pytest.mark.filterwarnings("ignore:divide by zero:RuntimeWarning", "ignore:invalid value:RuntimeWarning")
def test_pid_design_meets_its_margins_with_python_control():
    """(python-control evaluates the loop at the integrator's pole z = 1: warnings ignored.)"""
    import control

    for latency in (0, 1, 2):
        g = design_pid(latency)
        _, _, loop = pid_transfer_functions(g, latency)
        with np.errstate(divide="ignore", invalid="ignore"):   # the integrator's pole z = 1
            _, pm, _, _ = control.margin(loop)
        assert pm >= 45.0 - 0.5
        # gain margin ≥ 6 dB, in its operational meaning: stable with the loop gain ×2 (and ÷2),
        # and unstable at ×3 only if the grid found a finite margin below 9.5 dB
        for factor in (0.5, 2.0 * 0.99):
            assert np.all(np.abs(control.poles(control.feedback(factor * loop, 1))) < 1.0)
        if np.isfinite(g["gain_margin_db"]) and g["gain_margin_db"] < 9.5:
            assert np.any(np.abs(control.poles(control.feedback(3.0 * loop, 1))) > 1.0)
        cl = control.feedback(loop, 1)
        assert np.all(np.abs(control.poles(cl)) < 1.0)
        t, y = control.step_response(cl, T=np.arange(400))
        assert abs(y[-1] - 1.0) < 0.02            # type-1 loop: no steady-state error


def test_lqr_design_is_stable_with_and_without_the_delay():
    c = make_controller("lqr", "phantom")
    d = c.design()
    assert len(d["K"]) == 2 and d["K"][0] > 0
    assert max(d["closed_loop_poles"]) < 1.0
    assert max(d["poles_if_late_abs"]) < 1.0


def test_controller_is_built_from_prior_knowledge_only():
    """PriorKnowledge carries no episode data: identical for two scenario builds, and the
    controller keeps no reference to an environment."""
    c1 = make_controller("pid", "phantom")
    c2 = make_controller("pid", "phantom")
    k1, k2 = c1.knowledge, c2.knowledge
    for name in ("starts", "radii", "div_n", "div_c"):
        np.testing.assert_array_equal(getattr(k1.arrays, name), getattr(k2.arrays, name))
    assert k1.route == k2.route and k1.mobility == k2.mobility
    assert not any(isinstance(v, NavigateEnv) for v in vars(c1).values())
    assert isinstance(c1, Controller)
    from mrinav.controllers import ControllerProtocol
    assert isinstance(c1, ControllerProtocol)


def test_registry_lists_the_baselines_in_their_order():
    from mrinav.controllers.base import BASELINE_ORDER
    from mrinav.controllers.baselines import BASELINES
    assert BASELINE_ORDER == BASELINES
    assert controller_names()[:len(BASELINES)] == list(BASELINES)
