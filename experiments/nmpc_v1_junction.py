"""The NMPC's prediction model against the v1 body motion near and away from junctions.

Usage: python experiments/nmpc_v1_junction.py [--seeds 40] [--seed0 10000] [--controller oracle]
       [--physics v1] [--substeps 1,1 16,16] [--junctions v0 v1] [--json FILE]

Plays ``--controller`` (default the oracle: the NMPC fed the true position) on the hard rung
(``tree_lookahead`` with ``physics`` = ``--physics``) from the evaluation seeds
``seed0 … seed0 + seeds − 1``. At every cycle the body's true state (position, velocity,
segment, the flow's clock) and the played plateau gradient are run through the controller's
prediction model (:func:`mrinav.controllers.model.build_route_model`, the route ahead from
the true segment to the target) with each ``--junctions`` model at each ``--substeps`` setting, with the true pulsatile
phase, and the model's position ``--ahead`` cycles later (with the commands played) is compared with the environment's:
error in units of the lumen radius of the body's segment, split into the cycles that stay in
a segment's interior (away from every junction blend and zone,
:func:`mrinav.nav.dynamics_v1.junction_arrays`) and those that touch a junction region.

Per lost seed: at which junction the body left the route, and the divider side (units of
the parent radius, positive = the route's side) when it crossed the parent's end plane and
at the last cycle in the junction zone — the v0 decision is the first, v1's the second.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from mrinav.controllers import make_controller
from mrinav.controllers.model import build_route_model
from mrinav.envs.scenarios import make_scenario
from mrinav.nav import dynamics_v1 as v1


def _route_from(tree, seg: int, leaf: int) -> list[int]:
    path = [int(s) for s in tree.route(int(leaf))]
    return path[path.index(seg):] if seg in path else [seg]


def _interior(ta, junc, pos, seg) -> bool:
    """True when ``pos`` lies in ``seg``'s interior (away from its junction regions)."""
    p = int(ta.parent[seg])
    s = float((pos - ta.starts[seg]) @ ta.dirs[seg])
    lo = max(junc.blend[p], junc.zone[p]) if p >= 0 else 0.0
    hi = ta.lens[seg] - (0.0 if junc.leaf[seg] else max(junc.blend[seg], junc.zone[seg]))
    return lo < s < hi


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=40)
    ap.add_argument("--seed0", type=int, default=10000)
    ap.add_argument("--controller", default="oracle")
    ap.add_argument("--physics", default="v1", choices=("v0", "v1"))
    ap.add_argument("--substeps", nargs="+", default=["1,1", "16,16"])
    ap.add_argument("--junctions", nargs="+", default=["v0", "v1"], help="junction models to compare")
    ap.add_argument("--ahead", type=int, default=1, help="cycles predicted (with the commands played)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    scn = make_scenario("tree_lookahead", physics=args.physics)
    from mrinav.envs.navigate import NavigateEnv

    ctrl = make_controller(args.controller, scn)
    env = NavigateEnv(scn, privileged=bool(ctrl.privileged))
    from mrinav.nav import vessels

    ta = vessels.tree_arrays(scn.tree, scn.flow)
    junc = v1.junction_arrays(env.params.tree)
    ph = scn.motion_plan()["phys"]
    amp = float(ph.pulsatility)
    models = {f"{j} {s}": build_route_model(scn, n_slots=3, substeps=tuple(int(v) for v in s.split(",")),
                                            clamp=False, junction=j)
              for j in args.junctions for s in args.substeps}
    gmax = float(scn.scanner.max_gradient)
    err = {s: {"interior": [], "junction": []} for s in models}
    lost, outcomes = [], []
    for i in range(args.seeds):
        seed = args.seed0 + i
        obs, info = env.reset(seed=seed)
        ctrl.reset(seed)
        core = env.core
        leaf = int(env.params.route.leaves[int(core.target_idx[0])])
        hist = []          # (pos, seg) per cycle start
        traj = []          # (pos, vel, seg, t0, u, status after) per cycle
        done = False
        while not done:
            pos, vel, seg, t0 = core.pos[0, 0].copy(), core.vel[0, 0].copy(), int(core.seg[0, 0]), float(core.time[0])
            a = np.asarray(ctrl.act(obs.copy()), dtype=float)
            obs, _, term, trunc, info = env.step(a)
            done = term or trunc
            u = np.asarray(info["gradient_T_per_m"], dtype=float) / gmax
            hist.append((pos, seg))
            traj.append((pos, vel, seg, t0, u, int(core.status[0, 0])))
        traj.append((core.pos[0, 0].copy(), None, int(core.seg[0, 0]), None, None, int(core.status[0, 0])))
        K = args.ahead
        for k in range(len(traj) - K):
            pos, vel, seg, t0, _, _ = traj[k]
            new, seg_new, st_new = traj[k + K][0], traj[k + K][2], traj[k + K - 1][5]
            route = _route_from(scn.tree, seg, leaf)
            if len(route) < 2 or st_new != 0:
                continue
            near = not (all(_interior(ta, junc, traj[j][0], seg) for j in range(k, k + K + 1)) and seg_new == seg)
            for s, m in models.items():
                x = m.state(pos, vel if m.inertial else None, 0)
                par = m.param(route, t0, amp)
                for j in range(K):
                    x = np.asarray(m.cycle(x, traj[k + j][4], np.concatenate([[traj[k + j][3]], par[1:]]))).ravel()
                err[s]["junction" if near else "interior"].append(
                    float(np.linalg.norm(x[:ta.dirs.shape[1]] - new)) / float(ta.radii[seg]))
        hist.append((core.pos[0, 0].copy(), int(core.seg[0, 0])))
        ok = bool(info["success"])
        outcomes.append(ok)
        if not ok:
            path = [int(s) for s in scn.tree.route(leaf)]
            segs = [sg for _, sg in hist]
            # the first junction where the body left the route
            bad = next((j for j, sg in enumerate(segs) if sg not in path), None)
            rec = {"seed": seed, "outcome": "wrong_branch" if bad is not None else "timeout"}
            if bad is not None:
                child = segs[bad]
                par = int(ta.parent[child])
                want = path[path.index(par) + 1]
                n = ta.div_n[par]
                sgn = 1.0 if ta.dirs[want] @ n > 0 else -1.0
                end = ta.starts[par] + ta.lens[par] * ta.dirs[par]
                sides = []
                for p_, sg in hist:
                    s_ax = (p_ - ta.starts[par]) @ ta.dirs[par]
                    side = sgn * ((p_ - end) @ n - ta.div_c[par]) / ta.radii[par]
                    sides.append((float(s_ax - ta.lens[par]) / ta.radii[par], float(side),
                                  bool(np.linalg.norm(p_ - end) < junc.zone[par]), int(sg)))
                at_plane = next((sd for sa, sd, _, _ in sides if sa >= 0.0), None)
                in_zone = [sd for sa, sd, z, _ in sides if z and sa >= 0.0]
                rec.update({"junction_depth": path.index(par), "side_at_end_plane_cycle": at_plane,
                            "side_last_in_zone": in_zone[-1] if in_zone else None,
                            "sides_near": [(round(a, 2), round(b, 3), z, g) for a, b, z, g in sides
                                           if -4.0 < a < 6.0]})
            lost.append(rec)
        print(seed, "success" if ok else lost[-1].get("outcome"), lost[-1].get("junction_depth") if not ok else "",
              flush=True)

    def summary(v):
        v = np.asarray(v)
        if v.size == 0:
            return {"n": 0}
        return {"n": int(v.size), "median": float(np.median(v)), "p90": float(np.percentile(v, 90)),
                "max": float(v.max())}

    out = {"physics": args.physics, "controller": args.controller, "seeds": [args.seed0, args.seed0 + args.seeds - 1],
           "success": int(sum(outcomes)), "episodes": len(outcomes),
           "one_cycle_error_R": {s: {k: summary(v) for k, v in e.items()} for s, e in err.items()}, "lost": lost}
    print(json.dumps({k: v for k, v in out.items() if k != "lost"}, indent=1))
    for r in lost:
        print({k: v for k, v in r.items() if k != "sides_near"})
        print("   ", r.get("sides_near"))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
