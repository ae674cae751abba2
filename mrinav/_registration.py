"""Registers mrinav's Gymnasium environments (imported by ``mrinav/__init__.py``).

- ``mrinav/Navigate-v0``: :class:`mrinav.envs.navigate.NavigateEnv` with any ``scenario=``
  (default ``phantom``), vector entry point :class:`mrinav.envs.vector.NavigateVectorEnv`.
  Its time limit is the scenario's own ``max_episode_steps`` (the entry point
  :func:`mrinav.envs.navigate.make_navigate_env` wraps the env in a ``TimeLimit`` of that
  length; the vector env reads it from the scenario), the same limit ``mrinav navigate``
  uses. ``gym.make(..., max_episode_steps=N)`` adds an outer limit N.
- ``mrinav/Navigate-<scenario>-v0``, one per preset of :data:`mrinav.envs.scenarios.SCENARIOS`
  (the task ladder): the preset fixed, ``max_episode_steps`` its own limit (in the spec,
  from :data:`TASK_STEPS`, the table the presets read their limits from).
- ``mrinav/Navigate-v1`` and ``mrinav/Navigate-<scenario>-v1`` (every preset but the swarm
  task, :data:`NO_V1`; the estimation rung ``tree_estimation`` has a v1 id only, :data:`NO_V0`), registered from the same table: the same tasks with the version 1
  body motion (:mod:`mrinav.nav.dynamics_v1`: continuous junctions, error-controlled
  integration; ``gym.make(id, tolerance=...)``). The v0 ids behave exactly as before and
  emit a ``DeprecationWarning`` naming their v1 id when made.
- ``mrinav/Aggregate-v0``: :class:`mrinav.envs.aggregate.AggregateEnv` (no ``reward_threshold``:
  its return grows with the episode length and the scene, and no "solved" level is defined).
- ``mrinav/Aggregate-size-v0``: the size-regulation preset, :func:`mrinav.envs.aggregate.make_size_env`
  (:data:`mrinav.envs.aggregate.SIZE_TASK`); no ``TimeLimit``: the episode terminates at its
  own time budget, where its success is judged.
- ``mrinav/Aggregate-size-v1``: the same task with the dipole sum cut at 4 diameters
  (:data:`mrinav.envs.aggregate.SIZE_TASK_V1`, :func:`mrinav.envs.aggregate.make_size_env_v1`):
  the compiled loop sums over its neighbour list.

Every navigation id but those in :data:`TASK_THRESHOLDS` (the swarm tasks, 5.0) has
``reward_threshold`` = :data:`REWARD_THRESHOLD` (8.0): a policy
"solves" a task when its mean episode return (default reward weights) reaches it. A
single-body success returns ≈ 10–11 (10 for the arrival, ≈ 1 of route progress, minus
effort) and a failure ≈ −9.5, so 8.0 means about nine episodes in ten reach the target
(the measured returns of the baselines are in docs/environments.md, "Solved"). With other weights (``terminal_reward=`` …) the threshold does not apply.
"""

from __future__ import annotations

#: The task table: scenario preset → its ``max_episode_steps``, one ``mrinav/Navigate-<scenario>-v0``
#: id each. The one place the limits are written: the presets of
#: :data:`mrinav.envs.scenarios.SCENARIOS` read their default limit from here, and registering
#: reads it without importing any physics (tests/test_ladder.py checks both tables name the same presets).
TASK_STEPS = {"phantom": 400, "phantom_swarm": 400, "tree3d": 800, "artery_clinical": 200, "arteriole_bead": 100,
              "bifurcation_heat": 120, "tree_lookahead": 150, "swarm_injection": 400, "tree_estimation": 150}


#: Mean episode return (default reward weights) at which a navigation task counts as solved.
REWARD_THRESHOLD = 8.0
#: Per-task thresholds where the task's reward differs (the swarm tasks weight bodies by
#: magnetic volume: a return ≈ 1 + 10 (f − l) for delivered fraction f and lost fraction l;
#: 5.0 is a mean delivered fraction of ≈ 0.7 with the rest lost).
TASK_THRESHOLDS = {"swarm_injection": 5.0}


#: Scenarios without a v1 id (the swarm path keeps the v0 motion).
NO_V1 = frozenset({"swarm_injection"})
#: Scenarios without a v0 id (rungs that need the v1 motion: a per-episode body).
NO_V0 = frozenset({"tree_estimation"})


def task_id(scenario: str, version: int = 0) -> str:
    """The registered id of a preset's task, ``mrinav/Navigate-<scenario>-v<version>``."""
    return f"mrinav/Navigate-{scenario}-v{version}"


def task_ids(version: int) -> list[str]:
    """Every per-task id of a physics version (v0: all but :data:`NO_V0`; v1: all but :data:`NO_V1`)."""
    return [task_id(n, version) for n in TASK_STEPS if n not in (NO_V0 if version == 0 else NO_V1)]


def register_envs() -> None:
    """Register the environments once (importing gymnasium only here).

    Version 0 ids (fixed sub-steps, the junction clamp) keep their behaviour and warn that
    version 1 supersedes them (:func:`mrinav.envs.navigate.make_navigate_env_v0`); version 1
    ids move the bodies with :mod:`mrinav.nav.dynamics_v1` (``gym.make(id, tolerance=...)``).
    """
    from gymnasium.envs.registration import register, registry

    if "mrinav/Navigate-v0" not in registry:
        register(id="mrinav/Navigate-v0", entry_point="mrinav.envs.navigate:make_navigate_env_v0",
                 vector_entry_point="mrinav.envs.vector:make_vector_env_v0", reward_threshold=REWARD_THRESHOLD)
    if "mrinav/Navigate-v1" not in registry:
        register(id="mrinav/Navigate-v1", entry_point="mrinav.envs.navigate:make_navigate_env",
                 vector_entry_point="mrinav.envs.vector:NavigateVectorEnv", reward_threshold=REWARD_THRESHOLD,
                 kwargs={"physics": "v1"})
    for name, steps in TASK_STEPS.items():
        for version in (0, 1):
            tid = task_id(name, version)
            if (version == 1 and name in NO_V1) or (version == 0 and name in NO_V0) or tid in registry:
                continue
            kwargs = {"scenario": name} if version == 0 else {"scenario": name, "physics": "v1"}
            register(id=tid, entry_point="mrinav.envs.navigate:" + ("make_task_env_v0" if version == 0 else "NavigateEnv"),
                     vector_entry_point="mrinav.envs.vector:" + ("make_vector_env_v0" if version == 0
                                                                  else "NavigateVectorEnv"),
                     max_episode_steps=steps, reward_threshold=TASK_THRESHOLDS.get(name, REWARD_THRESHOLD),
                     kwargs=kwargs)
    if "mrinav/Aggregate-v0" not in registry:
        register(id="mrinav/Aggregate-v0", entry_point="mrinav.envs.aggregate:AggregateEnv", max_episode_steps=200)
    if "mrinav/Aggregate-size-v0" not in registry:
        # the episode ends itself at its time budget (terminated, success judged there)
        register(id="mrinav/Aggregate-size-v0", entry_point="mrinav.envs.aggregate:make_size_env")
    if "mrinav/Aggregate-size-v1" not in registry:
        register(id="mrinav/Aggregate-size-v1", entry_point="mrinav.envs.aggregate:make_size_env_v1")


register_envs()
