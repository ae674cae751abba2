"""Environment steps per second of the SB3 adapter on the ladder's rungs (random actions).

Usage: python experiments/rl_throughput.py [--seconds 2] [--envs 1 16 64]
Prints one line per rung and batch size with the 1-minute load average.
"""

import argparse
import os
import time

import numpy as np

from mrinav.envs.sb3 import NavigateSB3VecEnv


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--envs", type=int, nargs="+", default=[1, 16, 64])
    ap.add_argument("--rungs", nargs="+", default=["phantom", "bifurcation_heat", "tree_lookahead"])
    a = ap.parse_args()
    for scn in a.rungs:
        for n in a.envs:
            env = NavigateSB3VecEnv(n, scenario=scn)
            env.seed(0)
            env.reset()
            rng = np.random.default_rng(0)
            acts = rng.uniform(-1, 1, (64, n, env.action_space.shape[0]))
            for k in range(5):
                env.step(acts[k])
            t, k = time.perf_counter(), 0
            while time.perf_counter() - t < a.seconds:
                env.step(acts[k % 64])
                k += 1
            dt = time.perf_counter() - t
            print(f"{scn:18s} n_envs {n:3d}: {k * n / dt:9.0f} env-steps/s  (load {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
