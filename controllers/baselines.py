"""Baseline controllers of ``mrinav/Navigate-v0``: zero, constant, push, pid, lqr, lookahead, push_oracle.

All act on the observation only (the Kalman estimate), except ``push_oracle``, which is fed
the privileged observation and serves as a reference row. Every command passes through the
scanner's saturation and slew limits (:class:`mrinav.controllers.base.CommandLimits`).

The lateral plant the feedback designs use (per axis, one step = one MRI cycle ``TR``):

    y_{k+1} = y_k + b a_k + T v_k,     b = μ ∫G dt = μ G_max (T_p − t_r)   [m per unit command]

``y`` the lateral position [m], ``a`` the command [-], ``μ`` the nominal mobility [m/s per
T/m] (the tracker's), ``T_p`` the propulsion phase, ``t_r`` the ramp, ``v`` the lateral drift
(sedimentation; the Poiseuille flow itself is axial). This is the position row of the
tracker's model :func:`mrinav.nav.tracking.kf_model`. The designs work in the normalised
output ``y/b`` (cycles of full-command travel), so their gains are dimensionless and the
same for every scenario with the same latency.

The reference of ``pid`` and ``lqr`` on a segment with a divider ahead (unit normal ``n``
toward the route's child, offset ``c``): the point ``r* n`` with
``r* = c + f (R − a_h − c)`` — a fraction ``f`` (setting ``reference_fraction``) of the way
from the divider to the farthest reachable lateral position on the target side; zero lateral
offset across ``n``. Without a divider ahead (target leaf, off route) they command zero, as
``push`` does.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from pydantic import Field

from mrinav.config import Record

from .base import Controller, read_observation, register_controller, route_child, scale_into_box


# ---------------------------------------------------------------------------------------
# zero, constant, push
# ---------------------------------------------------------------------------------------


class ZeroController(Controller):
    """No gradient: the flow alone decides the branch (chance level)."""

    name = "zero"

    def command(self, observation):
        return np.zeros(self.knowledge.dim)


class ConstantSettings(Record):
    """Settings of :class:`ConstantController`."""

    magnitude: float = Field(1.0, ge=0.0, le=1.0)
    """Command on the largest axis [-] (fraction of ``G_max``; 1 = full)."""


class ConstantController(Controller):
    """One command for the whole episode, decided from the vessel map at build time.

    The command is the sum of the route's divider normals turned toward the route's child
    (one per bifurcation), scaled so that its largest axis is ``magnitude``: full push
    toward the target side of every junction at once, without feedback. With a random
    target (drawn at reset, unknown in advance) it latches the divider normal of the first
    observation that has one and keeps it (open loop after that).
    """

    name = "constant"
    Settings = ConstantSettings

    def build(self):
        n = self.knowledge.target_side_normals()
        self._fixed = self._scaled(n.sum(axis=0)) if len(n) else None
        self._latched = None

    def _scaled(self, v):
        v = np.asarray(v, dtype=float)
        m = float(np.max(np.abs(v))) if v.size else 0.0
        return np.zeros_like(v) if m < 1e-12 else v * (self.settings.magnitude / m)

    def on_reset(self, seed):
        self._latched = None

    def command(self, observation):
        if self._fixed is not None:
            return self._fixed
        if self._latched is None:
            views = read_observation(observation, self.knowledge)
            n = np.mean([v.divider_normal for v in views], axis=0)
            if np.any(n != 0.0):
                self._latched = self._scaled(n)
        return self._latched if self._latched is not None else np.zeros(self.knowledge.dim)


class PushController(Controller):
    """Full gradient toward the target side of the next flow divider of the estimate's
    segment (today's :func:`mrinav.envs.policies.push_policy`, averaged over the bodies;
    largest axis at the limit; zero once no divider is ahead)."""

    name = "push"

    def command(self, observation):
        from mrinav.envs.policies import push_policy
        k = self.knowledge
        return push_policy(observation, k.dim, k.n_bodies, k.privileged).astype(np.float64) * k.limits.amplitude


class PushOracleController(Controller):
    """``push`` with the true segment: a privileged reference row, not a controller.

    It is fed the privileged observation (the true axial and lateral position in the true
    segment, and whether that segment is on the route). It finds the true segment from the
    vessel map — the segment whose reconstruction of the true point lies nearest to the
    estimate — and pushes at full command toward the target side of *its* next divider.
    This removes push's failures from estimates that run ahead into a child (or lag behind)
    near a junction; it cannot remove the physics (a body that cannot cross in time).

    With a target drawn at reset (the route unknown at build time) it learns the route as
    the episode shows it: each observation's route-oriented divider normal names the
    route's child of the estimate's segment (:func:`route_child`), and a lookahead field,
    where the scenario has one, the child after it.
    """

    name = "push_oracle"
    privileged = True

    def build(self):
        a = self.knowledge.arrays
        self._starts, self._dirs = a.starts, a.dirs
        self._lens, self._radii = a.lens, a.radii
        self.on_reset(None)

    def on_reset(self, seed):
        route = self.knowledge.route
        self._on_route = np.zeros(len(self._lens), dtype=bool)
        self._next = {}
        if route is not None:
            self._on_route[list(route)] = True
            self._next = {s: n for s, n in zip(route[:-1], route[1:])}

    def _learn_route(self, v, observation) -> None:
        """Route memory from the estimate's segment (random target only)."""
        if self.knowledge.route is not None or not v.on_route:
            return
        a, f = self.knowledge.arrays, self.knowledge.fields
        e = self._estimate_segment(v)
        c = route_child(a.children, a.dirs, e, v.divider_normal)
        if c is None:
            return
        self._next[e] = c
        self._on_route[[e, c]] = True
        if "next2_divider_normal" in f:
            c2 = route_child(a.children, a.dirs, c, np.asarray(observation, dtype=float)[f["next2_divider_normal"][0]])
            if c2 is not None:
                self._next[c] = c2
                self._on_route[c2] = True

    def _estimate_segment(self, v) -> int:
        r0, l0, _ = self.knowledge.scales
        cost = (np.abs(self._dirs - v.direction).sum(axis=1) + np.abs(self._radii - v.radius) / r0
                + np.abs(self._lens - v.length) / l0)
        return int(np.argmin(cost))

    def true_segment(self, v) -> int:
        """Index of the segment the body truly is in (from the privileged fields)."""
        e = self._estimate_segment(v)
        p_est = self._starts[e] + v.axial * self._lens[e] * self._dirs[e] + v.lateral
        s = v.true_axial * self._lens
        lat = v.true_lateral_fraction
        cand = self._starts + s[:, None] * self._dirs + lat[None, :] * self._radii[:, None]
        d = np.linalg.norm(cand - p_est[None, :], axis=1)
        # the true lateral offset is normal to the true segment's axis, and the route flag must match
        ok = np.abs(self._dirs @ lat) < 1e-4 + 1e-3 * float(np.linalg.norm(lat))
        if self.knowledge.route is not None or bool(v.true_on_route):
            ok &= self._on_route == bool(v.true_on_route)
        else:                       # learned route: off-route segments are not all known
            ok &= ~self._on_route
        if np.any(ok):
            d = np.where(ok, d, np.inf)
        return int(np.argmin(d))

    def command(self, observation):
        k = self.knowledge
        views = read_observation(observation, k)
        normals = []
        for v in views:
            self._learn_route(v, observation)
            seg = self.true_segment(v)
            nxt = self._next.get(seg)
            n = k.arrays.div_n[seg]
            if nxt is None or not np.any(n != 0.0):
                normals.append(np.zeros(k.dim))
                continue
            sgn = 1.0 if float(self._dirs[nxt] @ n) > 0.0 else -1.0
            normals.append(sgn * n)
        n = np.mean(normals, axis=0)
        m = float(np.max(np.abs(n)))
        return np.zeros(k.dim) if m < 1e-6 else n / m * k.limits.amplitude


# ---------------------------------------------------------------------------------------
# Lateral reference shared by pid and lqr
# ---------------------------------------------------------------------------------------


def lateral_reference(v, body_radius: float, fraction: float) -> np.ndarray | None:
    """The lateral reference point [m] of a body view (see the module docstring), or None."""
    if not v.has_divider or not v.on_route:
        return None
    free = max(v.radius - body_radius, 0.0)
    c = v.divider_offset
    r = c + fraction * (free - c) if free > c else c
    return r * v.divider_normal


class _LateralFeedback(Controller):
    """Shared pieces of pid and lqr: reference, error, per-segment state reset."""

    def build(self):
        k = self.knowledge
        self.b = k.displacement_per_command()         # [m per unit command per cycle]
        self.a_h = k.body.hydrodynamic_radius
        self.design_numbers = self.design_gains()
        self.on_reset(None)

    def design_gains(self) -> dict:
        raise NotImplementedError

    def on_reset(self, seed):
        self._key = None
        self.restart_segment()

    def restart_segment(self) -> None:
        """Reset the dynamic state that restarts with every new segment (none here)."""

    def _segment_error(self, observation):
        """(normalised error [dim], drift [m/s] [dim]) as :meth:`_error`, or None; restarts
        the dynamic state (:meth:`restart_segment`) when the segment changes."""
        out = self._error(observation)
        if out is None:
            self._key = None
            return None
        e, drift, key = out
        if key != self._key:               # new segment: restart the dynamic state
            self._key = key
            self.restart_segment()
        return e, drift

    def _error(self, observation):
        """(normalised error ref − y [dim] in units of b, drift [m/s] [dim], segment key) or None."""
        views = read_observation(observation, self.knowledge)
        errs, drift = [], []
        key = None
        for v in views:
            r = lateral_reference(v, self.a_h, self.settings.reference_fraction)
            if r is None:
                continue
            errs.append(r - v.lateral)
            drift.append(v.velocity - (v.velocity @ v.direction) * v.direction)   # lateral part
            key = (round(float(v.radius), 9), tuple(np.round(v.divider_normal, 4)))
        if not errs:
            return None
        return np.mean(errs, axis=0) / self.b, np.mean(drift, axis=0), key


# ---------------------------------------------------------------------------------------
# PID
# ---------------------------------------------------------------------------------------


def _pid_loop(kp, ti, td, alpha, latency, z):
    """Loop transfer ``C(z) P(z)`` on the unit circle points ``z`` (normalised plant
    ``P = z^{-L}/(z − 1)``; PID with integral ``z/(z−1)/T_i``, filtered derivative
    ``T_d (1−α)(z−1)/(z−α)``; times in cycles)."""
    c = kp * (1.0 + ((z / (z - 1.0)) / ti if ti > 0 else 0.0) + td * (1.0 - alpha) * (z - 1.0) / (z - alpha))
    return c * z ** (-latency) / (z - 1.0)


def _margins(lw, w):
    mag, ang = np.abs(lw), np.angle(lw)
    cross = np.flatnonzero(np.diff(np.sign(mag - 1.0)) != 0)
    if len(cross) != 1:
        return None
    i = cross[0]
    pm = (math.degrees(ang[i]) + 180.0 + 180.0) % 360.0 - 180.0
    gm = math.inf
    for j in np.flatnonzero(np.diff(np.sign(np.sin(ang))) != 0):
        if math.cos(ang[j]) < 0.0:
            if mag[j] > 1.0:
                return None       # conditionally stable (a gain decrease would destabilise): rejected
            gm = min(gm, 1.0 / mag[j])
    if w[-1] >= math.pi * (1 - 1e-12) and lw[-1].real < 0.0:   # the Nyquist point z = −1 (real L)
        if mag[-1] > 1.0:
            return None
        gm = min(gm, 1.0 / mag[-1])
    return float(w[i]), pm, (20.0 * math.log10(gm) if math.isfinite(gm) else math.inf)


@functools.lru_cache(maxsize=16)
def design_pid(latency: int, phase_margin_deg: float = 45.0, gain_margin_db: float = 6.0) -> dict:
    """The PID gains of the fastest loop (largest crossover frequency) on the normalised
    plant ``z^{-L}/(z−1)`` with at least the given phase and gain margins, one gain
    crossover and no phase crossover above unit gain (not conditionally stable), over a
    grid of ``K_p`` (40 values, 0.01–1), ``T_i`` (none, 5–80 cycles), ``T_d`` (none,
    0.5–4 cycles) and derivative filter pole α (0, 0.5). The fastest candidate is then
    checked with python-control: closed-loop poles inside the unit circle at the nominal
    gain and with the gain multiplied and divided by the gain margin.

    Returns gains (dimensionless; times in cycles) and the margins found on the grid.
    Deterministic: no simulation, no seeds.
    """
    import control

    w = np.append(np.logspace(-4, math.log10(math.pi * 0.999), 1500), math.pi)
    z = np.exp(1j * w)
    found = []
    for kp in np.logspace(-2, 0, 40):
        for ti in (0.0, 5.0, 10.0, 20.0, 40.0, 80.0):
            for td in (0.0, 0.5, 1.0, 2.0, 4.0):
                for alpha in ((0.0,) if td == 0.0 else (0.0, 0.5)):
                    m = _margins(_pid_loop(kp, ti, td, alpha, latency, z), w)
                    if m is None or m[1] < phase_margin_deg or m[2] < gain_margin_db:
                        continue
                    found.append({"kp": float(kp), "ti_cycles": ti, "td_cycles": td, "alpha": alpha,
                                  "crossover_rad_per_cycle": m[0], "phase_margin_deg": m[1],
                                  "gain_margin_db": m[2]})
    found.sort(key=lambda g: -g["crossover_rad_per_cycle"])
    gmax = 10.0 ** (gain_margin_db / 20.0) * 0.99
    for g in found:
        # python-control check of the candidate: the closed loop is stable at the nominal gain
        # and with the gain scaled by the margin either way
        _, _, loop = pid_transfer_functions(g, latency)
        if all(np.all(np.abs(control.poles(control.feedback(f * loop, 1))) < 1.0) for f in (1.0 / gmax, 1.0, gmax)):
            with np.errstate(divide="ignore", invalid="ignore"):    # the integrator's pole at z = 1
                _, pm, _, _ = control.margin(loop)
            g["phase_margin_deg_control"] = float(pm)
            return g
    raise ValueError(f"no PID on the grid meets PM ≥ {phase_margin_deg}°, GM ≥ {gain_margin_db} dB "
                     f"at latency {latency}")


def pid_transfer_functions(gains: dict, latency: int):
    """python-control discrete systems (dt = 1 cycle) of the normalised plant, the PID and
    the loop: ``(P, C, L)``."""
    import control

    def tf(num, den):
        return control.tf(num, den, 1)

    plant = tf([1.0], np.polymul([1.0, -1.0], [1.0] + [0.0] * latency))      # 1/((z − 1) z^L)
    c = tf([gains["kp"]], [1.0])
    if gains["ti_cycles"] > 0:
        c = c + tf([gains["kp"] / gains["ti_cycles"], 0.0], [1.0, -1.0])       # K_p z/((z − 1) T_i)
    if gains["td_cycles"] > 0:
        a = gains["alpha"]
        c = c + tf([gains["kp"] * gains["td_cycles"] * (1 - a), -gains["kp"] * gains["td_cycles"] * (1 - a)],
                   [1.0, -a])
    return plant, c, control.minreal(c * plant, verbose=False)


class PidSettings(Record):
    """Settings of :class:`PidController`. Gains default to :func:`design_pid` for the
    scenario's imaging latency; any of ``kp``, ``ti_cycles``, ``td_cycles`` set here replaces
    the designed value."""

    phase_margin_deg: float = Field(45.0, ge=10.0, le=89.0)
    """Smallest phase margin of the design [deg]."""
    gain_margin_db: float = Field(6.0, ge=1.0, le=40.0)
    """Smallest gain margin of the design [dB]."""
    kp: float | None = Field(None, gt=0.0, le=100.0)
    """Proportional gain [command per b of error] (b: full-command travel of one cycle)."""
    ti_cycles: float | None = Field(None, ge=0.0, le=1e4)
    """Integral time [cycles]; 0 = no integral action."""
    td_cycles: float | None = Field(None, ge=0.0, le=100.0)
    """Derivative time [cycles] (derivative of the measurement, filtered)."""
    reference_fraction: float = Field(0.5, ge=0.0, le=1.0)
    """Where on the target side to hold the body: fraction of the way from the divider to the
    farthest reachable lateral position [-]."""
    max_change: float | None = Field(None, gt=0.0, le=2.0)
    """Optional per-cycle rate limit of the command [-] (see :class:`CommandLimits`)."""


class PidController(_LateralFeedback):
    """PID on the tracked lateral error toward the target side (per axis, isotropic).

    ``u = K_p (e + Σe/T_i − T_d D)`` in units of the normalised plant, where ``e`` is
    (reference − estimated lateral position)/b and ``D`` the filtered difference of the
    estimated position (derivative on the measurement: no kick when the reference jumps at
    a junction). Integral and derivative state restart when the segment changes.
    Anti-windup: the integral only accumulates while the command is not saturated (or
    when the error drives it back out of saturation). The vector command is scaled into
    the box with its direction kept.
    """

    name = "pid"
    Settings = PidSettings

    def design_gains(self) -> dict:
        s = self.settings
        g = dict(design_pid(self.knowledge.latency, s.phase_margin_deg, s.gain_margin_db))
        for k in ("kp", "ti_cycles", "td_cycles"):
            if getattr(s, k) is not None:
                g[k] = float(getattr(s, k))
        g["b_m_per_cycle"] = self.b
        return g

    def design(self) -> dict:
        return dict(self.design_numbers)

    def restart_segment(self):
        d = self.knowledge.dim
        self._int = np.zeros(d)
        self._prev_y = None
        self._deriv = np.zeros(d)

    def command(self, observation):
        out = self._segment_error(observation)
        if out is None:
            return np.zeros(self.knowledge.dim)
        e, _ = out
        g = self.design_numbers
        y = -e                              # position relative to the reference, units of b
        if self._prev_y is not None and g["td_cycles"] > 0:
            self._deriv = g["alpha"] * self._deriv + (1 - g["alpha"]) * (y - self._prev_y)
        self._prev_y = y
        integ = self._int + e if g["ti_cycles"] > 0 else self._int
        u = g["kp"] * (e + (integ / g["ti_cycles"] if g["ti_cycles"] > 0 else 0.0) - g["td_cycles"] * self._deriv)
        amp = self.limits.amplitude
        sat = scale_into_box(u, amp)
        # conditional integration: keep the new integral unless saturated and e pushes further out
        if not (np.max(np.abs(u)) > amp and np.any(np.sign(e) == np.sign(u))):
            self._int = integ
        return sat


# ---------------------------------------------------------------------------------------
# LQR
# ---------------------------------------------------------------------------------------


class LqrSettings(Record):
    """Settings of :class:`LqrController` (Bryson's rule weights)."""

    error_scale: float = Field(0.25, gt=0.0, le=10.0)
    """Acceptable lateral error, fraction of the root radius R0 [-] (Q = 1/(error_scale R0)²
    on the position error)."""
    integral_weight: float = Field(0.01, ge=0.0, le=100.0)
    """Weight of the integrated error relative to the position error [-] (0: no integral)."""
    command_scale: float = Field(1.0, gt=0.0, le=10.0)
    """Acceptable command [-] (R = 1/command_scale²)."""
    drift_feedforward: bool = True
    """Cancel the estimated lateral drift (e.g. sedimentation) by feedforward ``−T v / b``."""
    reference_fraction: float = Field(0.5, ge=0.0, le=1.0)
    """As for :class:`PidSettings`."""
    max_change: float | None = Field(None, gt=0.0, le=2.0)
    """Optional per-cycle rate limit of the command [-]."""


def lqr_model(knowledge) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis normalised position model with integral state, from the tracker's model.

    The tracker's per-axis model (``kf_model``) is ``[[1, T], [0, 1]]``, ``[μ, 0]``: its
    drift-velocity state is not affected by the command (uncontrollable; treated as a
    measured disturbance, cancelled by feedforward). Kept: the position row, normalised by
    ``b`` (input: the command) and augmented with the running sum of the deviation
    ``x = y − r`` — state ``[x, Σx]``: ``A = [[1, 0], [1, 1]]``, ``B = [[1], [0]]``.
    """
    F, B = knowledge.kf["F"], knowledge.kf["B"]
    b = knowledge.displacement_per_command()
    a_pos = F[0, 0]                                           # 1
    b_pos = B[0, 0] * knowledge.impulse_per_command() / b     # μ ∫G dt / b = 1
    A = np.array([[a_pos, 0.0], [1.0, 1.0]])
    Bm = np.array([[b_pos], [0.0]])
    return A, Bm


class LqrController(_LateralFeedback):
    """Discrete LQR (``control.dlqr``) on the tracker's linear model (see :func:`lqr_model`).

    Latency is handled by prediction: the observation's estimate is the tracker's lagged
    posterior predicted forward through the ``L`` commands already played (the Kalman
    filter's own prediction, a Smith predictor for a known input), so the state feedback
    acts on the predicted current state. ``design()`` reports the closed-loop poles of the
    nominal loop and of the loop if the estimate were ``L`` cycles late instead.
    """

    name = "lqr"
    Settings = LqrSettings

    def design_gains(self) -> dict:
        import control

        s, k = self.settings, self.knowledge
        A, Bm = lqr_model(k)
        xs = s.error_scale * k.scales[0] / self.b          # acceptable error in units of b
        Q = np.diag([1.0 / xs**2, s.integral_weight / xs**2])
        if s.integral_weight == 0.0:
            A, Bm, Q = A[:1, :1], Bm[:1], Q[:1, :1]
        R = np.array([[1.0 / s.command_scale**2]])
        K, _, poles = control.dlqr(A, Bm, Q, R)
        K = np.asarray(K, dtype=float).reshape(-1)
        # robustness check: the same gains if the position reached the controller L cycles late
        L = k.latency
        n = A.shape[0]
        Ad = np.zeros((n + L, n + L))
        Ad[:n, :n] = A
        if L:
            Ad[n, 0] = 1.0
            for j in range(1, L):
                Ad[n + j, n + j - 1] = 1.0
        Bd = np.zeros((n + L, 1))
        Bd[:n] = Bm
        Kd = np.zeros(n + L)
        if L:
            Kd[n + L - 1] = K[0]
        else:
            Kd[0] = K[0]
        Kd[1:n] += K[1:]
        late = np.linalg.eigvals(Ad - Bd @ Kd[None, :])
        return {"K": K.tolist(), "closed_loop_poles": [complex(p).__abs__() for p in np.atleast_1d(poles)],
                "poles_if_late_abs": sorted(float(abs(p)) for p in late), "b_m_per_cycle": self.b,
                "error_scale_in_b": xs}

    def design(self) -> dict:
        return dict(self.design_numbers)

    def restart_segment(self):
        self._sum = np.zeros(self.knowledge.dim)

    def command(self, observation):
        out = self._segment_error(observation)
        if out is None:
            return np.zeros(self.knowledge.dim)
        e, drift = out
        K = self.design_numbers["K"]
        x = -e
        u = -K[0] * x - (K[1] * self._sum if len(K) > 1 else 0.0)
        if self.settings.drift_feedforward:
            u = u - self.knowledge.cycle_time * drift / self.b
        amp = self.limits.amplitude
        sat = scale_into_box(u, amp)
        if np.max(np.abs(u)) <= amp:                 # integrate only when not saturated
            self._sum = self._sum + x
        return sat


# ---------------------------------------------------------------------------------------
# Lookahead heuristic (observation only)
# ---------------------------------------------------------------------------------------


class LookaheadSettings(Record):
    """Settings of :class:`LookaheadController` (those of :class:`mrinav.envs.ladder.LookaheadOracle`)."""

    safety: float = Field(0.8, gt=0.0, le=1.0)
    """Share of a segment's lateral reach the backward interval computation counts on [-]."""
    margin: float = Field(0.1, ge=0.0, lt=1.0)
    """Inset of the target interval [fraction of R]."""
    gain: float = Field(0.1, gt=0.0)
    """Lateral error [fraction of R] at which the command saturates [-]."""
    brake: float = Field(1.0, ge=0.0, le=1.0)
    """Command against the flow on the axis the lateral command leaves free [-]."""
    drift_weight: float = Field(1.0, ge=0.0, le=1.0)
    """Share of the tracker's lateral velocity extrapolation over the latency removed from
    the estimate [-] (1: all of it; the lateral flow is zero, so that velocity is noise)."""


class LookaheadController(Controller):
    """A lookahead heuristic without a model or an optimiser, on the observation only.

    The rule of the privileged :class:`mrinav.envs.ladder.LookaheadOracle` applied to the
    tracker's estimate instead of the true position: per route segment, the interval of
    lateral positions (along the route-oriented divider normal) from which the route's child
    and the junction after it are both reachable, computed once from the vessel map, the
    nominal flow and body and the scanner (static prior knowledge; backwards from every
    leaf). Each cycle it locates the estimate's segment (descriptor match), learns the route
    from the observation's divider fields (:func:`route_child`: the next divider's normal
    and, where the rung has it, the one after), picks the interval table of a leaf that
    agrees with the route seen so far, and drives the estimate toward its segment's
    interval (proportional within ``gain``), braking against the flow on the free axis.
    The lateral position it uses is the estimate without the tracker's extrapolation of its
    lateral velocity over the latency (``drift_weight``; the flow is axial, so that velocity
    is noise). Until the first image arrives (the first ``L + 1`` cycles: the prior at the
    injection point) it pushes at full command toward the target side, as ``push`` does.
    """

    name = "lookahead"
    Settings = LookaheadSettings

    def prior_knowledge(self, scenario):
        self._scenario = scenario          # the map, nominal flow, body and scanner (static)
        return super().prior_knowledge(scenario)

    def build(self):
        from mrinav.envs.ladder import LookaheadOracle
        from mrinav.envs.navigate import core_params

        s = self.settings
        scn = self._scenario
        self._p = core_params(scn)
        self._tab = LookaheadOracle(scn, self._p, safety=s.safety, margin=s.margin, gain=s.gain, brake=s.brake)
        del self._scenario
        self.on_reset(None)

    def on_reset(self, seed):
        self._next: dict[int, int] = {}
        self._prev = None
        self._k = 0

    def _segment(self, v) -> int:
        a = self.knowledge.arrays
        r0, l0, _ = self.knowledge.scales
        cost = np.nan_to_num(np.abs(a.dirs - v.direction).sum(axis=1) + np.abs(a.radii - v.radius) / r0
                             + np.abs(a.lens - v.length) / l0, nan=np.inf)
        cand = np.flatnonzero(cost <= cost.min() + 1e-4)
        if len(cand) == 0:
            return int(np.argmin(cost))
        if len(cand) == 1 or self._prev is None:
            return int(cand[0])
        pts = a.starts[cand] + (v.axial * a.lens[cand])[:, None] * a.dirs[cand] + v.lateral[None, :]
        dist = np.nan_to_num(np.linalg.norm(pts - self._prev, axis=1), nan=np.inf)
        return int(cand[np.argmin(dist)])

    def command(self, observation):
        k, t = self.knowledge, self._tab
        a, f = k.arrays, k.fields
        self._k += 1
        v = read_observation(observation, k)[0]
        e = self._segment(v)
        self._prev = a.starts[e] + v.axial * a.lens[e] * a.dirs[e] + v.lateral
        if not v.on_route or not v.has_divider:
            return np.zeros(k.dim)
        c1 = route_child(a.children, a.dirs, e, v.divider_normal)
        if c1 is None:
            return np.zeros(k.dim)
        self._next[e] = c1
        if "next2_divider_normal" in f:
            c2 = route_child(a.children, a.dirs, c1, np.asarray(observation, dtype=float)[f["next2_divider_normal"][0]])
            if c2 is not None:
                self._next[c1] = c2
        rt = self._p.route
        ok = np.ones(len(rt.leaves), dtype=bool)
        for sg, nx in self._next.items():
            ok &= rt.route_next[:, sg] == nx
        if not ok.any():            # a route memory the map does not hold (a misplaced estimate)
            self._next = {e: c1}
            ok = rt.route_next[:, e] == c1
            if not ok.any():
                return np.zeros(k.dim)
        ti = int(np.flatnonzero(ok)[0])
        if not t.ok[ti, e]:
            return np.zeros(k.dim)
        nk = t.n[ti, e]
        if self._k <= k.latency + 1:
            # no image yet (the injection point's prior): full command toward the target side
            return np.clip(nk / max(float(np.max(np.abs(nk))), 1e-12) - t.brake * a.dirs[e], -1.0, 1.0) \
                * k.limits.amplitude
        # the estimate without the tracker's lateral drift extrapolation over the latency (its
        # lateral velocity is noise: the flow is axial; the commands' part is kept)
        vlat = v.velocity - float(v.velocity @ a.dirs[e]) * a.dirs[e]
        lat = v.lateral - self.settings.drift_weight * (k.latency + 1) * k.cycle_time * vlat
        xi = float(lat @ nk) / a.radii[e]
        lo, hi, m = t.lo[ti, e], t.hi[ti, e], t.margin
        if hi - lo > 2 * m:
            tgt = min(max(xi, lo + m), hi - m)
        else:
            tgt = 0.5 * (lo + hi)
        u = float(np.clip((tgt - xi) / t.gain, -1.0, 1.0))
        lat = u * nk
        mx = float(np.max(np.abs(lat)))
        lat = lat / mx * abs(u) if mx > 1e-9 else np.zeros(k.dim)
        return np.clip(lat - t.brake * a.dirs[e], -1.0, 1.0) * k.limits.amplitude


for _cls in (ZeroController, ConstantController, PushController, PidController, LqrController,
             LookaheadController, PushOracleController):
    register_controller(_cls.name, _cls)

#: The baselines in table order (privileged references last).
BASELINES = ("zero", "constant", "push", "pid", "lqr", "lookahead", "push_oracle")
