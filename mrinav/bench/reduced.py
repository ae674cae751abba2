"""The reduced navigated body against the DEM simulator over one vessel segment.

Two comparisons run the same body, flow and constant gradient in both codes:

:func:`compare_reduced_body` — a single composite sphere:

- **simulator**: the DEM engine (:mod:`mrinav.dem`, ``Overdamped`` integrator, NumPy
  backend) with its sphere in a 3-D Poiseuille pipe, saturated moment along B0 = 3 T ẑ and
  a uniform gradient ``∂Bz/∂y = G`` (``F = (m·∇)B``);
- **reduced**: :func:`mrinav.nav.dynamics._substep_ref` (the navigation's body model) in a
  one-segment tree of the same pipe, (a) with the terms the DEM has (Stokes drag on the
  centre's flow velocity, no wall hindrance, no Faxén term: ``matched``) and (b) as the
  navigation environments run it (KDF wall factor, Faxén correction, finite-Re drag:
  ``navigation``).

:func:`compare_reduced_agglomerate` — a multi-sphere agglomerate (a compact 13-sphere
cluster or a 5-sphere chain along B0):

- **simulator**: the agglomerate's spheres under :class:`mrinav.dem.rigid.RigidOverdamped`
  (the DEM's per-sphere gradient forces, the flow sampled at every sphere, the spheres'
  hydrodynamic interaction by Rotne–Prager–Yamakawa mobilities; the body moves rigidly, so
  the step is not limited by the stiffness of its internal bonds);
- **reduced**: one body from :func:`mrinav.nav.bridge.body_from_agglomerate` (summed magnetic
  volume; the rigid body's RPY radius and its drag factors along and across B0) in the
  navigation's body step, ``matched`` and ``navigation`` as above; for comparison the same
  body with isotropic drag (``isotropic``, when the body is anisotropic) and with
  Kirkwood–Riseman's pre-averaged radius (``kirkwood``).

The agglomerate comparison tests the reduction itself: one body's drag against the full
sphere-by-sphere hydrodynamics, and the flow sampled at one point against every sphere.

Gravity is off in both runs and the gradient keeps the body away from the wall, so neither
model's wall contact enters (the DEM run has no wall term; a run stops with an error if the
body comes within its own size of the wall).

Metrics: the lateral displacement at the segment end, the transit time, the largest lateral
offset between the two paths at equal axial position (``max_path_offset``: the paths as
curves) and the largest distance between the two trajectories at equal times
(``max_path_deviation``; it also counts axial lag, so a 0.1 % difference in axial speed
over a 10 mm segment is 10 µm, several % of a sub-millimetre lateral displacement), each
relative to the simulator's lateral displacement. ``within_5_percent``: the lateral
displacement, the transit time and the path offset each agree within 5 %.
"""

from __future__ import annotations

import math
import time

import numpy as np

from mrinav import laws
from mrinav.constants import BLOOD, COMPOSITE_50
from mrinav.dem import Flow, Particles, Physics, State, Walls
from mrinav.dem.guard import stable_step
from mrinav.dem.integrators import Overdamped
from mrinav.dem.rigid import RigidOverdamped
from mrinav.nav import vessels
from mrinav.nav.body import single_bead
from mrinav.nav.bridge import body_from_agglomerate
from mrinav.nav.dynamics import _substep_ref, body_params, motion_plan
from mrinav.nav.scanner import scanner as make_scanner


def compare_reduced_body(radius: float = 50e-6, pipe_diameter: float = 1e-3, length: float = 10e-3,
                         mean_speed: float = 5e-3, gradient: float = 0.005, start_offset: float = -0.3e-3,
                         steps_per_second: int = 4000, progress=print) -> dict:
    """Run both models over one segment; returns the JSON-ready comparison (SI units)."""
    t_wall = time.perf_counter()
    R = 0.5 * pipe_diameter
    # --- simulator -------------------------------------------------------------------
    part = Particles.from_material(np.array([radius]), COMPOSITE_50)
    ph = _pipe_physics(gradient, mean_speed, pipe_diameter)
    dt_guard = min(stable_step(part, ph, "overdamped").values())
    dt = min(dt_guard, 1.0 / steps_per_second)
    t_end = 2.0 * length / mean_speed
    st = State.at_rest(np.array([[0.0, start_offset, 0.0]]))
    integ = Overdamped(backend="numpy")
    dem_t, dem_p = [0.0], [st.positions[0].copy()]
    while st.positions[0, 0] < length and st.t < t_end:
        st = integ.step(st, part, ph, dt)
        dem_t.append(st.t)
        dem_p.append(st.positions[0].copy())
    dem_t, dem_p = np.array(dem_t), np.array(dem_p)
    if np.max(np.hypot(dem_p[:, 1], dem_p[:, 2])) > R - radius:
        raise RuntimeError("compare_reduced_body: the sphere reached the wall; lower the gradient")

    out = {"body": {"kind": "single composite_50 sphere", "radius_m": radius},
           "pipe_diameter_m": pipe_diameter, "segment_length_m": length, "mean_speed_m_s": mean_speed,
           "gradient_T_per_m": gradient, "dt_s": dt, "dt_guard_s": dt_guard,
           "simulator": {"transit_time_s": float(dem_t[-1]), "lateral_displacement_m":
                         float(dem_p[-1, 1] - dem_p[0, 1]), "steps": len(dem_t) - 1}}
    out.update(_reduced_variants(single_bead(radius, COMPOSITE_50), dem_t, dem_p, start_offset, pipe_diameter,
                                 length, mean_speed, gradient, dt, t_end, progress, "reduced body"))
    out["wall_s"] = time.perf_counter() - t_wall
    out["target"] = "within 5 % over a segment"
    out["within_target_matched"] = bool(out["matched"]["within_5_percent"])
    return out


def _pipe_physics(gradient, mean_speed, pipe_diameter, terms=("field",)):
    """DEM physics of the comparisons: B0 = 3 T ẑ, ``∂Bz/∂y = ∂By/∂z = G`` (curl-free),
    Poiseuille pipe flow along x, the force terms ``terms`` (no walls, no gravity); blood, as
    the navigation's default fluid."""
    grad = np.zeros((3, 3))
    grad[2, 1] = gradient
    grad[1, 2] = gradient
    return Physics(dim=3, B0=(0.0, 0.0, 3.0), gradient=grad, viscosity=BLOOD.viscosity, fluid_density=BLOOD.density,
                   flow=Flow(kind="poiseuille", mean_speed=mean_speed, width=pipe_diameter),
                   walls=Walls(kind="none"), terms=frozenset(terms), magnetization="saturated")


#: Agglomerate shapes of :func:`agglomerate_shape`.
SHAPES = ("compact13", "chain5")


def agglomerate_shape(kind: str, a: float) -> np.ndarray:
    """Sphere centres [n, 3] m of a rigid agglomerate of touching spheres of radius ``a``.

    ``compact13``: a centre sphere and its 12 face-centred-cubic neighbours (a cuboctahedron,
    the most compact 13-sphere cluster); ``chain5``: five spheres in a straight line along
    B0 (ẑ), the structure the field assembles.
    """
    if kind == "compact13":
        nb = [(x, y, 0.0) for x in (-1, 1) for y in (-1, 1)] + [(x, 0.0, z) for x in (-1, 1) for z in (-1, 1)] \
            + [(0.0, y, z) for y in (-1, 1) for z in (-1, 1)]
        return np.vstack([[0.0, 0.0, 0.0], np.array(nb, float) * (2.0 * a / math.sqrt(2.0))])
    if kind == "chain5":
        return np.array([[0.0, 0.0, (k - 2) * 2.0 * a] for k in range(5)])
    raise ValueError(f"shape = {kind!r}: allowed one of {', '.join(SHAPES)}")


def compare_reduced_agglomerate(shape: str = "compact13", sphere_radius: float = 10e-6,
                                pipe_diameter: float = 1e-3, length: float = 10e-3, mean_speed: float = 5e-3,
                                gradient: float | None = None, start_offset: float = -0.3e-3,
                                lateral_target: float = 0.4e-3, steps_per_second: int = 4000,
                                hydrodynamics: str = "rpy", progress=print) -> dict:
    """A multi-sphere agglomerate: rigid DEM body against the reduced body (module docstring).

    Parameters
    ----------
    shape : one of :data:`SHAPES`
    sphere_radius : m — radius of the agglomerate's composite spheres.
    gradient : T/m or None — lateral gradient ∂Bz/∂y; None: the value whose Stokes estimate
        (the body's RPY radius) drifts it by ``lateral_target`` [m] over the mean transit.
    hydrodynamics : "rpy" or "free" — the simulator's sphere mobility
        (:class:`mrinav.dem.rigid.RigidOverdamped`).

    Returns the JSON-ready comparison (SI units), keys as :func:`compare_reduced_body` plus
    the body's properties.
    """
    t_wall = time.perf_counter()
    R = 0.5 * pipe_diameter
    local = agglomerate_shape(shape, sphere_radius)
    n = len(local)
    part = Particles.from_material(np.full(n, sphere_radius), COMPOSITE_50)
    vm = part.magnetic_volume
    b = body_from_agglomerate(local, part.radius, vm, COMPOSITE_50, name=f"{shape} of {n} spheres",
                              hydrodynamics="rpy", field_direction=(0.0, 0.0, 1.0))
    b_iso = body_from_agglomerate(local, part.radius, vm, COMPOSITE_50, name=f"{shape} of {n} spheres",
                                  hydrodynamics="rpy")
    b_kr = body_from_agglomerate(local, part.radius, vm, COMPOSITE_50, name=f"{shape} of {n} spheres",
                                 hydrodynamics="kirkwood")
    if gradient is None:   # the force that drifts the body by lateral_target over the mean transit
        force = laws.stokes_drag(lateral_target / (length / mean_speed), b.hydrodynamic_radius, BLOOD.viscosity)
        gradient = force / b.moment
    # The field term only: the spheres' dipole forces on each other cancel in the body's force
    # and their torque (shape anisotropy, keeping chains along B0) makes the rotation stiff
    # (~10 µs), which this step does not resolve; by symmetry neither shape turns here (the
    # chain along B0 spins about its own axis, the cuboctahedron's mobility is isotropic).
    ph = _pipe_physics(gradient, mean_speed, pipe_diameter)
    extent = float(np.max(np.linalg.norm(local, axis=1))) + sphere_radius
    dt = 1.0 / steps_per_second
    t_end = 2.0 * length / mean_speed
    centre0 = np.array([0.0, start_offset, 0.0])
    st = State.at_rest(local + centre0)
    integ = RigidOverdamped(bodies=np.zeros(n, np.int64), hydrodynamics=hydrodynamics, backend="numpy")
    vol = part.radius ** 3

    def centre(s):
        return (vol[:, None] * s.positions).sum(axis=0) / vol.sum()

    dem_t, dem_p = [0.0], [centre(st)]
    bond0 = np.linalg.norm(st.positions[:, None] - st.positions[None], axis=2)
    while dem_p[-1][0] < length and st.t < t_end:
        st = integ.step(st, part, ph, dt)
        dem_t.append(st.t)
        dem_p.append(centre(st))
    dem_t, dem_p = np.array(dem_t), np.array(dem_p)
    if np.max(np.hypot(dem_p[:, 1], dem_p[:, 2])) > R - extent:
        raise RuntimeError("compare_reduced_agglomerate: the body reached the wall; lower the gradient")
    bond_drift = float(np.abs(np.linalg.norm(st.positions[:, None] - st.positions[None], axis=2) - bond0).max())
    # orientation change: the largest angle a sphere's offset from the centre turned through
    r0, r1 = local - local.mean(axis=0), st.positions - st.positions.mean(axis=0)
    nz = np.linalg.norm(r0, axis=1) > 1e-6 * sphere_radius   # the centre sphere has no direction
    cosang = (r0[nz] * r1[nz]).sum(axis=1) / (np.linalg.norm(r0[nz], axis=1) * np.linalg.norm(r1[nz], axis=1))
    turned = float(np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0))).max()) if nz.any() else 0.0
    rg = float(np.sqrt(((local - local.mean(axis=0)) ** 2).sum(axis=1).mean()))
    out = {"body": {"kind": f"{shape}: {n} touching composite_50 spheres, rigid", "sphere_radius_m": sphere_radius,
                    "n_spheres": n, "hydrodynamic_radius_m": b.hydrodynamic_radius,
                    "hydrodynamic_radius_source": "rigid-body RPY, body_from_agglomerate(hydrodynamics='rpy')",
                    "hydrodynamic_radius_kirkwood_m": b_kr.hydrodynamic_radius,
                    "magnetic_volume_m3": b.magnetic_volume, "extent_m": extent, "centre_rms_radius_m": rg},
           "simulator_model": f"mrinav.dem.rigid.RigidOverdamped, hydrodynamics = {hydrodynamics}",
           "pipe_diameter_m": pipe_diameter, "segment_length_m": length, "mean_speed_m_s": mean_speed,
           "gradient_T_per_m": gradient, "dt_s": dt,
           "simulator": {"transit_time_s": float(dem_t[-1]), "lateral_displacement_m":
                         float(dem_p[-1, 1] - dem_p[0, 1]), "steps": len(dem_t) - 1,
                         "bond_length_drift_m": bond_drift, "largest_turn_of_a_sphere_offset_deg": turned}}
    out.update(_reduced_variants(b, dem_t, dem_p, start_offset, pipe_diameter, length, mean_speed, gradient, dt,
                                 t_end, progress, f"reduced {shape}"))
    kr = _reduced_variants(b_kr, dem_t, dem_p, start_offset, pipe_diameter, length, mean_speed, gradient, dt,
                           t_end, progress, f"reduced {shape}, Kirkwood radius")
    out["kirkwood"] = kr
    out["body"]["drag_along_field"] = b.drag_along_field
    out["body"]["drag_across_field"] = b.drag_across_field
    if b.drag_along_field != b.drag_across_field:
        out["isotropic"] = _reduced_variants(b_iso, dem_t, dem_p, start_offset, pipe_diameter, length, mean_speed,
                                             gradient, dt, t_end, progress, f"reduced {shape}, isotropic drag")
    out["wall_s"] = time.perf_counter() - t_wall
    out["target"] = "within 5 % over a segment"
    out["within_target_matched"] = bool(out["matched"]["within_5_percent"])
    return out


def _reduced_variants(b, dem_t, dem_p, start_offset, pipe_diameter, length, mean_speed, gradient, dt, t_end,
                      progress, label) -> dict:
    """Run the navigation's body step for body ``b`` (matched and navigation variants) in a
    one-segment pipe and compare with the simulator trajectory ``(dem_t, dem_p)``."""
    R = 0.5 * pipe_diameter
    tree = vessels.murray_tree(0, R, length, dim=3)
    flow = vessels.solve_flow(tree, inlet_flow=mean_speed * math.pi * R * R)
    tr = vessels.tree_arrays(tree, flow)
    bodies = body_params([b])
    bodies = bodies._replace(buoyant_mass=np.zeros(1))   # gravity off, as in the simulator run
    base = motion_plan([b], tree, flow, make_scanner("clinical"), inertial=False)["phys"]
    # matched: finite-Re drag off (the DEM drag is Stokes), wall factor off, Faxén off
    variants = {"matched": base._replace(finite_re=False, wall=False, faxen=False), "navigation": base}
    g = np.array([[0.0, gradient, 0.0]])
    out = {}
    for name, phys in variants.items():
        pos = np.array([[[0.0, start_offset, 0.0]]])
        vel = np.zeros_like(pos)
        seg = np.zeros((1, 1), np.int64)
        status = np.zeros((1, 1), np.int64)
        ts, ps = [0.0], [pos[0, 0].copy()]
        t = 0.0
        while pos[0, 0, 0] < length and t < t_end and status[0, 0] == 0:
            pos, vel, seg, status = _substep_ref(pos, vel, seg, status, g, np.array([t + 0.5 * dt]), dt, tr, bodies,
                                                 phys, None, np.zeros(3), np.array([0.0, 0.0, 1.0]))
            t += dt
            ts.append(t)
            ps.append(pos[0, 0].copy())
        ts, ps = np.array(ts), np.array(ps)
        k = min(len(ts), len(dem_t))
        dev = np.linalg.norm(ps[:k] - dem_p[:k], axis=1)
        lat_dem = dem_p[-1, 1] - dem_p[0, 1]
        lat_red = ps[-1, 1] - ps[0, 1]
        # the paths as curves: lateral offset at equal axial position (both x increase monotonically)
        xs = np.linspace(0.0, min(ps[-1, 0], dem_p[-1, 0], length), 200)
        geo = np.hypot(np.interp(xs, ps[:, 0], ps[:, 1]) - np.interp(xs, dem_p[:, 0], dem_p[:, 1]),
                       np.interp(xs, ps[:, 0], ps[:, 2]) - np.interp(xs, dem_p[:, 0], dem_p[:, 2]))
        out[name] = {"transit_time_s": float(ts[-1]), "lateral_displacement_m": float(lat_red),
                     "lateral_displacement_rel_error": float(abs(lat_red - lat_dem) / abs(lat_dem)),
                     "transit_time_rel_error": float(abs(ts[-1] - dem_t[-1]) / dem_t[-1]),
                     "max_path_deviation_m": float(dev.max()),
                     "max_path_deviation_rel_lateral": float(dev.max() / abs(lat_dem)),
                     "max_path_deviation_rel_length": float(dev.max() / length),
                     "max_path_offset_m": float(geo.max()),
                     "max_path_offset_rel_lateral": float(geo.max() / abs(lat_dem))}
        r = out[name]
        r["within_5_percent"] = bool(max(r["lateral_displacement_rel_error"], r["transit_time_rel_error"],
                                         r["max_path_offset_rel_lateral"]) < 0.05)
        progress(f"{label} ({name}) vs DEM over one segment: lateral displacement error "
                 f"{100 * r['lateral_displacement_rel_error']:.2f} %, transit time error "
                 f"{100 * r['transit_time_rel_error']:.2f} %, path offset at equal axial position "
                 f"{100 * r['max_path_offset_rel_lateral']:.2f} % and at equal time "
                 f"{100 * r['max_path_deviation_rel_lateral']:.2f} % of the lateral displacement")
    return out
