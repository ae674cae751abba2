"""The equal-moment pair kernel's blocks give the sums of a plain row loop, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrinav import laws
from mrinav.dem.kernels_pairs import pair_kernel_uniform, uniform_work
from mrinav.dem.neighbors import NeighborList

A = 1e-7


def rows_twin(pos, m, rad, start, index, all_pairs, bounds, rc2):
    """Readable twin: the row loop (rows in order, +F summed per row, −F to each j as it
    comes), in Python floats with the law of :mod:`mrinav.laws`."""
    n = pos.shape[0]
    chunks = bounds.size - 1
    f = np.zeros((chunks, n, 3))
    e = np.zeros(chunks)
    nc = np.zeros(n, dtype=np.int64)
    mm = float(m @ m)
    for c in range(chunks):
        for i in range(bounds[c], bounds[c + 1]):
            s_i = [0.0, 0.0, 0.0]
            js = range(i + 1, n) if all_pairs else index[start[i]:start[i + 1]]
            for j in js:
                r = [float(pos[i, k] - pos[j, k]) for k in range(3)]
                d2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
                s = float(rad[i] + rad[j])
                if d2 < s * s:
                    nc[i] += 1
                if d2 >= rc2:
                    continue
                d = math.sqrt(d2)
                inv_d = 1.0 / d
                nv = [r[k] * inv_d for k in range(3)]
                mr = float(m[0]) * nv[0] + float(m[1]) * nv[1] + float(m[2]) * nv[2]
                c_mj, c_mi, c_r = laws.dipole_force_coeffs(d, mr, mr, mm)
                cm = c_mj + c_mi
                e[c] += laws.dipole_pair_energy(d, mr, mr, mm)
                for k in range(3):
                    g = cm * float(m[k]) + c_r * nv[k]
                    s_i[k] += g
                    f[c, j, k] -= g
            for k in range(3):
                f[c, i, k] += s_i[k]
    return f, e, nc


def _scene(n, dim, seed):
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3)) * (10 * A) * (n / 8) ** (1 / dim)
    if dim == 2:
        pos[:, 2] = 0.0
    pos[1::5] = pos[0::5][: pos[1::5].shape[0]] + [1.95 * A, 0.2 * A, 0.0]     # contacts
    return pos


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("all_pairs", [True, False])
@pytest.mark.parametrize("block", [1, 7, 256])
def test_blocks_equal_row_loop_bitwise(dim, all_pairs, block):
    n = 41
    pos = _scene(n, dim, seed=dim + 10 * block)
    rad = np.full(n, A) * (1.0 + 0.1 * (np.arange(n) % 3))
    m = np.array([2e-17, -7e-18, 3e-18 if dim == 3 else 0.0])
    nl = NeighborList()
    nl.update(pos, 6 * A if not all_pairs else math.inf)
    if not all_pairs:
        assert (np.diff(nl.start) == 0).any()          # rows without a listed pair occur
    for chunks in (1, 3):
        bounds = np.linspace(0, n, chunks + 1).astype(np.int64)
        for rc2 in (math.inf, (5 * A) ** 2):
            for build in (pair_kernel_uniform.serial, pair_kernel_uniform.parallel):
                fb = np.full((chunks, n, 3), np.nan)
                eb = np.zeros((chunks, 2))
                nc = np.zeros(n, dtype=np.int64)
                build(pos, m, rad, nl.start, nl.index, all_pairs, bounds, rc2, True, fb, eb, nc,
                      uniform_work(chunks, block))
                f_ref, e_ref, nc_ref = rows_twin(pos, m, rad, nl.start, nl.index, all_pairs, bounds, rc2)
                for c in range(chunks):
                    np.testing.assert_array_equal(fb[c, bounds[c]:], f_ref[c, bounds[c]:])
                np.testing.assert_array_equal(eb[:, 0], e_ref)
                np.testing.assert_array_equal(nc, nc_ref)
    assert nc.sum() > 0 and np.abs(f_ref).max() > 0
