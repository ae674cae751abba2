"""One episode (or bolus train) of a controller on a scenario rung: the benchmark's rollout loop.

**Episode.** :func:`run_episode` is a pure function of ``(scenario name + overrides,
controller name + settings, seed)`` returning a JSON-ready result dict, so a sweep engine
can map it over a process pool or Dask (:mod:`mrinav.bench.controllers`). It builds the
environment and the controller (cached per process; the controller's ``reset`` must clear
all episode state, which the determinism test checks), resets both with the seed and loops::

    a = controller.act(observation)        # the observation array only: no info, no reward
    observation, reward, terminated, truncated, info = env.step(a)

The *runner* reads ``info`` and the simulator's true state for the metrics; the controller
never sees them.

**Seeds.** Evaluation seeds are ``10_000 + S, …, 10_000 + S + N − 1`` (:func:`evaluation_seeds`,
``S ≥ 0``), the same for every controller on a rung (paired comparison). Seeds below 10 000
are for tuning and training; the baselines' designs use no seeds at all (model-based, from
the scanner, the nominal body and the tracker's model).

**The controller's own seed.** The environment is reset with the evaluation seed; the
controller is reset with a seed of its own, :func:`controller_seed` — drawn from a separate
``numpy.random.SeedSequence`` stream of the evaluation seed (``spawn_key`` =
(:data:`CONTROLLER_SEED_STREAM`, bolus)), so that the controller cannot rebuild the episode's
draws (target, start, noise, flow phase) from its seed, while a stochastic controller stays
reproducible and paired across controllers. Every bolus of a train gets its own controller
seed (the environment's later boluses continue its stream unseeded). No shipped controller
draws random numbers (the baselines, the NMPC and the oracle are deterministic; ``rl:``
policies act deterministically), so their results are those of the episode-seed protocol.

**Metrics** (per episode; aggregated per rung × controller in
:func:`mrinav.bench.controllers.aggregate`):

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

**Bolus trains.** On rungs whose coil heat carries over between episodes
(``bifurcation_heat``: ``LadderOptions.inter_bolus_s`` set) a seed is a *train*
(:func:`run_train`): the seeded reset, then ``boluses − 1`` further boluses by ``reset()``
without a seed (the coil's heat carried over; the controller is reset with
:func:`controller_seed` of the train's seed and the bolus index).
``boluses="auto"`` plays :data:`BOLUS_TRAIN` boluses on such rungs and single episodes
elsewhere (:func:`boluses_for`).

**Mismatch conditions** (``condition``, :data:`mrinav.envs.mismatch.CONDITIONS`): the
controller is built from the nominal scenario, the episode runs on the perturbed world
(:func:`mrinav.envs.mismatch.world_env`: nominal tracker and observation units).
"""

from __future__ import annotations

import functools
import json
import math
import time

import numpy as np

from mrinav.nav.scanner import cycle_square_integral, is_derated

#: First evaluation seed (``--seed S`` adds S); tuning/training seeds stay below it.
EVAL_SEED_BASE = 10_000
#: ``SeedSequence`` spawn-key word of the controllers' seed stream (ASCII "ctrl").
CONTROLLER_SEED_STREAM = 0x6374726C

#: Boluses per train on rungs with coil heat carried over (``--boluses auto``), as
#: experiments/ladder_rungs.py ``--boluses 16``.
BOLUS_TRAIN = 16


def evaluation_seeds(episodes: int, seed: int = 0) -> list[int]:
    """The evaluation seeds ``EVAL_SEED_BASE + seed + i`` for ``i < episodes``."""
    return [EVAL_SEED_BASE + int(seed) + i for i in range(int(episodes))]



def controller_seed(seed: int, bolus: int = 0) -> int:
    """The seed :func:`run_train` hands to ``Controller.reset`` for bolus ``bolus`` of the train
    (or episode) of evaluation seed ``seed``: ``SeedSequence(seed, spawn_key=(CONTROLLER_SEED_STREAM,
    bolus)).generate_state(1)[0]``, an integer in [0, 2^32). A stream independent of the
    environment's (``reset(seed=seed)`` uses ``SeedSequence(seed)`` with an empty spawn key)."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(CONTROLLER_SEED_STREAM, int(bolus)))
    return int(ss.generate_state(1, np.uint32)[0])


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
    ``controller_settings``, ``seed``, ``bolus`` (0), ``controller_seed``, ``success``, ``outcome``, ``steps``,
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
                       decision_times, controller_seed(int(seed), j))
        out.append({"scenario": scenario, "scenario_overrides": dict(scenario_overrides or {}), "condition": condition,
                    "controller": controller, "controller_settings": dict(controller_settings or {}),
                    "seed": int(seed), "bolus": j, "controller_seed": controller_seed(int(seed), j),
                    "privileged": bool(ctrl.privileged), **played})
    return out


def _play(env, ctrl, scn, seed: int | None, controller: str, max_steps: int | None, decision_times: bool,
          ctrl_seed: int | None = None) -> dict:
    """Play one episode (``seed`` None: the next bolus of the running train); the controller is
    reset with ``ctrl_seed`` (:func:`controller_seed`), never with the environment's seed."""
    from mrinav.controllers.base import CommandLimits

    core = env.core
    d, nb = env.params.dim, env.params.n_bodies
    sc = scn.scanner
    limits = CommandLimits.from_scanner(sc, d)     # the runner's own check, not the controller's
    sp = sc.params()
    tr = sp.repetition_time
    limit = int(max_steps or scn.max_episode_steps)

    obs, info = env.reset(seed=seed)
    ctrl.reset(ctrl_seed)
    if getattr(ctrl, "plant_access", False):     # a planning reference (oracle_plan): the plant, read-only
        ctrl.bind_plant(env.unwrapped.plant_view())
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
        derated += int(is_derated(prev, peak, sp))
        ms_sum += cycle_square_integral(peak, sp) / tr     # mean square of this cycle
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



__all__ = ["EVAL_SEED_BASE", "BOLUS_TRAIN", "CONTROLLER_SEED_STREAM", "controller_seed", "evaluation_seeds",
           "heat_carries_over", "boluses_for", "run_episode",
           "run_train"]
