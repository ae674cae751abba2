"""The dipole-cutoff part of ``mrinav bench dem`` (ran into a 0/0 after the torque fix)."""

import math

from mrinav.bench_dem import cutoff_error


def test_cutoff_error_decreases_and_torque_is_undefined_for_saturated_moments():
    rows = cutoff_error(quick=True, seed=0)
    errs = [r["force_rel_rms_error"] for r in rows]
    assert all(math.isfinite(e) and e >= 0 for e in errs)
    assert errs[0] > errs[-1]                       # a larger cutoff is more accurate
    assert all(r["torque_rel_rms_error"] is None for r in rows)


def test_stress_methods_option():
    import argparse

    import numpy as np

    from mrinav.bench_dem import STRESS_METHODS, _stress_case, add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert parser.parse_args([]).stress_methods is None
    args = parser.parse_args(["--stress-methods", "rigid_overdamped", "overdamped"])
    assert args.stress_methods == ["rigid_overdamped", "overdamped"]
    rng = np.random.default_rng(0)
    assert {_stress_case(rng, ("rigid_overdamped",))[3] for _ in range(5)} == {"rigid_overdamped"}
    assert {_stress_case(rng)[3] for _ in range(30)} <= set(STRESS_METHODS)
