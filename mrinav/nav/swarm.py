"""Bodies that merge and break while they are steered (the swarm model of ``Navigate-v0``).

Off in every task id that existed before it: a scenario turns it on with a
:class:`SwarmOptions` record (``Scenario.swarm``), and :class:`mrinav.envs._core.NavigateCore`
then steps a separate compiled path (:func:`mrinav.envs._core.navigate_step_swarm`); the
older path is compiled and run as before.

**Model.** A swarm is ``N`` *units* injected together: equal compact agglomerates (radius
``a_u``, saturated moment ``m_u`` along B0), each a uniformly magnetised sphere, i.e. an
exact point dipole. Units attract head to tail along B0, so what they build is a straight
chain of units along B0; a body of ``k`` units is that chain, with

- magnetic volume, solid volume, moment, buoyant mass: ``k`` × the unit's (merging adds
  them; conserved exactly, integer unit counts);
- hydrodynamic radius and drag factors along / across B0 from the rigid-body
  Rotne–Prager–Yamakawa mobility of the chain's ``k`` spheres
  (:func:`mrinav.nav.bridge.body_from_agglomerate` with ``field_direction`` = B0, i.e.
  :func:`mrinav.hydrodynamics.rigid_mobility`): one table row per ``k`` (``1 … N``),
  with its wall-factor table (:func:`mrinav.nav.dynamics.wall_table`); its validation
  against the rigid DEM chain: docs/aggregation.md §8;
- everything else — gradient force, weight, drag with wall factor, Faxén and finite Re,
  walls, junctions — is the existing body step (:func:`mrinav.nav.dynamics.advance_kernel`),
  called per environment with that environment's body rows, without pair forces
  (``Phys.dipole_cutoff`` = 0);
- the dipole pairs (point dipoles ``k m_u`` at the body centres, the existing pair law) act
  through :func:`pair_drift` after the body step (operator splitting), with adaptive steps
  that resolve the approach to contact (the head-to-tail contact force of two units is
  ~10⁴ × their gradient force).

**Merge** (during the pair drift; bodies that have not arrived or failed): two bodies merge when
their chains touch head to tail — as capsules along B0 (axis half-length ``(k − 1) a_u``,
radius ``a_u``) their distance is within ``2 a_u (1 + merge_gap)`` and their axes are within
``coaxial · a_u`` of each other across B0 (end spheres' line of centres within 30° of B0 for
``coaxial`` = 1: inside the attractive cone of 54.7°; a side-by-side contact of parallel
chains, which repel, does not merge). The merged body of ``k_i + k_j`` units sits at the
unit-weighted centroid (the centre of the joined chain), with the unit-weighted velocity,
the segment of the larger body, route progress and Kalman estimate unit-weighted (the
estimate's covariance the larger of the two, per entry). The lower slot keeps it; the other
slot is marked dead (``status`` :data:`DEAD`).

**Break** (after the pair drift, once per cycle; bodies of ≥ 2 units): the local shear rate at the body centre,
``laws.poiseuille_pipe_shear_rate(ξ, v̄ · pulse, D)`` (ξ = distance from the axis / R),
projected on B0 (``γ̇ |m̂·ê_r|``: the measured geometry has the field along the velocity
gradient; with the field along the flow chains do not break), gives the unit Mason number
``laws.mason_number(η, γ̇_eff, a_u, m_u)``; the body breaks when ``k`` exceeds
``laws.largest_stable_size(Mn, shear_law)`` (``laws.CHAIN_BREAKUP_SHEAR``: the measured
threshold of chains of spheres, which depends on Mn alone — the same at 10× the bead radius,
docs/aggregation.md §3). A wall impact: a body that reaches the wall in this cycle with mean
radial approach speed ``v_n`` loads its chain as an extensional flow of rate
``laws.impact_strain_rate(v_n, k a_u)`` and breaks when ``k`` exceeds
``largest_stable_size(Mn, extension_law, 1 + Λ/ζ(3))``. A broken chain splits at its middle
bond (``laws.chain_break_pieces``: ⌊k/2⌋ and ⌈k/2⌉, measured), the pieces placed along B0 at
their centres in the old chain, their ends just beyond the contact tolerance, with the
parent's velocity, segment, progress and Kalman state; the second piece takes the first dead slot. A unit (k = 1) does not break
in this model.

:func:`swarm_events` is the compiled kernel, :func:`swarm_events_ref` its NumPy reference
twin (the tests compare them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mrinav import laws
from mrinav.config import ConfigError
from mrinav.constants import BLOOD, Fluid
from mrinav.jit import jit_law, njit, njit_kernel_inline, refresh_cache
from mrinav.nav.body import Body
from mrinav.nav.dynamics import (BodyParams, _clamp_at, _norm, _pair_forces, _project_at, _separate, body_params,
                                   wall_table)

#: ``status`` of a dead slot (its body merged into another); 0: in the tree, 1: left the tree.
DEAD = 2
#: ``events`` codes per slot and cycle.
EVENT_NONE, EVENT_MERGED, EVENT_BROKEN = 0, 1, 2

_mason = jit_law(laws.mason_number)
_stable = jit_law(laws.largest_stable_size)
_shear_rate = jit_law(laws.poiseuille_pipe_shear_rate)
_impact_rate = jit_law(laws.impact_strain_rate)
_pieces = jit_law(laws.chain_break_pieces)
_dip_force = jit_law(laws.dipole_force_coeffs)
_stokes = jit_law(laws.stokes_drag)


@dataclass(frozen=True)
class SwarmOptions:
    """Merge and break of the navigated bodies (None on a scenario: off)."""

    merge: bool = True
    """Bodies whose chains touch head to tail merge."""
    breakup: bool = True
    """Bodies break in shear or at a wall impact above the measured threshold."""
    shear_law: tuple[float, float] = laws.CHAIN_BREAKUP_SHEAR
    """(A, b) of the shear threshold Mn_c = A k^b (``laws.CHAIN_BREAKUP_SHEAR``)."""
    extension_law: tuple[float, float] = laws.CHAIN_BREAKUP_EXTENSION
    """(A, b) of the extensional threshold (impacts; ``laws.CHAIN_BREAKUP_EXTENSION``)."""
    vdw_ratio: float = 0.0
    """Λ = F_vdW/F_dd between units (0 for agglomerates of tens of µm: Λ ∝ 1/a)."""
    merge_gap: float = 0.01
    """Contact tolerance: capsule distance ≤ 2 a_u (1 + merge_gap) [-]."""
    drift_fraction: float = 0.2
    """Pair drift: no body moves more than this fraction of a_u, and no closing pair more
    than this fraction of its gap, in one drift step [-]."""
    max_drift_steps: int = 5000
    """Drift steps per cycle at most (the rest of the cycle's pair drift is dropped)."""
    coaxial: float = 1.0
    """Head-to-tail contact: axes within coaxial · a_u across B0 [-]."""
    success_fraction: float = 0.5
    """An episode succeeds when this fraction of the injected magnetic volume arrives."""
    source: str = ""

    def __post_init__(self):
        if not 0.0 <= self.merge_gap <= 1.0:
            raise ConfigError(f"swarm.merge_gap = {self.merge_gap!r}: allowed range [0, 1]")
        if not 0.0 < self.coaxial <= 2.0:
            raise ConfigError(f"swarm.coaxial = {self.coaxial!r}: allowed range (0, 2]")
        if not 0.0 < self.success_fraction <= 1.0:
            raise ConfigError(f"swarm.success_fraction = {self.success_fraction!r}: allowed range (0, 1]")
        if not self.vdw_ratio >= 0.0:
            raise ConfigError(f"swarm.vdw_ratio = {self.vdw_ratio!r}: allowed range [0, inf)")


class SwarmParams(NamedTuple):
    """Constants of the swarm model (:func:`swarm_params`); class tables indexed by the
    unit count ``k`` (row 0 unused, a copy of row 1)."""

    n_units: int                 #: units injected (= body slots)
    unit_radius: float           #: a_u [m]
    unit_moment: float           #: m_u [A·m²]
    viscosity: float             #: η [Pa·s]
    merge: bool
    breakup: bool
    shear_a: float               #: A of the shear law
    shear_b: float               #: b of the shear law
    ext_a: float                 #: A of the extension law
    ext_b: float                 #: b of the extension law
    cohesion: float              #: 1 + Λ/ζ(3) [-]
    contact: float               #: 2 a_u (1 + merge_gap) [m]
    coaxial: float               #: coaxial · a_u [m]
    dipole_cutoff: float         #: pair distance beyond which dipole forces are skipped [m]
    drift_fraction: float        #: largest move per drift step, of a gap or of a_u [-]
    max_drift_steps: int         #: drift steps per cycle at most
    k_radius: np.ndarray         #: [N+1] a_h(k) [m]
    k_moment: np.ndarray         #: [N+1] k m_u [A·m²]
    k_buoyant: np.ndarray        #: [N+1] V_s(ρ_s − ρ_f) [kg]
    k_mass: np.ndarray           #: [N+1] effective mass [kg]
    k_along: np.ndarray          #: [N+1] drag factor along B0 [-]
    k_across: np.ndarray         #: [N+1] drag factor across B0 [-]
    k_wtab: np.ndarray           #: [N+1, S, WALL_TABLE_N, 2] wall-factor tables


class SwarmState(NamedTuple):
    """Per-environment body rows and event records of ``B`` environments, ``nb`` slots."""

    units: np.ndarray            #: [B, nb] int64 units per slot (0: dead)
    radius: np.ndarray           #: [B, nb] a_h [m]
    moment: np.ndarray           #: [B, nb] [A·m²]
    buoyant: np.ndarray          #: [B, nb] [kg]
    mass: np.ndarray             #: [B, nb] [kg]
    along: np.ndarray            #: [B, nb] [-]
    across: np.ndarray           #: [B, nb] [-]
    wtab: np.ndarray             #: [B, nb, S, WALL_TABLE_N, 2]
    events: np.ndarray           #: [B, nb] int64 this cycle's event per slot
    rho0: np.ndarray             #: [B, nb] distance from the axis at the cycle start [m]
    merges: np.ndarray           #: [B] int64 merges in the episode
    breaks: np.ndarray           #: [B] int64 breaks in the episode
    delivered: np.ndarray        #: [B] fraction of the injected units arrived
    lost: np.ndarray             #: [B] fraction in wrong branches / out of the tree


def chain_body(k: int, unit: Body, name: str | None = None) -> Body:
    """The body of a straight chain of ``k`` units along B0: ``k`` × the unit's volumes and
    moment, the rigid chain's RPY radius and drag factors about B0
    (:func:`mrinav.nav.bridge.body_from_agglomerate`)."""
    from mrinav.nav.bridge import body_from_agglomerate

    a = unit.hydrodynamic_radius
    if k == 1:
        return unit
    p = np.zeros((k, 3))
    p[:, 2] = (np.arange(k) - 0.5 * (k - 1)) * 2.0 * a
    b = body_from_agglomerate(p, np.full(k, a), np.full(k, unit.magnetic_volume), name=name or f"chain_{k}",
                              hydrodynamics="rpy", field_direction=[0.0, 0.0, 1.0])
    return Body(name=b.name, n_particles=k * unit.n_particles, hydrodynamic_radius=b.hydrodynamic_radius,
                solid_volume=k * unit.solid_volume, magnetic_volume=k * unit.magnetic_volume,
                particle_density=unit.particle_density, saturation_magnetization=unit.saturation_magnetization,
                drag_along_field=b.drag_along_field, drag_across_field=b.drag_across_field,
                source=f"chain of {k} x {unit.name} along B0, rigid-body RPY mobility (mrinav.nav.bridge)")


def chain_bodies(unit: Body, n: int) -> list[Body]:
    """:func:`chain_body` for ``k = 1 … n``."""
    return [chain_body(k, unit) for k in range(1, n + 1)]


def swarm_params(options: SwarmOptions, unit: Body, n_units: int, radii: np.ndarray, viscosity: float,
                 fluid: Fluid = BLOOD, bodies: list[Body] | None = None, dipole_cutoff: float = np.inf) -> SwarmParams:
    """The :class:`SwarmParams` of ``n_units`` units ``unit`` in a tree with segment radii
    ``radii`` [m] (``bodies``: the chain bodies, :func:`chain_bodies`, if already built;
    ``dipole_cutoff`` [m]: the plan's, :func:`mrinav.nav.dynamics.motion_plan` of the chains)."""
    bodies = chain_bodies(unit, n_units) if bodies is None else bodies
    bp = body_params([bodies[0]] + list(bodies), fluid)
    wt = wall_table(bp.hydrodynamic_radius, radii)
    a_u = float(unit.hydrodynamic_radius)
    return SwarmParams(
        n_units=int(n_units), unit_radius=a_u, unit_moment=float(unit.moment), viscosity=float(viscosity),
        merge=bool(options.merge), breakup=bool(options.breakup),
        shear_a=float(options.shear_law[0]), shear_b=float(options.shear_law[1]),
        ext_a=float(options.extension_law[0]), ext_b=float(options.extension_law[1]),
        cohesion=1.0 + float(options.vdw_ratio) / laws.ZETA3, contact=2.0 * a_u * (1.0 + float(options.merge_gap)),
        coaxial=float(options.coaxial) * a_u, dipole_cutoff=float(dipole_cutoff),
        drift_fraction=float(options.drift_fraction), max_drift_steps=int(options.max_drift_steps), k_radius=bp.hydrodynamic_radius, k_moment=bp.moment,
        k_buoyant=bp.buoyant_mass, k_mass=bp.effective_mass, k_along=bp.drag_along_field,
        k_across=bp.drag_across_field, k_wtab=wt)


def new_swarm_state(num_envs: int, n_bodies: int, n_segments: int, table_n: int) -> SwarmState:
    """Zeroed :class:`SwarmState` arrays."""
    B, nb = int(num_envs), int(n_bodies)
    f = lambda: np.zeros((B, nb))  # noqa: E731
    return SwarmState(units=np.zeros((B, nb), dtype=np.int64), radius=f(), moment=f(), buoyant=f(), mass=f(),
                      along=f(), across=f(), wtab=np.zeros((B, nb, int(n_segments), int(table_n), 2)),
                      events=np.zeros((B, nb), dtype=np.int64), rho0=f(), merges=np.zeros(B, dtype=np.int64),
                      breaks=np.zeros(B, dtype=np.int64), delivered=np.zeros(B), lost=np.zeros(B))


@njit
def env_bodies(ss: SwarmState, b: int) -> BodyParams:
    """The :class:`~mrinav.nav.dynamics.BodyParams` of environment ``b`` (views of its rows)."""
    return BodyParams(hydrodynamic_radius=ss.radius[b], moment=ss.moment[b], buoyant_mass=ss.buoyant[b],
                      effective_mass=ss.mass[b], drag_along_field=ss.along[b], drag_across_field=ss.across[b])


# ---------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------


@njit
def set_class(b, i, k, sw, ss):
    """Slot ``[b, i]`` holds a body of ``k`` units: its rows from the class tables."""
    ss.units[b, i] = k
    ss.radius[b, i] = sw.k_radius[k]
    ss.moment[b, i] = sw.k_moment[k]
    ss.buoyant[b, i] = sw.k_buoyant[k]
    ss.mass[b, i] = sw.k_mass[k]
    ss.along[b, i] = sw.k_along[k]
    ss.across[b, i] = sw.k_across[k]
    ss.wtab[b, i] = sw.k_wtab[k]


@njit
def swarm_reset(mask, sw, ss):
    """Every slot one unit, no events, counters zero (environments in ``mask``)."""
    for b in range(ss.units.shape[0]):
        if not mask[b]:
            continue
        for i in range(ss.units.shape[1]):
            set_class(b, i, 1, sw, ss)
            ss.events[b, i] = 0
            ss.rho0[b, i] = 0.0
        ss.merges[b] = 0
        ss.breaks[b] = 0
        ss.delivered[b] = 0.0
        ss.lost[b] = 0.0


@njit_kernel_inline
def radial_distance(pos, b, i, sg, starts, dirs, radial):
    """Distance of body ``[b, i]`` from the axis of segment ``sg`` [m] (its radial offset
    written into the scratch ``radial [dim]``)."""
    _project_at(pos, b, i, sg, starts, dirs, radial)
    return _norm(radial)


@njit
def record_rho0(b, state, tree, ss):
    """Distance of every live body of environment ``b`` from its axis at the cycle start [m]."""
    radial = np.empty(state.pos.shape[2])
    for i in range(state.pos.shape[1]):
        ss.rho0[b, i] = radial_distance(state.pos, b, i, state.seg[b, i], tree.starts, tree.dirs, radial)


@njit
def _merge_pair(b, i, j, sw, state, ss):
    """Merge slot ``j`` into slot ``i`` (environment ``b``)."""
    pos, vel, seg = state.pos, state.vel, state.seg
    ki, kj = ss.units[b, i], ss.units[b, j]
    wi, wj = ki / (ki + kj), kj / (ki + kj)
    for k in range(pos.shape[2]):
        pos[b, i, k] = wi * pos[b, i, k] + wj * pos[b, j, k]
        vel[b, i, k] = wi * vel[b, i, k] + wj * vel[b, j, k]
    if kj > ki:
        seg[b, i] = seg[b, j]
    state.progress[b, i] = wi * state.progress[b, i] + wj * state.progress[b, j]
    n = state.x_est.shape[2]
    for k in range(n):
        state.x_est[b, i, k] = wi * state.x_est[b, i, k] + wj * state.x_est[b, j, k]
        state.x_lag[b, i, k] = wi * state.x_lag[b, i, k] + wj * state.x_lag[b, j, k]
        for m in range(n):
            state.P_est[b, i, k, m] = max(state.P_est[b, i, k, m], state.P_est[b, j, k, m])
            state.P_lag[b, i, k, m] = max(state.P_lag[b, i, k, m], state.P_lag[b, j, k, m])
    set_class(b, i, ki + kj, sw, ss)
    ss.units[b, j] = 0
    state.status[b, j] = DEAD
    for k in range(pos.shape[2]):
        vel[b, j, k] = 0.0
    ss.events[b, i] = EVENT_MERGED
    ss.events[b, j] = EVENT_NONE
    ss.merges[b] += 1


@njit_kernel_inline
def _clamp_body(b, i, state, tree, a, radial):
    """Keep body ``[b, i]`` (radius ``a`` [m]) inside the lumen of its segment (the body
    step's clamp, :func:`mrinav.nav.dynamics._clamp_at`, without inertia; ``radial [dim]``:
    scratch)."""
    _clamp_at(state.pos, state.vel, b, i, state.seg[b, i], a, tree.starts, tree.dirs, tree.radii, False, radial)


@njit
def _break_body(b, i, sw, state, ss, mdir, tree, radial):
    """Split slot ``i`` at its middle bond; the second piece takes the first dead slot
    (there is one: live bodies hold ≥ 1 unit each, slots = units). ``radial [dim]``: scratch."""
    nb, dim = state.pos.shape[1], state.pos.shape[2]
    j = -1
    for jj in range(nb):
        if state.status[b, jj] == DEAD:
            j = jj
            break
    if j < 0:
        return
    k = ss.units[b, i]
    k1, k2 = _pieces(k)
    a = sw.unit_radius
    # piece centres in the old chain, ± along B0, their ends apart by twice the contact
    # tolerance plus 1 % of a unit radius (so that they do not touch again at once)
    half = (sw.contact - 2.0 * a) + 0.01 * a
    d1 = -(k2 * a + half)
    d2 = k1 * a + half
    for kk in range(dim):
        c = state.pos[b, i, kk]
        state.pos[b, j, kk] = c + d2 * mdir[kk]
        state.pos[b, i, kk] = c + d1 * mdir[kk]
        state.vel[b, j, kk] = state.vel[b, i, kk]
    state.seg[b, j] = state.seg[b, i]
    state.status[b, j] = 0
    state.decided[b, j] = 0
    state.progress[b, j] = state.progress[b, i]
    state.x_est[b, j] = state.x_est[b, i]
    state.P_est[b, j] = state.P_est[b, i]
    state.x_lag[b, j] = state.x_lag[b, i]
    state.P_lag[b, j] = state.P_lag[b, i]
    state.zbuf[b, j] = state.zbuf[b, i]
    state.okbuf[b, j] = state.okbuf[b, i]
    state.ubuf[b, j] = state.ubuf[b, i]
    set_class(b, i, k1, sw, ss)
    set_class(b, j, k2, sw, ss)
    _clamp_body(b, i, state, tree, sw.k_radius[k1], radial)
    _clamp_body(b, j, state, tree, sw.k_radius[k2], radial)
    ss.events[b, i] = EVENT_BROKEN
    ss.events[b, j] = EVENT_BROKEN
    ss.breaks[b] += 1


@njit
def break_criterion(k, rho, rho0, radius, vmean_pulsed, mdir_radial, sw, a_h, at_wall, tr):
    """Whether a body of ``k`` units breaks: (shear, impact) flags. ``rho``, ``rho0``:
    distance from the axis now and at the cycle start [m]; ``radius``: lumen R [m];
    ``mdir_radial``: |m̂·ê_r|; ``at_wall``: the body touches the wall; ``tr``: cycle [s]."""
    gam = _shear_rate(rho / radius, vmean_pulsed, 2.0 * radius) * mdir_radial
    mn = _mason(sw.viscosity, gam, sw.unit_radius, sw.unit_moment)
    shear = mn > 0.0 and k > _stable(mn, (sw.shear_a, sw.shear_b), 1.0)
    impact = False
    if at_wall and rho > rho0:
        eps = _impact_rate((rho - rho0) / tr, k * sw.unit_radius)
        mi = _mason(sw.viscosity, eps, sw.unit_radius, sw.unit_moment)
        impact = mi > 0.0 and k > _stable(mi, (sw.ext_a, sw.ext_b), sw.cohesion)
    return shear, impact


@njit
def _capsule(b, i, j, sw, pos, mdir, ss):
    """Distance of the chains' axis segments (capsules along B0) of slots ``i``, ``j`` [m]
    and the offset of their axes across B0 [m]."""
    dim = pos.shape[2]
    dm = 0.0
    d2 = 0.0
    for k in range(dim):
        d = pos[b, i, k] - pos[b, j, k]
        dm += d * mdir[k]
        d2 += d * d
    perp = math.sqrt(max(d2 - dm * dm, 0.0))
    a = sw.unit_radius
    ax = max(abs(dm) - (ss.units[b, i] - 1) * a - (ss.units[b, j] - 1) * a, 0.0)
    return math.sqrt(ax * ax + perp * perp), perp


@njit
def _merge_all(b, sw, tree, mdir, state, ss, radial):
    """Merge every touching pair of undecided live bodies of environment ``b`` (repeated
    until none is left; ``radial [dim]``: scratch)."""
    nb = state.pos.shape[1]
    status, decided = state.status, state.decided
    changed = True
    while changed:
        changed = False
        for i in range(nb):
            if status[b, i] != 0 or decided[b, i] != 0:
                continue
            for j in range(i + 1, nb):
                if status[b, j] != 0 or decided[b, j] != 0:
                    continue
                dist, perp = _capsule(b, i, j, sw, state.pos, mdir, ss)
                if perp <= sw.coaxial and dist <= sw.contact:
                    _merge_pair(b, i, j, sw, state, ss)
                    _clamp_body(b, i, state, tree, ss.radius[b, i], radial)
                    changed = True


@njit_kernel_inline
def _any_force(f):
    """Whether any entry of ``f`` is nonzero (or NaN)."""
    for i in range(f.shape[0]):
        for k in range(f.shape[1]):
            if f[i, k] != 0.0:
                return True
    return False


@njit_kernel_inline
def _distance(pos, b, i, j):
    """Centre distance of bodies ``[b, i]`` and ``[b, j]`` [m]."""
    r2 = 0.0
    for k in range(pos.shape[2]):
        d = pos[b, i, k] - pos[b, j, k]
        r2 += d * d
    return math.sqrt(r2)


@njit_kernel_inline
def _any_pair(pos, status, b, cutoff):
    """Whether two bodies of environment ``b`` in the tree are apart by more than 0 and
    less than ``cutoff`` [m] (the pairs :func:`mrinav.nav.dynamics._pair_forces` sums)."""
    nb = pos.shape[1]
    for i in range(nb):
        for j in range(i + 1, nb):
            if status[b, i] == 0 and status[b, j] == 0:
                r = _distance(pos, b, i, j)
                if not (r >= cutoff or r <= 0.0):
                    return True
    return False


@njit
def pair_drift(b, tr, sw, tree, phys, mdir, state, ss, f, v):
    """The dipole–dipole drift of the bodies of environment ``b`` over one cycle ``tr`` [s],
    with the merges it brings (operator splitting: the body step runs without pair forces,
    ``Phys.dipole_cutoff`` = 0, and this adds their overdamped drift). Adaptive steps: no
    body moves more than ``drift_fraction · a_u`` and no closing pair more than
    ``drift_fraction`` of its gap per step (the head-to-tail contact force of two units is
    ~10⁴ × their gradient force: a fixed step would fling them through each other). Drag:
    ``6πη a_h k / W`` with the drag factors along/across B0 and the KDF wall factor at the
    table's lowest Re (the Stokes limit). Overlapping bodies are pushed apart as in the body
    step and kept in the lumen; touching chains merge (:func:`_merge_all`). ``f``, ``v``:
    scratch [nb, dim]. The pair forces and the overlap push are the body step's
    (:func:`mrinav.nav.dynamics._pair_forces`, :func:`mrinav.nav.dynamics._separate`) on
    this environment's body rows. Returns the number of drift steps."""
    pos, status = state.pos, state.status
    seg = state.seg
    nb, dim = pos.shape[1], pos.shape[2]
    radial = np.empty(dim)
    bodies = env_bodies(ss, b)     # views of the rows: merges update them in place
    a_u = sw.unit_radius
    frac = sw.drift_fraction
    t = 0.0
    n = 0
    while t < tr and n < sw.max_drift_steps:
        n += 1
        for i in range(nb):
            for k in range(dim):
                f[i, k] = 0.0
                v[i, k] = 0.0
        _pair_forces(pos, status, b, bodies, mdir, sw.dipole_cutoff, f)
        if not _any_force(f) and not _any_pair(pos, status, b, sw.dipole_cutoff):
            break
        dt = tr - t
        for i in range(nb):
            if status[b, i] != 0:
                continue
            c = _stokes(1.0, ss.radius[b, i], phys.viscosity)
            if phys.wall:
                c = c / ss.wtab[b, i, seg[b, i], 0, 0]
            fm = 0.0
            for k in range(dim):
                fm += f[i, k] * mdir[k]
            sp2 = 0.0
            for k in range(dim):
                v[i, k] = (fm * mdir[k] / ss.along[b, i] + (f[i, k] - fm * mdir[k]) / ss.across[b, i]) / c
                sp2 += v[i, k] * v[i, k]
            sp = math.sqrt(sp2)
            if sp > 0.0:
                dt = min(dt, frac * a_u / sp)
        for i in range(nb):
            if status[b, i] != 0:
                continue
            for j in range(i + 1, nb):
                if status[b, j] != 0:
                    continue
                r = _distance(pos, b, i, j)
                cl = 0.0
                for k in range(dim):
                    cl -= (v[i, k] - v[j, k]) * (pos[b, i, k] - pos[b, j, k])
                if r <= 0.0 or cl <= 0.0:
                    continue
                cl = cl / r
                dist, perp = _capsule(b, i, j, sw, pos, mdir, ss)
                gap = min(r - ss.radius[b, i] - ss.radius[b, j], dist - 2.0 * a_u)
                if gap > 0.0:
                    dt = min(dt, frac * gap / cl)
        for i in range(nb):
            if status[b, i] != 0:
                continue
            for k in range(dim):
                pos[b, i, k] += v[i, k] * dt
        _separate(pos, status, b, bodies)
        for i in range(nb):
            if status[b, i] == 0:
                _clamp_body(b, i, state, tree, ss.radius[b, i], radial)
        t += dt
        if sw.merge:
            _merge_all(b, sw, tree, mdir, state, ss, radial)
    return n


@njit
def swarm_events(b, tr, pulse, sw, tree, phys, mdir, state, ss, f, v):
    """The cycle's pair drift and merges (:func:`pair_drift`), then the breaks, of
    environment ``b`` (module docstring). ``tr``: the cycle [s]; ``pulse``: the pulsatile
    factor of the mean flow at the cycle end; ``f``, ``v``: scratch [nb, dim]."""
    nb, dim = state.pos.shape[1], state.pos.shape[2]
    status, decided, seg, pos = state.status, state.decided, state.seg, state.pos
    starts, dirs, radii, vmean = tree.starts, tree.dirs, tree.radii, tree.vmean
    radial = np.empty(dim)
    for i in range(nb):
        ss.events[b, i] = EVENT_NONE
    pair_drift(b, tr, sw, tree, phys, mdir, state, ss, f, v)
    if sw.breakup:
        for i in range(nb):
            k = ss.units[b, i]
            if status[b, i] != 0 or decided[b, i] != 0 or k < 2 or ss.events[b, i] == EVENT_BROKEN:
                continue
            sg = seg[b, i]
            R = radii[sg]
            rho = radial_distance(pos, b, i, sg, starts, dirs, radial)
            mr = 0.0
            for kk in range(dim):
                mr += radial[kk] * mdir[kk]
            mrad = abs(mr) / rho if rho > 0.0 else 0.0
            a_h = ss.radius[b, i]
            at_wall = rho >= (R - a_h) * (1.0 - 1e-9)
            shear, impact = break_criterion(k, rho, ss.rho0[b, i], R, vmean[sg] * pulse, mrad, sw, a_h, at_wall,
                                            tr)
            if shear or impact:
                _break_body(b, i, sw, state, ss, mdir, tree, radial)


# ---------------------------------------------------------------------------------------
# NumPy reference twin (scalar Python, the kernels' operations in their order)
# ---------------------------------------------------------------------------------------


def swarm_events_ref(st: dict, b: int, tr: float, pulse: float, sw: SwarmParams, tree, phys, mdir) -> int:
    """NumPy reference of :func:`swarm_events` on a dict of state arrays ``st`` (the
    :class:`~mrinav.envs._core.CoreState` and :class:`SwarmState` names, swarm ones
    prefixed ``sw_``), in place, for environment ``b``. Returns the drift steps."""
    pos, vel, seg, status, decided = st["pos"], st["vel"], st["seg"], st["status"], st["decided"]
    units, rad, mom = st["sw_units"], st["sw_radius"], st["sw_moment"]
    nb, dim = pos.shape[1], pos.shape[2]
    a = sw.unit_radius
    md = [float(x) for x in mdir]

    def setk(i, k):
        units[b, i] = k
        for name, tab in (("radius", sw.k_radius), ("moment", sw.k_moment), ("buoyant", sw.k_buoyant),
                          ("mass", sw.k_mass), ("along", sw.k_along), ("across", sw.k_across)):
            st["sw_" + name][b, i] = tab[k]
        st["sw_wtab"][b, i] = sw.k_wtab[k]

    def clamp(i, a_h):
        sg = seg[b, i]
        s = 0.0
        for k in range(dim):
            s += (pos[b, i, k] - tree.starts[sg, k]) * tree.dirs[sg, k]
        r2 = 0.0
        for k in range(dim):
            d = pos[b, i, k] - tree.starts[sg, k] - s * tree.dirs[sg, k]
            r2 += d * d
        rn = math.sqrt(r2)
        lim = max(tree.radii[sg] - a_h, 0.0)
        if rn > lim:
            fct = lim / rn
            for k in range(dim):
                d = pos[b, i, k] - tree.starts[sg, k] - s * tree.dirs[sg, k]
                pos[b, i, k] = tree.starts[sg, k] + s * tree.dirs[sg, k] + d * fct

    def capsule(i, j):
        dm, d2 = 0.0, 0.0
        for k in range(dim):
            d = pos[b, i, k] - pos[b, j, k]
            dm += d * md[k]
            d2 += d * d
        perp = math.sqrt(max(d2 - dm * dm, 0.0))
        ax = max(abs(dm) - (units[b, i] - 1) * a - (units[b, j] - 1) * a, 0.0)
        return math.sqrt(ax * ax + perp * perp), perp

    def merge(i, j):
        ki, kj = int(units[b, i]), int(units[b, j])
        wi, wj = ki / (ki + kj), kj / (ki + kj)
        for k in range(dim):
            pos[b, i, k] = wi * pos[b, i, k] + wj * pos[b, j, k]
            vel[b, i, k] = wi * vel[b, i, k] + wj * vel[b, j, k]
        if kj > ki:
            seg[b, i] = seg[b, j]
        st["progress"][b, i] = wi * st["progress"][b, i] + wj * st["progress"][b, j]
        for name in ("x_est", "x_lag"):
            st[name][b, i] = wi * st[name][b, i] + wj * st[name][b, j]
        for name in ("P_est", "P_lag"):
            st[name][b, i] = np.maximum(st[name][b, i], st[name][b, j])
        setk(i, ki + kj)
        units[b, j] = 0
        status[b, j] = DEAD
        vel[b, j] = 0.0
        st["sw_events"][b, i] = EVENT_MERGED
        st["sw_events"][b, j] = EVENT_NONE
        st["sw_merges"][b] += 1
        clamp(i, rad[b, i])

    def merge_all():
        changed = True
        while changed:
            changed = False
            for i in range(nb):
                if status[b, i] != 0 or decided[b, i] != 0:
                    continue
                for j in range(i + 1, nb):
                    if status[b, j] != 0 or decided[b, j] != 0:
                        continue
                    dist, perp = capsule(i, j)
                    if perp <= sw.coaxial and dist <= sw.contact:
                        merge(i, j)
                        changed = True

    st["sw_events"][b] = EVENT_NONE
    # pair drift with merges
    t, n = 0.0, 0
    while t < tr and n < sw.max_drift_steps:
        n += 1
        f = np.zeros((nb, dim))
        v = np.zeros((nb, dim))
        pairs = False
        for i in range(nb):
            for j in range(i + 1, nb):
                if status[b, i] != 0 or status[b, j] != 0:
                    continue
                d = [pos[b, i, k] - pos[b, j, k] for k in range(dim)]
                r = math.sqrt(sum_sq(d))
                if r >= sw.dipole_cutoff or r <= 0.0:
                    continue
                pairs = True
                rc = max(r, rad[b, i] + rad[b, j])
                mi, mj = float(mom[b, i]), float(mom[b, j])
                mi_r = mj_r = 0.0
                for k in range(dim):
                    rh = d[k] / r
                    mi_r += mi * md[k] * rh
                    mj_r += mj * md[k] * rh
                c_mj, c_mi, c_r = laws.dipole_force_coeffs(rc, mi_r, mj_r, mi * mj)
                for k in range(dim):
                    fk = c_mj * mj * md[k] + c_mi * mi * md[k] + c_r * (d[k] / r)
                    f[i, k] += fk
                    f[j, k] -= fk
        if not pairs:
            break
        dt = tr - t
        for i in range(nb):
            if status[b, i] != 0:
                continue
            c = laws.stokes_drag(1.0, rad[b, i], phys.viscosity)
            if phys.wall:
                c = c / st["sw_wtab"][b, i, seg[b, i], 0, 0]
            fm = 0.0
            for k in range(dim):
                fm += f[i, k] * md[k]
            for k in range(dim):
                v[i, k] = (fm * md[k] / st["sw_along"][b, i] + (f[i, k] - fm * md[k]) / st["sw_across"][b, i]) / c
            sp = math.sqrt(sum_sq(v[i]))
            if sp > 0.0:
                dt = min(dt, sw.drift_fraction * a / sp)
        for i in range(nb):
            for j in range(i + 1, nb):
                if status[b, i] != 0 or status[b, j] != 0:
                    continue
                r2, cl = 0.0, 0.0
                for k in range(dim):
                    d = pos[b, i, k] - pos[b, j, k]
                    r2 += d * d
                    cl -= (v[i, k] - v[j, k]) * d
                r = math.sqrt(r2)
                if r <= 0.0 or cl <= 0.0:
                    continue
                cl = cl / r
                dist, _ = capsule(i, j)
                gap = min(r - rad[b, i] - rad[b, j], dist - 2.0 * a)
                if gap > 0.0:
                    dt = min(dt, sw.drift_fraction * gap / cl)
        for i in range(nb):
            if status[b, i] == 0:
                for k in range(dim):
                    pos[b, i, k] += v[i, k] * dt
        for i in range(nb):
            for j in range(i + 1, nb):
                if status[b, i] != 0 or status[b, j] != 0:
                    continue
                r2 = 0.0
                for k in range(dim):
                    d = pos[b, i, k] - pos[b, j, k]
                    r2 += d * d
                r = math.sqrt(r2)
                gap = rad[b, i] + rad[b, j] - r
                if gap > 0.0 and r > 0.0:
                    for k in range(dim):
                        d = 0.5 * gap * (pos[b, i, k] - pos[b, j, k]) / r
                        pos[b, i, k] += d
                        pos[b, j, k] -= d
        for i in range(nb):
            if status[b, i] == 0:
                clamp(i, rad[b, i])
        t += dt
        if sw.merge:
            merge_all()
    steps = n
    if not sw.breakup:
        return steps
    for i in range(nb):
        k = int(units[b, i])
        if status[b, i] != 0 or decided[b, i] != 0 or k < 2 or st["sw_events"][b, i] == EVENT_BROKEN:
            continue
        sg = seg[b, i]
        R = tree.radii[sg]
        s = 0.0
        for kk in range(dim):
            s += (pos[b, i, kk] - tree.starts[sg, kk]) * tree.dirs[sg, kk]
        r2, mr = 0.0, 0.0
        for kk in range(dim):
            d = pos[b, i, kk] - tree.starts[sg, kk] - s * tree.dirs[sg, kk]
            r2 += d * d
            mr += d * md[kk]
        rho = math.sqrt(r2)
        mrad = abs(mr) / rho if rho > 0 else 0.0
        a_h = rad[b, i]
        gam = laws.poiseuille_pipe_shear_rate(rho / R, tree.vmean[sg] * pulse, 2.0 * R) * mrad
        mn = laws.mason_number(sw.viscosity, gam, a, sw.unit_moment)
        brk = mn > 0 and k > laws.largest_stable_size(mn, (sw.shear_a, sw.shear_b), 1.0)
        rho0 = st["sw_rho0"][b, i]
        if rho >= (R - a_h) * (1.0 - 1e-9) and rho > rho0:
            eps = laws.impact_strain_rate((rho - rho0) / tr, k * a)
            mi = laws.mason_number(sw.viscosity, eps, a, sw.unit_moment)
            brk = brk or (mi > 0 and k > laws.largest_stable_size(mi, (sw.ext_a, sw.ext_b), sw.cohesion))
        if not brk:
            continue
        dead = np.flatnonzero(status[b] == DEAD)
        if dead.size == 0:
            continue
        j = int(dead[0])
        k1, k2 = laws.chain_break_pieces(k)
        half = (sw.contact - 2.0 * a) + 0.01 * a
        d1 = -(k2 * a + half)
        d2 = k1 * a + half
        for kk in range(dim):
            c = pos[b, i, kk]
            pos[b, j, kk] = c + d2 * md[kk]
            pos[b, i, kk] = c + d1 * md[kk]
            vel[b, j, kk] = vel[b, i, kk]
        seg[b, j] = seg[b, i]
        status[b, j] = 0
        decided[b, j] = 0
        st["progress"][b, j] = st["progress"][b, i]
        for name in ("x_est", "P_est", "x_lag", "P_lag", "zbuf", "okbuf", "ubuf"):
            st[name][b, j] = st[name][b, i]
        setk(i, k1)
        setk(j, k2)
        clamp(i, sw.k_radius[k1])
        clamp(j, sw.k_radius[k2])
        st["sw_events"][b, i] = EVENT_BROKEN
        st["sw_events"][b, j] = EVENT_BROKEN
        st["sw_breaks"][b] += 1
    return steps


def sum_sq(x) -> float:
    """Σ x_k² in index order (as the kernels sum)."""
    s = 0.0
    for xk in x:
        s += xk * xk
    return s


refresh_cache(globals(), ("mrinav.laws", "mrinav.jit", "mrinav.nav.dynamics"))
