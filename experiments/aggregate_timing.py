"""Wall time per step of ``mrinav/Aggregate-v0``: the compiled loop against the Python path, A/B.

Usage: ``python experiments/aggregate_timing.py [ROUNDS] [STEPS] [--id ID] [--brownian] [--numpy-kernels] [--json FILE]``

Both backends (``backend="compiled"`` and the reference ``backend="python"``) are built in
the same process, warmed up, then timed in interleaved rounds (compiled, python, compiled,
…), each round the mean of STEPS steps with random actions (default 5 rounds × 30 steps;
the compiled rounds cycle the same actions 10 times, so that a round lasts tens of ms, as
long as a few scheduler slices); prints the medians, every round, their ratio and the load
average at the start and end. The final positions of both after the same seeded actions are
compared too. With ``--numpy-kernels`` a third env, ``backend="numpy"`` (the Python path on
the engine's NumPy force kernels), is timed in the same rounds. The measurement is
:func:`mrinav.bench.aggregate.backend_speed`, the one ``mrinav bench aggregate`` reports as
``loop_speed``.
"""

from __future__ import annotations

import argparse
import json

from mrinav.bench.aggregate import backend_speed


def main(rounds: int = 5, steps: int = 30, env_id: str = "mrinav/Aggregate-v0", json_path=None,
         numpy_kernels: bool = False, **kwargs) -> dict:
    out = {"kwargs": kwargs, **backend_speed(env_id, rounds, steps, repeat=10, numpy_kernels=numpy_kernels, **kwargs)}
    med, diff = out["median_s_per_step"], out["max_position_difference_radii_after_10_steps"]
    load0, load1 = out["load_average_start"], out["load_average_end"]
    if json_path:                       # before printing: a closed pipe must not lose it
        with open(json_path, "w") as f:
            json.dump(out, f, indent=1)
    print(f"{env_id} {kwargs or ''}: compiled {1e3 * med['compiled']:.3f} ms, python {1e3 * med['python']:.2f} ms "
          f"per step (medians of {rounds} interleaved rounds of {steps} steps); speed-up {out['speedup']:.0f}x; "
          f"positions after 10 steps differ by {diff:.2g} radii; load average {load0[0]:.2f} -> {load1[0]:.2f}")
    if numpy_kernels:
        print(f"  numpy kernels {1e3 * med['numpy']:.2f} ms per step; speed-up {out['speedup_numpy']:.0f}x; positions "
              f"after 10 steps differ by {out['max_position_difference_radii_after_10_steps_numpy']:.2g} radii")
    for b, times in out["rounds_s_per_step"].items():
        print(f"  {b}: " + ", ".join(f"{1e3 * x:.3f}" for x in times) + " ms")
    return out


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rounds", nargs="?", type=int, default=5)
    p.add_argument("steps", nargs="?", type=int, default=30)
    p.add_argument("--id", default="mrinav/Aggregate-v0")
    p.add_argument("--brownian", action="store_true", help="switch Brownian motion on")
    p.add_argument("--numpy-kernels", action="store_true",
                   help="time backend='numpy' too (the Python path on the engine's NumPy force kernels)")
    p.add_argument("--json", default=None)
    a = p.parse_args()
    main(a.rounds, a.steps, a.id, a.json, a.numpy_kernels, **({"brownian": True} if a.brownian else {}))
