"""DEM runs of about 1e4 steps, for whole-process A/B timing of two checkouts of the engine
(as quoted in docs/engine.md, "Force terms: the registry").

Usage: python experiments/dem_step_timing.py {loop,python,env}
- ``loop``: the compiled multi-step loop, 8 calls of 1e4 steps each of ``chains-80`` (80
  spheres, channel walls, Poiseuille flow) and ``size-regulation`` (30 spheres, Brownian);
- ``python``: 1e4 overdamped steps of ``three-particles`` through the Python integrator;
- ``env``: 40 actions of ``mrinav/Aggregate-v0`` (250 DEM steps each).
Time each with ``/usr/bin/time -v`` (or any whole-process timer), alternating the two
checkouts (``PYTHONPATH=<checkout>``), several runs after a warm-up (the first run compiles).
"""

import sys
import time

import numpy as np

from mrinav.dem import State
from mrinav.dem.simulate import prepare


def loop():
    from mrinav.dem.multistep import MultiStep

    for scene in ("chains-80", "size-regulation"):
        pr = prepare(scene)
        ms = MultiStep(pr.plan.integrator, pr.particles, pr.plan.physics)
        st = State.at_rest(pr.positions)
        rng = np.random.default_rng(0)
        t0 = time.perf_counter()
        for _ in range(8):
            if ms.brownian:
                ms.draw_noise(rng, 10_000)
            st, status, _, taken = ms.advance(st, 10_000, pr.plan.dt)
            assert status == 0 and taken == 10_000, (scene, status, taken)
        print(f"{scene}: 8e4 steps in {time.perf_counter() - t0:.3f} s")


def python():
    from mrinav.dem.integrators import make_integrator

    pr = prepare("three-particles")
    it = make_integrator(pr.plan.integrator)
    st = State.at_rest(pr.positions)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(10_000):
        st = it.step(st, pr.particles, pr.plan.physics, pr.plan.dt, rng)
    print(f"three-particles: 1e4 Python steps in {time.perf_counter() - t0:.3f} s")


def env():
    import gymnasium as gym

    import mrinav  # noqa: F401  (registers the ids)

    e = gym.make("mrinav/Aggregate-v0")
    e.reset(seed=0)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(40):
        _, _, term, trunc, _ = e.step(rng.uniform(-1, 1, e.action_space.shape).astype(np.float32))
        if term or trunc:
            e.reset()
    print(f"Aggregate-v0: 40 actions in {time.perf_counter() - t0:.3f} s")


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "loop"
    {"loop": loop, "python": python, "env": env}[what]()
