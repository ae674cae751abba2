"""Mismatch worlds built by the environments' constructor argument ``world=``: the same
records and the same trajectories as the earlier construction (the nominal scenario's
records with the perturbed scenario's physical fields spliced in, the core replaced)."""

import numpy as np
import pytest

from mrinav.envs._core import NavigateCore
from mrinav.envs.mismatch import CONDITIONS, perturbed_scenario, world_env, world_params
from mrinav.envs.navigate import NavigateEnv, _target_index, core_params
from mrinav.envs.scenarios import make_scenario
from mrinav.envs.vector import NavigateVectorEnv

PHYSICAL = ("tree", "bodies", "phys", "wtab", "noise", "latency")


def spliced(scn, pert, privileged=False):
    """The earlier construction: nominal records, physical fields of the perturbed scenario."""
    nom = core_params(scn, privileged)
    if pert.nominal:
        return nom
    w = core_params(perturbed_scenario(scn, pert), privileged)
    return nom._replace(**{k: getattr(w, k) for k in PHYSICAL})


def assert_same(a, b, where="params"):
    if hasattr(a, "_fields"):
        assert type(a) is type(b) and a._fields == b._fields, where
        for k in a._fields:
            assert_same(getattr(a, k), getattr(b, k), f"{where}.{k}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        np.testing.assert_array_equal(a, b, err_msg=where)
    else:
        assert type(a) is type(b) and a == b, where


@pytest.mark.parametrize("name", ["phantom", "bifurcation_heat"])
def test_world_records_equal_the_spliced_records(name):
    scn = make_scenario(name)
    for cond, pert in CONDITIONS.items():
        assert_same(core_params(scn, world=pert), spliced(scn, pert), f"{name}/{cond}")
        assert_same(world_params(scn, pert), spliced(scn, pert), f"{name}/{cond}")
    # a perturbed world changes the physical records, and only them
    nom, w = core_params(scn), core_params(scn, world=CONDITIONS["radius+20"])
    assert not np.array_equal(w.bodies.hydrodynamic_radius, nom.bodies.hydrodynamic_radius)
    assert_same(w.kf, nom.kf)
    assert_same(w.scales, nom.scales)


def _roll(env, seed, steps=25):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        out.append(np.append(obs, [r, term]))
        if term:
            break
    return np.concatenate(out)


@pytest.mark.parametrize("cond", ["radius+20", "flow-20", "noise_x2", "latency+1"])
def test_world_env_steps_as_the_patched_core(cond):
    scn, pert = make_scenario("phantom"), CONDITIONS[cond]
    old = NavigateEnv(scn)                      # the earlier world_env: params and core replaced
    old.params = spliced(scn, pert)
    rnd, ti = _target_index(scn)
    old.core = NavigateCore(old.params, 1, rnd, ti, ladder=scn.ladder)
    new = world_env(scn, pert)
    assert new.world == pert and isinstance(new, NavigateEnv)
    a, b = _roll(old, 7), _roll(new, 7)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(b, _roll(NavigateEnv(scn), 7))     # the world does differ
    # the vector env takes the same argument: its first row is the single env
    v = NavigateVectorEnv(2, scenario=scn, world=pert)
    vo, _ = v.reset(seed=[7, 8])
    so, _ = NavigateEnv(scn, world=pert).reset(seed=7)
    np.testing.assert_array_equal(vo[0], so)


def test_swarm_scenarios_refuse_a_mismatch_world():
    with pytest.raises(ValueError, match="swarm"):
        NavigateEnv("swarm_injection", world=CONDITIONS["radius+20"])
    NavigateEnv("swarm_injection", world=CONDITIONS["nominal"])
