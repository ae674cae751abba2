"""The controller interface of ``mrinav/Navigate-v0`` and the controller registry.

A controller is built once from a scenario and its settings, then driven by

    ctrl = make_controller("pid", scenario, kp_scale=0.8)
    ctrl.reset(seed)
    action = ctrl.act(observation)          # float32 [dim] in [-1, 1], per cycle

**What a controller may know.** At build time it may use what a real controller at the
scanner knows in advance (:class:`PriorKnowledge`): the vessel map and its nominal flow
(pre-operative angiography and Doppler), the scanner's limits and timing, the imaging
specification (noise, latency, dropouts), the nominal body (its mobility) and the
observation layout. At run time it sees the observation only: never the environment's
``info`` (which carries the true segment), never the reward and never the simulator's
state. The benchmark loop (:mod:`mrinav.bench.controllers`) calls ``act`` with the
observation array alone; the tests check it with a spy controller. A controller marked
:attr:`Controller.privileged` (an *oracle*, for reference rows only) gets the
environment's privileged observation, which appends the true position.

**Limits.** The action is the gradient command per axis as a fraction of ``G_max``.
:meth:`Controller.act` passes every raw command through :class:`CommandLimits` — the
scanner's saturation (``|a_i| ≤ 1``) and slew limit (the scanner plays each cycle's
command as a trapezoid that ramps from 0 at the slew rate ``S`` and back to 0 within the
propulsion phase ``T_p``, see :func:`mrinav.nav.scanner.gradient_pulses`; a plateau above ``S T_p / 2``
cannot be reached and the scanner would cut it to a triangle) — so the scanner never has to
change a controller's command except for the coil-heating (RMS) derating, which depends on
the command history and is measured by the benchmark as ``derated_fraction``. Because every
pulse starts and ends at zero, the waveform puts no limit on the change of the plateau
from one cycle to the next; :attr:`CommandLimits.max_change` is an optional extra rate
limit for scanners that do not return to zero (off by default).

**Registry.** :func:`register_controller` maps a name to a factory
``factory(scenario, **settings) -> Controller`` (a :class:`Controller` subclass is one);
:func:`make_controller` builds by name with validated settings. The names ``nmpc`` and
``oracle`` resolve lazily to :mod:`mrinav.controllers.nmpc`, which registers them when it is
imported; while that module does not exist they are listed as unavailable. Names of the
form ``PREFIX:ARGUMENT`` resolve through a prefix: ``rl:PATH`` (a trained policy, see
:mod:`mrinav.rl.controller`) imports the module of :data:`PREFIX_MODULES`, which registers a
resolver ``ARGUMENT -> factory`` with :func:`register_prefix`; ``py:package.module:factory``
imports a factory by its import path. Installed packages add names through the entry-point
group ``mrinav.controllers`` (:mod:`mrinav.controllers.outside`).
"""

from __future__ import annotations

import abc
import importlib
import importlib.util
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Protocol, runtime_checkable

import numpy as np

from mrinav.nav import vessels
from mrinav.nav.scanner import command_amplitude, pulse_impulse, trapezoid_ramp
from mrinav.config import ConfigError, Record, load

from .outside import entry_point_names, import_factory, load_entry_point, source_of


# ---------------------------------------------------------------------------------------
# Limits
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CommandLimits:
    """The command set the scanner plays unchanged (except for coil-heating derating).

    Built from a :class:`mrinav.nav.scanner.Scanner` by :meth:`from_scanner`.
    """

    dim: int
    """Number of gradient axes [-]."""
    amplitude: float
    """Largest per-axis command ``|a_i|`` [-]: ``min(1, S T_p / (2 G_max))``, the saturation
    ``|G_i| ≤ G_max`` and the slew-limited triangle peak ``S T_p / 2`` of the propulsion phase."""
    max_gradient: float
    """``G_max`` [T/m] per axis."""
    slew_rate: float
    """``S`` [T/m/s] per axis."""
    propulsion_time: float
    """``T_p = D · TR`` [s]."""
    max_change: float | None = None
    """Optional largest change of a per-axis command from one cycle to the next [-];
    None: no rate limit (the scanner's pulses return to zero every cycle)."""

    @classmethod
    def from_scanner(cls, scanner, dim: int, max_change: float | None = None) -> "CommandLimits":
        tp = scanner.propulsion_time
        amp = command_amplitude(scanner.max_gradient, scanner.slew_rate, tp)
        return cls(dim=int(dim), amplitude=float(amp), max_gradient=float(scanner.max_gradient),
                   slew_rate=float(scanner.slew_rate), propulsion_time=float(tp), max_change=max_change)

    def apply(self, command, previous=None) -> np.ndarray:
        """``command`` [dim] limited to the playable set, as float32 [dim].

        Non-finite entries become 0. With :attr:`max_change` and a ``previous`` command,
        the change per axis is clipped too.
        """
        a = np.asarray(command, dtype=np.float64).reshape(-1)
        if a.shape[0] != self.dim:
            raise ValueError(f"command has {a.shape[0]} axes, expected {self.dim}")
        a = np.where(np.isfinite(a), a, 0.0)
        if self.max_change is not None and previous is not None:
            p = np.asarray(previous, dtype=np.float64).reshape(-1)
            a = np.minimum(np.maximum(a, p - self.max_change), p + self.max_change)    # np.clip, cheaper
        out = np.minimum(np.maximum(a, -self.amplitude), self.amplitude).astype(np.float32)
        over = np.abs(out.astype(np.float64)) > self.amplitude     # float32 rounding up
        out[over] = np.nextafter(out[over], np.float32(0.0))
        return out

    def zero(self) -> np.ndarray:
        """The zero command, float32 [dim] (the previous command before an episode's first)."""
        return np.zeros(self.dim, dtype=np.float32)

    def contains(self, action, previous=None, tol: float = 1e-6) -> bool:
        """Whether ``action`` lies in the playable set (with ``tol`` on the bounds)."""
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        ok = a.shape[0] == self.dim and bool(np.all(np.isfinite(a))) and bool(np.all(np.abs(a) <= self.amplitude + tol))
        if ok and self.max_change is not None and previous is not None:
            ok = bool(np.all(np.abs(a - np.asarray(previous, dtype=np.float64)) <= self.max_change + tol))
        return ok


def scale_into_box(u, amplitude: float = 1.0) -> np.ndarray:
    """``u`` scaled down (direction kept) so that ``max |u_i| ≤ amplitude``."""
    u = np.asarray(u, dtype=np.float64)
    m = float(np.max(np.abs(u))) if u.size else 0.0
    return u * (amplitude / m) if m > amplitude else u


# ---------------------------------------------------------------------------------------
# What a controller knows before the procedure
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PriorKnowledge:
    """What a controller at the scanner knows before the procedure (all SI).

    Nothing here depends on the episode's seed: no start position, no noise draw, no
    random target.
    """

    dim: int
    """Spatial dimension (2 or 3) = number of gradient axes."""
    n_bodies: int
    """Agglomerates steered at once."""
    privileged: bool
    """Whether the observation carries the true position (oracle rows only)."""
    tree: vessels.VesselTree
    """The vessel map (pre-operative angiography)."""
    arrays: "vessels.TreeArrays"
    """Flat arrays of the map and its nominal flow (:func:`mrinav.nav.vessels.tree_arrays`:
    starts [m], directions, lengths [m], radii [m], mean_speeds [m/s], children, parent,
    div_normal, div_offset [m])."""
    scanner: Any
    """The scanner (:class:`mrinav.nav.scanner.Scanner`): ``G_max``, slew, RMS limit, TR, duty."""
    tracking: Any
    """The imaging specification (:class:`mrinav.nav.tracking.TrackingConfig`)."""
    body: Any
    """The nominal body (:class:`mrinav.nav.body.Body`) of the first agglomerate."""
    mobility: float
    """Nominal magnetophoretic mobility in the root [m/s per T/m] (the tracker's μ, its
    input matrix ``B``)."""
    target_leaf: int | None
    """The target leaf segment, or None when the scenario draws it at each reset."""
    route: tuple | None
    """Segments from the root to the target leaf (None with a random target)."""
    gravity: np.ndarray
    """Gravitational acceleration [m/s²] (the scanner's orientation is known)."""
    layout: Any
    """The environment's observation layout (:class:`mrinav.envs.ObservationLayout`: field
    names, slices, units, the scales R0, L0, v0)."""
    limits: CommandLimits
    """The playable command set."""
    kf: dict = field(repr=False, default_factory=dict)
    """The tracker's linear model ``F, B, H, Q, R`` (:func:`mrinav.nav.tracking.kf_model`)."""
    mobility_range: tuple | None = None
    """The body's mobility is known only to this range of factors on :attr:`mobility`
    [-] (each episode's body somewhere in it; :class:`mrinav.envs.ladder.LadderOptions`
    ``mobility_range``), or None: the nominal body is the body."""

    @property
    def fields(self) -> dict:
        """``{name: [slice per body] or slice}`` of the observation (:meth:`ObservationLayout.slices`)."""
        return self.layout.slices()

    @property
    def scales(self) -> tuple:
        """(R0 [m], L0 [m], v0 [m/s]): root radius, root length, root mean speed — the
        observation's units (:attr:`ObservationLayout.scales`)."""
        return tuple(self.layout.scales)

    @property
    def cycle_time(self) -> float:
        """``TR`` [s]: one observation and one command per cycle."""
        return float(self.scanner.repetition_time)

    @property
    def latency(self) -> int:
        """Imaging latency ``L`` [cycles]."""
        return int(self.tracking.latency_cycles)

    def impulse_per_command(self) -> float:
        """Gradient impulse ``∫G dt`` of a full command (a = 1) over one propulsion phase
        [T·s/m]: ``G_max (T_p − t_r)`` with the ramp ``t_r = G_max/S`` (capped at T_p/2)."""
        s = self.scanner
        g = s.max_gradient * self.limits.amplitude
        tp = s.propulsion_time
        return float(pulse_impulse(g, trapezoid_ramp(g, s.slew_rate, tp), tp))

    def displacement_per_command(self) -> float:
        """Nominal lateral displacement of one cycle at full command [m] (μ ∫G dt)."""
        return self.mobility * self.impulse_per_command()

    def target_side_normals(self) -> np.ndarray:
        """Per route segment with a bifurcation ahead: the divider normal turned toward the
        route's child [n_junctions, dim] (the observation's ``divider_normal`` on that
        segment). Empty with a random target."""
        if self.route is None:
            return np.zeros((0, self.dim))
        a = self.arrays
        out = []
        for seg, nxt in zip(self.route[:-1], self.route[1:]):
            n = a.div_n[seg]
            if not np.any(n != 0.0):
                continue
            sgn = 1.0 if float(a.dirs[nxt] @ n) > 0.0 else -1.0
            out.append(sgn * n)
        return np.array(out).reshape(-1, self.dim)

    @classmethod
    def from_scenario(cls, scn, privileged: bool = False, max_change: float | None = None) -> "PriorKnowledge":
        """What a controller knows of ``scn``, taken from the environment's own records
        (:func:`mrinav.envs.navigate.core_params`: the vessel map's arrays, the tracker's
        model, the observation layout and its scales)."""
        from mrinav.envs._core import observation_layout
        from mrinav.envs.navigate import core_params

        tree = scn.tree
        p = core_params(scn, bool(privileged))
        target = None if scn.target == "random" else int(scn.target)
        route = tuple(int(s) for s in tree.route(target)) if target is not None else None
        return cls(dim=p.dim, n_bodies=p.n_bodies, privileged=bool(privileged), tree=tree, arrays=p.tree,
                   scanner=scn.scanner, tracking=scn.tracking, body=scn.bodies[0],
                   mobility=float(p.kf.B[0, 0]),
                   target_leaf=target, route=route, gravity=np.asarray(p.gvec, dtype=float).copy(),
                   layout=observation_layout(p, getattr(scn, "ladder", None), getattr(scn, "swarm", None)),
                   limits=CommandLimits.from_scanner(scn.scanner, p.dim, max_change), kf=dict(p.kf._asdict()),
                   mobility_range=getattr(getattr(scn, "ladder", None), "mobility_range", None))


@dataclass(frozen=True)
class BodyView:
    """One body's part of an observation, in SI (see ``NavigateEnv``'s observation table)."""

    axial: float
    """Axial position of the estimate in its segment, s/L [-]."""
    lateral: np.ndarray
    """Lateral offset of the estimate from the segment axis [m] (world axes)."""
    velocity: np.ndarray
    """Estimated drift velocity [m/s]."""
    position_std: np.ndarray
    """Position standard deviation per axis [m]."""
    direction: np.ndarray
    """Axis direction of the segment the estimate is in."""
    radius: float
    """Radius R of that segment [m]."""
    mean_speed: float
    """Mean flow speed of that segment [m/s]."""
    length: float
    """Length of that segment [m]."""
    on_route: bool
    """Whether that segment is on the route to the target."""
    divider_normal: np.ndarray
    """Unit normal of the next flow divider toward the route's child (zeros: none ahead)."""
    divider_offset: float
    """Divider offset toward that side [m]: the target side is ``lateral · n > offset``."""
    to_segment_end: float
    """Distance from the estimate to the segment end [m]."""
    true_lateral_fraction: np.ndarray | None = None
    """Privileged only: true lateral offset / R of the true segment [-] (the true segment
    itself is not in the observation)."""
    true_axial: float | None = None
    """Privileged only: true s/L in the true segment [-]."""
    true_on_route: bool | None = None
    """Privileged only: whether the true segment is on the route."""

    @property
    def has_divider(self) -> bool:
        return bool(np.any(self.divider_normal != 0.0))


def route_child(children, dirs, segment: int, normal) -> int | None:
    """The child of ``segment`` on the route, read from the observation's route-oriented
    ``divider_normal`` of that segment (the child whose axis leans most toward the normal),
    or None when the segment has no divider or the normal is zero.

    ``children`` [S, 2] and ``dirs`` [S, dim] are the vessel map's
    (:class:`mrinav.nav.vessels.TreeArrays`). This is how a controller facing a target drawn
    at reset learns the route ahead from what it observes (one junction per observation)."""
    ch = children[segment]
    n = np.asarray(normal, dtype=float)
    if ch[1] < 0 or float(np.linalg.norm(n)) < 1e-6:
        return None
    return int(ch[0] if float(dirs[ch[0]] @ n) > float(dirs[ch[1]] @ n) else ch[1])


def read_observation(obs, knowledge: PriorKnowledge) -> list[BodyView]:
    """The observation as one :class:`BodyView` per body (SI units, through the environment's
    :class:`~mrinav.envs.ObservationLayout`)."""
    o = np.asarray(obs, dtype=np.float64)
    lay = knowledge.layout
    out = []
    for i in range(knowledge.n_bodies):
        def v(name, i=i):
            return lay.value(o, name, i)

        def si(name, i=i):
            return lay.si(o, name, i)
        kw = {}
        if knowledge.privileged:
            kw = dict(true_lateral_fraction=v("true_lateral").copy(), true_axial=float(v("true_axial")[0]),
                      true_on_route=bool(v("true_on_route")[0] > 0.5))
        out.append(BodyView(axial=float(v("axial")[0]), lateral=si("lateral"), velocity=si("velocity"),
                            position_std=si("position_std"), direction=v("direction").copy(),
                            radius=float(si("radius")[0]), mean_speed=float(si("mean_speed")[0]),
                            length=float(si("length")[0]), on_route=bool(v("on_route")[0] > 0.5),
                            divider_normal=v("divider_normal").copy(), divider_offset=float(si("divider_offset")[0]),
                            to_segment_end=float(si("to_segment_end")[0]), **kw))
    return out


# ---------------------------------------------------------------------------------------
# The controller
# ---------------------------------------------------------------------------------------


@runtime_checkable
class ControllerProtocol(Protocol):
    """What the benchmark loop uses of a controller (a factory may return any object with it;
    :class:`Controller` provides it)."""

    privileged: bool
    stats: dict

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, observation: np.ndarray) -> np.ndarray: ...

    def describe(self) -> dict: ...


class NoSettings(Record):
    """A controller without settings."""


class Controller(abc.ABC):
    """Base class of every controller: the navigation tasks' (``mrinav/Navigate-v0``) and the
    aggregation tasks' (:mod:`mrinav.controllers.aggregation`) alike.

    Subclasses set :attr:`name`, :attr:`Settings` (a :class:`mrinav.config.Record`: frozen,
    validated, a docstring per field) and implement :meth:`command`; optionally
    :meth:`build` (once, from :attr:`knowledge`) and :meth:`on_reset`. The public calls are
    :meth:`reset` and :meth:`act`.

    What differs between tasks comes from two hooks: :meth:`check_scenario` (which tasks
    the controller applies to: :class:`NotApplicable` otherwise) and :meth:`prior_knowledge`
    (what the controller knows before the run; its ``limits`` — :class:`CommandLimits` for
    navigation — give the command set :meth:`act` limits every command to, with
    ``limits.apply(command, previous)`` and ``limits.zero()``). The defaults are the
    navigation task's (:class:`PriorKnowledge`).
    """

    name: ClassVar[str] = ""
    """Registry name."""
    Settings: ClassVar[type[Record]] = NoSettings
    """The settings record."""
    privileged: ClassVar[bool] = False
    """True for oracle controllers, which are fed the privileged observation."""

    def __init__(self, scenario, **settings: Any):
        self.check_scenario(scenario)
        self.settings = load(self.Settings, settings)
        self.knowledge = self.prior_knowledge(scenario)
        self.limits = self.knowledge.limits
        self.last_action = self.limits.zero()
        self.stats: dict = {"solver_failures": 0}
        self.build()

    # -- the task --------------------------------------------------------------------
    def check_scenario(self, scenario) -> None:
        """Raise :class:`NotApplicable` if this controller does not act in ``scenario``'s
        task. Default: navigation scenarios (a vessel tree) only."""
        if not hasattr(scenario, "tree"):
            raise NotApplicable(f"controller {self.name!r} applies to navigation scenarios only")

    def prior_knowledge(self, scenario):
        """What the controller knows before the run. Default: :class:`PriorKnowledge`."""
        return PriorKnowledge.from_scenario(scenario, self.privileged, getattr(self.settings, "max_change", None))

    # -- hooks -----------------------------------------------------------------------
    def build(self) -> None:
        """One-time design from :attr:`knowledge` (gains, models). Default: nothing."""

    def on_reset(self, seed: int | None) -> None:
        """Clear the controller's episode state. Default: nothing."""

    @abc.abstractmethod
    def command(self, observation: np.ndarray) -> np.ndarray:
        """The raw command for this cycle (limited afterwards by :meth:`act`)."""

    # -- public ----------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Start an episode. ``seed`` seeds the controller's own randomness (if any)."""
        self.last_action = self.limits.zero()
        self.stats = {"solver_failures": 0}
        self.on_reset(seed)

    def act(self, observation: np.ndarray) -> np.ndarray:
        """The command of this cycle, limited to the playable set (``limits.apply``):
        navigation float32 [dim], each axis in ``[−amplitude, amplitude]`` ⊆ [−1, 1]
        (fraction of ``G_max``; see :class:`CommandLimits`)."""
        a = self.limits.apply(self.command(np.asarray(observation)), self.last_action)
        self.last_action = a
        return a

    def describe(self) -> dict:
        """JSON-ready name, settings and design numbers (for reports)."""
        return {"name": self.name, "privileged": self.privileged, "settings": self.settings.model_dump(),
                "design": self.design()}

    def design(self) -> dict:
        """Design numbers (gains, margins) for reports. Default: none."""
        return {}


# ---------------------------------------------------------------------------------------
# Registry
# ---------------------------------------------------------------------------------------

Factory = Callable[..., Controller]
_REGISTRY: dict[str, Factory] = {}
#: Names provided by modules that register them when imported (loaded on first use).
LAZY_MODULES: dict[str, str] = {"nmpc": "mrinav.controllers.nmpc", "oracle": "mrinav.controllers.nmpc",
                               "nmpc_ipopt": "mrinav.controllers.nmpc", "nmpc_ekf": "mrinav.controllers.nmpc_ekf",
                               "oracle_plan": "mrinav.controllers.planner"}
#: Names kept for table rows fed the privileged observation.
PRIVILEGED_NAMES = ("oracle", "oracle_plan")
#: The order in which the baselines (:mod:`mrinav.controllers.baselines`) are listed.
BASELINE_ORDER = ("zero", "constant", "push", "pid", "lqr", "lookahead", "push_oracle")
#: Name prefixes (``PREFIX:ARGUMENT``) and the modules that register their resolvers.
PREFIX_MODULES: dict[str, str] = {"rl": "mrinav.rl.controller"}
_PREFIXES: dict[str, Callable[[str], Factory]] = {}


class NotApplicable(ConfigError):
    """The controller exists but cannot act in this scenario (e.g. a policy trained for
    another task); the benchmark skips such cells."""


def register_prefix(prefix: str, resolver: Callable[[str], Factory]) -> None:
    """Resolve names ``prefix:ARGUMENT`` with ``resolver(ARGUMENT) -> factory``."""
    _PREFIXES[prefix] = resolver


def _prefix_factory(name: str) -> Factory:
    prefix, arg = name.split(":", 1)
    module = PREFIX_MODULES.get(prefix)
    if prefix not in _PREFIXES and module is not None:
        try:
            importlib.import_module(module)
        except ImportError as err:
            raise ConfigError(f"controller = {name!r}: {module} is not available ({err}; "
                              f"install the rl extra: pip install 'mrinav[rl]')") from None
    if prefix not in _PREFIXES:
        raise ConfigError(f"controller = {name!r}: unknown prefix {prefix!r} (allowed "
                          f"{', '.join(p + ':…' for p in dict.fromkeys([*PREFIX_MODULES, *_PREFIXES]))})")
    return _PREFIXES[prefix](arg)


#: ``py:package.module:factory``: a factory by import path, resolved in every process.
_PREFIXES["py"] = import_factory
#: Names loaded from entry points (listed with the entry points, after the shipped names).
_ENTRY_POINT_NAMES: set[str] = set()


def register_controller(name: str, factory: Factory, *, replace: bool = False) -> None:
    """Register ``factory(scenario, **settings) -> Controller`` under ``name``."""
    if not name or not name.replace("_", "").isalnum():
        raise ValueError(f"controller name {name!r}: allowed letters, digits and '_'")
    if name in _REGISTRY and not replace and _REGISTRY[name] is not factory:
        raise ValueError(f"controller {name!r} is already registered")
    _REGISTRY[name] = factory


def unregister_controller(name: str) -> None:
    """Remove ``name`` from the registry (tests)."""
    _REGISTRY.pop(name, None)


def _module_exists(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def _load_lazy(name: str) -> None:
    module = LAZY_MODULES.get(name)
    if module is None or name in _REGISTRY or not _module_exists(module):
        return
    importlib.import_module(module)


def controller_names(include_unavailable: bool = False) -> list[str]:
    """Registered names, plus the lazy ones whose module exists (or all, if asked), plus the
    installed entry points of the group ``mrinav.controllers`` (:mod:`mrinav.controllers.outside`)."""
    _ensure_baselines()
    # a fixed order whatever was imported first: the baselines, the lazy names, then the rest
    names = [n for n in BASELINE_ORDER if n in _REGISTRY]
    names += [n for n in LAZY_MODULES if n in _REGISTRY and n not in names]
    names += [n for n in _REGISTRY if n not in names and n not in _ENTRY_POINT_NAMES]
    for n, mod in LAZY_MODULES.items():
        if n not in names and (include_unavailable or _module_exists(mod)):
            names.append(n)
    names += [n for n in entry_point_names() if n not in names]
    return names


def get_factory(name: str) -> Factory:
    """The factory registered under ``name`` (loading a lazy module if needed)."""
    _ensure_baselines()
    if ":" in name:
        return _prefix_factory(name)
    _load_lazy(name)
    if name not in _REGISTRY and name not in LAZY_MODULES:
        factory = load_entry_point(name)           # an installed package's controller
        if factory is not None:
            _REGISTRY[name] = factory
            _ENTRY_POINT_NAMES.add(name)
    if name not in _REGISTRY:
        extra = ""
        if name in LAZY_MODULES:
            extra = f" ({name!r} is provided by {LAZY_MODULES[name]}, which is not installed)"
        raise ConfigError(f"controller = {name!r}: allowed {', '.join(controller_names())}, "
                          f"rl:PATH, py:package.module:factory{extra}")
    return _REGISTRY[name]


def controller_source(name: str) -> dict:
    """Where the controller ``name`` comes from, JSON-ready (import path or entry point,
    distribution, version, module hash: :func:`mrinav.controllers.outside.source_of`)."""
    return source_of(name, get_factory(name))


def make_controller(name: str, scenario, **settings: Any) -> Controller:
    """Build the controller ``name`` for ``scenario`` (a :class:`~mrinav.envs.scenarios.Scenario`
    or a preset name) with validated ``settings``; raises :class:`ConfigError` on a bad name
    or setting."""
    if isinstance(scenario, str):
        from mrinav.envs.scenarios import make_scenario
        scenario = make_scenario(scenario)
    factory = get_factory(name)
    try:
        return factory(scenario, **settings)
    except NotApplicable:
        raise
    except ConfigError as err:
        raise ConfigError(f"controller {name!r} settings: {err}") from None


def is_privileged(name: str) -> bool:
    """Whether the controller ``name`` is fed the privileged observation (without building it)."""
    if name in PRIVILEGED_NAMES:
        return True
    f = get_factory(name)
    return bool(getattr(f, "privileged", False))


def _ensure_baselines() -> None:
    if "zero" not in _REGISTRY:
        importlib.import_module("mrinav.controllers.baselines")


__all__ = ["Controller", "ControllerProtocol", "CommandLimits", "PriorKnowledge", "BodyView", "NoSettings",
           "read_observation", "scale_into_box", "register_controller", "unregister_controller", "make_controller", "controller_names",
           "get_factory", "is_privileged", "LAZY_MODULES", "PRIVILEGED_NAMES", "PREFIX_MODULES", "NotApplicable",
           "register_prefix", "controller_source"]
