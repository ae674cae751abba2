"""The prediction model of the v1 junction (mrinav.controllers.model, ``junction="v1"``): its
flow is the v1 kernel's field, its one-cycle prediction at fine sub-steps follows the v1
NumPy twin through a junction, its crossing side follows the junction zone, and v0
scenarios keep the v0 model."""

from __future__ import annotations

import numpy as np
import pytest

from mrinav import laws
from mrinav.config import ConfigError
from mrinav.controllers.model import _v1_flow, build_route_model, route_slot_size, route_slots, select_slot
from mrinav.envs.navigate import core_params
from mrinav.envs.scenarios import make_scenario
from mrinav.nav import dynamics_v1 as v1
from mrinav.nav.scanner import ramp_time
from mrinav.symbolic import casadi_module

ca = casadi_module()


def _twin(scn):
    p = core_params(scn)
    junc = v1.junction_arrays(p.tree)
    inert, _ = v1.inertial_v1(p.bodies, p.phys.viscosity, p.cycle.repetition_time)
    phys = p.phys._replace(inertial=inert)
    integ = v1.integrator(p.tree, 1e-6)
    return p, junc, phys, integ, v1._Ref(p.tree, junc, p.bodies, phys, p.wtab, p.gvec, p.mdir, integ)


def test_junction_model_follows_the_physics():
    """v0 scenarios keep the v0 model (same parameter layout); v1 ones get the v1 junction."""
    m0 = build_route_model(make_scenario("tree_lookahead"))
    m1 = build_route_model(make_scenario("tree_lookahead", physics="v1"))
    assert m0.junction == "v0" and m0.n_param == 2 + 3 * route_slot_size(2)
    assert m1.junction == "v1" and m1.n_param == 2 + 3 * route_slot_size(2, "v1") > m0.n_param
    with pytest.raises(ConfigError, match="junction"):
        build_route_model(make_scenario("phantom"), junction="v2")


@pytest.mark.parametrize("name", ["tree_lookahead", "tree3d"])
def test_v1_model_flow_is_the_kernel_field(name):
    """At random points around every junction, for every segment label, the model's blended
    flow, wall-factor blend and Faxén sum equal the v1 twin's field (``_Ref.field``)."""
    scn = make_scenario(name, physics="v1")
    m = build_route_model(scn, n_slots=2)
    p, junc, phys, integ, ref = _twin(scn)
    tree, dim = p.tree, p.dim
    a = float(p.bodies.hydrodynamic_radius[0])
    X = ca.SX.sym("x", dim)
    P = ca.SX.sym("p", m.n_param)
    geo = select_slot(route_slots(P, dim, m.n_slots, "v1"), 0.0)
    u, scalars = _v1_flow(X, geo, bool(phys.pipe))
    wall = sum(w * laws.wall_factor_kdf(a / R, 0.0) for w, R, _, _ in scalars)
    total = sum(w for w, _, _, _ in scalars)
    fn = ca.Function("f", [X, P], [u, wall, total])
    rng = np.random.default_rng(4)
    n_checked = 0
    for lab in range(tree.lens.shape[0]):
        nodes = [tree.starts[lab], junc.ends[lab]]
        kids = [int(c) for c in tree.children[lab] if c >= 0]
        par = m.param([lab] + kids[:1])
        for node in nodes:
            for _ in range(40):
                x = node + rng.uniform(-2.5, 2.5, dim) * tree.radii[lab]
                u_ref, w_ref = ref.field(x, lab)
                wall_ref = sum(wt * float(laws.wall_factor_kdf(a / tree.radii[j], 0.0)) for j, wt in w_ref)
                u_m, wall_m, tot_m = (np.asarray(v).ravel() for v in fn(x, par))
                scale = float(np.max(np.abs(tree.vmean)))
                np.testing.assert_allclose(u_m, u_ref, rtol=0, atol=1e-12 * scale)
                if w_ref:
                    assert wall_m[0] == pytest.approx(wall_ref, rel=1e-12)
                    assert tot_m[0] == pytest.approx(sum(wt for _, wt in w_ref), rel=1e-12)
                n_checked += 1
    assert n_checked >= 40 * 2 * tree.lens.shape[0]


def test_v1_model_at_fine_substeps_follows_the_twin_through_a_junction():
    """From states in the root of the hard rung short of its first junction, 4 cycles of the
    v1 twin (tolerance 1e-6) and of the model at 32 + 32 sub-steps (no coarse-step turn) along
    the route the twin's body took: positions within 0.15 root radii per cycle predicted (the
    model has no walls) and at most a fifth of the v0 junction model's error summed over the cases; the
    model's crossing side is on the route's side wherever the twin's body has left the zone."""
    scn = make_scenario("tree_lookahead", physics="v1")
    m = build_route_model(scn, n_slots=2, substeps=(32, 32), turn=False)
    m0 = build_route_model(scn, n_slots=2, substeps=(32, 32), turn=False, junction="v0")
    p, junc, phys, integ, ref = _twin(scn)
    tree = p.tree
    R0, L0 = tree.radii[0], tree.lens[0]
    sp = scn.scanner.params()
    amp = float(scn.motion_plan()["phys"].pulsatility)
    rng = np.random.default_rng(7)
    err1 = err0 = 0.0
    n_sides = 0
    for case in range(6):
        pos = np.array([[[L0 - rng.uniform(3.0, 5.0) * R0, rng.uniform(-0.4, 0.4) * R0]]])
        vel = np.zeros((1, 1, 2))
        vel[0, 0, 0] = tree.vmean[0]
        state = (pos, vel, np.zeros((1, 1), np.int64), np.zeros((1, 1), np.int64), np.array([rng.uniform(0, 1)]))
        u = np.array([0.0, rng.uniform(-0.3, 0.3)])
        peak = u[None] * sp.max_gradient           # a feasible plateau: the limiter plays it unchanged
        ramp = ramp_time(peak, sp.slew_rate)
        twin = [state]
        for _ in range(4):
            out = v1.advance_cycle_v1_ref(*twin[-1], peak, ramp, p.cycle, tree, junc, p.bodies, phys, p.wtab, p.gvec,
                                          p.mdir, integ)
            twin.append(out[:5])
        route = [0, int(twin[-1][2][0, 0])]
        x = m.state(pos[0, 0], vel[0, 0], 0)
        x0 = m0.state(pos[0, 0], vel[0, 0], 0)
        par, par0 = m.param(route, 0.0, amp), m0.param(route, 0.0, amp)
        for k in range(4):
            t = twin[k][4][0]
            x = np.asarray(m.cycle(x, u, np.concatenate([[t], par[1:]]))).ravel()
            x0 = np.asarray(m0.cycle(x0, u, np.concatenate([[t], par0[1:]]))).ravel()
            target = twin[k + 1][0][0, 0]
            assert np.linalg.norm(x[:2] - target) < 0.15 * (k + 1) * R0
            err1 += float(np.linalg.norm(x[:2] - target))
            err0 += float(np.linalg.norm(x0[:2] - target))
        if np.linalg.norm(twin[-1][0][0, 0] - junc.ends[0]) > junc.zone[0]:
            assert x[m.sidx_index + 1] > 0.0
            n_sides += 1
    assert n_sides >= 3
    assert err1 < 0.2 * err0


def test_nmpc_margins_and_junction_model_follow_the_settings():
    """The NMPC's side margin is ``side_margin`` on v0 motion and ``side_margin_v1`` on v1 motion
    (capped by ``side_cap`` / ``side_cap_v1``); its model's junction is ``model_junction``."""
    from mrinav.controllers import make_controller

    c0 = make_controller("oracle", make_scenario("tree_lookahead"))
    c1 = make_controller("oracle", make_scenario("tree_lookahead", physics="v1"), model_junction="v1",
                         side_margin_v1=0.35, side_cap_v1=0.5)
    route = [0, 1, 3]
    assert c0.core._margins(route, 0.0)[0] == pytest.approx(0.15)
    assert c1.core._margins(route, 0.0)[0] == pytest.approx(0.35)
    assert c1.core._margins(route, 1e-3)[0] == pytest.approx(0.5)      # capped
    assert c0.core.model.junction == "v0" and c1.core.model.junction == "v1"
    with pytest.raises(ConfigError, match="model_junction"):
        make_controller("oracle", make_scenario("tree_lookahead"), model_junction="v2")
