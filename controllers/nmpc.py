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
  start, capped at ``side_cap``): ``w_cross · max(m_j − z_j, 0)²``; at every stage the
  shortfall in the segment the body is predicted in (``w_stage``: reach the target side
  early); for a divider the horizon does not reach, the terminal side (``w_terminal``);
  plus ``w_effort · Σu²`` per axis (heat-priced). With two dividers in reach the NMPC
  pre-positions for the second while still before the first (the hard rung's lookahead).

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

import contextlib
import math
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from mrinav import laws
from mrinav.envs._core import observation_layout
from mrinav.envs.navigate import core_params
from mrinav.nav.scanner import (gradient_pulses_ref, heat_budget, heat_cap, heat_caps, heat_never_binds, heat_of_load,
                                heat_weight, pulse_integral_ref)

from .model import build_route_model, ca, route_slots, select_slot

#: The phases φ [rad] the cardiac-phase estimate searches (:meth:`NMPC.phase`).
_PHASE_GRID = np.linspace(0.0, 2.0 * math.pi, 256, endpoint=False)


#: Stand-in for an infinite bound in the QP.
BIG = 1e20


@contextlib.contextmanager
def _quiet_stdout():
    """Silence the C-level standard output (qpOASES prints its licence banner when a
    solver instance is made, whatever its print level)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


@dataclass(frozen=True)
class NMPCSettings:
    """Settings of :class:`NMPC` (units in brackets)."""

    horizon: int = 20
    """Prediction horizon N [MRI cycles] (20 × 30 ms: on the hard rung the root's end and
    its child's end from most positions; 24 gave the same successes, 15 % slower)."""
    n_free: int = 2
    """Leading cycles with their own control [cycles]; the rest is move-blocked."""
    block: int = 4
    """Cycles per control block in the tail [cycles]."""
    n_slots: int = 3
    """Route segments the model follows (the estimate's and the next ``n_slots − 1``)."""
    model_substeps: tuple = (1, 1)
    """(tracking, propulsion) sub-steps per cycle of the prediction model [-]."""
    model_inertial: bool | None = None
    """Inertial (True) or overdamped (False) prediction; None: the scenario's plan."""
    pulsatile: str = "estimate"
    """Flow of the model: ``"estimate"`` (the pulsatile factor ``1 + A sin(2π f t + φ)``
    with the amplitude A and heart rate f of the nominal flow and the cardiac phase φ
    estimated from the body's observed axial progress, :meth:`NMPC.phase`; the mean flow
    until ``phase_samples`` cycles are observed), ``"mean"`` (the mean flow throughout) or
    ``"clock"`` (φ = 0 at the controller's reset: right only where the environment's
    clock starts at the phase origin)."""
    phase_samples: int = 2
    """Observed cycles before the phase estimate is used [-]."""
    solver: str = "rti"
    """``"rti"`` (real-time iterations: Gauss-Newton SQP steps with the qrqp QP solver, run
    through casadi's low-overhead function buffers), ``"sqp"`` (casadi's sqpmethod with
    qrqp and the same Gauss-Newton Hessian, to convergence) or ``"ipopt"`` (the same NLP)."""
    max_iter: int = 200
    """Iteration limit of ``sqp`` and ``ipopt`` [-] (high: the solver-ratio measurement
    should not cut them)."""
    ipopt_mu_init: float = 1e-3
    """ipopt's initial barrier parameter (a warm start) [-]."""
    ipopt_mu_strategy: str = "adaptive"
    """ipopt's barrier update (``monotone`` or ``adaptive``)."""
    rti_iter: int = 1
    """Gauss-Newton steps per call of ``rti`` [-] (warm-started from the shifted plan)."""
    rti_first_iter: int = 4
    """Steps of ``rti`` when there is no plan to shift (first solve, new route) [-]."""
    rti_tol: float = 1e-4
    """``rti`` stops early when a step changes no command by more than this [-]."""
    levenberg: float = 1e-6
    """Levenberg-Marquardt term added to the Gauss-Newton Hessian of ``rti`` [-]."""
    qp_solver: str = "qpoases"
    """QP solver of ``rti``: ``"qpoases"`` (dense active set), ``"daqp"`` or ``"qrqp"``
    (casadi's conic plugins; measured on the hard rung's QPs through function buffers:
    qpOASES 13 µs median, daqp 11 µs but violating linearised constraints by up to 1e-5 on
    badly scaled QPs, qrqp up to 0.5 s and failing at its iteration limit)."""
    time_budget: float | None = None
    """Time budget of one solve [s]; None: the repetition time TR (a decision per
    cycle). A slower solve is counted as over budget and its command replaced by the
    fallback (its solution is kept as the plan for the following cycles). The solver is
    not stopped at the budget."""
    budget_clock: str = "cpu"
    """The clock the budget is checked on: ``"cpu"`` — the solving thread's CPU time
    (``time.thread_time``), i.e. a controller with a core of its own, so that a benchmark's
    results do not depend on other load on the machine (the same seeds give the same
    episodes on a busy shared machine); ``"wall"`` — elapsed time (``time.perf_counter``),
    which on a shared machine also counts the time the process waits for a core."""
    side_margin: float = 0.15
    """Target distance beyond the divider [fraction of the segment radius R]."""
    side_sigma: float = 1.5
    """Extra target distance per lateral standard deviation of the estimate [-]."""
    side_cap: float = 0.45
    """Largest target distance beyond the divider [fraction of R]."""
    w_cross: float = 10.0
    """Weight of the crossing-side shortfall [-]."""
    w_terminal: float = 1.0
    """Weight of the terminal side shortfall of a divider the horizon does not reach [-]."""
    w_stage: float = 1.0
    """Weight of the side shortfall at every stage, for the divider of the segment the body
    is predicted in (reach the target side early: the junction's timing is uncertain) [-]."""
    w_effort: float = 1e-3
    """Weight of Σ u² per cycle and axis while that axis' coil is cool [-]."""
    w_effort_hot: float = 0.2
    """Weight of Σ u² of an axis whose heating average is at the RMS limit [-] (a shadow
    price of coil heat: at the limit the scanner allows the sustained mean square only, so
    a gradient spent now is missing in the next boluses); in between, linear in the
    heating average from ``hot_from`` × G_rms² on."""
    w_stage_hot: float = 0.0
    """``w_stage`` when the lateral axes are hot (front-loaded pushes cost more heat than
    a uniform one) [-]."""
    hot_from: float = 0.9
    """Heating average [fraction of G_rms²] from which the hot weights phase in [-]."""
    blind_hot_from: float = 0.9
    """Heating average from which the blind-phase margin (no image yet) phases out [-]."""
    lumen_margin: float = 0.03
    """Lumen constraint margin δ [fraction of R]."""
    w_slack: float = 1e3
    """L1 weight of the lumen-constraint slack [per R²]."""
    lumen_stages: str = "all"
    """Where the lumen constraint is imposed: ``"all"`` stages or the ``"blocks"``' last
    stages (within a block the command is constant and the lateral motion monotone)."""
    latency_model: bool = True
    """Predict through the imaging latency with the route model: the observation's
    estimate is the tracker's filtered position of ``L + 1`` cycles ago predicted forward on
    a straight line (constant velocity) through the known commands; the NMPC recovers that
    filtered position (exactly: the tracker's model is known) and predicts the ``L + 1``
    cycles with its own model and the commands it sent (the junction turns and the lateral
    motion are what the straight line gets wrong). False: start from the estimate."""
    blind_sigma: float = 1.0
    """Until the first image arrives (the first ``L + 1`` cycles) the start is the filter's
    prior (on the axis); its spread enters the side margin times this factor (1: push for
    the worst start; 0: plan for the prior mean) [-]."""
    max_dropouts: int = 2
    """Consecutive lost images the latency prediction bridges (it then starts from the
    last filtered position that had a measurement) [-]."""
    oracle: bool = False
    """Use the privileged true-position fields of the observation (env ``privileged=True``)."""
    speed_eps: float = 1e-9
    """Regularisation of relative speeds in the model [m/s]."""


class NMPC:
    """NMPC controller for one scenario (see the module docstring).

    ``act(obs)`` returns the action in [−1, 1]^dim (float64): the planned played gradient
    per axis / G_max, which the scanner's limiter leaves unchanged.
    """

    def __init__(self, scenario, settings: NMPCSettings = NMPCSettings()):
        s = self.settings = settings
        if len(scenario.bodies) != 1:
            raise ValueError("NMPC: single-body scenarios only")
        if s.qp_solver not in ("daqp", "qpoases", "qrqp"):
            raise ValueError(f"qp_solver = {s.qp_solver!r}: allowed 'daqp', 'qpoases', 'qrqp'")
        if s.budget_clock not in ("cpu", "wall"):
            raise ValueError(f"budget_clock = {s.budget_clock!r}: allowed 'cpu', 'wall'")
        if s.solver not in ("rti", "sqp", "ipopt"):
            raise ValueError(f"solver = {s.solver!r}: allowed 'rti', 'sqp', 'ipopt'")
        if s.pulsatile not in ("estimate", "mean", "clock"):
            raise ValueError(f"pulsatile = {s.pulsatile!r}: allowed 'estimate', 'mean', 'clock'")
        if not (1 <= s.n_free <= s.horizon and s.block >= 1 and s.n_slots >= 2):
            raise ValueError("NMPC: need 1 <= n_free <= horizon, block >= 1, n_slots >= 2")
        self.scenario = scenario
        self.model = build_route_model(scenario, n_slots=s.n_slots, substeps=tuple(s.model_substeps),
                                       inertial=s.model_inertial,
                                       speed_eps=s.speed_eps)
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

    # -- the OCP -----------------------------------------------------------------------
    def _build(self):
        s, m = self.settings, self.model
        d, nx, N, nb, ns = self.dim, self.nx, s.horizon, self.nu_blocks, s.n_slots
        sm = m.scanner
        U = ca.SX.sym("U", d, nb)            # played gradient / G_max per control block
        S = ca.SX.sym("S")                   # lumen slack [R²] (one: an L∞ exact penalty)
        # parameters: x0 (at the start of the past stages), route parameters (slots; t0
        # unused), margins per divider [R], heating e0 (not in the OCP: the heating bounds come per
        # call; kept for checks of the plan), the past stages' commands, times and
        # mask, the current time
        npar = m.n_param
        npast = self.n_past
        P = ca.SX.sym("P", nx + npar + (ns - 1) + d + npast * (d + 2) + 1 + d + 1)
        o = 0
        x0 = P[o:o + nx]; o += nx
        pr = P[o:o + npar]; o += npar
        marg = P[o:o + ns - 1]; o += ns - 1
        e0 = P[o:o + d]; o += d
        u_past = [P[o + i * d:o + (i + 1) * d] for i in range(npast)]; o += npast * d
        t_past = P[o:o + npast]; o += npast
        mask = P[o:o + npast]; o += npast
        t_now = P[o]; o += 1
        w_eff = P[o:o + d]; o += d          # effort weights per axis (heat-priced)
        w_stg = P[o]; o += 1                # stage side weight
        self.n_param = P.shape[0]
        slots = route_slots(pr, d, ns)
        a_h = m.hydrodynamic_radius
        isx = m.sidx_index
        last_of_block = set(int(self.block_first[j]) - 1 for j in range(1, nb)) | {N - 1}
        x = x0
        for i in range(npast):      # through the latency with the commands already sent
            x = ca.if_else(mask[i] > 0.5, m.cycle(x, u_past[i], ca.vertcat(t_past[i], pr[1:])), x)
        x_now = x

        g, lbg, ubg = [], [], []
        res = []                    # least-squares residuals: J = Σ r² + w_slack S
        xs = []
        for k in range(N):          # single shooting over the route model
            uk = U[:, int(self.u_index[k])]
            x = m.cycle(x, uk, ca.vertcat(t_now + k * self.tr, pr[1:]))
            xs.append(x)
            if s.lumen_stages == "all" or k in last_of_block:
                geo = select_slot(slots, x[isx])
                rel = x[:d] - geo["start"]
                radial = rel - ca.dot(rel, geo["direc"]) * geo["direc"]
                lim = geo["R"] * (1.0 - s.lumen_margin) - a_h
                g.append((ca.dot(radial, radial) - lim * lim) / (geo["R"] ** 2) - S)
                lbg.append(-ca.inf)
                ubg.append(0.0)
            res.append(ca.sqrt(w_eff) * uk)
            if s.w_stage > 0.0 or s.w_stage_hot > 0.0:
                geo = select_slot(slots, x[isx])
                side = (ca.dot(x[:d] - geo["start"], geo["n"]) - geo["c"]) / geo["R"]
                m_k = sum(geo["w"][j] * marg[j] for j in range(ns - 1))
                res.append(ca.sqrt(w_stg) * geo["active_next"] * ca.fmax(m_k - side, 0.0))
        # crossing sides of the dividers the horizon reaches
        for j in range(ns - 1):
            res.append(math.sqrt(s.w_cross) * ca.fmax(marg[j] - x[isx + 1 + j], 0.0))
        # terminal side in the segment the horizon ends in (if it has a divider on the route)
        geo = select_slot(slots, x[isx])
        side = (ca.dot(x[:d] - geo["start"], geo["n"]) - geo["c"]) / geo["R"]
        m_end = sum(geo["w"][j] * marg[j] for j in range(ns - 1))
        res.append(math.sqrt(s.w_terminal) * geo["active_next"] * ca.fmax(m_end - side, 0.0))
        res.append(S)               # S² (with the L1 term below): a well-conditioned QP in S
        r = ca.vertcat(*res)
        J = ca.sumsqr(r) + s.w_slack * S
        w = ca.vertcat(ca.vec(U), S)
        self.nw = w.shape[0]
        self.predict = ca.Function("predict", [w, P], [ca.horzcat(x_now, *xs)], ["w", "p"], ["X"])
        self.constraints = ca.Function("constraints", [w, P], [ca.vertcat(*g)], ["w", "p"], ["g"])
        self.lbx = np.concatenate([np.full(d * nb, -sm.u_max), [0.0]])
        self.ubx = np.concatenate([np.full(d * nb, sm.u_max), [np.inf]])
        self.lbg, self.ubg = np.array(lbg, dtype=float), np.array(ubg, dtype=float)
        self.lbx_now, self.ubx_now = self.lbx.copy(), self.ubx.copy()
        self.n_res = r.shape[0]
        if s.solver == "rti":
            self._build_rti(w, P, r, ca.vertcat(*g))
            return
        nlp = {"x": w, "p": P, "f": J, "g": ca.vertcat(*g)}
        # Gauss-Newton Hessian of the least-squares cost (convex QPs; constraint curvature
        # ignored): 2 JᵀJ of the residuals, scaled by the objective multiplier
        jr = ca.jacobian(r, w)
        lam_f = ca.SX.sym("lam_f")
        lam_g = ca.SX.sym("lam_g", len(lbg))
        h = 2.0 * lam_f * ca.mtimes(jr.T, jr)
        hess = ca.Function("nlp_hess_l", [w, P, lam_f, lam_g], [h if s.solver == "sqp" else ca.triu(h)],
                           ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])   # ipopt takes the upper triangle
        if s.solver == "sqp":
            opts = {"qpsol": "qrqp", "max_iter": s.max_iter, "print_header": False, "print_iteration": False,
                    "print_status": False, "print_time": False, "error_on_fail": False,
                    "hess_lag": hess,
                    "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                                      "error_on_fail": False}}
            self.solver = ca.nlpsol("nmpc", "sqpmethod", nlp, opts)
        else:
            opts = {"hess_lag": hess, "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                    "error_on_fail": False, "ipopt.max_iter": s.max_iter, "ipopt.tol": 1e-6,
                    "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": s.ipopt_mu_init,
                    "ipopt.mu_strategy": s.ipopt_mu_strategy}
            self.solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)

    def _build_rti(self, w, P, r, gx):
        """The real-time iteration: one casadi function for residuals, constraints and
        their Jacobians, and a dense QP, both called through casadi's function buffers
        (no Python-side conversion; the constraint Jacobian is written where the QP reads
        it)."""
        s = self.settings
        nw, nr, ng = self.nw, self.n_res, gx.shape[0]
        out = ca.vertcat(r, gx)         # one Jacobian: residuals and constraints share the sweep
        self._lin = ca.Function("nmpc_lin", [w, P], [out, ca.densify(ca.jacobian(out, w))])
        qopts = {"qrqp": {"print_iter": False, "print_header": False, "print_info": False},
                 "qpoases": {"printLevel": "none", "sparse": False}, "daqp": {}}[s.qp_solver]
        qopts["error_on_fail"] = False
        with _quiet_stdout():
            self._qp = ca.conic("nmpc_qp", s.qp_solver, {"h": ca.Sparsity.dense(nw, nw),
                                                         "a": ca.Sparsity.dense(ng, nw)}, qopts)
        q = self._q = {"h": np.zeros(nw * nw), "g": np.zeros(nw), "a": np.zeros(ng * nw), "lba": np.zeros(ng),
                       "uba": np.zeros(ng), "lbx": np.zeros(nw), "ubx": np.zeros(nw), "x0": np.zeros(nw),
                       "lam_x0": np.zeros(nw), "lam_a0": np.zeros(ng),
                       "x": np.zeros(nw), "cost": np.zeros(1), "lam_a": np.zeros(ng), "lam_x": np.zeros(nw)}
        self._w = np.zeros(nw)
        self._p = np.zeros(self.n_param)
        self._val = np.zeros(nr + ng)
        self._jac = np.zeros((nr + ng) * nw)
        self._res, self._gv = self._val[:nr], self._val[nr:]
        self._lin_buf, self._lin_run = self._lin.buffer()
        for i, arr in enumerate((self._w, self._p)):
            self._lin_buf.set_arg(i, memoryview(arr))
        for i, arr in enumerate((self._val, self._jac)):   # the Jacobian column-major
            self._lin_buf.set_res(i, memoryview(arr))
        with _quiet_stdout():
            self._qp_buf, self._qp_run = self._qp.buffer()
        for i, name in enumerate(["h", "g", "a", "lba", "uba", "lbx", "ubx", "x0", "lam_x0", "lam_a0"]):
            self._qp_buf.set_arg(i, memoryview(q[name]))
        for i, name in enumerate(["x", "cost", "lam_a", "lam_x"]):
            self._qp_buf.set_res(i, memoryview(q[name]))
        # views: J_r [nr, nw] over the column-major buffer, J_g [ng, nw] the QP's, H [nw, nw]
        J = self._jac.reshape(nw, nr + ng)
        self._JR = J[:, :nr].T
        self._JGsrc = J[:, nr:]
        self._Adst = q["a"].reshape(nw, ng)
        self._JG = self._Adst.T
        self._H = q["h"].reshape(nw, nw)
        self._diag = np.arange(nw) * (nw + 1)
        self._lbg_q = np.maximum(self.lbg, -BIG)
        self.solver = None
        # first calls allocate: run both once here, not in the first decision
        self._lin_run()
        q["h"][self._diag] = 1.0
        q["lba"][:], q["uba"][:], q["lbx"][:], q["ubx"][:] = -1.0, 1.0, -1.0, 1.0
        with _quiet_stdout():
            self._qp_run()

    def _solve_rti(self, w0, par, iters):
        """Gauss-Newton SQP steps from ``w0``: returns ``(w, info)``."""
        s, q = self.settings, self._q
        self._p[:] = par
        w = np.minimum(np.maximum(w0, self.lbx_now), self.ubx_now)     # np.clip, without its overhead
        ok, k = True, 0
        lm = s.levenberg
        for k in range(1, iters + 1):
            self._w[:] = w
            self._lin_run()
            self._Adst[:] = self._JGsrc
            JR = self._JR
            np.dot(JR.T, JR, out=self._H)              # Gauss-Newton: H = 2 JᵀJ (+ Levenberg)
            self._H *= 2.0
            q["h"][self._diag] += lm
            np.dot(JR.T, self._res, out=q["g"])
            q["g"] *= 2.0
            q["g"][-1] += s.w_slack
            np.subtract(self.lbg, self._gv, out=q["lba"])
            np.maximum(q["lba"], -BIG, out=q["lba"])   # the QP solvers want finite bounds
            np.subtract(self.ubg, self._gv, out=q["uba"])
            np.subtract(self.lbx_now, w, out=q["lbx"])
            np.subtract(self.ubx_now, w, out=q["ubx"])
            np.minimum(q["ubx"], BIG, out=q["ubx"])
            self._qp_run()
            dw = q["x"]
            lin = self._JG @ dw
            # the QP's own feasibility (a failed QP returns its last iterate)
            if not (np.isfinite(dw).all() and (lin <= q["uba"] + 1e-6).all() and (lin >= q["lba"] - 1e-6).all()
                    and (dw >= q["lbx"] - 1e-8).all() and (dw <= q["ubx"] + 1e-8).all()):
                ok = False
                break
            w = np.minimum(np.maximum(w + dw, self.lbx_now), self.ubx_now)
            if np.abs(dw[:-1]).max() < s.rti_tol:
                break
        return w, {"success": ok, "iter_count": k, "return_status": "rti" if ok else "qp_failed"}


    # -- interface -----------------------------------------------------------------------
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

    # -- observation -> state ------------------------------------------------------------
    def _place(self, o):
        """The estimate's segment (descriptor match, continuity with the last estimate) and
        world position [m]."""
        f, ta = self.fields, self.ta
        dirn = o[f["direction"][0]]
        rr = o[f["radius"][0]][0] * self.r0
        ll = o[f["length"][0]][0] * self.l0
        score = (np.abs(ta.dirs - dirn).sum(axis=1) + np.abs(ta.radii - rr) / self.r0
                 + np.abs(ta.lens - ll) / self.l0)
        cand = np.flatnonzero(score <= score.min() + 1e-4)
        ax, lat = o[f["axial"][0]][0], o[f["lateral"][0]]
        recon = {int(c): ta.starts[c] + ax * ta.lens[c] * ta.dirs[c] + lat * ta.radii[c]
                 for c in cand}
        if len(cand) == 1 or self.prev_pos is None:
            sg = int(cand[0])
        else:
            sg = min(recon, key=lambda c: float(np.linalg.norm(recon[c] - self.prev_pos)))
        return sg, recon[sg]

    def _place_true(self, o, near):
        """The true segment and position from the privileged fields: the segment whose
        reconstruction of the true point lies nearest ``near`` (the last true position)."""
        f, ta = self.fields, self.ta
        ax, lat = o[f["true_axial"][0]][0], o[f["true_lateral"][0]]
        pts = ta.starts + (ax * ta.lens)[:, None] * ta.dirs + lat[None, :] * ta.radii[:, None]
        c = int(np.argmin(np.linalg.norm(pts - near, axis=1)))
        return c, pts[c], bool(o[f["true_on_route"][0]][0] > 0.5)

    def _learn_route(self, o, sg):
        """Route memory from the route-oriented divider fields of the estimate's segment."""
        f, ta = self.fields, self.ta
        if o[f["on_route"][0]][0] < 0.5:
            return
        c1 = route_child(ta.children, ta.dirs, sg, o[f["divider_normal"][0]])
        if c1 is None:
            return
        self.route_next[sg] = c1
        if "next2_divider_normal" in f:
            c2 = route_child(ta.children, ta.dirs, c1, o[f["next2_divider_normal"][0]])
            if c2 is not None:
                self.route_next[c1] = c2

    def _flow_velocity(self, seg, pos):
        """Mean-flow velocity [m/s] at ``pos`` in ``seg`` (the model's initial velocity)."""
        ta, a_h = self.ta, self.model.hydrodynamic_radius
        R, vbar, dr = ta.radii[seg], ta.vmean[seg], ta.dirs[seg]
        rel = pos - ta.starts[seg]
        xi = min(float(np.linalg.norm(rel - (rel @ dr) * dr)) / R, 1.0)
        lam = a_h / R
        if self._pipe:
            u = laws.poiseuille_pipe_speed(xi, 0.0, vbar, 2.0) + self._faxen * laws.faxen_correction_pipe(vbar, lam)
        else:
            u = laws.poiseuille_channel_speed(xi, vbar, 2.0) + self._faxen * laws.faxen_correction_channel(vbar, lam)
        return float(u) * dr

    def _filtered(self, o, pos_est):
        """The tracker's filtered position of cycle ``m = n − L − 1`` recovered from the
        estimate (``n`` the current cycle): ``x̂_{m|m} = x̂ − (L + 1) T v̂ − μ Σ u_j``
        (the tracker's straight-line prediction undone, ``u_j`` the impulses it was fed).
        Returns the cycle of the last filtered position that had a measurement and the
        list kept in :attr:`post`, or None before the first measurement arrived."""
        n, L, T = self.k, self.latency, self.tr
        m = n - L - 1
        if m < 0:
            return None
        v = o[self.fields["velocity"][0]] * self.v0
        p = pos_est - (L + 1) * T * v - self.mobility * np.sum(self.impulses[m:n], axis=0)
        measured = True
        if m - 1 in self.post:          # a lost image: the filter only predicted
            pp, vp, _ = self.post[m - 1]
            pred = pp + T * vp + self.mobility * self.impulses[m - 1]
            measured = bool(np.max(np.abs(p - pred)) > 1e-7 * self.r0 + 1e-9)
        self.post[m] = (p, v, measured)
        best = m
        for j in range(m, m - self.settings.max_dropouts - 1, -1):
            if j in self.post and self.post[j][2]:
                best = j
                break
        return best

    def _segment_of(self, pos, sg):
        """The segment of ``pos`` on the way to the estimate's segment ``sg`` (walk up while
        behind a segment's start)."""
        ta = self.ta
        while True:
            s_ax = (pos - ta.starts[sg]) @ ta.dirs[sg]
            par = int(ta.parent[sg])
            if s_ax >= 0.0 or par < 0:
                break
            sg = par
        s_ax = (pos - ta.starts[sg]) @ ta.dirs[sg]
        if s_ax > ta.lens[sg] and sg in self.route_next:
            sg = self.route_next[sg]
        return sg

    def observe(self, obs):
        """Parse an observation into the OCP's start: a dict with the route segments (the
        first one the start's), the start position [m] and velocity, the past commands to
        predict through (``past``: list of (cycle, plateau / G_max)), and the lateral
        uncertainty [m]; ``None`` when no divider on the route lies ahead (idle)."""
        s, f, ta = self.settings, self.fields, self.ta
        o = np.asarray(obs, dtype=float)
        sg, pos = self._place(o)
        self.prev_pos = pos
        self._learn_route(o, sg)
        past = []
        scale = 1.0
        if s.oracle:
            near = self.prev_true if self.prev_true is not None else pos
            sg, pos, onr = self._place_true(o, near)
            self.prev_true = pos
            if self._true_prev is not None and self._true_prev[0] == self.k - 1:
                self._phase_sample(self.k - 1, self._true_prev[1], pos, self._true_prev[2])
            self._true_prev = (self.k, pos, sg)
            sigma = 0.0
            if not onr:
                return None
        else:
            onr = o[f["on_route"][0]][0] > 0.5
            sigma = self.noise_std
            m = self._filtered(o, pos) if s.latency_model else None
            if m is None:        # no measurement yet (or no latency model): the filter's spread;
                # with a hot coil no margin at all (a push for the worst start costs heat in
                # every bolus; the first image comes L + 1 cycles later)
                sigma = max(sigma, s.blind_sigma * float(np.max(o[f["position_std"][0]])) * ta.radii[sg])
                n = np.abs(o[f["divider_normal"][0]])
                hot = self.hotness(s.blind_hot_from)
                scale = 1.0 - float(hot @ n / max(n.sum(), 1e-12))   # the axes that push across
                if not onr:
                    return None
            else:
                mm = self.k - self.latency - 1           # the newest filtered position
                if self.post[mm][2] and mm - 1 in self.post and self.post[mm - 1][2]:
                    p_prev = self.post[mm - 1][0]
                    self._phase_sample(mm - 1, p_prev, self.post[mm][0], self._segment_of(p_prev, sg))
                pos = self.post[m][0]
                past = [(j, self.sent[j]) for j in range(m, self.k)]
                sg = self._segment_of(pos, sg)
                if sg not in self.route_next:      # the start is in a segment without a known divider
                    return None
        route = [sg]
        while len(route) < s.n_slots and route[-1] in self.route_next:
            route.append(self.route_next[route[-1]])
        if len(route) < 2:
            return None
        return {"route": route, "pos": pos, "past": past, "sigma": sigma, "margin_scale": scale}

    # -- the decision ----------------------------------------------------------------------
    def _margins(self, route, sigma, scale=1.0):
        s, ta = self.settings, self.ta
        out = np.full(s.n_slots - 1, s.side_margin)
        for j in range(min(len(route) - 1, s.n_slots - 1)):
            out[j] = min(s.side_margin + s.side_sigma * sigma / ta.radii[route[j]], s.side_cap)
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

    def hotness(self, start: float | None = None) -> np.ndarray:
        """Per axis, 0 (cool) … 1 (heating average at the RMS limit): linear from
        ``start`` (default ``hot_from``) × G_rms² on."""
        h0 = self.settings.hot_from if start is None else float(start)
        return np.minimum(np.maximum((self.rms / self.grms2 - h0) / max(1.0 - h0, 1e-9), 0.0), 1.0)

    def pulse_model(self) -> tuple[float, float]:
        """(amplitude A, time offset φ/(2π f) [s]) of the model's pulsatile factor
        ``1 + A sin(2π f (t + offset))`` on the controller's clock (cycles since reset × TR)."""
        s, A = self.settings, self.amplitude
        if s.pulsatile == "mean" or A == 0.0:
            return 0.0, 0.0
        if s.pulsatile == "clock":
            return A, 0.0
        ph = self.phase()
        if ph is None:
            return 0.0, 0.0
        return A, ph / (2.0 * math.pi * self.frequency)

    def phase(self) -> float | None:
        """The cardiac phase φ [rad] on the controller's clock, or None (too few samples).

        Each observed cycle gives the ratio ``r`` of the body's axial progress to the one
        the mean flow at its lateral position would give (plus the command's own axial
        part); the pulsatile factor averaged over the cycle is ``r``. ``φ`` minimises
        ``Σ (r − 1 − A sin(ω t + φ))²`` (``ω = 2π f``, ``t`` the cycle's mid time, A the
        nominal amplitude) on a grid of 256 phases (two samples resolve the ambiguity of one)."""
        data = self._phase_data
        if len(data) < self.settings.phase_samples:
            return None
        if self._phase_cache[0] == len(data):
            return self._phase_cache[1]
        t = np.array([d[0] for d in data])
        r = np.array([d[1] for d in data]) - 1.0
        w = 2.0 * math.pi * self.frequency
        grid = _PHASE_GRID
        cost = ((r[None, :] - self.amplitude * np.sin(w * t[None, :] + grid[:, None])) ** 2).sum(axis=1)
        ph = float(grid[int(np.argmin(cost))])
        self._phase_cache = (len(data), ph)
        return ph

    def _phase_sample(self, cycle: int, p0, p1, seg: int) -> None:
        """Record the axial progress ratio of ``cycle`` (position ``p0`` at its start in
        ``seg``, ``p1`` at its end)."""
        ta = self.ta
        dr, L, R = ta.dirs[seg], ta.lens[seg], ta.radii[seg]
        s0, s1 = (p0 - ta.starts[seg]) @ dr, (p1 - ta.starts[seg]) @ dr
        if not (0.0 <= s0 and s1 <= L):      # crossed a junction or the inlet: skip
            return
        expect = float(self._flow_velocity(seg, p0) @ dr) * self.tr
        if len(self.impulses) > cycle:       # the command's own axial push (nominal mobility)
            expect += self.mobility * float(self.impulses[cycle] @ dr)
        if expect > 1e-12:
            self._phase_data.append(((cycle + 0.5) * self.tr, (s1 - s0) / expect))

    def heat_caps(self) -> np.ndarray:
        """Per control block and axis, the largest |u| the coil-heating budget allows at
        every stage of the block when every earlier stage plays its cap (the worst case:
        the limiter under full command, :func:`mrinav.nav.scanner.heat_caps`), from the
        current heating average. [nb, dim]"""
        s, m = self.settings, self.model
        sp = self.scanner_params
        umax = m.scanner.u_max
        safety = self._heat_safety()
        if heat_never_binds(self.rms, sp, s.horizon, umax, safety):
            return np.full((self.nu_blocks, self.dim), umax)      # never binds within the horizon
        caps = heat_caps(self.rms, sp, s.horizon, umax, safety) / sp.max_gradient
        out = np.empty((self.nu_blocks, self.dim))
        for b in range(self.nu_blocks):
            out[b] = caps[self.u_index == b].min(axis=0)
        return out

    def _heat_safety(self) -> float:
        """Margin [T²/m²] taken off the heat budget: the observation's float32 heat readings,
        whose rounding the budget ``e + (G_rms² − e)/k`` amplifies by ``1/k``."""
        sp = self.scanner_params
        return 4.0 * 2.0**-24 * self.grms2 / heat_weight(sp.repetition_time, sp.thermal_time_constant)

    def act(self, obs) -> np.ndarray:
        """The action [dim] in [−1, 1] for the current cycle (float64)."""
        s, m, f = self.settings, self.model, self.fields
        d = self.dim
        o = np.asarray(obs, dtype=float)
        if "heat_budget" in f:           # the scanner's gradient monitor (carried-over heat)
            hb = o[f["heat_budget"]]
            e_obs = heat_of_load(1.0 - hb, self.scanner_params.rms_gradient)
            same = np.abs(self.rms - e_obs) <= 1e-6 * self.grms2        # own record, float32 reading
            self.rms = np.where(same, self.rms, np.where(hb <= 0.0, np.maximum(self.rms, self.grms2), e_obs))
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
        sp = self.scanner_params
        k_w = heat_weight(sp.repetition_time, sp.thermal_time_constant)
        budget = heat_budget(self.rms, sp.rms_gradient, k_w) - self._heat_safety()
        cap = np.minimum(m.scanner.u_max, heat_cap(budget, sp.duty_cycle) / sp.max_gradient * (1.0 - 1e-9))
        a = np.minimum(np.maximum(np.where(np.isfinite(a), a, 0.0), -cap), cap)
        # record what the scanner will play (its limiter, known in advance)
        peak, ramp, e_new = gradient_pulses_ref(a[None], self.scanner_params, self.rms[None])
        self.rms = e_new[0]
        self.sent.append(peak[0] / m.scanner.gmax)
        self.impulses.append(pulse_integral_ref(peak[0], ramp[0], self.tp, self.tp))
        self.k += 1
        if self.plan_u is not None:
            self.plan_age += 1
        return a

    def _accept(self, info, w, par) -> bool:
        """A usable solution: finite, and converged, or stopped at the iteration limit with
        the constraints met (a real-time iterate: the plan improves over the cycles)."""
        if not np.all(np.isfinite(w)):
            return False
        if bool(info.get("success", False)):
            return True
        if "max" in str(info.get("return_status", "")).lower():
            gv = np.asarray(self.constraints(w, par)).ravel()
            viol = np.maximum(self.lbg - gv, 0.0) + np.maximum(gv - self.ubg, 0.0)
            return bool(np.all(np.nan_to_num(viol, nan=1.0) <= 1e-6))
        return False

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

from dataclasses import fields as _dc_fields, replace as _dc_replace  # noqa: E402

from mrinav.config import ConfigError  # noqa: E402

from .base import Controller, register_controller, route_child  # noqa: E402


class NMPCController(Controller):
    """:class:`NMPC` behind the controller interface (``make_controller("nmpc", ...)``).

    Settings are the fields of :class:`NMPCSettings` (keyword arguments); ``oracle`` is
    set by the registered name (``oracle`` reads the privileged true position)."""

    name = "nmpc"
    privileged = False
    defaults: dict = {}

    def __init__(self, scenario, **settings):
        known = {f.name for f in _dc_fields(NMPCSettings)} - {"oracle"}
        bad = sorted(set(settings) - known)
        if bad:
            raise ConfigError(f"unknown NMPC setting {bad[0]!r} (known: {', '.join(sorted(known))})")
        if "model_substeps" in settings:
            settings["model_substeps"] = tuple(settings["model_substeps"])
        merged = {**self.defaults, **settings}
        self._nmpc_settings = _dc_replace(NMPCSettings(), oracle=self.privileged, **merged)
        self._scenario = scenario
        super().__init__(scenario)

    def build(self) -> None:
        self.core = NMPC(self._scenario, self._nmpc_settings)

    def on_reset(self, seed) -> None:
        self.core.reset(seed)
        self.stats = {"solver_failures": 0, "fallbacks": 0}

    def command(self, observation):
        a = self.core.act(observation)
        st = self.core.stats
        self.stats["solver_failures"] = int(st["failures"] + st["over_budget"])
        self.stats["fallbacks"] = int(st["fallbacks"])
        return a

    def describe(self) -> dict:
        from dataclasses import asdict
        return {"name": self.name, "privileged": self.privileged, "settings": asdict(self._nmpc_settings),
                "design": {}}


class OracleNMPC(NMPCController):
    """The same NMPC fed the true state (the privileged observation): an upper reference."""

    name = "oracle"
    privileged = True


class IpoptNMPC(NMPCController):
    """The same NMPC with the same OCP solved by ipopt (the solver ratio in one run)."""

    name = "nmpc_ipopt"
    defaults = {"solver": "ipopt"}


register_controller("nmpc", NMPCController, replace=True)
register_controller("oracle", OracleNMPC, replace=True)
register_controller("nmpc_ipopt", IpoptNMPC, replace=True)
