"""Y and T junction builders (mrinav.nav.junctions) and rectangular micro-channel trees
(cross_section 'rectangular' of mrinav.nav.vessels): geometry, the v1 junction rules, the
series-solution flow, its conductance and its flow divider."""

import math

import numpy as np
import pytest

from mrinav import laws
from mrinav.config import ConfigError
from mrinav.nav import junctions as J
from mrinav.nav import vessels as V


def _angle(tree, seg):
    d = tree.directions[seg]
    return math.degrees(math.atan2(d[1], d[0]))


@pytest.mark.parametrize("dim", [2, 3])
def test_y_junction_angles_murray_radii_and_flow_split(dim):
    q = 0.3
    t = J.y_junction(1e-3, (math.radians(25.0), math.radians(50.0)), flow_split=q, dim=dim)
    assert t.n_segments == 3 and list(t.leaves) == [1, 2] and t.dim == dim
    assert _angle(t, 1) == pytest.approx(25.0) and _angle(t, 2) == pytest.approx(-50.0)
    r0, r1, r2 = t.radii
    assert r1**3 + r2**3 == pytest.approx(r0**3, rel=1e-12)              # Murray's law
    assert r1 == pytest.approx(r0 * q ** (1 / 3))
    f = V.solve_flow(t, inlet_flow=1e-8)
    # default lengths ∝ radius, so the conductances ∝ r³ and the network splits the flow as Murray's law says
    assert f.flows[1] / f.flows[0] == pytest.approx(q, rel=1e-12)
    assert np.max(np.abs(V.junction_imbalance(t, f))) < 1e-12 * 1e-8


def test_y_junction_murray_angles_and_given_radii():
    t = J.y_junction(1e-3, None, daughters=(0.9e-3, 0.6e-3))
    th0, th1 = V.murray_angles(1e-3, 0.9e-3, 0.6e-3)
    assert _angle(t, 1) == pytest.approx(math.degrees(th0)) and _angle(t, 2) == pytest.approx(-math.degrees(th1))
    assert list(t.radii) == [1e-3, 0.9e-3, 0.6e-3]
    eq = J.y_junction(50e-6, math.radians(45.0), daughters="equal")
    assert np.all(eq.radii == 50e-6)


@pytest.mark.parametrize("kind,angles", [("branch", (0.0, -90.0)), ("split", (90.0, -90.0))])
def test_t_junction_directions(kind, angles):
    t = J.t_junction(1e-3, kind)
    assert (_angle(t, 1), _angle(t, 2)) == pytest.approx(angles, abs=1e-12)
    f = V.solve_flow(t, inlet_flow=1e-8)
    d = V.divider_geometry(t, f)
    assert d.share[0] == pytest.approx(0.5) and abs(d.offset[0]) < 1e-12


def test_junctions_pass_the_v1_check_and_short_daughters_are_refused():
    from mrinav.nav import dynamics_v1

    for t in (J.y_junction(1e-3), J.t_junction(1e-3, "split", dim=3), J.t_junction(20e-6, "branch")):
        ta = V.tree_arrays(t, V.solve_flow(t, inlet_flow=1e-9))
        dynamics_v1.check_tree(ta, dynamics_v1.junction_arrays(ta))        # raises if invalid
    with pytest.raises(ConfigError, match=r"segment 2 .*needs >"):
        J.t_junction(1e-3, "split", daughter_lengths=(20e-3, 0.5e-3))
    J.t_junction(1e-3, "split", daughter_lengths=(20e-3, 0.5e-3), check=False)   # geometry alone is fine


@pytest.mark.parametrize("kw,match", [
    (dict(angles=(0.0, 0.0)), "both continue"), (dict(angles=math.pi), r"\[0, pi\)"),
    (dict(daughters="wide"), "daughters"), (dict(daughters=(1e-3, -1.0)), "radii"),
    (dict(flow_split=1.0), "flow_split"), (dict(dim=4), "dim"), (dict(parent_length=-1.0), "parent_length"),
])
def test_bad_junction_arguments_are_one_line_errors(kw, match):
    angles = kw.pop("angles", math.radians(30.0))
    with pytest.raises(ConfigError, match=match) as e:
        J.y_junction(1e-3, angles, **kw)
    assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match="kind"):
        J.t_junction(1e-3, "cross")


# ---------------------------------------------------------------------------------------
# Rectangular micro-channels
# ---------------------------------------------------------------------------------------


def _chip(dim=3, w=100e-6, h=40e-6):
    return J.y_junction(w / 2, math.radians(45.0), daughters=(w / 2, 0.3 * w), cross_section="rectangular",
                        depth=h, dim=dim, name="chip")


def test_rectangular_conductance_and_flow_are_the_series_law():
    t = _chip()
    eta = 1e-3
    g = t.conductance(eta)
    want = laws.poiseuille_conductance_rectangular(2 * t.radii, t.depth, t.lengths, eta)
    assert np.allclose(g, want, rtol=1e-15)
    f = V.solve_flow(t, inlet_flow=1e-10)
    assert np.allclose(f.mean_speeds * t.area(), f.flows, rtol=1e-14)
    dp = f.pressures[t.edges[:, 0]] - f.pressures[t.edges[:, 1]]
    assert np.allclose(dp * g, f.flows, rtol=1e-10)


def test_rectangular_flow_velocity_is_the_series_field_and_carries_the_flow():
    t = _chip()
    f = V.solve_flow(t, inlet_flow=1e-10)
    w, h = 2 * t.radii[0], t.depth
    x0 = 0.5 * t.lengths[0]
    ys, zs = np.linspace(-0.49 * w, 0.49 * w, 7), np.linspace(-0.49 * h, 0.49 * h, 5)
    pts = np.array([[x0, y, z] for y in ys for z in zs])
    u = V.flow_velocity(t, f, pts)
    want = laws.rectangular_duct_speed(pts[:, 1], pts[:, 2], f.mean_speeds[0], w, h)
    assert np.allclose(u[:, 0], want, rtol=1e-12) and np.all(u[:, 1:] == 0)
    # the field integrated over the cross-section is the segment's flow
    yg, zg = np.linspace(-w / 2, w / 2, 401), np.linspace(-h / 2, h / 2, 201)
    Y, Z = np.meshgrid(yg, zg)
    grid = np.stack([np.full(Y.size, x0), Y.ravel(), Z.ravel()], axis=1)
    ug = V.flow_velocity(t, f, grid)[:, 0].reshape(Y.shape)
    q = np.trapezoid(np.trapezoid(ug, yg, axis=1), zg)
    assert q == pytest.approx(f.flows[0], rel=1e-4)
    # outside the box (beyond the depth, within the width): no flow
    assert V.flow_velocity(t, f, [[x0, 0.0, 0.6 * h]])[0, 0] == 0.0
    # 2-D: the mid-depth plane
    t2 = _chip(dim=2)
    f2 = V.solve_flow(t2, inlet_flow=1e-10)
    u2 = V.flow_velocity(t2, f2, [[x0, 0.2 * w]])
    assert u2[0, 0] == pytest.approx(laws.rectangular_duct_speed(0.2 * w, 0.0, f2.mean_speeds[0], w, h), rel=1e-12)


def _gauss_flow(y0, y1, w, h, n=(240, 160)):
    """∫∫ u dy dz of the unit-mean series field over y0 ≤ y ≤ y1 and the depth (Gauss–Legendre)."""
    gy, wy = np.polynomial.legendre.leggauss(n[0])
    gz, wz = np.polynomial.legendre.leggauss(n[1])
    y = 0.5 * (y1 - y0) * gy + 0.5 * (y1 + y0)
    z = 0.5 * h * gz
    Y, Z = np.meshgrid(y, z)
    u = laws.rectangular_duct_speed(Y, Z, 1.0, w, h)
    return 0.25 * (y1 - y0) * h * float(wz @ u @ wy)


@pytest.mark.parametrize("w,h,yc", [(100e-6, 40e-6, 0.3), (50e-6, 50e-6, -0.45), (30e-6, 90e-6, 0.1)])
def test_rectangular_flow_fraction_against_quadrature(w, h, yc):
    y_c = yc * w / 2
    assert laws.rectangular_duct_flow_fraction(y_c, w, h) == pytest.approx(_gauss_flow(y_c, w / 2, w, h) / (w * h),
                                                                           rel=1e-7)


def test_rectangular_divider_limits_and_the_divider_carries_the_share():
    x = np.array([-1.0, 0.0, 1.0])
    assert np.allclose(V.divider_fraction(x, "rectangular", 2.5), [1.0, 0.5, 0.0], atol=1e-14)
    # a plane across the width: a wide shallow chip carries a plug across it; a narrow deep one
    # is a slit across it (the plane-channel divider)
    assert V.divider_fraction(0.37, "rectangular", 400.0) == pytest.approx((1 - 0.37) / 2, abs=2e-3)
    assert V.divider_fraction(0.37, "rectangular", 1 / 400.0) == pytest.approx(V.divider_fraction(0.37, "channel"),
                                                                                abs=1e-5)
    t = _chip()
    f = V.solve_flow(t, inlet_flow=1e-10)
    d = V.divider_geometry(t, f)
    share = f.flows[1] / f.flows[0]
    w, h = 2 * t.radii[0], t.depth
    yc = d.offset[0] * d.normal[0, 1]                    # normal is ±y
    lo, hi = sorted([yc, w / 2 * np.sign(d.normal[0, 1])])
    assert _gauss_flow(lo, hi, w, h) / (w * h) == pytest.approx(share, rel=1e-7)


def test_rectangular_trees_are_validated_and_refused_by_the_navigation_kernels():
    nodes = np.array([[0, 0, 0], [1e-3, 0, 0], [2e-3, 1e-3, 1e-4]])
    with pytest.raises(ConfigError, match="plane of constant z"):
        V.VesselTree(nodes, [(0, 1), (1, 2)], [5e-5, 5e-5], cross_section="rectangular", depth=4e-5)
    with pytest.raises(ConfigError, match="depth"):
        V.VesselTree(nodes[:2, :2], [(0, 1)], [5e-5], cross_section="rectangular", depth=0.0)
    from mrinav.envs.scenarios import build_scenario

    with pytest.raises(ConfigError, match="rectangular"):
        build_scenario(_chip(), 1e-3, body="bead_200nm")
