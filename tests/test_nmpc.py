"""The NMPC (mrinav.controllers.nmpc): limits, its predicted trajectory against its own
constraints, the route model, the latency reconstruction, registration and fallbacks.

Kept small (a few builds, short episodes): the success rates and decision times are
measured by the benchmark (docs/controllers.md), not here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrinav.config import ConfigError
from mrinav.controllers import is_privileged, make_controller
from mrinav.controllers.model import build_cycle_model, build_route_model, select_slot, route_slots
from mrinav.controllers.nmpc import NMPC, IpoptNMPC, NMPCController, NMPCSettings, OracleNMPC
from mrinav.envs.navigate import NavigateEnv
from mrinav.envs.scenarios import make_scenario
from mrinav.nav.scanner import SCANNERS, gradient_pulses_ref


def _slow_slew_phantom():
    """The phantom on a clinical scanner with a 2 T/m/s slew rate: S T_p / 2 = 15 mT/m < G_max."""
    return make_scenario("phantom", scanner={**SCANNERS["clinical"].model_dump(), "slew_rate": 2.0})


def _episode(ctrl, env, seed, steps, on_step=None):
    obs, _ = env.reset(seed=seed)
    ctrl.reset(seed)
    acts, played = [], []
    for _ in range(steps):
        a = ctrl.act(obs)
        rms = env.core.rms[0].copy()
        obs, _, done, _, info = env.step(a)
        acts.append(np.asarray(a, dtype=np.float64))
        played.append(np.asarray(info["gradient_T_per_m"], dtype=float))
        if on_step is not None:
            on_step(ctrl, rms)
        if done:
            break
    return np.array(acts), np.array(played), info


@pytest.fixture(scope="module")
def heat_nmpc():
    """The NMPC on the middle rung (coil heating binds: G_rms 10 mT/m, heat carried over)."""
    scn = make_scenario("bifurcation_heat")
    return scn, make_controller("nmpc", scn)


def test_registration_and_settings():
    scn = make_scenario("phantom")
    ctrl = make_controller("nmpc", scn)
    orc = make_controller("oracle", scn)
    ipo = make_controller("nmpc_ipopt", scn, max_iter=30)
    assert isinstance(ctrl, NMPCController) and not ctrl.privileged
    assert isinstance(orc, OracleNMPC) and orc.privileged and orc.core.settings.oracle
    assert is_privileged("oracle") and not is_privileged("nmpc")
    assert isinstance(ipo, IpoptNMPC) and ipo.core.settings.solver == "ipopt" and ipo.core.settings.max_iter == 30
    assert ctrl.describe()["settings"]["solver"] == "rti"
    with pytest.raises(ConfigError, match="horizn"):
        make_controller("nmpc", scn, horizn=10)
    with pytest.raises(ValueError, match="solver"):
        NMPC(scn, NMPCSettings(solver="snopt"))


def test_commands_respect_saturation_and_slew():
    """On a slow-slew scanner the slew-limited amplitude (0.375 G_max) binds; every command
    is within it and the scanner plays it unchanged."""
    scn = _slow_slew_phantom()
    ctrl = make_controller("nmpc", scn)
    env = NavigateEnv(scn)
    acts, played, _ = _episode(ctrl, env, seed=10_003, steps=60)
    amp = 0.5 * scn.scanner.slew_rate * scn.scanner.propulsion_time / scn.scanner.max_gradient
    assert amp == pytest.approx(0.375)
    assert np.all(np.isfinite(acts)) and np.all(np.abs(acts) <= amp + 1e-7)
    assert np.max(np.abs(acts)) == pytest.approx(amp, rel=1e-5)          # the bound is reached
    np.testing.assert_allclose(played, acts * scn.scanner.max_gradient, rtol=1e-6, atol=1e-12)


def test_commands_respect_the_heating_budget(heat_nmpc):
    """Middle rung (the coil starts at 0.5–1 × G_rms² and heats up): the scanner never
    derates a command — every one is within the budget the NMPC computes."""
    scn, ctrl = heat_nmpc
    env = NavigateEnv(scn)
    sp = scn.scanner.params()
    checked = []

    def check(c, rms):
        a = c.last_action.astype(np.float64)
        peak, _, _ = gradient_pulses_ref(a[None], sp, rms[None])
        checked.append(np.max(np.abs(peak[0] - a * sp[0])))

    acts, played, _ = _episode(ctrl, env, seed=10_005, steps=40, on_step=check)
    np.testing.assert_allclose(played, acts * sp[0], rtol=1e-6, atol=1e-12)
    assert max(checked) <= 1e-9
    assert np.max(np.abs(acts)) > 0.05       # it does steer


def _predicted_checks(core, tol=1e-6):
    """Bounds, lumen and heating budget along the last solve's predicted trajectory."""
    m, sm = core.model, core.model.scanner
    par, w = core.last["p"], core.last["w"]
    d, nb = core.dim, core.nu_blocks
    U = w[:d * nb].reshape(nb, d).T
    # bounds: saturation, slew (u_max) and the heating caps of the call
    assert np.all(np.abs(U) <= sm.u_max + 1e-12)
    assert np.all(U.T.ravel() >= core.lbx_now[:-1] - 1e-12) and np.all(U.T.ravel() <= core.ubx_now[:-1] + 1e-12)
    X = np.asarray(core.predict(w, par))                      # [nx, N + 1] (now, then every stage)
    pr = par[core.nx:core.nx + m.n_param]
    slots = route_slots(pr, d, m.n_slots)
    worst_lumen = -np.inf
    for k in range(1, X.shape[1]):
        j = int(round(X[m.sidx_index, k]))
        sl = slots[j]
        rel = X[:d, k] - np.asarray(sl["start"]).ravel()
        dr = np.asarray(sl["direc"]).ravel()
        radial = rel - (rel @ dr) * dr
        R = float(sl["R"])
        lim = R * (1.0 - core.settings.lumen_margin) - m.hydrodynamic_radius
        slack = math.sqrt(max(w[-1], 0.0)) * R
        worst_lumen = max(worst_lumen, np.linalg.norm(radial) - math.sqrt(lim**2 + slack**2))
    assert worst_lumen <= tol * float(slots[0]["R"])
    # heating: the exact budget of the scanner model at every stage from the call's e0
    e = par[core.nx + m.n_param + m.n_slots - 1:core.nx + m.n_param + m.n_slots - 1 + d].copy()
    for k in range(core.settings.horizon):
        u = U[:, int(core.u_index[k])]
        margin = np.asarray(sm.rms_margin(e, u)).ravel()
        assert np.all(margin >= -tol * core.grms2), (k, margin)
        e = np.asarray(sm.rms_next(e, u)).ravel()
    return worst_lumen


@pytest.mark.parametrize("rung", ["tree_lookahead", "bifurcation_heat"])
def test_predicted_trajectory_satisfies_the_constraints(rung, heat_nmpc):
    if rung == "bifurcation_heat":
        scn, ctrl = heat_nmpc
    else:
        scn = make_scenario(rung)
        ctrl = make_controller("nmpc", scn)
    env = NavigateEnv(scn)
    n_checked = []

    def check(c, _rms):
        if c.core.last and c.core.last.get("ok"):
            _predicted_checks(c.core)
            n_checked.append(1)

    _episode(ctrl, env, seed=10_002, steps=12, on_step=check)
    assert len(n_checked) >= 5
    assert ctrl.core.stats["failures"] == 0


def test_fallback_on_a_forced_failure_is_counted():
    scn = make_scenario("phantom")
    ctrl = make_controller("nmpc", scn)
    env = NavigateEnv(scn)
    obs, _ = env.reset(seed=10_000)
    ctrl.reset(10_000)
    for _ in range(6):                       # some good solves: a plan to fall back on
        obs, *_ = env.step(ctrl.act(obs))
    plan = ctrl.core.plan_u.copy()
    age = ctrl.core.plan_age
    ctrl.core._solve_rti = lambda w0, par, iters: (np.full_like(w0, np.nan), {"success": False, "iter_count": 1})
    a = ctrl.act(obs)
    st = ctrl.core.stats
    assert st["failures"] == 1 and st["fallbacks"] == 1
    assert ctrl.stats["solver_failures"] == 1 and ctrl.stats["fallbacks"] == 1
    expect = plan[:, int(ctrl.core.u_index[age])]
    np.testing.assert_allclose(a, np.clip(expect, -1, 1).astype(np.float32), atol=1e-6)
    assert np.all(np.isfinite(a))
    # an over-budget solve: its command replaced by the fallback, counted as well
    ctrl2 = make_controller("nmpc", scn, time_budget=0.0)
    obs, _ = env.reset(seed=10_000)
    ctrl2.reset(10_000)
    for _ in range(4):
        obs, *_ = env.step(ctrl2.act(obs))
    st2 = ctrl2.core.stats
    assert st2["over_budget"] == st2["solves"] > 0 and st2["fallbacks"] == st2["solves"]
    assert ctrl2.stats["solver_failures"] == st2["solves"]


def test_budget_clock_cpu_ignores_waiting_wall_counts_it():
    """A solve that waits (as a process descheduled on a shared machine does) is over a wall
    budget but not over a CPU-time budget: with the default ``budget_clock = "cpu"`` the
    benchmark's episodes do not depend on other load."""
    import time as _time

    scn = make_scenario("phantom")
    env = NavigateEnv(scn)
    counts = {}
    for clock in ("cpu", "wall"):
        ctrl = make_controller("nmpc", scn, time_budget=0.02, budget_clock=clock)
        real = ctrl.core._solve_rti

        def waiting(w0, par, iters, real=real):
            _time.sleep(0.03)
            return real(w0, par, iters)

        ctrl.core._solve_rti = waiting
        obs, _ = env.reset(seed=10_000)
        ctrl.reset(10_000)
        for _ in range(3):
            obs, *_ = env.step(ctrl.act(obs))
        st = ctrl.core.stats
        assert st["solves"] > 0
        counts[clock] = st["over_budget"]
    assert counts["cpu"] == 0 and counts["wall"] > 0
    with pytest.raises(Exception, match="budget_clock"):
        make_controller("nmpc", scn, budget_clock="tsc")


def test_route_model_is_the_cycle_model_inside_a_segment():
    """At the environment's own sub-steps and without the coarse-step turn, the route
    model's cycle is the cycle model's (the one tested equal to the environment's step)
    while the body stays in its segment."""
    scn = make_scenario("phantom", pulsatility=0.3)
    cm = build_cycle_model(scn, clamp=False, speed_eps=1e-9)
    rm = build_route_model(scn, turn=False, speed_eps=1e-9)
    rng = np.random.default_rng(0)
    for _ in range(5):
        pos = np.array([rng.uniform(1e-3, 10e-3), rng.uniform(-0.5, 0.5) * 1e-3])
        vel = np.array([0.01, 0.0])
        u = rng.uniform(-1, 1, 2)
        t0 = rng.uniform(0, 1)
        x1 = np.asarray(cm.cycle(cm.state(pos, vel), u, cm.param(0, t0))).ravel()
        x2 = np.asarray(rm.cycle(rm.state(pos, vel, 0), u, rm.param([0, 2], t0))).ravel()
        np.testing.assert_allclose(x2[:4], x1, rtol=1e-12, atol=1e-18)
        assert x2[4] == 0.0 and x2[5] == 1.0          # still in slot 0, divider not crossed


def test_route_model_crosses_into_the_route_child():
    """A body pushed across the phantom's junction moves on to the next slot and records
    the side of the divider it crossed at (positive: the route child's side)."""
    scn = make_scenario("phantom")
    rm = build_route_model(scn, substeps=(1, 1))
    ta = rm.tree_arrays
    L = ta.lens[0]
    x = rm.state(np.array([L - 0.5e-3, -0.4e-3]), np.array([0.015, 0.0]), 0)
    p = rm.param([0, 2])              # route child 2: the lower child of the phantom
    for _ in range(5):
        x = np.asarray(rm.cycle(x, np.array([0.0, -1.0]), p)).ravel()
    assert x[rm.sidx_index] == 1.0
    assert 0.2 < x[rm.sidx_index + 1] < 1.0
    geo = select_slot(route_slots(p, 2, rm.n_slots), 1.0)
    assert float(geo["R"]) == pytest.approx(ta.radii[2])


def test_latency_reconstruction_equals_the_tracker():
    """The filtered position the NMPC recovers from the estimate is the tracker's own
    (its lagged state predicted back by one cycle) to rounding of the float32 observation."""
    scn = make_scenario("phantom")
    ctrl = make_controller("nmpc", scn)
    env = NavigateEnv(scn)
    obs, _ = env.reset(seed=10_001)
    ctrl.reset(10_001)
    core, tr, L = ctrl.core, scn.scanner.repetition_time, scn.tracking.latency_cycles
    n_checked = 0
    for _ in range(12):
        obs, *_ = env.step(ctrl.act(obs))
        n = core.k
        core.observe(obs)                    # parse again (idempotent for the filtered positions)
        m = n - L - 1
        if m >= 0:
            p, v, _ = core.post[m]
            lag = env.core.x_lag[0, 0]       # x̂_{m+1|m}
            pred = p + tr * v + core.mobility * core.impulses[m]
            np.testing.assert_allclose(pred, lag[:2], rtol=0, atol=2e-8)
            n_checked += 1
    assert n_checked >= 8


def test_phase_estimate_tracks_the_cardiac_phase():
    scn = make_scenario("tree_lookahead")
    ctrl = make_controller("oracle", scn)
    env = NavigateEnv(scn, privileged=True)
    obs, _ = env.reset(seed=10_004)
    ctrl.reset(10_004)
    true = (2 * math.pi * scn.flow.frequency * env.core.time[0]) % (2 * math.pi)
    for _ in range(10):
        obs, _, done, _, _ = env.step(ctrl.act(obs))
        if done:
            break
    ph = ctrl.core.phase()
    assert ph is not None
    assert abs((ph - true + math.pi) % (2 * math.pi) - math.pi) < 0.3


def test_arbitrary_observations_give_playable_commands():
    scn = _slow_slew_phantom()
    ctrl = make_controller("nmpc", scn)
    env = NavigateEnv(scn)
    env.observation_space.seed(1)
    ctrl.reset(0)
    amp = 0.375
    for i in range(30):
        obs = env.observation_space.sample()
        if i % 7 == 0:
            obs[i % obs.shape[0]] = np.nan
        a = ctrl.act(obs)
        assert a.dtype == np.float32 and np.all(np.isfinite(a)) and np.all(np.abs(a) <= amp + 1e-7)


def test_demo_episode_writes_its_outputs(tmp_path):
    """The demo's NMPC run (hard rung, Kalman tracking): figure, animation and summary."""
    import json

    from mrinav.controllers.nmpc_run import run_nmpc_episode

    e = run_nmpc_episode(tmp_path / "nmpc", seed=10_000, frames=3)
    for name in ("nmpc.png", "nmpc.gif", "summary.json"):
        assert (tmp_path / "nmpc" / name).stat().st_size > 0
    on_disk = json.loads((tmp_path / "nmpc" / "summary.json").read_text())
    assert on_disk["target_segment"] == e["target_segment"] and on_disk["route"][0] == 0
    assert e["steps"] > 3 and e["solves"] > 0 and len(e["heating_budget_min"]) == 2
    assert e["lateral_error_m"]["nmpc_latency_compensated_rms"] < e["lateral_error_m"]["kalman_rms"]
