"""Bolus outlet fractions: flow-weighted entry positions (mrinav.nav.bolus), the bolus runner
(mrinav.envs.bolus) and ``mrinav bench bolus``."""

import json
import math

import numpy as np
import pytest
from scipy import integrate, stats

from mrinav.config import ConfigError
from mrinav.nav import bolus as B
from mrinav.nav import junctions as J
from mrinav.nav import vessels as V
from mrinav.nav.body import single_bead


def _cdf_from_profile(tree, a):
    """The entry CDF straight from the velocity field: ∫ u over the free cross-section up to η."""
    R = float(tree.radii[tree.root])
    c = 1 - a / R
    if tree.cross_section == "channel":
        f = lambda y: 1 - y * y
    else:   # the tube profile integrated over the chord of the free disc
        f = lambda y: integrate.quad(lambda z: 1 - y * y - z * z, 0, math.sqrt(max(c * c - y * y, 0)))[0]
    tot = integrate.quad(f, -c, c, epsabs=0, epsrel=1e-10)[0]
    return lambda eta: np.array([integrate.quad(f, -c, c * e, epsabs=0, epsrel=1e-10)[0] / tot
                                 for e in np.atleast_1d(eta)])


@pytest.mark.parametrize("cs,a", [("pipe", 0.0), ("pipe", 0.2e-3), ("channel", 0.1e-3)])
def test_2d_entry_offsets_follow_the_flow_weighted_density(cs, a):
    tree = J.y_junction(1e-3, math.radians(30), cross_section=cs)
    off = B.inlet_offsets(tree, 20000, np.random.default_rng(3), a)
    assert off.shape == (20000, 1) and np.all(np.abs(off) <= 1)
    cdf = _cdf_from_profile(tree, a)
    grid = np.linspace(-1, 1, 41)
    tab = cdf(grid)
    assert stats.kstest(off[:, 0], lambda x: np.interp(x, grid, tab)).pvalue > 1e-3
    # and the tabulated inverse is exact to the interpolation error
    eta, cum = B._cdf_2d(tree, a)
    assert np.max(np.abs(np.interp(grid, eta, cum) - tab)) < 1e-6


def test_3d_entry_offsets_follow_the_pipe_profile():
    tree = J.y_junction(1e-3, math.radians(30), dim=3)
    a = 0.3e-3
    c = 1 - a / 1e-3
    off = B.inlet_offsets(tree, 40000, np.random.default_rng(4), a)
    rho2 = np.sum(off**2, axis=1)
    # CDF of ρ² (free units) ∝ ∫ (1 − c² x) dx/2
    cdf = lambda x: (x - c * c * x * x / 2) / (1 - c * c / 2)
    assert stats.kstest(rho2, cdf).pvalue > 1e-3
    ang = np.arctan2(off[:, 1], off[:, 0])
    assert stats.kstest(ang, stats.uniform(-np.pi, 2 * np.pi).cdf).pvalue > 1e-3


@pytest.mark.parametrize("dim,cs", [(2, "pipe"), (2, "channel"), (3, "pipe")])
def test_entry_positions_split_at_the_divider_as_the_flow(dim, cs):
    tree = J.y_junction(1e-3, (math.radians(20), math.radians(45)), flow_split=0.3, dim=dim, cross_section=cs)
    flow = V.solve_flow(tree, inlet_flow=1e-8)
    d = V.divider_geometry(tree, flow)
    off = B.inlet_offsets(tree, 100000, np.random.default_rng(5))
    from mrinav.envs.navigate import _lateral_basis

    basis = _lateral_basis(tree.directions[tree.root])
    lat = sum(off[:, [j]] * 1e-3 * e[None] for j, e in enumerate(basis))
    share = np.mean(lat @ d.normal[0] > d.offset[0])
    q = flow.flows[1] / flow.flows[0]
    assert share == pytest.approx(q, abs=4 * math.sqrt(q * (1 - q) / 1e5))
    # uniform entry would not: the test separates the two
    uni = np.random.default_rng(6).uniform(-1, 1, 100000)
    if dim == 2:
        assert abs(np.mean(uni * 1e-3 * (d.normal[0] @ basis[0]) > d.offset[0]) - q) > 0.02


def test_bad_inputs_are_one_line_errors():
    tree = J.y_junction(1e-3)
    with pytest.raises(ConfigError, match="body radius"):
        B.inlet_offsets(tree, 10, np.random.default_rng(0), 2e-3)
    with pytest.raises(ConfigError, match="n = 0"):
        B.inlet_offsets(tree, 0, np.random.default_rng(0))
    chip = J.y_junction(50e-6, cross_section="rectangular", depth=40e-6)
    with pytest.raises(ConfigError, match="rectangular"):
        B.inlet_offsets(chip, 10, np.random.default_rng(0))


def test_outlet_fractions_have_wilson_intervals():
    out = B.outlet_fractions(np.array([1, 1, 2, -1, 1]), [1, 2])
    assert out["per_outlet"][1]["count"] == 3 and out["per_outlet"][1]["fraction"] == 0.6
    lo, hi = out["per_outlet"][1]["ci"]
    assert lo < 0.6 < hi
    assert out["unresolved"]["count"] == 1


# ---------------------------------------------------------------------------------------
# The runner: a neutral bolus follows the flow split
# ---------------------------------------------------------------------------------------


def _neutral(physics, q=0.3):
    from mrinav.envs.scenarios import build_scenario

    tree = J.y_junction(1e-3, math.radians(30), flow_split=q, parent_length=5e-3, daughter_lengths=5e-3)
    return build_scenario(tree, 0.05, body=single_bead(20e-6), physics=physics, start_axial=0.5e-3)


def test_neutral_bolus_follows_the_flow_split_v0():
    from mrinav.envs.bolus import run_bolus

    scn = _neutral("v0")
    res = run_bolus(scn, 1000, seed=1, max_cycles=2000)
    assert res.fractions["unresolved"]["count"] == 0
    for leaf, share in res.flow_split.items():
        lo, hi = res.fractions["per_outlet"][leaf]["ci"]
        assert lo <= share <= hi, (leaf, share, lo, hi)
    again = run_bolus(scn, 1000, seed=1, max_cycles=2000)
    assert np.array_equal(again.outcome, res.outcome)                    # deterministic


def test_neutral_bolus_follows_the_flow_split_v1():
    """The v1 plane junction field (a blend of stream functions) carries the network's flow
    split: a neutral bolus splits as the flow (the earlier blend of the speeds gave 0.221
    [0.209, 0.234] into the 0.244 branch)."""
    from mrinav.envs.bolus import run_bolus

    res = run_bolus(_neutral("v1"), 2000, seed=1, max_cycles=2000)
    for leaf, share in res.flow_split.items():
        lo, hi = res.fractions["per_outlet"][leaf]["ci"]
        assert lo <= share <= hi, (leaf, share, lo, hi)


def test_a_gradient_steers_the_bolus_and_limits_are_checked():
    from mrinav.envs.bolus import command, run_bolus
    from mrinav.envs.scenarios import make_scenario

    scn = make_scenario("phantom")
    res = run_bolus(scn, 64, gradient=[0.0, 0.04], seed=0, max_cycles=400)
    # +y pulls toward child 1 (at +30°): most of the bolus goes there
    assert res.fractions["per_outlet"][1]["fraction"] > 0.9
    with pytest.raises(ConfigError, match=r"gradient\[1\] = 0.05 T/m: allowed range \[-0.04, 0.04\]"):
        command(scn, [0.0, 0.05])
    with pytest.raises(ConfigError, match="2 finite values"):
        command(scn, [0.0])


def test_bench_bolus_writes_json_and_figure(tmp_path):
    from mrinav.cli import main

    out = tmp_path / "b.json"
    rc = main(["bench", "bolus", "--json", str(out), "--scenario", "phantom", "--n", "16", "--physics", "v0",
               "--gradient", "0,20 mT/m", "--fluid", "water", "--no-progress"])
    assert rc == 0
    data = json.loads(out.read_text())
    assert set(data["outlets"]) == {"1", "2"} and data["n"] == 16 and data["fluid"]["name"] == "water"
    assert sum(v["count"] for v in data["outlets"].values()) + data["unresolved"]["count"] == 16
    assert data["gradient_T_per_m"] == [0.0, 0.02]
    assert (tmp_path / "b.png").stat().st_size > 0


@pytest.mark.parametrize("argv,msg", [
    (["--gradient", "0,1 T/m"], "allowed range"), (["--gradient", "0,x"], "--gradient"),
    (["--n", "0"], "--n 0"), (["--scenario", "nope"], "--scenario"), (["--fluid", "{bad"], "--fluid"),
    (["--tree", "missing.json"], "--mean-speed"),
])
def test_bench_bolus_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, argv, msg):
    from mrinav.cli import main

    out = tmp_path / "b.json"
    rc = main(["bench", "bolus", "--json", str(out), "--n", "4", "--no-progress", *argv])
    err = capsys.readouterr().err
    assert rc == 2 and msg in err and err.count("\n") == 1
    assert not any(tmp_path.iterdir())


def _t_bolus(physics):
    from mrinav.envs.bolus import run_bolus
    from mrinav.envs.published import magnetite_bead
    from mrinav.envs.scenarios import build_scenario
    from mrinav.fluids import fluid

    tree = J.t_junction(0.5e-3, "branch", daughters="equal", parent_length=15e-3)
    scn = build_scenario(tree, 0.01, body=magnetite_bead(50e-6), fluid=fluid("water"), physics=physics,
                         start_axial=0.5e-3)
    return run_bolus(scn, 40, seed=0, max_cycles=300)


def test_neutral_bolus_leaves_a_t_junction_v0():
    res = _t_bolus("v0")
    assert res.fractions["unresolved"]["count"] == 0


def test_neutral_bolus_leaves_a_t_junction_v1():
    """No body stays at a 90° T junction (the side branch beside the parent's end carries the
    children's flow, and a body there belongs to the side branch)."""
    res = _t_bolus("v1")
    assert res.fractions["unresolved"]["count"] == 0
