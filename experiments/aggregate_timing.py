"""Wall time per step of ``mrinav/Aggregate-v0``: the compiled loop against the Python path, A/B.

Usage: ``python experiments/aggregate_timing.py [ROUNDS] [STEPS] [--id ID] [--json FILE]``

Both backends (``backend="compiled"`` and the reference ``backend="python"``) are built in
the same process, warmed up, then timed in interleaved rounds (compiled, python, compiled,
…), each round the mean of STEPS steps with random actions (default 5 rounds × 30 steps;
the compiled rounds cycle the same actions 10 times, so that a round lasts tens of ms);
prints the medians, every round, their ratio and the load average at the start and end.
The final positions of both after the same seeded actions are compared too.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import gymnasium as gym
import numpy as np

import mrinav  # noqa: F401  (registers the environments)


def _round(env, actions, repeat: int = 1) -> float:
    t = time.perf_counter()
    for _ in range(repeat):
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
    return (time.perf_counter() - t) / (len(actions) * repeat)


def main(rounds: int = 5, steps: int = 30, env_id: str = "mrinav/Aggregate-v0", json_path=None, **kwargs) -> dict:
    load0 = os.getloadavg()
    envs = {b: gym.make(env_id, backend=b, **kwargs) for b in ("compiled", "python")}
    rng = np.random.default_rng(0)
    space = envs["compiled"].action_space
    actions = [rng.uniform(space.low, space.high).astype(np.float32) for _ in range(steps)]
    final = {}
    for b, env in envs.items():          # same seed, same actions: compare the trajectories
        env.reset(seed=0)
        for a in actions[:10]:
            env.step(a)
        final[b] = env.unwrapped.state.positions.copy()
        env.reset(seed=0)
        for a in actions[:3]:            # warm-up (compilation, caches)
            env.step(a)
    times = {b: [] for b in envs}
    for _ in range(rounds):
        for b, env in envs.items():
            # the compiled rounds cycle the actions 10 times (≈ 0.05 s, as long as a few
            # scheduler slices: a round of 30 compiled steps alone lasts only ≈ 5 ms)
            times[b].append(_round(env, actions, 10 if b == "compiled" else 1))
    load1 = os.getloadavg()
    med = {b: float(np.median(t)) for b, t in times.items()}
    diff = float(np.max(np.abs(final["compiled"] - final["python"])) / envs["compiled"].unwrapped.radius)
    out = {"env": env_id, "kwargs": kwargs, "rounds": rounds, "steps": steps,
           "median_s_per_step": med, "rounds_s_per_step": times, "speedup": med["python"] / med["compiled"],
           "max_position_difference_radii_after_10_steps": diff, "load_average_start": load0,
           "load_average_end": load1}
    if json_path:                       # before printing: a closed pipe must not lose it
        with open(json_path, "w") as f:
            json.dump(out, f, indent=1)
    print(f"{env_id} {kwargs or ''}: compiled {1e3 * med['compiled']:.3f} ms, python {1e3 * med['python']:.2f} ms "
          f"per step (medians of {rounds} interleaved rounds of {steps} steps); speed-up {out['speedup']:.0f}x; "
          f"positions after 10 steps differ by {diff:.2g} radii; load average {load0[0]:.2f} -> {load1[0]:.2f}")
    for b in envs:
        print(f"  {b}: " + ", ".join(f"{1e3 * x:.3f}" for x in times[b]) + " ms")
    return out


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rounds", nargs="?", type=int, default=5)
    p.add_argument("steps", nargs="?", type=int, default=30)
    p.add_argument("--id", default="mrinav/Aggregate-v0")
    p.add_argument("--brownian", action="store_true", help="switch Brownian motion on")
    p.add_argument("--json", default=None)
    a = p.parse_args()
    main(a.rounds, a.steps, a.id, a.json, **({"brownian": True} if a.brownian else {}))
