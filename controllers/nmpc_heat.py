"""The NMPC's coil-heat budget (:class:`NMPCHeatBudget`), on the scanner's laws.

The heating average the scanner's limiter keeps (:func:`mrinav.nav.scanner.limit_pulse`) is
tracked from the commands the NMPC sent and, where the rung reports it, from the scanner's
gradient monitor in the observation; from it come the per-stage caps of the OCP
(:func:`mrinav.nav.scanner.heat_caps`: the worst case, every earlier stage at its cap),
this cycle's cap and the heat price of the cost (:meth:`NMPCHeatBudget.hotness`). No heat
arithmetic here: every formula is :mod:`mrinav.nav.scanner`'s. A mixin of
:class:`mrinav.controllers.nmpc.NMPC`.
"""

from __future__ import annotations

import numpy as np

from mrinav.nav.scanner import (gradient_pulses_ref, heat_budget, heat_cap, heat_caps, heat_never_binds, heat_of_load,
                                heat_weight, pulse_integral_ref)


class NMPCHeatBudget:
    """Heat state, caps and price of the NMPC (reads ``scanner_params``, ``rms``, ``grms2``)."""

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

    def cycle_cap(self) -> np.ndarray:
        """This cycle's largest |u| per axis [-]: ``u_max`` and the limiter's heat cap
        ``G² D ≤ budget`` (less the float32 safety), so the scanner plays it unchanged."""
        sp = self.scanner_params
        k_w = heat_weight(sp.repetition_time, sp.thermal_time_constant)
        budget = heat_budget(self.rms, sp.rms_gradient, k_w) - self._heat_safety()
        return np.minimum(self.model.scanner.u_max, heat_cap(budget, sp.duty_cycle) / sp.max_gradient * (1.0 - 1e-9))

    def read_heat(self, o) -> None:
        """Take the heating average from the observation's ``heat_budget`` (the scanner's
        gradient monitor: carried-over heat) where it differs from the own record."""
        f = self.fields
        if "heat_budget" not in f:
            return
        hb = o[f["heat_budget"]]
        e_obs = heat_of_load(1.0 - hb, self.scanner_params.rms_gradient)
        same = np.abs(self.rms - e_obs) <= 1e-6 * self.grms2        # own record, float32 reading
        self.rms = np.where(same, self.rms, np.where(hb <= 0.0, np.maximum(self.rms, self.grms2), e_obs))

    def record_played(self, a) -> None:
        """Record what the scanner will play for the action ``a`` (its limiter, known in
        advance): the heating average, the played plateau / G_max and its impulse."""
        peak, ramp, e_new = gradient_pulses_ref(a[None], self.scanner_params, self.rms[None])
        self.rms = e_new[0]
        self.sent.append(peak[0] / self.model.scanner.gmax)
        self.impulses.append(pulse_integral_ref(peak[0], ramp[0], self.tp, self.tp))

    def hotness(self, start: float | None = None) -> np.ndarray:
        """Per axis, 0 (cool) … 1 (heating average at the RMS limit): linear from
        ``start`` (default ``hot_from``) × G_rms² on."""
        h0 = self.settings.hot_from if start is None else float(start)
        return np.minimum(np.maximum((self.rms / self.grms2 - h0) / max(1.0 - h0, 1e-9), 0.0), 1.0)


__all__ = ["NMPCHeatBudget"]
