"""The reduced navigated body against the DEM simulator over one vessel segment.

:func:`compare_reduced_body` runs the same body, flow and constant gradient twice:

- **simulator**: the DEM engine (:mod:`mrinav.dem`, ``Overdamped`` integrator, NumPy
  backend) with its sphere in a 3-D Poiseuille pipe, saturated moment along B0 = 3 T ẑ and
  a uniform gradient ``∂Bz/∂y = G`` (``F = (m·∇)B``);
- **reduced**: :func:`mrinav.body._substep_ref` (the navigation's body model) in a
  one-segment tree of the same pipe, (a) with the terms the DEM has (Stokes drag on the
  centre's flow velocity, no wall hindrance, no Faxén term: ``matched``) and (b) as the
  navigation environments run it (KDF wall factor, Faxén correction, finite-Re drag:
  ``navigation``).

The body is a single composite sphere: a multi-sphere DEM agglomerate is held together by
dipole forces whose stiffness limits the explicit DEM step to ~1e-7 s (``mrinav.dem.guard``),
i.e. millions of steps for one segment transit (about 1 s), which this benchmark does not
afford; see the report. Gravity is off in both runs and the gradient keeps the sphere
away from the wall, so neither model's wall contact enters (the DEM run has no wall term;
the run stops with an error if the sphere comes within one radius of the wall).

Metrics: the lateral displacement at the segment end, the transit time, and the largest
distance between the two trajectories at equal times, relative to the lateral displacement.
"""

from __future__ import annotations

import math
import time

import numpy as np


def compare_reduced_body(radius: float = 50e-6, pipe_diameter: float = 1e-3, length: float = 10e-3,
                         mean_speed: float = 5e-3, gradient: float = 0.005, start_offset: float = -0.3e-3,
                         steps_per_second: int = 4000, progress=print) -> dict:
    """Run both models over one segment; returns the JSON-ready comparison (SI units)."""
    from . import vessels
    from .body import _substep_ref, body_params, plan, single_bead
    from .constants import COMPOSITE_50
    from .dem import Flow, Particles, Physics, State, Walls
    from .dem.guard import stable_step
    from .dem.integrators import Overdamped
    from .mri import scanner as make_scanner

    t_wall = time.perf_counter()
    R = 0.5 * pipe_diameter
    # --- simulator -------------------------------------------------------------------
    part = Particles.from_material(np.array([radius]), COMPOSITE_50)
    grad = np.zeros((3, 3))
    grad[2, 1] = gradient
    grad[1, 2] = gradient       # curl-free field: ∂By/∂z = ∂Bz/∂y
    ph = Physics(dim=3, B0=(0.0, 0.0, 3.0), gradient=grad,
                 flow=Flow(kind="poiseuille", mean_speed=mean_speed, width=pipe_diameter),
                 walls=Walls(kind="none"), terms=frozenset({"field"}),
                 magnetization="saturated")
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

    # --- reduced body ------------------------------------------------------------------
    tree = vessels.murray_tree(0, R, length, dim=3)
    flow = vessels.solve_flow(tree, inlet_flow=mean_speed * math.pi * R * R)
    ta = vessels.tree_arrays(tree, flow)
    tr = (ta["starts"], ta["directions"], ta["lengths"], ta["radii"], ta["mean_speeds"], ta["children"],
          ta["parent"], ta["div_normal"], ta["div_offset"])
    b = single_bead(radius, COMPOSITE_50)
    bodyp = body_params([b])
    bodyp[0, 2] = 0.0                     # gravity off, as in the simulator run
    base = plan([b], tree, flow, make_scanner("clinical"), inertial=False)["phys"]
    variants = {"matched": base.copy(), "navigation": base.copy()}
    variants["matched"][5] = 0.0          # finite-Re drag off (the DEM drag is Stokes)
    variants["matched"][6] = 0.0          # wall factor off
    variants["matched"][7] = 0.0          # Faxén off
    g = np.array([[0.0, gradient, 0.0]])
    out = {"body": {"kind": "single composite_50 sphere", "radius_m": radius},
           "pipe_diameter_m": pipe_diameter, "segment_length_m": length, "mean_speed_m_s": mean_speed,
           "gradient_T_per_m": gradient, "dt_s": dt, "dt_guard_s": dt_guard,
           "simulator": {"transit_time_s": float(dem_t[-1]), "lateral_displacement_m":
                         float(dem_p[-1, 1] - dem_p[0, 1]), "steps": len(dem_t) - 1}}
    for name, phys in variants.items():
        pos = np.array([[[0.0, start_offset, 0.0]]])
        vel = np.zeros_like(pos)
        seg = np.zeros((1, 1), np.int64)
        status = np.zeros((1, 1), np.int64)
        ts, ps = [0.0], [pos[0, 0].copy()]
        t = 0.0
        while pos[0, 0, 0] < length and t < t_end and status[0, 0] == 0:
            pos, vel, seg, status = _substep_ref(pos, vel, seg, status, g, np.array([t + 0.5 * dt]), dt, tr, bodyp,
                                                 phys, np.zeros(3), np.array([0.0, 0.0, 1.0]))
            t += dt
            ts.append(t)
            ps.append(pos[0, 0].copy())
        ts, ps = np.array(ts), np.array(ps)
        k = min(len(ts), len(dem_t))
        dev = np.linalg.norm(ps[:k] - dem_p[:k], axis=1)
        lat_dem = dem_p[-1, 1] - dem_p[0, 1]
        lat_red = ps[-1, 1] - ps[0, 1]
        out[name] = {"transit_time_s": float(ts[-1]), "lateral_displacement_m": float(lat_red),
                     "lateral_displacement_rel_error": float(abs(lat_red - lat_dem) / abs(lat_dem)),
                     "transit_time_rel_error": float(abs(ts[-1] - dem_t[-1]) / dem_t[-1]),
                     "max_path_deviation_m": float(dev.max()),
                     "max_path_deviation_rel_lateral": float(dev.max() / abs(lat_dem)),
                     "max_path_deviation_rel_length": float(dev.max() / length)}
        progress(f"reduced body ({name}) vs DEM over one segment: lateral displacement error "
                 f"{100 * out[name]['lateral_displacement_rel_error']:.2f} %, transit time error "
                 f"{100 * out[name]['transit_time_rel_error']:.2f} %, largest path deviation "
                 f"{100 * out[name]['max_path_deviation_rel_lateral']:.2f} % of the lateral displacement")
    out["wall_s"] = time.perf_counter() - t_wall
    out["target"] = "within 5 % over a segment"
    out["within_target_matched"] = bool(out["matched"]["max_path_deviation_rel_lateral"] < 0.05)
    return out
