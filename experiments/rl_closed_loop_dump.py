"""Closed-loop episodes of every shipped policy, dumped for comparison between code versions.

Each shipped policy acts on its own rung's `NavigateEnv` for seeds 20 000–20 005 (outside the
benchmark's and the training seeds' use; on bolus-train rungs 3 boluses per seed, the heat
carried over); the observations, actions and successes go to an NPZ file. Run it under two
versions of the code (e.g. two worktrees' virtual environments) and compare with
``--compare A.npz B.npz`` (exit status 1 if any array differs).

Usage:
    python experiments/rl_closed_loop_dump.py OUT.npz
    python experiments/rl_closed_loop_dump.py --compare old.npz new.npz
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def dump(path: str) -> None:
    from mrinav.envs.navigate import NavigateEnv
    from mrinav.rl.policy import Policy, shipped_policies

    out = {}
    for name, zpath in shipped_policies().items():
        meta = json.loads(zpath.with_suffix(".json").read_text())
        scn = meta["scenario"]
        pol = Policy(zpath)
        env = NavigateEnv(scn)
        obs_all, act_all, succ = [], [], []
        for s in range(6):
            o, _ = env.reset(seed=20_000 + s)
            for b in range(3 if scn == "bifurcation_heat" else 1):
                if b:
                    o, _ = env.reset()
                done = False
                while not done:
                    a = pol.act(o)
                    obs_all.append(o)
                    act_all.append(a)
                    o, _, term, trunc, info = env.step(a)
                    done = term or trunc
                succ.append(bool(info.get("success", False)))
        out[f"{name}_obs"] = np.array(obs_all)
        out[f"{name}_act"] = np.array(act_all)
        out[f"{name}_succ"] = np.array(succ)
        print(f"{name} ({scn}): {len(obs_all)} steps, {int(np.sum(succ))}/{len(succ)} successes")
    np.savez(path, **out)


def compare(a: str, b: str) -> int:
    x, y = np.load(a), np.load(b)
    bad = 0
    for k in sorted(set(x.files) | set(y.files)):
        if k not in x.files or k not in y.files:
            print(f"{k}: only in one file")
            bad += 1
        elif x[k].shape != y[k].shape or not np.array_equal(x[k], y[k]):
            print(f"{k}: differs (shapes {x[k].shape} / {y[k].shape})")
            bad += 1
        else:
            print(f"{k}: identical {x[k].shape}")
    return 1 if bad else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--compare", action="store_true")
    args = ap.parse_args()
    if args.compare:
        sys.exit(compare(*args.paths[:2]))
    dump(args.paths[0])


if __name__ == "__main__":
    main()
