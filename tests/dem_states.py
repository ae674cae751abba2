"""States of the DEM tests: spheres at given positions, moving (a helper, not a test)."""

from __future__ import annotations

import numpy as np

from mrinav.dem import State


def moving_state(pos: np.ndarray, rng: np.random.Generator, dim: int, speed: float, spin: float) -> State:
    """A :class:`State` at ``pos`` [m] with normal random velocities of scale ``speed``
    [m/s] and spins of scale ``spin`` [rad/s], drawn from ``rng`` in that order; in 2-D
    (``dim`` = 2) the velocities in the plane and the spins about z."""
    s = State.at_rest(pos)
    n = pos.shape[0]
    s.velocities = rng.normal(size=(n, 3)) * speed
    s.omegas = rng.normal(size=(n, 3)) * spin
    if dim == 2:
        s.velocities[:, 2] = 0.0
        s.omegas[:, :2] = 0.0
    return s
