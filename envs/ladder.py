"""Options of the task-ladder rungs that the older presets do not use, and a privileged oracle.

:class:`LadderOptions` switches on, per scenario, behaviour that the older tasks must not
see (their episodes and observation layout stay bit-identical):

- **coil heat carried between boluses** (``heat_initial``, ``inter_bolus_s``). An MR
  navigation procedure delivers many boluses one after another; the gradient coil's
  thermal state (the RMS moving average of :func:`mrinav.nav.scanner.gradient_pulses`) does not start
  cold for each. Episode 0 of an environment (a seeded ``reset``) starts with a heat state
  drawn per axis, uniform in ``heat_initial`` × G_rms² (a procedure in progress); every
  later episode (``reset()`` without a seed, the vector env's autoreset) is the next bolus
  and starts from the previous episode's final heat state cooled for ``inter_bolus_s``
  (no propulsion during the re-injection: the moving average decays as ``exp(−t/τ)``).
- **heating budget in the observation** (``heat_obs``): per axis, the remaining fraction
  ``1 − ⟨G²⟩_τ / G_rms²`` ∈ [0, 1] (what a scanner's gradient monitor reports), appended
  after ``last_action``.
- **the route ahead in the observation** (``route_obs``): per body, the route-oriented
  unit normal (``dim``) and offset / R (1) of the flow divider *after* the next one, and
  that divider's distance from the next junction / L0 (1) — zeros where there is none —
  appended after the heat fields. With it an observation-only controller can pre-position
  for the junction after the current one.

- **a random cardiac phase at release** (``random_cardiac_phase``): the simulation clock,
  which drives the pulsatile flow, starts each episode at a phase drawn uniformly in one
  heart period (``info["sim_time_s"]`` then counts from the phase origin).
- **the cardiac phase in the observation** (``cardiac_obs``): ``sin φ, cos φ`` of the
  phase ``φ = 2π f t`` of the pulsatile factor ``1 + A sin φ`` at the end of the cycle —
  what a scanner with ECG gating knows (the time since the last R wave, with the flow
  waveform's delay after it a fixed offset known for the patient), appended right after
  ``last_action`` (before the heat and route columns).
- **a body whose mobility is known only to a range** (``mobility_range``): each episode's
  agglomerate is a compact agglomerate of the nominal one's packing and material whose
  hydrodynamic radius is scaled by ``√f``, with the mobility factor ``f`` (Stokes mobility
  ``∝ a_h²`` at a fixed packing) drawn uniformly on :data:`MOBILITY_GRID` equally spaced
  values spanning the range (:func:`sized_bodies`); the tracker and every controller keep
  the nominal body. The v1 body motion only (:func:`mrinav.envs._core.navigate_step_v1_sized`).

Draws are counter-based hashes of ``(key, episode, reset counter, channel)`` like every
other reset draw (:mod:`mrinav.envs._core`), on channels 700 + axis (heat), 710 (phase)
and 720 (body size).

:class:`LookaheadOracle` is a rough privileged controller (reads the true state from the
core) that pre-positions the body for the next junction; it shows what the physics of a
rung allows, not what an observation-only controller can do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mrinav.nav.scanner import heat_cooled, heat_of_load, heat_remaining
from mrinav.nav.tracking import hash_uniform_ref

#: Hash channel base of the per-axis initial heat draw (reset draws use 10+i, 500+i, 999).
HEAT_CHANNEL = 700
#: Hash channel of the cardiac phase draw.
PHASE_CHANNEL = 710
#: Hash channel of the body-size draw.
SIZE_CHANNEL = 720
#: Values of the mobility factor a ``mobility_range`` is sampled on (equally spaced, ends included).
MOBILITY_GRID = 61
#: Cycle-counter value of reset draws (same as :data:`mrinav.envs._core.RESET_COUNTER`).
_RESET_COUNTER = np.uint64(0xFFFFFFFF)


@dataclass(frozen=True)
class LadderOptions:
    """Rung-only behaviour (all off by default: the older presets carry ``None``)."""

    heat_initial: tuple[float, float] | None = None
    """Episode-0 heat state per axis, uniform in this range × G_rms² (None: cold, 0)."""
    inter_bolus_s: float | None = None
    """Cooling time between boluses [s]; None: every episode starts as episode 0 does."""
    heat_obs: bool = False
    """Append the remaining heating budget per axis to the observation."""
    route_obs: bool = False
    """Append the divider after the next one (normal, offset, distance) per body."""
    random_cardiac_phase: bool = False
    """Release each bolus at a cardiac phase drawn uniformly per episode (the simulation
    clock, which drives the pulsatile flow, starts at phase/f instead of 0)."""
    cardiac_obs: bool = False
    """Append ``sin φ, cos φ`` of the flow's cardiac phase (the ECG-gating signal) after ``last_action``."""
    mobility_range: tuple[float, float] | None = None
    """Per-episode mobility factor of the body, uniform on :data:`MOBILITY_GRID` values in
    this range [-] (None: the nominal body every episode)."""
    source: str = ""
    """Where the numbers come from."""

    def __post_init__(self):
        if self.mobility_range is not None:
            lo, hi = self.mobility_range
            if not 0.1 <= lo <= hi <= 10.0:
                raise ValueError(f"mobility_range = {self.mobility_range!r}: allowed 0.1 <= lo <= hi <= 10")
        if self.heat_initial is not None:
            lo, hi = self.heat_initial
            if not 0.0 <= lo <= hi <= 1.0:
                raise ValueError(f"heat_initial = {self.heat_initial!r}: allowed 0 <= lo <= hi <= 1")
        if self.inter_bolus_s is not None and not self.inter_bolus_s >= 0.0:
            raise ValueError(f"inter_bolus_s = {self.inter_bolus_s!r}: allowed [0, inf)")

    @property
    def heat_state(self) -> bool:
        return self.heat_initial is not None or self.inter_bolus_s is not None

    def obs_size(self, dim: int, n_bodies: int) -> int:
        """Columns appended by :func:`extras` (heat and route; the cardiac columns are
        :attr:`cardiac_size`)."""
        return (dim if self.heat_obs else 0) + (n_bodies * (dim + 2) if self.route_obs else 0)

    @property
    def cardiac_size(self) -> int:
        """Columns of the cardiac phase (2 with ``cardiac_obs``, else 0)."""
        return 2 if self.cardiac_obs else 0

    def mobility_factors(self) -> np.ndarray:
        """The mobility factors a reset draws from [:data:`MOBILITY_GRID`] (empty without a range)."""
        if self.mobility_range is None:
            return np.zeros(0)
        lo, hi = self.mobility_range
        return np.linspace(lo, hi, MOBILITY_GRID)


def sized_bodies(bodies, factors) -> tuple:
    """The kernel records of the nominal compact bodies ``bodies``
    (:class:`mrinav.nav.dynamics.BodyParams` [nb]) at the mobility factors ``factors`` [K]:
    hydrodynamic radius × √f, and the solid and magnetic volume with it (× f^{3/2}: the
    moment, the buoyant mass and the effective mass, whose added mass is a volume too);
    drag factors along and across B0 unchanged (a compact, isotropic body). Returns
    ``BodyParams`` whose arrays are [K, nb]. Equal to :func:`mrinav.nav.dynamics.body_params`
    of :func:`mrinav.nav.body.compact_agglomerate` at the scaled radius (tested)."""
    from mrinav.nav.dynamics import BodyParams

    f = np.asarray(factors, dtype=float)[:, None]
    s, v = np.sqrt(f), f ** 1.5
    return BodyParams(hydrodynamic_radius=np.ascontiguousarray(bodies.hydrodynamic_radius[None, :] * s),
                      moment=np.ascontiguousarray(bodies.moment[None, :] * v),
                      buoyant_mass=np.ascontiguousarray(bodies.buoyant_mass[None, :] * v),
                      effective_mass=np.ascontiguousarray(bodies.effective_mass[None, :] * v),
                      drag_along_field=np.ascontiguousarray(np.repeat(bodies.drag_along_field[None, :], len(f), 0)),
                      drag_across_field=np.ascontiguousarray(np.repeat(bodies.drag_across_field[None, :], len(f), 0)))


def cardiac_columns(time, frequency) -> np.ndarray:
    """``[sin φ, cos φ]`` [B, 2] float32 of the cardiac phase ``φ = 2π f t`` at the clocks
    ``time`` [B] [s] (the NumPy twin of :func:`mrinav.envs._core._cardiac_batch`)."""
    ph = 2.0 * np.pi * float(frequency) * np.asarray(time, dtype=float)
    return np.stack([np.sin(ph), np.cos(ph)], axis=1).astype(np.float32)


def draw_body_sizes(core, mask: np.ndarray) -> None:
    """The body-size draw of a ``mobility_range`` rung at a reset: each environment's row of
    the core's body bank (``core.size_index``) for the environments in ``mask``."""
    opt = core.ladder
    m = np.asarray(mask, dtype=bool)
    if opt is None or opt.mobility_range is None or not m.any():
        return
    cnt = (core.episode[m].astype(np.uint64) << np.uint64(32)) | _RESET_COUNTER
    u = hash_uniform_ref(core.keys[m], cnt, np.uint64(SIZE_CHANNEL))
    core.size_index[m] = np.minimum((u * MOBILITY_GRID).astype(np.int64), MOBILITY_GRID - 1)


def reset_ladder(core, mask: np.ndarray, rms_before: np.ndarray) -> None:
    """Set the heat state (and cardiac phase, and body size) of the environments in ``mask``
    after a reset (the NumPy twin of the ladder's rules in :func:`mrinav.envs._core.navigate_reset`,
    with :func:`draw_body_sizes`)."""
    opt = core.ladder
    m = np.asarray(mask, dtype=bool)
    if opt is None or not m.any():
        return
    if opt.random_cardiac_phase:
        cnt = (core.episode[m].astype(np.uint64) << np.uint64(32)) | _RESET_COUNTER
        u = hash_uniform_ref(core.keys[m], cnt, np.uint64(PHASE_CHANNEL))
        core.time[m] = u / float(core.p.phys.frequency)
    draw_body_sizes(core, m)
    if not opt.heat_state:
        return
    sp = core.p.scanner
    first = core.episode[m] == 0
    cnt = (core.episode[m].astype(np.uint64) << np.uint64(32)) | _RESET_COUNTER
    out = np.zeros((int(m.sum()), core.p.dim))
    if opt.heat_initial is not None:
        lo, hi = opt.heat_initial
        for j in range(core.p.dim):
            u = hash_uniform_ref(core.keys[m], cnt, np.uint64(HEAT_CHANNEL + j))
            out[:, j] = heat_of_load(lo + (hi - lo) * u, sp.rms_gradient)
    if opt.inter_bolus_s is not None:
        carry = heat_cooled(rms_before[m], opt.inter_bolus_s, sp.thermal_time_constant)
        out = np.where(first[:, None], out, carry)
    core.rms[m] = out


def extras(p, opt, x_est, rms, target_idx) -> np.ndarray:
    """The appended observation columns [B, n_extra] float32 (heat budget, route ahead) of
    the core parameters ``p`` with the ladder options ``opt``."""
    B = x_est.shape[0]
    d, nb = p.dim, p.n_bodies
    cols = []
    if opt.heat_obs:
        cols.append(heat_remaining(rms, p.scanner.rms_gradient))
    if opt.route_obs:
        tr = p.tree
        starts, dirs, lens, radii, div_n, div_c = tr.starts, tr.dirs, tr.lens, tr.radii, tr.div_n, tr.div_c
        l_root = float(p.scales.root_length)
        for i in range(nb):
            pe = x_est[:, i, :d]
            rel = pe[:, None, :] - starts[None]
            s_all = np.clip(np.einsum("bsd,sd->bs", rel, dirs), 0.0, lens[None])
            dist = np.linalg.norm(rel - s_all[..., None] * dirs[None], axis=2) / radii[None]
            sg = np.argmin(dist, axis=1)
            onr = p.route.on_route[target_idx, sg]
            nxt = p.route.route_next[target_idx, sg]
            nn = np.where(nxt >= 0, p.route.route_next[target_idx, np.maximum(nxt, 0)], -1)
            nx = np.maximum(nxt, 0)
            has = onr & (nxt >= 0) & (nn >= 0) & np.any(div_n[nx] != 0.0, axis=1)
            sgn = np.where(np.einsum("bd,bd->b", dirs[np.maximum(nn, 0)], div_n[nx]) > 0, 1.0, -1.0)
            cols.append(np.where(has[:, None], sgn[:, None] * div_n[nx], 0.0))
            cols.append(np.where(has, sgn * div_c[nx] / radii[nx], 0.0)[:, None])
            cols.append(np.where(has, lens[nx] / l_root, 0.0)[:, None])
    if not cols:
        return np.zeros((B, 0), dtype=np.float32)
    return np.hstack(cols).astype(np.float32)


def write_extras(core) -> None:
    """Write the appended columns into ``core.obs`` (no-op for scenarios without them): the
    core's compiled form (:meth:`mrinav.envs._core.NavigateCore.write_extras`) of
    :func:`extras`."""
    core.write_extras()


# ---------------------------------------------------------------------------------------
# A rough privileged oracle
# ---------------------------------------------------------------------------------------

_XI = np.linspace(-1.0, 1.0, 2001)
_FXI = _XI - _XI**3 / 3.0


def _area(x):
    x = np.clip(x, -1.0, 1.0)
    return x - x**3 / 3.0


def _area_inv(f):
    return np.interp(f, _FXI, _XI)


class LookaheadOracle:
    """Privileged lookahead controller for single-body scenarios (reads the true state).

    Poiseuille transit: at lateral position ξ = y/R the body moves axially at ≈ 2v̄(1 − ξ²)
    while the gradient moves it laterally at ≈ v·D, so over one segment of feasibility ratio
    ρ (:func:`mrinav.nav.body.feasibility`) the 'area' ``F(ξ) = ξ − ξ³/3`` can change by at
    most ρ/2. Backwards along the route it computes, per segment, the interval of
    segment-end positions (along the route-oriented divider normal) that lie on the route
    child's side of the divider *and* from which the next segment's interval is reachable
    (``safety`` × ρ/2); a same-side next turn leaves the interval open to the wall, an
    alternating one closes it just past the divider. Each cycle it drives the body toward
    the nearest point of its segment's interval (inset by ``margin``; proportional within
    ``gain``) and, with ``brake``, uses the axis the lateral command leaves free to push
    against the flow.

    Call as ``oracle(core) -> actions [B, dim]`` with a :class:`~mrinav.envs._core.NavigateCore`.
    """

    def __init__(self, scenario, params, safety: float = 0.8, margin: float = 0.1, gain: float = 0.1,
                 brake: float = 1.0):
        from mrinav.nav.body import feasibility

        p = self.p = params
        starts, dirs, lens, radii, vmean, children, parent, div_n, div_c = p.tree
        a = float(p.bodies.hydrodynamic_radius[0])
        nl, S = p.route.route_next.shape
        self.n = np.zeros((nl, S, p.dim))
        self.lo = np.zeros((nl, S))
        self.hi = np.zeros((nl, S))
        self.ok = np.zeros((nl, S), dtype=bool)
        for ti in range(nl):
            route = scenario.tree.route(int(p.route.leaves[ti]))
            f = feasibility(scenario.bodies[0], scenario.tree, scenario.flow, scenario.scanner, route,
                            scenario.fluid)
            reach = {j["segment"]: safety * j["ratio"] / 2.0 for j in f["junctions"]}
            nxt = None
            for k in reversed(route[:-1]):
                c = int(p.route.route_next[ti, k])
                sgn = 1.0 if dirs[c] @ div_n[k] > 0 else -1.0
                nk = sgn * div_n[k]
                lo, hi = sgn * div_c[k] / radii[k] + 0.02, (radii[k] - a) / radii[k]
                if nxt is not None:
                    lo_c, hi_c, n_c, reach_c, w_c = nxt
                    m = float(nk @ n_c) * radii[k] / radii[c]    # ξ_k → ξ_c at the junction
                    f_lo, f_hi = _area(lo_c) - reach_c, _area(hi_c) + reach_c
                    e_lo = _area_inv(f_lo) if f_lo > -2.0 / 3.0 else -1.0
                    e_hi = _area_inv(f_hi) if f_hi < 2.0 / 3.0 else 1.0
                    e_lo, e_hi = max(e_lo, -w_c), min(e_hi, w_c)
                    cand = np.linspace(lo, hi, 401)
                    ent = np.clip(m * cand, -w_c, w_c)
                    good = (ent >= e_lo - 1e-9) & (ent <= e_hi + 1e-9)
                    if good.any():
                        lo, hi = float(cand[good].min()), float(cand[good].max())
                    else:
                        lo = hi = float(cand[np.argmin(np.maximum(e_lo - ent, ent - e_hi))])
                self.n[ti, k], self.lo[ti, k], self.hi[ti, k], self.ok[ti, k] = nk, lo, hi, True
                nxt = (lo, hi, nk, reach[k], (radii[k] - a) / radii[k])
        self.margin, self.gain, self.brake = float(margin), float(gain), float(brake)

    def __call__(self, core) -> np.ndarray:
        p = self.p
        starts, dirs, lens, radii = p.tree[:4]
        seg, ti, pos = core.seg[:, 0], core.target_idx, core.pos[:, 0]
        nk = self.n[ti, seg]
        rel = pos - starts[seg]
        s = np.einsum("bd,bd->b", rel, dirs[seg])
        xi = np.einsum("bd,bd->b", rel - s[:, None] * dirs[seg], nk) / radii[seg]
        lo, hi = self.lo[ti, seg], self.hi[ti, seg]
        m = self.margin
        wide = hi - lo > 2 * m
        mid = 0.5 * (lo + hi)
        tgt = np.clip(xi, np.where(wide, lo + m, mid), np.where(wide, hi - m, mid))
        u = np.clip((tgt - xi) / self.gain, -1.0, 1.0)
        lat = u[:, None] * nk
        mx = np.max(np.abs(lat), axis=1, keepdims=True)
        lat = np.where(mx > 1e-9, lat / np.maximum(mx, 1e-12) * np.abs(u)[:, None], 0.0)
        vec = np.clip(lat - self.brake * dirs[seg], -1.0, 1.0)
        vec[~self.ok[ti, seg]] = 0.0
        return vec.astype(np.float32)
