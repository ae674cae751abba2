"""Cell list and Verlet neighbour list (numba), O(N) per build.

:class:`NeighborList` keeps a *half* list (each pair once, as ``j > i`` in the row of
``i``) of all pairs closer than ``cutoff + skin``, built from a cell list over the
particles' bounding box. The force kernels split the rows into contiguous chunks of
about equal pair counts, one per parallel task, each with its own accumulation buffer
(deterministic: the chunking depends only on the list).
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

from mrinav.jit import dual, jit, prange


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


@dual(min_items=5000)
def _count_or_fill(pos, cc, ncell, cstart, order, rc2, start, index, fill, half):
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
                        if j == i or (half and j < i):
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


def build_list(positions: np.ndarray, rc: float, max_cells: int | None = None,
               half: bool = True):
    """CSR neighbour list of pairs closer than ``rc`` [m] (``half``: only ``j > i``).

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
    _count_or_fill(n, pos, cc, ncell, cstart, order, rc * rc, start, dummy, False, half)
    np.cumsum(start, out=start)
    index = np.empty(int(start[-1]), dtype=np.int64)
    _count_or_fill(n, pos, cc, ncell, cstart, order, rc * rc, start, index, True, half)
    return start, index


def neighbors_ref(positions: np.ndarray, rc: float, half: bool = True):
    """Brute-force twin of :func:`build_list`: sorted neighbour sets, a list of [N] arrays."""
    d = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=-1)
    np.fill_diagonal(d, np.inf)
    return [np.nonzero((row < rc) & ((np.arange(row.size) > i) | (not half)))[0]
            for i, row in enumerate(d)]


def chunk_bounds(start: np.ndarray, n_chunks: int) -> np.ndarray:
    """Row boundaries [n_chunks + 1] splitting a CSR list into chunks of ~equal pair counts.

    Every chunk also gets ~equal rows (half the weight each), so the all-pairs case
    (``start`` all zeros) is split evenly too.
    """
    n = start.size - 1
    if n <= 0:
        return np.zeros(2, dtype=np.int64)
    w = start.astype(np.float64) / max(float(start[-1]), 1.0) + np.arange(n + 1) / n
    targets = np.linspace(0.0, 2.0, n_chunks + 1)
    b = np.searchsorted(w, targets).astype(np.int64)
    b[0], b[-1] = 0, n
    return np.maximum.accumulate(np.minimum(b, n))


class NeighborList:
    """Verlet list with skin over a cell list (see module docstring).

    Parameters
    ----------
    skin : float
        Skin as a fraction of the cutoff [-] (pairs within ``cutoff·(1 + skin)`` are listed).
    """

    def __init__(self, skin: float = 0.08):
        if not skin >= 0:
            raise ValueError(f"skin = {skin!r}: allowed >= 0")
        self.skin = skin
        self.cutoff = None
        self.start = np.zeros(1, dtype=np.int64)
        self.index = np.zeros(0, dtype=np.int64)
        self.reference = None
        self.builds = 0
        self.all_pairs = False
        self.chunks = None

    def update(self, positions: np.ndarray, cutoff: float) -> bool:
        """Make the list valid for ``positions`` [N, 3] and ``cutoff`` [m]; True if rebuilt."""
        if not math.isfinite(cutoff):
            self.all_pairs = True
            self.cutoff = cutoff
            return False
        skin = self.skin * cutoff
        if (self.cutoff == cutoff and not self.all_pairs and self.reference is not None
                and self.reference.shape == positions.shape):
            disp = max_displacement2(positions, self.reference)
            if disp <= (0.5 * skin) ** 2:
                return False
        self.all_pairs = False
        self.cutoff = cutoff
        self.start, self.index = build_list(positions, cutoff + skin)
        self.chunks = None
        self._rows = None
        self.reference = positions.copy()
        self.builds += 1
        return True


    def rows(self) -> np.ndarray:
        """Row (particle i) of every listed pair [M] int64, built once per list (cached)."""
        if getattr(self, "_rows", None) is None or self._rows.size != self.index.size:
            self._rows = np.repeat(np.arange(self.start.size - 1, dtype=np.int64),
                                   np.diff(self.start))
        return self._rows

    def bounds(self, n: int, n_chunks: int) -> np.ndarray:
        """Chunk boundaries of the rows for ``n_chunks`` parallel tasks (cached)."""
        if self.all_pairs:
            cached = getattr(self, "_all_pairs_bounds", None)
            if cached is not None and cached[0] == (n, n_chunks):
                return cached[1]
            # rows of an all-pairs half loop have n-1-i pairs: equalise the triangle
            i = np.arange(n + 1, dtype=np.float64)
            cum = i * n - i * (i + 1) / 2
            b = np.searchsorted(cum, np.linspace(0, cum[-1], n_chunks + 1)).astype(np.int64)
            self._all_pairs_bounds = ((n, n_chunks), b)
            return b
        if self.chunks is None or self.chunks.size != n_chunks + 1:
            self.chunks = chunk_bounds(self.start, n_chunks)
        return self.chunks


@jit
def max_displacement2(a, b):
    """Largest squared distance [m²] between the rows of ``a`` and ``b`` [N, 3] m (how far a
    sphere moved since the list's reference positions)."""
    m = 0.0
    for i in range(a.shape[0]):
        d = (a[i, 0] - b[i, 0]) ** 2 + (a[i, 1] - b[i, 1]) ** 2 + (a[i, 2] - b[i, 2]) ** 2
        if d > m:
            m = d
    return m
