"""``mrinav/Aggregate-v0``, ``mrinav/Aggregate-size-v0`` and ``mrinav/Aggregate-size-v1``: the DEM
aggregation simulator under field commands."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ._checks import check_actions, check_no_options
from .aggregate_core import (STIMULI, STIMULI_CODES, AggregateTracking, Clusters, FieldGuard, Tracker,
                             action_size, field_command_kernel)

OBS_BOUND = 100.0
TASKS = ("assemble", "size")
BACKENDS = ("auto", "compiled", "python", "numpy")

#: Keyword arguments of ``mrinav/Aggregate-size-v0`` (the size-regulation preset).
SIZE_TASK = dict(scene="size-regulation", task="size", stimuli="electromagnet", steps_per_action=250,
                 max_gradient=0.0, target_size=3.0, size_tolerance=0.15, time_budget_steps=160,
                 bond_tolerance=0.1, jitter=0.0, placement="seeded")

#: Keyword arguments of ``mrinav/Aggregate-size-v1``: the size task with the dipole sum cut
#: at 4 sphere diameters (8 a; estimated far-field error 0.7 % of the contact force at the
#: scene's area fraction 0.15, :func:`mrinav.dem.plan.dipole_cutoff_error`), so the compiled
#: loop sums over its neighbour list instead of all 435 pairs.
SIZE_TASK_V1 = {**SIZE_TASK, "dipole_cutoff": 4.0}


class AggregateEnv(gym.Env):
    """The aggregation simulator under field commands: assemble spheres (``Aggregate-v0``) or
    regulate the agglomerate size (``Aggregate-size-v0``).

    ## Description

    The aggregation simulator itself (:mod:`mrinav.dem`: the scene, its plan — force terms,
    integrator, step) runs under field commands. Each step applies the commanded field for
    ``steps_per_action`` simulator steps (``plan.dt`` each, or ``plan.dt/k`` × k if the step
    guard asks for k sub-steps). ``backend="compiled"`` runs them in one numba call
    (:class:`mrinav.dem.multistep.MultiStep`, the engine's kernels in a compiled loop);
    ``"python"`` steps the engine's integrator object per simulator step (the reference, and
    the path of v0 before the compiled loop); ``"auto"`` (default) takes the compiled loop
    where it applies (:func:`mrinav.dem.multistep.unsupported`) and the Python path
    otherwise. Both give the same trajectory (tested to 1e-9 of a radius; bitwise in the
    shipped scenes). ``"numpy"`` is the Python path with the engine's NumPy force kernels
    (``compute_forces(..., backend="numpy")``, the kernels' readable twins): the same
    trajectory to round-off (tested to 1e-9 of a radius), slow; for speed comparisons.

    ## Stimuli (``stimuli``): what the action commands, and where it is physically available

    | ``stimuli`` | action | available |
    |---|---|---|
    | ``scanner`` | the gradient only, ``dim`` axes | an MRI scanner: B0 fixed in magnitude and direction (the scene's B0); the gradient coils pull agglomerates and bring them into contact |
    | ``direction`` (v0 default) | B0 direction (1 angle in 2-D, 2 in 3-D) at the scene's magnitude, then the gradient | a magnet that can be turned (rotating permanent magnet, electromagnet at fixed current); not a clinical scanner |
    | ``electromagnet`` | field magnitude ``B_max (a₀+1)/2``, the direction, the gradient | a pre-assembly electromagnet (before injection): magnitude, direction and gradient free |

    Angles: in-plane ``π/2 · a`` from x (2-D); polar ``π/2 · a₀`` and azimuthal ``π · a₁``
    (3-D). Gradient: ``∂B_along-B0/∂x_i`` as a fraction of ``max_gradient`` [T/m], applied as
    the symmetric traceless tensor with ``G·û = g`` (force ``M_s V_m g`` on a saturated
    sphere; :func:`mrinav.envs.aggregate_core.physical_gradient`). ``B_max`` is the scene's
    ``|B0|``.

    ## Observation (tracking)

    Imaging once per step with noise, latency and dropouts, and a Kalman filter per
    coordinate (:class:`mrinav.envs.aggregate_core.AggregateTracking`, ``tracking=``): the
    observation holds the *estimates* and cluster measures computed from them (bond
    tolerance ``tracking.bond_tolerance``). ``privileged=True`` shows the true positions
    instead (references, not controllers). Layout, ``Box(-100, 100)``:

    - ``assemble``: positions relative to the target / mean radius (N·dim), largest
      cluster's fraction, its centre's distance to the target / ``target_scale``, clusters / N,
      last action;
    - ``size``: positions relative to the scene's centre / mean radius (N·dim), number-average
      size ⟨N⟩ / ``target_size``, largest cluster's fraction, clusters / N, elapsed fraction of
      the time budget, last action.

    ## Rewards (from the true state)

    ``assemble``: ``reward_size`` (largest cluster's fraction), ``reward_position``
    (−distance / ``target_scale``), ``reward_success`` (+10 once all spheres form one cluster
    within ``target_tolerance`` of the target; terminates). ``size``: ``reward_size``
    (−|⟨N⟩ − target| / target per step, ⟨N⟩ from the true positions with ``bond_tolerance``)
    and ``reward_success`` (+10 at the end of the budget if |⟨N⟩ − target| ≤
    ``size_tolerance`` · target). The ``size`` episode terminates at ``time_budget_steps``;
    ``info["success"]`` then says whether the size is on target.

    ## Starting state, seeds

    The scene's initial positions (``placement="scene"``) or a new draw of the scene's
    placement rule per episode (``"seeded"``, the ``size`` preset), each sphere moved by a
    uniform random offset of up to ``jitter`` radii per axis. Everything random comes from
    the environment's seed (``reset(seed=...)``): the placement and offsets, then two child
    generators — one for the Brownian
    forces (the scene's own generator is not used), one for the imaging noise — so the same
    seed gives the same episode with Brownian motion on.

    ## Step guard

    Every commanded field passes :func:`mrinav.dem.guard.check_step`
    (:class:`mrinav.envs.aggregate_core.FieldGuard`): ``guard="adapt"`` (default) sub-steps a
    command the plan's step does not hold (up to ``max_substeps``), ``"refuse"`` refuses it.
    A refused command, or a state the engine refuses at run time (non-finite, overlap),
    terminates the episode with ``info["refused"] = True`` and the guard's message in
    ``info["refusal"]``; the state is the one before the step.

    ## Arguments

    | argument | default | meaning |
    |---|---|---|
    | ``scene`` | ``"three-particles"`` | a :mod:`mrinav.dem.scene` preset name, TOML path or Scene |
    | ``task`` | ``"assemble"`` | ``assemble`` or ``size`` |
    | ``stimuli`` | ``"direction"`` | ``scanner``, ``direction``, ``electromagnet`` (table above) |
    | ``steps_per_action`` | 250 | simulator steps per environment step |
    | ``max_gradient`` | 0.4 | gradient at a = ±1 [T/m] |
    | ``backend`` | ``"auto"`` | ``auto``, ``compiled``, ``python``, ``numpy`` |
    | ``brownian`` | None | None: the plan's choice; True / False: the term on / off |
    | ``tracking`` | defaults | dict of :class:`~mrinav.envs.aggregate_core.AggregateTracking` fields |
    | ``privileged`` | False | observe the true positions |
    | ``guard`` | ``"adapt"`` | ``adapt`` (sub-step) or ``refuse`` |
    | ``max_substeps`` | 16 | most sub-steps per simulator step before refusing |
    | ``target`` | origin | target point [m] (dim) (``assemble``) |
    | ``target_scale`` | 10 mean radii | length scale of the position reward [m] |
    | ``target_tolerance`` | 2 mean radii | success radius [m] |
    | ``target_size`` | 3.0 | target ⟨N⟩ (``size``) |
    | ``size_tolerance`` | 0.15 | relative tolerance of the final ⟨N⟩ (``size``) |
    | ``time_budget_steps`` | 80 | steps of the ``size`` episode |
    | ``bond_tolerance`` | 0.05 | relative bond tolerance of the true clusters (reward, success) |
    | ``jitter`` | 0.5 | random start offset [radii] |
    | ``placement`` | ``"scene"`` | ``scene`` (the scene's positions) or ``seeded`` (drawn per episode) |
    | ``dipole_cutoff`` | None | centre-distance cutoff of the dipole sum [sphere diameters] (1 to 1e4); None: the scene's |
    | ``render_mode`` | None | ``"rgb_array"`` |

    ## Version History

    * v0: initial version; then the compiled loop (same results), tracking estimates in the
      observation (``privileged=True`` for the former true positions), Brownian noise from
      the env's seed, the step guard on commanded fields, ``stimuli``, the ``size`` task.
    * ``Aggregate-size-v1``: the ``size`` task of v0 with the dipole sum cut at 4 diameters
      (``dipole_cutoff=4``), which the compiled loop sums over a Verlet neighbour list;
      v0 keeps all pairs and its bytes.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scene: Any = "three-particles", *, task: str = "assemble", stimuli: str = "direction",
                 steps_per_action: int = 250, max_gradient: float = 0.4, backend: str = "auto",
                 brownian: bool | None = None, tracking: Any = None, privileged: bool = False,
                 guard: str = "adapt", max_substeps: int = 16, target=None, target_scale: float | None = None,
                 target_tolerance: float | None = None, target_size: float = 3.0, size_tolerance: float = 0.15,
                 time_budget_steps: int = 80, bond_tolerance: float = 0.05, jitter: float = 0.5,
                 placement: str = "scene", dipole_cutoff: float | None = None, render_mode: str | None = None):
        from mrinav.config import ConfigError
        from mrinav.dem.integrators import make_integrator
        from mrinav.dem.multistep import MultiStep, unsupported
        from mrinav.dem.simulate import prepare

        if not 1 <= int(steps_per_action) <= 10**6:
            raise ConfigError(f"steps_per_action = {steps_per_action}: allowed range [1, 1e6]")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}: allowed None or 'rgb_array'")
        if task not in TASKS:
            raise ConfigError(f"task = {task!r}: allowed {', '.join(TASKS)}")
        if stimuli not in STIMULI:
            raise ConfigError(f"stimuli = {stimuli!r}: allowed {', '.join(STIMULI)}")
        if backend not in BACKENDS:
            raise ConfigError(f"backend = {backend!r}: allowed {', '.join(BACKENDS)}")
        if not (math.isfinite(max_gradient) and 0.0 <= max_gradient <= 1e9):
            raise ConfigError(f"max_gradient = {max_gradient}: allowed range [0, 1e9] T/m")
        if not (math.isfinite(target_size) and 1.0 <= target_size <= 1e6):
            raise ConfigError(f"target_size = {target_size}: allowed range [1, 1e6]")
        if not (math.isfinite(size_tolerance) and 0.0 < size_tolerance <= 1.0):
            raise ConfigError(f"size_tolerance = {size_tolerance}: allowed range (0, 1]")
        if not 1 <= int(time_budget_steps) <= 10**6:
            raise ConfigError(f"time_budget_steps = {time_budget_steps}: allowed range [1, 1e6]")
        if not (math.isfinite(bond_tolerance) and 0.0 <= bond_tolerance <= 1.0):
            raise ConfigError(f"bond_tolerance = {bond_tolerance}: allowed range [0, 1]")
        if not (math.isfinite(jitter) and 0.0 <= jitter <= 100.0):
            raise ConfigError(f"jitter = {jitter}: allowed range [0, 100] radii")
        if placement not in ("scene", "seeded"):
            raise ConfigError(f"placement = {placement!r}: allowed 'scene' or 'seeded'")
        if dipole_cutoff is not None:
            if not (isinstance(dipole_cutoff, (int, float)) and not isinstance(dipole_cutoff, bool)
                    and math.isfinite(dipole_cutoff) and 1.0 <= dipole_cutoff <= 1e4):
                raise ConfigError(f"dipole_cutoff = {dipole_cutoff!r}: allowed None or a number in [1, 1e4] "
                                  "sphere diameters")
            from mrinav.dem.scene import load_scene
            scene = load_scene(scene, forces={"dipole_cutoff": float(dipole_cutoff)})
        self.placement = placement
        self.prepared = pr = prepare(scene)
        self.plan = pr.plan
        self.particles = pr.particles
        self.dim = int(pr.scene.dim)
        self.task, self.stimuli = task, stimuli
        self._stimuli_code = STIMULI_CODES[stimuli]
        self.steps_per_action = int(steps_per_action)
        self.max_gradient = float(max_gradient)
        self.render_mode = render_mode
        self.privileged = bool(privileged)
        self.tracking = AggregateTracking.coerce(tracking)
        a = float(np.mean(self.particles.radius))
        self.radius = a
        self.target = np.zeros(3) if target is None else np.pad(np.asarray(target, float), (0, 3 - len(target)))
        self.target_scale = 10 * a if target_scale is None else float(target_scale)
        self.target_tolerance = 2 * a if target_tolerance is None else float(target_tolerance)
        self.target_size = float(target_size)
        self.size_tolerance = float(size_tolerance)
        self.time_budget_steps = int(time_budget_steps)
        self.jitter = float(jitter)
        self.b0 = float(np.linalg.norm(self.plan.physics.B0))
        self.b0_fixed = np.asarray(self.plan.physics.B0, float)
        n_act = action_size(stimuli, self.dim)
        self.action_space = spaces.Box(-1.0, 1.0, (n_act,), dtype=np.float32)
        n = self.particles.n
        n_feat = 3 if task == "assemble" else 4
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (n * self.dim + n_feat + n_act,), dtype=np.float32)
        terms = set(self.plan.physics.terms) | {"field"}
        if brownian is not None:
            terms = (terms | {"brownian"}) if brownian else (terms - {"brownian"})
        self._physics0 = self.plan.physics.with_terms(terms)
        self.method = self.plan.integrator
        self.dt = float(self.plan.dt)
        why = unsupported(self.method, self.particles, self._physics0)
        if backend == "compiled" and why is not None:
            raise ConfigError(f"backend = 'compiled': the compiled loop does not implement {why}; "
                              "use backend='python' or 'auto'")
        self.backend = ("compiled" if backend in ("auto", "compiled") and why is None
                        else "numpy" if backend == "numpy" else "python")
        self.backend_reason = why
        self._stepper = MultiStep(self.method, self.particles, self._physics0) if self.backend == "compiled" else None
        if self._stepper is not None:
            from mrinav.dem.multistep import advance_kernel
            from mrinav.jit import AGGREGATE_COMPILE_SECONDS, notice_if_uncached

            notice_if_uncached(advance_kernel, "the aggregation loop", AGGREGATE_COMPILE_SECONDS)
        kernels = "numpy" if self.backend == "numpy" else "numba"
        self._make_integrator = lambda: make_integrator(self.method, kernels)
        max_norm = math.sqrt(2.0 * self.dim) * self.max_gradient
        self.guard = FieldGuard(self.particles, self._physics0, self.method, self.dt, max_norm,
                                policy=guard, max_substeps=max_substeps)
        self.true_clusters = Clusters(self.particles.radius, self.dim, bond_tolerance)
        self.est_clusters = Clusters(self.particles.radius, self.dim, self.tracking.bond_tolerance)
        self.tracker = Tracker(self.tracking, n, self.dim, a)
        self.centre = np.asarray(self.prepared.positions, float).mean(axis=0)
        self.state = None
        self._label = "Aggregate-v0.step" if task == "assemble" else "Aggregate-size-v0.step"
        self._obs_buf = np.zeros(self.observation_space.shape[0])
        self._last = np.zeros(n_act, dtype=np.float32)

    # -- helpers -----------------------------------------------------------------------
    def _command(self, action: np.ndarray):
        """``(B0 [3] T, G [3, 3] T/m)`` of an action (compiled twin of
        :func:`mrinav.envs.aggregate_core.field_command`)."""
        b0, g = np.empty(3), np.empty((3, 3))
        field_command_kernel(np.asarray(action, dtype=np.float64), self._stimuli_code, self.dim, self.b0,
                             self.b0_fixed, self.max_gradient, b0, g)
        return b0, g

    def _physics(self, action: np.ndarray):
        """The :class:`mrinav.dem.Physics` of a command (the Python path's argument)."""
        b0, g = self._command(action)
        return self._physics0.replace(B0=b0, gradient=g)

    def _obs(self, est):
        pos = self.state.positions if self.privileged else est
        frac, centre, ncl, mean = self.est_clusters(pos) if not self.privileged else self.true_clusters(pos)
        n, d = self.particles.n, self.dim
        o = self._obs_buf
        rel = o[:n * d].reshape(n, d)
        ref = self.target if self.task == "assemble" else self.centre
        np.subtract(pos[:, :d], ref[:d], out=rel)
        rel *= 1.0 / self.radius
        j = n * d
        if self.task == "assemble":
            c = centre - self.target
            o[j] = frac
            o[j + 1] = math.sqrt(float(c[:d] @ c[:d])) / self.target_scale
            o[j + 2] = ncl / n
            j += 3
        else:
            o[j] = mean / self.target_size
            o[j + 1] = frac
            o[j + 2] = ncl / n
            o[j + 3] = self.steps / self.time_budget_steps
            j += 4
        o[j:] = self._last
        np.minimum(o, OBS_BOUND, out=o)
        np.maximum(o, -OBS_BOUND, out=o)
        return o.astype(np.float32)

    def _truth(self):
        frac, centre, ncl, mean = self.true_clusters(self.state.positions)
        dist = np.linalg.norm((centre - self.target)[:self.dim]) / self.target_scale
        return frac, dist, ncl, mean

    def _advance(self, b0, grad, k):
        """``k · steps_per_action`` steps of ``dt/k`` under the field; returns (state, refusal)."""
        from mrinav.dem.guard import StepRefused, check_state

        steps = self.steps_per_action * k
        dt = self.dt / k
        if self._stepper is not None:
            from mrinav.dem.multistep import NON_FINITE
            # the loop draws the Brownian numbers from the generator: the same draws, in the
            # same order, as the Python path
            st, status, max_overlap, _ = self._stepper.advance(self.state, steps, dt, b0, grad,
                                                               rng=self._noise_rng)
            if status == NON_FINITE:
                return None, (f"state after a step from t = {st.t:.3g} s is not finite ({self.method}, "
                              f"dt = {dt}): rule 'non-finite'; reduce the time step")
            if max_overlap > 0.5:
                return None, (f"overlap {max_overlap:.3g} of a radius at t = {st.t:.3g} s exceeds 0.5 "
                              f"({self.method}, dt = {dt}): rule 'overlap'; reduce the time step or "
                              "stiffen the contacts")
            return st, None
        physics = self._physics0.replace(B0=b0, gradient=grad)
        try:
            st = self.state
            for _ in range(steps):
                st = self.integrator.step(st, self.particles, physics, dt, self._noise_rng)
            check_state(st, self.integrator.last, dt=dt, method=self.integrator.name)
        except StepRefused as err:
            return None, str(err)
        return st, None

    # -- gymnasium API -----------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        from mrinav.dem import State

        check_no_options(options, self._label.replace(".step", ".reset"))
        super().reset(seed=seed)
        base = self.prepared.positions
        if self.placement == "seeded":
            from mrinav.dem.scene import initial_positions
            base = initial_positions(self.prepared.scene, self.particles.radius, self.np_random)
        off = self.np_random.uniform(-self.jitter, self.jitter, (self.particles.n, 3)) * self.radius
        if self.dim == 2:
            off[:, 2] = 0.0
        s_noise, s_meas = self.np_random.integers(0, 2**63 - 1, size=2)
        self._noise_rng = np.random.default_rng(int(s_noise))
        self.state = State.at_rest(base + off)
        self.integrator = self._make_integrator()
        self._last = np.zeros(self.action_space.shape, dtype=np.float32)
        self.steps = 0
        self.substeps_used = 1
        est = self.tracker.reset(self.state.positions, np.random.default_rng(int(s_meas)))
        self._frames = [self.state.positions.copy()]
        frac, dist, ncl, mean = self._truth()
        return self._obs(est), {"largest_cluster_fraction": float(frac), "distance": float(dist),
                                "mean_size": float(mean), "backend": self.backend}

    def step(self, action):
        from mrinav.dem.guard import StepRefused

        a = check_actions(action, self.action_space.shape, self._label)
        self._last = np.clip(a, -1.0, 1.0).astype(np.float32)   # clipped in float64: no float32 overflow
        b0, grad = self._command(self._last)
        refusal = None
        k = 1
        try:
            k = self.guard.substeps(b0, grad)
        except StepRefused as err:
            refusal = str(err)
        if refusal is None:
            st, refusal = self._advance(b0, grad, k)
            if st is not None:
                self.state = st
        refused = refusal is not None
        self.steps += 1
        est = self.tracker.step(self.state.positions)
        self._frames.append(self.state.positions.copy())
        frac, dist, ncl, mean = self._truth()
        info = dict(largest_cluster_fraction=float(frac), distance=float(dist), mean_size=float(mean),
                    clusters=int(ncl), refused=refused, substeps=int(k), sim_time_s=float(self.state.t))
        if refused:
            info["refusal"] = refusal
        if self.task == "assemble":
            success = bool(frac == 1.0 and dist * self.target_scale <= self.target_tolerance)
            parts = {"reward_size": float(frac), "reward_position": -float(dist),
                     "reward_success": 10.0 if success else 0.0}
            terminated = success or refused
        else:
            err = abs(mean - self.target_size) / self.target_size
            end = self.steps >= self.time_budget_steps
            success = bool(end and not refused and err <= self.size_tolerance)
            parts = {"reward_size": -float(err), "reward_success": 10.0 if success else 0.0}
            terminated = end or refused
            info["size_error"] = float(err)
        info.update(parts)
        info["success"] = success
        return self._obs(est), float(sum(parts.values())), bool(terminated), False, info

    def render(self):
        if self.render_mode != "rgb_array":
            gym.logger.warn("render() called without render_mode; use render_mode='rgb_array'")
            return None
        from .render import _figure

        fig = _figure(figsize=(4.8, 4.8))
        ax = fig.add_axes([0.12, 0.12, 0.82, 0.8])
        p = self.state.positions * 1e6
        from matplotlib.patches import Circle
        for (x, y, _), r in zip(p, self.particles.radius * 1e6):
            ax.add_patch(Circle((x, y), r, color="tab:blue", alpha=0.7))
        if not self.privileged and self.tracker.est is not None:
            e = self.tracker.est * 1e6
            ax.plot(e[:, 0], e[:, 1], ".", color="tab:orange", ms=3, label="estimate")
        if self.task == "assemble":
            ax.plot(self.target[0] * 1e6, self.target[1] * 1e6, "x", color="tab:red")
        span = max(np.ptp(p[:, 0]), np.ptp(p[:, 1]), 6 * self.radius * 1e6)
        c = p[:, :2].mean(axis=0)
        ax.set_xlim(c[0] - span, c[0] + span)
        ax.set_ylim(c[1] - span, c[1] + span)
        ax.set_aspect("equal")
        ax.set_xlabel("x [µm]")
        ax.set_ylabel("y [µm]")
        ax.set_title(f"t = {self.state.t * 1e6:.2f} µs", fontsize=9)
        fig.canvas.draw()
        return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def make_size_env(**kwargs):
    """``mrinav/Aggregate-size-v0``: :class:`AggregateEnv` with :data:`SIZE_TASK` (overridable)."""
    return AggregateEnv(**{**SIZE_TASK, **kwargs})


def make_size_env_v1(**kwargs):
    """``mrinav/Aggregate-size-v1``: :class:`AggregateEnv` with :data:`SIZE_TASK_V1` (overridable)."""
    return AggregateEnv(**{**SIZE_TASK_V1, **kwargs})
