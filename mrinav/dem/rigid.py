"""Rigid agglomerates: overdamped motion of bonded spheres moving as one body.

A DEM agglomerate is held together by contact and dipole forces that are stiff: the explicit
step of :class:`~mrinav.dem.integrators.Overdamped` is limited by them to ~1e-7 s
(:mod:`mrinav.dem.guard`), far below the time an agglomerate needs to cross a vessel
segment (~1 s). :class:`RigidOverdamped` treats every agglomerate as a rigid body instead
(the multi-sphere or "clump" method): the per-sphere forces are the engine's own
(:func:`mrinav.dem.compute_forces` with the terms of ``physics.terms``), internal forces
cancel in the body's total force (Newton's third law), and the step is limited only by how
fast the flow and the external forces change along the path.

Each body ``b`` with spheres ``i`` at ``x_i = c + r_i`` (``c`` its volume-weighted centre)
moves with a velocity ``V`` and a spin ``Ω``; sphere ``i`` moves with ``v_i = V + Ω × r_i``
and spins with ``Ω``. Without inertia, the hydrodynamic forces ``−f_i`` on the spheres
balance the non-hydrodynamic ones, and the unknowns ``(f, V, Ω)`` solve the linear system

    Σ_j M_ij f_j − V − Ω × r_i = −u(x_i)              (3n rows: mobility of the spheres)
    Σ_j f_j                    = F = Σ_i F_i           (force balance)
    Σ_j r_j × f_j + Σ_j ζ_j (Ω − Ω0_j) = T = Σ_i (r_i × F_i + T_i)   (torque balance)

with ``u`` the fluid velocity, ``Ω0 = ½∇×u`` its rotation, ``ζ_j = λ_m 8πη a_j³`` the
spheres' rotational drag and ``M`` the sphere mobility matrix:

- ``hydrodynamics="free"`` (free-draining): ``M_ij = δ_ij / (λ_f 6πη a_i)``, the engine's
  per-sphere Stokes drag (Eq. 19) with its shielding factor; a single sphere moves exactly
  as under :class:`~mrinav.dem.integrators.Overdamped`.
- ``hydrodynamics="rpy"``: Rotne–Prager–Yamakawa pair mobilities between the spheres of a
  body (:func:`mrinav.laws.rpy_pair_coeffs`, overlaps :func:`mrinav.laws.rpy_overlap_coeffs`),
  i.e. the spheres shield each other (translational coupling only; each sphere's
  rotational drag is its own). Shielding is then computed, so ``λ_f`` is not applied.
  Spheres of different bodies do not interact hydrodynamically.

Positions are advanced exactly rigidly: ``c ← c + V dt`` and ``r_i ← R(Ω dt) r_i``
(Rodrigues' rotation), so bond lengths are kept to rounding whatever the step. 2-D scenes
keep ``z = 0`` and spin about ``z`` only.

What the rigid treatment leaves out: bodies neither break nor merge (membership is fixed
at the first step: the bonded clusters of :func:`mrinav.analysis.clusters`, or the labels
given); internal deformation; Brownian motion (refused). Contacts between different
bodies are computed by the engine as usual, so their stiffness limits the step when
bodies touch.
"""

from __future__ import annotations

import numpy as np

from mrinav.hydrodynamics import HYDRODYNAMICS, mobility_matrix, rigid_velocity
from mrinav.dem.guard import StepRefused
from mrinav.dem.model import Particles, Physics, State
from mrinav.dem.stepping import Integrator, advance_history
from mrinav.dem.terms import BROWNIAN, MOBILITY_TERMS

def _rotate(r: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """Rotate vectors r [n, 3] by the angle |w| dt about w (Rodrigues)."""
    ang = float(np.linalg.norm(w)) * dt
    if ang == 0.0:
        return r.copy()
    k = w / np.linalg.norm(w)
    cos, sin = np.cos(ang), np.sin(ang)
    return r * cos + np.cross(k, r) * sin + np.outer(r @ k, k) * (1.0 - cos)


class RigidOverdamped(Integrator):
    """Overdamped rigid-body motion of agglomerates (multi-sphere method; module docstring).

    Parameters
    ----------
    bodies : int array [N] or None
        Body label per sphere; None: the bonded clusters of :func:`mrinav.analysis.clusters`
        at the first step (bond tolerance ``bond_tol``). Fixed for the object's life.
    hydrodynamics : {"rpy", "free"}
        Sphere mobility model (module docstring).
    backend : {"numba", "numpy"}
        Backend of :func:`mrinav.dem.compute_forces`.
    bond_tol : float
        Relative bond tolerance for ``bodies=None`` [-].
    max_rotation : float
        Largest rotation of a body in one step [rad]; a step that would turn a body further
        is refused (:class:`mrinav.dem.guard.StepRefused`, rule ``rigid_rotation``). The
        internal dipole forces of a body give it a torque toward its easy axis that makes
        the rotation stiff (a 5-sphere chain of 10 µm composite spheres tilted from B0
        realigns in ~10 µs); leave ``"dipole"`` out of the terms when the orientation does
        not matter, or take steps below that time.

    ``step(state, particles, physics, dt, rng=None) -> State`` as the other integrators.
    The mobility matrices depend only on the body's shape, which is rigid, so they are
    computed once (at the first step) and rotated with the body.
    """

    name = "rigid_overdamped"
    inertial = False

    def __init__(self, bodies=None, hydrodynamics: str = "rpy", backend: str = "numba", bond_tol: float = 0.05,
                 max_rotation: float = 0.1):
        if hydrodynamics not in HYDRODYNAMICS:
            raise ValueError(f"hydrodynamics = {hydrodynamics!r}: allowed one of {', '.join(HYDRODYNAMICS)}")
        super().__init__(backend)
        self.hydrodynamics = hydrodynamics
        self.bond_tol = bond_tol
        self.max_rotation = max_rotation
        self.labels = None if bodies is None else np.asarray(bodies, dtype=np.int64)
        self._groups = None
        self._mob = None       # per body: [mobility at the first step, rotation since then]

    def _setup(self, state: State, particles: Particles, physics: Physics):
        if self.labels is None:
            from mrinav.analysis import clusters
            self.labels = clusters(state.positions, particles.radius, self.bond_tol)
        if self.labels.shape != (state.n,):
            raise ValueError(f"bodies: one label per sphere expected ({state.n}), got shape {self.labels.shape}")
        self._groups = [np.flatnonzero(self.labels == g) for g in np.unique(self.labels)]
        self._mob = []
        for idx in self._groups:
            m = mobility_matrix(state.positions[idx], particles.radius[idx], physics.viscosity,
                                self.hydrodynamics, physics.lambda_f)
            self._mob.append([m, np.eye(3)])

    def step(self, state: State, particles: Particles, physics: Physics, dt: float,
             rng: np.random.Generator | None = None) -> State:
        """Advance ``state`` by ``dt`` [s]; returns a new :class:`State`."""
        if BROWNIAN in physics.terms:
            raise ValueError("physics.terms: 'brownian' is not supported by rigid_overdamped")
        if self._groups is None:
            self._setup(state, particles, physics)
        res = self.forces(state, particles, physics, damping=False, terms=physics.terms - MOBILITY_TERMS)
        self.last = res
        x = state.positions.copy()
        v = np.zeros_like(x)
        w = np.zeros_like(x)
        u = physics.flow.velocity(state.positions, state.t)
        w0 = physics.flow.spin(state.positions, state.t)
        for gi, idx in enumerate(self._groups):
            mob, rot = self._mob[gi]
            n = len(idx)
            # rotate the body-frame mobility with the body: M = R M0 Rᵀ per 3×3 block
            rb = np.kron(np.eye(n), rot)
            m_now = rb @ mob @ rb.T
            V, W, c = rigid_velocity(state.positions[idx], particles.radius[idx], res.force[idx], res.torque[idx],
                                     u[idx], w0[idx], physics.viscosity, self.hydrodynamics, physics.lambda_f,
                                     physics.lambda_m, mobility=m_now)
            if physics.dim == 2:
                V[2] = 0.0
                W[:2] = 0.0
            turn = float(np.linalg.norm(W)) * dt
            if not turn <= self.max_rotation:
                raise StepRefused(f"body {gi} would turn by {turn:.3g} rad in one step of {dt:.3g} s at "
                                  f"t = {state.t:.6g} s (rule 'rigid_rotation': at most {self.max_rotation:g} rad "
                                  "per step); reduce the time step", "rigid_rotation", dt,
                                  self.max_rotation / max(float(np.linalg.norm(W)), 1e-300))
            r = state.positions[idx] - c
            v[idx] = V + np.cross(W, r)
            w[idx] = W
            x[idx] = c + V * dt + _rotate(r, W, dt)
            if turn > 0.0:
                self._mob[gi][1] = _rotate(rot.T, W, dt).T   # rotate the frame's columns
        if physics.dim == 2:
            x[:, 2] = 0.0
        return State(state.t + dt, x, v, w, res.moments, advance_history(res, dt))


__all__ = ["RigidOverdamped"]
