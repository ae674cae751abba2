"""A controller registered for one test only (imported by the benchmark tests)."""

from __future__ import annotations

import contextlib

from mrinav.bench import rollout
from mrinav.controllers import register_controller, unregister_controller


@contextlib.contextmanager
def temporary_controller(name: str, cls):
    """Register ``cls`` as controller ``name`` for the ``with`` block, then remove it; the
    rollout's cache of built controllers is emptied on entry and on exit (so no other test
    sees a controller built from it)."""
    register_controller(name, cls, replace=True)
    rollout._controller.cache_clear()
    try:
        yield cls
    finally:
        unregister_controller(name)
        rollout._controller.cache_clear()
