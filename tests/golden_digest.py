"""Digests of seeded trajectories of every registered v0 id (the bytes the v0 ids must keep), and
of the Aggregate ids of a later version (they keep their bytes too; ``Aggregate-size-v1``'s
digests were recorded from main 7341862, before the compiled loop drew its own numbers and
blocked its pair sum).

``python tests/golden_digest.py --write`` records them in ``tests/golden/v0_digests.json``;
``tests/test_v0_bytes.py`` recomputes them and compares. A digest is the SHA-256 of the
observations (float64 bytes), rewards, terminated and truncated flags of ``steps`` steps
under seeded uniform random actions, with ``reset(seed=seed)`` at the start and a plain
``reset()`` after every episode end (so autoreset and carried state are covered too).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import warnings
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).parent / "golden" / "v0_digests.json"

#: (id, steps) per digest: long enough to cross junctions and end episodes on the short tasks.
CASES = [("mrinav/Navigate-v0", 300)] + [
    (f"mrinav/Navigate-{s}-v0", 200) for s in
    ("phantom", "phantom_swarm", "tree3d", "artery_clinical", "arteriole_bead", "bifurcation_heat",
     "tree_lookahead", "swarm_injection")] + [("mrinav/Aggregate-v0", 20), ("mrinav/Aggregate-size-v0", 20),
                        ("mrinav/Aggregate-size-v1", 20)]
SEEDS = (3, 11)
VECTOR_CASES = [("mrinav/Navigate-v0", 4, 100), ("mrinav/Navigate-tree_lookahead-v0", 4, 100)]


def _feed(h, obs, rew, term, trunc):
    h.update(np.ascontiguousarray(np.asarray(obs, dtype=np.float64)).tobytes())
    h.update(np.asarray(rew, dtype=np.float64).tobytes())
    h.update(np.asarray(term, dtype=np.bool_).tobytes())
    h.update(np.asarray(trunc, dtype=np.bool_).tobytes())


def _rollout_digest(env, seed: int, steps: int, reset_when_done: bool) -> str:
    """Digest of ``steps`` seeded uniform random actions on ``env`` (closed after);
    ``reset_when_done``: reset after a terminated or truncated step (a single env; a
    vector env resets itself)."""
    rng = np.random.default_rng(seed)
    h = hashlib.sha256()
    obs, _ = env.reset(seed=seed)
    _feed(h, obs, 0.0, False, False)
    space = env.action_space
    lo, hi = np.asarray(space.low, dtype=float), np.asarray(space.high, dtype=float)
    for _ in range(steps):
        a = rng.uniform(lo, hi).astype(space.dtype)
        obs, rew, term, trunc, _ = env.step(a)
        _feed(h, obs, rew, term, trunc)
        if reset_when_done and (term or trunc):
            obs, _ = env.reset()
            _feed(h, obs, 0.0, False, False)
    env.close()
    return h.hexdigest()


def digest(env_id: str, seed: int, steps: int) -> str:
    import gymnasium as gym

    import mrinav  # noqa: F401  (registers the ids)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make(env_id)
    return _rollout_digest(env, seed, steps, reset_when_done=True)


def vector_digest(env_id: str, n: int, seed: int, steps: int) -> str:
    import gymnasium as gym

    import mrinav  # noqa: F401

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    return _rollout_digest(env, seed, steps, reset_when_done=False)


def compute_all() -> dict:
    out = {}
    for env_id, steps in CASES:
        for s in SEEDS:
            out[f"{env_id}|seed={s}|steps={steps}"] = digest(env_id, s, steps)
    for env_id, n, steps in VECTOR_CASES:
        out[f"{env_id}|vector={n}|seed={SEEDS[0]}|steps={steps}"] = vector_digest(env_id, n, SEEDS[0], steps)
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--write", action="store_true", help="record the digests (only on the commit that defines them)")
    args = ap.parse_args()
    d = compute_all()
    if args.write:
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps(d, indent=1, sort_keys=True) + "\n")
    print(json.dumps(d, indent=1, sort_keys=True))
