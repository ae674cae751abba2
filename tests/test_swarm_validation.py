"""The swarm model against the simulator (fast versions of experiments/swarm_validation.py):
two rigid agglomerates meeting head to tail merge at the same time and distance within
10 %; a chain in shear breaks above the measured threshold and not below it, in the DEM and
in the navigation model."""

import importlib.util
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parent.parent / "experiments" / "swarm_validation.py"


@pytest.fixture(scope="module")
def sv():
    spec = importlib.util.spec_from_file_location("swarm_validation", _PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_merge_time_and_distance_within_10_percent(sv):
    dm = sv.dem_merge(d0_over_a=6.0)
    nm = sv.nav_merge(dm["unit"]["hydrodynamic_radius_m"], dm["unit"]["moment_A_m2"], dm["d0_m"],
                      dm["merge_time_s"], windows=400)
    assert nm["merge_time_s"] is not None
    assert abs(nm["merge_time_s"] / dm["merge_time_s"] - 1.0) <= 0.10
    assert abs(nm["merge_distance_m"] / dm["merge_distance_m"] - 1.0) <= 0.10


def test_chain_in_shear_breaks_above_not_below(sv):
    from mrinav import aggregation as ag
    from mrinav import laws
    from mrinav.nav.body import BODIES
    from mrinav.nav.swarm import SwarmOptions, break_criterion, swarm_params
    import numpy as np

    sw = swarm_params(SwarmOptions(), BODIES["agglomerate_100um"], 8, np.array([1e-3]), 3.5e-3)
    t_mag = laws.magnetic_time(sw.viscosity, sw.unit_radius, sw.unit_moment)
    n = 4
    for factor in (0.9, 1.1):
        mn = factor * float(laws.chain_breakup_mason_shear(n))
        dem = ag.breakup_run({"n": n, "flow": "shear", "mason": mn}, seed=0)["broken"]
        vbar = (mn / t_mag) / float(laws.poiseuille_pipe_shear_rate(0.5, 1.0, 2e-3))
        nav, _ = break_criterion(n, 0.5e-3, 0.5e-3, 1e-3, vbar, 1.0, sw, sw.k_radius[n], False, 0.03)
        assert bool(dem) == bool(nav) == (factor > 1.0)
