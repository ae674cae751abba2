"""Why seeds are lost: a large search of ``oracle_plan`` from the released state, and the
start's descriptors, on the seeds a benchmark JSON shows lost.

For every seed of ``--bench`` (a ``mrinav bench controllers`` JSON with ``oracle`` and
``oracle_plan`` rows) the environment is reset and described (lateral start toward the
first divider's target side / R, fraction of the cardiac cycle and flow factor
1 + A sin(2π f t) at release, the episode's mobility factor on a ``mobility_range`` rung,
whether the route's turns alternate); on the seeds lost by both, one search of
``oracle_plan`` with a large population and block 1 runs from the released state
(``--population``, ``--iterations``): a win there would show a reachable target the
benchmark's planner missed; a loss reports which divider its best candidate missed and by
how much (its side z there, units of that segment's radius, < 0: wrong side). This is an
analysis of evaluation seeds after the fact: nothing is tuned on it.

    python experiments/oracle_plan_probe.py --bench hard.json --json experiments/oracle_plan_probe_hard.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import time

import numpy as np

from mrinav.bench.rollout import _env, _key, _scenario
from mrinav.controllers import make_controller


def describe(env, scn) -> dict:
    core = env.unwrapped.core
    p = core.p
    ti = int(core.target_idx[0])
    leaf = int(p.route.leaves[ti])
    route = scn.tree.route(leaf)
    ta = p.tree
    sides = []
    for seg, nxt in zip(route[:-1], route[1:]):
        n = ta.div_n[seg]
        sides.append((1.0 if float(ta.dirs[nxt] @ n) > 0.0 else -1.0) * n)
    pos = core.pos[0, 0]
    r0 = route[0]
    lat = float((pos - ta.starts[r0]) @ sides[0] - ta.div_c[r0] * np.sign(sides[0] @ ta.div_n[r0])) / float(ta.radii[r0])
    ph = p.phys
    t0 = float(core.time[0])
    out = {"target_leaf": leaf, "start_side_R": lat, "cycle_fraction": (ph.frequency * t0) % 1.0,
           "flow_factor": 1.0 + ph.pulsatility * math.sin(2.0 * math.pi * ph.frequency * t0),
           # in the plane: do consecutive target sides turn the same way relative to the flow?
           "turns": [int(np.sign(ta.dirs[s][0] * v[1] - ta.dirs[s][1] * v[0])) for s, v in zip(route[:-1], sides)]
           if p.dim == 2 else None}
    lad = scn.ladder
    if lad is not None and getattr(lad, "mobility_range", None) is not None:
        out["mobility_factor"] = float(lad.mobility_factors()[int(core.size_index[0])])
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bench", required=True)
    ap.add_argument("--population", type=int, default=512)
    ap.add_argument("--elites", type=int, default=32)
    ap.add_argument("--iterations", type=int, default=16)
    ap.add_argument("--max-probes", type=int, default=1000)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    b = json.load(open(a.bench))
    eps = b["episodes"]
    scen = eps[0]["scenario"]
    ov = eps[0]["scenario_overrides"]
    by = {}
    for e in eps:
        by.setdefault(e["seed"], {})[e["controller"]] = e["success"]
    seeds = sorted(by)
    scn = _scenario(scen, _key(ov))
    env = _env(scen, _key(ov), True)
    settings = {"population": a.population, "elites": a.elites, "iterations": a.iterations, "block": 1,
                "budget": 10 ** 9}
    ctrl = make_controller("oracle_plan", scn, **settings)
    out = {"bench": a.bench, "bench_commit": b["provenance"]["git_commit"], "scenario": scen, "scenario_overrides": ov,
           "probe_settings": settings, "load_start": os.getloadavg()[0],
           "commit": subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip(),
           "seeds": []}
    t0 = time.perf_counter()
    n_probe = 0
    for s in seeds:
        obs, _ = env.reset(seed=s)
        row = {"seed": s, **{k: bool(v) for k, v in by[s].items()}, **describe(env, scn)}
        if not any(by[s].values()) and n_probe < a.max_probes:
            ctrl.reset(12345 + s)
            ctrl.bind_plant(env.unwrapped.plant_view())
            ctrl.act(obs)
            st = ctrl.stats
            fb = st["first_best"]
            row["probe"] = {"won": st["winning_plan_cycle"] is not None, "rollouts": st["rollouts"], **fb,
                            "missed_generation": int(scn.tree.generation()[int(scn.tree.parent[fb["segment"]])])
                            if fb["outcome"] == -1 else None}
            n_probe += 1
            print(s, row, flush=True)
        out["seeds"].append(row)
    out["wall_s"] = time.perf_counter() - t0
    out["load_end"] = os.getloadavg()[0]
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
