"""oracle_plan against the oracle NMPC on development seeds (below the evaluation seeds).

The benchmark's episode (:func:`mrinav.bench.rollout.run_episode`: the controller's own seed,
the privileged environment, the plant handed to ``oracle_plan``), one process, paired
seeds. Prints the paired counts and writes a JSON (``--json``) with every episode's outcome,
the planner's statistics (searches, rollouts, prediction mismatches, the cycle its winning
plan was found) and the decision times.

    python experiments/oracle_plan_dev.py --scenario tree_lookahead --seeds 5000 5200 \\
        --json experiments/oracle_plan_dev.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import time

import numpy as np

from mrinav.bench.rollout import EVAL_SEED_BASE, _controller, _key, run_episode
from mrinav.stats import sign_test, wilson_interval


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="tree_lookahead")
    ap.add_argument("--physics", default="v1")
    ap.add_argument("--seeds", type=int, nargs=2, default=(5000, 5200), metavar=("FIRST", "END"))
    ap.add_argument("--controllers", default="oracle,oracle_plan")
    ap.add_argument("--settings", default="{}", help="JSON settings of oracle_plan")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if a.seeds[1] > EVAL_SEED_BASE:
        raise SystemExit(f"--seeds: development seeds end at {EVAL_SEED_BASE}")
    names = a.controllers.split(",")
    ov = {"physics": a.physics}
    plan_settings = json.loads(a.settings)
    seeds = list(range(*a.seeds))
    out = {"scenario": a.scenario, "scenario_overrides": ov, "seeds": list(a.seeds), "controllers": names,
           "oracle_plan_settings": plan_settings, "load_start": os.getloadavg()[0],
           "commit": subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip(),
           "episodes": {}}
    for n in names:
        st = plan_settings if n == "oracle_plan" else {}
        t0 = time.perf_counter()
        eps = []
        for seed in seeds:
            r = run_episode(a.scenario, n, seed, scenario_overrides=ov, controller_settings=st)
            c = _controller(n, _key(st), a.scenario, _key(ov))
            extra = {k: v for k, v in c.stats.items() if k != "solver_failures"} if n == "oracle_plan" else {}
            eps.append({"seed": seed, "success": r["success"], "outcome": r["outcome"], "steps": r["steps"],
                        "decision_ms_median": r["decision_ms_median"], "decision_ms_p99": r["decision_ms_p99"],
                        **extra})
        wall = time.perf_counter() - t0
        k = sum(e["success"] for e in eps)
        lo, hi = wilson_interval(k, len(eps))
        out["episodes"][n] = eps
        out.setdefault("summary", {})[n] = {"successes": k, "episodes": len(eps), "rate": k / len(eps),
                                           "wilson95": [lo, hi], "wall_s": wall,
                                           "decision_ms_median_of_medians": float(np.median([e["decision_ms_median"] for e in eps])),
                                           "decision_ms_p99_median": float(np.median([e["decision_ms_p99"] for e in eps]))}
        print(n, out["summary"][n], flush=True)
    if len(names) == 2:
        A, B = (np.array([e["success"] for e in out["episodes"][n]]) for n in names)
        b, c = int(np.sum(A & ~B)), int(np.sum(~A & B))
        out["paired"] = {"both": int(np.sum(A & B)), f"only_{names[0]}": b, f"only_{names[1]}": c,
                         "neither": int(np.sum(~A & ~B)), "mcnemar_p": sign_test(b, c)}
        print(out["paired"])
    out["load_end"] = os.getloadavg()[0]
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
