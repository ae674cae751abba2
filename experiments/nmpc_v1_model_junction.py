"""The NMPC on the hard rung with v1 motion (``Navigate-tree_lookahead-v1``): its route model's
junction ``model_junction`` "v0" against "v1", paired on the development seeds 5000-5099
(the benchmark's episode, :func:`mrinav.bench.rollout.run_episode`, one process).

    python experiments/nmpc_v1_model_junction.py --junction v0 --out a.json

The figures (docs/physics.md) are in ``experiments/nmpc_v1_model_junction_dev.json``.
"""

from __future__ import annotations

import argparse
import json
import time

from mrinav.bench.rollout import run_episode

p = argparse.ArgumentParser()
p.add_argument("--junction", choices=("v0", "v1"), required=True)
p.add_argument("--first", type=int, default=5000)
p.add_argument("--n", type=int, default=100)
p.add_argument("--substeps", type=int, nargs=2, default=None, help="model_substeps (default: the NMPC's)")
p.add_argument("--out", required=True)
a = p.parse_args()
rows = []
t0 = time.time()
for sd in range(a.first, a.first + a.n):
    r = run_episode("tree_lookahead", "nmpc", sd, scenario_overrides={"physics": "v1"},
                    controller_settings={"model_junction": a.junction,
                                         **({"model_substeps": list(a.substeps)} if a.substeps else {})})
    rows.append({k: r[k] for k in ("seed", "success", "outcome", "steps", "decision_ms_median", "solver_failures")})
    with open(a.out, "w") as fh:
        json.dump({"junction": a.junction, "substeps": a.substeps, "wall_s": time.time() - t0, "episodes": rows}, fh)
print(a.junction, sum(r["success"] for r in rows), "/", len(rows), f"{time.time() - t0:.0f} s")
