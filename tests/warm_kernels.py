"""Warm numba's on-disk cache for the suite's costliest kernels, in disjoint groups.

``python tests/warm_kernels.py GROUP`` compiles (or loads from the cache) the kernels of one
group by making and stepping the environments that use them. ``tests/conftest.py`` runs the
groups in parallel processes before pytest-xdist's workers start, so that each costly kernel
is compiled once instead of once per worker (with an empty cache, as in CI, the workers
otherwise compile the same kernels side by side: most of a fresh run's time).

The groups follow the first-compile times of the kernels they build (measured with a
compile recorder over the suite and in CI's warm-up lines): the v1 entries share one costly
motion kernel and stay in one process. A kernel left
out only costs what it did before: the worker that needs it compiles it.
"""

from __future__ import annotations

import sys
import time
import warnings

import numpy as np


def _steps(env, n=2):
    env.reset(seed=0)
    for _ in range(n):
        env.step(env.action_space.sample())
    env.close()


def _single(env_id, **kw):
    import gymnasium as gym
    import mrinav.envs  # noqa: F401  (registers the ids)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        _steps(gym.make(env_id, **kw))


def _vector(env_id, parallel, **kw):
    import gymnasium as gym
    import mrinav.envs  # noqa: F401
    from mrinav.envs._core import PARALLEL_MIN_ENVS

    n = PARALLEL_MIN_ENVS + 1 if parallel else 4
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        env = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", parallel=parallel, **kw)
        env.reset(seed=0)
        act = np.zeros((n,) + env.single_action_space.shape, env.single_action_space.dtype)
        for _ in range(2):
            env.step(act)
        env.close()


#: group → list of (label, thunk); two groups for the suite's two workers
GROUPS: dict[str, list] = {
    # the v1 entries in one process: they share the v1 motion kernel (advance_kernel_v1), which
    # numba compiles once per process and links into each caller
    "a": [
        ("v1 single step", lambda: _single("mrinav/Navigate-v1")),
        ("v1 parallel driver", lambda: _vector("mrinav/Navigate-v1", True)),
        ("v1 sized step", lambda: _single("mrinav/Navigate-tree_estimation-v1")),
    ],
    "b": [
        ("v0 single step", lambda: _single("mrinav/Navigate-v0")),
        ("v0 parallel driver", lambda: _vector("mrinav/Navigate-v0", True)),
        ("swarm step", lambda: _single("mrinav/Navigate-swarm_injection-v0")),
        ("aggregation loop", lambda: _single("mrinav/Aggregate-size-v0")),
    ],
}


def main(argv: list[str]) -> int:
    for group in argv:
        for label, thunk in GROUPS[group]:
            t0 = time.perf_counter()
            thunk()
            print(f"warm {group}: {label} {time.perf_counter() - t0:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
