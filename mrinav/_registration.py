"""Registers mrinav's Gymnasium environments (imported by ``mrinav/__init__.py``).

- ``mrinav/Navigate-v0``: :class:`mrinav.envs.navigate.NavigateEnv`, vector entry point
  :class:`mrinav.envs.vector.NavigateVectorEnv`; ``max_episode_steps`` 400 (a TimeLimit).
- ``mrinav/Aggregate-v0``: :class:`mrinav.envs.aggregate.AggregateEnv`.
"""

from __future__ import annotations


def register_envs() -> None:
    """Register the environments once (importing gymnasium only here)."""
    from gymnasium.envs.registration import register, registry

    if "mrinav/Navigate-v0" not in registry:
        register(id="mrinav/Navigate-v0", entry_point="mrinav.envs.navigate:NavigateEnv",
                 vector_entry_point="mrinav.envs.vector:NavigateVectorEnv", max_episode_steps=400)
    if "mrinav/Aggregate-v0" not in registry:
        register(id="mrinav/Aggregate-v0", entry_point="mrinav.envs.aggregate:AggregateEnv", max_episode_steps=200)


register_envs()
