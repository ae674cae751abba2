"""The laws of :mod:`mrinav.laws` compiled once with the simulator's jit options.

The DEM kernels (:mod:`mrinav.dem.kernels_magnetic`, :mod:`mrinav.dem.kernels_pairs`,
:mod:`mrinav.dem.kernels_contacts`, :mod:`mrinav.dem.kernels_body`) call these; the NumPy
reference (:mod:`mrinav.dem.forces_ref`) calls the same Python functions, so no formula is
written twice.
"""

from __future__ import annotations

from mrinav import laws
from mrinav.jit import jit

dip_force = jit(laws.dipole_force_coeffs)
dip_field = jit(laws.dipole_field_coeffs)
dip_energy = jit(laws.dipole_pair_energy)
vdw_force = jit(laws.vdw_sphere_force)
vdw_energy = jit(laws.vdw_sphere_energy)
eff_modulus = jit(laws.effective_modulus)
wall_modulus = jit(laws.wall_effective_modulus)
eff_radius = jit(laws.effective_radius)
hertz_k = jit(laws.hertz_stiffness)
hertz_lin = jit(laws.hertz_contact_stiffness)
hertz_u = jit(laws.hertz_energy)
damp = jit(laws.contact_damping_coefficient)
normal_force = jit(laws.normal_contact_force)
tang_force = jit(laws.tangential_spring_force)
coulomb = jit(laws.coulomb_scale)
stokes = jit(laws.stokes_drag)
rot_drag = jit(laws.rotational_drag)
weight = jit(laws.buoyant_weight)
chan_u = jit(laws.poiseuille_channel_speed)
chan_w = jit(laws.poiseuille_channel_spin)
pipe_u = jit(laws.poiseuille_pipe_speed)
pipe_w = jit(laws.poiseuille_pipe_spin)
sat_scale = jit(laws.saturation_scale)
drag_decay = jit(laws.drag_decay_factor)
drag_exact_v = jit(laws.drag_exact_velocity)
pulsatile = jit(laws.pulsatile_mean_speed)
shear_u = jit(laws.simple_shear_speed)
shear_w = jit(laws.simple_shear_spin)
extension_u = jit(laws.planar_extension_velocity)

__all__ = ["dip_force", "dip_field", "dip_energy", "vdw_force", "vdw_energy", "eff_modulus", "wall_modulus", "eff_radius", "hertz_k", "hertz_lin", "hertz_u", "damp", "normal_force", "tang_force", "coulomb", "stokes", "rot_drag", "weight", "chan_u", "chan_w", "pipe_u", "pipe_w", "sat_scale", "drag_decay", "drag_exact_v", "pulsatile", "shear_u", "shear_w",
           "extension_u"]
