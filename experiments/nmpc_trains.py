"""Bolus trains on a ladder rung: K boluses in a row per seed, coil heat carried over.

Usage: python experiments/nmpc_trains.py [--rung bifurcation_heat] [--trains 20] [--boluses 16]
       [--controllers zero push nmpc oracle] [--json FILE]

Each train is one environment seeded ``10 000 + S + i`` (the benchmark's evaluation seeds; ``--seed S``, a
negative ``S`` selects tuning seeds ``−S + i``): the
first bolus is its seeded ``reset`` (episode 0: the rung's initial heat state), every
further one a ``reset()`` without a seed (the next bolus: heat carried over,
``mrinav.envs.ladder``). The controller is reset before every bolus (it reads the heating
budget from the observation, as a scanner's gradient monitor reports it). Every bolus
counts; success with Wilson 95 % intervals, mean abs played gradient, the fraction of
derated cycles (the scanner cut the command for coil heating) and the decision times of
``act`` (wall and thread CPU time).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import mrinav.controllers.nmpc  # noqa: F401  (registers nmpc, oracle, nmpc_ipopt)
from mrinav.bench.rollout import EVAL_SEED_BASE
from mrinav.stats import wilson_interval
from mrinav.controllers import make_controller
from mrinav.envs.navigate import NavigateEnv
from mrinav.envs.scenarios import make_scenario
from mrinav.nav.scanner import is_derated


def run_trains(rung: str, controller: str, trains: int, boluses: int, settings: dict | None = None,
               seed: int = 0) -> dict:
    scn = make_scenario(rung)
    ctrl = make_controller(controller, scn, **(settings or {}))
    env = NavigateEnv(scn, privileged=ctrl.privileged)
    sp = scn.scanner.params()
    base = EVAL_SEED_BASE + seed if seed >= 0 else -seed       # seed < 0: tuning seeds -seed + i
    wins = n = derated = cycles = 0
    wall, cpu, gabs = [], [], []
    for i in range(trains):
        for b in range(boluses):
            obs, _ = env.reset(seed=base + i) if b == 0 else env.reset()
            ctrl.reset(base + i)
            info = {}
            for _ in range(scn.max_episode_steps):
                t, c = time.perf_counter(), time.thread_time()
                a = ctrl.act(obs)
                cpu.append(time.thread_time() - c)
                wall.append(time.perf_counter() - t)
                obs, _, term, _, info = env.step(a)
                peak = np.asarray(info["gradient_T_per_m"], dtype=float)
                derated += int(is_derated(np.asarray(a, dtype=float), peak, sp))
                cycles += 1
                gabs.append(np.abs(peak))
                if term:
                    break
            wins += bool(info.get("success", False))
            n += 1
    lo, hi = wilson_interval(wins, n)
    w, c = np.asarray(wall) * 1e3, np.asarray(cpu) * 1e3
    return {"rung": rung, "controller": controller, "trains": trains, "boluses": boluses, "successes": wins, "n": n,
            "rate": wins / n, "wilson95": [lo, hi], "derated_fraction": derated / max(cycles, 1),
            "mean_abs_gradient_mT_per_m": (np.mean(gabs, axis=0) * 1e3).tolist(),
            "decision_ms": {"wall_median": float(np.median(w)), "wall_p99": float(np.percentile(w, 99)),
                            "cpu_median": float(np.median(c)), "cpu_p99": float(np.percentile(c, 99))},
            "seeds": [base, base + trains - 1]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rung", default="bifurcation_heat")
    ap.add_argument("--trains", type=int, default=20)
    ap.add_argument("--boluses", type=int, default=16)
    ap.add_argument("--controllers", nargs="+", default=["zero", "push", "nmpc", "oracle"])
    ap.add_argument("--seed", type=int, default=0,
                    help="S >= 0: evaluation seeds 10 000 + S + i (as mrinav bench controllers); S < 0: tuning "
                         "seeds -S + i")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = []
    t0 = time.perf_counter()
    print("| rung | controller | boluses | successes / n | rate [Wilson 95 %] | derated % | mean abs plateau mT/m | "
          "decision ms wall median / p99 | CPU median / p99 |")
    print("|---|---|---|---|---|---|---|---|---|")
    for c in args.controllers:
        r = run_trains(args.rung, c, args.trains, args.boluses, seed=args.seed)
        rows.append(r)
        d = r["decision_ms"]
        print(f"| {r['rung']} | {c} | {args.trains} × {args.boluses} | {r['successes']}/{r['n']} | {r['rate']:.3f} "
              f"[{r['wilson95'][0]:.3f}, {r['wilson95'][1]:.3f}] | {100 * r['derated_fraction']:.1f} | "
              f"{', '.join(f'{x:.1f}' for x in r['mean_abs_gradient_mT_per_m'])} | {d['wall_median']:.3f} / "
              f"{d['wall_p99']:.2f} | {d['cpu_median']:.3f} / {d['cpu_p99']:.2f} |", flush=True)
    print(f"wall {time.perf_counter() - t0:.0f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"rows": rows, "wall_s": time.perf_counter() - t0}, fh, indent=1)


if __name__ == "__main__":
    main()
