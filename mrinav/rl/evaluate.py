"""Batched evaluation of a policy on seeded episodes (or bolus trains) of a task.

Seeds. ``mrinav bench controllers`` evaluates on ``10 000 + S + i``; training and tuning
use seeds below 10 000, split so that nothing a training run selects on is reported:

| seeds | use |
|---|---|
| ``100·K + i`` (< 9000) | sub-environment ``i`` of ``mrinav train --seed K`` |
| 9000–9499 (:data:`VALIDATION_SEED_BASE`) | the evaluation callback during training (curves, best-policy selection) |
| 9500–9999 (:data:`HELDOUT_SEED_BASE`) | the final evaluation in ``summary.json`` (never selected on) |
| ≥ 10 000 | the controller benchmark |

:func:`evaluate` runs one :class:`~mrinav.envs.sb3.NavigateSB3VecEnv` with one
sub-environment per seed (sub-environment ``i`` seeded ``s_i`` plays exactly the single
environment seeded ``s_i``), so N episodes cost about one batched episode. With
``boluses = K > 1`` each seed is a train: the seeded first bolus and K − 1 more, the coil's
heat carried over (the benchmark's bolus-train mode).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from mrinav.config import ConfigError
from mrinav.stats import wilson_interval

#: Seeds of the evaluation callback during training (best-policy selection).
VALIDATION_SEED_BASE = 9_000
#: Seeds of the final evaluation of a training run.
HELDOUT_SEED_BASE = 9_500
#: Largest training seed + 1.
TRAIN_SEED_LIMIT = 9_000
#: Sub-environment stride of training seeds (sub-environment i of run K: 100 K + i).
TRAIN_SEED_STRIDE = 100


def training_seed(seed: int, n_envs: int) -> int:
    """First sub-environment seed of ``mrinav train --seed K`` (ConfigError outside the range)."""
    if seed < 0 or n_envs > TRAIN_SEED_STRIDE or TRAIN_SEED_STRIDE * seed + n_envs > TRAIN_SEED_LIMIT:
        raise ConfigError(f"--seed = {seed} with {n_envs} environments: allowed 0 ≤ seed, "
                          f"{TRAIN_SEED_STRIDE}·seed + n_envs ≤ {TRAIN_SEED_LIMIT}, n_envs ≤ {TRAIN_SEED_STRIDE} "
                          f"(training seeds stay below the validation seeds {VALIDATION_SEED_BASE}+)")
    return TRAIN_SEED_STRIDE * seed


def seed_block(base: int, n: int) -> list[int]:
    if n > 500:
        raise ConfigError(f"{n} evaluation trains: allowed ≤ 500 per seed block")
    return [base + i for i in range(n)]


def evaluate(act: Callable[[np.ndarray], np.ndarray], scenario, seeds, boluses: int = 1, world=None,
             privileged: bool = False, max_episode_steps="scenario") -> dict:
    """Play every seed (a train of ``boluses`` episodes from a seeded reset) with
    ``act(obs [B, n]) -> actions [B, dim]``; returns ``{"episodes": [...], "successes",
    "n", "success_rate", "success_ci", "mean_return", "mean_length"}`` (``episodes``:
    seed, bolus, success, return, length)."""
    from mrinav.envs.sb3 import NavigateSB3VecEnv

    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ConfigError("evaluate: at least one seed")
    v = NavigateSB3VecEnv(len(seeds), scenario, max_episode_steps, privileged=privileged, world=world)
    v.seed_each(seeds)
    obs = v.reset()
    done_count = np.zeros(len(seeds), dtype=np.int64)
    episodes: list[dict] = []
    while done_count.min() < boluses:
        obs, _, dones, infos = v.step(act(obs))
        for i in np.flatnonzero(dones):
            if done_count[i] < boluses:
                ep = infos[i]["episode"]
                episodes.append({"seed": seeds[i], "bolus": int(done_count[i]), "success": bool(infos[i]["is_success"]),
                                 "return": float(ep["r"]), "length": int(ep["l"])})
            done_count[i] += 1
    episodes.sort(key=lambda e: (e["seed"], e["bolus"]))
    k = sum(e["success"] for e in episodes)
    n = len(episodes)
    lo, hi = wilson_interval(k, n)
    return {"episodes": episodes, "successes": k, "n": n, "success_rate": k / n, "success_ci": [lo, hi],
            "mean_return": float(np.mean([e["return"] for e in episodes])),
            "mean_length": float(np.mean([e["length"] for e in episodes])), "seeds": [seeds[0], seeds[-1]],
            "boluses": int(boluses)}


__all__ = ["VALIDATION_SEED_BASE", "HELDOUT_SEED_BASE", "TRAIN_SEED_LIMIT", "TRAIN_SEED_STRIDE", "training_seed",
           "seed_block", "evaluate"]
