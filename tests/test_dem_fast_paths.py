"""Specialised kernels of the throughput case (equal saturated moments in a uniform field).

Each fast path must give the NumPy reference's forces (and the general kernels' to
round-off), run only where it applies, and give identical results from its serial and
parallel builds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrinav.bench import dem as bench_dem
from mrinav.constants import MAGNETITE
from mrinav.dem import Particles, Physics, compute_forces
from mrinav.dem import kernels as K
from mrinav.dem.model import ContactHistory
from mrinav.dem.kernels_pairs import uniform_work
from mrinav.dem.neighbors import NeighborList

from dem_states import moving_state

A = 100e-9
TERMS = {"field", "dipole", "contact_normal", "contact_tangential", "drag"}


def _scene(n=120, dim=3, seed=2):
    """Equal spheres, some touching, with velocities, spins and contact history."""
    rng = np.random.default_rng(seed)
    p = Particles.from_material(np.full(n, A), MAGNETITE)
    s = bench_dem.lattice_scene(n, dim, 0.15, A, seed)
    pos = s.positions.copy()
    # pull every third sphere onto its lattice neighbour: overlapping pairs
    for i in range(0, n - 1, 3):
        d = pos[i + 1] - pos[i]
        pos[i + 1] = pos[i] + d / np.linalg.norm(d) * 1.97 * A
    s = moving_state(pos, rng, dim, 1e-3, 1e3)
    return p, s


def _physics(dim, cutoff, **kw):
    base = dict(dim=dim, B0=(2.0, 1.0, 0.5 if dim == 3 else 0.0), magnetization="saturated",
                dipole_cutoff=cutoff, contact_stiffness_scale=1e-3, terms=TERMS, friction=0.4)
    base.update(kw)
    return Physics(**base)


class _Spy:
    def __init__(self, fn):
        self.fn = fn
        self.calls = 0

    def use_parallel(self, items):
        return self.fn.use_parallel(items)

    def __call__(self, *args):
        self.calls += 1
        return self.fn(*args)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("cutoff", [12 * A, math.inf])
def test_equal_moment_path_matches_reference_and_general_kernels(dim, cutoff, monkeypatch):
    p, s = _scene(dim=dim)
    ph = _physics(dim, cutoff)
    ref0 = compute_forces(s, p, ph, backend="numpy")
    assert ref0.contacts.pairs.shape[0] > 5, "scene must have contacts"
    s.contacts = ContactHistory(ref0.contacts.pairs,
                                np.random.default_rng(3).normal(size=ref0.contacts.zeta.shape) * 1e-11)
    ref = compute_forces(s, p, ph, backend="numpy")
    name = "pair_kernel_uniform" if math.isinf(cutoff) else "pair_kernel_blocked"
    spy = _Spy(getattr(K, name))
    monkeypatch.setattr(K, name, spy)
    fast = compute_forces(s, p, ph, backend="numba", neighbors=NeighborList())
    assert spy.calls == 1                                  # the fast path ran
    monkeypatch.setattr(K, "FAST_PATHS", False)
    general = compute_forces(s, p, ph, backend="numba", neighbors=NeighborList())
    assert spy.calls == 1                                  # and not with FAST_PATHS off
    fs = np.abs(ref.force).max()
    ts = np.abs(ref.torque).max()
    assert ts > 0                                          # tangential contact torques
    for r in (fast, general):
        np.testing.assert_allclose(r.force, ref.force, rtol=0, atol=1e-10 * fs)
        np.testing.assert_allclose(r.torque, ref.torque, rtol=0, atol=1e-10 * ts)
        np.testing.assert_array_equal(r.contacts.pairs, ref.contacts.pairs)
        np.testing.assert_allclose(r.contacts.zeta, ref.contacts.zeta, rtol=0, atol=1e-22)
    np.testing.assert_allclose(fast.force, general.force, rtol=0, atol=1e-13 * fs)


def test_fast_paths_apply_only_where_valid(monkeypatch):
    p, s = _scene()
    spy = _Spy(K.pair_kernel_blocked)
    monkeypatch.setattr(K, "pair_kernel_blocked", spy)
    # unequal radii -> unequal moments; vdW on; mutual induction: the general kernel
    p2 = Particles.from_material(np.linspace(0.9, 1.1, s.n) * A, MAGNETITE)
    for pp, ph in ((p2, _physics(3, 12 * A)),
                   (p, _physics(3, 12 * A, terms=TERMS | {"vdw"}, vdw_cutoff=A)),
                   (p, _physics(3, 12 * A, magnetization="mutual"))):
        ref = compute_forces(s, pp, ph, backend="numpy")
        r = compute_forces(s, pp, ph, backend="numba")
        scale = np.abs(ref.force).max()
        np.testing.assert_allclose(r.force, ref.force, rtol=0, atol=1e-9 * scale)
    assert spy.calls == 0
    # a gradient: moments still equal in magnitude but not in direction, and the field force
    # (m·∇)B is not zero, so the field term must run
    grad = np.diag([0.4, -0.2, -0.2])
    ph = _physics(3, 12 * A, gradient=grad)
    ref = compute_forces(s, p, ph, backend="numpy", per_term=True)
    r = compute_forces(s, p, ph, backend="numba")
    f_field = np.abs(ref.per_term["field"][0]).max()
    assert f_field > 0
    np.testing.assert_allclose(r.force, ref.force, rtol=0, atol=1e-9 * np.abs(ref.force).max())


@pytest.mark.parametrize("kernel", ["pair_kernel_uniform", "pair_kernel_blocked"])
def test_equal_moment_kernels_serial_and_parallel_builds_agree_bitwise(kernel):
    import numba

    n = 3000
    s = bench_dem.lattice_scene(n, 3, 0.05, A, seed=1)
    nl = NeighborList()
    nl.update(s.positions, 12 * A)
    bounds = nl.bounds(n, max(2, numba.get_num_threads()))
    m = np.array([2e-15, 1e-15, -5e-16])
    kern = getattr(K, kernel)
    third = nl.rows() if kernel == "pair_kernel_blocked" else False
    out = []
    for build in (kern.serial, kern.parallel):
        fb = np.empty((bounds.size - 1, n, 3))
        eb = np.zeros((bounds.size - 1, 2))
        nc = np.zeros(n, dtype=np.int64)
        extra = (uniform_work(bounds.size - 1),) if kernel == "pair_kernel_uniform" else ()
        build(s.positions, m, np.full(n, A), nl.start, nl.index, third, bounds, (12 * A) ** 2,
              True, fb, eb, nc, *extra)
        ref = np.zeros((n, 3))
        K.reduce_buffers.serial(bounds, fb, ref)
        K.reduce_into_first.parallel(bounds, fb)
        np.testing.assert_array_equal(fb[0], ref)          # both reductions agree
        out.append((ref, eb, nc))
    for x, y in zip(*out):
        np.testing.assert_array_equal(x, y)


def test_blocked_kernel_equals_row_kernel():
    """The blocked evaluation gives the row kernel's forces, energy and contact counts."""
    n = 2000
    s = bench_dem.lattice_scene(n, 3, 0.2, A, seed=4)
    pos = s.positions.copy()
    pos[1::4] = pos[0::4][: pos[1::4].shape[0]] + [1.9 * A, 0.3 * A, 0.0]   # contacts
    nl = NeighborList()
    nl.update(pos, 12 * A)
    bounds = nl.bounds(n, 2)
    m = np.array([1e-15, -3e-16, 2e-16])
    res = []
    for kern, third in ((K.pair_kernel_uniform.serial, False),
                        (K.pair_kernel_blocked.serial, nl.rows())):
        fb = np.empty((2, n, 3))
        eb = np.zeros((2, 2))
        nc = np.zeros(n, dtype=np.int64)
        extra = (uniform_work(2),) if third is False else ()
        kern(pos, m, np.full(n, A), nl.start, nl.index, third, bounds, (12 * A) ** 2, True,
             fb, eb, nc, *extra)
        f = np.zeros((n, 3))
        K.reduce_buffers.serial(bounds, fb, f)
        res.append((f, eb.sum(), nc))
    (f1, e1, c1), (f2, e2, c2) = res
    assert c1.sum() > 0
    np.testing.assert_array_equal(c1, c2)
    np.testing.assert_allclose(f2, f1, rtol=0, atol=1e-12 * np.abs(f1).max())
    assert e2 == pytest.approx(e1, rel=1e-12)


def test_bench_compare_general_reports_both_paths():
    rows, _, _ = bench_dem.throughput(True, 0, 0.02, sizes=[300], dims=[3], blocks=1,
                                      compare_general=True)
    assert rows[0]["particle_steps_per_s"] > 0
    assert rows[0]["general_particle_steps_per_s"] > 0
    assert K.FAST_PATHS is True                             # restored


def test_compiled_history_match_equals_reference():
    from mrinav.dem.forces_ref import match_history

    rng = np.random.default_rng(7)
    n = 50
    allp = np.array([(i, j) for i in range(n) for j in range(i + 1, n)], dtype=np.int64)
    old = allp[np.sort(rng.choice(len(allp), 40, replace=False))]
    new = allp[np.sort(rng.choice(len(allp), 60, replace=False))]
    new[::3] = old[: new[::3].shape[0]]                   # shared pairs
    new = np.unique(new, axis=0)                           # sorted, unique
    prev = ContactHistory(old, rng.normal(size=(40, 3)))
    z = K._match_history(prev, new, n)
    np.testing.assert_array_equal(z, match_history(prev, new, n))
    assert np.count_nonzero(z[:, 0]) > 5
    # unsorted previous pairs: the reference path
    perm = rng.permutation(40)
    prev2 = ContactHistory(old[perm], prev.zeta[perm])
    np.testing.assert_array_equal(K._match_history(prev2, new, n), match_history(prev2, new, n))
    assert K._match_history(ContactHistory(), new, n).shape == (new.shape[0], 3)
