"""Gradient sources that vary in space as forces of the v1 navigation motion
(:class:`mrinav.nav.sources.NavSource`): the force law against analytic limits, the compiled
force against its NumPy twin, the v1 kernel against its twin with a source, and the commanded
Maxwell pair against the uniform static gradient where both apply."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import mrinav.envs  # noqa: F401  (registers the ids)
from mrinav import laws
from mrinav.config import ConfigError
from mrinav.envs.navigate import core_params
from mrinav.envs.scenarios import make_scenario
from mrinav.nav import dynamics_v1 as v1
from mrinav.nav import sources as S
from mrinav.nav.body import BODIES
from mrinav.nav.scanner import gradient_pulses_ref

BODY = BODIES["agglomerate_300um"]
MS = BODY.moment
MU0 = 4.0 * math.pi * laws.MU0_OVER_4PI
#: a Maxwell pair around the 2-D phantom (axis y, the moment axis of 2-D trees), inside a
#: 3 T bore (bias along the axis); :func:`_pair` sets the current for 40 mT/m
PAIR = dict(kind="maxwell_pair", radius=0.06, current=1.0, centre=(0.02, 0.0, 0.0), axis=(0.0, 1.0, 0.0),
            bias_field=(0.0, 3.0, 0.0), command_period="30 ms", slew_rate=1e5)


def _pair(**kw):
    """The pair of :data:`PAIR` (with ``kw``) whose centre gradient is 40 mT/m."""
    d = {k: v for k, v in (PAIR | kw).items() if k not in ("kind", "current", "radius")}
    return S.MaxwellPair.for_gradient("40 mT/m", PAIR["radius"], **d)


def _loop_axial_gradient(z, radius, h, ni):
    """∂B_z/∂z on the axis of the pair (+NI at +h, −NI at −h), differentiated by hand."""
    def d(zz):
        return -1.5 * MU0 * ni * radius**2 * zz * (radius**2 + zz * zz) ** -2.5
    return d(z - h) - d(z + h)


def test_pair_force_on_axis_is_the_analytic_gradient_and_kernel_equals_twin():
    pair = S.MaxwellPair(radius=0.05, current=40.0, turns=200, axis=(0.0, 0.0, 1.0), bias_field=(0.0, 0.0, 3.0))
    ns = S.nav_source(pair, [BODY], 3, held=False)
    gc = pair.centre_gradient
    for z in (-0.03, -0.01, 0.0, 0.004, 0.02, 0.035):
        for g_axis in (gc, -0.5 * gc):
            s = ns.source_scale * g_axis
            want = MS * s * _loop_axial_gradient(z, 0.05, pair.spacing, 40.0 * 200)
            ref = S.source_force_ref(ns, np.array([0.0, 0.0, z]), np.array([0.0, 0.0, g_axis]), MS)
            ker = S.source_force(ns, 0.0, 0.0, z, g_axis, MS)
            assert abs(ref[2] - want) <= 1e-7 * abs(MS * gc)
            assert abs(ref[0]) + abs(ref[1]) <= 1e-12 * abs(MS * gc)
            np.testing.assert_allclose(ker, ref, rtol=1e-12, atol=1e-12 * abs(MS * gc))
    # at the centre: exactly the uniform force M_s V_m g along the axis
    f = S.source_force_ref(ns, np.zeros(3), np.array([0.0, 0.0, gc]), MS)
    np.testing.assert_allclose(f, [0.0, 0.0, MS * gc], rtol=1e-9, atol=1e-20)


@pytest.mark.parametrize("shape", ["sphere", "cylinder"])
def test_magnet_force_is_a_finite_difference_of_m_dot_b_and_saturates(shape):
    kw = dict(length=0.01) if shape == "cylinder" else {}
    mag = S.PermanentMagnet(shape=shape, radius=0.005, magnetization=1.0e6, centre=(0.0, 0.0, -0.02),
                            axis=(0.0, 0.6, 0.8), **kw)
    rng = np.random.default_rng(7)
    for bias, far in (((0.0, 0.0, 3.0), False), ((0.0, 0.0, 0.0), False), ((0.0, 0.0, 0.0), True)):
        ns = S.nav_source(mag, [BODY], 3, held=True, bias=bias)
        c = MS / ns.source_saturation_field
        for _ in range(4):
            x = rng.uniform(-0.006, 0.006, 3) + (np.array([0.0, 0.0, 0.06]) if far else 0.0)
            b0 = mag.field(x) + np.asarray(bias)
            m = min(c * np.linalg.norm(b0), MS)
            mhat = b0 / np.linalg.norm(b0)
            h = 1e-7
            fd = np.array([(m * mhat @ (mag.field(x + e) - mag.field(x - e))) / (2 * h) for e in h * np.eye(3)])
            ref = S.source_force_ref(ns, x, np.zeros(3), MS)
            ker = np.array(S.source_force(ns, x[0], x[1], x[2], 0.0, MS))
            np.testing.assert_allclose(ref, fd, rtol=2e-5, atol=2e-5 * np.max(np.abs(fd)))
            # the cylinder's gradient is a central difference: round-off ~1e-10 of it (test_sources)
            np.testing.assert_allclose(ker, ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(ref)))
    # far from a magnet without a bias field the moment is linear: F = (c/2) ∇|B|² (not saturated)
    ns = S.nav_source(mag, [BODY], 3, held=True, bias=(0.0, 0.0, 0.0))
    x = np.array([0.001, 0.002, 0.08])
    c = MS / ns.source_saturation_field
    assert c * np.linalg.norm(mag.field(x)) < MS
    h = 1e-7
    fd = np.array([0.5 * c * (np.sum(mag.field(x + e) ** 2) - np.sum(mag.field(x - e) ** 2)) / (2 * h)
                   for e in h * np.eye(3)])
    np.testing.assert_allclose(S.source_force_ref(ns, x, np.zeros(3), MS), fd, rtol=2e-5)


def test_soft_moment_saturates_at_a_third_of_mu0_ms():
    assert math.isclose(S.saturation_field([BODY]), MU0 * BODY.saturation_magnetization / 3.0, rel_tol=1e-12)


def _v1(scn):
    p = core_params(scn)
    junc = v1.junction_arrays(p.tree)
    from mrinav.envs.navigate import motion_v1
    m = motion_v1(scn, p)
    return p, junc, m.phys, m.integ


@pytest.mark.parametrize("which", ["commanded_pair", "held_magnet"])
def test_v1_kernel_equals_twin_with_a_source(which):
    if which == "commanded_pair":
        scn = make_scenario("phantom", physics="v1", source=_pair())
    else:
        scn = make_scenario("phantom", physics="v1",
                            held_source=dict(kind="permanent_magnet", shape="cylinder", radius=0.004, length=0.008,
                                             magnetization=2.0e4, centre=(0.025, 0.02, 0.0), axis=(0.0, 1.0, 0.0)))
    p, junc, phys, integ = _v1(scn)
    assert phys.source_kind >= 0
    rng = np.random.default_rng(4)
    B, nb, d = 2, p.n_bodies, p.dim
    pos = np.zeros((B, nb, d))
    pos[:, 0, 0] = 1e-3
    pos[:, 0, 1] = rng.uniform(-0.3, 0.3, B) * p.tree.radii[0]
    vel = np.zeros((B, nb, d))
    state = (pos, vel, np.zeros((B, nb), np.int64), np.zeros((B, nb), np.int64), np.zeros(B))
    rms = np.zeros((B, d))
    acts = rng.uniform(-1, 1, (B, d))
    same = 0
    for c in range(40):
        peak, ramp, rms = gradient_pulses_ref(acts, p.scanner, rms)
        ker = [x.copy() for x in state]
        cnt = np.zeros((B, 3), np.int64)
        v1.advance_cycle_v1(*ker, peak, ramp, p.cycle, p.tree, junc, p.bodies, phys, p.wtab, p.gvec, p.mdir, integ,
                            np.zeros((B, d)), cnt)
        ref = v1.advance_cycle_v1_ref(*[x.copy() for x in state], peak, ramp, p.cycle, p.tree, junc, p.bodies, phys,
                                      p.wtab, p.gvec, p.mdir, integ)
        np.testing.assert_array_equal(ker[2], ref[2])
        np.testing.assert_array_equal(ker[3], ref[3])
        dx = np.max(np.abs(ker[0] - ref[0])) / integ.length_scale
        if np.array_equal(cnt, ref[6]):
            same += 1
            assert dx < 1e-10
        else:
            assert dx < 50 * integ.tolerance
        state = tuple(ker)
        if rng.uniform() < 0.3:
            acts = rng.uniform(-1, 1, (B, d))
    assert same >= 32


def _episode(src, actions, seed=5, tolerance=None):
    env = gym.make("mrinav/Navigate-phantom-v1", source=src, tracking={"dropout_probability": 1.0},
                   tolerance=tolerance)
    env.reset(seed=seed)
    core = env.unwrapped.core
    path = []
    for a in actions:
        env.step(a.astype(np.float32))
        path.append(core.pos[0, 0].copy())
        if core.status[0, 0] != 0:
            break
    return np.array(path)


def test_a_linear_pair_equals_the_static_gradient_where_both_apply():
    """Commanded along its axis (y, the moment axis of a 2-D tree), a linear Maxwell pair in
    a bias B0 along the axis pulls as the uniform static gradient of the same strength, to
    the concomitant terms ``O(G r/B0)``: at a tight error target (1e-9) the paths agree to a
    small fraction of the lumen radius, and ten times closer at ten times the bias."""
    rng = np.random.default_rng(1)
    actions = np.zeros((40, 2))
    actions[:, 1] = rng.uniform(-1, 1, 40)
    static = _episode(dict(kind="static", max_gradient="40 mT/m", axial_field=3.0, command_period="30 ms",
                           slew_rate=1e5), actions, tolerance=1e-9)
    dev = {}
    for b0 in (3.0, 30.0):
        pair_path = _episode(_pair(model="linear", bias_field=(0.0, b0, 0.0)), actions, tolerance=1e-9)
        n = min(len(pair_path), len(static))
        assert n >= 30
        dev[b0] = float(np.max(np.abs(pair_path[:n] - static[:n])))
    radius = 1e-3
    assert dev[3.0] < 1e-3 * radius, dev
    assert dev[30.0] < 0.2 * dev[3.0], dev
    moved = float(np.max(np.abs(static[:, 1] - static[0, 1])))
    assert moved > 0.05 * radius     # the command moved the body: the comparison is not trivial


def test_source_options_are_checked_in_one_line():
    with pytest.raises(ConfigError, match="v1 motion only"):
        make_scenario("phantom", source=PAIR)
    with pytest.raises(ConfigError, match="held_source"):
        make_scenario("phantom", physics="v1",
                      source=dict(kind="permanent_magnet", shape="sphere", radius=0.004, magnetization=1e6,
                                  centre=(0.02, 0.02, 0.0)))
    with pytest.raises(ConfigError, match="coordinate axis"):
        make_scenario("phantom", physics="v1", source=PAIR | {"axis": (0.0, 0.0, 1.0)})
    with pytest.raises(ConfigError, match="reaches"):
        make_scenario("phantom", physics="v1",
                      held_source=dict(kind="permanent_magnet", shape="sphere", radius=0.004, magnetization=1e6,
                                       centre=(0.01, 0.0, 0.0)))
