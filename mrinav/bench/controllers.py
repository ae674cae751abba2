"""``mrinav bench controllers``: every controller on every scenario rung over paired seeds.

**Episode.** :func:`run_episode` is a pure function of ``(scenario name + overrides,
controller name + settings, seed)`` returning a JSON-ready result dict, so a sweep engine
can map it over a process pool or Dask. It builds the environment and the controller (cached
per process; the controller's ``reset`` must clear all episode state, which the
determinism test checks), resets both with the seed and loops::

    a = controller.act(observation)        # the observation array only: no info, no reward
    observation, reward, terminated, truncated, info = env.step(a)

The *runner* reads ``info`` and the simulator's true state for the metrics; the controller
never sees them.

**Through the sweep engine.** :func:`benchmark` runs the episodes as tasks of the sweep
kind ``bench_controllers`` (:func:`run_episode_task`, validated by
:func:`validate_episode_task`, registered here and listed in
:data:`mrinav.sweep.registry.KIND_MODULES`): one task per rung × condition × controller ×
chunk of consecutive seeds (``chunk``, default :func:`default_chunk`), run by
:func:`mrinav.sweep.run_tasks` serially (default), on the engine's local process pool
(``--jobs N``), on a local Dask cluster (``--workers N``) or on a running one
(``--scheduler ADDRESS``). The report is the same on every runner and for every chunking,
the decision times excepted (tests/test_sweep.py, tests/test_bench_controllers.py). The
task folders go to a temporary folder, or to ``--sweep-dir DIR`` where a rerun reuses them.
The same kind runs from sweep files (``kind = "bench_controllers"``, docs/sweeps.md).

**Seeds.** Evaluation seeds are ``10_000 + S, …, 10_000 + S + N − 1`` (``--seed S``, ``S ≥ 0``),
the same for every controller on a rung (paired comparison). Seeds below 10 000 are for
tuning and training; the baselines' designs use no seeds at all (model-based, from the
scanner, the nominal body and the tracker's model).

**Metrics** (per episode; aggregated per rung × controller in :func:`aggregate`):

| key | meaning | unit |
|---|---|---|
| ``success`` | every body reached ``arrival_fraction`` of the target leaf (``info["success"]``) | - |
| ``outcome`` | ``target``, ``wrong_branch`` (terminated without success) or ``timeout`` | - |
| ``time_to_target_s`` | simulated time at arrival (successes only) | s |
| ``gradient_rms_T_per_m`` | time-RMS of the played gradient waveform over the episode (trapezoids during propulsion, zero while imaging), Euclidean norm over the axes | T/m |
| ``derated_fraction`` | fraction of cycles in which the scanner played less than the (saturated, slew-limited) command on some axis — the coil-heating (RMS) derating; from ``info["gradient_T_per_m"]`` (plateau) against the command | - |
| ``tracking_error_rms_m`` | RMS over cycles and bodies of the distance between the Kalman estimate and the true position (simulator state) | m |
| ``decision_ms_*`` | wall time of each whole ``act`` call (Python included), median / 99th percentile | ms |
| ``solver_failures`` | ``controller.stats["solver_failures"]`` at the episode end (0 for the baselines) | - |
| ``limit_violations`` | commands outside the scanner's playable set (saturation, slew; checked by the runner from the scanner record) | - |

``success_ci`` is the Wilson score 95 % interval of the success rate.

**Bolus trains.** On rungs whose coil heat carries over between episodes
(``bifurcation_heat``: ``LadderOptions.inter_bolus_s`` set) a seed is a *train*
(:func:`run_train`): the seeded reset, then ``boluses − 1`` further boluses by ``reset()``
without a seed (the coil's heat carried over; the controller is reset with ``None``).
``--boluses auto`` (the default) plays :data:`BOLUS_TRAIN` boluses on such rungs and single
episodes elsewhere; every bolus is a row of ``episodes`` (``seed`` = the train's seed,
``bolus`` = its index) and the cell's success counts boluses (the Wilson interval treats
them as independent, which boluses of one train are not quite: see ``trains``).

**Mismatch conditions** (``--conditions``, :data:`mrinav.envs.mismatch.CONDITIONS`). The
world differs from the one the controllers were built or trained for: body radius or
magnetic volume ±20 %, every mean flow ±20 %, tracking noise ×2, one more cycle of latency.
Controllers are built from the nominal scenario, the episodes run on the perturbed world
(:func:`mrinav.envs.mismatch.world_env`: nominal tracker and observation units), on the same
seeds as the nominal cell (paired). ``nominal`` is always run; the robustness table gives
every controller's success per condition with the paired change against nominal.

**Controllers that do not apply.** A controller whose factory raises
:class:`mrinav.controllers.base.NotApplicable` for a rung (an ``rl:`` policy trained for
another task) is skipped on that rung (``report["skipped"]``).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import statistics
import sys
import time
from pathlib import Path
from typing import Any, Iterable

import numpy as np
from pydantic import Field

from mrinav.config import Record

#: First evaluation seed (``--seed S`` adds S); tuning/training seeds stay below it.
EVAL_SEED_BASE = 10_000
#: Default rungs: the existing presets (new rungs are added by name in
#: :data:`mrinav.envs.scenarios.SCENARIOS`).
DEFAULT_SCENARIOS = ("phantom", "tree3d", "artery_clinical", "arteriole_bead")
#: z of the two-sided 95 % normal quantile.
Z95 = 1.959963984540054
#: Boluses per train on rungs with coil heat carried over (``--boluses auto``), as
#: experiments/ladder_rungs.py ``--boluses 16``.
BOLUS_TRAIN = 16


# ---------------------------------------------------------------------------------------
# Statistics
# ---------------------------------------------------------------------------------------


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (default 95 %). ``n = 0`` → (0, 1)."""
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= successes <= n:
        raise ValueError(f"successes = {successes}: allowed [0, {n}]")
    p = successes / n
    z2 = z * z
    den = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / den
    half = z / den * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def evaluation_seeds(episodes: int, seed: int = 0) -> list[int]:
    """The evaluation seeds ``EVAL_SEED_BASE + seed + i`` for ``i < episodes``."""
    return [EVAL_SEED_BASE + int(seed) + i for i in range(int(episodes))]


# ---------------------------------------------------------------------------------------
# One episode
# ---------------------------------------------------------------------------------------


def _key(obj) -> str:
    return json.dumps(obj or {}, sort_keys=True, default=str)


@functools.lru_cache(maxsize=64)
def _scenario(name: str, overrides_json: str):
    from mrinav.config import ConfigError
    from mrinav.envs.scenarios import SCENARIOS, make_scenario

    if name not in SCENARIOS:
        raise ConfigError(f"scenario = {name!r}: allowed {', '.join(SCENARIOS)}")
    return make_scenario(name, **json.loads(overrides_json))


@functools.lru_cache(maxsize=64)
def _env(name: str, overrides_json: str, privileged: bool, condition: str = "nominal"):
    from mrinav.envs.mismatch import condition as get_condition, world_env

    return world_env(_scenario(name, overrides_json), get_condition(condition), privileged=privileged)


def heat_carries_over(scenario: str, overrides: dict | None = None) -> bool:
    """Whether the rung carries coil heat from one episode to the next (a bolus train)."""
    lad = _scenario(scenario, _key(overrides)).ladder
    return lad is not None and getattr(lad, "inter_bolus_s", None) is not None


def boluses_for(scenario: str, boluses: int | str = "auto", overrides: dict | None = None) -> int:
    """Boluses per seed on ``scenario``: ``auto`` → :data:`BOLUS_TRAIN` on heat-carrying rungs, else 1."""
    if boluses == "auto":
        return BOLUS_TRAIN if heat_carries_over(scenario, overrides) else 1
    return int(boluses)


@functools.lru_cache(maxsize=64)
def _controller(name: str, settings_json: str, scenario: str, overrides_json: str):
    from mrinav.controllers import make_controller

    return make_controller(name, _scenario(scenario, overrides_json), **json.loads(settings_json))


def run_episode(scenario: str, controller: str, seed: int, *, scenario_overrides: dict | None = None,
                controller_settings: dict | None = None, max_steps: int | None = None,
                decision_times: bool = False, condition: str = "nominal") -> dict:
    """One episode of ``controller`` on ``scenario`` from ``seed``: a JSON-ready result dict.

    Keys: ``scenario``, ``scenario_overrides``, ``condition``, ``controller``,
    ``controller_settings``, ``seed``, ``bolus`` (0), ``success``, ``outcome``, ``steps``,
    ``sim_time_s``, ``time_to_target_s`` (None unless success), ``return``,
    ``gradient_rms_T_per_m``, ``derated_cycles``, ``derated_fraction``,
    ``tracking_error_rms_m``, ``decision_ms_median``, ``decision_ms_p99``,
    ``decision_ms_max``, ``solver_failures``, ``limit_violations`` and, with
    ``decision_times``, ``decision_ms`` (every ``act`` call). ``condition``: a mismatch
    condition (the controller is built from the nominal scenario). See the module docstring.
    """
    return run_train(scenario, controller, seed, 1, scenario_overrides=scenario_overrides,
                     controller_settings=controller_settings, max_steps=max_steps, decision_times=decision_times,
                     condition=condition)[0]


def run_train(scenario: str, controller: str, seed: int, boluses: int, *, scenario_overrides: dict | None = None,
              controller_settings: dict | None = None, max_steps: int | None = None,
              decision_times: bool = False, condition: str = "nominal") -> list[dict]:
    """A train of ``boluses`` episodes from one seeded reset (heat carried over on rungs that
    carry it): one :func:`run_episode` result per bolus (``bolus`` = its index)."""
    ov, st = _key(scenario_overrides), _key(controller_settings)
    ctrl = _controller(controller, st, scenario, ov)
    env = _env(scenario, ov, bool(ctrl.privileged), condition)
    out = []
    for j in range(int(boluses)):
        played = _play(env, ctrl, _scenario(scenario, ov), int(seed) if j == 0 else None, controller, max_steps,
                       decision_times)
        out.append({"scenario": scenario, "scenario_overrides": dict(scenario_overrides or {}), "condition": condition,
                    "controller": controller, "controller_settings": dict(controller_settings or {}),
                    "seed": int(seed), "bolus": j, "privileged": bool(ctrl.privileged), **played})
    return out


def _play(env, ctrl, scn, seed: int | None, controller: str, max_steps: int | None, decision_times: bool) -> dict:
    """Play one episode (``seed`` None: the next bolus of the running train)."""
    from mrinav.controllers.base import CommandLimits

    core = env.core
    d, nb = env.params.dim, env.params.n_bodies
    sc = scn.scanner
    limits = CommandLimits.from_scanner(sc, d)     # the runner's own check, not the controller's
    gmax, tp, tr = sc.max_gradient, sc.propulsion_time, sc.repetition_time
    g_slew = 0.5 * sc.slew_rate * tp
    limit = int(max_steps or scn.max_episode_steps)

    obs, info = env.reset(seed=seed)
    ctrl.reset(seed)
    core = env.core
    err2 = [float(np.sum((core.x_est[0, :, :d] - core.pos[0]) ** 2))]
    times, ms_sum, derated, violations = [], 0.0, 0, 0
    total = 0.0
    prev = np.zeros(d)
    terminated = truncated = False
    steps = 0
    while not (terminated or truncated):
        view = obs.copy()
        view.flags.writeable = False
        t0 = time.perf_counter()
        a = ctrl.act(view)
        times.append((time.perf_counter() - t0) * 1e3)
        a = np.asarray(a)
        if a.shape != (d,):
            raise ValueError(f"controller {controller!r} returned shape {a.shape}, expected ({d},)")
        if not limits.contains(a, prev):
            violations += 1
        prev = a.astype(np.float64)
        obs, r, terminated, _, info = env.step(a)
        total += r
        steps += 1
        truncated = steps >= limit
        peak = np.asarray(info["gradient_T_per_m"], dtype=float)
        wanted = np.minimum(np.abs(np.clip(prev, -1.0, 1.0)) * gmax, g_slew)
        if np.any(np.abs(peak) < wanted * (1.0 - 1e-9) - 1e-12):
            derated += 1
        ramp = np.abs(peak) / sc.slew_rate
        ms_sum += float(np.sum(peak**2 * (tp - 4.0 * ramp / 3.0))) / tr   # mean square of this cycle
        err2.append(float(np.sum((core.x_est[0, :, :d] - core.pos[0]) ** 2)))
    success = bool(info["success"])
    outcome = "target" if success else ("wrong_branch" if terminated else "timeout")
    t = np.asarray(times)
    out = {
        "success": success, "outcome": outcome, "steps": steps, "sim_time_s": float(info["sim_time_s"]),
        "time_to_target_s": float(info["sim_time_s"]) if success else None, "return": total,
        "gradient_rms_T_per_m": math.sqrt(ms_sum / max(steps, 1)),
        "derated_cycles": derated, "derated_fraction": derated / max(steps, 1),
        "tracking_error_rms_m": math.sqrt(sum(err2) / (len(err2) * nb)),
        "decision_ms_median": float(np.median(t)), "decision_ms_p99": float(np.percentile(t, 99)),
        "decision_ms_max": float(t.max()), "solver_failures": int(ctrl.stats.get("solver_failures", 0)),
        "limit_violations": violations,
    }
    if decision_times:
        out["decision_ms"] = t.tolist()
    return out


# ---------------------------------------------------------------------------------------
# The sweep engine's task kind: a chunk of episodes of one cell
# ---------------------------------------------------------------------------------------

#: Name of the sweep task kind of the benchmark's episodes (``mrinav sweep``, :func:`benchmark`).
KIND = "bench_controllers"
#: Raise when a change of the episode runner changes results (part of every task's hash).
KIND_VERSION = 1


class EpisodeTask(Record):
    """Fields of a ``bench_controllers`` task: episodes of one controller on one rung
    under one condition, from the given seeds (one seed, or a chunk of seeds)."""

    scenario: str
    """Scenario rung (a preset name of ``mrinav.envs.scenarios.SCENARIOS``) or its task id
    ``mrinav/Navigate-<scenario>-v0``."""
    controller: str
    """Controller name (``mrinav.controllers.controller_names()``) or ``rl:PATH``."""
    seed: int | None = Field(None, ge=0, le=2**32 - 1)
    """One episode (or bolus train) seed; give ``seed`` or ``seeds``."""
    seeds: list[int] | None = Field(None, min_length=1, max_length=100_000)
    """Several seeds, run one after the other in one task (the benchmark's chunks)."""
    condition: str = "nominal"
    """Mismatch condition (``mrinav.envs.mismatch.CONDITIONS``); the controller is built from
    the nominal scenario."""
    boluses: int | str = "auto"
    """Boluses per seed: ``auto`` (trains of BOLUS_TRAIN on rungs that carry coil heat over,
    else 1) or an integer ≥ 1."""
    max_steps: int | None = Field(None, ge=1, le=1_000_000)
    """Time limit in cycles (default: the scenario's)."""
    scenario_overrides: dict[str, Any] = Field(default_factory=dict)
    """Scenario options (as ``make_scenario``'s keyword arguments)."""
    controller_settings: dict[str, Any] = Field(default_factory=dict)
    """Controller settings (the fields of the controller's settings record)."""
    decision_times: bool = False
    """Keep every ``act`` wall time [ms] per episode (``decision_ms``; the benchmark does)."""



def _scenario_name(name: str) -> str:
    if name.startswith("mrinav/Navigate-") and name.endswith("-v0"):
        return name[len("mrinav/Navigate-"):-len("-v0")]
    return name


def _policy_digest(controller: str) -> str | None:
    """SHA-256 of an ``rl:`` policy's zip and record (so a retrained file is a new task)."""
    if not controller.startswith("rl:"):
        return None
    import hashlib

    from mrinav.rl.policy import resolve_path

    z = resolve_path(controller[3:])
    h = hashlib.sha256(z.read_bytes())
    rec = z.with_suffix(".json")
    if rec.exists():
        h.update(rec.read_bytes())
    return h.hexdigest()


def validate_episode_task(spec: dict) -> dict:
    """Resolve a ``bench_controllers`` task: names checked, the controller built once (bad
    settings fail here), ``boluses`` and ``seeds`` made explicit. One-line
    :class:`~mrinav.config.ConfigError` naming the field otherwise."""
    from mrinav.config import ConfigError, load
    from mrinav.controllers import get_factory
    from mrinav.controllers.base import NotApplicable
    from mrinav.envs.mismatch import CONDITIONS
    from mrinav.envs.scenarios import SCENARIOS

    t = load(EpisodeTask, spec)
    scenario = _scenario_name(t.scenario)
    if scenario not in SCENARIOS:
        raise ConfigError(f"scenario = {t.scenario!r}: allowed {', '.join(SCENARIOS)} "
                          f"(or their task ids mrinav/Navigate-<scenario>-v0)")
    if (t.seed is None) == (t.seeds is None):
        raise ConfigError("seed, seeds: give exactly one (an episode seed, or a list of them)")
    seeds = [int(t.seed)] if t.seed is not None else [int(x) for x in t.seeds]
    bad = [x for x in seeds if not 0 <= x < 2**32]
    if bad:
        raise ConfigError(f"seeds: {bad[0]}: allowed integers in [0, 2^32)")
    if len(set(seeds)) != len(seeds):
        raise ConfigError("seeds: a seed is given twice")
    if t.condition not in CONDITIONS:
        raise ConfigError(f"condition = {t.condition!r}: allowed {', '.join(CONDITIONS)}")
    if t.boluses != "auto" and (isinstance(t.boluses, str) or t.boluses < 1 or t.boluses > 10_000):
        raise ConfigError(f"boluses = {t.boluses!r}: allowed 'auto' or an integer in [1, 10000]")
    try:
        _scenario(scenario, _key(t.scenario_overrides))
    except ConfigError as err:
        raise ConfigError(f"scenario_overrides: {err}") from None
    except TypeError as err:
        raise ConfigError(f"scenario_overrides: {err}") from None
    get_factory(t.controller)                      # an unknown name: the registered ones listed
    try:
        ctrl = _controller(t.controller, _key(t.controller_settings), scenario, _key(t.scenario_overrides))
    except NotApplicable as err:
        raise ConfigError(f"controller = {t.controller!r} does not apply to {scenario!r}: {err}") from None
    except ConfigError as err:
        raise ConfigError(f"controller_settings: {err}") from None
    del ctrl
    out = {"scenario": scenario, "controller": t.controller, "seeds": seeds,
           "seed": seeds[0] if len(seeds) == 1 else None, "condition": t.condition,
           "boluses": boluses_for(scenario, t.boluses, t.scenario_overrides), "max_steps": t.max_steps,
           "scenario_overrides": dict(t.scenario_overrides), "controller_settings": dict(t.controller_settings),
           "decision_times": t.decision_times}
    digest = _policy_digest(t.controller)
    if digest is not None:
        out["policy_sha256"] = digest
    return out


def run_episode_task(spec: dict, seed: int | None, task_dir) -> dict:
    """Run the task's episodes (:func:`run_train` per seed, in order); the engine's result.

    ``{"episodes": [one run_episode result per bolus], "n_episodes", "successes"}`` and, for a
    task of one episode, that episode's numbers at the top level too (table columns).
    """
    episodes: list[dict] = []
    for sd in spec["seeds"]:
        episodes += run_train(spec["scenario"], spec["controller"], int(sd), int(spec["boluses"]),
                              scenario_overrides=spec["scenario_overrides"] or None,
                              controller_settings=spec["controller_settings"] or None,
                              max_steps=spec["max_steps"], decision_times=bool(spec["decision_times"]),
                              condition=spec["condition"])
    out: dict = {"n_episodes": len(episodes), "successes": sum(bool(e["success"]) for e in episodes)}
    if len(episodes) == 1:
        out.update({k: v for k, v in episodes[0].items() if k != "decision_ms"})
    out["episodes"] = episodes
    return out


def _register_kind() -> None:
    from mrinav.sweep.registry import register_task_kind

    register_task_kind(KIND, run_episode_task, validate_episode_task, uses_seed=False, version=KIND_VERSION,
                       description="controller-benchmark episodes: scenario x controller x seed(s) [x condition]")


_register_kind()


# ---------------------------------------------------------------------------------------
# The grid
# ---------------------------------------------------------------------------------------


def scenario_summary(name: str, overrides: dict | None = None) -> dict:
    """Rung record: feasibility ratio (docs/physics.md §4) and an explanation in its terms."""
    scn = _scenario(name, _key(overrides))
    f = scn.feasibility()
    ratio = float(f["min_ratio"])
    worst = min(f["junctions"], key=lambda r: r["ratio"]) if f["junctions"] else None
    if worst is None:
        text = "no bifurcation on the route: nothing to steer"
    else:
        travel = (f"lateral magnetophoretic travel over the parent's transit v·D·L/v̄ = "
                  f"{worst['lateral_speed_m_s']:.3g} m/s × {scn.scanner.duty_cycle:g} × "
                  f"{worst['transit_time_s']:.3g} s = {worst['lateral_travel_m']:.3g} m against the lumen radius "
                  f"R = {worst['radius_m']:.3g} m (segment {worst['segment']}): ratio {ratio:.3g}")
        if ratio > 1.0:
            text = (f"feasible: {travel} > 1, so a body can cross to the target side of every divider before "
                    f"its junction from any start")
        elif ratio > 0.1:
            text = (f"infeasible in the worst case: {travel} < 1. A body that starts on the far side of the "
                    f"divider cannot cross to the target side before the junction whatever the controller does, "
                    f"so the rung cannot be won every time; only bodies that start less than {ratio:.2g} R on the wrong "
                    f"side of the divider can be brought across, so success between the zero command's chance level "
                    f"and 1 is possible")
        else:
            text = (f"hopeless: {travel} ≪ 1. The gradient moves the body by a negligible fraction of the lumen "
                    f"before the junction; the branch is decided by where the body starts, and success stays at "
                    f"the zero command's chance level for every controller")
    return {"name": name, "overrides": dict(overrides or {}), "feasibility_ratio": ratio,
            "feasible": bool(f["feasible"]), "explanation": text, "dim": scn.tree.dim,
            "max_episode_steps": scn.max_episode_steps,
            "effective_gradient_T_per_m": float(f["effective_gradient_T_per_m"])}


def aggregate(episodes: list[dict], decision_ms: Iterable[float] | None = None) -> dict:
    """Summary of one rung × controller cell from its episode results."""
    n = len(episodes)
    k = sum(bool(e["success"]) for e in episodes)
    lo, hi = wilson_interval(k, n)
    ttt = [e["time_to_target_s"] for e in episodes if e["time_to_target_s"] is not None]
    steps = sum(e["steps"] for e in episodes)
    if decision_ms is None:
        med = statistics.median(e["decision_ms_median"] for e in episodes)
        p99 = max(e["decision_ms_p99"] for e in episodes)
    else:
        t = np.asarray(list(decision_ms))
        med, p99 = float(np.median(t)), float(np.percentile(t, 99))
    outcomes: dict = {}
    for e in episodes:
        outcomes[e["outcome"]] = outcomes.get(e["outcome"], 0) + 1
    e0 = episodes[0]
    trains = len({e["seed"] for e in episodes})
    return {
        "scenario": e0["scenario"], "condition": e0.get("condition", "nominal"), "controller": e0["controller"],
        "privileged": e0["privileged"], "trains": trains, "boluses": n // max(trains, 1),
        "scenario_overrides": e0["scenario_overrides"], "controller_settings": e0["controller_settings"],
        "episodes": n, "successes": k, "success_rate": k / n if n else 0.0, "success_ci": [lo, hi],
        "time_to_target_s": statistics.median(ttt) if ttt else None,
        "time_to_target_s_mean": statistics.fmean(ttt) if ttt else None,
        "gradient_rms_T_per_m": statistics.fmean(e["gradient_rms_T_per_m"] for e in episodes),
        "derated_fraction": sum(e["derated_cycles"] for e in episodes) / max(steps, 1),
        "tracking_error_rms_m": math.sqrt(statistics.fmean(e["tracking_error_rms_m"] ** 2 for e in episodes)),
        "decision_ms_median": med, "decision_ms_p99": p99,
        "decision_ms_max": max(e["decision_ms_max"] for e in episodes),
        "solver_failures": sum(e["solver_failures"] for e in episodes),
        "limit_violations": sum(e["limit_violations"] for e in episodes),
        "steps": steps, "outcomes": outcomes, "seeds": [episodes[0]["seed"], episodes[-1]["seed"]],
    }


def validate(scenarios: list[str], controllers: list[str], episodes: int, seed: int) -> None:
    """Raise :class:`mrinav.config.ConfigError` naming the allowed values on bad input."""
    from mrinav.config import ConfigError
    from mrinav.controllers import get_factory
    from mrinav.envs.scenarios import SCENARIOS

    if not scenarios:
        raise ConfigError("--scenarios: at least one scenario")
    if not controllers:
        raise ConfigError("--controllers: at least one controller")
    for s in scenarios:
        if s not in SCENARIOS:
            raise ConfigError(f"scenario = {s!r}: allowed {', '.join(SCENARIOS)}")
    for c in controllers:
        get_factory(c)     # ConfigError naming the registered controllers
    if episodes < 1:
        raise ConfigError(f"--episodes = {episodes}: allowed ≥ 1")
    if seed < 0:
        raise ConfigError(f"--seed = {seed}: allowed ≥ 0 (evaluation seeds are {EVAL_SEED_BASE} + seed + i)")


def default_chunk(episodes: int) -> int:
    """Seeds per task (:func:`benchmark`'s ``chunk``): a quarter of a cell's seeds, so that a
    cell is 4 tasks — few enough that the engine's overhead (ms per task) and the building of
    the controller (once per task and process) stay small, enough to balance 2–8 workers."""
    return max(1, math.ceil(int(episodes) / 4))


def episode_specs(scenarios, controllers, conditions, seeds, *, chunk: int, boluses: dict,
                  scenario_overrides: dict | None = None, controller_settings: dict | None = None,
                  max_steps: int | None = None, applicable: dict | None = None) -> list[dict]:
    """The benchmark's ``bench_controllers`` task specifications: one per rung × condition ×
    controller × chunk of ``chunk`` consecutive seeds (in that order)."""
    sovs, csets = scenario_overrides or {}, controller_settings or {}
    out = []
    for s in scenarios:
        for k in conditions:
            for c in controllers:
                if applicable is not None and not applicable.get((s, c), True):
                    continue
                for i in range(0, len(seeds), chunk):
                    out.append({"scenario": s, "controller": c, "seeds": list(seeds[i:i + chunk]), "condition": k,
                                "boluses": boluses[s], "max_steps": max_steps,
                                "scenario_overrides": dict(sovs.get(s) or {}),
                                "controller_settings": dict(csets.get(c) or {}), "decision_times": True})
    return out


class BenchTaskError(RuntimeError):
    """Episodes of the benchmark raised (recorded by the sweep engine); ``rows``: the failed rows."""

    def __init__(self, message: str, rows: list[dict]):
        super().__init__(message)
        self.rows = rows


def benchmark(scenarios=DEFAULT_SCENARIOS, controllers=None, episodes: int = 50, seed: int = 0, *,
              workers: int | None = None, max_steps: int | None = None, progress: bool = True,
              controller_settings: dict | None = None, scenario_overrides: dict | None = None,
              conditions=("nominal",), boluses: int | str = "auto", jobs: int | None = None,
              scheduler: str | None = None, client=None, chunk: int | None = None, sweep_dir=None,
              log=None) -> tuple[dict, dict]:
    """Run the grid through the sweep engine; returns ``(report, decision_times)``.

    The episodes are tasks of the kind ``bench_controllers`` (:func:`run_episode_task`), one
    per rung × condition × controller × chunk of ``chunk`` seeds (default
    :func:`default_chunk`), run by :func:`mrinav.sweep.run_tasks`: in this process (the
    default), on the engine's local process pool (``jobs`` processes), on a local Dask
    cluster (``workers`` processes), on the Dask cluster at ``scheduler`` or on a given
    ``client``. Results do not depend on the runner or the chunking (only the decision times
    do). ``sweep_dir``: keep the task folders there (a rerun reuses finished tasks; on a
    cluster of several hosts, a folder every worker can write); default: a temporary folder,
    removed afterwards, so every call runs every episode.

    ``report``: ``{"results": [aggregate per cell], "scenarios": [scenario_summary],
    "episodes": [per-episode (per-bolus) results], "protocol": {...}, "controllers": {name:
    {"privileged", "settings", "design": {scenario: design numbers}}}, "skipped": [{scenario,
    controller, reason}], "robustness": [...] (with conditions beyond nominal), "sweep":
    {runner, tasks, run, skipped, chunk, dir}, "wall_s"}``; ``decision_times``:
    ``{(scenario, controller): [ms, …]}`` (for plots, pooled over conditions).
    ``controller_settings`` / ``scenario_overrides``: ``{name: dict}``. ``conditions``: mismatch
    conditions (``nominal`` is always included, first). ``boluses``: per seed, ``"auto"`` or an int.

    Raises :class:`~mrinav.config.ConfigError` for bad input before any episode runs, and
    :class:`BenchTaskError` if episodes raised.
    """
    import shutil
    import tempfile

    from mrinav.config import ConfigError
    from mrinav.controllers import controller_names
    from mrinav.controllers.base import NotApplicable
    from mrinav.envs.mismatch import CONDITIONS
    from mrinav.sweep import run_tasks

    scenarios = list(scenarios)
    controllers = list(controllers) if controllers is not None else _default_controllers(controller_names())
    controllers = expand_controllers(controllers)
    validate(scenarios, controllers, episodes, seed)
    conditions = ["nominal"] + [c for c in dict.fromkeys(conditions or ()) if c != "nominal"]
    for c in conditions:
        if c not in CONDITIONS:
            raise ConfigError(f"--conditions: {c!r}: allowed {', '.join(CONDITIONS)} or all")
    if boluses != "auto" and (int(boluses) < 1):
        raise ConfigError(f"--boluses = {boluses}: allowed 'auto' or ≥ 1")
    chunk = default_chunk(episodes) if chunk is None else chunk
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ConfigError(f"--chunk = {chunk!r}: allowed an integer ≥ 1 (seeds per task)")
    csets = controller_settings or {}
    sovs = scenario_overrides or {}
    seeds = evaluation_seeds(episodes, seed)
    # build every controller once up front: bad settings fail before any episode runs
    described: dict = {}
    skipped: list[dict] = []
    applicable: dict = {}
    for s in scenarios:
        for c in controllers:
            try:
                desc = _controller(c, _key(csets.get(c)), s, _key(sovs.get(s))).describe()
            except NotApplicable as err:
                skipped.append({"scenario": s, "controller": c, "reason": str(err)})
                applicable[(s, c)] = False
                continue
            applicable[(s, c)] = True
            entry = described.setdefault(c, {"privileged": desc["privileged"], "settings": desc["settings"],
                                             "design": {}})
            entry["design"][s] = desc["design"]
    nbol = {s: boluses_for(s, boluses, sovs.get(s)) for s in scenarios}
    specs = episode_specs(scenarios, controllers, conditions, seeds, chunk=chunk, boluses=nbol,
                          scenario_overrides=sovs, controller_settings=csets, max_steps=max_steps,
                          applicable=applicable)
    runner = {"serial": True} if not (jobs or workers or scheduler or client) else {
        k: v for k, v in (("jobs", jobs), ("workers", workers), ("scheduler", scheduler), ("client", client))
        if v is not None}
    tmp = None
    if sweep_dir is None:
        tmp = tempfile.mkdtemp(prefix="mrinav-bench-")
        out_dir = Path(tmp)
    else:
        out_dir = Path(sweep_dir)
    t0 = time.perf_counter()
    try:
        rows = run_tasks(KIND, specs, out_dir, progress=None if progress else False, table=None, log=log,
                         **runner) if specs else []
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    failed = [r for r in rows if r.get("status") != "ok"]
    if failed:
        r = failed[0]
        e = r.get("error") or {}
        sp = r["spec"]
        sds = sp["seeds"]
        which = f"seed {sds[0]}" if len(sds) == 1 else f"seeds {sds[0]}–{sds[-1]}"
        raise BenchTaskError(f"{len(failed)} of {len(rows)} tasks raised; the first ({sp['controller']} on "
                             f"{sp['scenario']}, {sp['condition']}, {which}): "
                             f"{e.get('type')}: {e.get('message')}", failed)
    results: list[dict] = [ep for r in rows for ep in r["result"]["episodes"]]
    wall = time.perf_counter() - t0
    cells, times = [], {}
    by_cell: dict = {}
    for r in results:
        by_cell.setdefault((r["scenario"], r["condition"], r["controller"]), []).append(r)
    for s in scenarios:
        for k in conditions:
            for c in controllers:
                eps = by_cell.get((s, k, c))
                if not eps:
                    continue
                t = [x for r in eps for x in r.pop("decision_ms")]
                times.setdefault((s, c), []).extend(t)
                cells.append(aggregate(eps, t))
    report = {
        "results": cells,
        "scenarios": [{**scenario_summary(s, sovs.get(s)), "boluses": nbol[s]} for s in scenarios],
        "controllers": described,
        "protocol": {"seeds": seeds, "seed_rule": f"evaluation seeds {EVAL_SEED_BASE} + S + i, i < N (S = {seed}); "
                     f"tuning/training seeds < {EVAL_SEED_BASE}; paired: the same seeds for every controller "
                     f"and every condition", "episodes": episodes, "max_steps": max_steps, "workers": workers,
                     "jobs": jobs, "scheduler": scheduler, "chunk": chunk,
                     "boluses": {s: nbol[s] for s in scenarios}, "conditions": conditions,
                     "condition_text": {k: _condition_text(k) for k in conditions}},
        "skipped": skipped,
        "sweep": {"kind": KIND, "kind_version": KIND_VERSION,
                  "runner": "serial" if "serial" in runner else "pool" if "jobs" in runner else "dask",
                  "tasks": len(rows),
                  "run": getattr(rows, "n_run", 0), "skipped": getattr(rows, "n_skipped", 0), "chunk": chunk,
                  "dir": None if sweep_dir is None else str(sweep_dir)},
        "episodes": results, "wall_s": wall,
    }
    if len(conditions) > 1:
        report["robustness"] = robustness(report)
    return report, times


#: ``--controllers rl:shipped`` stands for every policy shipped with mrinav.
SHIPPED = "rl:shipped"


def expand_controllers(controllers: list[str]) -> list[str]:
    """``rl:shipped`` → ``rl:NAME`` for every shipped policy (each runs on the rung it was
    trained for; the others are skipped)."""
    out: list[str] = []
    for c in controllers:
        if c == SHIPPED:
            from mrinav.rl.policy import shipped_policies

            out += [f"rl:{n}" for n in shipped_policies()]
        else:
            out.append(c)
    return list(dict.fromkeys(out))


def _condition_text(name: str) -> str:
    from mrinav.envs.mismatch import CONDITION_TEXT

    return CONDITION_TEXT.get(name, name)


def robustness(report: dict) -> list[dict]:
    """Per rung × controller × condition: success and the paired comparison with nominal on
    the same seeds (``gained``: failures at nominal that succeed here, ``lost``: the reverse)."""
    eps: dict = {}
    for e in report["episodes"]:
        eps[(e["scenario"], e["condition"], e["controller"], e["seed"], e.get("bolus", 0))] = e["success"]
    rows = []
    for r in report["results"]:
        s, k, c = r["scenario"], r["condition"], r["controller"]
        mine = {key[3:]: v for key, v in eps.items() if key[:3] == (s, k, c)}
        base = {key[3:]: v for key, v in eps.items() if key[:3] == (s, "nominal", c)}
        common = sorted(set(mine) & set(base))
        gained = sum(1 for q in common if mine[q] and not base[q])
        lost = sum(1 for q in common if base[q] and not mine[q])
        rows.append({"scenario": s, "condition": k, "controller": c, "privileged": r["privileged"],
                     "episodes": r["episodes"], "successes": r["successes"], "success_rate": r["success_rate"],
                     "success_ci": r["success_ci"], "paired": len(common), "gained": gained, "lost": lost,
                     "change": (r["successes"] - sum(base[q] for q in common)) if common else None})
    return rows


def _default_controllers(names: list[str]) -> list[str]:
    """Every registered controller, privileged references last."""
    from mrinav.controllers import is_privileged

    return [n for n in names if not is_privileged(n)] + [n for n in names if is_privileged(n)]


# ---------------------------------------------------------------------------------------
# Table and plots
# ---------------------------------------------------------------------------------------


def _fmt(v, scale=1.0, digits=3):
    return "–" if v is None else f"{v * scale:.{digits}g}"


def markdown_table(report: dict) -> str:
    """The results as a Markdown table (privileged rows marked †)."""
    feas = {s["name"]: s for s in report["scenarios"]}
    lines = ["| scenario (travel/R) | controller | success | rate [95 % CI] | time to target s (median) | "
             "gradient RMS mT/m | derated % | tracking error RMS mm | decision ms median / p99 | solver failures |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    trains = False
    for r in report["results"]:
        if r.get("condition", "nominal") != "nominal":
            continue
        f = feas.get(r["scenario"], {})
        name = short_name(r["controller"]) + (" †" if r.get("privileged") else "")
        lo, hi = r["success_ci"]
        nb = int(f.get("boluses", 1) or 1)
        trains |= nb > 1
        label = f"{r['scenario']} ({_fmt(f.get('feasibility_ratio'))}" + (f"; {r['trains']} trains × {nb})" if nb > 1 else ")")
        lines.append(
            f"| {label} | {name} | {r['successes']}/{r['episodes']} | "
            f"{r['success_rate']:.2f} [{lo:.2f}, {hi:.2f}] | {_fmt(r['time_to_target_s'])} | "
            f"{_fmt(r['gradient_rms_T_per_m'], 1e3)} | {100 * r['derated_fraction']:.1f} | "
            f"{_fmt(r['tracking_error_rms_m'], 1e3)} | {r['decision_ms_median']:.3f} / {r['decision_ms_p99']:.3f} | "
            f"{r['solver_failures']} |")
    lines.append("")
    lines.append("† fed the privileged observation (true position): a reference, not a controller. "
                 "travel/R: lateral travel over the parent's transit relative to the lumen radius "
                 "(docs/physics.md §4); < 1: the rung cannot be won from every start."
                 + (" trains × K: each seed a train of K boluses from one seeded reset, coil heat carried over; "
                    "success counts boluses." if trains else ""))
    skipped = report.get("skipped") or []
    if skipped:
        lines.append("")
        lines.append("Not run (the controller does not apply to the rung): "
                     + "; ".join(f"{k['controller']} on {k['scenario']}" for k in skipped) + ".")
    return "\n".join(lines) + "\n"


def short_name(controller: str) -> str:
    """A table label: ``rl:`` paths shortened to their file or directory name."""
    if controller.startswith("rl:"):
        from pathlib import PurePath

        p = PurePath(controller[3:])
        if p.stem == "best_policy" and p.parent.name:
            return "rl:" + p.parent.name
        if p.stem == "policy" and p.parent.name:
            return "rl:" + p.parent.name + "/final"
        return "rl:" + p.stem
    return controller


def robustness_table(report: dict) -> str:
    """Success per rung × controller (rows) and mismatch condition (columns): rate and, for
    the perturbed conditions, the paired change in successes against nominal on the same
    seeds (``−lost/+gained``)."""
    rows = report.get("robustness") or []
    if not rows:
        return ""
    conds = report["protocol"]["conditions"]
    head = "| scenario | controller | " + " | ".join(conds) + " |"
    lines = [head, "|---|---|" + "---|" * len(conds)]
    keys = list(dict.fromkeys((r["scenario"], r["controller"]) for r in rows))
    cell = {(r["scenario"], r["controller"], r["condition"]): r for r in rows}
    for s, c in keys:
        out = []
        for k in conds:
            r = cell.get((s, c, k))
            if r is None:
                out.append("–")
                continue
            txt = f"{r['success_rate']:.2f}"
            if k != "nominal" and r["paired"]:
                txt += f" (−{r['lost']}/+{r['gained']})"
            out.append(txt)
        priv = " †" if any(r["privileged"] for r in rows if r["controller"] == c) else ""
        lines.append(f"| {s} | {short_name(c)}{priv} | " + " | ".join(out) + " |")
    per = "; ".join(f"{s} {next(r['episodes'] for r in rows if r['scenario'] == s)}"
                    for s in dict.fromkeys(r["scenario"] for r in rows))
    lines.append("")
    lines.append(f"Success rate per condition (episodes per cell: {per}; the same seeds in every column); "
                 "(−lost/+gained): episodes won at nominal and lost under the condition / lost at nominal and won. "
                 "Conditions: " + "; ".join(f"{k}: {report['protocol']['condition_text'][k]}" for k in conds if k != "nominal")
                 + ". Controllers built from the nominal scenario (policies trained on it).")
    return "\n".join(lines) + "\n"


def _series_style(j: int, n: int) -> dict:
    """Colour and marker of series ``j`` of ``n``: distinct colours for up to 20 series
    (tab10, then tab20), a second marker shape beyond 10."""
    import matplotlib

    cmap = matplotlib.colormaps["tab10" if n <= 10 else "tab20"]
    return {"color": cmap(j % cmap.N), "fmt": "o" if j < 10 else "s"}


def plot_success(report: dict, path) -> None:
    """Success rate with Wilson 95 % intervals per rung and controller."""
    from mrinav.viz.plotting import atomic_savefig, new_figure

    scn = [s["name"] for s in report["scenarios"]]
    ctrls = list(dict.fromkeys(r["controller"] for r in report["results"]))
    fig, ax = new_figure(figsize=(1.6 + 1.5 * len(scn), 4.0))
    width = 0.8 / max(len(ctrls), 1)
    for j, c in enumerate(ctrls):
        xs, ys, lo, hi = [], [], [], []
        for i, s in enumerate(scn):
            r = next((r for r in report["results"] if r["scenario"] == s and r["controller"] == c
                      and r.get("condition", "nominal") == "nominal"), None)
            if r is None:
                continue
            xs.append(i - 0.4 + width * (j + 0.5))
            ys.append(r["success_rate"])
            lo.append(r["success_rate"] - r["success_ci"][0])
            hi.append(r["success_ci"][1] - r["success_rate"])
        priv = any(r["privileged"] for r in report["results"] if r["controller"] == c)
        ax.errorbar(xs, ys, yerr=[lo, hi], capsize=3, label=short_name(c) + (" †" if priv else ""),
                    **_series_style(j, len(ctrls)))
    ax.set_xticks(range(len(scn)))
    ax.set_xticklabels([f"{s['name']}\n(travel/R {s['feasibility_ratio']:.2g})" for s in report["scenarios"]],
                       fontsize=8)
    ax.set_ylim(-0.05, 1.05)
    ax.set_ylabel("success rate (Wilson 95 % CI)")
    n = report["protocol"]["episodes"]
    ax.set_title(f"Navigate-v0 controllers, {n} paired episodes per cell", fontsize=10)
    ax.axhline(0.5, color="0.8", lw=0.8, zorder=0)
    ax.legend(fontsize=7, ncol=min(len(ctrls), 4), loc="lower left")
    fig.tight_layout()
    atomic_savefig(fig, path)


def plot_decision_times(times: dict, path) -> None:
    """Distribution of the ``act`` wall time per controller (all rungs pooled), log scale."""
    from mrinav.viz.plotting import atomic_savefig, new_figure

    ctrls = list(dict.fromkeys(c for _, c in times))
    data = [np.maximum(np.concatenate([np.asarray(v) for (s, c), v in times.items() if c == name] or [[np.nan]]),
                       1e-4) for name in ctrls]
    fig, ax = new_figure(figsize=(1.5 + 1.1 * len(ctrls), 3.8))
    ax.boxplot(data, whis=(1, 99), showfliers=False)
    ax.set_xticks(range(1, len(ctrls) + 1))
    ax.set_xticklabels([short_name(c) for c in ctrls], fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("act() wall time per cycle [ms]")
    ax.set_title("decision time (box: quartiles, whiskers: 1st–99th percentile)", fontsize=9)
    fig.tight_layout()
    atomic_savefig(fig, path)


def plot_robustness(report: dict, path) -> None:
    """Success (Wilson 95 %) per mismatch condition, one panel per rung, one series per controller."""
    from matplotlib.figure import Figure

    from mrinav.viz.plotting import atomic_savefig

    rows = report.get("robustness") or []
    scn = list(dict.fromkeys(r["scenario"] for r in rows))
    conds = report["protocol"]["conditions"]
    fig = Figure(figsize=(1.5 + 0.75 * len(conds), 3.2 * len(scn)))
    axes = fig.subplots(len(scn), 1, squeeze=False)[:, 0]
    for ax, s in zip(axes, scn):
        ctrls = list(dict.fromkeys(r["controller"] for r in rows if r["scenario"] == s))
        width = 0.8 / max(len(ctrls), 1)
        for j, c in enumerate(ctrls):
            xs, ys, lo, hi = [], [], [], []
            for i, k in enumerate(conds):
                r = next((r for r in rows if (r["scenario"], r["controller"], r["condition"]) == (s, c, k)), None)
                if r is None:
                    continue
                xs.append(i - 0.4 + width * (j + 0.5))
                ys.append(r["success_rate"])
                lo.append(r["success_rate"] - r["success_ci"][0])
                hi.append(r["success_ci"][1] - r["success_rate"])
            priv = any(r["privileged"] for r in rows if r["controller"] == c)
            ax.errorbar(xs, ys, yerr=[lo, hi], ms=3, capsize=2, label=short_name(c) + (" †" if priv else ""),
                        **_series_style(j, len(ctrls)))
        ax.set_xticks(range(len(conds)))
        ax.set_xticklabels(conds, fontsize=8)
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel("success (Wilson 95 %)")
        ax.set_title(f"{s}: mismatch conditions, paired seeds", fontsize=9)
        ax.legend(fontsize=7, ncol=min(len(ctrls), 5), loc="lower left")
    fig.tight_layout()
    atomic_savefig(fig, path)


def output_paths(json_path) -> dict:
    """The files written next to the JSON: ``{"json", "markdown", "success_plot", "decision_plot",
    "robustness_plot"}`` (the last only with mismatch conditions)."""
    p = Path(json_path)
    stem = p.with_suffix("")
    return {"json": p, "markdown": stem.with_suffix(".md"), "success_plot": Path(f"{stem}_success.png"),
            "decision_plot": Path(f"{stem}_decision_ms.png"), "robustness_plot": Path(f"{stem}_robustness.png")}


# ---------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------


def _names(values) -> list[str]:
    out = []
    for v in values or []:
        out += [x.strip() for x in str(v).split(",") if x.strip()]
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", required=True, help="output JSON file (a .md table and two .png plots go next to it)")
    p.add_argument("--scenarios", nargs="+", default=list(DEFAULT_SCENARIOS),
                   help="scenario rungs (space- or comma-separated)")
    p.add_argument("--controllers", nargs="+", default=None,
                   help="controllers (space- or comma-separated; default: every registered one); rl:PATH a policy "
                        "trained by `mrinav train` (a zip, a run directory or a shipped name; SB3 zips are pickles: "
                        "give only files you trust), rl:shipped every shipped policy")
    p.add_argument("--episodes", type=int, default=50, help="episodes per rung and controller")
    p.add_argument("--seed", type=int, default=0, help=f"S: evaluation seeds are {EVAL_SEED_BASE} + S + i")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--jobs", "-j", type=int, default=None, metavar="N",
                   help="run the episodes on the sweep engine's local process pool of N processes "
                        "(without --jobs, --workers or --scheduler: serially, in this process)")
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="run the episodes on a local Dask cluster of N single-threaded worker processes "
                        "(the sweep extra)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the episodes on the Dask cluster at ADDRESS (tcp://HOST:PORT)")
    p.add_argument("--chunk", type=int, default=None, metavar="K",
                   help="seeds per task (one task: one controller on one rung under one condition for K seeds; "
                        "default: a quarter of --episodes)")
    p.add_argument("--sweep-dir", default=None, metavar="DIR",
                   help="keep the engine's task folders in DIR (a rerun reuses finished tasks; on a cluster of "
                        "several hosts a folder every worker can write); default: a temporary folder")
    p.add_argument("--max-steps", type=int, default=None, help="time limit in cycles (default: each scenario's)")
    p.add_argument("--settings", default=None, metavar="JSON",
                   help='controller settings as JSON, e.g. \'{"pid": {"reference_fraction": 0.6}}\'')
    p.add_argument("--conditions", nargs="+", default=["nominal"],
                   help="mismatch conditions (space- or comma-separated, or 'all'): nominal, radius+20, radius-20, "
                        "magvol+20, magvol-20, flow+20, flow-20, noise_x2, latency+1; nominal is always run")
    p.add_argument("--boluses", default="auto",
                   help="boluses per seed: 'auto' (trains of %d on rungs that carry coil heat over, else 1) or K"
                        % BOLUS_TRAIN)
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    from mrinav.config import ConfigError
    from mrinav.io import atomic_write_json, atomic_write_text

    scenarios = _names(args.scenarios)
    controllers = _names(args.controllers) if args.controllers else None
    settings = None
    if args.settings:
        try:
            settings = json.loads(args.settings)
        except json.JSONDecodeError as err:
            raise ConfigError(f"--settings: not valid JSON: {err}") from None
        if not isinstance(settings, dict) or not all(isinstance(v, dict) for v in settings.values()):
            raise ConfigError('--settings: allowed a JSON object {"controller": {"field": value}}')
    for name in ("jobs", "workers", "chunk"):
        val = getattr(args, name)
        if val is not None and not 1 <= val <= 4096:
            raise ConfigError(f"--{name} = {val}: allowed an integer in [1, 4096]")
    if args.max_steps is not None and args.max_steps < 1:
        raise ConfigError(f"--max-steps = {args.max_steps}: allowed ≥ 1")
    conditions = _names(args.conditions)
    if "all" in conditions:
        from mrinav.envs.mismatch import CONDITIONS
        conditions = list(CONDITIONS)
    boluses = args.boluses
    if boluses != "auto":
        try:
            boluses = int(boluses)
        except ValueError:
            raise ConfigError(f"--boluses = {boluses!r}: allowed 'auto' or an integer ≥ 1") from None
    def log(msg: str) -> None:      # the engine's few lines: finished tasks reused, Dask address, worker deaths
        print(msg, file=sys.stderr, flush=True)

    try:
        report, times = benchmark(scenarios, controllers, args.episodes, args.seed, workers=args.workers,
                                  jobs=args.jobs, scheduler=args.scheduler, chunk=args.chunk,
                                  sweep_dir=args.sweep_dir, max_steps=args.max_steps,
                                  progress=not args.no_progress, controller_settings=settings,
                                  conditions=conditions, boluses=boluses, log=log)
    except BenchTaskError as err:
        tb = (err.rows[0].get("error") or {}).get("traceback")
        if tb:
            print(tb.rstrip(), file=sys.stderr)
        print(f"mrinav bench controllers: {err}", file=sys.stderr)
        return 1
    paths = output_paths(args.json)
    if "robustness" not in report:
        paths.pop("robustness_plot")
    atomic_write_json(paths["json"], report)
    table = markdown_table(report)
    rob = robustness_table(report)
    if rob:
        table += "\n" + rob
    atomic_write_text(paths["markdown"], table)
    if not args.no_plots:
        plot_success(report, paths["success_plot"])
        plot_decision_times(times, paths["decision_plot"])
        if "robustness_plot" in paths:
            plot_robustness(report, paths["robustness_plot"])
    print(table)
    sw = report["sweep"]
    print(f"{len(report['episodes'])} episodes in {report['wall_s']:.1f} s ({sw['tasks']} tasks of ≤ {sw['chunk']} seeds, "
          f"{sw['runner']}" + (f", {sw['skipped']} reused from {sw['dir']}" if sw["skipped"] else "") + "); wrote "
          + ", ".join(str(p) for k, p in paths.items() if not (args.no_plots and k.endswith("plot"))))
    return 0
