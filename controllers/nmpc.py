"""Nonlinear MPC for ``mrinav/Navigate-v0`` on the casadi route model (:mod:`.model`).

Every MRI cycle :meth:`NMPC.act` solves, from its estimate of the current state, an
optimal control problem over ``N`` cycles (:class:`NMPCSettings`; docs/controllers.md):

- **dynamics**: :class:`~.model.RouteModel` — the environment's body sub-step built from
  :mod:`mrinav.laws` (the same code as the cycle model that is tested equal to the
  environment's step), along the route ahead: the start's segment, the route's child and
  grandchild (``n_slots`` segments), with the junction hand-over and, as states, the side
  of each divider at its crossing. The prediction is coarser than the environment
  (``model_substeps`` per cycle instead of the scenario's; default 1 + 1, with the
  hand-over corrected for the coarse step): a modelling choice whose mismatch
  ``experiments/nmpc_model_mismatch.py`` measures. Single shooting.
- **state estimate**: the observation's estimate is the tracker's filtered position of
  ``L + 1`` cycles ago predicted forward on a straight line (``latency_model``); the NMPC
  recovers that filtered position exactly (the tracker's linear model is known) and
  predicts the ``L + 1`` cycles with its route model and the commands it sent (fixed
  "past" stages of the OCP). The flow's cardiac phase is estimated from the observed
  axial progress (``pulsatile="estimate"``). ``oracle=True`` starts from the privileged
  true position instead.
- **decision**: the played plateau gradient per axis / ``G_max`` (the model's ``u``); the
  first ``n_free`` cycles free, the rest held over blocks of ``block`` cycles.
- **scanner constraints**: ``|u_i| ≤ u_max`` (saturation, slew-limited triangle), the
  duty cycle inside the model (no propulsion while imaging), and the coil-heating budget:
  per stage ``|u_{k,i}| ≤ cap_{k,i}``, the largest plateau the scanner's limiter plays
  unchanged (``rms_margin(e_k, u) ≥ 0``) when the heating average ``e_k`` is propagated by
  the limiter from the current one (the scanner's reported budget, ``heat_budget`` in the
  observation where the rung has it, or the controller's record of what it played) with
  every earlier stage at its cap — the worst case, so any plan within the caps meets the
  exact budget (``e`` grows with the gradient, the budget shrinks with ``e``); as bounds,
  the QP stays exact after one iteration (the budget itself is concave in ``u`` and a
  Gauss-Newton step linearises it badly). Heat is also priced (``w_effort_hot``).
- **lumen**: ``|radial_k|² ≤ (R_k (1 − δ) − a_h)² + S R_k²`` in the segment the body is
  predicted in, at every stage (soft: one slack ``S ≥ 0`` with an exact L1 penalty, so an
  estimate at the wall cannot make the problem infeasible).
- **cost** (least squares): for every divider on the route within the horizon, the
  shortfall of the crossing side ``z_j`` (units of that segment's R) behind ``m_j`` (the
  target side plus ``side_margin`` + ``side_sigma`` lateral standard deviations of the
  start, capped at ``side_cap``; ``side_margin_v1`` and ``side_cap_v1`` on a scenario with
  the v1 body motion): ``w_cross · max(m_j − z_j, 0)²``; at every stage the
  shortfall in the segment the body is predicted in (``w_stage``: reach the target side
  early); for a divider the horizon does not reach, the terminal side (``w_terminal``);
  plus ``w_effort · Σu²`` per axis (heat-priced). With two dividers in reach the NMPC
  pre-positions for the second while still before the first (the hard rung's lookahead).

The controller is split by role: the OCP and its solvers (:mod:`.nmpc_ocp`), the state
estimate from the observation (:mod:`.nmpc_estimator`), the coil-heat budget on the
scanner's laws (:mod:`.nmpc_heat`), the settings record (:mod:`.nmpc_settings`); this
module holds the decision of a cycle and the controller interface.

Solvers (``solver``): ``rti`` (default) — real-time iterations: a Gauss-Newton SQP step
per cycle from the shifted previous plan (``rti_first_iter`` steps without one), through
casadi function buffers (one function for residuals, constraints and their Jacobians;
qpOASES on the dense QP); ``sqp`` — casadi's ``sqpmethod`` with ``qrqp`` and the same
Gauss-Newton Hessian, to convergence; ``ipopt`` — the same NLP with ipopt. Built once; per
call only the parameter vector and the bounds change; the primal guess is the previous
solution shifted by one cycle. A failed or over-budget solve falls back to the shifted
previous plan (or a push toward the target side) and is counted in :attr:`NMPC.stats`.
Without a divider ahead (target leaf, or off the route) it returns zero without solving.

Information used: the observation (:class:`mrinav.envs.ObservationLayout`: the estimate's
position and velocity, its standard deviations, the segment descriptors, the route flag,
the divider ahead and, where the rung has them, the divider after it and the heating
budget), the vessel map (to place the estimate and to continue the route across
junctions), the scanner's limits, the tracker's model (latency, μ, noise), the nominal
body and flow (mean speeds, pulsatile amplitude and heart rate), and the commands it sent.
"""

from __future__ import annotations

import time

import numpy as np

from mrinav.config import ConfigError
from mrinav.envs._core import observation_layout
from mrinav.envs.navigate import core_params
from mrinav.nav.scanner import heat_of_load

from .base import Controller, register_controller
from .model import build_route_model
from .nmpc_estimator import NMPCEstimator
from .nmpc_heat import NMPCHeatBudget
from .nmpc_ocp import NMPCProblem
from .nmpc_settings import NMPCSettings


class NMPC(NMPCProblem, NMPCEstimator, NMPCHeatBudget):
    """NMPC controller for one scenario (see the module docstring).

    ``act(obs)`` returns the action in [−1, 1]^dim (float64): the planned played gradient
    per axis / G_max, which the scanner's limiter leaves unchanged.
    """

    def __init__(self, scenario, settings: NMPCSettings | None = None):
        s = self.settings = NMPCSettings() if settings is None else settings
        if len(scenario.bodies) != 1:
            raise ValueError("NMPC: single-body scenarios only")
        self.scenario = scenario
        self.model = self._route_model(scenario)
        m = self.model
        self.dim, self.nx = m.dim, m.nx
        self.tr = m.repetition_time
        self.tp = float(scenario.scanner.propulsion_time)
        self.budget = self.tr if s.time_budget is None else float(s.time_budget)
        #: the environment's observation layout (:class:`mrinav.envs.ObservationLayout`)
        self.layout = observation_layout(core_params(scenario, s.oracle), scenario.ladder, scenario.swarm)
        self.fields = self.layout.slices()
        self.ta = m.tree_arrays
        self.root = int(scenario.tree.root)
        self.r0, self.l0, self.v0 = self.layout.scales
        self.scanner_params = scenario.scanner.params()
        self.grms2 = float(heat_of_load(1.0, self.scanner_params.rms_gradient))    # G_rms² [T²/m²]
        ph = scenario.motion_plan()["phys"]
        self._eta, self._faxen, self._pipe = float(ph.viscosity), float(ph.faxen), bool(ph.pipe)
        self.amplitude, self.frequency = float(ph.pulsatility), float(ph.frequency)    # the nominal flow's waveform
        # control stages -> control index (free leading cycles, then blocks)
        idx = [k if k < s.n_free else s.n_free + (k - s.n_free) // s.block for k in range(s.horizon)]
        self.u_index = np.array(idx)
        self.nu_blocks = int(self.u_index[-1]) + 1
        self.block_first = np.array([int(np.flatnonzero(self.u_index == j)[0]) for j in range(self.nu_blocks)])
        self.latency = int(scenario.tracking.latency_cycles)
        self.mobility = float(scenario.mobility())          # the tracker's μ (its input matrix B)
        self.noise_std = float(scenario.tracking.noise_std)
        self.n_past = (self.latency + 1 + s.max_dropouts) if (s.latency_model and not s.oracle) else 0
        self._param_cache: dict = {}
        self._build()
        self.reset()

    def _route_model(self, scenario):
        """The prediction model (:func:`mrinav.controllers.model.build_route_model`)."""
        s = self.settings
        return build_route_model(scenario, n_slots=s.n_slots, substeps=tuple(s.model_substeps),
                                 inertial=s.model_inertial, speed_eps=s.speed_eps, junction=s.model_junction)

    # -- episode ------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Start an episode: clock, heating record, route memory and plan cleared, stats
        per episode (``seed`` is accepted for the common interface; the NMPC is
        deterministic)."""
        self.k = 0
        self.rms = np.zeros(self.dim)
        self.plan_u = None       # [dim, nb] of the last solution
        self.plan_age = 0
        self.plan_route = None
        self.route_next: dict[int, int] = {}
        self.prev_pos = None     # world position of the last estimate (segment continuity)
        self.sent = []           # per cycle: the played plateau / G_max and the impulse [T·s/m]
        self.impulses = []
        self.post = {}           # cycle -> (filtered position, velocity, had a measurement)
        self._phase_data = []    # (cycle mid time [s], axial progress / mean-flow progress)
        self._phase_cache = (-1, None)
        self._true_prev = None   # (cycle, true position, segment) of the oracle's last call
        self.prev_true = None
        self.last = {}           # the last solve's parameter vector and solution (tests, demo)
        self.stats = {"solves": 0, "failures": 0, "over_budget": 0, "fallbacks": 0, "idle": 0,
                      "solve_times": [], "iterations": []}

    # -- the decision ----------------------------------------------------------------------
    def _margins(self, route, sigma, scale=1.0):
        s, ta = self.settings, self.ta
        margin, cap = ((s.side_margin_v1, s.side_cap_v1) if getattr(self.scenario, "physics", "v0") == "v1"
                       else (s.side_margin, s.side_cap))
        out = np.full(s.n_slots - 1, margin)
        for j in range(min(len(route) - 1, s.n_slots - 1)):
            out[j] = min(margin + s.side_sigma * sigma / ta.radii[route[j]], cap)
        return out * scale

    def parameters(self, start) -> np.ndarray:
        """The OCP's parameter vector for a start from :meth:`observe` (and the heating
        state)."""
        s, m, ta = self.settings, self.model, self.ta
        d, npast = self.dim, self.n_past
        route, pos = start["route"], np.asarray(start["pos"], dtype=float)
        sg = route[0]
        st, dr, R = ta.starts[sg], ta.dirs[sg], ta.radii[sg]
        rel = pos - st
        sax = rel @ dr
        rad = rel - sax * dr
        lim = R * (1.0 - s.lumen_margin) - m.hydrodynamic_radius
        rn = np.linalg.norm(rad)
        if rn > lim:                      # the start projected into the model's lumen
            pos = st + sax * dr + rad * (lim / rn)
        x0 = m.state(pos, self._flow_velocity(sg, pos), 0)
        amp, t_off = self.pulse_model()
        u_past = np.zeros((npast, d))
        t_past = np.zeros(npast)
        mask = np.zeros(npast)
        past = start["past"][-npast:] if npast else []
        for i, (j, u) in enumerate(past):
            r = npast - len(past) + i
            u_past[r], t_past[r], mask[r] = u, j * self.tr + t_off, 1.0
        t_now = self.k * self.tr + t_off
        hot = self.hotness()
        w_eff = s.w_effort + (s.w_effort_hot - s.w_effort) * hot
        n = np.abs(self.ta.div_n[route[0]])
        w_stg = s.w_stage + (s.w_stage_hot - s.w_stage) * float(hot @ n / max(n.sum(), 1e-12))
        key = tuple(route)
        if key not in self._param_cache:
            self._param_cache[key] = m.param(route, 0.0, 0.0)
        rp = self._param_cache[key].copy()
        rp[1] = amp
        return np.concatenate([x0, rp, self._margins(route, start["sigma"], start.get("margin_scale", 1.0)), self.rms,
                               u_past.ravel(), t_past, mask, [t_now], w_eff, [w_stg]])

    def act(self, obs) -> np.ndarray:
        """The action [dim] in [−1, 1] for the current cycle (float64)."""
        s, m, f = self.settings, self.model, self.fields
        d = self.dim
        o = np.asarray(obs, dtype=float)
        self.read_heat(o)                # the scanner's gradient monitor, where the rung has it
        parsed = self.observe(o)
        if parsed is None:               # no divider ahead (target leaf, or off route)
            a = np.zeros(d)
            self.stats["idle"] += 1
            self.plan_u = None
        else:
            route = parsed["route"]
            par = self.parameters(parsed)
            caps = self.heat_caps()
            self.lbx_now = np.concatenate([-caps.ravel(), [0.0]])
            self.ubx_now = np.concatenate([caps.ravel(), [np.inf]])
            fallback = self._fallback(route)
            w0 = self._guess(route)
            clock = time.thread_time if s.budget_clock == "cpu" else time.perf_counter
            t_start = clock()
            if s.solver == "rti":
                fresh = self.plan_u is None
                w, info = self._solve_rti(w0, par, s.rti_first_iter if fresh else s.rti_iter)
                dt = clock() - t_start
            else:
                sol = self.solver(x0=np.clip(w0, self.lbx_now, self.ubx_now), p=par, lbx=self.lbx_now,
                                  ubx=self.ubx_now, lbg=self.lbg, ubg=self.ubg)
                dt = clock() - t_start
                try:
                    info = self.solver.stats()
                except RuntimeError:      # casadi raises when a solve aborted early
                    info = {}
                w = np.asarray(sol["x"]).ravel()
            self.stats["solves"] += 1
            self.stats["solve_times"].append(dt)
            self.stats["iterations"].append(int(info.get("iter_count", -1)))
            ok = self._accept(info, w, par)
            self.last = {"p": par, "w": w, "ok": ok, "route": list(route)}
            if ok:      # the new plan (a late one serves from the next cycle on)
                self.plan_u = w[:d * self.nu_blocks].reshape(self.nu_blocks, d).T
                self.plan_age = 0
                self.plan_route = list(route)
            else:
                self.stats["failures"] += 1
            if ok and dt <= self.budget:
                a = self.plan_u[:, 0].copy()
            else:
                self.stats["over_budget"] += int(ok)
                self.stats["fallbacks"] += 1
                a = fallback
        # within the scanner's limits: saturation, slew (u_max) and the coil-heating cap of
        # this cycle (the limiter's own G² D ≤ budget), so the scanner plays it unchanged
        cap = self.cycle_cap()
        a = np.minimum(np.maximum(np.where(np.isfinite(a), a, 0.0), -cap), cap)
        self.record_played(a)
        self.k += 1
        if self.plan_u is not None:
            self.plan_age += 1
        return a

    def _fallback(self, route):
        """The safe command: the previous plan shifted by its age, else a push toward the
        target side of the first divider."""
        if self.plan_u is not None:
            j = min(self.plan_age, self.settings.horizon - 1)
            return self.plan_u[:, int(self.u_index[j])].copy()
        return self._push(route)

    def _push(self, route):
        ta, m = self.ta, self.model
        n = ta.div_n[route[0]]
        sgn = 1.0 if ta.dirs[route[1]] @ n > 0 else -1.0
        v = sgn * n
        return m.scanner.u_max * v / max(np.max(np.abs(v)), 1e-12)

    def _guess(self, route):
        """Primal guess: the previous plan shifted by the cycles since it was made, else a
        partial push along the first divider's normal."""
        s, m = self.settings, self.model
        d, N, nb = self.dim, s.horizon, self.nu_blocks
        if self.plan_u is not None:
            shift = min(self.plan_age, N - 1)
            U = np.empty((d, nb))
            for j in range(nb):
                k_new = int(self.block_first[j])
                U[:, j] = self.plan_u[:, int(self.u_index[min(k_new + shift, N - 1)])]
        else:
            # no exact zeros: the scanner's pulse integral has a kink at u_i = 0
            push = 0.5 * self._push(route)
            push = np.where(np.abs(push) < 0.02, 0.02, push)
            U = np.repeat(push[:, None], nb, axis=1)
        return np.concatenate([U.T.ravel(), [0.0]])


# ---------------------------------------------------------------------------------------
# The controller interface (mrinav.controllers.base)
# ---------------------------------------------------------------------------------------


class NMPCController(Controller):
    """:class:`NMPC` behind the controller interface (``make_controller("nmpc", ...)``).

    Settings are the fields of :class:`NMPCSettings` (keyword arguments, validated like
    every controller's); ``oracle`` is set by the registered name (``oracle`` reads the
    privileged true position)."""

    name = "nmpc"
    privileged = False
    Settings = NMPCSettings
    defaults: dict = {}

    def __init__(self, scenario, **settings):
        if "oracle" in settings:
            raise ConfigError("oracle: set by the controller's name (nmpc, oracle), not a setting")
        self._scenario = scenario
        super().__init__(scenario, **{**self.defaults, **settings, "oracle": self.privileged})

    def build(self) -> None:
        self.core = NMPC(self._scenario, self.settings)

    def on_reset(self, seed) -> None:
        self.core.reset(seed)
        self.stats = {"solver_failures": 0, "fallbacks": 0}

    def command(self, observation):
        a = self.core.act(observation)
        st = self.core.stats
        self.stats["solver_failures"] = int(st["failures"] + st["over_budget"])
        self.stats["fallbacks"] = int(st["fallbacks"])
        return a


class OracleNMPC(NMPCController):
    """The same NMPC fed the privileged observation: each body's true position (true axial
    position s/L, lateral offset and on-route flag in its true segment) in place of the
    delayed, noisy image — the true position, not the whole state (the flow's phase is
    estimated from the true positions; under a mismatch condition the body and flow are the
    nominal ones it was built with). An upper reference for perfect tracking."""

    name = "oracle"
    privileged = True


class IpoptNMPC(NMPCController):
    """The same NMPC with the same OCP solved by ipopt (the solver ratio in one run)."""

    name = "nmpc_ipopt"
    defaults = {"solver": "ipopt"}


register_controller("nmpc", NMPCController, replace=True)
register_controller("oracle", OracleNMPC, replace=True)
register_controller("nmpc_ipopt", IpoptNMPC, replace=True)

__all__ = ["NMPC", "NMPCSettings", "NMPCController", "OracleNMPC", "IpoptNMPC"]
