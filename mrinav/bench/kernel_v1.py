"""``mrinav bench env --kernel``: the v1 motion kernel alone, per preset.

For every v1 preset, :func:`mrinav.nav.dynamics_v1.advance_cycle_v1` moves ``envs``
environments through ``cycles`` MRI cycles from seeded starts (axial position half a root
radius into the root, lateral offsets up to ±0.6 of the free radius, the flow's mean
velocity), with seeded random commands (uniform in [−1, 1] per axis, turned into gradient
pulses by the scanner's own rule each cycle), each environment keeping its step-size memory
from cycle to cycle as an environment does. Per environment-cycle with a body still
moving (the steps of environments whose bodies have all left are not counted; their CPU
time, if any, is), it reports the integrator's accepted and rejected steps and located events, why the
steps were as short as they were (the kernel's step counters,
:data:`mrinav.nav.dynamics_v1.COUNTER_NAMES`), and the process CPU time of the kernel
(``time.process_time`` around each call; the median over ``repeats`` runs of the same
cycles). Nothing of the environment layer (measurement, filter, reward, observation) is
timed: the figures are the motion's own.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

#: The presets with a v1 task (the navigation tasks but the swarm injection).
PRESETS = ("phantom", "tree_lookahead", "tree3d", "artery_clinical", "bifurcation_heat", "arteriole_bead",
           "phantom_swarm", "tree_estimation")


def _setup(name: str, tolerance: float | None):
    from mrinav.envs.navigate import core_params, motion_v1
    from mrinav.envs.scenarios import make_scenario
    from mrinav.nav import dynamics_v1 as v1

    kw = {} if tolerance is None else {"tolerance": tolerance}
    scn = make_scenario(name, physics="v1", **kw)
    p = core_params(scn)
    m = motion_v1(scn, p)
    return p, m, v1


def _starts(p, envs: int, rng):
    nb, d = p.n_bodies, p.dim
    a = p.bodies.hydrodynamic_radius
    root = int(np.flatnonzero(p.tree.parent < 0)[0])
    r0 = p.tree.radii[root]
    pos = np.zeros((envs, nb, d))
    for b in range(envs):
        for i in range(nb):
            pos[b, i] = p.tree.starts[root] + (0.5 * r0 + 4 * i * a[i]) * p.tree.dirs[root]
            lat = rng.uniform(-0.6, 0.6) * (r0 - a[i])
            # a lateral direction: the first axis not along the root
            e = np.zeros(d)
            e[int(np.argmin(np.abs(p.tree.dirs[root])))] = 1.0
            e -= (e @ p.tree.dirs[root]) * p.tree.dirs[root]
            pos[b, i] += lat * e / np.linalg.norm(e)
    vel = np.zeros((envs, nb, d))
    vel[:] = p.tree.vmean[root] * p.tree.dirs[root]
    return pos, vel, np.zeros((envs, nb), np.int64), np.zeros((envs, nb), np.int64), np.zeros(envs)


def profile_preset(name: str, envs: int = 64, cycles: int = 40, tolerance: float | None = None, seed: int = 0,
                   repeats: int = 3) -> dict:
    """The kernel profile of one preset (module docstring). Returns a JSON-able dict."""
    from mrinav.nav.scanner import gradient_pulses_ref

    p, m, v1 = _setup(name, tolerance)
    rng = np.random.default_rng(seed)
    state0 = _starts(p, envs, rng)
    acts = rng.uniform(-1.0, 1.0, (cycles, envs, p.dim))
    names = getattr(v1, "COUNTER_NAMES", ("accepted", "rejected", "events"))   # (older kernels: three)
    ncnt = len(names)

    def run():
        pos, vel, seg, st, tm = (x.copy() for x in state0)
        rms = np.zeros((envs, p.dim))
        cnt = np.zeros((envs, ncnt), np.int64)
        imp = np.zeros((envs, p.dim))
        step = np.zeros(envs)           # each environment's step-size memory, as an environment keeps it
        cpu, moving = 0.0, 0
        for c in range(cycles):
            peak, ramp, rms = gradient_pulses_ref(acts[c], p.scanner, rms)
            mv = np.any(st == 0, axis=1)
            moving += int(np.sum(mv))
            c1 = np.zeros_like(cnt)
            t0 = time.process_time()
            v1.advance_cycle_v1(pos, vel, seg, st, tm, peak, ramp, p.cycle, p.tree, m.junc, p.bodies, m.phys, p.wtab,
                                p.gvec, p.mdir, m.integ, imp, c1, step)
            cpu += time.process_time() - t0
            cnt += c1 * mv[:, None]         # steps of environments with a body still moving only
        return cpu, moving, cnt, pos

    run()                       # compile / warm up
    runs = [run() for _ in range(repeats)]
    cpu = statistics.median(r[0] for r in runs)
    moving, cnt, pos = runs[0][1], runs[0][2], runs[0][3]
    assert all(np.array_equal(r[2], cnt) and np.array_equal(r[3], pos) for r in runs)   # deterministic
    per = {k: float(cnt[:, j].sum()) / max(moving, 1) for j, k in enumerate(names)}
    return {"preset": name, "inertial": bool(m.phys.inertial), "bodies": int(p.n_bodies), "dim": int(p.dim),
            "tolerance": float(m.integ.tolerance), "envs": envs, "cycles": cycles, "moving_env_cycles": moving,
            "cpu_us_per_env_cycle": 1e6 * cpu / max(moving, 1),
            "cpu_us_per_env_cycle_runs": [1e6 * r[0] / max(moving, 1) for r in runs],
            "per_env_cycle": per}


def profile(presets=PRESETS, envs: int = 64, cycles: int = 40, tolerance: float | None = None, seed: int = 0,
            repeats: int = 3, progress=print) -> dict:
    """:func:`profile_preset` of every preset, with the machine's load before and after."""
    import os

    load0 = os.getloadavg()
    out = []
    for name in presets:
        r = profile_preset(name, envs, cycles, tolerance, seed, repeats)
        out.append(r)
        if progress:
            c = r["per_env_cycle"]
            extra = "".join(f" {k} {c[k]:.1f}" for k in list(c)[3:])
            progress(f"{name:18s} {r['cpu_us_per_env_cycle']:8.1f} us/cycle  accepted {c['accepted']:.1f} "
                     f"rejected {c['rejected']:.1f} events {c['events']:.1f}{extra}")
    return {"what": "v1 motion kernel alone (mrinav.bench.kernel_v1)", "envs": envs, "cycles": cycles,
            "seed": seed, "repeats": repeats, "load_before": list(load0), "load_after": list(os.getloadavg()),
            "presets": out}
