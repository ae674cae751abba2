"""Time integrators: the paper's explicit Newton–Euler (reference) and inertia-free dynamics.

Each integrator is a small object with ``step(state, particles, physics, dt, rng) -> State``
(a new state; the input is not modified). It keeps a neighbour list between steps (numba
backend), so use one integrator object per simulation.

- :class:`NewtonEuler` — Eqs. 6–7 with all forces explicit, semi-implicit (symplectic)
  Euler: ``v ← v + F/m dt``, ``x ← x + v dt``, ``ω ← ω + T/I dt``. Needs ``dt`` below the
  collision, Rayleigh and inertial-relaxation times (:mod:`mrinav.dem.guard`).
- :class:`Overdamped` — inertia dropped (Stokes number ~1e-6, docs/physics.md §3):
  ``v = u + F/(6πηa λ_f)``, ``ω = Ω0 + T/(8πηa³ λ_m)``, ``x ← x + v dt`` (explicit Euler),
  where F, T are all non-hydrodynamic forces; contact dampers are off. The Stokes drag is
  implied (it is the mobility): the ``drag`` term need not be listed and is never added
  as a force. Needs softened contacts to take larger steps than Newton–Euler.
- :class:`OverdampedImplicit` — the same with the contacts by backward Euler (Newton on a
  sparse system); limited by the drift rules only, see its docstring. Brownian motion, when ``"brownian"`` is a term, adds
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

from mrinav.dem.geometry import cross, match_history, wall_geometry
from mrinav.dem.guard import StepRefused, check_state
from mrinav.dem.kernels import flow_code
from mrinav.dem.kernels_body import drag_exact_update, overdamped_update
from mrinav.dem.model import ContactHistory, ForceResult, Particles, Physics, State
from mrinav.dem.terms import BROWNIAN, CONTACT_TERMS, DRAG, MOBILITY_TERMS, SMOOTH_TERMS, TOUCH_TERMS, switches
from mrinav.dem.rigid import RigidOverdamped
from mrinav.dem.stepping import Integrator, advance_history, planar


class NewtonEuler(Integrator):
    """Explicit Newton–Euler (paper Eqs. 6–7), semi-implicit Euler; the reference method."""

    name = "newton_euler"
    inertial = True

    def step(self, state: State, particles: Particles, physics: Physics, dt: float,
             rng: np.random.Generator | None = None) -> State:
        """Advance ``state`` by ``dt`` [s]; returns a new :class:`State`."""
        res = self.forces(state, particles, physics)
        self.last = res
        f, t = res.force, res.torque
        if BROWNIAN in physics.terms:
            f, t = f.copy(), t.copy()
            fb, tb = brownian_forces(particles, physics, dt, rng, state.n)
            f += fb
            t += tb
        v = state.velocities + f / particles.mass[:, None] * dt
        w = state.omegas + t / particles.inertia[:, None] * dt
        x = state.positions + v * dt
        new = State(state.t + dt, x, v, w, res.moments, advance_history(res, dt))
        planar(new, physics)
        return new


class Overdamped(Integrator):
    """Inertia-free (overdamped) dynamics, explicit Euler in the positions."""

    name = "overdamped"
    inertial = False

    def step(self, state: State, particles: Particles, physics: Physics, dt: float,
             rng: np.random.Generator | None = None) -> State:
        """Advance ``state`` by ``dt`` [s]; returns a new :class:`State`."""
        terms = physics.terms - MOBILITY_TERMS
        res = self.forces(state, particles, physics, damping=False, terms=terms)
        self.last = res
        n = state.n
        noise_v = noise_w = np.zeros((0, 3))
        if BROWNIAN in physics.terms:
            if rng is None:
                raise ValueError("brownian term: an rng (numpy Generator) is required")
            amp = np.sqrt(2.0 * K_B * physics.temperature / dt)
            noise_v = amp * rng.standard_normal((n, 3))
            noise_w = amp * rng.standard_normal((n, 3))
        if self.backend == "numba":
            x = np.empty((n, 3))
            v = np.empty((n, 3))
            w = np.empty((n, 3))
            width = physics.flow.width if np.isfinite(physics.flow.width) else 1.0
            overdamped_update(n, np.ascontiguousarray(state.positions), res.force, res.torque,
                               particles.radius, physics.viscosity, physics.lambda_f,
                               physics.lambda_m, flow_code(physics),
                               physics.flow.mean_speed_at(state.t), width, dt,
                               physics.dim == 2, noise_v, noise_w, x, v, w)
            if physics.flow.linear:   # the kernel saw no flow (kernels.flow_code)
                u = physics.flow.velocity(state.positions, state.t)
                v += u
                x += u * dt
                w += physics.flow.spin(state.positions, state.t)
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
        new = State(state.t + dt, x, v, w, res.moments, advance_history(res, dt))
        planar(new, physics)
        return new


class DragExact(Integrator):
    """Newton–Euler with the Stokes drag integrated exactly (an exponential integrator).

    The translational and rotational equations ``m v̇ = F + γ(u − v)``,
    ``I ω̇ = T + γ_r(Ω0 − ω)`` are advanced with every force but the drag held at its value
    at the start of the step and the linear drag solved exactly
    (:func:`mrinav.laws.drag_exact_velocity`)::

        v ← E v + (1 − E)(u + F/γ),   E = exp(−dt/τ_m),  τ_m = m/γ
        ω ← E_r ω + (1 − E_r)(Ω0 + T/γ_r),   E_r = exp(−dt γ_r/I)
        x ← x + v dt

    (contact dampers on, history advanced as in :class:`NewtonEuler`). For ``dt ≪ τ_m`` this
    is Newton–Euler; for ``dt ≫ τ_m`` it is the overdamped step. The momentum relaxation
    time no longer limits the step: a linear contact spring k is stable for
    ``dt·tanh(dt/(2τ)) < 2/(k μ)`` (μ the pair mobility), which is the overdamped limit
    ``dt < 2/(kμ)`` for dt ≫ τ and ``ω dt < 2`` for dt ≪ τ — in between, steps larger than
    both (:mod:`mrinav.dem.guard`, rule ``drag_exact_contact``). The inertia of the spheres
    (Stokes number ~0.06 in the dipolar collapse at 3 T, docs/physics.md §3) is kept.

    The Stokes drag is required (it is what is integrated exactly); Brownian motion is not
    implemented for this method (refused: use ``overdamped`` or ``newton_euler``).
    """

    name = "drag_exact"
    inertial = True

    def step(self, state: State, particles: Particles, physics: Physics, dt: float,
             rng: np.random.Generator | None = None) -> State:
        """Advance ``state`` by ``dt`` [s]; returns a new :class:`State`."""
        if DRAG not in physics.terms:
            raise ValueError("drag_exact: the Stokes drag (term 'drag') is what this integrator "
                             "solves exactly; add it or use newton_euler")
        if BROWNIAN in physics.terms:
            raise ValueError("drag_exact: Brownian motion is not implemented for this integrator; "
                             "use overdamped or newton_euler")
        res = self.forces(state, particles, physics, terms=physics.terms - {DRAG})
        self.last = res
        n = state.n
        if self.backend == "numba":
            x = np.empty((n, 3))
            v = np.empty((n, 3))
            w = np.empty((n, 3))
            width = physics.flow.width if np.isfinite(physics.flow.width) else 1.0
            drag_exact_update(n, np.ascontiguousarray(state.positions),
                               np.ascontiguousarray(state.velocities),
                               np.ascontiguousarray(state.omegas), res.force, res.torque,
                               particles.radius, particles.mass, particles.inertia,
                               physics.viscosity, physics.lambda_f, physics.lambda_m,
                               flow_code(physics), physics.flow.mean_speed_at(state.t), width,
                               dt, physics.dim == 2, x, v, w)
        else:
            a = particles.radius
            gam = physics.lambda_f * laws.stokes_drag(1.0, a, physics.viscosity)
            gam_r = physics.lambda_m * laws.rotational_drag(1.0, a, physics.viscosity)
            e = laws.drag_decay_factor(dt, laws.momentum_relaxation_time(particles.mass, gam))
            e_r = laws.drag_decay_factor(dt, laws.momentum_relaxation_time(particles.inertia, gam_r))
            u = physics.flow.velocity(state.positions, state.t)
            w0 = physics.flow.spin(state.positions, state.t)
            v = laws.drag_exact_velocity(state.velocities, u + res.force / gam[:, None], e[:, None])
            w = laws.drag_exact_velocity(state.omegas, w0 + res.torque / gam_r[:, None], e_r[:, None])
            x = state.positions + v * dt
        new = State(state.t + dt, x, v, w, res.moments, advance_history(res, dt))
        planar(new, physics)
        return new


class OverdampedInertial(Integrator):
    """Overdamped dynamics with the first-order inertial (small-Stokes) correction.

    ``v = v₀ − τ_m Dv₀/Dt + F_stiff/γ`` (:func:`mrinav.laws.inertial_drift_velocity`), with
    ``v₀ = u + F_smooth/γ`` the drift under the forces that vary on the scale of a radius
    (field, dipole, gravity) and the fluid velocity, and ``F_stiff`` the contact, wall and
    van der Waals forces, which vary over nanometres: their local Stokes number
    ``τ_m k/γ`` is ≫ 1, the expansion does not hold for them (with vdW corrected too the
    error is larger: docs/engine.md, Integrators and why) and an explicit derivative of a stiff
    force is unstable. ``Dv₀/Dt`` is the change of ``v₀`` over the last step; the
    positions advance by ``x ← x + v dt`` with ``v₀ − (τ_m − dt/2) Δv₀/dt`` in place of
    ``v₀ − τ_m Dv₀/Dt``: the Adams–Bashforth (second-order) quadrature of ``∫ v₀ dt`` minus
    ``τ_m Δv₀``, so explicit Euler's own lag of ``dt/2`` does not add to the inertial one.
    Rotation likewise with ``τ_r = I/γ_r``. Contact dampers off (as :class:`Overdamped`).
    The first step (no previous ``v₀``) is uncorrected. Two force evaluations per step
    (the smooth and the stiff terms, each with its own neighbour list).
    """

    name = "overdamped_inertial"
    inertial = False
    #: terms whose drift is corrected (smooth on the scale of a radius: the registry's)
    SMOOTH = SMOOTH_TERMS

    def __init__(self, backend: str = "numba"):
        super().__init__(backend)
        self._prev = None
        self._stiff_neighbors = None
        self._restricted_cache = {}

    def _restricted(self, physics, terms):
        key = (id(physics), frozenset(terms))
        hit = self._restricted_cache.get(key)
        if hit is None or hit[0] is not physics:
            if len(self._restricted_cache) > 8:
                self._restricted_cache.clear()
            hit = (physics, physics.with_terms(frozenset(terms)))
            self._restricted_cache[key] = hit
        return hit[1]

    def step(self, state: State, particles: Particles, physics: Physics, dt: float,
             rng: np.random.Generator | None = None) -> State:
        """Advance ``state`` by ``dt`` [s]; returns a new :class:`State`."""
        if BROWNIAN in physics.terms:
            raise ValueError("overdamped_inertial: Brownian motion is not implemented for this "
                             "integrator; use overdamped")
        n = state.n
        smooth = physics.terms & self.SMOOTH
        stiff = physics.terms - self.SMOOTH - MOBILITY_TERMS
        zeros = np.zeros((n, 3))
        f_s = t_s = zeros
        moments = state.moments
        if smooth:
            res_s = self.forces(state, particles, physics, damping=False, terms=smooth)
            f_s, t_s, moments = res_s.force, res_s.torque, res_s.moments
        res_k = None
        if stiff:
            keep = self.neighbors
            self.neighbors = self._stiff_neighbors
            try:
                res_k = self.forces(state, particles, physics, damping=False, terms=stiff)
            finally:
                self._stiff_neighbors, self.neighbors = self.neighbors, keep
        a = particles.radius
        gam = physics.lambda_f * laws.stokes_drag(1.0, a, physics.viscosity)
        gam_r = physics.lambda_m * laws.rotational_drag(1.0, a, physics.viscosity)
        tau = laws.momentum_relaxation_time(particles.mass, gam)
        tau_r = laws.momentum_relaxation_time(particles.inertia, gam_r)
        v0 = physics.flow.velocity(state.positions, state.t) + f_s / gam[:, None]
        w0 = physics.flow.spin(state.positions, state.t) + t_s / gam_r[:, None]
        prev = self._prev
        if prev is not None and prev[0].shape == v0.shape and prev[2] == state.t:
            rate_v = (v0 - prev[0]) / dt
            rate_w = (w0 - prev[1]) / dt
            v = laws.inertial_drift_velocity(v0, rate_v, (tau - 0.5 * dt)[:, None])
            w = laws.inertial_drift_velocity(w0, rate_w, (tau_r - 0.5 * dt)[:, None])
        else:
            v, w = v0.copy(), w0.copy()
        self._prev = (v0, w0, state.t + dt)
        if res_k is not None:
            v = v + res_k.force / gam[:, None]
            w = w + res_k.torque / gam_r[:, None]
        x = state.positions + v * dt
        if res_k is not None:
            hist = advance_history(res_k, dt)
            last = ForceResult(force=f_s + res_k.force, torque=t_s + res_k.torque,
                               moments=moments, contacts=res_k.contacts, slip=res_k.slip,
                               wall_slip=res_k.wall_slip, max_overlap=res_k.max_overlap)
        else:
            hist = ContactHistory()
            last = ForceResult(force=f_s, torque=t_s, moments=moments, contacts=hist,
                               slip=np.zeros((0, 3)), max_overlap=0.0)
        self.last = last
        new = State(state.t + dt, x, v, w, moments, hist)
        planar(new, physics)
        return new


def _skew_blocks(n_vec):
    """[K, 3, 3] matrices X with X θ = n × θ."""
    z = np.zeros(n_vec.shape[0])
    nx, ny, nz = n_vec[:, 0], n_vec[:, 1], n_vec[:, 2]
    return np.stack([np.stack([z, -nz, ny], -1), np.stack([nz, z, -nx], -1),
                     np.stack([-ny, nx, z], -1)], axis=1)


class OverdampedImplicit(Integrator):
    """Overdamped dynamics with contacts treated implicitly (IMEX backward Euler).

    Non-contact forces (field, dipole, vdW, gravity, Brownian) are explicit at the start
    of the step; the contact forces (normal Hertz, tangential spring, walls) are solved
    with backward Euler by Newton iterations from the explicit predictor:

    ``R(Δq) = Δq − Δq_explicit − dt M F_c(q_n + Δq) = 0``, generalized coordinates
    ``q = (x [3N], θ [3N])``, mobility ``M = diag(1/(6πηaλ_f), 1/(8πηa³λ_m))``. The Jacobian
    of the contact forces is ``−Σ_c B_cᵀ K_c B_c`` with the contact-point displacement
    ``δ = B_c Δq = Δx_i − Δx_j + a_i n×Δθ_i + a_j n×Δθ_j`` and stiffness
    ``K_c = k nnᵀ + k_t (I − nnᵀ)`` (k = dF_n/dξ, k_t the tangential spring); the sparse
    symmetric system ``(M⁻¹ + dt Σ BᵀKB) δq = −M⁻¹R`` is solved directly (scipy). The
    tangential history is ``ζ = ζ_n + (I − nnᵀ) δ``. This removes the contact stiffness
    from the step rules (backward Euler is L-stable): the step is limited by the drift rule
    only (:mod:`mrinav.dem.guard`). The geometric stiffness ``f/|r|`` (rotation of n) is
    left out of the Jacobian, so Newton converges linearly rather than quadratically.

    Attributes
    ----------
    newton_iterations : maximum Newton iterations per step
    tol : convergence tolerance on the Newton update, as a fraction of the smallest radius
    unconverged : number of steps refused after all halvings
    halvings : number of steps redone as two half steps
    """

    name = "overdamped_implicit"
    inertial = False

    def __init__(self, backend: str = "numba", newton_iterations: int = 8, tol: float = 1e-9):
        super().__init__(backend)
        self.newton_iterations = newton_iterations
        self.tol = tol
        self.unconverged = 0
        self.iterations = 0

    def _contacts_at(self, state, particles, physics, dq, contact_terms):
        """Contact forces at q_n + dq with the history advanced by the contact displacement."""
        n = state.n
        trial = State(state.t, state.positions + dq[:3 * n].reshape(n, 3), state.velocities,
                      state.omegas, state.moments, state.contacts)
        probe = self.forces(trial, particles, physics, damping=False, terms=contact_terms)
        pairs = probe.contacts.pairs
        zeta0 = match_history(state.contacts, pairs, n)
        a = particles.radius
        dx = dq[:3 * n].reshape(n, 3)
        dth = dq[3 * n:].reshape(n, 3)
        if pairs.shape[0]:
            i, j = pairs[:, 0], pairs[:, 1]
            r = trial.positions[i] - trial.positions[j]
            nv = r / np.linalg.norm(r, axis=1)[:, None]
            delta = (dx[i] - dx[j] + a[i, None] * np.cross(nv, dth[i])
                     + a[j, None] * np.cross(nv, dth[j]))
            zeta = zeta0 + delta
        else:
            zeta = zeta0
        wz = None
        if physics.walls.kind != "none" and switches(contact_terms).wall:
            prev = state.contacts.wall_zeta
            wz = (prev if prev is not None else np.zeros((n, 3))).copy()
            ov, wn = wall_geometry(trial.positions, a, physics.walls)
            touch = ov > 0
            wz[touch] = wz[touch] + dx[touch] + a[touch, None] * cross(wn[touch], dth[touch])
            wz[~touch] = 0.0
        trial.contacts = ContactHistory(pairs, zeta, wz)
        res = self.forces(trial, particles, physics, damping=False, terms=contact_terms)
        return trial, res

    def _jacobian(self, trial, particles, physics, res, contact_terms):
        """Σ BᵀKB as a sparse [6N, 6N] matrix at the trial state."""
        from scipy import sparse
        n = trial.n
        a = particles.radius
        rows, cols, vals = [], [], []
        pairs = res.contacts.pairs
        on = switches(contact_terms)
        tang = on.contact_tangential
        kappa = physics.tangential_stiffness if tang else 0.0
        if pairs.shape[0] and not CONTACT_TERMS.isdisjoint(contact_terms):
            i, j = pairs[:, 0], pairs[:, 1]
            r = trial.positions[i] - trial.positions[j]
            d = np.linalg.norm(r, axis=1)
            nv = r / d[:, None]
            xi = a[i] + a[j] - d
            e_star = laws.effective_modulus(particles.youngs_modulus[i], particles.poisson_ratio[i],
                                          particles.youngs_modulus[j], particles.poisson_ratio[j])
            k_n = physics.contact_stiffness_scale * laws.hertz_stiffness(e_star, laws.effective_radius(a[i], a[j]))
            k = laws.hertz_contact_stiffness(k_n, xi)
            kn = k if on.contact_normal else 0.0 * k
            nn = nv[:, :, None] * nv[:, None, :]
            kmat = kn[:, None, None] * nn + (kappa * k)[:, None, None] * (np.eye(3)[None] - nn)
            x = _skew_blocks(nv)
            eye = np.broadcast_to(np.eye(3), x.shape)
            b = np.concatenate([eye, a[i, None, None] * x, -eye, a[j, None, None] * x], axis=2)
            g = np.einsum("kai,kab,kbj->kij", b, kmat, b)
            base = np.stack([3 * i, 3 * n + 3 * i, 3 * j, 3 * n + 3 * j], axis=1)
            idx = (base[:, :, None] + np.arange(3)[None, None, :]).reshape(-1, 12)
            rows.append(np.repeat(idx, 12, axis=1).ravel())
            cols.append(np.tile(idx, (1, 12)).ravel())
            vals.append(g.ravel())
        if on.wall and physics.walls.kind != "none":
            ov, wn = wall_geometry(trial.positions, a, physics.walls)
            w = np.nonzero(ov > 0)[0]
            if w.size:
                e_w = laws.wall_effective_modulus(particles.youngs_modulus[w], particles.poisson_ratio[w])
                k_n = physics.contact_stiffness_scale * laws.hertz_stiffness(e_w, a[w])
                k = laws.hertz_contact_stiffness(k_n, ov[w])
                nv = wn[w]
                nn = nv[:, :, None] * nv[:, None, :]
                kmat = k[:, None, None] * nn + (physics.tangential_stiffness * k)[:, None, None] * (np.eye(3)[None] - nn)
                x = _skew_blocks(nv)
                eye = np.broadcast_to(np.eye(3), x.shape)
                b = np.concatenate([eye, a[w, None, None] * x], axis=2)
                g = np.einsum("kai,kab,kbj->kij", b, kmat, b)
                base = np.stack([3 * w, 3 * n + 3 * w], axis=1)
                idx = (base[:, :, None] + np.arange(3)[None, None, :]).reshape(-1, 6)
                rows.append(np.repeat(idx, 6, axis=1).ravel())
                cols.append(np.tile(idx, (1, 6)).ravel())
                vals.append(g.ravel())
        if not rows:
            return None
        return sparse.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                                 shape=(6 * n, 6 * n)).tocsr()

    def step(self, state: State, particles: Particles, physics: Physics, dt: float,
             rng: np.random.Generator | None = None) -> State:
        """Advance ``state`` by ``dt`` [s]; returns a new :class:`State`.

        A step whose Newton iteration does not converge is redone as two half steps
        (recursively, at most ``max_halvings`` times; ``self.halvings`` counts them); if it
        still does not converge, :class:`mrinav.dem.guard.StepRefused` is raised (rule
        ``implicit_newton``) rather than accepting an unconverged state.
        """
        noise = None
        if BROWNIAN in physics.terms:
            if rng is None:
                raise ValueError("brownian term: an rng (numpy Generator) is required")
            noise = rng.standard_normal((2, state.n, 3))
        return self._advance(state, particles, physics, dt, noise, 0)

    max_halvings = 6
    halvings = 0

    def _advance(self, state, particles, physics, dt, noise, depth):
        new, ok = self._step_once(state, particles, physics, dt, noise)
        if ok:
            return new
        if depth >= self.max_halvings:
            self.unconverged += 1
            raise StepRefused(
                f"overdamped_implicit: Newton iteration for the contacts did not converge at "
                f"t = {state.t:.3g} s even with the step halved {depth} times (dt = {dt:.3g} s): "
                f"rule 'implicit_newton'; reduce the time step", "implicit_newton", dt, 0.5 * dt)
        self.halvings += 1
        # the same Brownian increment split evenly over the halves (each half's amplitude
        # √(2k_BT/(dt/2)) times noise/√2 gives half the displacement of the full step)
        half = None if noise is None else noise / np.sqrt(2.0)
        mid = self._advance(state, particles, physics, 0.5 * dt, half, depth + 1)
        return self._advance(mid, particles, physics, 0.5 * dt, half, depth + 1)

    def _step_once(self, state, particles, physics, dt, noise):
        from scipy import sparse
        from scipy.sparse.linalg import spsolve
        n = state.n
        a = particles.radius
        contact_terms = frozenset(physics.terms & TOUCH_TERMS)
        other = physics.terms - contact_terms - MOBILITY_TERMS
        gam = physics.lambda_f * laws.stokes_drag(1.0, a, physics.viscosity)
        gam_r = physics.lambda_m * laws.rotational_drag(1.0, a, physics.viscosity)
        mob = np.concatenate([np.repeat(1.0 / gam, 3), np.repeat(1.0 / gam_r, 3)])
        if other:
            res_o = self.forces(state, particles, physics, damping=False, terms=other)
            f_o, t_o, moments = res_o.force, res_o.torque, res_o.moments
        else:
            f_o = t_o = np.zeros((n, 3))
            moments = state.moments
        u = physics.flow.velocity(state.positions, state.t)
        w0 = physics.flow.spin(state.positions, state.t)
        v = u + f_o / gam[:, None]
        w = w0 + t_o / gam_r[:, None]
        if noise is not None:
            amp = np.sqrt(2.0 * K_B * physics.temperature / dt)
            v = v + amp * noise[0] / np.sqrt(gam)[:, None]
            w = w + amp * noise[1] / np.sqrt(gam_r)[:, None]
        dq0 = dt * np.concatenate([v.ravel(), w.ravel()])
        if physics.dim == 2:
            dq0 = dq0.reshape(2, n, 3)
            dq0[0, :, 2] = 0.0
            dq0[1, :, :2] = 0.0
            dq0 = dq0.ravel()
        dq = dq0.copy()
        res_c = None
        if contact_terms:
            # explicit predictor: contact forces at q_n
            _, res_c = self._contacts_at(state, particles, physics, np.zeros(6 * n),
                                         contact_terms)
            dq = dq0 + dt * mob * np.concatenate([res_c.force.ravel(), res_c.torque.ravel()])
            scale = self.tol * float(np.min(a))
            converged = False
            for it in range(self.newton_iterations):
                trial, res_c = self._contacts_at(state, particles, physics, dq, contact_terms)
                fc = np.concatenate([res_c.force.ravel(), res_c.torque.ravel()])
                resid = dq - dq0 - dt * mob * fc
                jac = self._jacobian(trial, particles, physics, res_c, contact_terms)
                if jac is None:
                    dq = dq0 + dt * mob * fc
                    converged = True
                    break
                lhs = sparse.diags(1.0 / mob) + dt * jac
                dsc = 1.0 / np.sqrt(lhs.diagonal())
                lhs_s = sparse.diags(dsc) @ lhs @ sparse.diags(dsc)
                delta = dsc * spsolve(lhs_s.tocsc(), -dsc * (resid / mob))
                # trust region: no Newton update moves a sphere (or its surface, by
                # rotation) more than 0.1 of its radius
                lim = 0.1 * np.concatenate([np.repeat(a, 3), np.ones(3 * n)])
                size = np.abs(delta) * np.concatenate([np.ones(3 * n), np.repeat(a, 3)])
                worst = float(np.max(size / lim)) if n else 0.0
                if not np.isfinite(worst):
                    break
                if worst > 1.0:
                    delta = delta / worst
                dq = dq + delta
                self.iterations += 1
                dx_max = float(np.max(np.abs(delta[:3 * n]))) if n else 0.0
                dth_max = float(np.max(np.abs(delta[3 * n:].reshape(n, 3)) * a[:, None])) if n else 0.0
                if max(dx_max, dth_max) <= scale:
                    converged = True
                    break
            trial, res_c = self._contacts_at(state, particles, physics, dq, contact_terms)
        else:
            converged = True
        dx = dq[:3 * n].reshape(n, 3)
        dth = dq[3 * n:].reshape(n, 3)
        x = state.positions + dx
        hist = res_c.contacts if res_c is not None else ContactHistory()
        force = f_o + (res_c.force if res_c is not None else 0.0)
        torque = t_o + (res_c.torque if res_c is not None else 0.0)
        self.last = ForceResult(force=force, torque=torque, moments=moments,
                                contacts=hist, slip=None,
                                max_overlap=res_c.max_overlap if res_c is not None else 0.0)
        new = State(state.t + dt, x, dx / dt, dth / dt, moments, hist)
        planar(new, physics)
        return new, converged


def brownian_forces(particles, physics, dt, rng, n):
    """Langevin random force and torque [N, 3] of one step ``dt`` [s] (the ``brownian`` term):
    ``√(2γ k_B T/dt) N(0, 1)`` and ``√(2γ_r k_B T/dt) N(0, 1)``, two draws from ``rng``."""
    if rng is None:
        raise ValueError("brownian term: an rng (numpy Generator) is required")
    kt = K_B * physics.temperature
    a = particles.radius
    gam = physics.lambda_f * laws.stokes_drag(1.0, a, physics.viscosity)
    gam_r = physics.lambda_m * laws.rotational_drag(1.0, a, physics.viscosity)
    fb = np.sqrt(2.0 * gam * kt / dt)[:, None] * rng.standard_normal((n, 3))
    tb = np.sqrt(2.0 * gam_r * kt / dt)[:, None] * rng.standard_normal((n, 3))
    return fb, tb


INTEGRATORS = {"newton_euler": NewtonEuler, "overdamped": Overdamped,
               "overdamped_implicit": OverdampedImplicit, "rigid_overdamped": RigidOverdamped,
               "drag_exact": DragExact, "overdamped_inertial": OverdampedInertial}


def make_integrator(name: str, backend: str = "numba"):
    """Integrator by name (a key of :data:`INTEGRATORS`; ``rigid_overdamped``: each bonded
    cluster of the first step moves as a rigid body, :class:`mrinav.dem.rigid.RigidOverdamped`)."""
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
    for k in range(int(n_steps)):
        state = integrator.step(state, particles, physics, dt, rng)
        if callback is not None:
            callback(k, state)
        if (k + 1) % check_every == 0 or k + 1 == n_steps:
            check_state(state, integrator.last, max_overlap=max_overlap, dt=dt,
                        method=integrator.name)
    return state


__all__ = ["NewtonEuler", "Overdamped", "OverdampedImplicit", "DragExact", "OverdampedInertial",
           "INTEGRATORS", "make_integrator", "run"]
