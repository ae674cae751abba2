"""The v1 flow through a plane junction: a blend of stream functions
(:func:`mrinav.laws.junction_stream_2d`), divergence-free, continuous, Poiseuille away from
the junction, and carrying each child's network flow."""

import math

import numpy as np
import pytest

from mrinav import laws
from mrinav.nav import dynamics_v1 as v1
from mrinav.nav import junctions as J
from mrinav.nav import vessels as V


def _trees():
    return {
        "y30_murray_pipe": J.y_junction(1e-3, math.radians(30), flow_split=0.3, parent_length=5e-3,
                                        daughter_lengths=5e-3),
        "y60_murray_pipe": J.y_junction(1e-3, math.radians(60)),
        "y_asym_channel": J.y_junction(0.5e-3, (math.radians(20), math.radians(70)), flow_split=0.35,
                                       cross_section="channel", depth=0.2e-3),
        "t_branch_pipe": J.t_junction(0.5e-3, "branch", daughters="equal", parent_length=15e-3),
        "t_split_channel": J.t_junction(0.5e-3, "split", daughters="equal", cross_section="channel", depth=0.2e-3),
        "t_split_unequal_channel": J.t_junction(0.5e-3, "split", daughters=(0.4e-3, 0.5e-3),
                                                cross_section="channel", depth=0.2e-3),
    }


#: Largest stream-function mismatch allowed on the walls, in units of the flow (measured:
#: Y at 30° with Murray radii 1.1e-4, at 60° 7e-8, the T split of unequal widths 3.3e-3;
#: T junctions of one width: round-off).
WALL_LEAK = {"y30_murray_pipe": 1e-3, "y60_murray_pipe": 1e-3, "y_asym_channel": 1e-2, "t_split_unequal_channel": 1e-2}


def _setup(name):
    tree = _trees()[name]
    ta = V.tree_arrays(tree, V.solve_flow(tree, inlet_flow=1e-9))
    jn = v1.junction_arrays(ta)
    return ta, jn, tree.cross_section == "pipe"


class _Phys:
    def __init__(self, pipe):
        self.pipe = pipe


def _model(ta, jn, pipe):
    return v1._Ref(ta, jn, None, _Phys(pipe), None, None, None, None)


def _inside(model, x, margin):
    """Whether ``x`` is inside the lumen (the union), ``margin`` [m] from its walls."""
    return min(model.wall(x, lab, 0.0)[0] for lab in range(3)) < -margin


def _hu(ta, jn, pipe, pts):
    """``h u`` of the root's end junction [m²/s] at points [P, 2] (the law called directly)."""
    Jn = jn.ends[0]
    _, gx, gy, h, *_ = laws.junction_stream_2d(pts[:, 0] - Jn[0], pts[:, 1] - Jn[1],
                                               *v1.junction_stream_args(ta, jn, 0, pipe))
    return np.stack([gy, -gx], axis=1), h


def _points_near_junction(ta, jn, pipe, n, rng, margin=0.02):
    model = _model(ta, jn, pipe)
    R = ta.radii[0]
    out = []
    while len(out) < n:
        x = jn.ends[0] + rng.uniform([-2.0 * R, -3.5 * R], [3.5 * R, 3.5 * R])
        if _inside(model, x, margin * R):
            out.append(x)
    return np.array(out), model


@pytest.mark.parametrize("name", list(_trees()))
def test_junction_field_is_divergence_free(name):
    """``∇·(h u) = 0`` by central differences at 200 random points of the lumen around the
    junction (``h`` = 1 in a channel, the chord's effective depth on a pipe's mid-plane). The
    difference quotient of a C¹ field with C² pieces has an O(δ) error at the pieces' edges;
    with δ = 1e-7 R it stays below 1e-3 of the flow's own gradients, against O(1) for the
    earlier blend of the speeds (checked on the same points)."""
    ta, jn, pipe = _setup(name)
    rng = np.random.default_rng(5)
    pts, model = _points_near_junction(ta, jn, pipe, 200, rng)
    R = ta.radii[0]
    q = jn.flux[0, 0 if pipe else 1]
    d = 1e-7 * R
    ex, ey = np.array([d, 0.0]), np.array([0.0, d])
    dxx = (_hu(ta, jn, pipe, pts + ex)[0][:, 0] - _hu(ta, jn, pipe, pts - ex)[0][:, 0]) / (2 * d)
    dyy = (_hu(ta, jn, pipe, pts + ey)[0][:, 1] - _hu(ta, jn, pipe, pts - ey)[0][:, 1]) / (2 * d)
    scale = q / R**2
    assert np.max(np.abs(dxx + dyy)) < 1e-3 * scale, np.max(np.abs(dxx + dyy)) / scale
    assert np.max(np.abs(dxx)) > 0.1 * scale             # the flow does turn: the check can fail
    # the kernel's twin gives the same field through its labels
    for x in pts[:50]:
        u, _ = model.field(x, model.relabel(x, 0))
        hu, h = _hu(ta, jn, pipe, x[None])
        np.testing.assert_allclose(u * h[0], hu[0], rtol=1e-12, atol=1e-12 * q / R)


@pytest.mark.parametrize("name", list(_trees()))
def test_each_child_carries_its_network_flow(name):
    """The flow through a child's cross-section beyond the divider apex, ∫ h u·d over the
    cross-section, is the child's network flow (1e-9); the walls are streamlines: the stream
    function on the outer walls is the parent's wall values and on the divider the right
    child's flow (T junctions of one width exactly; elsewhere, where a child's lumen and the
    junction's ball do not meet flush, within a few 1e-3 of the flow: ``WALL_LEAK``)."""
    ta, jn, pipe = _setup(name)
    col = 0 if pipe else 1
    Jn = jn.ends[0]
    xg, wg = np.polynomial.legendre.leggauss(200)
    for c in ta.children[0]:
        m = np.array([-ta.dirs[c, 1], ta.dirs[c, 0]])
        for s in (jn.zone[0], 0.5 * (jn.zone[0] + jn.plain[c]), jn.plain[c] + 1e-3 * ta.radii[c]):
            pts = Jn + s * ta.dirs[c] + (xg * ta.radii[c])[:, None] * m[None, :]
            hu, _ = _hu(ta, jn, pipe, pts)
            flow = np.sum(wg * (hu @ ta.dirs[c])) * ta.radii[c]
            assert flow == pytest.approx(jn.flux[c, col], rel=1e-9), (c, s)
    assert jn.flux[1, col] + jn.flux[2, col] == pytest.approx(jn.flux[0, col], rel=1e-12)
    # the stream function on the walls
    model = _model(ta, jn, pipe)
    rng = np.random.default_rng(1)
    R, q = ta.radii[0], jn.flux[0, col]
    values = np.array([jn.base[0, col], jn.base[0, col] + q, jn.base[jn.left[0], col]])
    worst = 0.0
    for _ in range(300):
        th = rng.uniform(0, 2 * math.pi)
        d = np.array([math.cos(th), math.sin(th)])
        lo, hi = 0.0, 4.0 * R
        if _inside(model, Jn + hi * d, 0.0):
            continue
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if _inside(model, Jn + mid * d, 0.0) else (lo, mid)
        x = Jn + lo * d
        psi = laws.junction_stream_2d(x[0] - Jn[0], x[1] - Jn[1], *v1.junction_stream_args(ta, jn, 0, pipe))[0]
        worst = max(worst, float(np.min(np.abs(psi - values))) / q)
    assert worst < WALL_LEAK.get(name, 1e-12), worst


@pytest.mark.parametrize("name", ["y30_murray_pipe", "t_branch_pipe", "t_split_channel"])
def test_junction_field_is_continuous_and_poiseuille_away(name):
    """Across the edges of the junction region (the parent's blend start, each child's
    ``plain`` coordinate) the field is continuous and equals each segment's Poiseuille
    profile; near the junction it is the same whichever segment the body is labelled in."""
    ta, jn, pipe = _setup(name)
    model = _model(ta, jn, pipe)
    R = ta.radii
    prof = (lambda xi: 2.0 * (1 - xi * xi)) if pipe else (lambda xi: 1.5 * (1 - xi * xi))
    eps = 1e-9
    for seg, s_edge in [(0, ta.lens[0] - jn.blend[0])] + [(int(c), jn.plain[c]) for c in ta.children[0]]:
        m = np.array([-ta.dirs[seg, 1], ta.dirs[seg, 0]])
        for eta in np.linspace(-0.97, 0.97, 15):
            base = ta.starts[seg] + eta * R[seg] * m
            lo = model.field(base + (s_edge - eps * R[seg]) * ta.dirs[seg], seg)[0]
            hi = model.field(base + (s_edge + eps * R[seg]) * ta.dirs[seg], seg)[0]
            np.testing.assert_allclose(lo, hi, rtol=0, atol=1e-7 * ta.vmean[seg])
            far = base + (s_edge - 0.5 * R[seg] if seg == 0 else s_edge + 0.5 * R[seg]) * ta.dirs[seg]
            u = model.field(far, seg)[0]
            np.testing.assert_allclose(u, prof(eta) * ta.vmean[seg] * ta.dirs[seg], rtol=1e-12,
                                       atol=1e-12 * ta.vmean[seg])
    rng = np.random.default_rng(4)
    pts, _ = _points_near_junction(ta, jn, pipe, 300, rng)
    for x in pts:
        labs = [0] if model.proj(x, 0)[0] > ta.lens[0] - jn.blend[0] else []
        labs += [int(c) for c in ta.children[0] if model.proj(x, int(c))[0] < jn.plain[c]]
        if len(labs) < 2:
            continue
        ref, wref = model.field(x, labs[0])
        for lab in labs[1:]:
            u, wts = model.field(x, lab)
            np.testing.assert_allclose(u, ref, rtol=1e-13, atol=1e-15)
            assert [j for j, _ in wts] == [j for j, _ in wref]


def test_flux_fraction_laws():
    """The flux shares are the divider's complement and their slopes the profiles."""
    eta = np.linspace(-1.2, 1.2, 241)
    np.testing.assert_allclose(laws.flux_fraction_pipe(eta), 1.0 - V.divider_fraction(eta, "pipe"), atol=1e-14)
    np.testing.assert_allclose(laws.flux_fraction_channel(eta), 1.0 - V.divider_fraction(eta, "channel"), atol=1e-14)
    d = 1e-6
    eta = eta[np.abs(np.abs(eta) - 1.0) > 1e-3]        # off the channel profile's kink at the walls
    for f, fs in ((laws.flux_fraction_pipe, laws.flux_fraction_pipe_slope),
                  (laws.flux_fraction_channel, laws.flux_fraction_channel_slope),
                  (laws.smoothstep5, laws.smoothstep5_slope)):
        np.testing.assert_allclose((f(eta + d) - f(eta - d)) / (2 * d), fs(eta), atol=1e-7)
    # h u of one segment is its Poiseuille profile
    for pipe, cs in ((1.0, "pipe"), (0.0, "channel")):
        R, vbar = 2e-3, 0.03
        q = vbar * (math.pi * R * R if pipe else 2 * R)
        y = np.linspace(-0.99, 0.99, 11) * R
        _, gx, gy, h = laws.segment_stream_2d(0.3 * R, y, 1.0, 0.0, R, q, 0.0, pipe)
        u = gy / h
        want = (laws.poiseuille_pipe_speed(y, 0.0, vbar, 2 * R) if pipe
                else laws.poiseuille_channel_speed(y, vbar, 2 * R))
        np.testing.assert_allclose(u, want, rtol=1e-12)
        np.testing.assert_allclose(gx, 0.0, atol=1e-20)


def test_the_law_is_backend_generic():
    """The junction law takes casadi symbols (the controllers' prediction model) and gives the
    NumPy value at a point."""
    ca = pytest.importorskip("casadi")
    ta, jn, pipe = _setup("y30_murray_pipe")
    args = v1.junction_stream_args(ta, jn, 0, pipe)
    x = ca.SX.sym("x", 2)
    out = laws.junction_stream_2d(x[0], x[1], *args)
    fn = ca.Function("psi", [x], [ca.vertcat(*out[:4])])
    pt = np.array([0.3e-3, -0.2e-3])
    want = np.array(laws.junction_stream_2d(pt[0], pt[1], *args)[:4])
    np.testing.assert_allclose(np.array(fn(pt)).ravel(), want, rtol=1e-12)
    # the casadi gradient of ψ is the law's own ∇ψ
    grad = ca.Function("g", [x], [ca.gradient(out[0], x)])
    np.testing.assert_allclose(np.array(grad(pt)).ravel(), want[1:3], rtol=1e-9)


def test_the_law_has_finite_derivatives_on_symbols_outside_a_lumen():
    """A prediction model differentiates the junction velocity ``(∂ψ/∂y, −∂ψ/∂x)/h``: on casadi
    symbols its derivatives are finite at points outside one segment's lumen (where the
    clamped chord ``√(1 − η²)`` and ``arcsin η`` have no derivative), and the pipe's flux
    share, its slope and the mid-plane depth are ``√(max(1 − η², 0))``'s formulas to the bit."""
    ca = pytest.importorskip("casadi")
    from mrinav.symbolic import casadi_module

    ca = casadi_module()
    ta, jn, pipe = _setup("y30_murray_pipe")
    assert pipe
    args = v1.junction_stream_args(ta, jn, 0, pipe)
    x = ca.SX.sym("x", 2)
    _, gx, gy, h, *_ = laws.junction_stream_2d(x[0], x[1], *args)
    u = ca.vertcat(gy / h, -gx / h)
    jac = ca.Function("j", [x], [ca.jacobian(u, x), h])
    model = _model(ta, jn, pipe)
    rng = np.random.default_rng(3)
    R = ta.radii[0]
    n_out = 0
    for _ in range(400):
        pt = jn.ends[0] + rng.uniform([-2.0 * R, -3.0 * R], [3.0 * R, 3.0 * R])
        if not _inside(model, pt, 0.05 * R):
            continue
        J, hv = (np.asarray(v, dtype=float) for v in jac(pt - jn.ends[0]))
        assert hv.item() > 0.0 and np.all(np.isfinite(J))
        # outside the parent's lumen or a child's: a clamped chord enters
        n_out += any(model.proj(pt, j)[1] >= ta.radii[j] ** 2 for j in range(3))
    assert n_out >= 20
    eta = np.concatenate([np.linspace(-1.5, 1.5, 3001), [-1.0, 1.0, np.nextafter(1.0, 0.0)]])
    e = np.clip(eta, -1.0, 1.0)
    w = np.sqrt(np.maximum(1.0 - e * e, 0.0))
    want = (3.0 * math.pi / 16.0 + e * w * w * w / 4.0 + 0.375 * (e * w + np.arcsin(e))) / (3.0 * math.pi / 8.0)
    assert np.array_equal(laws.flux_fraction_pipe(eta), want)
    assert np.array_equal(laws.flux_fraction_pipe_slope(eta), w * w * w / (3.0 * math.pi / 8.0))
    assert np.array_equal(laws.midplane_depth_pipe(eta, 2e-3), (4.0 / 3.0) * 2e-3 * w)
