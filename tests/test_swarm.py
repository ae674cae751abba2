"""Bodies that merge and break in Navigate-v0 (mrinav.nav.swarm, the swarm path of the core).

Merge conserves magnetic volume; the compiled swarm step equals its NumPy twin (merging and
breaking bodies, several seeds); break above and not below the measured threshold (shear
and wall impact); the older ids keep their compiled step; the new id passes both env
checkers; determinism (same seed, single = vector)."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import mrinav  # noqa: F401  (registers the environments)
from mrinav import laws
from mrinav.envs._core import navigate_step, navigate_step_swarm, navigate_step_swarm_ref
from mrinav.envs.navigate import NavigateEnv
from mrinav.nav import swarm as sw

SWARM_ID = "mrinav/Navigate-swarm_injection-v0"


@pytest.fixture(scope="module")
def env():
    e = NavigateEnv("swarm_injection")
    yield e
    e.close()


def _check_state(got: dict, ref: dict, where: str) -> None:
    for name, v in ref.items():
        g = got[name]
        if v.dtype.kind in "fc":
            np.testing.assert_allclose(g, v, rtol=1e-12, atol=1e-12 * (float(np.max(np.abs(v))) if v.size else 0.0),
                                       err_msg=f"{where}: {name}")
        else:
            np.testing.assert_array_equal(g, v, err_msg=f"{where}: {name}")


def test_merge_conserves_magnetic_volume(env):
    c = env.core
    m_u = c.swarm.unit_moment
    merges = 0
    for seed in range(3):
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(40):
            env.step(rng.uniform(-1, 1, 2))
            ss = c.swarm_state
            live = c.status[0] != sw.DEAD
            assert ss.units[0][live].sum() == 8 and ss.units[0][~live].sum() == 0
            np.testing.assert_allclose(ss.moment[0][live].sum(), 8 * m_u, rtol=1e-12)
            assert ss.merges[0] - ss.breaks[0] == 8 - live.sum()
            assert 0.0 <= ss.delivered[0] + ss.lost[0] <= 1.0 + 1e-12
            if c.terminated[0]:
                break
        merges += int(c.swarm_state.merges[0])
    assert merges > 0


def test_kernel_equals_twin_merging(env):
    c = env.core
    for seed in (0, 1, 2):
        env.reset(seed=seed)
        rng = np.random.default_rng(100 + seed)
        for k in range(3):      # the bolus merges within the first cycles
            a = rng.uniform(-1, 1, 2)
            ref = navigate_step_swarm_ref(c, a)
            env.step(a)
            _check_state(c.state_arrays(), ref, f"seed {seed} step {k}")
        assert c.swarm_state.merges[0] > 0


def _single_chain(env, k: int, xi: float):
    """Reset, then one chain of ``k`` units (slot 0) at ``xi`` R off the root's axis along
    B0 (y), every other slot dead."""
    env.reset(seed=0)
    c = env.core
    ss, p = c.swarm_state, c.p
    for i in range(1, p.n_bodies):
        ss.units[0, i] = 0
        c.status[0, i] = sw.DEAD
    sw.set_class(0, 0, k, c.swarm, ss)
    root = int(np.flatnonzero(p.tree.parent < 0)[0])
    c.pos[0, 0] = p.tree.starts[root] + 5e-3 * p.tree.dirs[root] + np.array([0.0, xi * p.tree.radii[root]])
    c.seg[0, 0] = root
    ss.rho0[0, 0] = xi * p.tree.radii[root]
    return c, root


def _critical_speed(c, k: int, xi: float, radius: float) -> float:
    """Mean speed at which the shear at ξ R makes a chain of k units critical (the law)."""
    s = c.swarm
    mn_c = laws.breakup_mason(k, (s.shear_a, s.shear_b))
    rate_c = mn_c / laws.magnetic_time(s.viscosity, s.unit_radius, s.unit_moment)
    return rate_c / laws.poiseuille_pipe_shear_rate(xi, 1.0, 2.0 * radius)


@pytest.mark.parametrize("k", [2, 5, 8])
def test_break_in_shear_above_not_below_threshold(env, k):
    xi = 0.5
    for factor, broken in ((0.95, False), (1.05, True)):
        c, root = _single_chain(env, k, xi)
        p = c.p
        v_c = _critical_speed(c, k, xi, float(p.tree.radii[root]))
        tree = p.tree._replace(vmean=p.tree.vmean / p.tree.vmean[root] * factor * v_c)
        st = c.state_copy()
        f, v = np.zeros((p.n_bodies, p.dim)), np.zeros((p.n_bodies, p.dim))
        sw.swarm_events(0, p.cycle.repetition_time, 1.0, c.swarm, tree, p.phys, p.mdir, c.state, c.swarm_state, f, v)
        sw.swarm_events_ref(st, 0, p.cycle.repetition_time, 1.0, c.swarm, tree, p.phys, p.mdir)
        _check_state(c.state_arrays(), st, f"k = {k}, factor {factor}")
        ss = c.swarm_state
        assert int(ss.breaks[0]) == int(broken), (k, factor)
        live = c.status[0] != sw.DEAD
        assert ss.units[0][live].sum() == k
        if broken:
            assert sorted(ss.units[0][live].tolist()) == sorted(laws.chain_break_pieces(k))
            assert (ss.events[0][live] == sw.EVENT_BROKEN).all()
            # pieces along B0 (y), not touching again
            d = c.pos[0][live][0] - c.pos[0][live][1]
            assert abs(d[0]) < 1e-12 and abs(d[1]) > (k - 2) * c.swarm.unit_radius + c.swarm.contact


def test_field_along_flow_does_not_break(env):
    """The shear projected on B0: no break with B0 normal to the velocity gradient (|m̂·ê_r| = 0)."""
    c, _ = _single_chain(env, 8, 0.5)
    s = c.swarm
    shear, impact = sw.break_criterion(8, 0.5e-3, 0.5e-3, 1e-3, 1e3, 0.0, s, s.k_radius[8], False, 0.03)
    assert not shear and not impact
    shear, _ = sw.break_criterion(8, 0.5e-3, 0.5e-3, 1e-3, 1e3, 1.0, s, s.k_radius[8], False, 0.03)
    assert shear


def test_break_at_wall_impact_above_not_below_threshold(env):
    c, _ = _single_chain(env, 8, 0.5)
    s = c.swarm
    k, half, tr = 8, 8 * s.unit_radius, 0.03
    mn_c = laws.chain_breakup_mason_extension(k, 0.0)
    rate_c = mn_c / laws.magnetic_time(s.viscosity, s.unit_radius, s.unit_moment)
    v_c = rate_c * half                 # laws.impact_strain_rate(v, half) = rate_c
    R, a_h = 1e-3, s.k_radius[k]
    rho = R - a_h
    for factor, broken in ((0.95, False), (1.05, True)):
        rho0 = rho - factor * v_c * tr
        shear, impact = sw.break_criterion(k, rho, rho0, R, 0.0, 1.0, s, a_h, True, tr)
        assert impact == broken and not shear
    # not at the wall: no impact whatever the speed
    assert not sw.break_criterion(k, rho, rho - 10 * v_c * tr, R, 0.0, 1.0, s, a_h, False, tr)[1]


def test_kernel_equals_twin_breaking():
    """Chains that form and break: the swarm events with a shear law 10⁴× weaker, then the
    whole step, kernel against twin."""
    from mrinav.envs.scenarios import make_scenario

    scn = make_scenario("swarm_injection")
    e = NavigateEnv(scn)
    c = e.core
    p = c.p
    breaks = 0
    for seed in (0, 1):
        e.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for k in range(3):
            # break every chain in shear after the pair drift: the criterion with a law 1e4× weaker
            s_weak = c.swarm._replace(shear_a=c.swarm.shear_a * 1e-4)
            st = c.state_copy()
            a = rng.uniform(-1, 1, 2)
            f, v = np.zeros((p.n_bodies, p.dim)), np.zeros((p.n_bodies, p.dim))
            sw.swarm_events(0, p.cycle.repetition_time, 1.0, s_weak, p.tree, p.phys, p.mdir, c.state, c.swarm_state,
                            f, v)
            sw.swarm_events_ref(st, 0, p.cycle.repetition_time, 1.0, s_weak, p.tree, p.phys, p.mdir)
            _check_state(c.state_arrays(), st, f"seed {seed} event {k}")
            ref = navigate_step_swarm_ref(c, a)
            e.step(a)
            _check_state(c.state_arrays(), ref, f"seed {seed} step {k}")
        breaks += int(c.swarm_state.breaks[0])
    assert breaks > 0
    e.close()


def test_existing_ids_keep_their_step():
    for name in ("phantom", "phantom_swarm", "tree3d", "artery_clinical", "arteriole_bead", "bifurcation_heat",
                 "tree_lookahead"):
        e = gym.make(f"mrinav/Navigate-{name}-v0").unwrapped
        assert e.scenario.swarm is None and e.core.swarm is None and e.core.swarm_state is None
        assert e.core._step.kernel is navigate_step
        assert "visible" not in __import__("mrinav.envs._core", fromlist=["obs_fields"]).obs_fields(
            e.params.dim, e.params.n_bodies, False, e.scenario.ladder, e.scenario.swarm)
        e.close()
    e = gym.make(SWARM_ID).unwrapped
    assert e.core._step.kernel is navigate_step_swarm
    e.close()


def test_swarm_id_passes_both_checkers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(SWARM_ID)
        check_env(env.unwrapped)
        sb3_check(env, warn=True)
        env.close()
    spec = gym.spec(SWARM_ID)
    assert spec.max_episode_steps == 400 and spec.reward_threshold == 5.0


def test_determinism_and_vector_equals_single():
    from mrinav.envs.vector import NavigateVectorEnv

    a = np.random.default_rng(7).uniform(-1, 1, (30, 2))

    def run(seed):
        e = NavigateEnv("swarm_injection")
        out = [e.reset(seed=seed)[0]]
        for x in a:
            o, r, te, tr, info = e.step(x)
            out.append(np.append(o, [r, info["delivered_fraction"]]))
        return np.concatenate(out)

    r0 = run(3)
    assert np.array_equal(r0, run(3))
    v = NavigateVectorEnv(2, scenario="swarm_injection")
    obs, _ = v.reset(seed=2)
    single = NavigateEnv("swarm_injection")
    o1, _ = single.reset(seed=3)
    assert np.array_equal(obs[1], o1)
    for x in a:
        obs, r, te, tr, _ = v.step(np.stack([x, x]))
        o1, r1, te1, *_ = single.step(x)
        assert np.array_equal(obs[1], o1) and r[1] == r1
        if te1:
            break


def test_state_roundtrip(env):
    env.reset(seed=4)
    for _ in range(3):
        env.step(np.array([0.0, -1.0]))
    s = env.get_state()
    a = [np.array([0.3, -0.7])] * 10
    first = [env.step(x)[0] for x in a]
    env.set_state(s)
    again = [env.step(x)[0] for x in a]
    assert all(np.array_equal(x, y) for x, y in zip(first, again))


def test_chain_bodies_from_rpy():
    from mrinav.nav.body import BODIES

    unit = BODIES["agglomerate_100um"]
    bodies = sw.chain_bodies(unit, 4)
    assert bodies[0].hydrodynamic_radius == unit.hydrodynamic_radius
    a = [b.hydrodynamic_radius for b in bodies]
    assert all(x < y for x, y in zip(a, a[1:]))                  # grows with k
    assert all(y < k * unit.hydrodynamic_radius for k, y in enumerate(a[1:], start=2))   # shielding
    for k, b in enumerate(bodies, start=1):
        assert math.isclose(b.magnetic_volume, k * unit.magnetic_volume, rel_tol=1e-12)
        if k > 1:
            assert b.drag_along_field < 1.0 < b.drag_across_field   # a chain moves more easily along B0


def test_sb3_adapter_runs_the_swarm_task_like_the_vector_env():
    """The SB3 VecEnv adapter passes the swarm options to its cores: its sub-environments
    step as the vector env's; mismatch worlds are refused for swarm scenarios."""
    from mrinav.envs.mismatch import Perturbation
    from mrinav.envs.sb3 import NavigateSB3VecEnv
    from mrinav.envs.vector import NavigateVectorEnv

    a = np.random.default_rng(11).uniform(-1, 1, (12, 2, 2))
    sb = NavigateSB3VecEnv(2, scenario="swarm_injection")
    sb.seed(5)
    o_sb = sb.reset()
    v = NavigateVectorEnv(2, scenario="swarm_injection")
    o_v, _ = v.reset(seed=5)
    assert o_sb.shape == o_v.shape and np.array_equal(o_sb, o_v)
    for x in a:
        o_sb, r_sb, *_ = sb.step(x)
        o_v, r_v, *_ = v.step(x)
        assert np.array_equal(o_sb, o_v) and np.array_equal(r_sb, np.asarray(r_v, dtype=r_sb.dtype))
    with pytest.raises(ValueError, match="swarm"):
        NavigateSB3VecEnv(2, scenario="swarm_injection", world=Perturbation(radius=1.2))
