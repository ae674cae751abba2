"""The NMPC's settings: a validated record (:class:`NMPCSettings`), like every controller's.

Every field is checked when the record is built (a one-line :class:`mrinav.config.ConfigError`
through :func:`mrinav.config.load`, naming the field and the allowed values); the fields
that bound one another (``n_free ≤ horizon``) are checked together.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, field_validator

from mrinav.config import Record


class NMPCSettings(Record):
    """Settings of :class:`NMPC` (units in brackets)."""

    horizon: int = Field(20, ge=1, le=500)
    """Prediction horizon N [MRI cycles] (20 × 30 ms: on the hard rung the root's end and
    its child's end from most positions; 24 gave the same successes, 15 % slower)."""
    n_free: int = Field(2, ge=1)
    """Leading cycles with their own control [cycles]; the rest is move-blocked."""
    block: int = Field(4, ge=1)
    """Cycles per control block in the tail [cycles]."""
    n_slots: int = Field(3, ge=2, le=8)
    """Route segments the model follows (the estimate's and the next ``n_slots − 1``)."""
    model_substeps: tuple[Annotated[int, Field(ge=1, le=1024)], Annotated[int, Field(ge=1, le=1024)]] = (1, 1)
    """(tracking, propulsion) sub-steps per cycle of the prediction model [-]."""
    model_inertial: bool | None = None
    """Inertial (True) or overdamped (False) prediction; None: the scenario's plan."""
    pulsatile: Literal["estimate", "mean", "clock"] = "estimate"
    """Flow of the model: ``"estimate"`` (the pulsatile factor ``1 + A sin(2π f t + φ)``
    with the amplitude A and heart rate f of the nominal flow and the cardiac phase φ
    estimated from the body's observed axial progress, :meth:`NMPC.phase`; the mean flow
    until ``phase_samples`` cycles are observed), ``"mean"`` (the mean flow throughout) or
    ``"clock"`` (φ = 0 at the controller's reset: right only where the environment's
    clock starts at the phase origin)."""
    phase_samples: int = Field(2, ge=1)
    """Observed cycles before the phase estimate is used [-]."""
    solver: Literal["rti", "sqp", "ipopt"] = "rti"
    """``"rti"`` (real-time iterations: Gauss-Newton SQP steps with the qrqp QP solver, run
    through casadi's low-overhead function buffers), ``"sqp"`` (casadi's sqpmethod with
    qrqp and the same Gauss-Newton Hessian, to convergence) or ``"ipopt"`` (the same NLP)."""
    max_iter: int = Field(200, ge=1)
    """Iteration limit of ``sqp`` and ``ipopt`` [-] (high: the solver-ratio measurement
    should not cut them)."""
    ipopt_mu_init: float = Field(1e-3, gt=0.0)
    """ipopt's initial barrier parameter (a warm start) [-]."""
    ipopt_mu_strategy: Literal["monotone", "adaptive"] = "adaptive"
    """ipopt's barrier update (``monotone`` or ``adaptive``)."""
    rti_iter: int = Field(1, ge=1)
    """Gauss-Newton steps per call of ``rti`` [-] (warm-started from the shifted plan)."""
    rti_first_iter: int = Field(4, ge=1)
    """Steps of ``rti`` when there is no plan to shift (first solve, new route) [-]."""
    rti_tol: float = Field(1e-4, ge=0.0)
    """``rti`` stops early when a step changes no command by more than this [-]."""
    levenberg: float = Field(1e-6, ge=0.0)
    """Levenberg-Marquardt term added to the Gauss-Newton Hessian of ``rti`` [-]."""
    qp_solver: Literal["daqp", "qpoases", "qrqp"] = "qpoases"
    """QP solver of ``rti``: ``"qpoases"`` (dense active set), ``"daqp"`` or ``"qrqp"``
    (casadi's conic plugins; measured on the hard rung's QPs through function buffers:
    qpOASES 13 µs median, daqp 11 µs but violating linearised constraints by up to 1e-5 on
    badly scaled QPs, qrqp up to 0.5 s and failing at its iteration limit)."""
    time_budget: float | None = Field(None, ge=0.0)
    """Time budget of one solve [s]; None: the repetition time TR (a decision per
    cycle). A slower solve is counted as over budget and its command replaced by the
    fallback (its solution is kept as the plan for the following cycles). The solver is
    not stopped at the budget."""
    budget_clock: Literal["cpu", "wall"] = "cpu"
    """The clock the budget is checked on: ``"cpu"`` — the solving thread's CPU time
    (``time.thread_time``), i.e. a controller with a core of its own, so that a benchmark's
    results do not depend on other load on the machine (the same seeds give the same
    episodes on a busy shared machine); ``"wall"`` — elapsed time (``time.perf_counter``),
    which on a shared machine also counts the time the process waits for a core."""
    side_margin: float = Field(0.15, ge=0.0, le=1.0)
    """Target distance beyond the divider [fraction of the segment radius R]."""
    side_sigma: float = Field(1.5, ge=0.0)
    """Extra target distance per lateral standard deviation of the estimate [-]."""
    side_cap: float = Field(0.45, ge=0.0, le=1.0)
    """Largest target distance beyond the divider [fraction of R]."""
    side_margin_v1: float = Field(0.3, ge=0.0, le=1.0)
    """``side_margin`` on a scenario whose bodies move with the v1 motion (``physics = "v1"``,
    :mod:`mrinav.nav.dynamics_v1`): there the branch follows the divider side throughout the
    junction zone past the end plane, so a body just past the divider at the plane is lost
    when the next push (for an alternating turn) carries it back across inside the zone
    [fraction of R]. Chosen on development seeds 5000–5099 of the hard rung (docs/physics.md)."""
    side_cap_v1: float = Field(0.6, ge=0.0, le=1.0)
    """``side_cap`` on a v1 scenario [fraction of R] (raised with ``side_margin_v1``)."""
    model_junction: Literal["v0", "v1"] = "v0"
    """The prediction model's junction (:func:`mrinav.controllers.model.build_route_model`
    ``junction``): ``"v0"`` (each segment a straight tube up to its end plane, the side at
    the plane deciding) or ``"v1"`` (the v1 kernel's blended field, the side where the body
    leaves the junction zone deciding). ``"v0"`` on every scenario by default: on the hard
    rung with v1 motion the v1 junction predicts better (4 cycles ahead near junctions,
    16 + 16 sub-steps: 0.07 against 0.80 root radii median) but the controller wins less
    (docs/physics.md, "The ladder's requirements on v1"; with the plane stream functions,
    development seeds of the hard rung v1: 0.54 against 0.80)."""
    w_cross: float = Field(10.0, ge=0.0)
    """Weight of the crossing-side shortfall [-]."""
    w_terminal: float = Field(1.0, ge=0.0)
    """Weight of the terminal side shortfall of a divider the horizon does not reach [-]."""
    w_stage: float = Field(1.0, ge=0.0)
    """Weight of the side shortfall at every stage, for the divider of the segment the body
    is predicted in (reach the target side early: the junction's timing is uncertain) [-]."""
    w_effort: float = Field(1e-3, ge=0.0)
    """Weight of Σ u² per cycle and axis while that axis' coil is cool [-]."""
    w_effort_hot: float = Field(0.2, ge=0.0)
    """Weight of Σ u² of an axis whose heating average is at the RMS limit [-] (a shadow
    price of coil heat: at the limit the scanner allows the sustained mean square only, so
    a gradient spent now is missing in the next boluses); in between, linear in the
    heating average from ``hot_from`` × G_rms² on."""
    w_stage_hot: float = Field(0.0, ge=0.0)
    """``w_stage`` when the lateral axes are hot (front-loaded pushes cost more heat than
    a uniform one) [-]."""
    hot_from: float = Field(0.9, ge=0.0, le=1.0)
    """Heating average [fraction of G_rms²] from which the hot weights phase in [-]."""
    blind_hot_from: float = Field(0.9, ge=0.0, le=1.0)
    """Heating average from which the blind-phase margin (no image yet) phases out [-]."""
    lumen_margin: float = Field(0.03, ge=0.0, lt=1.0)
    """Lumen constraint margin δ [fraction of R]."""
    w_slack: float = Field(1e3, gt=0.0)
    """L1 weight of the lumen-constraint slack [per R²]."""
    lumen_stages: Literal["all", "blocks"] = "all"
    """Where the lumen constraint is imposed: ``"all"`` stages or the ``"blocks"``' last
    stages (within a block the command is constant and the lateral motion monotone)."""
    latency_model: bool = True
    """Predict through the imaging latency with the route model: the observation's
    estimate is the tracker's filtered position of ``L + 1`` cycles ago predicted forward on
    a straight line (constant velocity) through the known commands; the NMPC recovers that
    filtered position (exactly: the tracker's model is known) and predicts the ``L + 1``
    cycles with its own model and the commands it sent (the junction turns and the lateral
    motion are what the straight line gets wrong). False: start from the estimate."""
    blind_sigma: float = Field(1.0, ge=0.0)
    """Until the first image arrives (the first ``L + 1`` cycles) the start is the filter's
    prior (on the axis); its spread enters the side margin times this factor (1: push for
    the worst start; 0: plan for the prior mean) [-]."""
    max_dropouts: int = Field(2, ge=0)
    """Consecutive lost images the latency prediction bridges (it then starts from the
    last filtered position that had a measurement) [-]."""
    oracle: bool = False
    """Use the privileged true-position fields of the observation (env ``privileged=True``)."""
    speed_eps: float = Field(1e-9, ge=0.0)
    """Regularisation of relative speeds in the model [m/s]."""


    @field_validator("n_free")
    @classmethod
    def _n_free_within_horizon(cls, v, info):
        h = info.data.get("horizon")
        if h is not None and v > h:
            raise ValueError(f"allowed range [1, horizon = {h}]")
        return v


class EKFSettings(NMPCSettings):
    """Settings of :class:`mrinav.controllers.nmpc_ekf.NMPCEKF`: the NMPC's and its filter's
    (units in brackets)."""

    side_margin: float = Field(0.5, ge=0.0, le=1.0)
    """Target distance beyond the divider [fraction of the segment radius R] (the NMPC's
    0.15 raised: chosen on the estimation rung's development seeds 20000–20099, where
    0.15 / 0.3 / 0.45 / 0.5 / 0.6 (with ``side_cap`` 0.45 / 0.45 / 0.7 / 0.7 / 0.8) won
    0.66 / 0.80 / 0.86 / 0.87 / 0.87: the estimate's error after 3 cycles of latency, lost
    images and an unknown mobility is a large part of R)."""
    side_cap: float = Field(0.7, ge=0.0, le=1.0)
    """Largest target distance beyond the divider [fraction of R] (the NMPC's 0.45 raised with
    ``side_margin``)."""
    side_margin_v1: float = Field(0.5, ge=0.0, le=1.0)
    """``side_margin`` on a v1 scenario (the estimation rung is one): the same 0.5 [fraction of R]."""
    side_cap_v1: float = Field(0.7, ge=0.0, le=1.0)
    """``side_cap`` on a v1 scenario: the same 0.7 [fraction of R]."""
    ecg_phase: bool = True
    """Read the flow's cardiac phase from the observation's ``cardiac_phase`` field (ECG
    gating) where it has one; False (or without the field): the NMPC's estimate."""
    ekf_position_std: float | None = Field(None, gt=0.0, le=1e-2)
    """Standard deviation of the filter's position measurement (the tracker's recovered
    filtered position) per axis [m]; None: the imaging noise of the tracking specification."""
    ekf_process_std: float = Field(20e-6, ge=0.0, le=1e-2)
    """Process noise of the filter's position per cycle and axis [m] (the flow model's
    error over one cycle)."""
    ekf_axial_fraction: float = Field(0.3, ge=0.0, le=10.0)
    """Process noise along the vessel axis per cycle, a fraction of the cycle's modelled flow
    displacement [-] (the flow's speed profile and pulsation are known only nominally)."""
    ekf_junction_std: float = Field(0.1, ge=0.0, le=10.0)
    """Extra position noise of a cycle that crosses a junction [fraction of the segment's R]."""
    ekf_wall_fraction: float = Field(0.8, gt=0.0, le=1.0)
    """A cycle predicted to end beyond this fraction of the free lumen radius tells nothing
    of the mobility (the wall stops the lateral motion) [-]."""
    ekf_theta_process_std: float = Field(0.0, ge=0.0, le=1.0)
    """Process noise of the mobility factor per cycle [-] (0: a constant body)."""


__all__ = ["NMPCSettings", "EKFSettings"]
