"""The MRI scanner as an actuator: gradient limits and the tracking/propulsion cycle.

Each repetition time ``TR`` is one *cycle*: a tracking phase of ``(1 − D)·TR`` (imaging;
no net propulsion, the propulsion gradients are off) followed by a propulsion phase of
``D·TR`` (``D`` the duty cycle) that plays the commanded gradient as a per-axis trapezoid:
ramps at the slew-rate limit from 0 to the plateau and back to 0 before the next tracking
phase. The commanded gradient (normalised action ``a ∈ [−1, 1]^dim``) is limited, in this
order, by

1. **saturation**: ``|G_i| ≤ G_max`` per axis (``G_i = a_i G_max``);
2. **coil heating (RMS)**: an exponential moving average of the per-axis mean-square
   gradient with the coil's thermal time constant ``τ`` must stay ≤ ``G_rms²``; a command
   that would exceed it is scaled down. The scaling bounds a cycle's mean square by the
   rectangular pulse ``G² D`` (conservative: the trapezoid's is smaller), the average
   itself is updated with the trapezoid's true mean square ``G²(T_p − 4t_r/3)/TR``;
3. **slew rate**: the ramp takes ``t_r = |G_i|/S``; if the propulsion phase is shorter
   than two ramps the pulse is a triangle of peak ``S T_p / 2``.

The force on a saturated body is ``M_s V_m G(t)`` (docs/physics.md §4); the mean gradient over
the propulsion phase is ``G (T_p − t_r)/T_p``.

A record of ``kind = "static"`` is a gradient held without a tracking phase (a coil driven by
direct current, :meth:`mrinav.nav.sources.StaticGradient.as_scanner`): duty ``D = 1``, the
cycle is the command period, and the same limiter applies (its RMS limit set to ``G_max``,
so coil heat never derates it). The command is still played as one trapezoid per period,
from and back to zero at the driver's slew rate, where a held gradient ramps only when the
command changes: the impulse of a period falls short by ``|G| t_r = G²/S`` per axis (at
40 mT/m, 1e5 T/m/s and a 30 ms period, 1.3e-5 of ``G T``), vanishing as ``S → ∞``.

This module is the only place that shapes a pulse, derates it for coil heat and updates the
coil's thermal state. Each formula is one small function (:func:`heat_weight`,
:func:`heat_budget`, :func:`heat_cap`, :func:`slew_peak`, :func:`ramp_time`,
:func:`pulse_mean_square`, :func:`heat_update`, :func:`heat_cooled`, …) written so that the
same definition serves NumPy arrays, numba kernels (:func:`mrinav.jit.jit_law`) and casadi
symbols, as :mod:`mrinav.laws` does for the physics; :func:`limit_pulse` composes them into
the limiter. The environment's kernel (:func:`gradient_pulses`), its NumPy twin
(:func:`gradient_pulses_ref`), the NMPC's model and heat budget, the baselines and the
benchmark call these functions.

Presets (:data:`SCANNERS`) and their sources are documented on each. All values SI.

The kernels take the scanner as named records (:class:`ScannerParams` for the waveform
limits, :class:`Cycle` for the cycle timing the body kernels use): named tuples of floats
and ints, which numba passes as one argument and reads by field name (``params.slew_rate``)
at no cost, so no kernel decodes a parameter vector by position.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
from pydantic import Field, field_validator

from mrinav.config import Quantity, Record
from mrinav.jit import jit_law, njit, njit_kernel

class ScannerParams(NamedTuple):
    """The waveform kernel's scanner parameters (:meth:`Scanner.params`; SI, floats)."""

    max_gradient: float             #: G_max [T/m]
    slew_rate: float                #: S [T/m/s]
    rms_gradient: float             #: G_rms [T/m]
    thermal_time_constant: float    #: τ [s]
    repetition_time: float          #: TR [s]
    duty_cycle: float               #: D [-]


class Cycle(NamedTuple):
    """One cycle's timing for the body kernels (:meth:`Scanner.cycle`)."""

    repetition_time: float          #: TR [s]
    duty_cycle: float               #: propulsion fraction D [-]
    tracking_substeps: int          #: integration sub-steps of the tracking phase
    propulsion_substeps: int        #: integration sub-steps of the propulsion phase


class Scanner(Record):
    """An MRI scanner's gradient system and sequence timing. SI units."""

    name: str = "custom"
    """Preset name."""
    b0: Quantity = Field(3.0, gt=0.0, le=20.0)
    """Main field B0 [T] along the bore axis (saturates magnetite: M_s reached ≈ 0.5 T)."""
    max_gradient: Quantity = Field(0.040, gt=0.0, le=10.0)
    """Per-axis gradient limit G_max [T/m]."""
    slew_rate: Quantity = Field(200.0, gt=0.0, le=1e5)
    """Per-axis slew-rate limit S [T/m/s]."""
    rms_gradient: Quantity = Field(0.028, gt=0.0, le=10.0)
    """Sustained per-axis RMS gradient allowed by coil heating G_rms [T/m]."""
    thermal_time_constant: Quantity = Field(10.0, gt=0.0, le=1e5)
    """Time constant τ [s] of the moving average the RMS limit applies to."""
    repetition_time: Quantity = Field(0.030, gt=1e-4, le=10.0)
    """Cycle length TR [s]: one tracking plus one propulsion phase."""
    duty_cycle: float = Field(0.5, gt=0.0, le=1.0)
    """Propulsion fraction D of each cycle [-] (paper: 0.5); below 1 for an MRI scanner (it
    images in every cycle), exactly 1 for a held gradient (``kind = "static"``)."""
    kind: Literal["mri", "static"] = "mri"
    """``"mri"``: an MRI scanner's tracking/propulsion cycle; ``"static"``: a gradient held
    without a tracking phase (:meth:`mrinav.nav.sources.StaticGradient.as_scanner`; the
    cycle is then the command period)."""
    source: str = ""
    """Where the numbers come from."""

    @field_validator("kind")
    @classmethod
    def _duty_of_kind(cls, kind, info):
        duty = info.data.get("duty_cycle")
        if duty is None:
            return kind
        if kind == "mri" and duty >= 1.0:
            raise ValueError(f"duty_cycle = {duty!r} needs duty_cycle in (0, 1) for an MRI scanner (it images in "
                             "every cycle); a held gradient is kind 'static' (StaticGradient.as_scanner)")
        if kind == "static" and duty != 1.0:
            raise ValueError(f"a static gradient has no tracking phase: duty_cycle must be 1, got {duty!r}")
        return kind

    @property
    def tracking_time(self) -> float:
        """Tracking (imaging) phase length (1 − D)·TR [s]."""
        return (1.0 - self.duty_cycle) * self.repetition_time

    @property
    def propulsion_time(self) -> float:
        """Propulsion phase length D·TR [s]."""
        return self.duty_cycle * self.repetition_time

    def params(self) -> ScannerParams:
        """The :class:`ScannerParams` record for the kernels."""
        return ScannerParams(*(float(getattr(self, f)) for f in SCANNER_FIELDS))

    def cycle(self, substeps: tuple[int, int]) -> Cycle:
        """The :class:`Cycle` record with ``substeps`` (tracking, propulsion) integration sub-steps."""
        return Cycle(float(self.repetition_time), float(self.duty_cycle), int(substeps[0]), int(substeps[1]))


#: Fields of :meth:`Scanner.params` (the :class:`ScannerParams` record).
SCANNER_FIELDS = ScannerParams._fields

#: Presets. Gradient and slew numbers are vendor/literature figures; the RMS limits and
#: thermal time constants are *illustrative* (vendors rarely publish them; ~70 % of peak
#: sustained is a common order of magnitude — unverified).
SCANNERS: dict[str, Scanner] = {
    "clinical": Scanner(
        name="clinical", b0=3.0, max_gradient=0.040, slew_rate=200.0, rms_gradient=0.028,
        thermal_time_constant=10.0, repetition_time=0.030, duty_cycle=0.5,
        source="typical clinical whole-body gradients 40 mT/m, 200 T/m/s (e.g. Siemens MAGNETOM "
               "Skyra: 45 mT/m, 200 T/m/s, vendor data sheet); docs/physics.md §4 gives 20-80 mT/m and "
               "100-200 T/m/s; duty 0.5 as in the source paper; TR 30 ms (Zhai et al. 2026); "
               "RMS 0.7 x peak and tau 10 s illustrative (unverified)"),
    "enhanced": Scanner(
        name="enhanced", b0=3.0, max_gradient=0.080, slew_rate=200.0, rms_gradient=0.056,
        thermal_time_constant=10.0, repetition_time=0.030, duty_cycle=0.5,
        source="enhanced clinical gradients 80 mT/m, 200 T/m/s (Siemens MAGNETOM Prisma XR "
               "gradients, vendor data sheet); RMS 0.7 x peak and tau 10 s illustrative (unverified)"),
    "insert": Scanner(
        name="insert", b0=1.5, max_gradient=0.400, slew_rate=400.0, rms_gradient=0.28,
        thermal_time_constant=5.0, repetition_time=0.030, duty_cycle=0.5,
        source="special gradient insert about 400 mT/m (Mathieu & Martel, Biomed. Microdevices "
               "9, 2007: a 443 mT/m Maxwell-pair insert steered 10.9 um Fe3O4 particles; the "
               "source paper's Fig. 2 SGC curves go to about 450 mT/m); slew 400 T/m/s (1 ms "
               "rise), RMS and tau illustrative (unverified)"),
}


def scanner(name_or_record: str | Scanner | dict | None = None, **overrides) -> Scanner:
    """A :class:`Scanner` from a preset name, a dict or a record, with field overrides."""
    from mrinav.config import ConfigError, load

    if isinstance(name_or_record, str):
        if name_or_record not in SCANNERS:
            raise ConfigError(f"scanner = {name_or_record!r}: allowed {', '.join(SCANNERS)}")
        name_or_record = SCANNERS[name_or_record]
    return load(Scanner, name_or_record, **overrides)


# ---------------------------------------------------------------------------------------
# The scanner's laws: pulse shape, coil-heat budget and thermal state
# ---------------------------------------------------------------------------------------
#
# Each formula of the pulse and of the coil heat is one small function below, written with
# arithmetic, ``abs`` and ``np.sqrt``/``np.maximum``/``np.minimum`` only (no branch on a
# value), as :mod:`mrinav.laws` is: the same function serves NumPy arrays (the reference),
# scalars inside numba kernels (compiled by :func:`mrinav.jit.jit_law`) and casadi symbols
# (the NMPC's model, :mod:`mrinav.controllers.model`). Every other module — the
# environment's kernels, the NMPC, the baselines, the benchmark — calls these; none writes
# the arithmetic itself (a test greps the tree for it).


def heat_weight(repetition_time, thermal_time_constant):
    """Weight of one cycle in the coil's heat average, ``k = min(1, TR/τ)`` [-]."""
    return np.minimum(1.0, repetition_time / thermal_time_constant)


def heat_budget(heat, rms_gradient, weight):
    """Largest mean square a cycle may add, ``e + (G_rms² − e)/k`` [T²/m²], for the heat
    average ``e`` [T²/m²]: with it the average stays ≤ ``G_rms²``."""
    return heat + (rms_gradient * rms_gradient - heat) / weight


def heat_cap(budget, duty_cycle):
    """Largest plateau ``|G|`` [T/m] within ``budget`` [T²/m²]: the rectangular-pulse bound
    ``G² D ≤ budget`` (conservative: the trapezoid's mean square is smaller)."""
    return np.sqrt(np.maximum(budget, 0.0) / duty_cycle)


def rectangular_mean_square(gradient, duty_cycle):
    """The rectangular bound ``G² D`` of a cycle's mean square [T²/m²] (the heat cap's)."""
    return gradient * gradient * duty_cycle


def slew_peak(slew_rate, propulsion_time):
    """Peak of the slew-limited triangle, ``S T_p / 2`` [T/m]: the largest plateau a
    propulsion phase of ``T_p`` can reach from 0 and back."""
    return 0.5 * slew_rate * propulsion_time


def command_amplitude(max_gradient, slew_rate, propulsion_time):
    """Largest playable command ``|a| = min(1, S T_p / (2 G_max))`` [-] (saturation and the
    slew-limited triangle)."""
    return np.minimum(1.0, slew_peak(slew_rate, propulsion_time) / max_gradient)


def ramp_time(gradient, slew_rate):
    """Ramp time ``t_r = |G|/S`` [s] of a plateau ``G`` [T/m] at slew rate ``S``."""
    return abs(gradient) / slew_rate


def trapezoid_ramp(gradient, slew_rate, propulsion_time):
    """Ramp time of a plateau ``|G|`` capped at ``T_p/2`` (a triangle) [s]."""
    return np.minimum(ramp_time(gradient, slew_rate), 0.5 * propulsion_time)


def pulse_square_integral(peak, ramp, propulsion_time):
    """``∫ G² dt`` of one trapezoid (plateau ``peak``, ramps ``ramp``) over the propulsion
    phase, ``G² (T_p − 4 t_r/3)`` [T²·s/m²]."""
    return peak * peak * (propulsion_time - 4.0 * ramp / 3.0)


def pulse_mean_square(peak, ramp, propulsion_time, repetition_time):
    """The trapezoid's mean square over the cycle, ``G² (T_p − 4 t_r/3) / TR`` [T²/m²]."""
    return pulse_square_integral(peak, ramp, propulsion_time) / repetition_time


def pulse_impulse(peak, ramp, propulsion_time):
    """``∫ G dt`` of one whole trapezoid, ``G (T_p − t_r)`` [T·s/m]."""
    return peak * (propulsion_time - ramp)


def sustained_gradient(max_gradient, rms_gradient, duty_cycle):
    """Largest plateau the coil sustains cycle after cycle, ``min(G_max, G_rms/√D)`` [T/m]
    (the rectangular bound at the heat limit)."""
    return np.minimum(max_gradient, rms_gradient / np.sqrt(duty_cycle))


def heat_update(heat, mean_square, weight):
    """The heat average after a cycle of ``mean_square`` [T²/m²]: ``e + (ms − e) k``."""
    return heat + (mean_square - heat) * weight


def heat_after(heat, mean_square, weight, cycles):
    """The heat average after ``cycles`` cycles of the same ``mean_square`` [T²/m²] (closed
    form of :func:`heat_update` repeated): ``ms + (e − ms)(1 − k)ⁿ``."""
    return mean_square + (heat - mean_square) * (1.0 - weight) ** cycles


def heat_cooled(heat, seconds, thermal_time_constant):
    """The heat average after ``seconds`` without propulsion, ``e·exp(−t/τ)`` [T²/m²]
    (``seconds`` and ``τ`` scalars)."""
    return heat * math.exp(-seconds / thermal_time_constant)


def heat_of_load(load, rms_gradient):
    """The heat average at ``load`` × ``G_rms²`` [T²/m²] (load 1: at the limit)."""
    return rms_gradient * rms_gradient * load


def heat_remaining(heat, rms_gradient):
    """Remaining heating budget ``1 − e/G_rms²`` clipped to [0, 1] [-] (what a scanner's
    gradient monitor reports)."""
    return np.minimum(np.maximum(1.0 - heat / (rms_gradient * rms_gradient), 0.0), 1.0)


def limit_pulse(action, heat, params):
    """One axis' limiter: the played plateau, its ramp and the heat average after the cycle.

    The command ``a`` (``action`` [-]) is clipped to [−1, 1] (``G = a G_max``), capped by
    the heat budget (:func:`heat_cap` of :func:`heat_budget`) and by the slew-limited
    triangle (:func:`slew_peak`); the heat average ``heat`` [T²/m²] is then updated with
    the trapezoid's true mean square (:func:`pulse_mean_square`). ``params``:
    :class:`ScannerParams`. Elementwise (scalars, arrays, casadi symbols).
    Returns ``(peak [T/m], ramp [s], heat_next [T²/m²])``.
    """
    tr, duty = params.repetition_time, params.duty_cycle
    tp = duty * tr
    k = heat_weight(tr, params.thermal_time_constant)
    g = np.minimum(1.0, np.maximum(-1.0, action)) * params.max_gradient
    gcap = heat_cap(heat_budget(heat, params.rms_gradient, k), duty)
    g = np.minimum(gcap, np.maximum(-gcap, g))
    gtri = slew_peak(params.slew_rate, tp)
    g = np.minimum(gtri, np.maximum(-gtri, g))
    t_r = ramp_time(g, params.slew_rate)
    return g, t_r, heat_update(heat, pulse_mean_square(g, t_r, tp, tr), k)


def heat_caps(heat, params, horizon: int, amplitude, safety=0.0):
    """Per stage of a horizon and axis, the largest plateau ``|G|`` [T/m] the heat budget
    allows when every earlier stage plays its own cap (the worst case: the limiter under a
    full command ``amplitude`` [-]), from the heat average ``heat`` [dim] [T²/m²];
    ``safety`` [T²/m²] is taken off each budget. NumPy. Returns [horizon, dim]."""
    tr, duty, slew = params.repetition_time, params.duty_cycle, params.slew_rate
    tp = duty * tr
    k = float(heat_weight(tr, params.thermal_time_constant))
    g_full = amplitude * params.max_gradient
    e = np.array(heat, dtype=float)
    caps = np.empty((int(horizon), e.shape[0]))
    for j in range(int(horizon)):
        g = np.minimum(g_full, heat_cap(heat_budget(e, params.rms_gradient, k) - safety, duty))
        caps[j] = g
        e = heat_update(e, pulse_mean_square(g, ramp_time(g, slew), tp, tr), k)
    return caps


def burst_gradients(heat, params, cycles: int, amplitude):
    """Per cycle of a burst of ``cycles`` full commands ``amplitude`` [-] on one axis from
    the heat average ``heat`` [T²/m²] (a scalar), the mean gradient over the propulsion phase
    ``∫G dt / T_p`` [T/m] the scanner plays: the plateau of :func:`heat_caps` (the limiter
    derating the command as the heat builds), its ramps from :func:`trapezoid_ramp`. From a
    cool coil the burst runs at the full command for many cycles before falling to the
    sustained level (:func:`sustained_gradient`). NumPy. Returns [cycles]."""
    tp = params.duty_cycle * params.repetition_time
    caps = heat_caps(np.atleast_1d(np.asarray(heat, dtype=float))[:1], params, int(cycles), amplitude)[:, 0]
    return pulse_impulse(caps, trapezoid_ramp(caps, params.slew_rate, tp), tp) / tp


def heat_never_binds(heat, params, horizon: int, amplitude, safety=0.0) -> bool:
    """Whether a full command ``amplitude`` [-] on every axis stays within the heat budget
    for ``horizon`` cycles from the heat average ``heat`` [dim] [T²/m²] (budget less
    ``safety``), judged at the larger of the first and the last stage's heat (the average
    moves monotonically toward the full command's mean square)."""
    tr, duty, slew = params.repetition_time, params.duty_cycle, params.slew_rate
    tp = duty * tr
    k = float(heat_weight(tr, params.thermal_time_constant))
    g_full = amplitude * params.max_gradient
    ms_full = pulse_mean_square(g_full, ramp_time(g_full, slew), tp, tr)
    e = np.asarray(heat, dtype=float)
    e_hi = np.maximum(e, heat_after(e, ms_full, k, horizon - 1))
    return bool(np.all(heat_budget(e_hi, params.rms_gradient, k) - safety >= rectangular_mean_square(g_full, duty)))


def is_derated(action, peak, params) -> bool:
    """Whether the scanner played less than the slew-limited command ``action`` [dim] asked
    for (coil-heat derating), from the played plateau ``peak`` [dim] [T/m]."""
    tp = params.duty_cycle * params.repetition_time
    wanted = np.minimum(np.abs(np.clip(action, -1.0, 1.0)) * params.max_gradient,
                        slew_peak(params.slew_rate, tp))
    return bool(np.any(np.abs(peak) < wanted * (1.0 - 1e-9) - 1e-12))


def cycle_square_integral(peak, params) -> float:
    """``Σ_axes ∫ G² dt`` of one cycle's trapezoids of plateaus ``peak`` [dim] [T²·s/m²]."""
    tp = params.duty_cycle * params.repetition_time
    return float(np.sum(pulse_square_integral(peak, ramp_time(peak, params.slew_rate), tp)))


# ---------------------------------------------------------------------------------------
# The gradient waveform of one cycle: kernel (numba) and NumPy reference
# ---------------------------------------------------------------------------------------

_limit_pulse = jit_law(limit_pulse)


@njit_kernel
def gradient_pulses(action, params, rms_state, peak, ramp):
    """Limit one cycle's command and update the coil-heating average (in place):
    :func:`limit_pulse` per axis.

    Parameters
    ----------
    action : float array [dim]
        Normalised command, clipped to [−1, 1].
    params : ScannerParams
        :meth:`Scanner.params`.
    rms_state : float array [dim]
        Moving average of the per-axis mean-square gradient [T²/m²]; updated.
    peak, ramp : float arrays [dim] (out)
        Plateau (or triangle peak) gradient [T/m] and ramp time [s] per axis.
    """
    for i in range(action.shape[0]):
        g, t_r, e = _limit_pulse(action[i], rms_state[i], params)
        peak[i] = g
        ramp[i] = t_r
        rms_state[i] = e


@njit
def pulse_integral(peak, ramp, tp, t):
    """``∫₀ᵗ G dτ`` of one axis' trapezoid (plateau ``peak``, ramps ``ramp``) [T·s/m]."""
    t = min(max(t, 0.0), tp)
    if ramp <= 0.0:
        return 0.0
    if t <= ramp:
        return peak * t * t / (2.0 * ramp)
    if t <= tp - ramp:
        return peak * (0.5 * ramp + (t - ramp))
    u = tp - t
    return peak * (tp - ramp) - peak * u * u / (2.0 * ramp)


@njit
def pulse_gradient(peak, ramp, tp, t):
    """Instantaneous gradient ``G(t)`` [T/m] of one axis' trapezoid at ``t`` [s] from the
    start of the propulsion phase (0 outside ``[0, tp]``); the derivative of
    :func:`pulse_integral`. Piecewise linear with knots :func:`pulse_knots`."""
    if t <= 0.0 or t >= tp or ramp <= 0.0:
        return 0.0
    if t <= ramp:
        return peak * t / ramp
    if t <= tp - ramp:
        return peak
    return peak * (tp - t) / ramp


@njit
def pulse_knots(ramp, tp):
    """The two inner knots [s] of one axis' trapezoid (end of the ramp up, start of the ramp
    down), between which and ``0``, ``tp`` :func:`pulse_gradient` is linear."""
    return min(ramp, tp), max(tp - ramp, 0.0)


def pulse_gradient_ref(peak, ramp, tp, t):
    """NumPy reference of :func:`pulse_gradient` (arrays broadcast)."""
    t = np.asarray(t, dtype=float)
    r = np.maximum(ramp, 1e-300)
    g = np.where(t <= ramp, peak * t / r, np.where(t <= tp - ramp, peak, peak * (tp - t) / r))
    return np.where((t <= 0.0) | (t >= tp) | (np.asarray(ramp) <= 0.0), 0.0, g)


def gradient_pulses_ref(actions, params, rms_state):
    """NumPy reference of :func:`gradient_pulses` for a batch (:func:`limit_pulse` on arrays;
    also evaluated on casadi symbols by the NMPC's model).

    actions [B, dim], rms_state [B, dim] (not modified); ``params``: :class:`ScannerParams`.
    Returns (peak, ramp, new_rms).
    """
    return limit_pulse(actions, rms_state, params)


def pulse_integral_ref(peak, ramp, tp, t):
    """NumPy reference of :func:`pulse_integral` (arrays broadcast)."""
    t = np.clip(t, 0.0, tp)
    r = np.maximum(ramp, 1e-300)
    up = peak * t * t / (2.0 * r)
    flat = peak * (0.5 * ramp + (t - ramp))
    u = tp - t
    down = peak * (tp - ramp) - peak * u * u / (2.0 * r)
    # no separate zero-ramp branch: ramp = |peak|/S is 0 only with peak = 0, where every
    # branch gives 0 (the guard above keeps the division finite); a branch on ramp > 0 would
    # also cut the derivative at zero gradient for the NMPC, which evaluates this on symbols
    return np.where(t <= ramp, up, np.where(t <= tp - ramp, flat, down))


def cycle_waveform(peak, ramp, params, n: int = 400):
    """Sampled gradient of one cycle for plots and tests: (times [n] s, G [n, dim] T/m).

    Zero during the tracking phase; the trapezoid during propulsion. ``params``:
    :class:`ScannerParams` (or :class:`Cycle`).
    """
    tr, duty = params.repetition_time, params.duty_cycle
    t_track = (1.0 - duty) * tr
    tp = duty * tr
    t = np.linspace(0.0, tr, n)
    tau = t - t_track
    r = np.maximum(np.asarray(ramp)[None, :], 1e-300)
    shape = np.clip(np.minimum(tau[:, None], tp - tau[:, None]) / r, 0.0, 1.0)
    shape = np.where((tau[:, None] >= 0.0) & (np.asarray(ramp)[None, :] > 0), shape, 0.0)
    return t, shape * np.asarray(peak)[None, :]
