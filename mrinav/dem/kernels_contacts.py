"""Compiled contact kernels: contact collection, Hertz normal and tangential spring-damper with
history, the scatter-add, and particle-wall contacts.

Twin: :func:`mrinav.dem.forces_ref.compute_forces_ref`. Driven by :mod:`mrinav.dem.kernels`.
"""

from __future__ import annotations

import math


from mrinav.dem.compiled_laws import (eff_modulus as law_eff_modulus, wall_modulus as law_wall_modulus, eff_radius as law_eff_radius, hertz_k as law_hertz_k, hertz_lin as law_hertz_lin, hertz_u as law_hertz_u, damp as law_damp, normal_force as law_normal_force, tang_force as law_tang_force, coulomb as law_coulomb)
from mrinav.jit import dual, jit, prange, refresh_cache

@dual(min_items=50000)
def collect_contacts(pos, rad, start, index, all_pairs, offs, pairs):
    n = pos.shape[0]
    for i in prange(n):
        k = offs[i]
        if offs[i + 1] == k:        # no contact in this row (counted by the pair kernel)
            continue
        lo = i + 1 if all_pairs else start[i]
        hi = n if all_pairs else start[i + 1]
        for q in range(lo, hi):
            j = q if all_pairs else index[q]
            rx = pos[i, 0] - pos[j, 0]
            ry = pos[i, 1] - pos[j, 1]
            rz = pos[i, 2] - pos[j, 2]
            s = rad[i] + rad[j]
            if rx * rx + ry * ry + rz * rz < s * s:
                pairs[k, 0] = i
                pairs[k, 1] = j
                k += 1


@jit
def offsets(counts, offs):
    """Exclusive prefix sum: offs[0] = 0, offs[i + 1] = offs[i] + counts[i]; returns the total."""
    t = 0
    offs[0] = 0
    for i in range(counts.shape[0]):
        t += counts[i]
        offs[i + 1] = t
    return t


@jit
def rows_equal(a):
    """Whether every row of ``a`` [N, 3] equals the first (exits at the first mismatch)."""
    for i in range(1, a.shape[0]):
        if a[i, 0] != a[0, 0] or a[i, 1] != a[0, 1] or a[i, 2] != a[0, 2]:
            return False
    return True


@jit
def tangential(nx, ny, nz, zx, zy, zz, sx, sy, sz, k_t, b_t, f_n, friction):
    """Projected history and capped tangential force (twin of forces_ref.tangential_contact)."""
    zn = zx * nx + zy * ny + zz * nz
    zx -= zn * nx
    zy -= zn * ny
    zz -= zn * nz
    ftx = law_tang_force(k_t, b_t, zx, sx)
    fty = law_tang_force(k_t, b_t, zy, sy)
    ftz = law_tang_force(k_t, b_t, zz, sz)
    if friction >= 0.0:
        s = law_coulomb(math.sqrt(ftx * ftx + fty * fty + ftz * ftz), friction, f_n)
        ftx *= s
        fty *= s
        ftz *= s
        zx *= s
        zy *= s
        zz *= s
    return ftx, fty, ftz, zx, zy, zz


@jit
def tangential_slip(nx, ny, nz, vx, vy, vz, wx, wy, wz):
    """Tangential part of the contact-point slip ``v + n × w`` [m/s] for the unit normal n,
    relative velocity v [m/s] and lever-arm spin sum ``w = a_i ω_i + a_j ω_j`` [m/s] (Eq. 16;
    against a wall ``w = a ω``)."""
    sx = vx + ny * wz - nz * wy
    sy = vy + nz * wx - nx * wz
    sz = vz + nx * wy - ny * wx
    sn = sx * nx + sy * ny + sz * nz
    sx -= sn * nx
    sy -= sn * ny
    sz -= sn * nz
    return sx, sy, sz


@dual(min_items=20000)
def contact_kernel(pairs, zeta, pos, vel, om, rad, mass, young, poisson, k_scale, zeta_n,
                    kappa, zeta_t, friction, do_normal, do_tang, fc, tci, tcj, zeta_out,
                    slip_out, energy, rel_overlap):
    for c in prange(pairs.shape[0]):
        i = pairs[c, 0]
        j = pairs[c, 1]
        rx = pos[i, 0] - pos[j, 0]
        ry = pos[i, 1] - pos[j, 1]
        rz = pos[i, 2] - pos[j, 2]
        d = math.sqrt(rx * rx + ry * ry + rz * rz)
        nx = rx / d
        ny = ry / d
        nz = rz / d
        ai = rad[i]
        aj = rad[j]
        xi = ai + aj - d
        rel_overlap[c] = xi / min(ai, aj)
        e_star = law_eff_modulus(young[i], poisson[i], young[j], poisson[j])
        k_n = k_scale * law_hertz_k(e_star, law_eff_radius(ai, aj))
        m_eff = mass[i] * mass[j] / (mass[i] + mass[j])
        k_lin = law_hertz_lin(k_n, xi)
        dvx = vel[i, 0] - vel[j, 0]
        dvy = vel[i, 1] - vel[j, 1]
        dvz = vel[i, 2] - vel[j, 2]
        b_n = law_damp(zeta_n, m_eff, k_lin)
        f_n = law_normal_force(k_n, b_n, xi, -(dvx * nx + dvy * ny + dvz * nz))
        energy[c] = law_hertz_u(k_n, xi)
        fx = 0.0
        fy = 0.0
        fz = 0.0
        if do_normal:
            fx = f_n * nx
            fy = f_n * ny
            fz = f_n * nz
        t1x = 0.0
        t1y = 0.0
        t1z = 0.0
        t2x = 0.0
        t2y = 0.0
        t2z = 0.0
        if do_tang:
            # slip v_i - v_j + a_i n x w_i + a_j n x w_j, tangential part
            sx, sy, sz = tangential_slip(nx, ny, nz, dvx, dvy, dvz, ai * om[i, 0] + aj * om[j, 0],
                                         ai * om[i, 1] + aj * om[j, 1], ai * om[i, 2] + aj * om[j, 2])
            slip_out[c, 0] = sx
            slip_out[c, 1] = sy
            slip_out[c, 2] = sz
            k_t = kappa * k_lin
            b_t = law_damp(zeta_t, m_eff, k_t)
            ftx, fty, ftz, zx, zy, zz = tangential(nx, ny, nz, zeta[c, 0], zeta[c, 1],
                                                    zeta[c, 2], sx, sy, sz, k_t, b_t, f_n,
                                                    friction)
            zeta_out[c, 0] = zx
            zeta_out[c, 1] = zy
            zeta_out[c, 2] = zz
            fx += ftx
            fy += fty
            fz += ftz
            # torque -a n x F_t on both
            cx = ny * ftz - nz * fty
            cy = nz * ftx - nx * ftz
            cz = nx * fty - ny * ftx
            t1x = -ai * cx
            t1y = -ai * cy
            t1z = -ai * cz
            t2x = -aj * cx
            t2y = -aj * cy
            t2z = -aj * cz
        else:
            slip_out[c, 0] = 0.0
            slip_out[c, 1] = 0.0
            slip_out[c, 2] = 0.0
            zeta_out[c, 0] = zeta[c, 0]
            zeta_out[c, 1] = zeta[c, 1]
            zeta_out[c, 2] = zeta[c, 2]
        fc[c, 0] = fx
        fc[c, 1] = fy
        fc[c, 2] = fz
        tci[c, 0] = t1x
        tci[c, 1] = t1y
        tci[c, 2] = t1z
        tcj[c, 0] = t2x
        tcj[c, 1] = t2y
        tcj[c, 2] = t2z


@jit
def scatter_contacts(pairs, fc, tci, tcj, force, torque):
    for c in range(pairs.shape[0]):
        i = pairs[c, 0]
        j = pairs[c, 1]
        for k in range(3):
            force[i, k] += fc[c, k]
            force[j, k] -= fc[c, k]
            torque[i, k] += tci[c, k]
            torque[j, k] += tcj[c, k]


@dual(min_items=50000)
def wall_kernel(pos, vel, om, rad, mass, young, poisson, kind, half, k_scale, zeta_n, kappa,
                 zeta_t, friction, zeta_prev, force, torque, zeta_out, slip_out, energy,
                 rel_overlap):
    for i in prange(pos.shape[0]):
        a = rad[i]
        nx = 0.0
        ny = 0.0
        nz = 0.0
        if kind == 1:
            y = pos[i, 1]
            xi = a + abs(y) - half
            ny = -1.0 if y >= 0.0 else 1.0
        else:
            rho = math.sqrt(pos[i, 1] ** 2 + pos[i, 2] ** 2)
            xi = a + rho - half
            safe = max(rho, 1e-300)
            ny = -pos[i, 1] / safe
            nz = -pos[i, 2] / safe
        for k in range(3):
            zeta_out[i, k] = 0.0
            slip_out[i, k] = 0.0
        energy[i] = 0.0
        rel_overlap[i] = 0.0
        if xi <= 0.0:
            continue
        rel_overlap[i] = xi / a
        k_n = k_scale * law_hertz_k(law_wall_modulus(young[i], poisson[i]), a)
        k_lin = law_hertz_lin(k_n, xi)
        b_n = law_damp(zeta_n, mass[i], k_lin)
        vx = vel[i, 0]
        vy = vel[i, 1]
        vz = vel[i, 2]
        f_n = law_normal_force(k_n, b_n, xi, -(vx * nx + vy * ny + vz * nz))
        energy[i] = law_hertz_u(k_n, xi)
        sx, sy, sz = tangential_slip(nx, ny, nz, vx, vy, vz, a * om[i, 0], a * om[i, 1], a * om[i, 2])
        k_t = kappa * k_lin
        b_t = law_damp(zeta_t, mass[i], k_t)
        ftx, fty, ftz, zx, zy, zz = tangential(nx, ny, nz, zeta_prev[i, 0], zeta_prev[i, 1],
                                                zeta_prev[i, 2], sx, sy, sz, k_t, b_t, f_n,
                                                friction)
        zeta_out[i, 0] = zx
        zeta_out[i, 1] = zy
        zeta_out[i, 2] = zz
        slip_out[i, 0] = sx
        slip_out[i, 1] = sy
        slip_out[i, 2] = sz
        force[i, 0] += f_n * nx + ftx
        force[i, 1] += f_n * ny + fty
        force[i, 2] += f_n * nz + ftz
        torque[i, 0] += -a * (ny * ftz - nz * fty)
        torque[i, 1] += -a * (nz * ftx - nx * ftz)
        torque[i, 2] += -a * (nx * fty - ny * ftx)


refresh_cache(globals(), ("mrinav.laws", "mrinav.jit", "mrinav.dem.compiled_laws"))
