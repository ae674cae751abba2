"""What every DEM integrator shares: the base class and the per-step bookkeeping.

:class:`Integrator` owns the force backend and the neighbour list;
:func:`advance_history` advances the contact history; :func:`planar` keeps 2-D scenes in
their plane. The methods themselves are in :mod:`mrinav.dem.integrators` and
:mod:`mrinav.dem.rigid`.
"""

from __future__ import annotations

from mrinav.dem import compute_forces
from mrinav.dem.model import ContactHistory, Physics, State
from mrinav.dem.neighbors import NeighborList


def advance_history(res, dt) -> ContactHistory:
    """The contact history after a step of ``dt`` [s]: tangential displacements advanced by the slip."""
    c = res.contacts
    wz = None
    if c.wall_zeta is not None:
        wz = c.wall_zeta + res.wall_slip * dt if res.wall_slip is not None else c.wall_zeta
    return ContactHistory(c.pairs, c.zeta + res.slip * dt, wz)


def planar(state: State, physics: Physics) -> None:
    """Keep a 2-D scene in its plane (z = 0, spin about z only), in place."""
    if physics.dim == 2:
        state.positions[:, 2] = 0.0
        state.velocities[:, 2] = 0.0
        state.omegas[:, :2] = 0.0


class Integrator:
    """Base of the integrators: a force backend, a neighbour list, the last force result.

    Subclasses set ``name`` and ``inertial`` and implement
    ``step(state, particles, physics, dt, rng=None) -> State``.
    """

    name = "base"
    #: whether the method carries inertia (explicit velocities)
    inertial = True

    def __init__(self, backend: str = "numba"):
        self.backend = backend
        self.neighbors = None
        self.last = None          # last ForceResult (for analysis, force histories)

    def _restricted(self, physics, terms):
        """``physics.with_terms(terms)``, cached (validation is not free at every step)."""
        key = frozenset(terms)
        cached = getattr(self, "_cache", None)
        if cached is None or cached[0] is not physics or cached[1] != key:
            self._cache = (physics, key, physics.with_terms(key))
        return self._cache[2]

    def forces(self, state, particles, physics, *, damping=True, terms=None):
        ph = physics if terms is None else self._restricted(physics, terms)
        if self.backend == "numba":
            if self.neighbors is None:
                self.neighbors = NeighborList()
            return compute_forces(state, particles, ph, backend="numba", damping=damping,
                                  neighbors=self.neighbors)
        return compute_forces(state, particles, ph, backend=self.backend, damping=damping)


__all__ = ["Integrator", "advance_history", "planar"]
