"""The public observation layout (mrinav.envs.ObservationLayout) against the environment's observations."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mrinav.envs import INFO_FIELDS, OBSERVABLE_INFO, ObservationLayout
from mrinav.envs.ladder import LadderOptions
from mrinav.envs.navigate import NavigateEnv
from mrinav.envs.vector import NavigateVectorEnv
from mrinav.nav.scanner import heat_remaining
from mrinav.nav.swarm import SwarmOptions


@pytest.mark.parametrize("dim,nb,priv,ladder,swarm", list(itertools.product(
    [2, 3], [1, 3], [False, True],
    [None, LadderOptions(heat_obs=True), LadderOptions(heat_obs=True, route_obs=True)], [None, SwarmOptions()])))
def test_fields_tile_the_vector(dim, nb, priv, ladder, swarm):
    lay = ObservationLayout.build(dim, nb, priv, ladder, swarm)
    cover = np.zeros(lay.size, dtype=int)
    for f in lay.fields.values():
        assert len(f.slices) == (nb if f.per_body else 1)
        for s in f.slices:
            assert s.stop - s.start == f.size
            cover[s] += 1
    assert np.all(cover == 1)
    assert set(lay.privileged_fields) == ({"true_axial", "true_lateral", "true_on_route"} if priv else set())
    for i in range(nb):
        blk = lay.body_block(i)
        assert lay["axial"].slice(i).start == blk.start and lay["axial"].slice(i).stop <= blk.stop


@pytest.mark.parametrize("scenario", ["phantom", "tree_lookahead", "bifurcation_heat", "phantom_swarm"])
def test_env_layout_reads_its_observations(scenario):
    env = NavigateEnv(scenario, privileged=True)
    lay = env.observation_layout
    assert env.observation_space.shape == (lay.size,)
    assert NavigateVectorEnv(2, scenario=scenario).single_observation_space.shape == (
        NavigateEnv(scenario).observation_layout.size,)
    p = env.params
    obs, info = env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(15):
        a = rng.uniform(-1.2, 1.2, p.dim).astype(np.float32)
        obs, _, term, _, info = env.step(a)
        assert set(info) <= set(INFO_FIELDS)
        np.testing.assert_array_equal(lay.value(obs, "last_action"), np.clip(a, -1, 1))
        c = env.core
        for i in range(p.n_bodies):
            # the block's segment: the one the estimate is nearest to (in units of its radius)
            r = float(lay.si(obs, "radius", i)[0])
            assert np.min(np.abs(p.tree.radii - r)) <= 1e-6 * r
            np.testing.assert_allclose(lay.si(obs, "lateral", i) / r, lay.value(obs, "lateral", i), rtol=1e-12)
            v = lay.si(obs, "velocity", i)
            np.testing.assert_allclose(v, np.clip(c.x_est[0, i, p.dim:] / p.scales.reference_speed, -100, 100)
                                       .astype(np.float32).astype(float) * p.scales.reference_speed, rtol=1e-12)
            seg = int(c.seg[0, i])
            assert float(lay.value(obs, "true_on_route", i)[0]) == float(p.route.on_route[c.target_idx[0], seg])
        if "heat_budget" in lay:
            np.testing.assert_array_equal(lay.value(obs, "heat_budget"),
                                          heat_remaining(c.rms[0], p.scanner.rms_gradient).astype(np.float32))
        if term:
            break
    assert set(OBSERVABLE_INFO) == {"target_segment", "sim_time_s", "gradient_T_per_m"}


def test_si_refuses_units_of_unobserved_segments():
    lay = NavigateEnv("tree_lookahead", privileged=True).observation_layout
    obs = np.zeros(lay.size)
    with pytest.raises(ValueError, match="true_lateral"):
        lay.si(obs, "true_lateral")
    with pytest.raises(ValueError, match="without scales"):
        ObservationLayout.build(2, 1, False).si(obs, "velocity")


def test_controllers_read_through_the_env_layout():
    from mrinav.controllers import make_controller

    for name in ("push", "pid", "nmpc"):
        ctrl = make_controller(name, "tree_lookahead")
        lay = getattr(ctrl, "knowledge", None)
        lay = lay.layout if lay is not None else ctrl.layout
        assert lay.slices() == NavigateEnv("tree_lookahead").observation_layout.slices()
        assert lay.scales == NavigateEnv("tree_lookahead").observation_layout.scales


def test_docs_render_the_layout():
    """docs/environments.md carries the layout table and the info table as the code renders them."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "environments.md").read_text(encoding="utf-8")
    lay = NavigateEnv("tree_lookahead", privileged=True).observation_layout
    assert lay.markdown() in text
    for k, (d, v) in INFO_FIELDS.items():
        assert f"| `{k}` | {d} | {'yes' if v else 'no'} |" in text
