"""Published experiments (mrinav.envs.published): the set-ups carry the papers' numbers, the
held gradient's time average, and the model's responses the documented comparisons rest on."""

import math

import numpy as np
import pytest

from mrinav.envs import published as P
from mrinav.nav.scanner import pulse_integral_ref, scanner


@pytest.mark.parametrize("g,tr", [(0.015, 2e-4), (0.2, 0.02), (0.443, 2e-4)])
def test_held_gradient_scanner_has_the_time_averaged_gradient(g, tr):
    sc = scanner(P.held_gradient_scanner(g, 1.5, "held", "test", repetition_time=tr))
    tp = sc.duty_cycle * sc.repetition_time
    ramp = sc.max_gradient / sc.slew_rate
    mean = float(pulse_integral_ref(sc.max_gradient, ramp, tp, tp)) / sc.repetition_time
    assert mean == pytest.approx(g, rel=1e-12)
    assert sc.rms_gradient >= sc.max_gradient          # no coil-heating derating


def test_mathieu_martel_setup_has_the_papers_numbers():
    scn = P.mathieu_martel_2007(physics="v0")
    assert scn.tree.radii[0] == 50e-6 and np.all(scn.tree.radii == 50e-6)
    assert scn.flow.mean_speeds[scn.tree.root] == pytest.approx(0.525, rel=1e-12)
    b = scn.bodies[0]
    assert 2 * b.hydrodynamic_radius == pytest.approx(10.9e-6) and b.magnetic_volume == b.solid_volume
    assert scn.fluid.name == "water" and scn.scanner.b0 == 1.5


def test_mathieu_martel_gradient_steers_toward_the_target():
    from mrinav.envs.bolus import run_bolus

    scn = P.mathieu_martel_2007(upstream_length=20e-3, physics="v0")
    on = run_bolus(scn, 48, gradient=[0.0, scn.scanner.max_gradient], seed=2).fractions["per_outlet"][1]
    off = run_bolus(scn, 48, gradient=None, seed=2).fractions["per_outlet"][1]
    assert on["count"] > off["count"] + 10          # the same entry positions (paired)


def test_folio_ferreira_speed_is_linear_in_the_mean_force_in_stokes_flow():
    fl = {"name": "glycerol_water", "mass_fraction": 0.85}
    a = P.folio_ferreira_2017(fluid=fl, duty=0.4)
    b = P.folio_ferreira_2017(fluid=fl, duty=0.8)
    assert a["stokes_valid"] and b["stokes_valid"] and a["mode"] == b["mode"] == "rolling"
    assert b["speed_m_s"] / a["speed_m_s"] == pytest.approx(2.0, rel=1e-3)


def test_every_published_entry_names_its_source_outcome_and_unknown_ranges():
    for key, p in P.PUBLISHED.items():
        assert p.source and p.reported and p.setup and callable(p.builder)
        assert p.unknowns and all(len(v) == 4 for v in p.unknowns.values())
    grid = P.sweep_grid(P.PUBLISHED["folio_ferreira_2017"].unknowns, n=2)
    assert len(grid) == 8 and {"friction", "duty", "saturation_magnetization"} == set(grid[0])
