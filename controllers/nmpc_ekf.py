"""The NMPC with a delay-aware extended Kalman filter of position and mobility (``nmpc_ekf``).

:class:`NMPCEKF` is :class:`mrinav.controllers.nmpc.NMPC` with three changes to its state
estimate (the OCP, its solver and its cost are the NMPC's; its settings
:class:`mrinav.controllers.nmpc_settings.EKFSettings` add the filter's):

- **mobility**: the prediction model carries a factor ``θ`` on the magnetic force
  (:func:`mrinav.controllers.model.build_route_model` ``mobility_param``), the body's
  mobility relative to the nominal one. ``θ`` is a state of the filter.
- **the filter** (:class:`DelayEKF`): state ``[position (dim), θ]`` on the *delayed*
  timeline of the images. The observation's estimate is the tracker's filtered position of
  ``L + 1`` cycles ago predicted forward on a straight line with the nominal mobility; the
  NMPC recovers that filtered position exactly (:meth:`NMPCEstimator._filtered`), and the
  filter takes it as its measurement of that cycle. Between images it predicts through the
  commands the scanner played (known: the controller sent them; the scanner's limiter is
  known) with the nominal flow at the predicted position — ``p ← p + T u_flow(p, φ) + θ μ_s
  J`` with the gradient impulse ``J`` and the nominal body's mobility ``μ_s`` in the
  segment (its wall factor there) — so the lateral displacement per commanded impulse
  measures ``θ`` (its Jacobian ``μ J``); the axial flow model's error is process noise along
  the vessel axis (``ekf_axial_fraction`` of the cycle's flow step), so the axial motion,
  which the pulsatile flow dominates, does not enter ``θ``; a cycle that crosses a
  junction adds ``ekf_junction_std`` of position noise and tells nothing of ``θ``, nor does
  one that ends near the wall (``ekf_wall_fraction``: the wall stops the lateral motion). A lost image is a prediction only. The OCP then
  starts from the filter's position at the newest image's cycle and predicts the ``L + 1``
  cycles to now through the commands sent, with the estimated ``θ`` (the latency
  propagation of the NMPC, now with the estimated mobility). The prior at the injection
  point (the first ``L + 1`` cycles, before the first image): the start's nominal position
  with the catheter's lateral spread (the scenario's ``start_spread`` of the free lumen,
  uniform: standard deviation spread/√3 per lateral axis), ``θ`` the middle of
  :attr:`mrinav.controllers.PriorKnowledge.mobility_range` with the uniform's standard
  deviation (1 ± 0 without a range); the side margin of the blind cycles comes from that
  spread instead of the tracker's prior.
- **cardiac phase**: where the observation has the ECG-gating field ``cardiac_phase``, the
  pulsatile factor's phase is read from it every cycle (exact: the flow's phase is what
  the gating signal reports); elsewhere the NMPC's estimate from the axial progress. The
  filter's flow prediction uses the same phase.

An opt-in controller: ``nmpc`` keeps its estimate and its numbers.
"""

from __future__ import annotations

import math

import numpy as np

from .base import register_controller
from .nmpc import NMPC, NMPCController
from .nmpc_settings import EKFSettings


class DelayEKF:
    """Extended Kalman filter of ``[position (dim) [m], θ [-]]`` on the images' timeline.

    ``predict(flow_step, mobility_impulse)``: ``p ← p + flow_step + θ · mobility_impulse``
    (``flow_step`` the flow's displacement over the cycle [m], ``mobility_impulse`` the
    nominal mobility times the played gradient impulse [m]); ``update(z, std)``: a
    position measurement ``z`` [m] with standard deviation ``std`` [m] per axis.
    """

    def __init__(self, pos, pos_std, theta, theta_std, process_std, theta_process_std, theta_bounds):
        d = len(pos)
        self.dim = d
        self.x = np.concatenate([np.asarray(pos, dtype=float), [float(theta)]])
        self.P = np.diag(np.concatenate([np.asarray(pos_std, dtype=float) ** 2, [float(theta_std) ** 2]]))
        self.q = np.concatenate([np.full(d, float(process_std) ** 2), [float(theta_process_std) ** 2]])
        self.lo, self.hi = (float(b) for b in theta_bounds)

    @property
    def pos(self) -> np.ndarray:
        return self.x[:self.dim]

    @property
    def theta(self) -> float:
        return float(self.x[self.dim])

    def predict(self, flow_step, mobility_impulse, axis=None, axial_std: float = 0.0, extra_std: float = 0.0,
                informative: bool = True) -> None:
        """One cycle; ``axis`` (unit vector) and ``axial_std`` [m]: extra process noise
        along the vessel axis (the axial flow model's error over the cycle); ``extra_std``
        [m]: extra isotropic process noise; ``informative`` False: the cycle's motion is not
        modelled well enough to tell ``θ`` (a junction), its Jacobian is left out."""
        d = self.dim
        mi = np.asarray(mobility_impulse, dtype=float)
        self.x[:d] = self.x[:d] + np.asarray(flow_step, dtype=float) + self.theta * mi
        F = np.eye(d + 1)
        if informative:
            F[:d, d] = mi
        Q = np.diag(self.q) + np.diag(np.r_[np.full(d, float(extra_std) ** 2), 0.0])
        if axis is not None and axial_std > 0.0:
            ax = np.asarray(axis, dtype=float)
            Q[:d, :d] += float(axial_std) ** 2 * np.outer(ax, ax)
        self.P = F @ self.P @ F.T + Q

    def update(self, z, std: float) -> None:
        d = self.dim
        H = np.zeros((d, d + 1))
        H[:, :d] = np.eye(d)
        S = H @ self.P @ H.T + np.eye(d) * float(std) ** 2
        K = self.P @ H.T @ np.linalg.inv(S)
        self.x = self.x + K @ (np.asarray(z, dtype=float) - self.x[:d])
        I_KH = np.eye(d + 1) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ (np.eye(d) * float(std) ** 2) @ K.T     # Joseph form
        self.x[d] = min(max(self.x[d], self.lo), self.hi)


class NMPCEKF(NMPC):
    """:class:`~mrinav.controllers.nmpc.NMPC` with :class:`DelayEKF` (see the module docstring)."""

    def __init__(self, scenario, settings: EKFSettings | None = None):
        s = EKFSettings() if settings is None else settings
        lad = getattr(scenario, "ladder", None)
        rng = getattr(lad, "mobility_range", None)
        self.theta_bounds = (1.0, 1.0) if rng is None else (float(rng[0]), float(rng[1]))
        self.theta_prior = 0.5 * (self.theta_bounds[0] + self.theta_bounds[1])
        self.theta_std = (self.theta_bounds[1] - self.theta_bounds[0]) / math.sqrt(12.0)
        root = int(scenario.tree.root)
        self._start_axial = float(scenario.start_axial)
        free = max(float(scenario.tree.radii[root]) - float(scenario.bodies[0].hydrodynamic_radius), 0.0)
        self._start_std = float(scenario.start_spread) * free / math.sqrt(3.0)
        super().__init__(scenario, s)
        self._ecg = s.ecg_phase and "cardiac_phase" in self.fields
        # the nominal body's mobility in every segment (its wall factor there) [m/s per T/m]
        from mrinav.nav.body import relative_speed

        b, g = scenario.bodies[0], scenario.scanner.max_gradient
        self.seg_mobility = np.array([float(relative_speed(b.moment * g, b, float(r), scenario.fluid)) / g
                                      for r in scenario.tree.radii])
        self._pos_std = float(scenario.tracking.noise_std) if s.ekf_position_std is None else float(s.ekf_position_std)

    def _route_model(self, scenario):
        from .model import build_route_model

        s = self.settings
        return build_route_model(scenario, n_slots=s.n_slots, substeps=tuple(s.model_substeps),
                                 inertial=s.model_inertial, speed_eps=s.speed_eps, mobility_param=True,
                                 junction=s.model_junction)

    # -- episode ------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        ta, d = self.ta, self.dim
        start = ta.starts[self.root] + self._start_axial * ta.dirs[self.root]
        lat = np.full(d, self._start_std)
        # the axial direction's spread: the tracker's (the release time within the cycle)
        std = lat * (1.0 - np.abs(ta.dirs[self.root])) + np.abs(ta.dirs[self.root]) * self.noise_std
        s = self.settings
        self.ekf = DelayEKF(start, std, self.theta_prior, self.theta_std, s.ekf_process_std, s.ekf_theta_process_std,
                            self.theta_bounds)
        self.ekf_cycle = 0                      # the cycle (start) the filter's state is at
        self.ekf_seg = self.root
        self.prev_seg = self.root
        self._phase_now = None

    # -- the estimate ---------------------------------------------------------------------
    def _pulse(self, t_mid: float) -> float:
        amp, t_off = self.pulse_model()
        return 1.0 + amp * math.sin(2.0 * math.pi * self.frequency * (t_mid + t_off)) if amp != 0.0 else 1.0

    def _ekf_advance(self, to_cycle: int, sg_hint: int) -> None:
        """Predict the filter from its cycle to ``to_cycle`` through the played impulses."""
        while self.ekf_cycle < to_cycle:
            j = self.ekf_cycle
            p = self.ekf.pos
            sg = self._segment_of(p, sg_hint if self.ekf_seg is None else self.ekf_seg)
            self.ekf_seg = sg
            flow = self._flow_velocity(sg, p) * self._pulse((j + 0.5) * self.tr) * self.tr
            imp = self.seg_mobility[sg] * np.asarray(self.impulses[j])
            ahead = p + flow + self.ekf.theta * imp
            turn = self._segment_of(ahead, sg) != sg          # a junction within the cycle
            rel = ahead - self.ta.starts[sg]
            rad = float(np.linalg.norm(rel - (rel @ self.ta.dirs[sg]) * self.ta.dirs[sg]))
            wall = rad > self.settings.ekf_wall_fraction * (self.ta.radii[sg] - self.model.hydrodynamic_radius)
            self.ekf.predict(flow, imp, self.ta.dirs[sg], self.settings.ekf_axial_fraction * float(np.linalg.norm(flow)),
                             self.settings.ekf_junction_std * self.ta.radii[sg] if turn else 0.0,
                             not (turn or wall))
            self.ekf_cycle += 1

    def observe(self, obs):
        o = np.asarray(obs, dtype=float)
        if self._ecg:
            sc = o[self.fields["cardiac_phase"]]
            self._phase_now = math.atan2(float(sc[0]), float(sc[1]))
        out = super().observe(obs)
        s = self.settings
        if s.oracle or not s.latency_model:
            return out
        mm = self.k - self.latency - 1          # the cycle of the newest image
        if mm >= 0:
            self._ekf_advance(mm, self.prev_seg)
            if mm in self.post and self.post[mm][2]:
                self.ekf.update(self.post[mm][0], self._pos_std)
        if out is None:
            return None
        if out["past"]:                          # start the OCP from the filter at the newest image
            pos = self.ekf.pos.copy()
            sg = self._segment_of(pos, out["route"][0])
            if sg not in self.route_next:
                return None
            route = self._route_ahead(sg)
            if route is None:
                return None
            out = {**out, "route": route, "pos": pos, "past": [(j, self.sent[j]) for j in range(mm, self.k)]}
            out["sigma"] = max(self._pos_std, float(np.sqrt(np.max(np.diag(self.ekf.P)[:self.dim]))))
        else:                                     # blind: the injection point's spread
            out = {**out, "sigma": max(self.noise_std, self.settings.blind_sigma * self._start_std)}
        return out

    def _place(self, o):
        sg, pos = super()._place(o)
        self.prev_seg = sg
        return sg, pos

    def pulse_model(self) -> tuple[float, float]:
        if self._ecg and self._phase_now is not None and self.amplitude != 0.0 and self.settings.pulsatile != "mean":
            # the phase φ_now = 2π f t_env at this cycle; the model's clock is k·TR + offset
            off = self._phase_now / (2.0 * math.pi * self.frequency) - self.k * self.tr
            return self.amplitude, off
        return super().pulse_model()

    def parameters(self, start) -> np.ndarray:
        par = super().parameters(start)
        par[self.nx + self.model.n_param - 1] = self.ekf.theta if not self.settings.oracle else self.theta_prior
        return par

    def estimate(self) -> dict:
        """The filter's mobility factor and its standard deviation (reports, tests)."""
        return {"theta": self.ekf.theta, "theta_std": float(math.sqrt(self.ekf.P[self.dim, self.dim]))}


class EKFNMPCController(NMPCController):
    """:class:`NMPCEKF` behind the controller interface (``make_controller("nmpc_ekf", ...)``)."""

    name = "nmpc_ekf"
    Settings = EKFSettings

    def build(self) -> None:
        self.core = NMPCEKF(self._scenario, self.settings)


register_controller("nmpc_ekf", EKFNMPCController, replace=True)

__all__ = ["DelayEKF", "NMPCEKF", "EKFNMPCController"]
