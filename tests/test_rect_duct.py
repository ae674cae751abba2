"""Laminar flow in a rectangular duct (mrinav.laws.rectangular_duct_*): the series against an
independent finite-difference solution of the Poisson problem, its flow rate, and its limits."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mrinav import laws
from mrinav.jit import jit_law


def _poisson_fd(width, depth, ny, nz):
    """∇²u = −1 with u = 0 on the walls, second-order finite differences on interior nodes."""
    hy, hz = width / (ny + 1), depth / (nz + 1)
    ty = sp.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(ny, ny)) / hy**2
    tz = sp.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(nz, nz)) / hz**2
    lap = sp.kron(sp.identity(nz), ty) + sp.kron(tz, sp.identity(ny))
    u = spla.spsolve(lap.tocsc(), -np.ones(ny * nz)).reshape(nz, ny)
    y = -width / 2 + hy * np.arange(1, ny + 1)
    z = -depth / 2 + hz * np.arange(1, nz + 1)
    # trapezoid mean over the whole section (the wall nodes are zero)
    up = np.pad(u, 1)
    mean = np.trapezoid(np.trapezoid(up, dx=hy, axis=1), dx=hz) / (width * depth)
    return y, z, u, mean


@pytest.mark.parametrize("width,depth", [(1.0, 1.0), (3.0, 1.0), (1.0, 2.5)])
def test_series_equals_finite_difference_solution(width, depth):
    y, z, u, mean = _poisson_fd(width, depth, 119, 79)
    Y, Z = np.meshgrid(y, z)
    series = laws.rectangular_duct_speed(Y, Z, 1.0, width, depth)
    # the FD profile over its own mean: second-order error ~ h² (1e-3 here)
    assert np.max(np.abs(series - u / mean)) < 3e-3


def test_flow_rate_and_no_slip():
    w, h, vbar = 200e-6, 50e-6, 2e-3
    ny, nz = 801, 401
    y = np.linspace(-w / 2, w / 2, ny)
    z = np.linspace(-h / 2, h / 2, nz)
    Y, Z = np.meshgrid(y, z)
    u = laws.rectangular_duct_speed(Y, Z, vbar, w, h)
    q = np.trapezoid(np.trapezoid(u, y, axis=1), z)
    assert q == pytest.approx(vbar * w * h, rel=1e-4)
    assert np.max(np.abs(u[0])) < 1e-9 * vbar and np.max(np.abs(u[:, 0])) < 1e-6 * vbar
    assert np.all(u >= -1e-9 * vbar)


def test_limits_square_and_slit():
    # square duct: u_max / v̄ = 2.0963, φ = 0.4217 (Bruus 2008; Shah & London 1978)
    assert laws.rectangular_duct_speed(0.0, 0.0, 1.0, 1.0, 1.0) == pytest.approx(2.0963, abs=2e-4)
    assert laws.rectangular_duct_shape_factor(1.0) == pytest.approx(0.4217, abs=1e-4)
    # wide slit: the plane Poiseuille profile 1.5 v̄ (1 − (2z/h)²) away from the side walls
    w, h = 200.0, 1.0
    z = np.linspace(-0.5, 0.5, 11)
    u = laws.rectangular_duct_speed(0.0, z, 1.0, w, h)
    phi = laws.rectangular_duct_shape_factor(w / h)
    assert np.allclose(u * phi, 1.5 * (1 - (2 * z) ** 2), atol=1e-6)
    assert phi == pytest.approx(1.0 - 0.630 * h / w, rel=1e-3)    # φ ≈ 1 − 0.630 h/w for h ≪ w


def test_conductance_is_symmetric_and_matches_the_slit():
    g1 = laws.poiseuille_conductance_rectangular(300e-6, 100e-6, 0.01, 1e-3)
    g2 = laws.poiseuille_conductance_rectangular(100e-6, 300e-6, 0.01, 1e-3)
    assert g1 == pytest.approx(g2, rel=1e-14)
    wide = laws.poiseuille_conductance_rectangular(1.0, 1e-4, 0.01, 1e-3)
    assert wide == pytest.approx(laws.poiseuille_conductance_channel(0.5e-4, 0.01, 1e-3, 1.0), rel=1e-3)


def test_compiled_law_equals_numpy_law():
    f = jit_law(laws.rectangular_duct_speed)
    for y, z in [(0.0, 0.0), (0.3e-4, -0.1e-4), (-0.9e-4, 0.2e-4)]:
        assert f(y, z, 1e-3, 2e-4, 5e-5, laws.RECT_DUCT_TERMS) == pytest.approx(
            laws.rectangular_duct_speed(y, z, 1e-3, 2e-4, 5e-5), rel=1e-13)


def test_casadi_form_equals_numpy_law():
    ca = pytest.importorskip("casadi")
    y, z = ca.SX.sym("y"), ca.SX.sym("z")
    f = ca.Function("u", [y, z], [laws.rectangular_duct_speed(y, z, 1e-3, 2e-4, 5e-5, terms=30)])
    assert float(f(0.3e-4, -0.1e-4)) == pytest.approx(
        laws.rectangular_duct_speed(0.3e-4, -0.1e-4, 1e-3, 2e-4, 5e-5, terms=30), rel=1e-13)
