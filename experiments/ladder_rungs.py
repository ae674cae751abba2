"""Success rates of baseline controllers and a privileged lookahead oracle on the task ladder.

Usage: python experiments/ladder_rungs.py [N] [--rungs a,b] [--boluses K] [--json FILE]

For each rung (registered id ``mrinav/Navigate-<scenario>-v0``) runs N paired seeds
(sub-environment i of a vector env seeded 0 is the single env seeded i, so every controller
sees the same N episodes) and prints successes with Wilson 95 % intervals. Controllers:

- ``zero``: no gradient; ``push``: :func:`mrinav.envs.policies.push_policy` (estimate-based);
- ``constant``: full command toward the first junction's target side plus full command
  against the root's flow (the phantom's (−1, −1)), held without feedback;
- ``push_brake``: push plus full command against the flow on the axis it leaves free;
- ``oracle``: :class:`mrinav.envs.ladder.LookaheadOracle` (privileged: true state),
  ``oracle_nobrake`` the same without braking.

With ``--boluses K`` (rungs with heat carried over) each environment then runs K boluses
in a row (autoreset continues the procedure: the coil's heat carries over) and the table
counts every bolus.
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np

import mrinav  # noqa: F401  (registers the environments)
from mrinav._registration import task_id
from mrinav.envs.ladder import LookaheadOracle


def wilson(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of k/n (the benchmark's, with z = 1.96 as these figures used)."""
    from mrinav.stats import wilson_interval

    return wilson_interval(k, n, z=1.96)


def _push(v, obs):
    f = v.observation_layout.slices()
    n = np.mean([obs[:, s] for s in f["divider_normal"]], axis=0)
    m = np.max(np.abs(n), axis=1, keepdims=True)
    return np.where(m > 1e-6, n / np.maximum(m, 1e-12), 0.0), f


def controllers(v):
    starts, dirs = v.params.tree[:2]
    root = int(np.flatnonzero(v.params.tree[6] < 0)[0])

    def zero(obs, st, t):
        return np.zeros((v.num_envs, v.params.dim), np.float32)

    def push(obs, st, t):
        return _push(v, obs)[0].astype(np.float32)

    def constant(obs, st, t):
        # taken from each episode's first observation (t == 0: a reset observation), then held
        a = np.clip(_push(v, obs)[0] - dirs[root], -1, 1).astype(np.float32)
        if "a" not in st:
            st["a"] = a
        st["a"][t == 0] = a[t == 0]
        return st["a"]

    def push_brake(obs, st, t):
        a, f = _push(v, obs)
        d = np.mean([obs[:, s] for s in f["direction"]], axis=0)
        has = np.any(a != 0, axis=1, keepdims=True)
        return np.where(has, np.clip(a - d, -1, 1), 0.0).astype(np.float32)

    orc = LookaheadOracle(v.scenario, v.params)
    orc0 = LookaheadOracle(v.scenario, v.params, brake=0.0)
    return {"zero": zero, "push": push, "constant": constant, "push_brake": push_brake,
            "oracle": lambda obs, st, t: orc(v.core), "oracle_nobrake": lambda obs, st, t: orc0(v.core)}


def run(v, pol, boluses: int = 1):
    """Successes and counts over the first ``boluses`` episodes of every sub-env."""
    obs, _ = v.reset(seed=0)
    B = v.num_envs
    count = np.zeros(B, int)
    wins = np.zeros(B, int)
    st: dict = {}
    t = np.zeros(B, int)
    gsum = np.zeros((B, v.params.dim))
    nsteps = 0
    for _ in range(boluses * (v.max_episode_steps + 2)):
        a = pol(obs, st, t)
        obs, r, term, trunc, info = v.step(a)
        live = count < boluses
        gsum[live] += np.abs(v.core.peak[live])
        nsteps += int(live.sum())
        end = (term | trunc) & live
        wins[end] += info["success"][end]
        count[end] += 1
        t += 1
        t[term | trunc] = -1    # NEXT_STEP autoreset: the next step only resets
        if (count >= boluses).all():
            break
    return int(wins.sum()), int(count.sum()), gsum.sum(axis=0) / max(nsteps, 1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", nargs="?", type=int, default=200)
    ap.add_argument("--rungs", default="phantom,bifurcation_heat,tree_lookahead,artery_clinical,arteriole_bead")
    ap.add_argument("--boluses", type=int, default=1)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = []
    print("| rung | controller | boluses | successes / n | rate | Wilson 95 % | mean abs plateau [mT/m] |")
    print("|---|---|---|---|---|---|---|")
    for rung in args.rungs.split(","):
        v = gym.make_vec(task_id(rung), num_envs=args.n, vectorization_mode="vector_entry_point", privileged=True)
        v = v.unwrapped if hasattr(v, "unwrapped") else v
        for name, pol in controllers(v).items():
            k, n, g = run(v, pol, args.boluses)
            lo, hi = wilson(k, n)
            rows.append({"rung": rung, "controller": name, "boluses": args.boluses, "successes": k, "n": n,
                         "wilson95": [lo, hi], "mean_abs_gradient_T_per_m": g.tolist()})
            print(f"| {rung} | {name} | {args.boluses} | {k}/{n} | {k / n:.2f} | [{lo:.2f}, {hi:.2f}] | "
                  f"{', '.join(f'{1e3 * x:.1f}' for x in g)} |", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
