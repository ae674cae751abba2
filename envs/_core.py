"""The batched navigation core shared by the single and the vector environment.

:class:`NavigateCore` holds the state of ``B`` environments as arrays and advances all of
them with one compiled call per step: :func:`navigate_step` (the v0 motion),
:func:`navigate_step_v1` (the v1 motion) or :func:`navigate_step_swarm` (bodies that merge
and break), one function per core path. Each runs the same phases, the shared ones as
common kernels: scanner limits and the cycle's measurement (:func:`_step_inputs`:
:func:`mrinav.nav.scanner.gradient_pulses`, :func:`mrinav.nav.tracking.measure_one`), the
path's body motion, the Kalman filter and the cycle counters (:func:`_step_filter`), route
progress and reward, the observations (:func:`_observe_batch`), then the task ladder's
appended columns and the history rows (:func:`_step_tail`). The single environment is this
core at ``B = 1``; the vector environment is the same core at ``B = num_envs`` — there is one
physics implementation. :func:`navigate_step_parallel` and :func:`navigate_step_v1_parallel`
run the same step on chunks of environments in a ``prange`` (identical results).

Random numbers: every environment has a 64-bit ``key`` (drawn from its ``np_random`` when
it is seeded) and an episode counter; reset draws (start offsets, random targets) and
per-cycle draws (measurement noise, dropouts) are counter-based hashes of
``(key, episode, cycle, channel)``, so an environment's episodes do not depend on the
batch it runs in.

:func:`navigate_step_ref` is the NumPy reference of the step (the tests compare it with the
kernel); it is built from the modules' reference twins and :mod:`mrinav.nav.vessels` queries.

Kernel arguments are named records (named tuples): the constants of a scenario are one
:class:`CoreParams` (itself made of the modules' records: :class:`~mrinav.nav.vessels.TreeArrays`,
:class:`~mrinav.nav.dynamics.BodyParams`, :class:`~mrinav.nav.dynamics.Phys`,
:class:`~mrinav.nav.scanner.ScannerParams`, :class:`~mrinav.nav.scanner.Cycle`,
:class:`~mrinav.nav.tracking.KFModel`, :class:`~mrinav.nav.tracking.KFIso`,
:class:`~mrinav.nav.tracking.MeasurementNoise`, :class:`~mrinav.nav.tracking.Prior`, and
:class:`Route`, :class:`Start`, :class:`Scales` here), the batch state is one
:class:`CoreState`, the step's work arrays one :class:`Scratch` and what it writes besides
the state one :class:`StepOptions`, so the step is ``navigate_step(actions, params, state,
scratch, opts)``. A kernel reads ``p.tree.radii`` or ``p.phys.viscosity``: numba compiles a
field read of a named tuple to the value itself (no lookup, no reference count), so the
records cost nothing inside the compiled code; the hot kernels bind the arrays they use to
locals at entry, by name.

At the Python boundary they would cost: numba's dispatcher types every argument on every
call, and the fingerprint of a named tuple includes its field names (≈ 0.3 µs per field
against ≈ 0.1 µs for a bare array argument, measured), which at ≈ 60 fields would add
several µs to a single-environment step. :class:`NavigateCore` therefore calls the compiled
step through :class:`mrinav.jit.Bound`: the overload for its (fixed) argument objects is
resolved once, then its entry point is called directly. What remains is the unboxing of
the arguments' arrays, several times cheaper in an entry compiled without numba's
reference counting (:data:`mrinav.jit.njit_kernel`), which the v0 and v1 steps are: they
allocate nothing (their scratch is the core's :class:`Scratch`). This is why the core's
params, state arrays, scratch and the action/mask buffers are fixed objects for the core's
lifetime (assigning another array to a state attribute raises; write into it instead).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from mrinav.nav import vessels
from mrinav.nav.dynamics import BodyParams, Phys, _pulse_factor, advance_cycle_ref, advance_kernel
from mrinav.nav.dynamics_v1 import _NWORK as V1_NWORK
from mrinav.nav.dynamics_v1 import Integrator, JunctionArrays, advance_cycle_v1_ref, advance_kernel_v1
from mrinav.nav.swarm import (DEAD, env_bodies, record_rho0, swarm_events, swarm_events_ref, swarm_reset)
from mrinav.jit import Bound, jit_law, njit, njit_kernel, njit_kernel_inline, pjit_nav, refresh_cache
from mrinav.nav.scanner import (Cycle, ScannerParams, gradient_pulses, gradient_pulses_ref, heat_cooled, heat_of_load,
                                heat_remaining)
from .ladder import HEAT_CHANNEL, PHASE_CHANNEL, draw_body_sizes, extras as ladder_extras
from .layout import ObservationLayout
from mrinav.nav.tracking import (KFIso, KFModel, MeasurementNoise, Prior, hash_uniform, hash_uniform_ref, imaged,
                                 imaged_kernel, measure_one, measure_ref, tracker_batch_iso, tracker_step_ref)

#: Reward weights: success/wrong-branch bonus per body, effort penalty per mean a².
TERMINAL_REWARD = 10.0
EFFORT_WEIGHT = 0.01
#: Reset-draw channel base and the cycle-counter value reserved for reset draws.
RESET_COUNTER = np.uint64(0xFFFFFFFF)
#: Observations are clipped to ±OBS_BOUND (the observation space's bounds).
OBS_BOUND = 100.0


def obs_size(dim: int, n_bodies: int, privileged: bool, ladder=None, swarm=None) -> int:
    """Length of the observation vector (:attr:`mrinav.envs.layout.ObservationLayout.size`);
    ``ladder``: the scenario's :class:`~mrinav.envs.ladder.LadderOptions` (its columns are
    appended); ``swarm``: its :class:`~mrinav.nav.swarm.SwarmOptions` (2 columns per body
    slot appended: visible, magnetic volume fraction)."""
    return ObservationLayout.build(dim, n_bodies, privileged, ladder, swarm).size


def obs_fields(dim: int, n_bodies: int, privileged: bool, ladder=None, swarm=None) -> dict:
    """Slices of the named observation fields: ``{name: [slice per body]}`` plus ``last_action``
    (:meth:`mrinav.envs.layout.ObservationLayout.slices`)."""
    return ObservationLayout.build(dim, n_bodies, privileged, ladder, swarm).slices()


def observation_layout(params, ladder=None, swarm=None) -> ObservationLayout:
    """The :class:`~mrinav.envs.layout.ObservationLayout` of a core's observations
    (``params``: :class:`CoreParams`; scales R0, L0, v0 from ``params.scales``)."""
    sc = params.scales
    return ObservationLayout.build(params.dim, params.n_bodies, params.privileged, ladder, swarm,
                                   (sc.root_radius, sc.root_length, sc.reference_speed))


class Route(NamedTuple):
    """Route lookup tables with every leaf as target (:func:`route_tables`); rows are
    indexed by the target's position in ``leaves``."""

    leaves: np.ndarray      #: [nl] int64 leaf segments
    on_route: np.ndarray    #: [nl, S] bool: segment on the route to the leaf
    route_next: np.ndarray  #: [nl, S] int64: the route's child of the segment (−1: none)
    route_cum: np.ndarray   #: [nl, S] route length before the segment [m]
    route_len: np.ndarray   #: [nl] route length [m]


class Start(NamedTuple):
    """Where the bodies start in the root segment."""

    axial: float            #: axial start of the first body [m]
    spacing: float          #: axial spacing of successive bodies [m]
    spread: float           #: lateral spread, a fraction of the free lumen radius [-]


class Scales(NamedTuple):
    """Observation scales and the arrival criterion."""

    root_radius: float      #: R0 [m]
    root_length: float      #: L0 [m]
    reference_speed: float  #: v0, the root's mean flow speed [m/s]
    arrival_fraction: float #: fraction of the target leaf's length that counts as arrival [-]


class CoreParams(NamedTuple):
    """Constant records of one scenario (shared by all environments of a core; built by
    :func:`mrinav.envs.navigate.core_params`)."""

    dim: int
    n_bodies: int
    latency: int                #: measurement latency [cycles]
    privileged: bool            #: true state in the observation
    scanner: ScannerParams
    cycle: Cycle
    tree: vessels.TreeArrays
    bodies: BodyParams
    phys: Phys
    wtab: np.ndarray            #: [nb, S, N, 2] wall-factor table (:func:`mrinav.nav.dynamics.wall_table`)
    gvec: np.ndarray            #: [dim] gravity [m/s²]
    mdir: np.ndarray            #: [dim] unit moment direction (B0)
    kf: KFModel
    kf_iso: KFIso               #: per-axis model, or ``cycle_time`` = −1 (general filter)
    noise: MeasurementNoise
    prior: Prior
    route: Route
    start: Start
    scales: Scales


class CoreState(NamedTuple):
    """The state arrays of ``B`` environments (``nb`` bodies, ``dim`` axes, ``n = 2 dim``
    filter states, latency ``L``); the compiled step updates them in place."""

    pos: np.ndarray             #: [B, nb, dim] true positions [m]
    vel: np.ndarray             #: [B, nb, dim] velocities [m/s]
    seg: np.ndarray             #: [B, nb] int64 segment
    status: np.ndarray          #: [B, nb] int64 (0 in the tree, 1 left through an outlet)
    time: np.ndarray            #: [B] simulated time [s]
    rms: np.ndarray             #: [B, dim] coil-heating average [T²/m²]
    peak: np.ndarray            #: [B, dim] this cycle's gradient plateau [T/m]
    ramp: np.ndarray            #: [B, dim] its ramp time [s]
    impulse: np.ndarray         #: [B, dim] ∫G dt of the propulsion phase [T·s/m]
    keys: np.ndarray            #: [B] uint64 hash keys
    episode: np.ndarray         #: [B] uint64 episode counters
    k: np.ndarray               #: [B] int64 cycle counters
    x_lag: np.ndarray           #: [B, nb, n] lagged filter estimate
    P_lag: np.ndarray           #: [B, nb, n, n]
    zbuf: np.ndarray            #: [B, nb, L + 1, dim] measurement ring buffer
    okbuf: np.ndarray           #: [B, nb, L + 1] bool
    ubuf: np.ndarray            #: [B, nb, L + 1, dim] input ring buffer
    x_est: np.ndarray           #: [B, nb, n] current estimate
    P_est: np.ndarray           #: [B, nb, n, n]
    last_action: np.ndarray     #: [B, dim] the clipped command
    target_idx: np.ndarray      #: [B] int64 target (index into ``Route.leaves``)
    progress: np.ndarray        #: [B, nb] route progress [m]
    decided: np.ndarray         #: [B, nb] int64 (0 undecided, 1 arrived, −1 wrong branch)
    obs: np.ndarray             #: [B, obs_size] float32 observations
    parts: np.ndarray           #: [B, 3] reward parts (progress, terminal, effort)
    terminated: np.ndarray      #: [B] bool


def new_state(num_envs: int, dim: int, n_bodies: int, latency: int, privileged: bool, ladder=None,
              swarm=None) -> CoreState:
    """Zeroed :class:`CoreState` arrays (``ladder``: the scenario's
    :class:`~mrinav.envs.ladder.LadderOptions`, ``swarm`` its
    :class:`~mrinav.nav.swarm.SwarmOptions`, whose observation columns are appended)."""
    B, nb, d, n, L = int(num_envs), int(n_bodies), int(dim), 2 * int(dim), int(latency)
    return CoreState(
        pos=np.zeros((B, nb, d)), vel=np.zeros((B, nb, d)), seg=np.zeros((B, nb), dtype=np.int64),
        status=np.zeros((B, nb), dtype=np.int64), time=np.zeros(B), rms=np.zeros((B, d)), peak=np.zeros((B, d)),
        ramp=np.zeros((B, d)), impulse=np.zeros((B, d)), keys=np.zeros(B, dtype=np.uint64),
        episode=np.zeros(B, dtype=np.uint64), k=np.zeros(B, dtype=np.int64), x_lag=np.zeros((B, nb, n)),
        P_lag=np.zeros((B, nb, n, n)), zbuf=np.zeros((B, nb, L + 1, d)), okbuf=np.zeros((B, nb, L + 1), dtype=np.bool_),
        ubuf=np.zeros((B, nb, L + 1, d)), x_est=np.zeros((B, nb, n)), P_est=np.zeros((B, nb, n, n)),
        last_action=np.zeros((B, d)), target_idx=np.zeros(B, dtype=np.int64), progress=np.zeros((B, nb)),
        decided=np.zeros((B, nb), dtype=np.int64),
        obs=np.zeros((B, obs_size(d, nb, privileged, ladder, swarm)), dtype=np.float32),
        parts=np.zeros((B, 3)), terminated=np.zeros(B, dtype=np.bool_))


def route_tables(tree: vessels.VesselTree) -> Route:
    """The :class:`Route` tables with every leaf as target."""
    nl, s = len(tree.leaves), tree.n_segments
    on = np.zeros((nl, s), dtype=np.bool_)
    nxt = -np.ones((nl, s), dtype=np.int64)
    cum = np.zeros((nl, s))
    tot = np.zeros(nl)
    for i, leaf in enumerate(tree.leaves):
        r = tree.route(int(leaf))
        acc = 0.0
        for j, seg in enumerate(r):
            on[i, seg] = True
            cum[i, seg] = acc
            acc += tree.lengths[seg]
            if j + 1 < len(r):
                nxt[i, seg] = r[j + 1]
        tot[i] = acc
    return Route(leaves=tree.leaves.astype(np.int64), on_route=on, route_next=nxt, route_cum=cum, route_len=tot)


# ---------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------


@njit_kernel
def _locate_one(p, tree):
    """Index of the segment of ``tree`` whose (clamped) axis is nearest to ``p`` in units of its radius."""
    starts, dirs, lens, radii = tree.starts, tree.dirs, tree.lens, tree.radii
    best, best_d = 0, 1e300
    for sidx in range(lens.shape[0]):
        s = 0.0
        for k in range(p.shape[0]):
            s += (p[k] - starts[sidx, k]) * dirs[sidx, k]
        s = min(max(s, 0.0), lens[sidx])
        d2 = 0.0
        for k in range(p.shape[0]):
            d = p[k] - starts[sidx, k] - s * dirs[sidx, k]
            d2 += d * d
        d = math.sqrt(d2) / radii[sidx]
        if d < best_d:
            best, best_d = sidx, d
    return best


@njit_kernel_inline
def _divider_side(div_n, dirs, seg, child):
    """+1 or −1: the sign that turns the flow divider normal of ``seg`` (which points toward
    its child 0) toward ``child``; 0.0 when ``seg`` has no divider (a zero normal)."""
    has = False
    for k in range(div_n.shape[1]):
        if div_n[seg, k] != 0.0:
            has = True
    if not has:
        return 0.0
    dot = 0.0
    for k in range(div_n.shape[1]):
        dot += dirs[child, k] * div_n[seg, k]
    return 1.0 if dot > 0.0 else -1.0


@njit_kernel
def _observe_batch(mask, params, state):
    """Write the observation rows (float32) of the environments where ``mask`` is True."""
    tree, route, privileged = params.tree, params.route, params.privileged
    starts, dirs, lens, radii, vmean, div_n, div_c = (tree.starts, tree.dirs, tree.lens, tree.radii, tree.vmean,
                                                      tree.div_n, tree.div_c)
    on_route, route_next, route_cum, route_len = route.on_route, route.route_next, route.route_cum, route.route_len
    x_est, P_est, pos, seg, obs = state.x_est, state.P_est, state.pos, state.seg, state.obs
    last_action, target_idx = state.last_action, state.target_idx
    r_root, l_root, v_ref = params.scales.root_radius, params.scales.root_length, params.scales.reference_speed
    for b in range(pos.shape[0]):
        if not mask[b]:
            continue
        nb, dim = pos.shape[1], pos.shape[2]
        ti = target_idx[b]
        o = 0
        for i in range(nb):
            p = x_est[b, i, :dim]
            sg = _locate_one(p, tree)
            s = 0.0
            for k in range(dim):
                s += (p[k] - starts[sg, k]) * dirs[sg, k]
            R = radii[sg]
            obs[b, o] = min(max(s / lens[sg], -1.0), 2.0)
            o += 1
            for k in range(dim):
                obs[b, o] = (p[k] - starts[sg, k] - s * dirs[sg, k]) / R
                o += 1
            for k in range(dim):
                obs[b, o] = x_est[b, i, dim + k] / v_ref
                o += 1
            for k in range(dim):
                obs[b, o] = math.sqrt(max(P_est[b, i, k, k], 0.0)) / R
                o += 1
            for k in range(dim):
                obs[b, o] = math.sqrt(max(P_est[b, i, dim + k, dim + k], 0.0)) / v_ref
                o += 1
            for k in range(dim):
                obs[b, o] = dirs[sg, k]
                o += 1
            obs[b, o] = R / r_root
            obs[b, o + 1] = vmean[sg] / v_ref
            obs[b, o + 2] = lens[sg] / l_root
            onr = on_route[ti, sg]
            obs[b, o + 3] = 1.0 if onr else 0.0
            o += 4
            nxt = route_next[ti, sg]
            sgn = _divider_side(div_n, dirs, sg, nxt) if onr and nxt >= 0 else 0.0
            offs = 0.0
            for k in range(dim):
                obs[b, o + k] = 0.0
            if sgn != 0.0:
                for k in range(dim):
                    obs[b, o + k] = sgn * div_n[sg, k]
                offs = sgn * div_c[sg] / R
            o += dim
            obs[b, o] = offs
            obs[b, o + 1] = (lens[sg] - s) / l_root
            prog = route_cum[ti, sg] + min(max(s, 0.0), lens[sg]) if onr else 0.0
            obs[b, o + 2] = (route_len[ti] - prog) / route_len[ti] if onr else 1.0
            o += 3
            if privileged:
                st = seg[b, i]
                pt = pos[b, i]
                s2 = 0.0
                for k in range(dim):
                    s2 += (pt[k] - starts[st, k]) * dirs[st, k]
                obs[b, o] = s2 / lens[st]
                o += 1
                for k in range(dim):
                    obs[b, o] = (pt[k] - starts[st, k] - s2 * dirs[st, k]) / radii[st]
                    o += 1
                obs[b, o] = 1.0 if on_route[ti, st] else 0.0
                o += 1
        for k in range(dim):
            obs[b, o] = last_action[b, k]
            o += 1
        for j in range(o):
            obs[b, j] = min(OBS_BOUND, max(-OBS_BOUND, obs[b, j]))


_heat_remaining = jit_law(heat_remaining)


@njit_kernel
def _ladder_extras_batch(mask, params, state, heat_obs, route_obs):
    """Write the task ladder's appended observation columns (float32) of the environments
    where ``mask`` is True, after the core's: the remaining heat budget per axis
    (``heat_obs``, :func:`mrinav.nav.scanner.heat_remaining`) and, per body, the divider
    after the next one (``route_obs``: route-oriented normal, offset / R of its segment,
    its segment's length / L0; zeros where there is none). The compiled form of
    :func:`mrinav.envs.ladder.extras` (its NumPy twin; the tests compare them)."""
    tree, route = params.tree, params.route
    dirs, lens, radii, div_n, div_c = tree.dirs, tree.lens, tree.radii, tree.div_n, tree.div_c
    on_route, route_next = route.on_route, route.route_next
    obs, x_est, rms, target_idx = state.obs, state.x_est, state.rms, state.target_idx
    nb, dim = x_est.shape[1], params.dim
    c0 = obs.shape[1] - ((dim if heat_obs else 0) + (nb * (dim + 2) if route_obs else 0))
    grms = params.scanner.rms_gradient
    l_root = params.scales.root_length
    for b in range(obs.shape[0]):
        if not mask[b]:
            continue
        o = c0
        if heat_obs:
            for k in range(dim):
                obs[b, o] = _heat_remaining(rms[b, k], grms)
                o += 1
        if route_obs:
            ti = target_idx[b]
            for i in range(nb):
                sg = _locate_one(x_est[b, i, :dim], tree)
                nxt = route_next[ti, sg]
                nn = route_next[ti, nxt] if nxt >= 0 else -1
                nx = max(nxt, 0)
                sgn = _divider_side(div_n, dirs, nx, nn) if on_route[ti, sg] and nxt >= 0 and nn >= 0 else 0.0
                if sgn != 0.0:
                    for k in range(dim):
                        obs[b, o + k] = sgn * div_n[nx, k]
                    obs[b, o + dim] = sgn * div_c[nx] / radii[nx]
                    obs[b, o + dim + 1] = lens[nx] / l_root
                else:
                    for k in range(dim + 2):
                        obs[b, o + k] = 0.0
                o += dim + 2


@njit_kernel_inline
def _body_progress(params, state, b, i, ti, w):
    """One undecided body ``i`` of environment ``b`` (target index ``ti``): its route progress
    and outcome, added into the reward parts with weight ``w``. Returns the decision made
    now: 1 arrived, −1 lost (off the route, or stopped outside the target), 0 none."""
    starts, dirs, lens = params.tree.starts, params.tree.dirs, params.tree.lens
    route = params.route
    pos, progress, decided, parts = state.pos, state.progress, state.decided, state.parts
    dim = pos.shape[2]
    sg = state.seg[b, i]
    if route.on_route[ti, sg]:
        s = 0.0
        for k in range(dim):
            s += (pos[b, i, k] - starts[sg, k]) * dirs[sg, k]
        newp = route.route_cum[ti, sg] + min(max(s, 0.0), lens[sg])
        parts[b, 0] += (newp - progress[b, i]) * w
        progress[b, i] = newp
    if sg == route.leaves[ti]:
        s = 0.0
        for k in range(dim):
            s += (pos[b, i, k] - starts[sg, k]) * dirs[sg, k]
        if s >= params.scales.arrival_fraction * lens[sg] or state.status[b, i] != 0:
            decided[b, i] = 1
            parts[b, 1] += TERMINAL_REWARD * w
            return 1
    elif not route.on_route[ti, sg] or (state.status[b, i] != 0):
        decided[b, i] = -1
        parts[b, 1] -= TERMINAL_REWARD * w
        return -1
    return 0


@njit_kernel
def _progress_batch(params, state):
    """Route progress, per-body outcomes, reward parts and termination of every environment."""
    route_len = params.route.route_len
    pos, target_idx = state.pos, state.target_idx
    decided, parts, terminated = state.decided, state.parts, state.terminated
    nb_inv = 1.0 / pos.shape[1]
    for b in range(pos.shape[0]):
        nb = pos.shape[1]
        ti = target_idx[b]
        for i in range(nb):
            if decided[b, i] != 0:
                continue
            _body_progress(params, state, b, i, ti, nb_inv)
        parts[b, 0] /= route_len[target_idx[b]]
        done = True
        for i in range(nb):
            if decided[b, i] == 0:
                done = False
        terminated[b] = done


class Scratch(NamedTuple):
    """Work arrays of a core's compiled step, allocated once with the core
    (:func:`new_scratch`), so that a step allocates nothing (its entry is then compiled
    without numba's reference counting, which makes a call's argument unboxing several
    times cheaper: docs/environments.md, Benchmark). The step zeroes the motion scratch
    at its start, as fresh arrays were before."""

    zs: np.ndarray          #: [B, nb, dim] the cycle's measurements [m]
    oks: np.ndarray         #: [B, nb] bool: measurement valid
    every: np.ndarray       #: [B] bool, all True (the "every environment" mask)
    a: np.ndarray           #: [dim] the clipped command
    forces: np.ndarray      #: [nb, dim] v0 motion
    radial: np.ndarray      #: [dim] v0 motion
    g: np.ndarray           #: [dim] the gradient at a sub-step (both motions)
    f2: np.ndarray          #: [nb, dim] swarm pair drift
    v2: np.ndarray          #: [nb, dim] swarm pair drift
    w: np.ndarray           #: [V1_NWORK, nb, dim] v1 stage rows (:mod:`mrinav.nav.dynamics_v1`)
    u: np.ndarray           #: [dim] v1 flow velocity
    nrm: np.ndarray         #: [dim] v1 wall normal
    wseg: np.ndarray        #: int64 [8] v1 junction weights' segments
    wval: np.ndarray        #: [8] v1 junction weights
    coef: np.ndarray        #: [3] v1 pulse coefficients
    knots: np.ndarray       #: [2 dim + 2] v1 propulsion-phase knots
    r3: np.ndarray          #: [5, 3] reset: lateral offset, basis vectors, the heat before the reset


def new_scratch(num_envs: int, n_bodies: int, dim: int) -> Scratch:
    """The :class:`Scratch` of a core of ``num_envs`` environments."""
    B, nb, d = int(num_envs), int(n_bodies), int(dim)
    return Scratch(zs=np.zeros((B, nb, d)), oks=np.zeros((B, nb), dtype=np.bool_), every=np.ones(B, dtype=np.bool_),
                   a=np.zeros(d), forces=np.zeros((nb, d)), radial=np.zeros(d), g=np.zeros(d), f2=np.zeros((nb, d)),
                   v2=np.zeros((nb, d)), w=np.zeros((V1_NWORK, nb, d)), u=np.zeros(d), nrm=np.zeros(d),
                   wseg=np.zeros(8, dtype=np.int64), wval=np.zeros(8), coef=np.zeros(3), knots=np.zeros(2 * d + 2),
                   r3=np.zeros((5, 3)))


@njit
def _new_scratch(num_envs, n_bodies, dim):
    """:func:`new_scratch` inside compiled code (the parallel drivers' per-chunk scratch)."""
    B, nb, d = num_envs, n_bodies, dim
    return Scratch(zs=np.zeros((B, nb, d)), oks=np.zeros((B, nb), dtype=np.bool_), every=np.ones(B, dtype=np.bool_),
                   a=np.zeros(d), forces=np.zeros((nb, d)), radial=np.zeros(d), g=np.zeros(d), f2=np.zeros((nb, d)),
                   v2=np.zeros((nb, d)), w=np.zeros((V1_NWORK, nb, d)), u=np.zeros(d), nrm=np.zeros(d),
                   wseg=np.zeros(8, dtype=np.int64), wval=np.zeros(8), coef=np.zeros(3), knots=np.zeros(2 * d + 2),
                   r3=np.zeros((5, 3)))


class StepOptions(NamedTuple):
    """What a core's step writes besides the state: the task ladder's appended observation
    columns (:func:`_ladder_extras_batch`) and the history rows (:func:`snapshot_width`)."""

    heat_obs: bool          #: append the remaining heat budget per axis
    route_obs: bool         #: append the divider after the next one, per body
    snap: np.ndarray        #: [Bs, width] float64: environment ``b < Bs`` writes its row (Bs = 0: none)


def snapshot_width(dim: int, n_bodies: int) -> int:
    """Length of a history row: time, true positions, estimated positions, their covariance
    blocks, the clipped command, the gradient plateau, the segments (:func:`snapshot_fields`)."""
    return 1 + 2 * n_bodies * dim + n_bodies * dim * dim + 2 * dim + n_bodies


def snapshot_fields(row: np.ndarray, dim: int, n_bodies: int) -> dict:
    """A history row (:class:`StepOptions`.snap) as the environment's history entry: ``t`` [s],
    ``pos``, ``est`` [nb, dim] [m], ``cov`` [nb, dim, dim] [m²], ``action`` [dim],
    ``gradient`` [dim] [T/m], ``segment`` [nb] int64 (new arrays)."""
    nb, d = n_bodies, dim
    o1, o2, o3 = 1 + nb * d, 1 + 2 * nb * d, 1 + 2 * nb * d + nb * d * d
    return {"t": float(row[0]), "pos": row[1:o1].reshape(nb, d), "est": row[o1:o2].reshape(nb, d),
            "cov": row[o2:o3].reshape(nb, d, d), "action": row[o3:o3 + d].copy(),
            "gradient": row[o3 + d:o3 + 2 * d].copy(), "segment": row[o3 + 2 * d:].astype(np.int64)}


@njit_kernel_inline
def _step_inputs(actions, params, state, scratch):
    """The part of a step before the body motion (every core path): scanner limits, the
    effort part of the reward, the cycle's measurements (``scratch.zs``, ``scratch.oks``)."""
    pos, status, parts, last_action = state.pos, state.status, state.parts, state.last_action
    keys, episode, k = state.keys, state.episode, state.k
    zs, oks, a = scratch.zs, scratch.oks, scratch.a
    noise_std, p_drop = params.noise.std, params.noise.dropout
    nbatch, nb, dim = pos.shape
    for b in range(nbatch):
        e = 0.0
        for j in range(dim):
            a[j] = min(1.0, max(-1.0, actions[b, j]))
            last_action[b, j] = a[j]
            e += a[j] * a[j]
        gradient_pulses(a, params.scanner, state.rms[b], state.peak[b], state.ramp[b])
        parts[b, 0] = 0.0
        parts[b, 1] = 0.0
        parts[b, 2] = -EFFORT_WEIGHT * e / dim
        # measurements of the cycle-start positions (tracking phase, before propulsion)
        cnt = (episode[b] << np.uint64(32)) | np.uint64(k[b])
        seen = imaged_kernel(k[b], params.noise.every)      # the tracker images this cycle
        for i in range(nb):
            key = keys[b] ^ (np.uint64(i) << np.uint64(56))  # one stream per body
            ok = measure_one(pos[b, i], key, cnt, noise_std, p_drop, zs[b, i])
            oks[b, i] = ok and seen and status[b, i] == 0


@njit_kernel_inline
def _step_filter(params, state, scratch):
    """After the body motion (every core path): the Kalman filter of every body on the
    cycle's measurements and inputs, then the cycle counters. The filter runs on its 2 × 2
    block form (:func:`mrinav.nav.tracking.tracker_batch_iso`; the model has the per-axis
    structure, which :class:`NavigateCore` checks)."""
    s = state
    tracker_batch_iso(s.x_lag, s.P_lag, s.zbuf, s.okbuf, s.ubuf, s.k, params.latency, s.impulse, scratch.zs,
                          scratch.oks, params.kf_iso, s.x_est, s.P_est)
    for b in range(s.k.shape[0]):
        s.k[b] += 1


@njit_kernel_inline
def _step_tail(params, state, opts, every):
    """The end of a step (every core path), after the observations: the task ladder's
    appended columns and the history rows."""
    if opts.heat_obs or opts.route_obs:
        _ladder_extras_batch(every, params, state, opts.heat_obs, opts.route_obs)
    snap = opts.snap
    pos, x_est, P_est = state.pos, state.x_est, state.P_est
    nb, dim = pos.shape[1], pos.shape[2]
    for b in range(min(snap.shape[0], pos.shape[0])):
        snap[b, 0] = state.time[b]
        o = 1
        for i in range(nb):
            for k in range(dim):
                snap[b, o] = pos[b, i, k]
                o += 1
        for i in range(nb):
            for k in range(dim):
                snap[b, o] = x_est[b, i, k]
                o += 1
        for i in range(nb):
            for k in range(dim):
                for j in range(dim):
                    snap[b, o] = P_est[b, i, k, j]
                    o += 1
        for k in range(dim):
            snap[b, o] = state.last_action[b, k]
            snap[b, o + dim] = state.peak[b, k]
            o += 1
        o += dim
        for i in range(nb):
            snap[b, o] = state.seg[b, i]
            o += 1


@njit_kernel
def navigate_step(actions, params, state, scratch, opts):
    """Advance all ``B`` environments by one MRI cycle, in place (the v0 motion): scanner
    limits, the cycle's measurement, body motion (:func:`mrinav.nav.dynamics.advance_kernel`),
    Kalman filter, reward parts ``state.parts [B, 3]`` (progress, terminal, effort),
    ``state.terminated [B]``, observations ``state.obs [B, n]``, then what ``opts`` asks
    (:class:`StepOptions`). ``actions [B, dim]``; ``params``: :class:`CoreParams`;
    ``state``: :class:`CoreState`; ``scratch``: :class:`Scratch`.

    Each phase is one loop over the whole batch; the phases shared by every core path
    (:func:`_step_inputs`, :func:`_step_filter`, :func:`_progress_batch`,
    :func:`_observe_batch`, :func:`_step_tail`) are inlined. Nothing is allocated (the
    entry is compiled without reference counting, :data:`mrinav.jit.njit_kernel`)."""
    s, p = state, params
    scratch.forces[...] = 0.0
    scratch.radial[...] = 0.0
    scratch.g[...] = 0.0
    _step_inputs(actions, p, s, scratch)
    advance_kernel(s.pos, s.vel, s.seg, s.status, s.time, s.peak, s.ramp, p.cycle, p.tree, p.bodies, p.phys, p.wtab,
                   p.gvec, p.mdir, s.impulse, scratch.forces, scratch.radial, scratch.g)
    _step_filter(p, s, scratch)
    _progress_batch(p, s)
    _observe_batch(scratch.every, p, s)
    _step_tail(p, s, opts, scratch.every)


class MotionV1(NamedTuple):
    """The v1 body motion of a scenario (:mod:`mrinav.nav.dynamics_v1`; built by
    :func:`mrinav.envs.navigate.core_params` for ``physics = "v1"``)."""

    junc: JunctionArrays        #: junction geometry (:func:`mrinav.nav.dynamics_v1.junction_arrays`)
    phys: Phys                  #: the model's switches (inertia decided by :func:`~mrinav.nav.dynamics_v1.inertial_v1`)
    integ: Integrator           #: error control (tolerance)


#: ``id → (params, motion)`` of the :class:`CoreParams` built for v1 scenarios: a
#: :class:`NavigateCore` built from those params moves its bodies with the v1 model.
MOTION_V1: dict = {}


@njit_kernel_inline
def _clear_v1_scratch(sc):
    """Zero the v1 motion's work arrays of a :class:`Scratch` before a step."""
    sc.w[...] = 0.0
    sc.g[...] = 0.0
    sc.u[...] = 0.0
    sc.nrm[...] = 0.0
    sc.wseg[...] = 0
    sc.wval[...] = 0.0
    sc.coef[...] = 0.0
    sc.knots[...] = 0.0


@njit_kernel
def navigate_step_v1(actions, params, motion, state, counters, step, scratch, opts):
    """:func:`navigate_step` with the v1 body motion (:func:`mrinav.nav.dynamics_v1.advance_kernel_v1`;
    ``motion``: :class:`MotionV1`; ``counters`` int64 [B, 3]: accepted steps, rejected steps,
    located events, added to; ``step`` [B]: each environment's step-size memory [s], read and
    written, 0 after a reset)."""
    s, p, m, sc = state, params, motion, scratch
    _clear_v1_scratch(sc)
    _step_inputs(actions, p, s, sc)
    advance_kernel_v1(s.pos, s.vel, s.seg, s.status, s.time, s.peak, s.ramp, p.cycle, p.tree, m.junc, p.bodies,
                      m.phys, p.wtab, p.gvec, p.mdir, m.integ, s.impulse, counters, step, sc.w, sc.g, sc.u, sc.nrm,
                      sc.wseg, sc.wval, sc.coef, sc.knots)
    _step_filter(p, s, sc)
    _progress_batch(p, s)
    _observe_batch(sc.every, p, s)
    _step_tail(p, s, opts, sc.every)


class BodyBank(NamedTuple):
    """The bodies a ``mobility_range`` rung draws from (:func:`mrinav.envs.ladder.sized_bodies`):
    one row per mobility factor of :meth:`mrinav.envs.ladder.LadderOptions.mobility_factors`."""

    bodies: BodyParams          #: arrays [K, nb]
    wtab: np.ndarray            #: [K, nb, S, N, 2] their wall-factor tables


def body_bank(params, ladder) -> BodyBank:
    """The :class:`BodyBank` of a core's params and its ladder's ``mobility_range``."""
    from mrinav.nav.dynamics import wall_table

    from .ladder import sized_bodies

    bodies = sized_bodies(params.bodies, ladder.mobility_factors())
    K, nb = bodies.hydrodynamic_radius.shape
    wt = wall_table(bodies.hydrodynamic_radius.reshape(-1), params.tree.radii)
    return BodyBank(bodies=bodies, wtab=np.ascontiguousarray(wt.reshape((K, nb) + wt.shape[1:])))


@njit
def navigate_step_v1_sized(actions, params, motion, bank, size_index, state, counters, step, scratch, opts):
    """:func:`navigate_step_v1` with each environment's own body: row ``size_index[b]`` of
    the :class:`BodyBank` ``bank`` (the body motion runs environment by environment with
    that row's records, as the swarm step does; the tracker keeps the nominal mobility of
    ``params.kf``)."""
    s, p, m, sc = state, params, motion, scratch
    _clear_v1_scratch(sc)
    _step_inputs(actions, p, s, sc)
    bb = bank.bodies
    for b in range(s.pos.shape[0]):
        j = size_index[b]
        bodies = BodyParams(hydrodynamic_radius=bb.hydrodynamic_radius[j], moment=bb.moment[j],
                            buoyant_mass=bb.buoyant_mass[j], effective_mass=bb.effective_mass[j],
                            drag_along_field=bb.drag_along_field[j], drag_across_field=bb.drag_across_field[j])
        lo, hi = b, b + 1
        advance_kernel_v1(s.pos[lo:hi], s.vel[lo:hi], s.seg[lo:hi], s.status[lo:hi], s.time[lo:hi], s.peak[lo:hi],
                          s.ramp[lo:hi], p.cycle, p.tree, m.junc, bodies, m.phys, bank.wtab[j], p.gvec, p.mdir,
                          m.integ, s.impulse[lo:hi], counters[lo:hi], step[lo:hi], sc.w, sc.g, sc.u, sc.nrm, sc.wseg,
                          sc.wval, sc.coef, sc.knots)
    _step_filter(p, s, sc)
    _progress_batch(p, s)
    _observe_batch(sc.every, p, s)
    _step_tail(p, s, opts, sc.every)


@njit_kernel
def _cardiac_batch(mask, params, state, col):
    """Write ``sin φ, cos φ`` of the cardiac phase ``φ = 2π f t`` (float32) into columns
    ``col, col + 1`` of the environments in ``mask`` (the ladder's ``cardiac_obs``; NumPy
    twin :func:`mrinav.envs.ladder.cardiac_columns`)."""
    f = params.phys.frequency
    for b in range(state.obs.shape[0]):
        if not mask[b]:
            continue
        ph = 2.0 * math.pi * f * state.time[b]
        state.obs[b, col] = math.sin(ph)
        state.obs[b, col + 1] = math.cos(ph)


@njit
def _chunk(state, lo, hi):
    """The :class:`CoreState` of environments ``lo … hi − 1`` (views)."""
    s = state
    return CoreState(pos=s.pos[lo:hi], vel=s.vel[lo:hi], seg=s.seg[lo:hi], status=s.status[lo:hi],
                     time=s.time[lo:hi], rms=s.rms[lo:hi], peak=s.peak[lo:hi], ramp=s.ramp[lo:hi],
                     impulse=s.impulse[lo:hi], keys=s.keys[lo:hi], episode=s.episode[lo:hi], k=s.k[lo:hi],
                     x_lag=s.x_lag[lo:hi], P_lag=s.P_lag[lo:hi], zbuf=s.zbuf[lo:hi], okbuf=s.okbuf[lo:hi],
                     ubuf=s.ubuf[lo:hi], x_est=s.x_est[lo:hi], P_est=s.P_est[lo:hi],
                     last_action=s.last_action[lo:hi], target_idx=s.target_idx[lo:hi],
                     progress=s.progress[lo:hi], decided=s.decided[lo:hi], obs=s.obs[lo:hi], parts=s.parts[lo:hi],
                     terminated=s.terminated[lo:hi])


@njit
def _params_of(dim, n_bodies, latency, privileged, scanner, cycle, tree, bodies, phys, wtab, gvec, mdir, kf, kf_iso,
               noise, prior, route, start, scales):
    """:class:`CoreParams` from its fields (inside a parallel loop, see :func:`_step_chunks`)."""
    return CoreParams(dim=dim, n_bodies=n_bodies, latency=latency, privileged=privileged, scanner=scanner,
                      cycle=cycle, tree=tree, bodies=bodies, phys=phys, wtab=wtab, gvec=gvec, mdir=mdir, kf=kf,
                      kf_iso=kf_iso, noise=noise, prior=prior, route=route, start=start, scales=scales)


@njit
def navigate_step_parallel(actions, params, state, opts):
    """:func:`navigate_step` on chunks of environments in parallel (identical results)."""
    p = params
    _step_chunks(actions, state, opts.heat_obs, opts.route_obs, opts.snap, dim=p.dim, n_bodies=p.n_bodies,
                 latency=p.latency, privileged=p.privileged, scanner=p.scanner, cycle=p.cycle, tree=p.tree,
                 bodies=p.bodies, phys=p.phys, wtab=p.wtab, gvec=p.gvec, mdir=p.mdir, kf=p.kf, kf_iso=p.kf_iso,
                 noise=p.noise, prior=p.prior, route=p.route, start=p.start, scales=p.scales)


@pjit_nav
def _step_chunks(actions, state, heat_obs, route_obs, snap, dim, n_bodies, latency, privileged, scanner, cycle, tree,
                 bodies, phys, wtab, gvec, mdir, kf, kf_iso, noise, prior, route, start, scales):
    """The ``prange`` of :func:`navigate_step_parallel`. numba hands the variables of a
    parallel loop to its worker function one tuple level deep, so a nested record
    (:class:`CoreParams` holds records) cannot enter the loop: its fields come in one by one
    (by keyword) and the record is rebuilt inside. Every chunk has its own scratch."""
    nbatch = state.pos.shape[0]
    nchunks = min(nbatch, 16)
    for c in numba.prange(nchunks):
        lo, hi = c * nbatch // nchunks, (c + 1) * nbatch // nchunks
        p = _params_of(dim, n_bodies, latency, privileged, scanner, cycle, tree, bodies, phys, wtab, gvec, mdir, kf,
                       kf_iso, noise, prior, route, start, scales)
        navigate_step(actions[lo:hi], p, _chunk(state, lo, hi), _new_scratch(hi - lo, n_bodies, dim),
                      StepOptions(heat_obs=heat_obs, route_obs=route_obs, snap=snap[min(lo, snap.shape[0]):
                                                                                   min(hi, snap.shape[0])]))


@njit
def navigate_step_v1_parallel(actions, params, motion, state, counters, step, opts):
    """:func:`navigate_step_v1` on chunks of environments in parallel (identical results)."""
    p = params
    _step_chunks_v1(actions, state, counters, step, motion.junc, motion.phys, motion.integ, opts.heat_obs,
                    opts.route_obs, opts.snap, dim=p.dim, n_bodies=p.n_bodies, latency=p.latency, privileged=p.privileged,
                    scanner=p.scanner, cycle=p.cycle, tree=p.tree, bodies=p.bodies, phys=p.phys, wtab=p.wtab,
                    gvec=p.gvec, mdir=p.mdir, kf=p.kf, kf_iso=p.kf_iso, noise=p.noise, prior=p.prior, route=p.route,
                    start=p.start, scales=p.scales)


@pjit_nav
def _step_chunks_v1(actions, state, counters, step, junc, mphys, integ, heat_obs, route_obs, snap, dim, n_bodies,
                    latency, privileged, scanner, cycle, tree, bodies, phys, wtab, gvec, mdir, kf, kf_iso, noise, prior, route,
                    start, scales):
    """The ``prange`` of :func:`navigate_step_v1_parallel` (as :func:`_step_chunks`)."""
    nbatch = state.pos.shape[0]
    nchunks = min(nbatch, 16)
    for c in numba.prange(nchunks):
        lo, hi = c * nbatch // nchunks, (c + 1) * nbatch // nchunks
        p = _params_of(dim, n_bodies, latency, privileged, scanner, cycle, tree, bodies, phys, wtab, gvec, mdir, kf,
                       kf_iso, noise, prior, route, start, scales)
        navigate_step_v1(actions[lo:hi], p, MotionV1(junc=junc, phys=mphys, integ=integ), _chunk(state, lo, hi),
                         counters[lo:hi], step[lo:hi], _new_scratch(hi - lo, n_bodies, dim),
                         StepOptions(heat_obs=heat_obs, route_obs=route_obs, snap=snap[min(lo, snap.shape[0]):
                                                                                      min(hi, snap.shape[0])]))


#: Serial driver (default) and a parallel one (``prange`` over chunks of environments;
#: identical results, since environments are independent). With ``parallel=True``,
#: :class:`NavigateCore` uses it for batches ≥ :data:`PARALLEL_MIN_ENVS` when more than one
#: numba thread is available (off by default: on a shared machine a parallel region waits
#: for its slowest thread).
PARALLEL_MIN_ENVS = 256


class LadderReset(NamedTuple):
    """The task ladder's reset rules of a core (:class:`~mrinav.envs.ladder.LadderOptions`;
    :func:`ladder_reset_of`), applied by :func:`navigate_reset` (NumPy twin:
    :func:`mrinav.envs.ladder.reset_ladder`)."""

    random_phase: bool      #: the clock starts at a cardiac phase drawn per episode
    frequency: float        #: heart rate [Hz]
    heat_initial: bool      #: episode 0 starts at a drawn heat state
    heat_lo: float          #: its range, fractions of G_rms² [-]
    heat_hi: float
    inter_bolus: bool       #: later episodes start from the last one's heat, cooled
    inter_bolus_s: float    #: for this long [s]


def ladder_reset_of(params: CoreParams, ladder) -> LadderReset:
    """The :class:`LadderReset` of a core's ``ladder`` options (None: no rule)."""
    lo, hi = (0.0, 0.0) if ladder is None or ladder.heat_initial is None else ladder.heat_initial
    return LadderReset(random_phase=bool(ladder is not None and ladder.random_cardiac_phase),
                       frequency=float(params.phys.frequency),
                       heat_initial=bool(ladder is not None and ladder.heat_initial is not None),
                       heat_lo=float(lo), heat_hi=float(hi),
                       inter_bolus=bool(ladder is not None and ladder.inter_bolus_s is not None),
                       inter_bolus_s=0.0 if ladder is None or ladder.inter_bolus_s is None else float(ladder.inter_bolus_s))


_heat_of_load = jit_law(heat_of_load)
_heat_cooled = jit_law(heat_cooled)


@njit_kernel
def navigate_reset(mask, random_target, fixed_target, params, state, lad, scratch):
    """Reset the environments where ``mask`` is True (episode counters already set): the
    target (drawn if ``random_target``, else the leaf index ``fixed_target``), the bodies
    at the start, the filter prior, the observations, then the task ladder's rules
    (``lad``: :class:`LadderReset`; the ladder's observation columns are the caller's).
    Allocates nothing (scratch rows of ``scratch.r3``)."""
    starts, dirs, radii, vmean, parent = (params.tree.starts, params.tree.dirs, params.tree.radii,
                                          params.tree.vmean, params.tree.parent)
    root = 0
    for sidx in range(parent.shape[0]):   # the first segment without a parent
        if parent[sidx] < 0:
            root = sidx
            break
    a_h, start, prior = params.bodies.hydrodynamic_radius, params.start, params.prior
    nleaves = params.route.leaves.shape[0]
    pos, vel, seg, status, time, rms = state.pos, state.vel, state.seg, state.status, state.time, state.rms
    keys, episode, k, x_lag, P_lag = state.keys, state.episode, state.k, state.x_lag, state.P_lag
    zbuf, okbuf, ubuf, x_est, P_est = state.zbuf, state.okbuf, state.ubuf, state.x_est, state.P_est
    last_action, target_idx, progress, decided = state.last_action, state.target_idx, state.progress, state.decided
    nbatch, nb, dim = pos.shape
    n = 2 * dim
    r3 = scratch.r3
    off, e1, t, e2, old = r3[0, :dim], r3[1, :dim], r3[2], r3[3], r3[4, :dim]
    for b in range(nbatch):
        if not mask[b]:
            continue
        cnt = (episode[b] << np.uint64(32)) | RESET_COUNTER
        time[b] = 0.0
        k[b] = 0
        for j in range(dim):
            old[j] = rms[b, j]
            rms[b, j] = 0.0
            last_action[b, j] = 0.0
        if random_target:
            u = hash_uniform(keys[b], cnt, np.uint64(999))
            target_idx[b] = min(int(u * nleaves), nleaves - 1)
        else:
            target_idx[b] = fixed_target
        for i in range(nb):
            a = a_h[i]
            ax = start.axial + i * start.spacing
            spread = start.spread * max(radii[root] - a, 0.0)
            # uniform in the lateral disc (3-D) or segment (2-D) of radius ``spread``
            off[:] = 0.0
            if dim == 2:
                u = hash_uniform(keys[b], cnt, np.uint64(10 + i))
                off[1] = (2.0 * u - 1.0) * spread
            else:
                u1 = hash_uniform(keys[b], cnt, np.uint64(10 + i))
                u2 = hash_uniform(keys[b], cnt, np.uint64(500 + i))
                rr = spread * math.sqrt(u1)
                off[1] = rr * math.cos(2.0 * math.pi * u2)
                off[2] = rr * math.sin(2.0 * math.pi * u2)
            # lateral basis of the root segment (root points along +x in the generators; use
            # the general construction: components normal to the axis)
            for kk in range(dim):
                pos[b, i, kk] = starts[root, kk] + ax * dirs[root, kk]
            e1[:] = 0.0
            if dim == 2:
                e1[0], e1[1] = -dirs[root, 1], dirs[root, 0]
                for kk in range(dim):
                    pos[b, i, kk] += off[1] * e1[kk]
            else:
                t[:] = 0.0
                if abs(dirs[root, 2]) < 0.9:
                    t[2] = 1.0
                else:
                    t[0] = 1.0
                dt_ = t[0] * dirs[root, 0] + t[1] * dirs[root, 1] + t[2] * dirs[root, 2]
                for kk in range(3):
                    e1[kk] = t[kk] - dt_ * dirs[root, kk]
                nn = math.sqrt(e1[0] ** 2 + e1[1] ** 2 + e1[2] ** 2)
                for kk in range(3):
                    e1[kk] /= nn
                e2[:] = 0.0
                e2[0] = dirs[root, 1] * e1[2] - dirs[root, 2] * e1[1]
                e2[1] = dirs[root, 2] * e1[0] - dirs[root, 0] * e1[2]
                e2[2] = dirs[root, 0] * e1[1] - dirs[root, 1] * e1[0]
                for kk in range(3):
                    pos[b, i, kk] += off[1] * e1[kk] + off[2] * e2[kk]
            for kk in range(dim):
                vel[b, i, kk] = 0.0
            seg[b, i] = root
            status[b, i] = 0
            decided[b, i] = 0
            progress[b, i] = ax
            # filter prior: on the axis at the nominal start, drifting at the mean speed
            for kk in range(n):
                x_lag[b, i, kk] = 0.0
                for jj in range(n):
                    P_lag[b, i, kk, jj] = 0.0
            for kk in range(dim):
                x_lag[b, i, kk] = starts[root, kk] + ax * dirs[root, kk]
                x_lag[b, i, dim + kk] = vmean[root] * dirs[root, kk]
                P_lag[b, i, kk, kk] = prior.position_std ** 2
                P_lag[b, i, dim + kk, dim + kk] = prior.velocity_std ** 2
            for kk in range(n):
                x_est[b, i, kk] = x_lag[b, i, kk]
                for jj in range(n):
                    P_est[b, i, kk, jj] = P_lag[b, i, kk, jj]
            zbuf[b, i] = 0.0
            okbuf[b, i] = False
            ubuf[b, i] = 0.0
        # the task ladder: the clock's cardiac phase, the coil's heat state
        if lad.random_phase:
            time[b] = hash_uniform(keys[b], cnt, np.uint64(PHASE_CHANNEL)) / lad.frequency
        if lad.heat_initial or lad.inter_bolus:
            for j in range(dim):
                h = 0.0
                if lad.heat_initial:
                    u = hash_uniform(keys[b], cnt, np.uint64(HEAT_CHANNEL + j))
                    h = _heat_of_load(lad.heat_lo + (lad.heat_hi - lad.heat_lo) * u, params.scanner.rms_gradient)
                if lad.inter_bolus and episode[b] != 0:
                    h = _heat_cooled(old[j], lad.inter_bolus_s, params.scanner.thermal_time_constant)
                rms[b, j] = h
    _observe_batch(mask, params, state)


# ---------------------------------------------------------------------------------------
# The swarm path: bodies that merge and break (mrinav.nav.swarm); its own compiled step,
# so the step above compiles and runs exactly as without it
# ---------------------------------------------------------------------------------------


@njit
def navigate_step_swarm(actions, params, sw, state, ss, scratch, opts):
    """:func:`navigate_step` with per-environment bodies that merge and break
    (:mod:`mrinav.nav.swarm`; ``sw``: :class:`~mrinav.nav.swarm.SwarmParams`, ``ss``:
    :class:`~mrinav.nav.swarm.SwarmState`). Rewards weight every body by its magnetic
    volume (its units over the units injected): progress and the terminal part sum to the
    delivered minus the lost fraction of the dose. The body motion runs environment by
    environment with its own body rows (without pair forces: ``params.phys.dipole_cutoff``
    is 0 on a swarm core), then the cycle's dipole-pair drift, merges and breaks
    (:func:`mrinav.nav.swarm.swarm_events`)."""
    s, p, sc = state, params, scratch
    sc.forces[...] = 0.0
    sc.radial[...] = 0.0
    sc.g[...] = 0.0
    sc.f2[...] = 0.0
    sc.v2[...] = 0.0
    _step_inputs(actions, p, s, sc)
    for b in range(s.pos.shape[0]):
        record_rho0(b, state, p.tree, ss)
        lo, hi = b, b + 1
        advance_kernel(s.pos[lo:hi], s.vel[lo:hi], s.seg[lo:hi], s.status[lo:hi], s.time[lo:hi], s.peak[lo:hi],
                       s.ramp[lo:hi], p.cycle, p.tree, env_bodies(ss, b), p.phys, ss.wtab[b], p.gvec, p.mdir,
                       s.impulse[lo:hi], sc.forces, sc.radial, sc.g)
        swarm_events(b, p.cycle.repetition_time, _pulse_factor(s.time[b], p.phys), sw, p.tree, p.phys, p.mdir, state,
                     ss, sc.f2, sc.v2)
    _step_filter(p, s, sc)
    _swarm_progress(p, sw, s, ss)
    _observe_batch(sc.every, p, s)
    swarm_observe(sc.every, p, sw, s, ss)
    _step_tail(p, s, opts, sc.every)


@njit
def _swarm_progress(params, sw, state, ss):
    """:func:`_progress_batch` with bodies weighted by their units (dead slots skipped);
    ``ss.delivered`` / ``ss.lost`` accumulate the decided fractions of the dose."""
    route_len = params.route.route_len
    pos, status, target_idx = state.pos, state.status, state.target_idx
    decided, parts, terminated = state.decided, state.parts, state.terminated
    inv = 1.0 / sw.n_units
    for b in range(pos.shape[0]):
        nb = pos.shape[1]
        ti = target_idx[b]
        for i in range(nb):
            if status[b, i] == DEAD or decided[b, i] != 0:
                continue
            w = ss.units[b, i] * inv
            outcome = _body_progress(params, state, b, i, ti, w)
            if outcome == 1:
                ss.delivered[b] += w
            elif outcome == -1:
                ss.lost[b] += w
        parts[b, 0] /= route_len[target_idx[b]]
        done = True
        for i in range(nb):
            if status[b, i] != DEAD and decided[b, i] == 0:
                done = False
        terminated[b] = done


@njit
def swarm_observe(mask, params, sw, state, ss):
    """The swarm columns of the observation (environments in ``mask``): a dead slot's
    per-body columns are zero; per slot, appended: visible (a live body in the tree, 0/1)
    and its magnetic volume over the injected dose (what the size of its signal void
    tells a tracker)."""
    nbatch, nb, dim = state.pos.shape
    per = 6 * dim + 8 + ((2 + dim) if params.privileged else 0)
    base = nb * per + dim
    obs = state.obs
    inv = 1.0 / sw.n_units
    for b in range(nbatch):
        if not mask[b]:
            continue
        for i in range(nb):
            if state.status[b, i] == DEAD:
                for j in range(i * per, (i + 1) * per):
                    obs[b, j] = 0.0
                obs[b, base + 2 * i] = 0.0
                obs[b, base + 2 * i + 1] = 0.0
            else:
                obs[b, base + 2 * i] = 1.0 if state.status[b, i] == 0 else 0.0
                obs[b, base + 2 * i + 1] = ss.units[b, i] * inv


@njit
def swarm_reset_observe(mask, params, sw, state, ss):
    """After :func:`navigate_reset`: every slot one unit (:func:`mrinav.nav.swarm.swarm_reset`)
    and the swarm observation columns."""
    swarm_reset(mask, sw, ss)
    swarm_observe(mask, params, sw, state, ss)


# ---------------------------------------------------------------------------------------
# The core object
# ---------------------------------------------------------------------------------------


#: ``id → params`` of the :class:`CoreParams` built for swarm scenarios
#: (:func:`mrinav.envs.navigate.core_params`): a core built from them without ``swarm`` would
#: run the bodies without their pair forces (those move to the swarm's pair drift), so it is refused.
SWARM_PARAMS: dict = {}


class NavigateCore:
    """State arrays of ``num_envs`` navigation environments and their step/reset calls.

    The state is one :class:`CoreState` (``core.state``); its arrays are also attributes
    (``core.pos`` …). They are fixed for the core's lifetime (the compiled step is bound to
    them, see the module docstring): write into them (``core.episode[m] += 1``); assigning
    another array raises."""

    #: attributes bound into the compiled calls (fixed after construction)
    _FIXED = frozenset(CoreState._fields) | {"p", "state", "num_envs", "random_target", "target_index", "swarm",
                                              "swarm_state", "motion", "counters", "h_step", "scratch", "opts", "snap",
                                              "size_index", "bank"}

    def __init__(self, params: CoreParams, num_envs: int, random_target: bool, target_index: int,
                 parallel: bool = False, ladder=None, swarm=None, snapshots: bool = False):
        if swarm is None and id(params) in SWARM_PARAMS and SWARM_PARAMS[id(params)] is params:
            raise ValueError("NavigateCore: these params are of a swarm scenario (bodies merge and break); pass "
                             "swarm=mrinav.envs.navigate.swarm_core_params(scenario)")
        if not params.kf_iso.cycle_time > 0.0:
            raise ValueError("NavigateCore: params.kf must have the per-axis structure of "
                             "mrinav.nav.tracking.kf_model (params.kf_iso = isotropic_params(kf) with cycle_time > 0)")
        self.p = params
        #: the scenario's :class:`~mrinav.envs.ladder.LadderOptions` (rung-only behaviour, in
        #: NumPy after the compiled calls) or None
        self.ladder = ladder
        #: the :class:`~mrinav.nav.swarm.SwarmParams` of a scenario whose bodies merge and
        #: break (its own compiled step, :func:`navigate_step_swarm`), or None
        self.swarm = swarm
        self.parallel = bool(parallel)
        self.num_envs = B = int(num_envs)
        self.random_target = bool(random_target)
        self.target_index = int(target_index)
        self.state = new_state(B, params.dim, params.n_bodies, params.latency, params.privileged, ladder, swarm)
        self.__dict__.update(self.state._asdict())
        self._actions = np.zeros((B, params.dim))
        self._mask = np.zeros(B, dtype=np.bool_)
        #: the step's work arrays (:class:`Scratch`)
        self.scratch = new_scratch(B, params.n_bodies, params.dim)
        self._reset = Bound(navigate_reset, self._mask, self.random_target, self.target_index, params, self.state,
                            ladder_reset_of(params, ladder), self.scratch)
        #: the history rows the step writes (``snapshots``: [B, :func:`snapshot_width`], else
        #: [0, width]: none); :meth:`snapshot` reads one
        self.snap = np.zeros((B if snapshots else 0, snapshot_width(params.dim, params.n_bodies)))
        heat = route = False
        self._extras = None
        if ladder is not None and ladder.obs_size(params.dim, params.n_bodies) > 0:
            heat, route = bool(ladder.heat_obs), bool(ladder.route_obs)
            self._extras = Bound(_ladder_extras_batch, self.scratch.every, params, self.state, heat, route)
        #: what the step writes besides the state (:class:`StepOptions`)
        self.opts = StepOptions(heat_obs=heat, route_obs=route, snap=self.snap)
        entry = MOTION_V1.get(id(params))
        #: the :class:`MotionV1` record of a v1 scenario (None: the v0 motion)
        self.motion = entry[1] if entry is not None and entry[0] is params else None
        #: v1 integrator counters per environment [B, 3] (accepted steps, rejected steps, events)
        self.counters = np.zeros((B, 3), dtype=np.int64)
        #: v1 step-size memory per environment [B] [s] (the integrator's estimate of the next
        #: step size at the end of the last cycle, proposed first in the next; 0 after a reset)
        self.h_step = np.zeros(B)
        #: each environment's row of :attr:`bank` (a ``mobility_range`` rung; drawn at reset)
        self.size_index = np.zeros(B, dtype=np.int64)
        #: the :class:`BodyBank` of a ``mobility_range`` rung, or None (the scenario's bodies)
        self.bank = None
        self._cardiac = None
        if ladder is not None and getattr(ladder, "cardiac_obs", False):
            col = observation_layout(params, ladder, swarm)["cardiac_phase"].slice(0).start
            self._cardiac = Bound(_cardiac_batch, self.scratch.every, params, self.state, col)
        if ladder is not None and getattr(ladder, "mobility_range", None) is not None:
            if self.motion is None:
                raise ValueError("NavigateCore: a per-episode body (mobility_range) needs the v1 body motion "
                                 "(physics = 'v1')")
            self.bank = body_bank(params, ladder)
        # one compiled call per step on every path: motion, filter, reward, observation, the
        # ladder's columns and the history rows (the serial and the parallel driver)
        if self.bank is not None:       # serial driver only (per-environment bodies)
            self.swarm_state = None
            self._step = self._step_parallel = Bound(navigate_step_v1_sized, self._actions, params, self.motion,
                                                     self.bank, self.size_index, self.state, self.counters,
                                                     self.h_step, self.scratch, self.opts)
        elif self.motion is not None:
            if swarm is not None:
                raise ValueError("NavigateCore: the v1 motion does not run swarm scenarios")
            self.swarm_state = None
            self._step = Bound(navigate_step_v1, self._actions, params, self.motion, self.state, self.counters,
                               self.h_step, self.scratch, self.opts)
            self._step_parallel = Bound(navigate_step_v1_parallel, self._actions, params, self.motion, self.state,
                                        self.counters, self.h_step, self.opts)
        elif swarm is None:
            self.swarm_state = None
            self._step = Bound(navigate_step, self._actions, params, self.state, self.scratch, self.opts)
            self._step_parallel = Bound(navigate_step_parallel, self._actions, params, self.state, self.opts)
        else:
            from mrinav.nav.swarm import new_swarm_state

            self.swarm_state = new_swarm_state(B, params.n_bodies, params.tree.lens.shape[0], params.wtab.shape[2])
            self._step = self._step_parallel = Bound(navigate_step_swarm, self._actions, params, swarm, self.state,
                                                     self.swarm_state, self.scratch, self.opts)
            self._swarm_reset = Bound(swarm_reset_observe, self._mask, params, swarm, self.state, self.swarm_state)
            self._swarm_observe = Bound(swarm_observe, self._mask, params, swarm, self.state, self.swarm_state)
        self._ready = True

    def __setattr__(self, name, value):
        if name in self._FIXED and self.__dict__.get("_ready") and value is not self.__dict__.get(name):
            raise AttributeError(f"NavigateCore.{name} is bound into the compiled step: write into the array "
                                 f"({name}[...] = value) or build a new core")
        object.__setattr__(self, name, value)

    def reset(self, mask: np.ndarray) -> None:
        """Reset the environments in ``mask`` (keys and episode counters set by the caller)."""
        self._mask[...] = mask
        self._reset()       # with the task ladder's heat and phase rules
        self.h_step[self._mask] = 0.0       # the v1 step-size memory starts afresh
        if self.swarm is not None:
            self._swarm_reset()
        if self.bank is not None:
            draw_body_sizes(self, mask)
        self.write_extras()

    def step(self, actions: np.ndarray) -> None:
        """One MRI cycle for every environment (results in ``obs``, ``parts``, ``terminated``)."""
        self._actions[...] = np.reshape(actions, self._actions.shape)
        self._advance()

    def step_one(self, action: np.ndarray) -> None:
        """:meth:`step` of a single-environment core from its action [dim] (shape checked by
        the caller)."""
        self._actions[0] = action
        self._advance()

    def _advance(self) -> None:
        if self.parallel and self.num_envs >= PARALLEL_MIN_ENVS and numba.get_num_threads() > 1:
            self._step_parallel()
        else:
            self._step()
        if self._cardiac is not None:       # the ECG-gating columns (ladder cardiac_obs)
            self._cardiac()

    def snapshot(self, b: int = 0) -> dict:
        """Environment ``b``'s history entry after the last step (:func:`snapshot_fields`;
        needs ``snapshots=True``)."""
        return snapshot_fields(self.snap[b], self.p.dim, self.p.n_bodies)

    def write_extras(self) -> None:
        """Rewrite the task ladder's appended observation columns of every environment from
        the state (:func:`_ladder_extras_batch`; no-op for scenarios without them)."""
        if self._extras is not None:
            self._extras()
        if self._cardiac is not None:
            self._cardiac()

    def observe(self, mask: np.ndarray) -> None:
        """Rewrite the observations of the environments in ``mask`` from the state."""
        self._mask[...] = mask
        _observe_batch(self._mask, self.p, self.state)
        if self.swarm is not None:
            self._swarm_observe()

    def state_arrays(self) -> dict:
        """Every state array by name (the :class:`CoreState` fields; with a swarm also the
        :class:`~mrinav.nav.swarm.SwarmState` fields prefixed ``sw_``), not copied."""
        out = dict(self.state._asdict())
        if self.swarm_state is not None:
            out.update({"sw_" + k: v for k, v in self.swarm_state._asdict().items()})
        if self.bank is not None:
            out["size_index"] = self.size_index
        if self.motion is not None:
            out["h_step"] = self.h_step
        return out

    def state_copy(self) -> dict:
        """A deep copy of every state array (for the reference comparison and snapshots;
        names as :meth:`state_arrays`)."""
        return {k: v.copy() for k, v in self.state_arrays().items()}


def navigate_step_ref(core: NavigateCore, actions: np.ndarray) -> dict:
    """NumPy reference of one :meth:`NavigateCore.step` from the core's current state.

    Does not modify ``core``. Returns the new state arrays (same names as the core's
    attributes, plus ``obs``, ``parts``, ``terminated``). The observation uses
    :func:`mrinav.nav.vessels`-style queries in NumPy.
    """
    p = core.p
    st = core.state_copy()
    B, nb, d = st["pos"].shape
    a = np.clip(np.asarray(actions, dtype=float).reshape(B, d), -1.0, 1.0)
    st["last_action"] = a
    st["peak"], st["ramp"], st["rms"] = gradient_pulses_ref(a, p.scanner, st["rms"])
    cnt = (st["episode"] << np.uint64(32)) | st["k"].astype(np.uint64)
    keys = st["keys"][:, None] ^ (np.arange(nb, dtype=np.uint64)[None, :] << np.uint64(56))
    z, ok = measure_ref(st["pos"].reshape(B * nb, d), keys.reshape(-1), np.repeat(cnt, nb), p.noise.std,
                        p.noise.dropout)
    z, ok = z.reshape(B, nb, d), ok.reshape(B, nb) & (st["status"] == 0) & imaged(st["k"], p.noise.every)[:, None]
    if core.bank is not None:
        m, bb = core.motion, core.bank.bodies
        outs = []
        for b in range(B):
            j = int(st["size_index"][b])
            bodies = BodyParams(*(np.ascontiguousarray(getattr(bb, f)[j]) for f in BodyParams._fields))
            sl = slice(b, b + 1)
            outs.append(advance_cycle_v1_ref(st["pos"][sl], st["vel"][sl], st["seg"][sl], st["status"][sl],
                                             st["time"][sl], st["peak"][sl], st["ramp"][sl], p.cycle, p.tree, m.junc,
                                             bodies, m.phys, core.bank.wtab[j], p.gvec, p.mdir, m.integ,
                                             step=st["h_step"][sl])[:6])
        pos, vel, seg, status, time, impulse = (np.concatenate([o[q] for o in outs]) for q in range(6))
    elif core.motion is None:
        pos, vel, seg, status, time, impulse = advance_cycle_ref(st["pos"], st["vel"], st["seg"], st["status"],
                                                                 st["time"], st["peak"], st["ramp"], p.cycle, p.tree,
                                                                 p.bodies, p.phys, p.wtab, p.gvec, p.mdir)
    else:
        m = core.motion
        pos, vel, seg, status, time, impulse, _ = advance_cycle_v1_ref(st["pos"], st["vel"], st["seg"], st["status"],
                                                                       st["time"], st["peak"], st["ramp"], p.cycle,
                                                                       p.tree, m.junc, p.bodies, m.phys, p.wtab,
                                                                       p.gvec, p.mdir, m.integ, step=st["h_step"])
    st.update(pos=pos, vel=vel, seg=seg, status=status, time=time, impulse=impulse)
    for b in range(B):
        out = tracker_step_ref(st["x_lag"][b], st["P_lag"][b], st["zbuf"][b], st["okbuf"][b], st["ubuf"][b],
                               int(st["k"][b]), p.latency, np.tile(impulse[b], (nb, 1)), z[b], ok[b], p.kf)
        (st["x_lag"][b], st["P_lag"][b], st["zbuf"][b], st["okbuf"][b], st["ubuf"][b], st["x_est"][b],
         st["P_est"][b]) = out
    st["k"] = st["k"] + 1
    starts, dirs, lens = p.tree.starts, p.tree.dirs, p.tree.lens
    route = p.route
    parts = np.zeros((B, 3))
    parts[:, 2] = -EFFORT_WEIGHT * np.mean(a**2, axis=1)
    ti = st["target_idx"]
    target = route.leaves[ti]
    prog, dec = st["progress"], st["decided"]
    s_ax = np.einsum("bnd,bnd->bn", pos - starts[seg], dirs[seg])
    onr = route.on_route[ti[:, None], seg]
    und = dec == 0
    newp = route.route_cum[ti[:, None], seg] + np.clip(s_ax, 0.0, lens[seg])
    upd = und & onr
    parts[:, 0] = np.where(upd, newp - prog, 0.0).sum(axis=1) / nb / route.route_len[ti]
    prog = np.where(upd, newp, prog)
    in_target = und & (seg == target[:, None])
    hit = in_target & ((s_ax >= p.scales.arrival_fraction * lens[seg]) | (status != 0))
    wrong = und & ~in_target & (~onr | (status != 0))
    parts[:, 1] = TERMINAL_REWARD / nb * (hit.sum(axis=1) - wrong.sum(axis=1))
    dec = np.where(hit, 1, np.where(wrong, -1, dec))
    st.update(progress=prog, decided=dec, parts=parts, terminated=np.all(dec != 0, axis=1))
    st["obs"] = observe_ref(p, st["x_est"], st["P_est"], pos, seg, a, ti)
    if core.ladder is not None:
        if getattr(core.ladder, "cardiac_obs", False):
            from .ladder import cardiac_columns

            st["obs"] = np.hstack([st["obs"], cardiac_columns(time, p.phys.frequency)])
        st["obs"] = np.hstack([st["obs"], ladder_extras(p, core.ladder, st["x_est"], st["rms"], ti)])
    return st


def navigate_step_swarm_ref(core: NavigateCore, actions: np.ndarray) -> dict:
    """NumPy reference of one :meth:`NavigateCore.step` of a swarm core
    (:func:`navigate_step_swarm`) from its current state; does not modify ``core``.
    Returns the new state arrays (names as :meth:`NavigateCore.state_arrays`)."""
    from mrinav.nav.dynamics import _pulse_factor as _pf

    p, sw = core.p, core.swarm
    st = core.state_copy()
    B, nb, d = st["pos"].shape
    a = np.clip(np.asarray(actions, dtype=float).reshape(B, d), -1.0, 1.0)
    st["last_action"] = a
    st["peak"], st["ramp"], st["rms"] = gradient_pulses_ref(a, p.scanner, st["rms"])
    cnt = (st["episode"] << np.uint64(32)) | st["k"].astype(np.uint64)
    keys = st["keys"][:, None] ^ (np.arange(nb, dtype=np.uint64)[None, :] << np.uint64(56))
    z, ok = measure_ref(st["pos"].reshape(B * nb, d), keys.reshape(-1), np.repeat(cnt, nb), p.noise.std,
                        p.noise.dropout)
    z, ok = z.reshape(B, nb, d), ok.reshape(B, nb) & (st["status"] == 0) & imaged(st["k"], p.noise.every)[:, None]
    impulse = np.zeros((B, d))
    tree = p.tree
    for b in range(B):
        for i in range(nb):
            sg = st["seg"][b, i]
            s_ax = (st["pos"][b, i] - tree.starts[sg]) @ tree.dirs[sg]
            rad = st["pos"][b, i] - tree.starts[sg] - s_ax * tree.dirs[sg]
            st["sw_rho0"][b, i] = np.sqrt(rad @ rad)
        bodies = BodyParams(st["sw_radius"][b], st["sw_moment"][b], st["sw_buoyant"][b], st["sw_mass"][b],
                            st["sw_along"][b], st["sw_across"][b])
        sl = slice(b, b + 1)
        out = advance_cycle_ref(st["pos"][sl], st["vel"][sl], st["seg"][sl], st["status"][sl], st["time"][sl],
                                st["peak"][sl], st["ramp"][sl], p.cycle, tree, bodies, p.phys, st["sw_wtab"][b],
                                p.gvec, p.mdir)
        st["pos"][sl], st["vel"][sl], st["seg"][sl], st["status"][sl], st["time"][sl], impulse[sl] = out
        swarm_events_ref(st, b, p.cycle.repetition_time, float(_pf(float(st["time"][b]), p.phys)), sw, tree, p.phys,
                         p.mdir)
    st["impulse"] = impulse
    for b in range(B):
        out = tracker_step_ref(st["x_lag"][b], st["P_lag"][b], st["zbuf"][b], st["okbuf"][b], st["ubuf"][b],
                               int(st["k"][b]), p.latency, np.tile(impulse[b], (nb, 1)), z[b], ok[b], p.kf)
        (st["x_lag"][b], st["P_lag"][b], st["zbuf"][b], st["okbuf"][b], st["ubuf"][b], st["x_est"][b],
         st["P_est"][b]) = out
    st["k"] = st["k"] + 1
    pos, seg, status = st["pos"], st["seg"], st["status"]
    starts, dirs, lens = tree.starts, tree.dirs, tree.lens
    route = p.route
    parts = np.zeros((B, 3))
    parts[:, 2] = -EFFORT_WEIGHT * np.mean(a**2, axis=1)
    ti = st["target_idx"]
    for b in range(B):
        target = route.leaves[ti[b]]
        for i in range(nb):
            if status[b, i] == DEAD or st["decided"][b, i] != 0:
                continue
            w = st["sw_units"][b, i] / sw.n_units
            sg = seg[b, i]
            s_ax = (pos[b, i] - starts[sg]) @ dirs[sg]
            onr = route.on_route[ti[b], sg]
            if onr:
                newp = route.route_cum[ti[b], sg] + min(max(s_ax, 0.0), lens[sg])
                parts[b, 0] += (newp - st["progress"][b, i]) * w
                st["progress"][b, i] = newp
            if sg == target:
                if s_ax >= p.scales.arrival_fraction * lens[sg] or status[b, i] != 0:
                    st["decided"][b, i] = 1
                    parts[b, 1] += TERMINAL_REWARD * w
                    st["sw_delivered"][b] += w
            elif not onr or status[b, i] != 0:
                st["decided"][b, i] = -1
                parts[b, 1] -= TERMINAL_REWARD * w
                st["sw_lost"][b] += w
        parts[b, 0] /= route.route_len[ti[b]]
    st["parts"] = parts
    st["terminated"] = np.all((status == DEAD) | (st["decided"] != 0), axis=1)
    obs = observe_ref(p, st["x_est"], st["P_est"], pos, seg, a, ti)
    per = 6 * d + 8 + ((2 + d) if p.privileged else 0)
    dead = status == DEAD
    for i in range(nb):
        obs[dead[:, i], i * per:(i + 1) * per] = 0.0
    extra = np.zeros((B, 2 * nb), dtype=np.float32)
    extra[:, 0::2] = np.where(dead, 0.0, (status == 0).astype(float))
    extra[:, 1::2] = np.where(dead, 0.0, st["sw_units"] / sw.n_units)
    st["obs"] = np.hstack([obs, extra]).astype(np.float32)
    return st


def observe_ref(p: CoreParams, x_est, P_est, pos, seg, last_action, target_idx) -> np.ndarray:
    """NumPy reference of the observation rows [B, obs_size] float32."""
    tree, route = p.tree, p.route
    starts, dirs, lens, radii, vmean, div_n, div_c = (tree.starts, tree.dirs, tree.lens, tree.radii, tree.vmean,
                                                      tree.div_n, tree.div_c)
    r_root, l_root, v_ref = p.scales.root_radius, p.scales.root_length, p.scales.reference_speed
    B, nb, d = pos.shape
    rows = []
    for i in range(nb):
        pe = x_est[:, i, :d]
        rel = pe[:, None, :] - starts[None]
        s_all = np.clip(np.einsum("bsd,sd->bs", rel, dirs), 0.0, lens[None])
        dist = np.linalg.norm(rel - s_all[..., None] * dirs[None], axis=2) / radii[None]
        sg = np.argmin(dist, axis=1)
        s = np.einsum("bd,bd->b", pe - starts[sg], dirs[sg])
        R = radii[sg]
        radial = pe - starts[sg] - s[:, None] * dirs[sg]
        onr = route.on_route[target_idx, sg]
        nxt = route.route_next[target_idx, sg]
        has = onr & (nxt >= 0) & np.any(div_n[sg] != 0.0, axis=1)
        sgn = np.where(np.einsum("bd,bd->b", dirs[np.maximum(nxt, 0)], div_n[sg]) > 0, 1.0, -1.0)
        normal = np.where(has[:, None], sgn[:, None] * div_n[sg], 0.0)
        offs = np.where(has, sgn * div_c[sg] / R, 0.0)
        prog = route.route_cum[target_idx, sg] + np.clip(s, 0.0, lens[sg])
        remain = np.where(onr, (route.route_len[target_idx] - prog) / route.route_len[target_idx], 1.0)
        cols = [np.clip(s / lens[sg], -1.0, 2.0)[:, None], radial / R[:, None], x_est[:, i, d:] / v_ref,
                np.sqrt(np.maximum(np.diagonal(P_est[:, i], axis1=1, axis2=2)[:, :d], 0)) / R[:, None],
                np.sqrt(np.maximum(np.diagonal(P_est[:, i], axis1=1, axis2=2)[:, d:], 0)) / v_ref,
                dirs[sg], (R / r_root)[:, None], (vmean[sg] / v_ref)[:, None], (lens[sg] / l_root)[:, None],
                onr[:, None].astype(float), normal, offs[:, None], ((lens[sg] - s) / l_root)[:, None], remain[:, None]]
        if p.privileged:
            st = seg[:, i]
            s2 = np.einsum("bd,bd->b", pos[:, i] - starts[st], dirs[st])
            cols += [(s2 / lens[st])[:, None], (pos[:, i] - starts[st] - s2[:, None] * dirs[st]) / radii[st][:, None],
                     route.on_route[target_idx, st][:, None].astype(float)]
        rows.append(np.hstack(cols))
    rows.append(last_action)
    return np.clip(np.hstack(rows), -OBS_BOUND, OBS_BOUND).astype(np.float32)


def reset_draws_ref(keys, episode, nb, nleaves):
    """NumPy reference of the reset draws (start offset uniforms, target index)."""
    cnt = (np.asarray(episode, dtype=np.uint64) << np.uint64(32)) | RESET_COUNTER
    u_t = hash_uniform_ref(keys, cnt, np.uint64(999))
    return np.minimum((u_t * nleaves).astype(np.int64), nleaves - 1)


refresh_cache(globals(), ("mrinav.nav.scanner", "mrinav.laws", "mrinav.nav.dynamics", "mrinav.nav.tracking", "mrinav.jit",
                         "mrinav.nav.swarm", "mrinav.nav.dynamics_v1"))
