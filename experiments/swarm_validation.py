"""Merge and break of the navigation model (mrinav.nav.swarm) against the simulator (mrinav.dem).

1. **Merge.** Two rigid agglomerates (each a cuboctahedron of 13 touching composite_50 spheres
   of radius 10 µm, saturated along B0 = ẑ) start head to tail on the B0 axis at a centre
   distance ``d0`` in still blood; they attract and meet.
   - Simulator: :class:`mrinav.dem.rigid.RigidOverdamped` (RPY hydrodynamics inside each
     body; dipole forces between every pair of spheres of the two bodies; no walls, no flow,
     no gravity), adaptive step (each step moves the bodies by ≤ 1 % of the gap); merged at
     the first contact (surface gap of two spheres of different bodies ≤ 0.02 a).
   - Navigation model: the two units as the swarm model carries them (summed moment at the
     centre, the cluster's rigid-body RPY radius :func:`mrinav.nav.bridge.body_from_agglomerate`),
     moved by :func:`mrinav.nav.swarm.pair_drift` (the swarm step's pair drift; without
     gradient and flow it is the whole motion) in windows of 1/2000 of the DEM's merge time;
     merged when the kernel merges them.
   Compared: the merge time and the centre distance at the merge (target: within 10 %).
2. **Break in shear.** A chain of n spheres in simple shear (field along the velocity
   gradient) at 0.9 and 1.1 × the law's critical Mason number (``laws.CHAIN_BREAKUP_SHEAR``),
   in the simulator (:func:`mrinav.aggregation.breakup_run`, beads of 100 nm and spheres of
   the swarm units' 50 µm radius) and by the swarm model's criterion
   (:func:`mrinav.nav.swarm.break_criterion` at the same Mason number): held below, broken
   above, in both.

``python experiments/swarm_validation.py [--json PATH] [--fig PATH] [--quick]``; the fast test
is tests/test_swarm_validation.py.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def dem_merge(d0_over_a: float = 8.0, sphere_radius: float = 10e-6, gap_tol: float = 0.02, shape="compact13"):
    """The simulator's run: returns dict with the time history and the merge."""
    from mrinav.bench.reduced import agglomerate_shape
    from mrinav.constants import BLOOD, COMPOSITE_50
    from mrinav.dem import Flow, Particles, Physics, State, Walls
    from mrinav.dem.rigid import RigidOverdamped
    from mrinav.nav.bridge import body_from_agglomerate

    local = agglomerate_shape(shape, sphere_radius)
    n = len(local)
    part1 = Particles.from_material(np.full(n, sphere_radius), COMPOSITE_50)
    unit = body_from_agglomerate(local, part1.radius, part1.magnetic_volume, COMPOSITE_50, hydrodynamics="rpy",
                                 field_direction=(0.0, 0.0, 1.0))
    a_u = unit.hydrodynamic_radius
    d0 = d0_over_a * a_u
    pos = np.vstack([local + [0.0, 0.0, -0.5 * d0], local + [0.0, 0.0, 0.5 * d0]])
    part = Particles.from_material(np.full(2 * n, sphere_radius), COMPOSITE_50)
    ph = Physics(dim=3, B0=(0.0, 0.0, 3.0), viscosity=BLOOD.viscosity, fluid_density=BLOOD.density,
                 flow=Flow(kind="none"), walls=Walls(kind="none"), terms=frozenset({"dipole"}),
                 magnetization="saturated")
    labels = np.repeat([0, 1], n)
    integ = RigidOverdamped(bodies=labels, hydrodynamics="rpy", backend="numpy", max_rotation=0.5)
    st = State.at_rest(pos)

    def centres(s):
        return s.positions[:n].mean(axis=0), s.positions[n:].mean(axis=0)

    def min_gap(s):
        d = np.linalg.norm(s.positions[:n, None] - s.positions[None, n:], axis=2)
        return float(d.min() - 2.0 * sphere_radius)

    # first step size from the point-dipole estimate: ≤ 1 % of the gap per step
    m = unit.moment
    f0 = 6.0 * 1e-7 * m * m / d0**4
    v0 = 2.0 * f0 / (6.0 * math.pi * BLOOD.viscosity * a_u)
    dt = 0.01 * (d0 - 2 * a_u) / v0
    ts, ds = [0.0], [d0]
    t0 = time.process_time()
    prev = d0
    steps = 0
    while True:
        gap = min_gap(st)
        if gap <= gap_tol * sphere_radius:
            break
        st = integ.step(st, part, ph, dt)
        steps += 1
        c1, c2 = centres(st)
        d = float(np.linalg.norm(c2 - c1))
        ts.append(st.t)
        ds.append(d)
        speed = max((prev - d) / dt, 1e-30)
        prev = d
        dt = max(min(0.01 * max(min_gap(st), 0.05 * sphere_radius) / speed, 4 * dt), 1e-12)
        if steps > 200000:
            raise RuntimeError("dem_merge: no contact")
    c1, c2 = centres(st)
    return {"unit": {"shape": shape, "n_spheres": n, "sphere_radius_m": sphere_radius,
                     "hydrodynamic_radius_m": a_u, "moment_A_m2": unit.moment},
            "d0_m": d0, "merge_time_s": float(st.t), "merge_distance_m": float(np.linalg.norm(c2 - c1)),
            "steps": steps, "cpu_s": time.process_time() - t0, "t_s": ts, "d_m": ds, "gap_tol_a": gap_tol}


def nav_merge(unit_radius: float, moment: float, d0: float, t_ref: float, windows: int = 2000):
    """The navigation model's run (the swarm kernels) of the same two bodies."""
    from mrinav.constants import BLOOD
    from mrinav.nav import vessels
    from mrinav.nav.body import Body
    from mrinav.nav.dynamics import Phys
    from mrinav.nav.swarm import DEAD, SwarmOptions, new_swarm_state, pair_drift, swarm_params, swarm_reset
    from mrinav.envs._core import new_state

    vs = 4.0 / 3.0 * math.pi * unit_radius**3
    unit = Body(name="compact13", hydrodynamic_radius=unit_radius, solid_volume=vs, magnetic_volume=moment / 4.8e5,
                saturation_magnetization=4.8e5)
    tree = vessels.y_bifurcation(2e-3, 20e-3, dim=3, name="wide")
    flow = vessels.solve_flow(tree, inlet_flow=1e-12)
    ta = vessels.tree_arrays(tree, flow)
    phys = Phys(viscosity=BLOOD.viscosity, fluid_density=BLOOD.density, pulsatility=0.0, frequency=1.0,
                inertial=False, finite_re=False, wall=False, faxen=False, pipe=True, dipole_cutoff=0.0)
    sw = swarm_params(SwarmOptions(breakup=False), unit, 2, ta.radii, BLOOD.viscosity, BLOOD, dipole_cutoff=np.inf)
    st = new_state(1, 3, 2, 0, False)
    ss = new_swarm_state(1, 2, ta.radii.shape[0], sw.k_wtab.shape[2])
    swarm_reset(np.ones(1, dtype=np.bool_), sw, ss)
    root = int(tree.root)
    centre = ta.starts[root] + 10e-3 * ta.dirs[root]
    st.pos[0, 0] = centre - [0.0, 0.0, 0.5 * d0]
    st.pos[0, 1] = centre + [0.0, 0.0, 0.5 * d0]
    st.seg[0] = root
    mdir = np.array([0.0, 0.0, 1.0])
    f, v = np.zeros((2, 3)), np.zeros((2, 3))
    w = t_ref / windows
    t, ts, ds = 0.0, [0.0], [d0]
    steps = 0
    t_merge = d_merge = None
    while t < 3 * t_ref:
        before = st.pos[0].copy()
        steps += pair_drift(0, w, sw, ta, phys, mdir, st, ss, f, v)
        t += w
        if st.status[0, 1] == DEAD:
            t_merge = t
            d_merge = float(np.linalg.norm(before[1] - before[0]))   # just before the merge: the bodies' distance
            # the merge distance the kernel tests: the capsule contact 2 a_u (1 + merge_gap) of two units
            break
        ts.append(t)
        ds.append(float(np.linalg.norm(st.pos[0, 1] - st.pos[0, 0])))
    return {"merge_time_s": t_merge, "merge_distance_m": sw.contact, "distance_before_merge_m": d_merge,
            "window_s": w, "drift_steps": steps, "t_s": ts, "d_m": ds}


def breakup_cases(quick: bool = False):
    """Chains in shear at 0.9 and 1.1 × the law, in the DEM and by the swarm criterion."""
    from mrinav import aggregation as ag
    from mrinav import laws
    from mrinav.nav.body import BODIES
    from mrinav.nav.swarm import SwarmOptions, break_criterion, swarm_params

    unit = BODIES["agglomerate_100um"]
    sw = swarm_params(SwarmOptions(), unit, 8, np.array([1e-3]), 3.5e-3)
    t_mag_u = laws.magnetic_time(sw.viscosity, sw.unit_radius, sw.unit_moment)
    rows = []
    ns = (2, 4) if quick else (2, 4, 8)
    radii = (100e-9,) if quick else (100e-9, 50e-6)
    for n in ns:
        mn_c = float(laws.chain_breakup_mason_shear(n))
        for factor in (0.9, 1.1):
            mn = factor * mn_c
            # the swarm criterion: a chain of n units at a position whose shear gives this Mn
            rate = mn / t_mag_u
            R = 1e-3
            xi = 0.5
            vbar = rate / float(laws.poiseuille_pipe_shear_rate(xi, 1.0, 2 * R))
            shear, _ = break_criterion(n, xi * R, xi * R, R, vbar, 1.0, sw, sw.k_radius[n], False, 0.03)
            for radius in radii:
                t = time.process_time()
                r = ag.breakup_run({"n": n, "flow": "shear", "mason": mn, "radius": radius}, seed=0)
                rows.append({"n": n, "factor": factor, "mason": mn, "mason_c_law": mn_c, "dem_radius_m": radius,
                             "dem_broken": bool(r["broken"]), "dem_t_break_tmag": r["t_break_tmag"],
                             "dem_t_run_tmag": r["t_run_tmag"], "nav_broken": bool(shear),
                             "agree": bool(r["broken"]) == bool(shear) == (factor > 1.0),
                             "cpu_s": time.process_time() - t})
                print(f"  chain {n}, {factor} x Mn_c = {mn:.4g}, a = {radius:g} m: DEM "
                      f"{'broke' if r['broken'] else 'held'}, navigation {'breaks' if shear else 'holds'}", flush=True)
    return rows


def figure(res: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    dm, nm = res["merge"]["dem"], res["merge"]["navigation"]
    a = dm["unit"]["hydrodynamic_radius_m"]
    ax.plot(np.array(dm["t_s"]) * 1e3, np.array(dm["d_m"]) / a, label="simulator (rigid DEM, RPY)")
    ax.plot(np.array(nm["t_s"]) * 1e3, np.array(nm["d_m"]) / a, "--", label="navigation model (swarm kernel)")
    ax.plot([dm["merge_time_s"] * 1e3], [dm["merge_distance_m"] / a], "o", color="C0", label="DEM contact")
    ax.plot([nm["merge_time_s"] * 1e3], [nm["merge_distance_m"] / a], "x", color="C1", ms=9, label="navigation merge")
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("centre distance / a_h")
    ax.set_title(f"two 13-sphere agglomerates head to tail: merge time {res['merge']['time_error'] * 100:+.1f} %, "
                 f"distance {res['merge']['distance_error'] * 100:+.1f} %", fontsize=8)
    ax.legend(fontsize=7)
    for r in res["breakup"]:
        x = r["n"] * (1.0 if r["dem_radius_m"] < 1e-6 else 1.06)
        ax2.plot([x], [r["factor"]], "x" if r["dem_broken"] else "o", color="C3" if r["dem_broken"] else "C2",
                 mfc="none", ms=9)
        ax2.plot([x], [r["factor"]], "." , color="k" if r["nav_broken"] else "0.6", ms=4)
    ax2.axhline(1.0, color="0.5", ls=":")
    ax2.set_xscale("log")
    ax2.set_xlabel("chain length n")
    ax2.set_ylabel("Mn / Mn_c (laws.CHAIN_BREAKUP_SHEAR)")
    ax2.set_title("chains in shear: DEM x broke / o held; dot: navigation breaks (black) or holds (grey)",
                  fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=str(ROOT / "experiments" / "swarm_validation.json"))
    ap.add_argument("--fig", default=str(ROOT / "docs" / "figures" / "swarm_validation.png"))
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    print("merge: rigid DEM ...", flush=True)
    dm = dem_merge()
    print(f"  DEM merge at {dm['merge_time_s']:.4g} s, distance {dm['merge_distance_m']:.4g} m "
          f"({dm['steps']} steps, {dm['cpu_s']:.1f} s CPU)", flush=True)
    nm = nav_merge(dm["unit"]["hydrodynamic_radius_m"], dm["unit"]["moment_A_m2"], dm["d0_m"], dm["merge_time_s"])
    te = nm["merge_time_s"] / dm["merge_time_s"] - 1.0
    de = nm["merge_distance_m"] / dm["merge_distance_m"] - 1.0
    print(f"  navigation merge at {nm['merge_time_s']:.4g} s ({te * 100:+.2f} %), distance "
          f"{nm['merge_distance_m']:.4g} m ({de * 100:+.2f} %)", flush=True)
    print("break-up in shear:", flush=True)
    rows = breakup_cases(args.quick)
    res = {"merge": {"dem": dm, "navigation": nm, "time_error": te, "distance_error": de,
                     "within_10_percent": bool(abs(te) <= 0.1 and abs(de) <= 0.1)},
           "breakup": rows, "breakup_all_agree": all(r["agree"] for r in rows)}
    for run in (dm, nm):   # keep ≤ 300 points of each history in the JSON
        step = max(1, len(run["t_s"]) // 300)
        run["t_s"], run["d_m"] = run["t_s"][::step] + run["t_s"][-1:], run["d_m"][::step] + run["d_m"][-1:]
    Path(args.json).write_text(json.dumps(res, indent=1))
    figure(res, Path(args.fig))
    print(f"wrote {args.json}, {args.fig}")
    return res


if __name__ == "__main__":
    main()
