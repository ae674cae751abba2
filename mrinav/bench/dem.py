"""``mrinav bench dem``: throughput, run time against error, and numerical stability of the DEM engine.

Three measurements, written as one JSON file (atomically):

``throughput``
    Overdamped steps of the production kernels (numba, cell/Verlet list) on the issue's
    scene: magnetite spheres of radius 100 nm on a jittered cubic (square in 2-D) lattice
    at 1 % volume (area) fraction, |B0| = 3 T, moments saturated along the field, dipole
    cutoff 6 diameters, normal and tangential contacts (softened ×1e-3), Stokes drag.
    Particle-steps per second for N = 1e2 … 1e5 in 2-D and 3-D (median of repeated timed
    blocks), and the fitted exponent of the cost per step against N (1 = linear).
    ``--sizes``/``--dims``/``--blocks`` restrict the sweep; ``--compare-general`` also times
    the general kernels (``kernels.FAST_PATHS = False``) in interleaved blocks.

``dipole_cutoff_error``
    Relative RMS error of the dipole forces and torques with a cutoff of 2–12 diameters
    against the all-pairs sum, on the throughput scene (3-D, N = 2000).

``magnetization_error``
    Forces with the ``saturated`` and ``linear`` moments against full mutual induction on a
    chained configuration at |B0| = 3, 0.3, 0.03 T.

``accuracy``
    Each method on the same small scene (200 nm magnetite on a jittered lattice at 10 % volume fraction,
    B0 = 3 T, no flow; field, dipole, normal and tangential contacts, drag, vdW) against
    the reference: the paper's explicit Newton–Euler with the real Hertz stiffness at the
    guard's step. Observables: positions at three horizons (0.5, 2, 10 µs; RMS error over
    RMS displacement of the reference) and chain statistics after the long horizon (number
    of clusters, mean chain length, fraction in chains; relative errors). Speed-ups: the
    ratio of the runs' wall times, and steps × the median cost per step measured in blocks
    interleaved between the methods (``speedup_cost``, robust to a changing machine load).
    ``accuracy_methods`` summarises each method; ``--write-table`` writes it as the table
    ``mrinav plan --tolerance`` chooses from.

``stability``
    Randomized stress scenes (pre-formed overlapping contacts in 60 % of them, radii 10 nm–5 µm, |B0| 0–3 T, viscosity 0.7–10 mPa·s,
    packings 0.5–30 %, steps 0.1–100× the guard's stable step, all three integrators,
    softening 1e-4–1): a run is *finite* (finite, overlaps < 0.5 radius, bounded
    displacement), *caught by the guard* (refused before starting, or stopped by the
    run-time check with its message), or *failed* (silently non-finite or exploding).
    Every refused scene is also run unguarded to count how many would have failed.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

import numba
import numpy as np

from mrinav import laws
from mrinav.constants import MAGNETITE
from mrinav.dem import Particles, Physics, State, compute_forces, kernels
from mrinav.dem.guard import StepRefused, check_state, check_step
from mrinav.dem.integrators import make_integrator
from mrinav.io import atomic_write_json

BENCH_TERMS = frozenset({"field", "dipole", "contact_normal", "contact_tangential", "drag"})


#: Integrators the stability stress test draws from by default.
STRESS_METHODS = ("overdamped", "newton_euler", "overdamped_implicit")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``mrinav bench dem``."""
    parser.add_argument("--json", metavar="FILE", default="bench_dem.json",
                        help="output JSON file")
    parser.add_argument("--quick", action="store_true",
                        help="smaller sweep (N up to 1e4, shorter horizons, fewer stress runs)")
    parser.add_argument("--only", choices=("throughput", "cutoff", "accuracy", "stability"),
                        action="append", help="run only these parts (repeatable)")
    parser.add_argument("--threads", type=int, default=None,
                        help="numba threads (default: numba's default)")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    parser.add_argument("--block-seconds", type=float, default=0.6,
                        help="length of one timed block in the throughput sweep")
    parser.add_argument("--sizes", type=int, nargs="+", default=None, metavar="N",
                        help="throughput: particle counts (default: 1e2 ... 1e5, quick: to 1e4)")
    parser.add_argument("--dims", type=int, nargs="+", default=None, choices=(2, 3),
                        help="throughput: dimensions (default: 2 3)")
    parser.add_argument("--blocks", type=int, default=None,
                        help="throughput: timed blocks per size (default 5, 3 above N = 3e4)")
    parser.add_argument("--stress-methods", nargs="+", default=None, metavar="METHOD",
                        choices=STRESS_METHODS + ("rigid_overdamped", "drag_exact", "overdamped_inertial"),
                        help="integrators the stability stress test draws from (default: "
                             + ", ".join(STRESS_METHODS) + "; add rigid_overdamped to stress the "
                             "rigid-body integrator; another list draws other random scenes)")
    parser.add_argument("--accuracy-methods", nargs="+", default=None, metavar="TEXT",
                        help="accuracy: run only the methods whose label contains one of these "
                             "(the reference always runs)")
    parser.add_argument("--write-table", metavar="FILE", default=None,
                        help="accuracy: also write the measured table the plan's --tolerance "
                             "choice reads (the shipped one is mrinav/data/dem_accuracy.json)")
    parser.add_argument("--compare-general", action="store_true",
                        help="throughput: also time the general kernels (no specialised fast "
                             "paths), blocks interleaved with the default ones")


# ---------------------------------------------------------------------------------------
# Scenes
# ---------------------------------------------------------------------------------------


def lattice_scene(n: int, dim: int, fraction: float, radius: float, seed: int) -> State:
    """N spheres on a jittered simple-cubic (square) lattice at volume (area) ``fraction``.

    The jitter keeps every gap ≥ 1 % of a radius, so the scene starts without overlap.
    """
    rng = np.random.default_rng(seed)
    if dim == 3:
        spacing = radius * (4.0 * math.pi / 3.0 / fraction) ** (1.0 / 3.0)
    else:
        spacing = radius * (math.pi / fraction) ** 0.5
    side = int(math.ceil(n ** (1.0 / dim) - 1e-9))
    grid = np.stack(np.meshgrid(*[np.arange(side)] * dim, indexing="ij"), -1).reshape(-1, dim)[:n]
    pos = grid * spacing + (spacing - 2.02 * radius) / 2 * rng.uniform(-1, 1, (n, dim))
    pos -= pos.mean(axis=0)
    if dim == 2:
        pos = np.hstack([pos, np.zeros((n, 1))])
    return State.at_rest(pos)


def bench_physics(dim: int, radius: float, **kw) -> Physics:
    base = dict(dim=dim, B0=(3.0, 0.0, 0.0), magnetization="saturated",
                dipole_cutoff=12.0 * radius, contact_stiffness_scale=1e-3, terms=BENCH_TERMS)
    base.update(kw)
    return Physics(**base)


# ---------------------------------------------------------------------------------------
# Throughput
# ---------------------------------------------------------------------------------------


def _time_steps(it, state, particles, physics, dt, block_s, blocks, variants=(True,)):
    """Median seconds per step of each variant (``kernels.FAST_PATHS`` value), blocks
    interleaved so that every variant sees the same machine load.

    Returns ``({variant: seconds_per_step}, steps_timed_per_variant, state of the first)``;
    every variant advances its own copy of the state with its own integrator.
    """
    its = {v: (it if k == 0 else make_integrator(it.name, "numba")) for k, v in enumerate(variants)}
    states = {v: state.copy() for v in variants}
    per_block = None
    try:
        for v in variants:
            kernels.FAST_PATHS = v
            st = states[v]
            st = its[v].step(st, particles, physics, dt)      # compile / warm
            st = its[v].step(st, particles, physics, dt)
            t0 = time.perf_counter()
            st = its[v].step(st, particles, physics, dt)
            one = max(time.perf_counter() - t0, 1e-6)
            per_block = per_block or max(1, int(block_s / one))
            states[v] = st
        rates = {v: [] for v in variants}
        for _ in range(blocks):
            for v in variants:
                kernels.FAST_PATHS = v
                st = states[v]
                t0 = time.perf_counter()
                for _ in range(per_block):
                    st = its[v].step(st, particles, physics, dt)
                rates[v].append((time.perf_counter() - t0) / per_block)
                states[v] = st
    finally:
        kernels.FAST_PATHS = True
    return ({v: float(np.median(r)) for v, r in rates.items()}, per_block * blocks,
            states[variants[0]])


def throughput(quick: bool, seed: int, block_s: float, sizes=None, dims=None, blocks=None,
               compare_general: bool = False) -> tuple[list, dict, dict]:
    """Throughput rows, fitted exponents and cost growth (see the module docstring).

    ``compare_general``: each row also has ``general_particle_steps_per_s``, the same scene
    with the specialised kernels off (``kernels.FAST_PATHS = False``), blocks interleaved.
    """
    a = 100e-9
    ns = sizes or ([100, 1000, 10000] if quick else [100, 300, 1000, 3000, 10000, 30000, 100000])
    dims = dims or (2, 3)
    variants = (True, False) if compare_general else (True,)
    rows = []
    for dim in dims:
        for n in ns:
            p = Particles.from_material(np.full(n, a), MAGNETITE)
            ph = bench_physics(dim, a)
            s = lattice_scene(n, dim, 0.01, a, seed)
            dt = check_step(p, ph, 1.0, "overdamped", policy="adapt")
            it = make_integrator("overdamped", "numba")
            nb = blocks or (5 if n <= 30000 else 3)
            times, steps, s = _time_steps(it, s, p, ph, dt, block_s, nb, variants)
            per_step = times[True]
            row = dict(dim=dim, n=n, particle_steps_per_s=n / per_step,
                       seconds_per_step=per_step, steps_timed=steps,
                       neighbor_builds=it.neighbors.builds,
                       contacts=int(s.contacts.pairs.shape[0]), dt_s=dt)
            extra = ""
            if compare_general:
                row["general_particle_steps_per_s"] = n / times[False]
                row["general_seconds_per_step"] = times[False]
                extra = f"; general kernels {n / times[False]:.3g} ({times[False] / per_step:.2f}x)"
            rows.append(row)
            print(f"  throughput dim={dim} N={n:>6}: {n / per_step:.3g} particle-steps/s "
                  f"({per_step * 1e3:.3g} ms/step){extra}", flush=True)
    expo, growth = {}, {}
    for dim in dims:
        sel = [r for r in rows if r["dim"] == dim and r["n"] >= 1000]
        if len(sel) < 2:
            continue
        x = np.log([r["n"] for r in sel])
        y = np.log([r["seconds_per_step"] for r in sel])
        expo[str(dim)] = float(np.polyfit(x, y, 1)[0])
        cost = {r["n"]: r["seconds_per_step"] / r["n"] for r in sel}
        growth[str(dim)] = float(cost[max(cost)] / cost[min(cost)])
    return rows, expo, growth


def cutoff_error(quick: bool, seed: int) -> list:
    """Error of the dipole cutoff: forces with a cutoff of c diameters against all pairs.

    Scene of the throughput sweep (3-D, 1 % volume fraction, saturated along B0), N = 2000
    (quick: 1000); relative RMS error of the dipole force and torque over all particles.
    """
    a = 100e-9
    n = 1000 if quick else 2000
    p = Particles.from_material(np.full(n, a), MAGNETITE)
    s = lattice_scene(n, 3, 0.01, a, seed)
    full = compute_forces(s, p, bench_physics(3, a, dipole_cutoff=math.inf, terms={"dipole"}))
    rms = lambda x: float(np.sqrt(np.mean(np.sum(x * x, axis=1))))  # noqa: E731
    rows = []
    for c in (2, 4, 6, 8, 12):
        r = compute_forces(s, p, bench_physics(3, a, dipole_cutoff=2 * c * a, terms={"dipole"}))
        # Saturated moments along B0 carry no dipole body torque (mrinav.dem.magnetics), so
        # the torque error is defined only where the full sum has a torque.
        t_full = rms(full.torque)
        rows.append(dict(cutoff_diameters=c, force_rel_rms_error=rms(r.force - full.force) / rms(full.force),
                         torque_rel_rms_error=(rms(r.torque - full.torque) / t_full if t_full > 0 else None),
                         n=n))
    return rows


def magnetization_error(seed: int) -> list:
    """Error of the ``saturated`` (and ``linear``) moments against full mutual induction.

    Scene: 27 spheres of 200 nm after chaining (the accuracy scene run 10 µs with the
    softened Newton–Euler method), then dipole + field forces with each magnetisation model
    at |B0| = 3 T, 0.3 T, 0.03 T; relative RMS error of the force against ``mutual``.
    """
    p, s, ph = accuracy_scene(27, seed)
    st, _, _, _ = _run_to("newton_euler", 1e-3, p, s, ph, 10e-6, 1.0)
    rms = lambda x: float(np.sqrt(np.mean(np.sum(x * x, axis=1))))  # noqa: E731
    rows = []
    for b in (3.0, 0.3, 0.03):
        base = ph.replace(B0=(b, 0.0, 0.0), terms={"dipole", "field"}, dipole_cutoff=math.inf)
        ref = compute_forces(st, p, base.replace(magnetization="mutual"))
        for model in ("saturated", "linear"):
            r = compute_forces(st, p, base.replace(magnetization=model))
            rows.append(dict(B0_T=b, model=model, force_rel_rms_error=rms(r.force - ref.force) / rms(ref.force),
                             saturated_fraction_mutual=float(np.mean(
                                 np.linalg.norm(ref.moments, axis=1) >= p.saturation_moment * (1 - 1e-9)))))
    return rows


# ---------------------------------------------------------------------------------------
# Accuracy: methods against the reference Newton–Euler
# ---------------------------------------------------------------------------------------


def chain_stats(positions, radii, field) -> dict:
    """Chain statistics of the scene layer (mrinav.analysis) when present, else a contact-graph count."""
    try:
        from mrinav.analysis import chain_statistics
        st = chain_statistics(positions, radii, field)
        return {k: st[k] for k in ("n_clusters", "mean_chain_length", "fraction_in_chains")}
    except ImportError:
        n = len(radii)
        parent = list(range(n))

        def find(i):
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i
        d = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
        lim = (radii[:, None] + radii[None]) * 1.05
        for i, j in zip(*np.nonzero(np.triu(d <= lim, 1))):
            parent[find(i)] = find(j)
        roots = np.array([find(i) for i in range(n)])
        _, sizes = np.unique(roots, return_counts=True)
        chains = sizes[sizes >= 2]
        return dict(n_clusters=int(sizes.size),
                    mean_chain_length=float(chains.mean()) if chains.size else 0.0,
                    fraction_in_chains=float(chains.sum() / n))


def accuracy_scene(n: int, seed: int):
    a = 200e-9
    p = Particles.from_material(np.full(n, a), MAGNETITE)
    s = lattice_scene(n, 3, 0.10, a, seed)
    terms = {"field", "dipole", "contact_normal", "contact_tangential", "drag", "vdw"}
    ph = Physics(B0=(3.0, 0.0, 0.0), magnetization="saturated", dipole_cutoff=12 * a,
                 vdw_cutoff=a, terms=terms)
    return p, s, ph


METHODS = (
    # (label, integrator, contact_stiffness_scale, step factor on the guard step)
    ("newton_euler (reference)", "newton_euler", 1.0, 1.0),
    ("newton_euler soft 1e-3", "newton_euler", 1e-3, 1.0),
    ("newton_euler soft 1e-4", "newton_euler", 1e-4, 1.0),
    ("overdamped hertz", "overdamped", 1.0, 1.0),
    ("overdamped soft 1e-2", "overdamped", 1e-2, 1.0),
    ("overdamped soft 1e-3", "overdamped", 1e-3, 1.0),
    ("overdamped soft 1e-4", "overdamped", 1e-4, 1.0),
    ("overdamped implicit hertz", "overdamped_implicit", 1.0, 1.0),
    ("overdamped_inertial soft 1e-3", "overdamped_inertial", 1e-3, 1.0),
    ("overdamped_inertial soft 3e-4", "overdamped_inertial", 3e-4, 1.0),
    ("drag_exact soft 1e-2", "drag_exact", 1e-2, 1.0),
    ("drag_exact soft 1e-3", "drag_exact", 1e-3, 1.0),
    ("drag_exact soft 5e-4", "drag_exact", 5e-4, 1.0),
    ("drag_exact soft 3e-4", "drag_exact", 3e-4, 1.0),
)

def _run_to(method, scale, p, s, ph, t_end, factor):
    phm = ph.replace(contact_stiffness_scale=scale)
    dt = check_step(p, phm, 1.0, method, policy="adapt") * factor
    n_steps = int(math.ceil(t_end / dt))
    dt = t_end / n_steps
    it = make_integrator(method, "numba")
    st = s.copy()
    it.step(st.copy(), p, phm, dt)                      # compile outside the timing
    t0 = time.perf_counter()
    for k in range(n_steps):
        st = it.step(st, p, phm, dt)
        if (k + 1) % 2000 == 0 or k + 1 == n_steps:
            check_state(st, it.last, dt=dt, method=method)
    return st, time.perf_counter() - t0, n_steps, dt


#: Chain statistics compared at the long horizon.
CHAIN_KEYS = ("n_clusters", "mean_chain_length", "fraction_in_chains")


def _run_horizons(method, scale, p, s, ph, horizons, factor):
    """Run one method through ``horizons`` [s] (each an integer multiple of the first).

    The step is the guard's stable step times ``factor``, shortened so that the first
    horizon is a whole number of steps. Returns ``(states, walls, steps, dt, integrator)``
    with the state, the cumulative stepping wall time and the step count at each horizon.
    """
    phm = ph.replace(contact_stiffness_scale=scale)
    dt = check_step(p, phm, 1.0, method, policy="adapt") * factor
    k0 = int(math.ceil(horizons[0] / dt - 1e-9))
    dt = horizons[0] / k0
    marks = [int(round(h / dt)) for h in horizons]
    it = make_integrator(method, "numba")
    make_integrator(method, "numba").step(s.copy(), p, phm, dt)   # compile outside the timing
    st = s.copy()
    states, walls = [], []
    wall = 0.0
    done = 0
    for mark in marks:
        t0 = time.perf_counter()
        for k in range(done, mark):
            st = it.step(st, p, phm, dt)
            if (k + 1) % 2000 == 0 or k + 1 == mark:
                check_state(st, it.last, dt=dt, method=method)
        wall += time.perf_counter() - t0
        done = mark
        states.append(st)
        walls.append(wall)
    return states, walls, marks, dt, it, phm


def _per_step_costs(runs, p, blocks=7, block_s=0.25):
    """Median seconds per step of each run's integrator, stepping on from its final state in
    blocks interleaved between the methods (every method sees the same machine load)."""
    per = {}
    for label, (it, st, phm, dt) in runs.items():
        t0 = time.perf_counter()
        st = it.step(st, p, phm, dt)
        per[label] = max(1, int(block_s / max(time.perf_counter() - t0, 1e-7)))
        runs[label] = (it, st, phm, dt)
    times = {label: [] for label in runs}
    for _ in range(blocks):
        for label, (it, st, phm, dt) in runs.items():
            t0 = time.perf_counter()
            for _ in range(per[label]):
                st = it.step(st, p, phm, dt)
            times[label].append((time.perf_counter() - t0) / per[label])
            runs[label] = (it, st, phm, dt)
    return {label: float(np.median(v)) for label, v in times.items()}


def contact_overlap(p, ph, scale) -> float:
    """Equilibrium overlap ξ/a of two touching spheres under the sustained contact load
    (head-to-tail dipole plus van der Waals at contact, as :func:`mrinav.dem.plan.make_plan`
    computes it) for a contact softening ``scale``."""
    a = float(np.median(p.radius))
    m = float(np.max(p.saturation_moment))
    f = 6.0 * laws.MU0_OVER_4PI * m * m / (2.0 * a) ** 4 if "dipole" in ph.terms else 0.0
    if "vdw" in ph.terms:
        ham = ph.hamaker_scale * float(np.max(p.hamaker))
        f += abs(float(laws.vdw_sphere_force(2 * a + ph.vdw_min_gap, a, a, ham, ph.vdw_min_gap)))
    e_star = laws.effective_modulus(p.youngs_modulus[0], p.poisson_ratio[0],
                                    p.youngs_modulus[0], p.poisson_ratio[0])
    k_n = float(laws.hertz_stiffness(e_star, laws.effective_radius(a, a)))
    return float((f / (scale * k_n)) ** (2.0 / 3.0) / a)


def accuracy(quick: bool, seed: int, only_methods=None) -> tuple[list, dict]:
    """Rows of ``accuracy`` and the scene record ``accuracy_scene`` (see the module docstring).

    ``only_methods``: substrings; run only the methods whose label contains one of them
    (the reference always runs).
    """
    n = 16 if quick else 27
    horizons = (0.2e-6, 1e-6, 3e-6) if quick else (0.5e-6, 2e-6, 10e-6)
    t_short, t_long = horizons[0], horizons[-1]
    p, s0, ph = accuracy_scene(n, seed)
    # start every method from the overdamped (terminal) velocities at t = 0: a suspension
    # already moving, so the reference does not carry an artificial start-from-rest lag
    probe = make_integrator("overdamped", "numba").step(s0, p, ph, 1e-15)
    s0.velocities = probe.velocities.copy()
    s0.omegas = probe.omegas.copy()
    field = ph.B0 / np.linalg.norm(ph.B0)
    rows = []
    ref = {}
    from mrinav.dem import plan as _plan
    gam = laws.stokes_drag(1.0, 200e-9, ph.viscosity)
    tau_m = float(laws.momentum_relaxation_time(p.mass[0], gam))
    f_dd = 6.0 * laws.MU0_OVER_4PI * float(p.saturation_moment[0]) ** 2 / (400e-9) ** 4
    t_dd = 200e-9 / (2.0 * f_dd / gam)
    info = dict(n=n, radius_m=200e-9, volume_fraction=0.10, t_short_s=t_short, t_long_s=t_long,
                horizons_s=list(horizons), dim=3, B0_T=3.0, magnetization="saturated",
                terms=sorted(ph.terms), flow="none", brownian=False,
                momentum_relaxation_time_s=tau_m, dipole_approach_time_s=t_dd,
                stokes_number=tau_m / t_dd, matching=_plan.ACCURACY_MATCH_RULES)
    methods = [m for m in METHODS if m is METHODS[0] or not only_methods
               or any(o in m[0] for o in only_methods)]
    summary = []
    runs = {}
    for label, method, scale, factor in methods:
        try:
            states, walls, steps, dt, it, phm = _run_horizons(method, scale, p, s0, ph,
                                                               horizons, factor)
        except StepRefused as err:
            rows.append(dict(method=label, observable="refused", rel_error=None, wall_s=None,
                             speedup_vs_reference=None, message=str(err)))
            print(f"  accuracy {label:30s} refused: {err}", flush=True)
            continue
        runs[label] = (it, states[-1], phm, dt)
        st_s, st_l = states[0], states[-1]
        wall_s, wall_l = walls[0], walls[-1]
        stats = chain_stats(st_l.positions, p.radius, field)
        if not ref:
            ref = dict(x=[st.positions for st in states], walls=walls, stats=stats, steps=steps,
                       disp=[float(np.sqrt(np.mean((st.positions - s0.positions) ** 2)))
                             for st in states])
            info["reference_stats"] = stats
            info["reference_dt_s"] = dt
        errs = [float(np.sqrt(np.mean((st.positions - xr) ** 2)) / d)
                for st, xr, d in zip(states, ref["x"], ref["disp"])]
        rows.append(dict(method=label, observable="positions_short", rel_error=errs[0],
                         wall_s=wall_s, speedup_vs_reference=ref["walls"][0] / wall_s,
                         dt_s=dt, steps=steps[0], horizon_s=horizons[0]))
        for obs, k in (("positions_mid", 1), ("positions_long", 2)):
            rows.append(dict(method=label, observable=obs, rel_error=errs[k], wall_s=walls[k],
                             speedup_vs_reference=ref["walls"][k] / walls[k], dt_s=dt,
                             steps=steps[k], horizon_s=horizons[k]))
        chain_err = 0.0
        for key in CHAIN_KEYS:
            rv = ref["stats"][key]
            err = abs(stats[key] - rv) / abs(rv) if rv else abs(stats[key])
            chain_err = max(chain_err, float(err))
            rows.append(dict(method=label, observable=f"{key}_long", rel_error=float(err),
                             value=stats[key], reference_value=rv, wall_s=wall_l,
                             speedup_vs_reference=ref["walls"][-1] / wall_l, dt_s=dt,
                             steps=steps[-1], horizon_s=horizons[-1]))
        summary.append(dict(method=label, integrator=method, contact_stiffness_scale=scale,
                            step_factor=factor, overlap_a=contact_overlap(p, ph, scale),
                            dt_s=dt, steps=steps[-1], wall_s=wall_l,
                            speedup_vs_reference=ref["walls"][-1] / wall_l,
                            positions_error={f"{h * 1e6:g}us": e for h, e in zip(horizons, errs)},
                            chain_error=chain_err, max_error=max(errs[0], chain_err)))
        print(f"  accuracy {label:30s} dt={dt:.2e} s  pos err "
              f"{' / '.join(f'{e:.2e}' for e in errs)} (horizons {', '.join(f'{h * 1e6:g}' for h in horizons)} us)  "
              f"chains {chain_err:.2g}  wall {wall_l:.2f} s  x{ref['walls'][-1] / wall_l:.3g}",
              flush=True)
    if summary:
        print("  per-step cost, interleaved blocks ...", flush=True)
        costs = _per_step_costs(runs, p)
        ref_label = summary[0]["method"]
        ref_cost = costs[ref_label] * summary[0]["steps"]
        for row in summary:
            row["seconds_per_step"] = costs[row["method"]]
            row["speedup_cost"] = ref_cost / (costs[row["method"]] * row["steps"])
    info["methods"] = summary
    return rows, info


# ---------------------------------------------------------------------------------------
# Stability stress test
# ---------------------------------------------------------------------------------------


def _stress_case(rng, methods=STRESS_METHODS):
    dim = int(rng.choice([2, 3]))
    n = int(rng.integers(8, 40))
    a = float(10 ** rng.uniform(-8, math.log10(5e-6)))
    spread = float(rng.choice([0.0, 0.5]))
    radii = a * (1 - spread / 2 + spread * rng.random(n))
    frac = float(10 ** rng.uniform(math.log10(0.005), math.log10(0.3)))
    p = Particles.from_material(radii, MAGNETITE)
    s = lattice_scene(n, dim, frac, float(radii.max()), int(rng.integers(1 << 30)))
    if rng.random() < 0.6:
        # pre-formed contacts: move every odd sphere onto its even neighbour, overlapping by
        # up to 2 % of the radii (the stiff start that breaks too large steps)
        for i in range(0, n - 1, 2):
            d = rng.normal(size=3)
            if dim == 2:
                d[2] = 0.0
            d /= np.linalg.norm(d)
            sep = (radii[i] + radii[i + 1]) * (1.0 - 0.02 * rng.random())
            s.positions[i + 1] = s.positions[i] + sep * d
    b = float(rng.uniform(0, 3.0)) * rng.choice([0, 1], p=[0.1, 0.9])
    ph = Physics(dim=dim, B0=(b, 0.0, 0.0), viscosity=float(10 ** rng.uniform(math.log10(7e-4), -2)),
                 magnetization=str(rng.choice(["saturated", "linear"])),
                 dipole_cutoff=12 * float(radii.max()),
                 contact_stiffness_scale=float(10 ** rng.uniform(-4, 0)),
                 gradient=np.diag([1.0, -0.5, -0.5]) * float(rng.uniform(0, 0.5)),
                 gravity=(0.0, -9.80665, 0.0),
                 terms={"field", "dipole", "contact_normal", "contact_tangential", "drag",
                        "gravity"})
    method = str(rng.choice(list(methods)))
    factor = float(10 ** rng.uniform(-1, 2))
    return p, s, ph, method, factor


class _Budget(Exception):
    """A stress run exceeded its wall-time budget."""


def _run_stress(p, s, ph, method, dt, steps, guarded, budget_s=10.0):
    it = make_integrator(method, "numba")
    if hasattr(it, "max_halvings"):
        it.max_halvings = 3
    x0 = s.positions.copy()
    scale = float(np.max(p.radius))
    t0 = time.perf_counter()
    for k in range(steps):
        s = it.step(s, p, ph, dt)
        if time.perf_counter() - t0 > budget_s:
            raise _Budget()
        if guarded and (k + 1) % 25 == 0:
            check_state(s, it.last, dt=dt, method=method)
    finite = all(np.all(np.isfinite(x)) for x in (s.positions, s.velocities, s.omegas))
    bounded = finite and it.last.max_overlap < 0.5 and \
        float(np.max(np.abs(s.positions - x0))) < 1e3 * scale
    return bounded


def stability(quick: bool, seed: int, methods=STRESS_METHODS) -> dict:
    rng = np.random.default_rng(seed + 17)
    runs = 40 if quick else 200
    steps = 150 if quick else 300
    out = dict(runs=runs, finite=0, caught_by_guard=0, failed=0, refused_before_start=0,
               stopped_at_run_time=0, over_time_budget=0, refused_but_unguarded_would_fail=0,
               refused_but_unguarded_stayed_bounded=0, refused_unguarded_over_budget=0,
               examples=[])
    for _ in range(runs):
        p, s, ph, method, factor = _stress_case(rng, methods)
        dt_stable = check_step(p, ph, 1.0, method, policy="adapt")
        dt = dt_stable * factor
        try:
            check_step(p, ph, dt, method, policy="refuse")
        except StepRefused as err:
            out["caught_by_guard"] += 1
            out["refused_before_start"] += 1
            if len(out["examples"]) < 5:
                out["examples"].append(str(err))
            try:
                ok = _safe(lambda: _run_stress(p, s.copy(), ph, method, dt, steps, guarded=False))
            except _Budget:
                out["refused_unguarded_over_budget"] += 1
                continue
            key = "refused_but_unguarded_stayed_bounded" if ok else "refused_but_unguarded_would_fail"
            out[key] += 1
            continue
        try:
            ok = _run_stress(p, s, ph, method, dt, steps, guarded=True)
        except _Budget:
            out["over_time_budget"] += 1
            continue
        except StepRefused as err:
            out["caught_by_guard"] += 1
            out["stopped_at_run_time"] += 1
            if len(out["examples"]) < 8:
                out["examples"].append(str(err))
            continue
        if ok:
            out["finite"] += 1
        else:
            out["failed"] += 1
    return out


def _print_accuracy_table(info: dict) -> None:
    """The run-time-vs-error table of the accuracy part (speed-ups: wall-time ratio of the
    runs, and the cost model steps × median per-step cost from interleaved blocks)."""
    hs = [f"{h * 1e6:g} us" for h in info["horizons_s"]]
    print(f"  {'method':32s} {'dt [s]':>9s} {'x wall':>7s} {'x cost':>7s} "
          + " ".join(f"{'pos ' + h:>11s}" for h in hs) + f" {'chains':>7s}")
    for r in info["methods"]:
        print(f"  {r['method']:32s} {r['dt_s']:9.2e} {r['speedup_vs_reference']:7.3g} "
              f"{r.get('speedup_cost', float('nan')):7.3g} "
              + " ".join(f"{e:11.2%}" for e in r["positions_error"].values())
              + f" {r['chain_error']:7.1%}", flush=True)


def _safe(fn):
    with np.errstate(all="ignore"):
        try:
            return fn()
        except (FloatingPointError, OverflowError, ValueError, ZeroDivisionError):
            return False


# ---------------------------------------------------------------------------------------


def run(args) -> int:
    """Run the benchmark and write ``args.json``; returns 0."""
    if args.threads:
        numba.set_num_threads(args.threads)
    parts = set(args.only or ("throughput", "cutoff", "accuracy", "stability"))
    result = dict(
        machine=dict(cpus=os.cpu_count(), numba_threads=numba.get_num_threads(),
                     threading_layer=None, python=platform.python_version(),
                     numba=numba.__version__, load_average_start=list(os.getloadavg())),
        quick=bool(args.quick), seed=args.seed)
    t0 = time.perf_counter()
    if "throughput" in parts:
        print("throughput sweep ...", flush=True)
        rows, expo, growth = throughput(args.quick, args.seed, args.block_seconds,
                                        sizes=getattr(args, "sizes", None),
                                        dims=getattr(args, "dims", None),
                                        blocks=getattr(args, "blocks", None),
                                        compare_general=getattr(args, "compare_general", False))
        result["throughput"] = rows
        result["scaling_exponent"] = expo
        result["cost_growth_per_particle_step"] = growth
        result["scene_throughput"] = ("magnetite a = 100 nm, 1 % volume fraction, |B0| = 3 T "
                                      "saturated, dipole cutoff 6 diameters, contacts "
                                      "(softened 1e-3), drag; overdamped, numba")
    try:
        result["machine"]["threading_layer"] = numba.threading_layer()
    except ValueError:
        pass
    if "cutoff" in parts:
        print("dipole cutoff error ...", flush=True)
        result["dipole_cutoff_error"] = cutoff_error(args.quick, args.seed)
        for r in result["dipole_cutoff_error"]:
            te = r["torque_rel_rms_error"]
            print(f"  cutoff {r['cutoff_diameters']} diameters: force error "
                  f"{r['force_rel_rms_error']:.3g}, torque error "
                  f"{'none (no dipole torque on saturated moments)' if te is None else f'{te:.3g}'}")
        print("magnetisation model error ...", flush=True)
        result["magnetization_error"] = magnetization_error(args.seed)
        for r in result["magnetization_error"]:
            print(f"  |B0| = {r['B0_T']} T {r['model']}: force error {r['force_rel_rms_error']:.3g} "
                  f"(mutual: {r['saturated_fraction_mutual']:.0%} saturated)")
    if "accuracy" in parts:
        print("accuracy against the reference Newton-Euler ...", flush=True)
        rows, info = accuracy(args.quick, args.seed, getattr(args, "accuracy_methods", None))
        result["accuracy"] = rows
        result["accuracy_scene"] = info
        result["accuracy_methods"] = info["methods"]
        _print_accuracy_table(info)
        if getattr(args, "write_table", None):
            from mrinav.dem.plan import write_accuracy_table
            write_accuracy_table(result, args.write_table)
            print(f"  wrote the plan's accuracy table {args.write_table}")
    if "stability" in parts:
        print("stability stress test ...", flush=True)
        result["stability"] = stability(args.quick, args.seed, tuple(args.stress_methods or STRESS_METHODS))
        st = result["stability"]
        print(f"  runs {st['runs']}: finite {st['finite']}, caught by guard "
              f"{st['caught_by_guard']}, failed {st['failed']}", flush=True)
    result["machine"]["load_average_end"] = list(os.getloadavg())
    result["wall_s"] = time.perf_counter() - t0
    atomic_write_json(args.json, result)
    print(f"wrote {args.json}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["add_arguments", "run", "lattice_scene", "chain_stats"]
