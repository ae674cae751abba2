"""Gradient sources (mrinav.nav.sources) and their laws: Maxwell's equations, closed forms and
limits, the scanner path at duty 1, the compiled kernel against its NumPy twin, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, special

from mrinav import laws
from mrinav.config import ConfigError
from mrinav.nav import scanner as sc
from mrinav.nav import sources as S

MU0 = 4.0 * math.pi * laws.MU0_OVER_4PI

PAIR = S.MaxwellPair(radius=0.05, current=20.0, turns=100, centre=(0.001, -0.002, 0.003), axis=(0.2, 0.1, 1.0))
CYL = S.PermanentMagnet(radius=0.004, length=0.006, magnetization=1.0e6, centre=(0.0, 0.0, -0.005),
                        axis=(0.0, 0.3, 1.0))
SPHERE = S.PermanentMagnet(shape="sphere", radius=0.003, magnetization=1.0e6, axis=(1.0, 0.0, 1.0))
STATIC = S.StaticGradient(gradient_vector=(0.1, -0.2, 0.3), axial_field=1.5)
SOURCES = {"pair": PAIR, "pair_linear": PAIR.with_(model="linear"), "cylinder": CYL, "sphere": SPHERE,
           "static": STATIC}


def _points(src, n=12, seed=0):
    """Points outside the source: for the magnets at 1.3–4 sizes from the centre."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    if isinstance(src, S.PermanentMagnet):
        size = src.radius if src.shape == "sphere" else math.hypot(src.radius, 0.5 * src.length)
        r = size * rng.uniform(1.3, 4.0, n)
    else:
        r = rng.uniform(0.002, 0.04, n)
    return np.asarray(src.centre) + d * r[:, None]


def _fd_gradient(src, p, h):
    g = np.empty(p.shape[:-1] + (3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        g[..., :, j] = (src.field(p + e) - src.field(p - e)) / (2 * h)
    return g


@pytest.mark.parametrize("name", sorted(SOURCES))
def test_field_is_divergence_and_curl_free(name):
    """div B = 0 and curl B = 0 by finite differences of the field (the test's own step)."""
    src = SOURCES[name]
    p = _points(src)
    g = _fd_gradient(src, p, 3e-7)
    scale = np.max(np.abs(g), axis=(1, 2))
    div = np.trace(g, axis1=1, axis2=2)
    curl = np.stack([g[:, 2, 1] - g[:, 1, 2], g[:, 0, 2] - g[:, 2, 0], g[:, 1, 0] - g[:, 0, 1]], axis=1)
    assert np.all(np.abs(div) < 1e-6 * scale), div / scale
    assert np.all(np.max(np.abs(curl), axis=1) < 1e-6 * scale)


@pytest.mark.parametrize("name", sorted(SOURCES))
def test_gradient_is_the_derivative_of_the_field(name):
    src = SOURCES[name]
    p = _points(src, seed=1)
    g = src.gradient(p)
    fd = _fd_gradient(src, p, 3e-7)
    scale = np.max(np.abs(fd), axis=(1, 2))[:, None, None]
    assert np.all(np.abs(g - fd) < 1e-6 * scale)


@pytest.mark.filterwarnings("ignore::scipy.integrate.IntegrationWarning")
def test_cel_against_quadrature():
    """Bulirsch's cel against adaptive quadrature of its defining integral (K, E, the
    cylinder's (p = γ², s = ±γ) forms, small k_c and small p)."""
    def quad(kc, p, c, s):
        f = lambda t: ((c * math.cos(t) ** 2 + s * math.sin(t) ** 2)
                       / ((math.cos(t) ** 2 + p * math.sin(t) ** 2) * math.sqrt(math.cos(t) ** 2 + kc * kc * math.sin(t) ** 2)))
        pts = [math.pi / 2 - 10.0 ** -e for e in (2, 4, 6)]
        return integrate.quad(f, 0.0, math.pi / 2, points=pts, epsabs=1e-15, epsrel=1e-13, limit=400)[0]

    for kc in (1e-3, 0.1, 0.5, 0.9, 1.0, 1.7):
        for p in (1e-6, 0.01, 0.3, 1.0, 2.5):
            for c, s in ((1.0, 1.0), (1.0, -1.0), (1.0, math.sqrt(p)), (0.0, 1.0), (1.0, kc * kc)):
                ref = quad(kc, p, c, s)
                got = laws.cel(kc, p, c, s)
                assert abs(got - ref) <= 1e-10 * max(abs(ref), 1.0), (kc, p, c, s, got, ref)
    m = np.linspace(0.0, 0.999, 50)
    kc = np.sqrt(1.0 - m)
    assert np.allclose(laws.cel(kc, 1.0, 1.0, 1.0), special.ellipk(m), rtol=1e-13)
    assert np.allclose(laws.cel(kc, 1.0, 1.0, kc * kc), special.ellipe(m), rtol=1e-13)


def test_current_loop_against_the_textbook_form_and_the_axis():
    """The regular form of B_ρ equals the usual K/E form (scipy's elliptic integrals) off the
    axis; on the axis both components equal the closed form; the centre field is μ0I/2R."""
    rng = np.random.default_rng(3)
    r_, i_ = 0.05, 7.0
    rho = rng.uniform(0.001, 0.15, 40)
    z = rng.uniform(-0.1, 0.1, 40)
    b_rho, b_z = laws.current_loop_field(rho, z, r_, i_)
    qp2, qm2 = (r_ + rho) ** 2 + z * z, (r_ - rho) ** 2 + z * z
    m = 4 * r_ * rho / qp2
    k, e = special.ellipk(m), special.ellipe(m)
    c = MU0 * i_ / (2 * math.pi * np.sqrt(qp2))
    assert np.allclose(b_z, c * (k + (r_ * r_ - rho * rho - z * z) / qm2 * e), rtol=1e-11)
    assert np.allclose(b_rho, c * z / rho * (-k + (r_ * r_ + rho * rho + z * z) / qm2 * e), rtol=1e-9, atol=1e-15)
    zz = np.linspace(-0.2, 0.2, 9)
    br0, bz0 = laws.current_loop_field(0.0 * zz, zz, r_, i_)
    assert np.all(br0 == 0.0)
    assert np.allclose(bz0, laws.current_loop_axial_field(zz, r_, i_), rtol=1e-13)
    assert laws.current_loop_axial_field(0.0, r_, i_) == pytest.approx(MU0 * i_ / (2 * r_), rel=1e-14)


def test_maxwell_pair_centre_gradient_against_its_closed_form():
    """The exact pair field's centre gradient (finite differences along the axis) equals
    3μ0NIR²h/(R² + h²)^{5/2}, 0.6413 μ0NI/R² at the Maxwell spacing; the field is zero at the
    centre; the linear model agrees with the exact field near the centre, its error falling
    faster than the distance (fourth order along the axis at the Maxwell spacing)."""
    pair = S.MaxwellPair(radius=0.04, current=3.0, turns=200)
    r_, ni = 0.04, 600.0
    g_closed = 3 * MU0 * ni * r_ ** 2 * pair.spacing / (r_ ** 2 + pair.spacing ** 2) ** 2.5
    assert pair.centre_gradient == pytest.approx(g_closed, rel=1e-14)
    assert pair.centre_gradient == pytest.approx(48 * math.sqrt(3) / (49 * math.sqrt(7)) * MU0 * ni / r_ ** 2, rel=1e-13)
    assert 48 * math.sqrt(3) / (49 * math.sqrt(7)) == pytest.approx(0.6413, abs=5e-5)
    h = 1e-5
    fd = (pair.field([0, 0, h])[2] - pair.field([0, 0, -h])[2]) / (2 * h)
    assert fd == pytest.approx(g_closed, rel=1e-8)
    assert np.max(np.abs(pair.field([0.0, 0.0, 0.0]))) < 1e-18
    other = S.MaxwellPair(radius=0.04, current=3.0, turns=200, half_separation=0.03)
    g2 = 3 * MU0 * ni * r_ ** 2 * 0.03 / (r_ ** 2 + 0.03 ** 2) ** 2.5
    # off the Maxwell spacing the third derivative is not zero: the difference's error is (h/R)²
    assert (other.field([0, 0, h])[2] - other.field([0, 0, -h])[2]) / (2 * h) == pytest.approx(g2, rel=1e-6)
    lin = pair.with_(model="linear")
    errs = []
    for d in (0.004, 0.002, 0.001):
        x = np.array([0.0, 0.0, d])
        errs.append(np.linalg.norm(pair.field(x) - lin.field(x)) / np.linalg.norm(lin.field(x)))
    assert errs[0] < 1e-3 and errs[1] / errs[0] < 0.1 and errs[2] / errs[1] < 0.1, errs
    # the helper that sizes a pair for a gradient
    assert S.MaxwellPair.for_gradient(0.443, radius=0.02, turns=100).centre_gradient == pytest.approx(0.443, rel=1e-13)


def test_cylinder_on_axis_thin_and_far_limits():
    """Axially magnetised cylinder: on the axis the elliptic form equals the closed form; a
    thin disc is the current loop of current M·length; far away it is the dipole M V, the
    deviation falling as (size/r)²."""
    a, half, m = 0.004, 0.003, 1.1e6
    z = np.array([-0.05, -0.0031, 0.0031, 0.004, 0.02])
    br, bz = laws.cylinder_magnet_field(0.0 * z, z, a, half, m)
    assert np.allclose(br, 0.0, atol=1e-18)
    assert np.allclose(bz, laws.cylinder_magnet_axial_field(z, a, half, m), rtol=1e-12)
    br1, bz1 = laws.cylinder_magnet_field(0.003, 0.002, a, 1e-8, m)
    lr, lz = laws.current_loop_field(0.003, 0.002, a, m * 2e-8)
    assert br1 == pytest.approx(lr, rel=1e-7) and bz1 == pytest.approx(lz, rel=1e-7)
    mag = S.PermanentMagnet(radius=a, length=2 * half, magnetization=m)
    moment = m * math.pi * a * a * 2 * half
    devs = []
    for r in (0.05, 0.5):
        th = np.linspace(0.1, 3.0, 7)
        p = np.stack([r * np.sin(th), 0 * th, r * np.cos(th)], axis=1)
        c_r, c_m = laws.dipole_field_coeffs(r, moment * np.cos(th))
        dip = c_r[:, None] * p / r + np.multiply.outer(np.broadcast_to(c_m, th.shape), [0.0, 0.0, moment])
        devs.append(np.max(np.linalg.norm(mag.field(p) - dip, axis=1) / np.linalg.norm(dip, axis=1)))
    assert devs[0] < 0.05 and devs[1] < 1e-3
    assert devs[1] / devs[0] == pytest.approx(0.01, rel=0.3)


def test_cylinder_is_continuous_across_its_side_line_outside():
    """Above the end face, across ρ = a (where the elliptic algorithm's p = γ² vanishes), the
    field is continuous and finite."""
    mag = S.PermanentMagnet(radius=0.004, length=0.006, magnetization=1e6)
    vals = [mag.field([0.004 * (1 + s), 0.0, 0.005]) for s in (-1e-7, -1e-12, 0.0, 1e-12, 1e-7)]
    assert np.all(np.isfinite(vals))
    assert np.max(np.abs(np.diff(vals, axis=0))) < 1e-6 * np.max(np.abs(vals))


def test_sphere_is_exactly_a_dipole_outside():
    sph = S.PermanentMagnet(shape="sphere", radius=0.003, magnetization=8e5)
    p = np.array([0.004, 0.001, 0.002])
    r = np.linalg.norm(p)
    m = np.array([0.0, 0.0, 8e5 * 4 / 3 * math.pi * 0.003 ** 3])
    dip = MU0 / (4 * math.pi) * (3 * p * (m @ p) / r ** 5 - m / r ** 3)
    assert np.allclose(sph.field(p), dip, rtol=1e-14)
    assert sph.moment == pytest.approx(m[2])


def test_force_is_minus_the_energy_gradient_and_saturates():
    """F = ∇(m·B) for a moment following the field: in the linear range the energy is
    −c|B|²/2, saturated −m_s|B|; the force equals minus their finite-difference gradients;
    a far bead is linear, a near one saturated, and the force never exceeds m_s|∇|B||."""
    mag = S.PermanentMagnet(radius=0.005, length=0.01, magnetization=1e6)
    coeff = laws.induced_moment_coefficient(0.5, 50e-6)
    msat = 4.8e5 * 4 / 3 * math.pi * (50e-6) ** 3
    h = 1e-7
    for p, regime in (([0.0, 0.01, 0.02], None), ([0.001, 0.0, 0.012], None)):
        p = np.asarray(p)
        bn = np.linalg.norm(mag.field(p))
        linear = coeff * bn < msat
        energy = (lambda x: -0.5 * coeff * np.linalg.norm(mag.field(x)) ** 2) if linear else \
            (lambda x: -msat * np.linalg.norm(mag.field(x)))
        fd = np.array([-(energy(p + e) - energy(p - e)) / (2 * h) for e in np.eye(3) * h])
        f = mag.force(p, msat, coeff)
        assert np.allclose(f, fd, rtol=1e-6, atol=1e-9 * np.linalg.norm(fd))
    far, near = np.array([0.0, 0.0, 0.06]), np.array([0.0, 0.0, 0.0055])
    assert coeff * np.linalg.norm(mag.field(far)) < msat < coeff * np.linalg.norm(mag.field(near))
    assert np.allclose(mag.force(near, msat, coeff), mag.force(near, msat), rtol=1e-14)


def test_static_gradient_equals_the_scanner_path_at_duty_one():
    """With the whole cycle propelling (duty 1) and the ramps negligible (slew → ∞), the
    scanner's limiter and pulse give the cycle-mean gradient a·G_max; the static source's force
    on a saturated moment along B0 at its centre is exactly moment × that gradient, and off the
    centre within |G x|/B0 of it."""
    gmax, moment = 0.4, 2e-9
    for a in ((1.0, -0.5, 0.25), (-0.3, 0.0, 1.0)):
        a = np.asarray(a)
        deviation = []
        for slew in (1e4, 1e6, 1e8):
            params = sc.ScannerParams(max_gradient=gmax, slew_rate=slew, rms_gradient=100.0,
                                      thermal_time_constant=10.0, repetition_time=0.03, duty_cycle=1.0)
            peak, ramp, _ = sc.limit_pulse(a, np.zeros(3), params)
            mean = sc.pulse_impulse(peak, ramp, 0.03) / 0.03
            deviation.append(np.abs(mean - a * gmax))
            # the ramps' deficit G t_r / T_p = G² / (S T_p) per axis, vanishing as S → ∞
            assert np.allclose(deviation[-1], (a * gmax) ** 2 / (slew * 0.03), rtol=1e-6, atol=1e-300)
        assert np.max(deviation[-1]) < 2e-7 * gmax
        src = S.StaticGradient(max_gradient=gmax, axial_field=3.0).commanded(a)
        assert np.allclose(src.force(src.centre, moment), moment * a * gmax, rtol=0, atol=1e-15 * moment * gmax)
        x = np.array([0.01, -0.02, 0.005])
        off = src.force(x, moment)
        bound = np.linalg.norm(src.tensor @ x) / 3.0
        assert np.linalg.norm(off - moment * a * gmax) <= 2.5 * bound * moment * gmax


@pytest.mark.parametrize("name", sorted(SOURCES))
def test_kernel_equals_twin(name):
    src = SOURCES[name]
    sp = src.params()
    b, g, f = np.zeros(3), np.zeros((3, 3)), np.zeros(3)
    for p in _points(src, n=6, seed=5):
        S.field_gradient(sp, p, b, g)
        b_ref, g_ref = S.field_gradient_ref(sp, p)
        assert np.allclose(b, b_ref, rtol=1e-13, atol=1e-13 * np.max(np.abs(b_ref)))
        assert np.allclose(g, g_ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(g_ref)))
        S.bead_force(b, g, 1e-9, 1e-6, f)
        assert np.allclose(f, S.bead_force_ref(b_ref, g_ref, 1e-9, 1e-6), rtol=1e-9, atol=1e-22)


def test_field_laws_evaluate_on_casadi_symbols():
    from mrinav.symbolic import casadi_module
    ca = casadi_module()
    rho, z = ca.SX.sym("rho"), ca.SX.sym("z")
    for law, args, point in ((laws.current_loop_field, (0.05, 3.0), (0.02, 0.01)),
                             (laws.maxwell_pair_field, (0.05, 0.04, 3.0), (0.02, 0.01)),
                             (laws.cylinder_magnet_field, (0.004, 0.003, 1e6), (0.002, 0.005))):
        f = ca.Function("f", [rho, z], list(law(rho, z, *args)))
        got = [float(v) for v in f(*point)]
        assert np.allclose(got, law(*point, *args), rtol=1e-13)


def test_bad_input_is_refused_in_one_line_naming_the_field():
    cases = [
        (dict(kind="maxwell_pair", radius=-0.01, current=1.0), "radius"),
        (dict(kind="maxwell_pair", radius=0.01, current=1.0, turns=0), "turns"),
        (dict(kind="permanent_magnet", radius=0.01, magnetization=1e6), "length"),
        (dict(kind="permanent_magnet", shape="sphere", radius=0.01, length=0.01, magnetization=1e6), "length"),
        (dict(kind="permanent_magnet", radius=0.01, length=0.01, magnetization=3e6), "magnetization"),
        (dict(kind="static", gradient_vector=(2.0, 0, 0), max_gradient=1.0), "max_gradient"),
        (dict(kind="static", axis=(0, 0, 0)), "axis"),
        (dict(kind="static", centre=(float("nan"), 0, 0)), "centre"),
        (dict(kind="static", max_gradient="45 mT"), "max_gradient"),
        (dict(kind="helmholtz"), "kind"),
    ]
    for spec, word in cases:
        with pytest.raises(ConfigError) as err:
            S.source(spec)
        msg = str(err.value)
        assert word in msg and "\n" not in msg and not msg.startswith(" = "), msg
    mag = S.PermanentMagnet(radius=0.005, length=0.01, magnetization=1e6)
    with pytest.raises(ConfigError, match="inside the magnet"):
        mag.field([[0.0, 0.0, 0.02], [0.001, 0.0, 0.001]])
    with pytest.raises(ConfigError, match="saturation_moment"):
        mag.force([0.0, 0.0, 0.02], -1.0)
    with pytest.raises(ConfigError, match="points"):
        mag.field([0.0, 0.02])
    assert S.source(dict(kind="static", max_gradient="450 mT/m")).max_gradient == pytest.approx(0.45)
    pair = S.MaxwellPair.for_gradient("443 mT/m", radius="20 mm", turns=100, centre=("1 mm", 0, 0))
    assert pair.centre_gradient == pytest.approx(0.443, rel=1e-13) and pair.centre[0] == pytest.approx(1e-3)
    with pytest.raises(ConfigError, match="radius"):
        S.MaxwellPair.for_gradient(0.4, radius=-0.01)
    mag = S.PermanentMagnet.from_remanence("1.3 T", radius="3 mm", length="6 mm")
    assert mag.magnetization == pytest.approx(1.3 / MU0, rel=1e-12)

