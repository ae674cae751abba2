"""A static gradient (:class:`mrinav.nav.sources.StaticGradient`) as the actuator of the
navigation environments: the scanner path at duty 1 (no tracking phase), through the v0 and
v1 motions; imaging by a tracker once per command period, or none."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import mrinav.envs  # noqa: F401  (registers the ids)
from mrinav.config import ConfigError
from mrinav.nav import sources as S
from mrinav.nav.dynamics import advance_cycle_ref
from mrinav.nav.dynamics_v1 import advance_cycle_v1_ref
from mrinav.nav.scanner import Cycle, ScannerParams, gradient_pulses_ref

SRC = dict(kind="static", max_gradient="40 mT/m", axial_field=3.0, command_period="30 ms", slew_rate=1e5)
ACTIONS = np.array([[0.3, 1.0], [0.3, 1.0], [-0.6, 0.2], [1.0, -1.0], [0.0, 0.0], [0.5, 0.5], [-1.0, 1.0],
                    [0.25, -0.75]])


def _env(physics: str, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")     # the v0 ids' deprecation notice
        return gym.make(f"mrinav/Navigate-phantom-{physics}", **kw)


def test_static_gradient_as_the_navigation_actuator():
    """A static gradient drives the navigation environments as a scanner of kind 'static'
    (duty 1, the command period as the cycle, no heat derating); an MRI scanner keeps D < 1;
    the scenario options refuse two actuators, and the sources whose field varies in space on
    the v0 motion (tests/test_source_force_v1.py has them on v1)."""
    from envs.scenarios import apply_overrides, build_scenario, make_scenario

    sc = S.source(SRC).as_scanner()
    assert sc.kind == "static" and sc.duty_cycle == 1.0 and sc.max_gradient == pytest.approx(0.04)
    assert sc.tracking_time == 0.0 and sc.propulsion_time == pytest.approx(0.03)
    assert sc.rms_gradient == sc.max_gradient     # coil heat never derates a held gradient
    scn = make_scenario("phantom", source=SRC)
    assert scn.scanner == sc
    assert apply_overrides(make_scenario("phantom"), source=SRC).scanner == sc
    assert build_scenario(scn.tree, 0.01, source=S.source(SRC)).scanner == sc
    with pytest.raises(ConfigError, match="duty_cycle") as err:
        sc.with_(kind="mri")
    assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="duty_cycle must be 1"):
        sc.with_(duty_cycle=0.5)
    for bad, word in ((dict(source=SRC, scanner="clinical"), "one actuator"),
                      (dict(source=dict(kind="maxwell_pair", radius=0.02, current=1.0)), "v1 motion only"),
                      (dict(source=dict(SRC, axis=(1, 0, 0))), "along z"),
                      (dict(source=dict(kind="static", max_gradient=0.04)), "axial_field"),
                      (dict(source=dict(SRC, max_gradient="20 T/m")), "max_gradient"),
                      (dict(source=dict(SRC, command_period="10 us")), "command_period")):
        with pytest.raises(ConfigError, match=word) as err:
            make_scenario("phantom", **bad)
        assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="one actuator"):
        make_scenario("bifurcation_heat", source=SRC, scanner="clinical")


def _duty_one(src: S.StaticGradient, substeps) -> tuple[ScannerParams, Cycle]:
    """The scanner path at duty 1 of the source's limits, built here from its fields."""
    g, t = float(src.max_gradient), float(src.command_period)
    return (ScannerParams(max_gradient=g, slew_rate=float(src.slew_rate), rms_gradient=g,
                          thermal_time_constant=10.0, repetition_time=t, duty_cycle=1.0),
            Cycle(t, 1.0, int(substeps[0]), int(substeps[1])))


@pytest.mark.parametrize("physics", ["v0", "v1"])
def test_a_static_gradient_equals_the_scanner_path_at_duty_1(physics):
    """Through Navigate-phantom-{v0,v1} with ``source=``: each cycle's gradient is the source's
    commanded gradient held for the whole command period less one ramp (impulse
    ``G (T − |G|/S)`` per axis, to round-off), and the bodies' path is the NumPy twin of the
    scanner path at duty 1 (limiter and motion, records built here from the source) to
    round-off. Both motions play duty 1 exactly (no tracking phase)."""
    src = S.source(SRC)
    env = _env(physics, source=src)
    core = env.unwrapped.core
    env.reset(seed=3)
    sp, cyc = _duty_one(src, core.p.cycle[2:])
    assert core.p.cycle == cyc and core.p.cycle.duty_cycle == 1.0
    moved = 0.0
    for a in ACTIONS.astype(np.float32).astype(float):     # the actions as the env receives them
        st = core.state_copy()
        peak, ramp, _ = gradient_pulses_ref(np.clip(a[None, :], -1, 1), sp, st["rms"])
        if physics == "v0":
            ref = advance_cycle_ref(st["pos"], st["vel"], st["seg"], st["status"], st["time"], peak, ramp, cyc,
                                    core.p.tree, core.p.bodies, core.p.phys, core.p.wtab, core.p.gvec, core.p.mdir)
        else:
            m = core.motion
            ref = advance_cycle_v1_ref(st["pos"], st["vel"], st["seg"], st["status"], st["time"], peak, ramp, cyc,
                                       core.p.tree, m.junc, core.p.bodies, m.phys, core.p.wtab, core.p.gvec,
                                       core.p.mdir, m.integ, step=st["h_step"])
        env.step(a.astype(np.float32))
        held = np.asarray(src.commanded(np.r_[a, 0.0]).gradient_vector)[:2]
        np.testing.assert_allclose(core.peak[0], held, rtol=1e-15, atol=0)
        tp = cyc.duty_cycle * src.command_period
        np.testing.assert_allclose(core.impulse[0], held * (tp - np.abs(held) / src.slew_rate), rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(ref[5], core.impulse, rtol=1e-15, atol=0)
        np.testing.assert_allclose(core.pos, ref[0], rtol=0, atol=1e-10 * core.p.scales.root_radius)
        np.testing.assert_allclose(core.vel, ref[1], rtol=1e-8, atol=1e-14)
        assert np.array_equal(core.seg, ref[2]) and np.array_equal(core.status, ref[3])
        moved = max(moved, float(np.max(np.abs(core.pos - st["pos"]))))
        if core.terminated[0]:
            break
    assert moved > 1e-5     # the bodies moved (the comparison is not of a body at rest)


#: a whole Navigate-phantom-v1 episode under the static source, in a child process (a cycle
#: that never returns cannot be interrupted inside compiled code): its length, arrival flag,
#: and the most integrator steps (accepted + rejected) one cycle took
_EPISODE = """
import json, sys, warnings
import gymnasium as gym, numpy as np
import mrinav.envs
src = json.loads(sys.argv[1])
env = gym.make("mrinav/Navigate-phantom-v1", source=src)
core = env.unwrapped.core
env.reset(seed=7)
n, most, term, trunc = 0, 0, False, False
while not (term or trunc):
    before = int(core.counters[0, 0] + core.counters[0, 1])
    _, _, term, trunc, _ = env.step(np.array([0.0, 0.5], dtype=np.float32))
    most = max(most, int(core.counters[0, 0] + core.counters[0, 1]) - before)
    n += 1
print(json.dumps(dict(steps=n, terminated=bool(term), truncated=bool(trunc), most=most,
                      limit=env.spec.max_episode_steps)))
"""


def test_a_static_source_runs_a_whole_v1_episode():
    """A static gradient (duty 1) through Navigate-phantom-v1: a whole episode ends (arrival,
    exit or the time limit) in bounded wall time, each cycle in a bounded number of
    integrator steps. The compiled step is built (or loaded) here first with the MRI scanner
    (the same kernel), so the child loads it from numba's cache."""
    import json
    import subprocess
    import sys

    env = _env("v1")
    env.reset(seed=0)
    env.step(np.zeros(2, dtype=np.float32))
    run = subprocess.run([sys.executable, "-c", _EPISODE, json.dumps(SRC)], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["terminated"] or out["truncated"], out
    assert 1 <= out["steps"] <= out["limit"] and 1 <= out["most"] < 200, out


def test_a_hand_built_duty_1_scanner_gives_the_same_episode():
    """``source=`` and ``scanner=`` a duty-1 record of kind 'static' with the same limits give
    the same trajectory bit for bit (the source is nothing but that actuator)."""
    src = S.source(SRC)
    rec = dict(name="held", kind="static", b0=3.0, max_gradient=0.04, slew_rate=1e5, rms_gradient=0.04,
               thermal_time_constant=10.0, repetition_time=0.03, duty_cycle=1.0)
    paths = []
    for kw in (dict(source=src), dict(scanner=rec)):
        env = _env("v0", **kw)
        env.reset(seed=5)
        paths.append(np.array([env.step(a.astype(np.float32))[0] for a in ACTIONS]))
    np.testing.assert_array_equal(paths[0], paths[1])


@pytest.mark.parametrize("physics", ["v0", "v1"])
def test_the_mri_scanner_tends_to_the_static_gradient_as_duty_tends_to_one(physics):
    """Under a constant command the MRI scanner's path (same limits, ramps at 1e5 T/m/s) tends
    to the static gradient's as D → 1: the difference falls about tenfold per tenfold
    shorter tracking phase."""
    def path(**kw):
        env = _env(physics, **kw)
        env.reset(seed=3)
        out = []
        for _ in range(25):
            _, _, term, trunc, _ = env.step(np.array([0.3, 1.0], dtype=np.float32))
            out.append(env.unwrapped.core.pos[0, 0].copy())
            if term or trunc:
                break
        return np.array(out)

    static = path(source=SRC)
    diffs = []
    for duty in (0.99, 0.999, 0.9999):
        mri = path(scanner=dict(name="near_static", b0=3.0, max_gradient=0.04, slew_rate=1e5, rms_gradient=0.04,
                                thermal_time_constant=10.0, repetition_time=0.03, duty_cycle=duty))
        n = min(len(mri), len(static))
        diffs.append(float(np.max(np.abs(mri[:n] - static[:n]))))
    # first order in the tracking phase's length, down to D = 0.9999 (the static path plays
    # duty 1 exactly in both motions, no lead-in)
    assert diffs[0] > 0.0 and all(0.05 * d0 < d1 < 0.2 * d0 for d0, d1 in zip(diffs, diffs[1:])), diffs


def test_no_tracker_means_no_measurement():
    """``tracking={"dropout_probability": 1}``: no image is ever received, so the estimate
    does not depend on the measurement noise (it does with a tracker)."""
    def observations(**trk):
        env = _env("v0", source=SRC, tracking=trk)
        env.reset(seed=2)
        return np.array([env.step(a.astype(np.float32))[0] for a in ACTIONS])

    none = [observations(dropout_probability=1.0, noise_std=s) for s in (50e-6, 500e-6)]
    np.testing.assert_array_equal(none[0], none[1])
    seen = [observations(dropout_probability=0.0, noise_std=s) for s in (50e-6, 500e-6)]
    assert not np.array_equal(seen[0], seen[1])
    with pytest.raises(ConfigError, match="dropout_probability"):
        _env("v0", source=SRC, tracking={"dropout_probability": 1.5})


@pytest.mark.parametrize("every", [1, 4])
def test_a_tracker_every_n_commands_images_cycles_0_n_2n(every):
    """``tracking={"image_every": n}``: the received images are exactly those of cycles
    ``k ≡ 0 (mod n)`` (no dropouts, no latency), and between them the filter only predicts —
    the position variance grows on every cycle without an image and falls on every cycle with one."""
    env = _env("v0", source=SRC, tracking={"image_every": every, "dropout_probability": 0.0, "latency_cycles": 0})
    env.reset(seed=3)
    core = env.unwrapped.core
    received, var = [], [float(core.P_est[0, 0, 0, 0])]
    for k, a in enumerate(np.tile(ACTIONS, (2, 1))):
        env.step(a.astype(np.float32))
        if core.status[0, 0] != 0:
            break
        received.append(bool(core.okbuf[0, 0, 0]))
        var.append(float(core.P_est[0, 0, 0, 0]))
    n = len(received)
    assert n >= 9
    assert received == [k % every == 0 for k in range(n)]
    for k in range(n):
        assert (var[k + 1] < var[k]) if received[k] else (var[k + 1] > var[k]), (k, received[k])
    with pytest.raises(ConfigError, match="image_every"):
        _env("v0", source=SRC, tracking={"image_every": 0})
