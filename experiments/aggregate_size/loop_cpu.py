"""CPU time per simulator step of a size-task id: the compiled loop, its draws, both env paths.

Usage: ``python experiments/aggregate_size/loop_cpu.py [--id ID] [--seconds S] [--json FILE]``

Process CPU time (``time.process_time``), not wall time: on a shared machine a process's
share of the cores changes from second to second, which moves wall-time figures of pieces
timed at different moments against each other; CPU time moves much less. Both backends of
the id are built in this process, seeded alike and stepped into a state with contacts (20
seeded random actions); then, in 7 interleaved rounds of ``S``/7 seconds each (medians):

* ``loop_draws_inside``: ``MultiStep.advance(..., rng=)``, the loop drawing its Brownian
  numbers as it goes (what the compiled env step calls);
* ``loop_noise_given``: ``MultiStep.advance(..., noise=)`` on draws made beforehand: the
  loop without its draws;
* ``numpy_draws``: ``MultiStep.draw_noise`` (NumPy's ``standard_normal``, the numbers the
  Python path draws);
* ``env_compiled``, ``env_python``: an env step (5 seeded random actions) of each backend.

All per simulator step [s]; ``speedup`` = env_python / env_compiled.
"""

from __future__ import annotations

import argparse
import json
import os
import time
import warnings

import gymnasium as gym
import numpy as np

import mrinav.envs  # noqa: F401  (registers the ids)


def _cpu(fn, seconds: float, rounds: int = 7) -> list[float]:
    out = []
    for _ in range(rounds):
        t0 = time.process_time()
        n = 0
        while time.process_time() - t0 < seconds / rounds:
            fn()
            n += 1
        out.append((time.process_time() - t0) / n)
    return out


def measure(env_id: str = "mrinav/Aggregate-size-v1", seconds: float = 3.0) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        envs = {b: gym.make(env_id, backend=b) for b in ("compiled", "python")}
    rng = np.random.default_rng(0)
    space = envs["compiled"].action_space
    actions = [rng.uniform(space.low, space.high).astype(np.float32) for _ in range(20)]
    for env in envs.values():
        env.reset(seed=0)
        for a in actions:
            env.step(a)
    u = envs["compiled"].unwrapped
    st, spa = u._stepper, u.steps_per_action
    b0, grad = u._command(actions[0])
    s0 = u.state
    g = np.random.default_rng(1)
    noise = st.draw_noise(g, spa).copy()

    def env_steps(env):
        def f():
            for a in actions[:5]:
                _, _, term, trunc, _ = env.step(a)
                if term or trunc:
                    env.reset()
        return f

    pieces = {
        "loop_draws_inside": (lambda: st.advance(s0, spa, u.dt, b0, grad, rng=g), spa, 1.0),
        "loop_noise_given": (lambda: st.advance(s0, spa, u.dt, b0, grad, noise=noise), spa, 1.0),
        "numpy_draws": (lambda: st.draw_noise(g, spa), spa, 1.0),
        "env_compiled": (env_steps(envs["compiled"]), 5 * spa, 1.0),
        "env_python": (env_steps(envs["python"]), 5 * spa, 2.0),
    }
    load0 = os.getloadavg()
    rounds = {k: [] for k in pieces}
    for r in range(7):                  # interleaved: one round of each piece in turn
        for k, (fn, per, weight) in pieces.items():
            rounds[k].extend(x / per for x in _cpu(fn, weight * seconds / 7, rounds=1))
    med = {k: float(np.median(v)) for k, v in rounds.items()}
    return {"env": env_id, "n": int(st.particles.n), "steps_per_action": spa,
            "contacts_in_state": int(s0.contacts.pairs.shape[0]),
            "cpu_s_per_sim_step": med, "rounds": rounds, "speedup": med["env_python"] / med["env_compiled"],
            "load_average_start": load0, "load_average_end": os.getloadavg()}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--id", default="mrinav/Aggregate-size-v1")
    p.add_argument("--seconds", type=float, default=3.0, help="CPU seconds per piece over the 7 rounds")
    p.add_argument("--json", default=None)
    a = p.parse_args()
    out = measure(a.id, a.seconds)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    med = out["cpu_s_per_sim_step"]
    print(f"{out['env']}: N = {out['n']}, {out['contacts_in_state']} contacts; CPU us per simulator step "
          f"(medians of 7 rounds); load {out['load_average_start'][0]:.2f} -> {out['load_average_end'][0]:.2f}")
    for k, v in med.items():
        print(f"  {k}: {1e6 * v:.3f}")
    print(f"  speed-up (env python / env compiled): {out['speedup']:.1f}x")


if __name__ == "__main__":
    main()
