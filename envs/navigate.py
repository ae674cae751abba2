"""``mrinav/Navigate-v0``: steer magnetic agglomerates through a vessel tree with an MRI scanner."""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mrinav.nav import vessels
from mrinav.nav.dynamics import body_params, wall_table
from mrinav.nav.tracking import KFModel, MeasurementNoise, Prior, isotropic_params, kf_model

from ._checks import check_float_actions
from ._core import (EFFORT_WEIGHT, OBS_BOUND, TERMINAL_REWARD, CoreParams, NavigateCore, Scales, Start,
                    _observe_batch, observation_layout, route_tables, snapshot_fields)
from .layout import ObservationLayout
from .scenarios import Scenario, apply_overrides, resolve_scenario


def core_params(scn: Scenario, privileged: bool = False, world=None) -> CoreParams:
    """The constant kernel records of a scenario (:class:`mrinav.envs._core.CoreParams`).

    ``world``: a :class:`mrinav.envs.mismatch.Perturbation` (None: nominal). The simulated
    world — the flow in the tree, the bodies, their motion plan and wall factors, the
    tracking noise and latency — is then that of ``world.apply(scn)``; the tracker (Kalman
    model and prior), the observation units and everything else stay those of ``scn``, the
    world the controllers were built for.
    """
    real = scn if world is None or world.nominal else world.apply(scn)
    if real is not scn and scn.swarm is not None:
        raise ValueError(f"scenario {scn.name!r}: mismatch worlds are not available for swarm scenarios "
                         "(their pair forces are built for the nominal bodies)")
    tree, flow = scn.tree, scn.flow
    ta = vessels.tree_arrays(tree, real.flow)
    if scn.swarm is None:
        pl = real.motion_plan()
    else:   # terms and dipole cutoff for every body size the swarm can form (chains of 1 … N units)
        from mrinav.nav.dynamics import motion_plan
        from mrinav.nav.swarm import chain_bodies

        pl = motion_plan(chain_bodies(scn.bodies[0], len(scn.bodies)), tree, flow, scn.scanner, scn.fluid,
                         substeps=sum(scn.substeps), inertial=scn.inertial)
        # the pair forces move to the swarm's adaptive pair drift (mrinav.nav.swarm.pair_drift)
        pl = {**pl, "phys": pl["phys"]._replace(dipole_cutoff=0.0)}
    d = tree.dim
    mdir = np.zeros(d)
    mdir[-1] = 1.0  # B0 along the last axis (the bore axis z in 3-D; in 2-D the in-plane y axis)
    kf = kf_model(d, scn.scanner.repetition_time, scn.mobility(), scn.tracking.process_noise,
                  scn.tracking.noise_std)
    r0, l0, v0 = observation_scales(scn)
    bodies = body_params(real.bodies, scn.fluid)
    trk, real_trk = scn.tracking, real.tracking
    cycle = scn.scanner.cycle(scn.substeps)
    params = CoreParams(
        dim=int(d), n_bodies=len(scn.bodies), latency=int(real_trk.latency_cycles), privileged=bool(privileged),
        scanner=scn.scanner.params(), cycle=cycle, tree=ta, bodies=bodies,
        phys=pl["phys"], wtab=wall_table(bodies.hydrodynamic_radius, ta.radii),
        gvec=np.asarray(scn.gravity, dtype=float), mdir=mdir,
        kf=KFModel(**{k: np.ascontiguousarray(kf[k]) for k in "FBHQR"}), kf_iso=isotropic_params(kf),
        noise=MeasurementNoise(std=float(real_trk.noise_std), dropout=float(real_trk.dropout_probability),
                               every=int(real_trk.image_every)),
        prior=Prior(position_std=float(trk.initial_position_std), velocity_std=float(trk.initial_velocity_std)),
        route=route_tables(tree),
        start=Start(axial=float(scn.start_axial), spacing=float(scn.start_spacing), spread=float(scn.start_spread)),
        scales=Scales(root_radius=r0, root_length=l0, reference_speed=v0,
                      arrival_fraction=float(scn.arrival_fraction)))
    if scn.swarm is not None:
        from ._core import SWARM_PARAMS

        SWARM_PARAMS[id(params)] = params
    if scn.physics == "v1":
        from ._core import MOTION_V1

        MOTION_V1[id(params)] = (params, motion_v1(scn, params))
    return params


def observation_scales(scn: Scenario) -> tuple[float, float, float]:
    """The observation's scales of a scenario: the root segment's radius R0 [m], length L0 [m]
    and mean flow speed v0 [m/s] (of the nominal flow)."""
    tree = scn.tree
    return float(tree.radii[tree.root]), float(tree.lengths[tree.root]), float(scn.flow.mean_speeds[tree.root])


#: Arguments of the navigation environments that are not scenario overrides (the
#: environment's own, and the vector and SB3 envs').
ENV_ARGUMENTS = ("privileged", "render_mode", "progress_weight", "terminal_reward", "effort_weight", "world",
                 "num_envs", "max_episode_steps", "parallel", "render_envs")


def layout_of(env_id: str, **kwargs: Any) -> ObservationLayout:
    """The :class:`~mrinav.envs.layout.ObservationLayout` of ``gym.make(env_id, **kwargs)``
    (a navigation id), from its registration and the arguments, without building the
    environment (no compiled code runs); equal to that environment's ``observation_layout``."""
    import gymnasium as gym

    spec = gym.spec(env_id)
    if not str(spec.entry_point).startswith("mrinav.envs.navigate:"):
        raise ValueError(f"layout_of: {env_id!r} is not a navigation id (mrinav/Navigate-*)")
    kw = {**spec.kwargs, **kwargs}
    scenario = kw.pop("scenario", "phantom")
    privileged = bool(kw.pop("privileged", False))
    for k in ENV_ARGUMENTS:
        kw.pop(k, None)
    scn = resolve_scenario(scenario, kw)
    return ObservationLayout.build(scn.tree.dim, len(scn.bodies), privileged, scn.ladder, scn.swarm,
                                   observation_scales(scn))


def motion_v1(scn: Scenario, params: CoreParams):
    """The :class:`mrinav.envs._core.MotionV1` record of a ``physics = "v1"`` scenario."""
    from mrinav.config import ConfigError
    from mrinav.nav import dynamics_v1 as v1

    from ._core import MotionV1

    if scn.swarm is not None:
        raise ConfigError(f"physics = 'v1': not available for the swarm scenario {scn.name!r} (bodies merge and break)")
    junc = v1.junction_arrays(params.tree)
    v1.check_tree(params.tree, junc)
    inertial, _ = v1.inertial_v1(params.bodies, params.phys.viscosity, scn.scanner.repetition_time)
    if scn.inertial is not None:
        inertial = bool(scn.inertial)
    tol = v1.DEFAULT_TOLERANCE if scn.tolerance is None else float(scn.tolerance)
    integ = v1.integrator(params.tree, tol)
    phys = params.phys._replace(inertial=bool(inertial))
    if scn.field_source is not None:
        phys = phys._replace(**field_source_v1(scn)._asdict())
    return MotionV1(junc=junc, phys=phys, integ=integ)


def field_source_v1(scn: Scenario):
    """The :class:`mrinav.nav.sources.NavSource` of a scenario's field source: a held one sees
    the scanner's ``B0`` along the moment axis (the last axis) added to its ``bias_field``."""
    from mrinav.nav.sources import nav_source

    rec, d = scn.field_source, scn.tree.dim
    bias = np.asarray(rec.bias_field, dtype=float).copy()
    if scn.field_source_held:
        bias[d - 1] += float(scn.scanner.b0)
    return nav_source(rec, scn.bodies, d, scn.field_source_held, bias)


def swarm_core_params(scn: Scenario):
    """The :class:`~mrinav.nav.swarm.SwarmParams` of a scenario with ``swarm`` options, or None."""
    if scn.swarm is None:
        return None
    from mrinav.nav.dynamics import motion_plan
    from mrinav.nav.swarm import chain_bodies, swarm_params

    bodies = chain_bodies(scn.bodies[0], len(scn.bodies))
    pl = motion_plan(bodies, scn.tree, scn.flow, scn.scanner, scn.fluid, substeps=sum(scn.substeps),
                     inertial=scn.inertial)
    return swarm_params(scn.swarm, scn.bodies[0], len(scn.bodies), scn.tree.radii, scn.fluid.viscosity, scn.fluid,
                        bodies=bodies, dipole_cutoff=pl["phys"].dipole_cutoff)


class PlantView:
    """What a planning reference may read of a :class:`NavigateEnv`'s plant, without
    changing it: the kernel records (:attr:`params`, :attr:`ladder`, :attr:`target_mode`,
    :attr:`max_steps`) and, per call, a copy of every state array (:meth:`state`). The
    environment's generator (the future draws of a reset) is not part of it; the state's
    hash keys are, and a planner that wants its rollouts' measurement draws independent of
    the episode's sets its own."""

    def __init__(self, env: "NavigateEnv"):
        self._env = env

    @property
    def params(self) -> CoreParams:
        """The current episode's :class:`mrinav.envs._core.CoreParams` (the world's)."""
        return self._env.params

    @property
    def ladder(self):
        """The scenario's :class:`mrinav.envs.ladder.LadderOptions` (or None)."""
        return self._env.scenario.ladder

    @property
    def target_mode(self) -> tuple[bool, int]:
        """(random target, fixed target's index into the leaves), as the core is built."""
        return _target_index(self._env.scenario)

    @property
    def max_steps(self) -> int:
        """The scenario's episode length [cycles]."""
        return int(self._env.scenario.max_episode_steps)

    def state(self) -> dict:
        """A copy of every state array (:meth:`mrinav.envs._core.NavigateCore.state_copy`)."""
        return self._env.core.state_copy()


def _target_index(scn: Scenario) -> tuple[bool, int]:
    if scn.target == "random":
        return True, 0
    return False, int(np.flatnonzero(scn.tree.leaves == int(scn.target))[0])


def key_from(rng: np.random.Generator) -> np.uint64:
    """An environment's hash key, drawn from its seeded generator."""
    return np.uint64(int(rng.integers(0, 2**63 - 1)))


#: The keys ``reset(options=...)`` accepts (see the ``NavigateEnv`` docstring).
RESET_OPTIONS = ("target", "start_offset", "body")


def reward_weights(progress_weight: float, terminal_reward: float, effort_weight: float) -> np.ndarray | None:
    """Multipliers of the kernels' reward parts (progress, terminal, effort), or None for
    the defaults (1, :data:`~mrinav.envs._core.TERMINAL_REWARD`,
    :data:`~mrinav.envs._core.EFFORT_WEIGHT`), whose rewards are then the kernels' own sum."""
    w = {"progress_weight": progress_weight, "terminal_reward": terminal_reward, "effort_weight": effort_weight}
    for k, v in w.items():
        if not np.isfinite(float(v)):
            raise ValueError(f"{k} = {v!r}: allowed a finite number")
    if (float(progress_weight), float(terminal_reward), float(effort_weight)) == (1.0, TERMINAL_REWARD,
                                                                                   EFFORT_WEIGHT):
        return None
    return np.array([float(progress_weight), float(terminal_reward) / TERMINAL_REWARD,
                     float(effort_weight) / EFFORT_WEIGHT])


def check_reset_options(options: dict | None, params: CoreParams, where: str, allow_body: bool = True) -> dict:
    """Validated ``reset(options=...)``: ``{"target": leaf position, "start_offset": [nb,
    dim − 1] array, "body": Body}`` (the keys given); ``ValueError`` naming the key and the
    allowed values otherwise."""
    if not options:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"{where}: options must be a dict with keys among {', '.join(RESET_OPTIONS)}, "
                         f"got {type(options).__name__}")
    bad = sorted(set(options) - set(RESET_OPTIONS))
    if bad:
        raise ValueError(f"{where}: unknown reset option {bad[0]!r} (allowed: {', '.join(RESET_OPTIONS)})")
    out: dict = {}
    leaves = params.route.leaves.tolist()
    if options.get("target") is not None:
        t = options["target"]
        if isinstance(t, (bool, np.bool_)) or not isinstance(t, (int, np.integer)) or int(t) not in leaves:
            raise ValueError(f"{where}: options['target'] = {t!r}: allowed a leaf segment index {leaves}")
        out["target"] = leaves.index(int(t))
    if options.get("start_offset") is not None:
        nb, d = params.n_bodies, params.dim
        try:
            f = np.asarray(options["start_offset"], dtype=float)
            if d == 2 and f.shape == (nb,):
                f = f[:, None]
            elif d == 3 and f.ndim == 0:
                f = np.array([float(f), 0.0])
            f = np.broadcast_to(f, (nb, d - 1)).copy()
        except (TypeError, ValueError):
            raise ValueError(f"{where}: options['start_offset'] = {options['start_offset']!r}: allowed a number "
                             f"or per-body values, shape broadcastable to (n_bodies, dim - 1) = ({nb}, {d - 1})"
                             ) from None
        if not np.isfinite(f).all() or np.any(np.linalg.norm(f, axis=1) > 1.0):
            raise ValueError(f"{where}: options['start_offset'] = {np.asarray(options['start_offset']).tolist()}: "
                             "allowed lateral offsets within [-1, 1] of the free lumen radius (|offset| <= 1)")
        out["start_offset"] = f
    if options.get("body") is not None:
        if not allow_body:
            raise ValueError(f"{where}: options['body'] is not supported here (the vector env autoresets "
                             "inside step, where a per-episode body cannot be swapped back; a swarm task's "
                             "bodies are its units); build the environment with body=... instead")
        from mrinav.config import ConfigError
        from mrinav.nav.body import body as make_body

        try:
            out["body"] = make_body(options["body"])
        except ConfigError as e:
            raise ValueError(f"{where}: options['body']: {e}") from None
        except (TypeError, AttributeError):   # not a name, a path, a Body or a dict
            raise ValueError(f"{where}: options['body'] = {options['body']!r}: allowed a body preset name, a "
                             "mrinav.nav.body.Body or a dict of its fields") from None
    return out


def _lateral_basis(direction: np.ndarray) -> list[np.ndarray]:
    """The root's lateral unit vectors, as :func:`mrinav.envs._core.navigate_reset` builds them."""
    d = np.asarray(direction, dtype=float)
    if d.shape[0] == 2:
        return [np.array([-d[1], d[0]])]
    t = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = t - (t @ d) * d
    e1 = e1 / np.sqrt(e1[0] ** 2 + e1[1] ** 2 + e1[2] ** 2)
    e2 = np.array([d[1] * e1[2] - d[2] * e1[1], d[2] * e1[0] - d[0] * e1[2], d[0] * e1[1] - d[1] * e1[0]])
    return [e1, e2]


def apply_reset_options(core: NavigateCore, mask: np.ndarray, opts: dict) -> None:
    """After ``core.reset(mask)``: set the target and the lateral start offsets of the
    environments in ``mask`` and rewrite their observations (other reset draws unchanged)."""
    if "target" not in opts and "start_offset" not in opts:
        return
    m = np.asarray(mask, dtype=bool)
    p = core.p
    if "target" in opts:
        core.target_idx[m] = int(opts["target"])
    if "start_offset" in opts:
        root = int(np.flatnonzero(p.tree.parent < 0)[0])
        start, direction = p.tree.starts[root], p.tree.dirs[root]
        basis = _lateral_basis(direction)
        for i in range(p.n_bodies):
            ax = p.start.axial + i * p.start.spacing
            free = max(float(p.tree.radii[root]) - float(p.bodies.hydrodynamic_radius[i]), 0.0)
            x = start + ax * direction
            for j, e in enumerate(basis):
                x = x + (opts["start_offset"][i, j] * free) * e
            core.pos[m, i] = x
    _observe_batch(m, p, core.state)
    if core.swarm is not None:
        core.observe(m)
    core.write_extras()


class NavigateEnv(gym.Env):
    """Steer one or more magnetic agglomerates from the root of a vessel tree into a target leaf.

    ## Description

    Blood carries the agglomerate(s) down a branching vessel tree (Poiseuille flow solved on
    the network). An MRI scanner alternates, every repetition time ``TR``, a tracking phase
    (imaging, no propulsion) with a propulsion phase in which the commanded gradient pulls
    the saturated body with ``F = M_s V_m G``. The controller cannot beat the flow; it must
    move the body across the stream to the target side of each flow divider before the
    junction. It sees only a Kalman-filter estimate (noisy, late, sometimes missing images),
    never the true state. One step is one MRI cycle.

    ## Action Space

    ``Box(-1, 1, (dim,), float32)``: the gradient command per axis as a fraction of the
    scanner's per-axis limit ``G_max``. The scanner saturates it, derates it to respect the
    coil-heating RMS limit, and ramps it at the slew-rate limit. Finite values outside the
    box are clipped; NaN or ±inf raise ``ValueError`` naming the action.

    ## Observation Space

    ``Box(-100, 100, (n_bodies · (6·dim + 8 [+ dim + 2 privileged]) + dim,), float32)``.
    Per body, with the segment the *estimate* lies in (``R``, ``L`` its radius and length;
    ``R0``, ``L0``, ``v0`` of the root):

    | index (per body) | observation | unit |
    |---|---|---|
    | 0 | axial position of the estimate in its segment, s/L | - |
    | 1 … dim | lateral offset of the estimate from the axis / R | - |
    | next dim | estimated drift velocity / v0 | - |
    | next dim | position standard deviation per axis / R | - |
    | next dim | velocity standard deviation per axis / v0 | - |
    | next dim | segment axis direction | - |
    | next 4 | R/R0, mean flow speed/v0, L/L0, segment on the route (0/1) | - |
    | next dim | unit normal of the next flow divider toward the route's child (0 off route) | - |
    | next 3 | divider offset / R toward that side, distance to the segment end / L0, remaining route fraction | - |
    | privileged only: next 2 + dim | true s/L, true lateral offset / R, true segment on route | - |

    followed by the last applied (clipped) command (``dim``). ``env.observation_layout``
    (:class:`mrinav.envs.ObservationLayout`) names every field with its slices, unit and
    whether it is privileged, including the fields a scenario appends (docs/environments.md).

    ## Info

    ``info`` carries ground truth for logging and evaluation (the true segment, the outcome,
    the reward parts, with ``privileged`` the true positions); a controller may see only
    ``target_segment``, ``sim_time_s`` and ``gradient_T_per_m``
    (:data:`mrinav.envs.INFO_FIELDS` lists every key and whether a controller may see it;
    :class:`mrinav.envs.wrappers.ObservableInfo` strips the rest).

    ## Rewards

    | part (``info`` key) | value | weight argument (default) |
    |---|---|---|
    | ``reward_progress`` | ``progress_weight`` · route length gained this cycle / route length (mean over bodies) | ``progress_weight`` (1.0) |
    | ``reward_terminal`` | +``terminal_reward`` per body (÷ n_bodies) arriving in the target leaf, −``terminal_reward`` per body entering a wrong branch | ``terminal_reward`` (10.0) |
    | ``reward_effort`` | −``effort_weight`` · mean(a²) | ``effort_weight`` (0.01) |

    The reward is their sum. The kernels compute the parts with the defaults
    (:data:`~mrinav.envs._core.TERMINAL_REWARD`, :data:`~mrinav.envs._core.EFFORT_WEIGHT`);
    other weights rescale the parts after the kernel (with the defaults the rewards are the
    kernels' own, bitwise). The registered ``reward_threshold`` (8.0) assumes the defaults.

    ## Starting State

    Bodies start ``start_axial`` into the root (successive bodies ``start_spacing`` further),
    at a lateral offset uniform within ``start_spread`` of the free lumen radius. The filter
    starts on the axis, drifting at the root's mean speed, with the configured prior.

    ``reset(seed=None, options=None)`` takes these ``options`` for one episode (any other key
    is a ``ValueError`` naming it; every value is validated):

    | key | value | effect |
    |---|---|---|
    | ``target`` | a leaf segment index (``scenario.tree.leaves``) | the episode's target leaf, instead of the scenario's (or the random draw) |
    | ``start_offset`` | lateral offset as a fraction of the free lumen radius ``R − a_h``: a number, per body (2-D: ``(n_bodies,)``), or per body and lateral axis ``(n_bodies, dim − 1)``; each body's offset vector within the unit disc | the bodies' lateral start positions, instead of the random draw (3-D: a number is an offset along the first lateral axis) |
    | ``body`` | a :data:`mrinav.nav.body.BODIES` name, a dict of :class:`mrinav.nav.body.Body` fields or a record | every body of this episode; the kernel records (body parameters, wall-factor table, plan, filter model) are rebuilt for it (cached), and the next reset without ``body`` returns to the scenario's body |

    Options leave the other reset draws unchanged (a seed gives the same episode with and
    without ``target``, except for the target). :class:`NavigateVectorEnv` takes ``target``
    and ``start_offset`` (applied to every sub-environment of that reset, not to autoresets);
    ``body`` there is refused.

    ## Episode End

    Terminated when every body has travelled ``arrival_fraction`` (default 0.5) of the target
    leaf's length into it (success) or entered a wrong branch (or left through an outlet). Truncated by the ``TimeLimit`` wrapper at ``max_episode_steps``
    (set at registration per scenario; ``step`` itself never truncates).

    ## Arguments

    ``gym.make("mrinav/Navigate-v0", scenario="phantom", ...)``

    | argument | default | meaning |
    |---|---|---|
    | ``scenario`` | ``"phantom"`` | preset: ``phantom`` (2-D, feasible at 40 mT/m), ``phantom_swarm`` (3 bodies), ``tree3d`` (3-D with gravity, feasible at 400 mT/m), ``artery_clinical`` (infeasible), ``arteriole_bead`` (infeasible), ``bifurcation_heat``, ``tree_lookahead`` (ladder rungs), ``swarm_injection`` (8 agglomerates that merge and break; see ``## Swarm tasks``); or a built :class:`~mrinav.envs.scenarios.Scenario` (the overrides below then apply to it; one that cannot is a ``ConfigError`` naming it) |
    | ``scanner`` | per scenario | ``clinical``, ``enhanced``, ``insert`` or a dict of :class:`mrinav.nav.scanner.Scanner` fields |
    | ``body`` | per scenario | a :data:`mrinav.nav.body.BODIES` name or a dict of :class:`mrinav.nav.body.Body` fields |
    | ``n_bodies`` | per scenario | agglomerates (dipole interactions between close pairs) |
    | ``tracking`` | per scenario | dict of :class:`mrinav.nav.tracking.TrackingConfig` fields |
    | ``target`` | per scenario | a leaf segment index or ``"random"`` (drawn each reset) |
    | ``substeps`` | per scenario | (tracking, propulsion) integration sub-steps per cycle |
    | ``pulsatility`` | 0 | relative amplitude of the quasi-steady pulsatile inlet flow |
    | ``inertial`` | plan decides | force inertial (True) or overdamped (False) body motion |
    | ``arrival_fraction`` | 0.5 | how far into the target leaf (fraction of its length) counts as arrival |
    | ``progress_weight`` | 1.0 | weight of the progress part |
    | ``terminal_reward`` | 10.0 | arrival bonus / wrong-branch penalty per body |
    | ``effort_weight`` | 0.01 | weight of the effort penalty mean(a²) |
    | ``privileged`` | False | append the true position to the observation (ablations only) |
    | ``world`` | None | a :class:`mrinav.envs.mismatch.Perturbation`: step a perturbed physical world (body radius, magnetic volume, flow, tracking noise, latency) with the nominal tracker and observation units (not for swarm scenarios) |
    | ``render_mode`` | None | ``"rgb_array"`` (one off-screen figure updated per frame) or ``"human"`` (a matplotlib window updated in place, drawn by ``reset`` and ``step``) |

    ``env.unwrapped.scenario.feasibility()`` gives the steerability numbers of the preset.

    ## State

    ``get_state()`` returns a copy of the full state (the core's arrays, the generator, the
    episode's history, the episode's body); ``set_state(state)`` writes it back in place, so
    that the same actions reproduce the same rollout bitwise (from this or another instance
    built with the same arguments). For sampling-based planners: ``s = env.get_state()``,
    roll forward, ``env.set_state(s)``. Wrappers' own counters (``TimeLimit``) are not part
    of it: call these on ``env.unwrapped``.

    ## Swarm tasks

    With ``scenario.swarm`` set (``swarm_injection``) bodies merge and break
    (:mod:`mrinav.nav.swarm`): ``n_bodies`` fixed slots, a merged slot dead (its per-body
    observation columns zero); the observation appends, per slot, ``visible`` (0/1) and
    ``magnetic_fraction`` (its share of the dose); rewards weight every body by that share
    (terminal part +10 × the fraction arriving, −10 × the fraction lost); ``info`` adds
    ``delivered_fraction``, ``lost_fraction``, ``units``, ``merges``, ``breaks``, and
    ``success`` is ``delivered_fraction ≥ SwarmOptions.success_fraction`` (0.5). The
    ``body`` reset option is refused. docs/environments.md has the details.

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 15}

    def __init__(self, scenario: str | Scenario = "phantom", *, privileged: bool = False,
                 render_mode: str | None = None, progress_weight: float = 1.0,
                 terminal_reward: float = TERMINAL_REWARD, effort_weight: float = EFFORT_WEIGHT, world=None,
                 **overrides: Any):
        self.scenario = resolve_scenario(scenario, overrides)
        self.privileged = bool(privileged)
        self.world = world
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}: allowed None, 'rgb_array' or 'human'")
        self.render_mode = render_mode
        self.reward_weights = {"progress_weight": float(progress_weight), "terminal_reward": float(terminal_reward),
                               "effort_weight": float(effort_weight)}
        self._w = reward_weights(progress_weight, terminal_reward, effort_weight)
        self.params = core_params(self.scenario, self.privileged, world)
        rnd, ti = _target_index(self.scenario)
        self.swarm = swarm_core_params(self.scenario)
        self.core = NavigateCore(self.params, 1, rnd, ti, ladder=self.scenario.ladder, swarm=self.swarm,
                                 snapshots=True)
        self._base = (self.params, self.core)
        self._body_cores: dict = {}       # per-episode body (reset option) → (params, core)
        self._episode_body = None
        d = self.params.dim
        self.action_space = spaces.Box(-1.0, 1.0, (d,), dtype=np.float32)
        self._action_shape = (d,)
        self._leaves = self.params.route.leaves.tolist()
        #: names, slices and units of the observation's fields (:class:`mrinav.envs.ObservationLayout`)
        self.observation_layout = observation_layout(self.params, self.scenario.ladder, self.scenario.swarm)
        # this instance's metadata carries the layout (gymnasium's wrappers forward metadata)
        self.metadata = {**type(self).metadata, "observation_layout": self.observation_layout}
        n = self.observation_layout.size
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (n,), dtype=np.float32)
        self._history: list[dict] = []
        self._seeded = False
        self._renderer = None

    # -- gymnasium API ---------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        opts = check_reset_options(options, self.params, "Navigate-v0.reset", allow_body=self.swarm is None)
        super().reset(seed=seed)
        self._use_body(opts.get("body"))
        c = self.core
        if seed is not None or not self._seeded:
            c.keys[0] = key_from(self.np_random)
            c.episode[0] = np.uint64(0)
            self._seeded = True
        else:
            c.episode[0] += np.uint64(1)
        c.reset(np.ones(1, dtype=np.bool_))
        apply_reset_options(c, np.ones(1, dtype=np.bool_), opts)
        self._history = [self._snapshot()]
        if self.render_mode == "human":
            self.render()
        return c.obs[0].copy(), self._info()

    def step(self, action):
        c = self.core
        c.step_one(check_float_actions(action, self._action_shape, "Navigate-v0.step"))
        parts = (c.parts[0] if self._w is None else c.parts[0] * self._w).tolist()
        reward = parts[0] + parts[1] + parts[2]      # as NumPy's sum of three: left to right
        # the step wrote this cycle's history row (a core built with snapshots=True); a dict on reading
        snap = c.snap
        self._history.append(snap[0].copy() if snap.shape[0] and self.swarm is None else self._snapshot())
        if self.render_mode == "human":
            self.render()
        return c.obs[0].copy(), reward, bool(c.terminated[0]), False, self._info(parts)

    def _use_body(self, body) -> None:
        """Switch to the core of ``body`` (None: the scenario's), carrying the state arrays over."""
        if body is None and self._episode_body is None:
            return
        if body is None:
            params, core = self._base
        else:
            key = body.model_dump_json() if hasattr(body, "model_dump_json") else repr(body)
            if key not in self._body_cores:
                scn = apply_overrides(self.scenario, body=body)
                params = core_params(scn, self.privileged, self.world)
                rnd, ti = _target_index(scn)
                if len(self._body_cores) >= 4:
                    self._body_cores.pop(next(iter(self._body_cores)))
                self._body_cores[key] = (params, NavigateCore(params, 1, rnd, ti, ladder=scn.ladder,
                                                              snapshots=True), scn)
            params, core, _ = self._body_cores[key]
        if core is not self.core:
            for name, arr in core.state._asdict().items():
                arr[...] = getattr(self.core, name)
        self.params, self.core = params, core
        self._episode_body = body

    def get_state(self) -> dict:
        """A copy of the environment's full state (see ``## State``)."""
        return {"core": self.core.state_copy(), "np_random": copy.deepcopy(self.np_random.bit_generator.state),
                "seeded": self._seeded, "body": self._episode_body, "history": list(self._history)}

    def set_state(self, state: dict) -> None:
        """Restore a :meth:`get_state` copy, writing into the core's arrays in place."""
        self._use_body(state["body"])
        for name, arr in self.core.state_arrays().items():
            arr[...] = state["core"][name]
        self.np_random.bit_generator.state = copy.deepcopy(state["np_random"])
        self._seeded = bool(state["seeded"])
        self._history = list(state["history"])

    def plant_view(self) -> "PlantView":
        """A read-only view of this environment's plant (:class:`PlantView`) for planning
        references: the benchmark loop hands it to controllers with ``plant_access``."""
        return PlantView(self)

    def _info(self, parts=None) -> dict:
        c = self.core
        # decided is −1, 0 or 1 per body: all arrived ⇔ the smallest is 1
        info = {"segment": c.seg[0].copy(), "target_segment": self._leaves[c.target_idx.item(0)],
                "success": min(c.decided[0].tolist()) == 1, "sim_time_s": c.time.item(0),
                "gradient_T_per_m": c.peak[0].copy()}
        if parts is not None:
            info["reward_progress"], info["reward_terminal"], info["reward_effort"] = parts
        if self.swarm is not None:
            ss = c.swarm_state
            info.update(success=bool(ss.delivered[0] >= self.scenario.swarm.success_fraction - 1e-12),
                        delivered_fraction=float(ss.delivered[0]), lost_fraction=float(ss.lost[0]),
                        units=ss.units[0].copy(), merges=int(ss.merges[0]), breaks=int(ss.breaks[0]))
        if self.privileged:
            info["true_position"] = c.pos[0].copy()
        return info

    def _snapshot(self) -> dict:
        c = self.core
        d = self.params.dim
        return {"t": float(c.time[0]), "pos": c.pos[0].copy(), "est": c.x_est[0, :, :d].copy(),
                "cov": c.P_est[0, :, :d, :d].copy(), "action": c.last_action[0].copy(),
                "gradient": c.peak[0].copy(), "segment": c.seg[0].copy(),
                **({} if c.swarm_state is None else {"units": c.swarm_state.units[0].copy(),
                                                     "events": c.swarm_state.events[0].copy(),
                                                     "status": c.status[0].copy()})}

    @property
    def history(self) -> list[dict]:
        """Per-cycle snapshots of the current episode (true and estimated positions, command):
        ``t`` [s], ``pos``, ``est`` [nb, dim] [m], ``cov`` [nb, dim, dim] [m²], ``action``,
        ``gradient`` [dim] [T/m], ``segment`` [nb] (a swarm task adds ``units``, ``events``,
        ``status``)."""
        h, d, nb = self._history, self.params.dim, self.params.n_bodies
        for i in range(len(h) - 1, -1, -1):     # the rows the steps recorded since the last read
            if isinstance(h[i], dict):
                break
            h[i] = snapshot_fields(h[i], d, nb)
        return h

    def render(self):
        """``rgb_array``: the frame [H, W, 3] uint8; ``human``: update the window, None."""
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; use render_mode='rgb_array' or 'human'")
            return None
        from .render import NavigationRenderer

        if self._renderer is None:
            self._renderer = NavigationRenderer(self.scenario, self.params.n_bodies, self.render_mode,
                                                self.metadata["render_fps"])
        return self._renderer.frame(self.history, int(self.params.route.leaves[self.core.target_idx[0]]))

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()


def deprecation_v0(env_id: str) -> None:
    """Warn that a v0 id is superseded by its v1 id (``DeprecationWarning``; its message
    starts with the id, so ``-W "ignore:mrinav/Navigate-:DeprecationWarning"`` silences it)."""
    import warnings

    v1 = env_id[:-2] + "v1"
    warnings.warn(f"{env_id} is deprecated: use {v1} (v1 physics: continuous junctions, error-controlled "
                  f"integration; v0 keeps its fixed sub-steps and junction clamp)", DeprecationWarning, stacklevel=3)


def ignore_v0_deprecation() -> None:
    """Silence the v0 ids' deprecation notices (mrinav's and gymnasium's "out of date" one) in
    the current warning filters: for code that makes v0 environments on purpose (the v0
    benchmarks, their tests under ``simplefilter("error")``)."""
    import warnings

    warnings.filterwarnings("ignore", "mrinav/Navigate-", DeprecationWarning)
    warnings.filterwarnings("ignore", ".*The environment mrinav/Navigate-.* is out of date", DeprecationWarning)


def make_navigate_env_v0(scenario: str | Scenario = "phantom", **kwargs: Any) -> gym.Env:
    """Entry point of ``mrinav/Navigate-v0``: :func:`make_navigate_env` with the v0 motion and
    a ``DeprecationWarning`` naming ``mrinav/Navigate-v1``. A preset without a v0 task
    (:data:`mrinav._registration.NO_V0`) is refused (ConfigError naming its v1 id)."""
    from mrinav._registration import NO_V0, task_id

    deprecation_v0("mrinav/Navigate-v0")
    name = scenario if isinstance(scenario, str) else getattr(scenario, "name", None)
    if name in NO_V0:
        from mrinav.config import ConfigError

        raise ConfigError(f"scenario = {name!r}: no v0 task (it needs the v1 motion); use {task_id(name, 1)} or "
                          "mrinav/Navigate-v1")
    return make_navigate_env(scenario, **kwargs)


def make_task_env_v0(scenario: str, **kwargs: Any) -> gym.Env:
    """Entry point of ``mrinav/Navigate-<scenario>-v0``: :class:`NavigateEnv` with a
    ``DeprecationWarning`` naming the v1 id (no v1 id for the swarm task: no warning)."""
    from mrinav._registration import NO_V1, task_id

    if scenario not in NO_V1:
        deprecation_v0(task_id(scenario, 0))
    return NavigateEnv(scenario, **kwargs)


def make_navigate_env(scenario: str | Scenario = "phantom", **kwargs: Any) -> gym.Env:
    """Entry point of ``mrinav/Navigate-v0``: a :class:`NavigateEnv` in a ``TimeLimit`` of the
    scenario's own ``max_episode_steps`` (so every scenario keeps the limit it has in
    ``mrinav navigate`` and in its per-task id ``mrinav/Navigate-<scenario>-v0``)."""
    from gymnasium.wrappers import TimeLimit

    env = NavigateEnv(scenario, **kwargs)
    return TimeLimit(env, env.scenario.max_episode_steps)
