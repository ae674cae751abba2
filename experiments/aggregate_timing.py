"""Wall time per step of ``mrinav/Aggregate-v0`` (default scene, random actions).

Usage: ``python experiments/aggregate_timing.py [ROUNDS] [STEPS]`` — prints the median over
ROUNDS (default 5) of the mean time of STEPS (default 30) steps, and every round. To compare
two versions, run it alternately in both checkouts (the machine is shared and noisy).
"""

import sys
import time

import gymnasium as gym
import numpy as np

import mrinav  # noqa: F401  (registers the environments)


def main(rounds: int = 5, steps: int = 30) -> None:
    env = gym.make("mrinav/Aggregate-v0")
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(5):                      # compile / warm up
        env.step(env.action_space.sample())
    ts = []
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()
        ts.append((time.perf_counter() - t) / steps)
    print(f"Aggregate-v0: median {1e3 * np.median(ts):.2f} ms per step over {rounds} rounds of {steps} steps "
          f"({', '.join(f'{1e3 * x:.2f}' for x in ts)} ms)")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
