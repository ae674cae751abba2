"""Compiled one-body terms (external-field force and torque, drag in the local flow, gravity and
buoyancy), the overdamped position update and the drag-exact inertial update.

Twins: :func:`mrinav.dem.forces_ref.compute_forces_ref`,
:class:`mrinav.dem.integrators.Overdamped` and :class:`mrinav.dem.integrators.DragExact`
(their NumPy backends).
"""

from __future__ import annotations

import math

import numpy as np

from mrinav.dem.compiled_laws import (stokes as law_stokes, rot_drag as law_rot_drag, weight as law_weight, chan_u as law_chan_u, chan_w as law_chan_w, pipe_u as law_pipe_u, pipe_w as law_pipe_w, drag_decay as law_drag_decay, drag_exact_v as law_drag_exact_v)
from mrinav.jit import dual, jit, prange, refresh_cache

@jit
def local_flow(flow_code, y, z, vbar, width):
    """Fluid velocity ``u_x`` [m/s] and spin ``(Ω_y, Ω_z)`` [rad/s] at ``(y, z)`` [m] of the
    flow code (0 none, 1 uniform, 2 channel, 3 pipe: :func:`mrinav.dem.kernels.flow_code`),
    mean speed ``vbar`` [m/s] and width [m]; twin :meth:`mrinav.dem.model.Flow.velocity` /
    :meth:`~mrinav.dem.model.Flow.spin`."""
    ux = 0.0
    wy = 0.0
    wz = 0.0
    if flow_code == 1:
        ux = vbar
    elif flow_code == 2:
        ux = law_chan_u(y, vbar, width)
        wz = law_chan_w(y, vbar, width)
    elif flow_code == 3:
        ux = law_pipe_u(y, z, vbar, width)
        wy, wz = law_pipe_w(y, z, vbar, width)
    return ux, wy, wz


@jit
def store_update(i, pos, vx, vy, vz, wx, wy, wz, dt, dim2, x_out, v_out, w_out):
    """Write sphere ``i``'s new velocity [m/s], spin [rad/s] and position ``x + v dt`` [m]
    (2-D: in the plane, spin along z)."""
    if dim2:
        vz = 0.0
        wx = 0.0
        wy = 0.0
    v_out[i, 0] = vx
    v_out[i, 1] = vy
    v_out[i, 2] = vz
    w_out[i, 0] = wx
    w_out[i, 1] = wy
    w_out[i, 2] = wz
    x_out[i, 0] = pos[i, 0] + vx * dt
    x_out[i, 1] = pos[i, 1] + vy * dt
    x_out[i, 2] = pos[i, 2] + vz * dt if not dim2 else 0.0


@dual(min_items=50000)
def one_body_kernel(pos, vel, om, mom, rad, density, b0, grad, do_field, do_drag, do_grav,
                     flow_code, vbar, width, viscosity, lam_f, lam_m, rho_f, g, force, torque,
                     e_field, e_grav, field_half):
    for i in prange(pos.shape[0]):
        a = rad[i]
        if do_field:
            mx = mom[i, 0]
            my = mom[i, 1]
            mz = mom[i, 2]
            bx = b0[0] + grad[0, 0] * pos[i, 0] + grad[0, 1] * pos[i, 1] + grad[0, 2] * pos[i, 2]
            by = b0[1] + grad[1, 0] * pos[i, 0] + grad[1, 1] * pos[i, 1] + grad[1, 2] * pos[i, 2]
            bz = b0[2] + grad[2, 0] * pos[i, 0] + grad[2, 1] * pos[i, 1] + grad[2, 2] * pos[i, 2]
            # F = ∇(m·B) = Gᵀ m (G[k, j] = ∂B_k/∂x_j; Physics refuses a G that is not
            # symmetric, so this is also (m·∇)B = G m; docs/physics.md §2)
            force[i, 0] += grad[0, 0] * mx + grad[1, 0] * my + grad[2, 0] * mz
            force[i, 1] += grad[0, 1] * mx + grad[1, 1] * my + grad[2, 1] * mz
            force[i, 2] += grad[0, 2] * mx + grad[1, 2] * my + grad[2, 2] * mz
            torque[i, 0] += my * bz - mz * by
            torque[i, 1] += mz * bx - mx * bz
            torque[i, 2] += mx * by - my * bx
            e_field[i] = -field_half * (mx * bx + my * by + mz * bz)
        if do_drag:
            ux, wy, wz = local_flow(flow_code, pos[i, 1], pos[i, 2], vbar, width)
            force[i, 0] += lam_f * law_stokes(ux - vel[i, 0], a, viscosity)
            force[i, 1] += lam_f * law_stokes(-vel[i, 1], a, viscosity)
            force[i, 2] += lam_f * law_stokes(-vel[i, 2], a, viscosity)
            torque[i, 0] += lam_m * law_rot_drag(-om[i, 0], a, viscosity)
            torque[i, 1] += lam_m * law_rot_drag(wy - om[i, 1], a, viscosity)
            torque[i, 2] += lam_m * law_rot_drag(wz - om[i, 2], a, viscosity)
        if do_grav:
            e = 0.0
            for k in range(3):
                fg = law_weight((4.0 / 3.0) * np.pi * a * a * a, density[i], rho_f, g[k])
                force[i, k] += fg
                e -= fg * pos[i, k]
            e_grav[i] = e



# ---------------------------------------------------------------------------------------
# Integrator updates (twins of the NumPy code in mrinav.dem.integrators)
# ---------------------------------------------------------------------------------------


@dual(min_items=5000)
def overdamped_update(pos, force, torque, rad, viscosity, lam_f, lam_m, flow_code, vbar,
                       width, dt, dim2, noise_v, noise_w, x_out, v_out, w_out):
    """``v = u + F/γ + noise_v/√γ``, ``ω = Ω0 + T/γ_r + noise_w/√γ_r``, ``x ← x + v dt``.

    ``noise_*`` [N, 3] are ``√(2 k_B T/dt)·N(0,1)`` draws (or [0, 3] for none).
    """
    has_noise = noise_v.shape[0] > 0
    for i in prange(pos.shape[0]):
        a = rad[i]
        gam = lam_f * law_stokes(1.0, a, viscosity)
        gam_r = lam_m * law_rot_drag(1.0, a, viscosity)
        ux, wy, wz = local_flow(flow_code, pos[i, 1], pos[i, 2], vbar, width)
        vx = ux + force[i, 0] / gam
        vy = force[i, 1] / gam
        vz = force[i, 2] / gam
        wx = torque[i, 0] / gam_r
        wy = wy + torque[i, 1] / gam_r
        wz = wz + torque[i, 2] / gam_r
        if has_noise:
            sg = 1.0 / math.sqrt(gam)
            sr = 1.0 / math.sqrt(gam_r)
            vx += noise_v[i, 0] * sg
            vy += noise_v[i, 1] * sg
            vz += noise_v[i, 2] * sg
            wx += noise_w[i, 0] * sr
            wy += noise_w[i, 1] * sr
            wz += noise_w[i, 2] * sr
        store_update(i, pos, vx, vy, vz, wx, wy, wz, dt, dim2, x_out, v_out, w_out)


@dual(min_items=5000)
def drag_exact_update(pos, vel, om, force, torque, rad, mass, inertia, viscosity, lam_f,
                       lam_m, flow_code, vbar, width, dt, dim2, x_out, v_out, w_out):
    """Drag-exact Newton–Euler step: ``v ← E v + (1 − E)(u + F/γ)``, ``E = exp(−dt γ/m)``,
    ``ω ← E_r ω + (1 − E_r)(Ω0 + T/γ_r)``, ``E_r = exp(−dt γ_r/I)``, then ``x ← x + v dt``.

    ``force``/``torque`` are all forces but the Stokes drag (which is integrated exactly);
    twin: the NumPy branch of :class:`mrinav.dem.integrators.DragExact`.
    """
    for i in prange(pos.shape[0]):
        a = rad[i]
        gam = lam_f * law_stokes(1.0, a, viscosity)
        gam_r = lam_m * law_rot_drag(1.0, a, viscosity)
        e = law_drag_decay(dt, mass[i] / gam)
        er = law_drag_decay(dt, inertia[i] / gam_r)
        ux, wy, wz = local_flow(flow_code, pos[i, 1], pos[i, 2], vbar, width)
        vx = law_drag_exact_v(vel[i, 0], ux + force[i, 0] / gam, e)
        vy = law_drag_exact_v(vel[i, 1], force[i, 1] / gam, e)
        vz = law_drag_exact_v(vel[i, 2], force[i, 2] / gam, e)
        wx = law_drag_exact_v(om[i, 0], torque[i, 0] / gam_r, er)
        wy = law_drag_exact_v(om[i, 1], wy + torque[i, 1] / gam_r, er)
        wz = law_drag_exact_v(om[i, 2], wz + torque[i, 2] / gam_r, er)
        store_update(i, pos, vx, vy, vz, wx, wy, wz, dt, dim2, x_out, v_out, w_out)


# numba keys a cached kernel on this file only; the laws and helpers compiled into these
# kernels live in other modules, so drop the cache when any of them changes


refresh_cache(globals(), ("mrinav.laws", "mrinav.jit", "mrinav.dem.compiled_laws"))
