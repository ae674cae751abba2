"""Compiled pair kernels over the neighbour list or all pairs: dipole force and torque, van der
Waals, contact counting; the equal-moment fast paths (uniform and blocked).

Twin: :func:`mrinav.dem.forces_ref.compute_forces_ref`. Driven by :mod:`mrinav.dem.kernels`.
"""

from __future__ import annotations

import math

import numpy as np

from mrinav.dem.compiled_laws import (dip_force as law_dip_force, dip_field as law_dip_field, dip_energy as law_dip_energy, vdw_force as law_vdw_force, vdw_energy as law_vdw_energy)
from mrinav.jit import FAST, dual, prange, refresh_cache

# ---------------------------------------------------------------------------------------
# Pair terms over the neighbour list
# ---------------------------------------------------------------------------------------


@dual(fastmath=FAST, min_items=2000)
def pair_kernel(pos, mom, rad, ham, start, index, all_pairs, bounds, do_dip, rc_dip2, do_vdw,
                 vdw_gap_cut, vdw_min_gap, ham_scale, want_e, fbuf, tbuf, ebuf, ncont,
                 dip_torque):
    """Dipole and vdW over the half list; chunk c accumulates into fbuf[c], tbuf[c].

    ``dip_torque``: add the dipole body torques ``m_i × B_j`` (only for mutual induction;
    saturated / linear moments stand for moments along the local field, whose body torque
    vanishes: see :mod:`mrinav.dem.magnetics`).
    """
    n = pos.shape[0]
    for c in prange(bounds.size - 1):
        fb = fbuf[c]
        tb = tbuf[c]
        for i in range(bounds[c], n):
            for k in range(3):
                fb[i, k] = 0.0
                tb[i, k] = 0.0
        ed = 0.0
        ev = 0.0
        for i in range(bounds[c], bounds[c + 1]):
            fx = 0.0
            fy = 0.0
            fz = 0.0
            tx = 0.0
            ty = 0.0
            tz = 0.0
            nc = 0
            ai = rad[i]
            mix = mom[i, 0]
            miy = mom[i, 1]
            miz = mom[i, 2]
            pix = pos[i, 0]
            piy = pos[i, 1]
            piz = pos[i, 2]
            lo = i + 1 if all_pairs else start[i]
            hi = n if all_pairs else start[i + 1]
            for q in range(lo, hi):
                j = q if all_pairs else index[q]
                rx = pix - pos[j, 0]
                ry = piy - pos[j, 1]
                rz = piz - pos[j, 2]
                d2 = rx * rx + ry * ry + rz * rz
                aj = rad[j]
                if d2 < (ai + aj) * (ai + aj):
                    nc += 1
                dip = do_dip and d2 < rc_dip2
                vdw = False
                d = 0.0
                if do_vdw:
                    d = math.sqrt(d2)
                    vdw = d - ai - aj < vdw_gap_cut
                if not (dip or vdw):
                    continue
                if not do_vdw:
                    d = math.sqrt(d2)
                inv_d = 1.0 / d
                nx = rx * inv_d
                ny = ry * inv_d
                nz = rz * inv_d
                gx = 0.0
                gy = 0.0
                gz = 0.0
                if dip:
                    mjx = mom[j, 0]
                    mjy = mom[j, 1]
                    mjz = mom[j, 2]
                    mir = mix * nx + miy * ny + miz * nz
                    mjr = mjx * nx + mjy * ny + mjz * nz
                    mimj = mix * mjx + miy * mjy + miz * mjz
                    c_mj, c_mi, c_r = law_dip_force(d, mir, mjr, mimj)
                    gx = c_mj * mjx + c_mi * mix + c_r * nx
                    gy = c_mj * mjy + c_mi * miy + c_r * ny
                    gz = c_mj * mjz + c_mi * miz + c_r * nz
                    if dip_torque:
                        b_r, b_m = law_dip_field(d, mjr)         # field of j at i
                        bx = b_r * nx + b_m * mjx
                        by = b_r * ny + b_m * mjy
                        bz = b_r * nz + b_m * mjz
                        tx += miy * bz - miz * by
                        ty += miz * bx - mix * bz
                        tz += mix * by - miy * bx
                        b_r, b_m = law_dip_field(d, mir)         # field of i at j
                        bx = b_r * nx + b_m * mix
                        by = b_r * ny + b_m * miy
                        bz = b_r * nz + b_m * miz
                        tb[j, 0] += mjy * bz - mjz * by
                        tb[j, 1] += mjz * bx - mjx * bz
                        tb[j, 2] += mjx * by - mjy * bx
                    if want_e:
                        ed += law_dip_energy(d, mir, mjr, mimj)
                if vdw:
                    a_h = ham_scale * math.sqrt(ham[i] * ham[j])
                    fr = law_vdw_force(d, ai, aj, a_h, vdw_min_gap)
                    gx += fr * nx
                    gy += fr * ny
                    gz += fr * nz
                    if want_e:
                        ev += law_vdw_energy(d, ai, aj, a_h, vdw_min_gap)
                fx += gx
                fy += gy
                fz += gz
                fb[j, 0] -= gx
                fb[j, 1] -= gy
                fb[j, 2] -= gz
            fb[i, 0] += fx
            fb[i, 1] += fy
            fb[i, 2] += fz
            tb[i, 0] += tx
            tb[i, 1] += ty
            tb[i, 2] += tz
            ncont[i] = nc
        ebuf[c, 0] = ed
        ebuf[c, 1] = ev


#: rows of the work array of :func:`pair_kernel_uniform` per chunk (pair vector x, y, z, d², d, m·n)
UNIFORM_WORK_ROWS = 6


def uniform_work(chunks: int, block: int = 256) -> np.ndarray:
    """A work array for :func:`pair_kernel_uniform`: ``[chunks, UNIFORM_WORK_ROWS, block]``."""
    return np.zeros((max(int(chunks), 1), UNIFORM_WORK_ROWS, int(block)))


@dual(fastmath=FAST, min_items=2000)
def pair_kernel_uniform(pos, mom, rad, start, index, all_pairs, bounds, rc_dip2, want_e,
                         fbuf, ebuf, ncont, work):
    """Dipole forces of equal moments ``mom`` [3] (saturated in a uniform field), no torque.

    The case of the throughput target: with ``m_i = m_j = m`` the pair force
    ``F = (c_mj + c_mi) m + c_r n`` depends on the geometry only (same law,
    ``laws.dipole_force_coeffs``), so no moment is loaded per pair, and there are no body
    torques (saturated moments, :mod:`mrinav.dem.magnetics`) and no vdW. Chunk c
    accumulates into fbuf[c]; contact counts per row go to ncont as in :func:`pair_kernel`.

    The pairs of a chunk (rows ``i`` in order, ``j`` as listed or ``j > i`` for all pairs)
    are taken in blocks of ``work.shape[2]`` pairs (``work`` [chunks, 6, block], one slice
    per chunk): gather the pair vectors; evaluate the law on the block (a loop without
    branches or gathers, which the compiler vectorises: the square root and division of
    several pairs at a time); then add the forces in the order of a plain row loop — ``+F``
    summed for the row in registers and carried across blocks until the row ends, ``−F`` to
    each j as it comes — so the sums, the energy and the counts are those of the row loop
    bit for bit, whatever the block length. Pairs at or beyond the dipole cutoff are
    evaluated but not added.
    """
    n = pos.shape[0]
    mx = mom[0]
    my = mom[1]
    mz = mom[2]
    mm = mx * mx + my * my + mz * mz
    for c in prange(bounds.size - 1):
        fb = fbuf[c]
        wk = work[c]
        bx = wk[0]
        by = wk[1]
        bz = wk[2]
        b2 = wk[3]
        bd = wk[4]
        bm = wk[5]
        nb = bx.shape[0]
        for i in range(bounds[c], n):
            fb[i, 0] = 0.0
            fb[i, 1] = 0.0
            fb[i, 2] = 0.0
        ed = 0.0
        i_end = bounds[c + 1]
        # the walk's position: row i, pair q of the row's [q, hi)
        i = bounds[c]
        q = 0
        hi = 0
        if i < i_end:
            q = i + 1 if all_pairs else start[i]
            hi = n if all_pairs else start[i + 1]
        sx = 0.0
        sy = 0.0
        sz = 0.0
        nc = 0
        while i < i_end:
            # gather: the next block of pairs from (i, q)
            k = 0
            gi = i
            gq = q
            ghi = hi
            while k < nb and gi < i_end:
                if gq < ghi:
                    j = gq if all_pairs else index[gq]
                    rx = pos[gi, 0] - pos[j, 0]
                    ry = pos[gi, 1] - pos[j, 1]
                    rz = pos[gi, 2] - pos[j, 2]
                    bx[k] = rx
                    by[k] = ry
                    bz[k] = rz
                    b2[k] = rx * rx + ry * ry + rz * rz
                    k += 1
                    gq += 1
                else:
                    gi += 1
                    if gi < i_end:
                        gq = gi + 1 if all_pairs else start[gi]
                        ghi = n if all_pairs else start[gi + 1]
            # the law on the block
            for t in range(k):
                d = math.sqrt(b2[t])
                inv_d = 1.0 / d
                nx = bx[t] * inv_d
                ny = by[t] * inv_d
                nz = bz[t] * inv_d
                mr = mx * nx + my * ny + mz * nz
                c_mj, c_mi, c_r = law_dip_force(d, mr, mr, mm)
                cm = c_mj + c_mi
                bx[t] = cm * mx + c_r * nx
                by[t] = cm * my + c_r * ny
                bz[t] = cm * mz + c_r * nz
                bd[t] = d
                bm[t] = mr
            # add in the row loop's order; a finished row is written (also an empty one)
            t = 0
            while i < i_end:
                if q < hi:
                    if t == k:
                        break                   # the row goes on in the next block
                    j = q if all_pairs else index[q]
                    s = rad[i] + rad[j]
                    if b2[t] < s * s:
                        nc += 1
                    if not b2[t] >= rc_dip2:
                        if want_e:
                            ed += law_dip_energy(bd[t], bm[t], bm[t], mm)
                        sx += bx[t]
                        sy += by[t]
                        sz += bz[t]
                        fb[j, 0] -= bx[t]
                        fb[j, 1] -= by[t]
                        fb[j, 2] -= bz[t]
                    t += 1
                    q += 1
                else:
                    fb[i, 0] += sx
                    fb[i, 1] += sy
                    fb[i, 2] += sz
                    ncont[i] = nc
                    sx = 0.0
                    sy = 0.0
                    sz = 0.0
                    nc = 0
                    i += 1
                    if i < i_end:
                        q = i + 1 if all_pairs else start[i]
                        hi = n if all_pairs else start[i + 1]
        ebuf[c, 0] = ed
        ebuf[c, 1] = 0.0


#: pairs per block of :func:`pair_kernel_blocked`
PAIR_BLOCK = 256


@dual(fastmath=FAST, min_items=2000)
def pair_kernel_blocked(pos, mom, rad, start, index, rows, bounds, rc_dip2, want_e, fbuf,
                         ebuf, ncont):
    """Twin of :func:`pair_kernel_uniform` over a neighbour list, in blocks of pairs.

    Each block of ``PAIR_BLOCK`` listed pairs (``rows[q]`` is the row i of pair q) is done in
    three passes: gather the pair vectors and count contacts; evaluate the force law on the
    block (a loop without branches or gathers, which the compiler vectorises: the square
    root and division of every pair go 4 at a time); scatter ``+F`` to i and ``−F`` to j.
    Pairs beyond the dipole cutoff get a zero coefficient instead of a branch.
    """
    n = pos.shape[0]
    mx = mom[0]
    my = mom[1]
    mz = mom[2]
    mm = mx * mx + my * my + mz * mz
    nb = PAIR_BLOCK
    for c in prange(bounds.size - 1):
        fb = fbuf[c]
        for i in range(bounds[c], n):
            fb[i, 0] = 0.0
            fb[i, 1] = 0.0
            fb[i, 2] = 0.0
        for i in range(bounds[c], bounds[c + 1]):
            ncont[i] = 0
        bx = np.empty(nb)
        by = np.empty(nb)
        bz = np.empty(nb)
        b2 = np.empty(nb)
        ed = 0.0
        q_end = start[bounds[c + 1]]
        for q0 in range(start[bounds[c]], q_end, nb):
            k = min(nb, q_end - q0)
            for t in range(k):
                i = rows[q0 + t]
                j = index[q0 + t]
                rx = pos[i, 0] - pos[j, 0]
                ry = pos[i, 1] - pos[j, 1]
                rz = pos[i, 2] - pos[j, 2]
                d2 = rx * rx + ry * ry + rz * rz
                sc = rad[i] + rad[j]
                if d2 < sc * sc:
                    ncont[i] += 1
                bx[t] = rx
                by[t] = ry
                bz[t] = rz
                b2[t] = d2
            if want_e:
                for t in range(k):
                    if b2[t] < rc_dip2:
                        d = math.sqrt(b2[t])
                        mr = (mx * bx[t] + my * by[t] + mz * bz[t]) / d
                        ed += law_dip_energy(d, mr, mr, mm)
            for t in range(k):
                d2 = b2[t]
                d = math.sqrt(d2)
                inv_d = 1.0 / d
                nx = bx[t] * inv_d
                ny = by[t] * inv_d
                nz = bz[t] * inv_d
                mr = mx * nx + my * ny + mz * nz
                c_mj, c_mi, c_r = law_dip_force(d, mr, mr, mm)
                w = 1.0 if d2 < rc_dip2 else 0.0
                cm = (c_mj + c_mi) * w
                c_r = c_r * w
                bx[t] = cm * mx + c_r * nx
                by[t] = cm * my + c_r * ny
                bz[t] = cm * mz + c_r * nz
            # +F on i summed in registers while the row stays the same (a row's pairs are
            # consecutive): no store-to-load chain through fb[i]
            i_cur = rows[q0]
            sx = 0.0
            sy = 0.0
            sz = 0.0
            for t in range(k):
                i = rows[q0 + t]
                j = index[q0 + t]
                if i != i_cur:
                    fb[i_cur, 0] += sx
                    fb[i_cur, 1] += sy
                    fb[i_cur, 2] += sz
                    i_cur = i
                    sx = 0.0
                    sy = 0.0
                    sz = 0.0
                sx += bx[t]
                sy += by[t]
                sz += bz[t]
                fb[j, 0] -= bx[t]
                fb[j, 1] -= by[t]
                fb[j, 2] -= bz[t]
            fb[i_cur, 0] += sx
            fb[i_cur, 1] += sy
            fb[i_cur, 2] += sz
        ebuf[c, 0] = ed
        ebuf[c, 1] = 0.0


refresh_cache(globals(), ("mrinav.laws", "mrinav.jit", "mrinav.dem.compiled_laws"))
