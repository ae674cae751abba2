"""Cell list and Verlet neighbour list (numba), O(N) per build.

:class:`NeighborList` keeps a *full* list (each pair appears for both particles, so the
force kernels loop over particles in parallel without write conflicts) of all pairs
closer than ``cutoff + skin``, built from a cell list over the particles' bounding box.
It is rebuilt only when some particle has moved more than ``skin/2`` since the last build,
or when the cutoff changes (Verlet 1967). The list is CSR: the neighbours of ``i`` are
``index[start[i]:start[i + 1]]``.

An infinite cutoff makes the list "all pairs" (``all_pairs = True``, no arrays): the
kernels then loop over every other particle (O(N²), meant for small N).

Reference twin for the tests: :func:`neighbors_ref` (brute force).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit, pjit, prange


@jit
def _cell_coords(pos, lo, inv_cell, ncell):
    n = pos.shape[0]
    cc = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        for k in range(3):
            c = int((pos[i, k] - lo[k]) * inv_cell[k])
            if c < 0:
                c = 0
            if c >= ncell[k]:
                c = ncell[k] - 1
            cc[i, k] = c
    return cc


@jit
def _bin(cc, ncell):
    n = cc.shape[0]
    ntot = ncell[0] * ncell[1] * ncell[2]
    cell = np.empty(n, dtype=np.int64)
    counts = np.zeros(ntot + 1, dtype=np.int64)
    for i in range(n):
        c = (cc[i, 0] * ncell[1] + cc[i, 1]) * ncell[2] + cc[i, 2]
        cell[i] = c
        counts[c + 1] += 1
    for c in range(ntot):
        counts[c + 1] += counts[c]
    fill = counts[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = cell[i]
        order[fill[c]] = i
        fill[c] += 1
    return counts, order


@pjit
def _count_or_fill(pos, cc, ncell, cstart, order, rc2, start, index, fill):
    n = pos.shape[0]
    for i in prange(n):
        k = 0
        if fill:
            k = start[i]
        cx, cy, cz = cc[i, 0], cc[i, 1], cc[i, 2]
        for dx in range(-1, 2):
            x = cx + dx
            if x < 0 or x >= ncell[0]:
                continue
            for dy in range(-1, 2):
                y = cy + dy
                if y < 0 or y >= ncell[1]:
                    continue
                for dz in range(-1, 2):
                    z = cz + dz
                    if z < 0 or z >= ncell[2]:
                        continue
                    c = (x * ncell[1] + y) * ncell[2] + z
                    for q in range(cstart[c], cstart[c + 1]):
                        j = order[q]
                        if j == i:
                            continue
                        rx = pos[i, 0] - pos[j, 0]
                        ry = pos[i, 1] - pos[j, 1]
                        rz = pos[i, 2] - pos[j, 2]
                        if rx * rx + ry * ry + rz * rz < rc2:
                            if fill:
                                index[k] = j
                            k += 1
        if not fill:
            start[i + 1] = k


def build_list(positions: np.ndarray, rc: float, max_cells: int | None = None):
    """Full CSR neighbour list of pairs closer than ``rc`` [m].

    Returns
    -------
    start : [N + 1] int64, index : [M] int64
    """
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    n = pos.shape[0]
    lo = pos.min(axis=0) if n else np.zeros(3)
    hi = pos.max(axis=0) if n else np.zeros(3)
    ext = np.maximum(hi - lo, 0.0)
    cap = max_cells or max(64, 4 * n)
    cell = rc
    while True:
        ncell = np.maximum(1, np.floor(ext / cell).astype(np.int64))
        if int(np.prod(ncell)) <= cap:
            break
        cell *= 1.26
    inv_cell = np.where(ext > 0, ncell / np.where(ext > 0, ext, 1.0), 0.0)
    cc = _cell_coords(pos, lo, inv_cell, ncell)
    cstart, order = _bin(cc, ncell)
    start = np.zeros(n + 1, dtype=np.int64)
    dummy = np.zeros(0, dtype=np.int64)
    _count_or_fill(pos, cc, ncell, cstart, order, rc * rc, start, dummy, False)
    np.cumsum(start, out=start)
    index = np.empty(int(start[-1]), dtype=np.int64)
    _count_or_fill(pos, cc, ncell, cstart, order, rc * rc, start, index, True)
    return start, index


def neighbors_ref(positions: np.ndarray, rc: float):
    """Brute-force twin of :func:`build_list`: sorted neighbour sets, a list of [N] arrays."""
    d = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=-1)
    np.fill_diagonal(d, np.inf)
    return [np.nonzero(row < rc)[0] for row in d]


class NeighborList:
    """Verlet list with skin over a cell list (see module docstring).

    Parameters
    ----------
    skin : float
        Skin as a fraction of the cutoff [-] (pairs within ``cutoff·(1 + skin)`` are listed).
    """

    def __init__(self, skin: float = 0.15):
        if not skin >= 0:
            raise ValueError(f"skin = {skin!r}: allowed >= 0")
        self.skin = skin
        self.cutoff = None
        self.start = np.zeros(1, dtype=np.int64)
        self.index = np.zeros(0, dtype=np.int64)
        self.reference = None
        self.builds = 0
        self.all_pairs = False

    def update(self, positions: np.ndarray, cutoff: float) -> bool:
        """Make the list valid for ``positions`` [N, 3] and ``cutoff`` [m]; True if rebuilt."""
        if not math.isfinite(cutoff):
            self.all_pairs = True
            self.cutoff = cutoff
            return False
        skin = self.skin * cutoff
        if (self.cutoff == cutoff and not self.all_pairs and self.reference is not None
                and self.reference.shape == positions.shape):
            disp = _max_disp2(positions, self.reference)
            if disp <= (0.5 * skin) ** 2:
                return False
        self.all_pairs = False
        self.cutoff = cutoff
        self.start, self.index = build_list(positions, cutoff + skin)
        self.reference = positions.copy()
        self.builds += 1
        return True


@jit
def _max_disp2(a, b):
    m = 0.0
    for i in range(a.shape[0]):
        d = (a[i, 0] - b[i, 0]) ** 2 + (a[i, 1] - b[i, 1]) ** 2 + (a[i, 2] - b[i, 2]) ** 2
        if d > m:
            m = d
    return m
