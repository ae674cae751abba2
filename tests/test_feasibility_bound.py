"""The feasibility bound for a rung's own start distribution and heat state
(mrinav.nav.body.crossing_bound, Scenario.feasibility, the benchmark's labels)."""

import numpy as np
import pytest

from mrinav.bench.controllers import scenario_summary
from mrinav.envs.scenarios import make_scenario
from mrinav.nav import scanner as sc
from mrinav.nav.body import crossing_bound


def _bound(name, **kw):
    s = make_scenario(name)
    args = dict(start_axial=s.start_axial, start_spread=s.start_spread, fluid=s.fluid)
    args.update(kw)
    return crossing_bound(s.bodies[0], s.tree, s.flow, s.scanner, s.tree.route(s.target_leaf), **args)


def test_burst_runs_at_full_command_from_a_cool_coil_and_at_the_sustained_level_at_the_limit():
    p = make_scenario("bifurcation_heat").scanner.params()
    tp = p.duty_cycle * p.repetition_time
    amp = float(sc.command_amplitude(p.max_gradient, p.slew_rate, tp))
    g_full = amp * p.max_gradient
    full = sc.pulse_impulse(g_full, sc.trapezoid_ramp(g_full, p.slew_rate, tp), tp) / tp
    cold = sc.burst_gradients(0.0, p, 50, amp)
    np.testing.assert_allclose(cold, full, rtol=1e-12)             # 50 cycles: far from the heat limit
    hot = sc.burst_gradients(sc.heat_of_load(1.0, p.rms_gradient), p, 200, amp)
    g_sus = float(sc.sustained_gradient(p.max_gradient, p.rms_gradient, p.duty_cycle))
    assert np.all(hot <= g_sus * (1 + 1e-9)) and hot[-1] > 0.9 * g_sus  # capped near the sustained level
    assert np.all(np.diff(sc.burst_gradients(sc.heat_of_load(0.9, p.rms_gradient), p, 3000, amp)) <= 1e-12)


def test_bound_is_monotone_in_heat_and_start_spread_and_zero_force_is_chance():
    hot = [_bound("bifurcation_heat", heat_loads=(x,))["reachable"] for x in (0.5, 0.9, 0.99, 1.0)]
    assert all(a >= b for a, b in zip(hot, hot[1:])) and hot[0] == 1.0 and hot[-1] < 0.9
    spread = [_bound("artery_clinical", start_spread=x)["reachable"] for x in (0.1, 0.5, 1.0)]
    assert spread[0] == 1.0 and spread[0] >= spread[1] >= spread[2]
    b = _bound("artery_clinical")
    assert b["chance"] == pytest.approx(0.5, abs=0.01)          # symmetric Y: divider on the axis
    assert b["target_offset_m"] == pytest.approx(0.0, abs=1e-9)
    # a body with (almost) no magnetic volume: the bound falls to chance
    s = make_scenario("artery_clinical")
    weak = s.bodies[0].model_copy(update={"magnetic_volume": s.bodies[0].magnetic_volume * 1e-6})
    w = crossing_bound(weak, s.tree, s.flow, s.scanner, s.tree.route(s.target_leaf), start_axial=s.start_axial,
                       start_spread=s.start_spread, fluid=s.fluid)
    assert w["reachable"] == pytest.approx(w["chance"], abs=0.01)


def test_rung_labels_agree_with_the_physics():
    labels = {n: scenario_summary(n) for n in ("phantom", "artery_clinical", "arteriole_bead", "bifurcation_heat")}
    assert labels["phantom"]["label"] == "feasible"
    assert labels["arteriole_bead"]["label"] == "infeasible"
    assert labels["artery_clinical"]["label"] == "partly feasible"
    heat = labels["bifurcation_heat"]
    # worst case at the sustained gradient says infeasible; the heat budget's burst says otherwise
    assert heat["feasibility_ratio"] < 0.5 and heat["label"] == "feasible with the heat budget"
    assert heat["success_bound"] >= 0.99 > heat["success_bound_heat_limit"]
    for s in labels.values():
        assert s["bound"]["chance"] <= s["success_bound"] <= 1.0
        assert f"{s['success_bound']:.2f}" in s["explanation"]
