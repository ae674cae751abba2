"""Time integrators: the paper's explicit Newton–Euler (reference) and inertia-free dynamics.

Each integrator is a small object with ``step(state, particles, physics, dt, rng) -> State``
(a new state; the input is not modified). It keeps a neighbour list between steps (numba
backend), so use one integrator object per simulation.

- :class:`NewtonEuler` — Eqs. 6–7 with all forces explicit, semi-implicit (symplectic)
  Euler: ``v ← v + F/m dt``, ``x ← x + v dt``, ``ω ← ω + T/I dt``. Needs ``dt`` below the
  collision, Rayleigh and inertial-relaxation times (:mod:`mrinav.dem.guard`).
- :class:`Overdamped` — inertia dropped (Stokes number ~1e-6, PHYSICS.md §3):
  ``v = u + F/(6πηa λ_f)``, ``ω = Ω0 + T/(8πηa³ λ_m)``, ``x ← x + v dt`` (explicit Euler),
  where F, T are all non-hydrodynamic forces; contact dampers are off (the fluid drag
  dominates them). Brownian motion, when ``"brownian"`` is a term, adds
  ``√(2 D dt) N(0, 1)`` per coordinate, ``D = k_B T/(6πηa λ_f)`` (rotation likewise).
- :func:`run` — repeat steps with a callback, the guard checking the state.

Brownian random numbers are drawn here, in Python, from the ``numpy.random.Generator``
passed in; the kernels never draw random numbers, so results are deterministic per seed.
In :class:`NewtonEuler` the Brownian term is the Langevin random force
``√(2γ k_B T/dt) N(0, 1)`` (and torque), the fluctuation partner of the Stokes drag.
"""

from __future__ import annotations

import numpy as np

from mrinav import laws
from mrinav.constants import K_B

from . import compute_forces
from .model import ContactHistory, Particles, Physics, State


def _advance_history(res, dt) -> ContactHistory:
    c = res.contacts
    wz = None
    if c.wall_zeta is not None:
        wz = c.wall_zeta + res.wall_slip * dt if res.wall_slip is not None else c.wall_zeta
    return ContactHistory(c.pairs, c.zeta + res.slip * dt, wz)


def _planar(state: State, physics: Physics) -> None:
    if physics.dim == 2:
        state.positions[:, 2] = 0.0
        state.velocities[:, 2] = 0.0
        state.omegas[:, :2] = 0.0


class _Base:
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
            from .neighbors import NeighborList
            if self.neighbors is None:
                self.neighbors = NeighborList()
            return compute_forces(state, particles, ph, backend="numba", damping=damping,
                                  neighbors=self.neighbors)
        return compute_forces(state, particles, ph, backend=self.backend, damping=damping)


class NewtonEuler(_Base):
    """Explicit Newton–Euler (paper Eqs. 6–7), semi-implicit Euler; the reference method."""

    name = "newton_euler"
    inertial = True

    def step(self, state: State, particles: Particles, physics: Physics, dt: float,
             rng: np.random.Generator | None = None) -> State:
        """Advance ``state`` by ``dt`` [s]; returns a new :class:`State`."""
        res = self.forces(state, particles, physics)
        self.last = res
        f, t = res.force, res.torque
        if "brownian" in physics.terms:
            f, t = f.copy(), t.copy()
            fb, tb = _brownian_forces(particles, physics, dt, rng, state.n)
            f += fb
            t += tb
        v = state.velocities + f / particles.mass[:, None] * dt
        w = state.omegas + t / particles.inertia[:, None] * dt
        x = state.positions + v * dt
        new = State(state.t + dt, x, v, w, res.moments, _advance_history(res, dt))
        _planar(new, physics)
        return new


class Overdamped(_Base):
    """Inertia-free (overdamped) dynamics, explicit Euler in the positions."""

    name = "overdamped"
    inertial = False

    def step(self, state: State, particles: Particles, physics: Physics, dt: float,
             rng: np.random.Generator | None = None) -> State:
        """Advance ``state`` by ``dt`` [s]; returns a new :class:`State`."""
        terms = physics.terms - {"drag", "brownian"}
        res = self.forces(state, particles, physics, damping=False, terms=terms)
        self.last = res
        n = state.n
        noise_v = noise_w = np.zeros((0, 3))
        if "brownian" in physics.terms:
            if rng is None:
                raise ValueError("brownian term: an rng (numpy Generator) is required")
            amp = np.sqrt(2.0 * K_B * physics.temperature / dt)
            noise_v = amp * rng.standard_normal((n, 3))
            noise_w = amp * rng.standard_normal((n, 3))
        if self.backend == "numba":
            from .kernels import _overdamped_update, flow_code
            x = np.empty((n, 3))
            v = np.empty((n, 3))
            w = np.empty((n, 3))
            width = physics.flow.width if np.isfinite(physics.flow.width) else 1.0
            _overdamped_update(n, np.ascontiguousarray(state.positions), res.force, res.torque,
                               particles.radius, physics.viscosity, physics.lambda_f,
                               physics.lambda_m, flow_code(physics),
                               physics.flow.mean_speed_at(state.t), width, dt,
                               physics.dim == 2, noise_v, noise_w, x, v, w)
        else:
            a = particles.radius
            gam = physics.lambda_f * laws.stokes_drag(1.0, a, physics.viscosity)
            gam_r = physics.lambda_m * laws.rotational_drag(1.0, a, physics.viscosity)
            u = physics.flow.velocity(state.positions, state.t)
            w0 = physics.flow.spin(state.positions, state.t)
            v = u + res.force / gam[:, None]
            w = w0 + res.torque / gam_r[:, None]
            if noise_v.shape[0]:
                v = v + noise_v / np.sqrt(gam)[:, None]
                w = w + noise_w / np.sqrt(gam_r)[:, None]
            x = state.positions + v * dt
        new = State(state.t + dt, x, v, w, res.moments, _advance_history(res, dt))
        _planar(new, physics)
        return new


def _brownian_forces(particles, physics, dt, rng, n):
    if rng is None:
        raise ValueError("brownian term: an rng (numpy Generator) is required")
    kt = K_B * physics.temperature
    a = particles.radius
    gam = physics.lambda_f * laws.stokes_drag(1.0, a, physics.viscosity)
    gam_r = physics.lambda_m * laws.rotational_drag(1.0, a, physics.viscosity)
    fb = np.sqrt(2.0 * gam * kt / dt)[:, None] * rng.standard_normal((n, 3))
    tb = np.sqrt(2.0 * gam_r * kt / dt)[:, None] * rng.standard_normal((n, 3))
    return fb, tb


INTEGRATORS = {"newton_euler": NewtonEuler, "overdamped": Overdamped}


def make_integrator(name: str, backend: str = "numba"):
    """Integrator by name (``newton_euler`` or ``overdamped``)."""
    try:
        return INTEGRATORS[name](backend=backend)
    except KeyError:
        raise ValueError(f"integrator = {name!r}: allowed one of {', '.join(INTEGRATORS)}") from None


def run(integrator, state: State, particles: Particles, physics: Physics, dt: float,
        n_steps: int, rng: np.random.Generator | None = None, callback=None,
        check_every: int = 100, max_overlap: float = 0.5) -> State:
    """Take ``n_steps`` steps of ``dt`` [s]; ``callback(step_index, state)`` after each.

    Every ``check_every`` steps the state is checked by :func:`mrinav.dem.guard.check_state`
    (finite values, overlaps below ``max_overlap`` of the smaller radius); a failing check
    raises :class:`mrinav.dem.guard.StepRefused`.
    """
    from .guard import check_state
    for k in range(int(n_steps)):
        state = integrator.step(state, particles, physics, dt, rng)
        if callback is not None:
            callback(k, state)
        if (k + 1) % check_every == 0 or k + 1 == n_steps:
            check_state(state, integrator.last, max_overlap=max_overlap, dt=dt,
                        method=integrator.name)
    return state


__all__ = ["NewtonEuler", "Overdamped", "INTEGRATORS", "make_integrator", "run"]
