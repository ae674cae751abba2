"""Helpers for tests that drive a navigation core (``env.unwrapped.core``) directly."""

from __future__ import annotations

import numpy as np


def reset_ended(core) -> None:
    """Start the next episode of every environment of ``core`` whose episode terminated
    (its episode counter advanced, then ``core.reset`` of those rows), as the vector
    environment does on its autoreset."""
    if core.terminated.any():
        m = core.terminated.copy()
        core.episode[m] += np.uint64(1)
        core.reset(m)
