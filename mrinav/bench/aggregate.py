"""``mrinav bench aggregate``: the size-regulation task's controllers on paired seeds.

Every controller of :data:`mrinav.controllers.aggregation.AGGREGATION_CONTROLLERS` runs on
``mrinav/Aggregate-size-v0`` over the same evaluation seeds (``10000 + S + i``, as the
controller benchmark's :func:`mrinav.bench.controllers.evaluation_seeds`), so the rows are
paired: row k of every controller starts from the same placement, Brownian and imaging
noise. A row has the controller benchmark's keys where they mean something here
(``scenario``, ``condition``, ``controller``, ``privileged``, ``episodes``, ``successes``,
``success_rate``, ``success_ci`` — Wilson 95 % —, ``decision_ms_median``, ``decision_ms_p99``,
``decision_ms_max``, ``solver_failures``, ``steps``, ``outcomes``, ``seeds``) plus the task's:
``final_size_mean``, ``final_size_median``, ``size_error_mean`` (|⟨N⟩ − target|/target at the
end), ``time_to_band_s`` (median simulated time at which the true size first entered the
band, among episodes where it did), ``field_mean_T`` (mean commanded field magnitude),
``refused``, ``env_ms_per_step`` (median wall time of an env step). ``paired`` compares each
controller with the model-based one seed by seed (both succeed / only the model-based /
only the other / neither).

``loop_speed`` (:func:`backend_speed`, ``--speed-rounds``): per size-task id
(``mrinav/Aggregate-size-v0``, all pairs; ``mrinav/Aggregate-size-v1``, the dipole sum cut at
4 diameters over the compiled loop's neighbour list) the wall time of an env step with the
compiled loop and with its twin, the Python path stepping the engine's integrator per
simulator step: medians of interleaved rounds in one process, their ratio ``speedup``, the
time NumPy takes to draw a step's Brownian numbers (``noise_s_per_step``: the Python path's
draws; the compiled loop draws the same numbers itself, inside its time), and the largest
position difference of the two after the same seeded actions.

The loop calls ``act`` with the observation alone (never ``info``, the reward or the state);
``info`` is read here, by the benchmark, for the true size.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np

from mrinav.config import ConfigError
from mrinav.io import atomic_write_text
from mrinav.stats import wilson_interval

from .rollout import controller_seed, evaluation_seeds

MODEL = "agg_size_law"


def run_episode(scenario, controller: str, seed: int, settings: dict | None = None, env=None) -> dict:
    """One episode of ``controller`` on ``scenario`` (an :class:`AggregateScenario`) from ``seed``."""
    import mrinav.controllers.aggregation  # noqa: F401  (registers the agg_* controllers)
    from mrinav.controllers import make_controller

    ctrl = make_controller(controller, scenario, **(settings or {}))
    env = env if env is not None else scenario.make_env()
    obs, _ = env.reset(seed=int(seed))
    ctrl.reset(controller_seed(int(seed)))      # a stream of its own, not the environment's seed
    u = env.unwrapped
    target, tol = u.target_size, u.size_tolerance
    decisions, steps_ms, fields = [], [], []
    in_band_t = None
    done = False
    info: dict = {}
    while not done:
        t0 = time.perf_counter()
        a = ctrl.act(obs)
        t1 = time.perf_counter()
        obs, _, terminated, truncated, info = env.step(a)
        steps_ms.append(1e3 * (time.perf_counter() - t1))
        decisions.append(1e3 * (t1 - t0))
        b0, _ = u._command(a)
        fields.append(float(np.linalg.norm(b0)))
        if in_band_t is None and abs(info["mean_size"] - target) <= tol * target:
            in_band_t = info["sim_time_s"]
        done = terminated or truncated
    outcome = "success" if info.get("success") else ("refused" if info.get("refused") else
                                                     ("overshoot" if info["mean_size"] > target else "undershoot"))
    return {"scenario": scenario.name, "controller": controller, "seed": int(seed), "success": bool(info.get("success")),
            "outcome": outcome, "final_size": float(info["mean_size"]), "size_error": float(info["size_error"]),
            "time_to_band_s": in_band_t, "steps": len(decisions), "field_mean_T": float(np.mean(fields)),
            "refused": bool(info.get("refused")), "decision_ms": decisions,
            "env_ms_per_step": float(np.median(steps_ms)), "solver_failures": int(ctrl.stats.get("solver_failures", 0))}


def summarise(episodes: list[dict]) -> dict:
    """One row from a controller's episodes (keys as the controller benchmark's where meaningful)."""
    n = len(episodes)
    k = sum(e["success"] for e in episodes)
    lo, hi = wilson_interval(k, n)
    dec = np.concatenate([e["decision_ms"] for e in episodes])
    ttb = [e["time_to_band_s"] for e in episodes if e["time_to_band_s"] is not None]
    outcomes: dict = {}
    for e in episodes:
        outcomes[e["outcome"]] = outcomes.get(e["outcome"], 0) + 1
    e0 = episodes[0]
    return {"scenario": e0["scenario"], "condition": "nominal", "controller": e0["controller"], "privileged": False,
            "episodes": n, "successes": k, "success_rate": k / n if n else 0.0, "success_ci": [lo, hi],
            "final_size_mean": statistics.fmean(e["final_size"] for e in episodes),
            "final_size_median": statistics.median(e["final_size"] for e in episodes),
            "size_error_mean": statistics.fmean(e["size_error"] for e in episodes),
            "time_to_band_s": statistics.median(ttb) if ttb else None,
            "field_mean_T": statistics.fmean(e["field_mean_T"] for e in episodes),
            "refused": sum(e["refused"] for e in episodes),
            "decision_ms_median": float(np.median(dec)), "decision_ms_p99": float(np.percentile(dec, 99)),
            "decision_ms_max": float(np.max(dec)),
            "env_ms_per_step": statistics.median(e["env_ms_per_step"] for e in episodes),
            "solver_failures": sum(e["solver_failures"] for e in episodes),
            "steps": sum(e["steps"] for e in episodes), "outcomes": outcomes,
            "seeds": [episodes[0]["seed"], episodes[-1]["seed"]]}


def paired(by_controller: dict[str, list[dict]], model: str = MODEL) -> list[dict]:
    """Seed-by-seed comparison of every controller with ``model``."""
    out = []
    if model not in by_controller:
        return out
    ref = {e["seed"]: e["success"] for e in by_controller[model]}
    for name, eps in by_controller.items():
        if name == model:
            continue
        c = {"both": 0, "only_" + model: 0, "only_other": 0, "neither": 0}
        for e in eps:
            m, o = ref[e["seed"]], e["success"]
            c["both" if m and o else ("only_" + model if m else ("only_other" if o else "neither"))] += 1
        out.append({"controller": name, "against": model, **c})
    return out


SPEED_IDS = ("mrinav/Aggregate-size-v0", "mrinav/Aggregate-size-v1")


def backend_speed(env_id: str, rounds: int = 5, steps: int = 20, repeat: int = 10, numpy_kernels: bool = False,
                  **make_kwargs) -> dict:
    """Wall time per env step of ``env_id`` with ``backend="compiled"`` and ``"python"``
    (both made with ``make_kwargs`` too, e.g. ``brownian=True``), and with
    ``numpy_kernels`` also ``backend="numpy"`` (the Python path on the engine's NumPy force
    kernels, the kernels' readable twins).

    All envs in this process, seeded alike, warmed up; then ``rounds`` interleaved rounds
    (compiled, python, …) of ``steps`` seeded random actions (the compiled rounds cycle them
    ``repeat`` times, so that a round lasts tens of ms). Returns the medians [s], every
    round, ``speedup`` (python / compiled; with ``numpy_kernels`` also ``speedup_numpy``,
    numpy / compiled), the median time NumPy takes for the step's Brownian draws alone [s]
    (part of the Python path's step) and the largest position difference from the compiled
    loop after 10 identical steps [radii] (``..._numpy`` for the NumPy kernels)."""
    backends = ("compiled", "python", "numpy") if numpy_kernels else ("compiled", "python")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)     # v0 has a newer version
        envs = {b: gym.make(env_id, backend=b, **make_kwargs) for b in backends}
    rng = np.random.default_rng(0)
    space = envs["compiled"].action_space
    actions = [rng.uniform(space.low, space.high).astype(np.float32) for _ in range(steps)]
    final = {}
    for b, env in envs.items():
        env.reset(seed=0)
        for a in actions[:10]:
            env.step(a)
        final[b] = env.unwrapped.state.positions.copy()
        env.reset(seed=0)
        for a in actions[:3]:
            env.step(a)

    def one_round(env, reps):
        t = time.perf_counter()
        for _ in range(reps):
            for a in actions:
                _, _, terminated, truncated, _ = env.step(a)
                if terminated or truncated:
                    env.reset()
        return (time.perf_counter() - t) / (len(actions) * reps)

    load0 = os.getloadavg()
    times = {b: [] for b in envs}
    noise = []
    u = envs["compiled"].unwrapped
    for _ in range(rounds):
        for b, env in envs.items():
            times[b].append(one_round(env, repeat if b == "compiled" else 1))
        if u._stepper is not None and u._stepper.brownian:
            g = np.random.default_rng(1)
            t = time.perf_counter()
            for _ in range(steps):
                u._stepper.draw_noise(g, u.steps_per_action)
            noise.append((time.perf_counter() - t) / steps)
    med = {b: float(np.median(v)) for b, v in times.items()}
    st = u._stepper
    extra = {}
    if numpy_kernels:
        extra = {"speedup_numpy": med["numpy"] / med["compiled"],
                 "max_position_difference_radii_after_10_steps_numpy":
                     float(np.max(np.abs(final["compiled"] - final["numpy"])) / envs["compiled"].unwrapped.radius)}
    return {"env": env_id, "rounds": rounds, "steps": steps, "median_s_per_step": med, "rounds_s_per_step": times,
            "speedup": med["python"] / med["compiled"], **extra,
            "noise_s_per_step": float(np.median(noise)) if noise else 0.0,
            "neighbour_list": bool(st is not None and math.isfinite(st.list_cutoff)),
            "max_position_difference_radii_after_10_steps":
                float(np.max(np.abs(final["compiled"] - final["python"])) / u.radius),
            "load_average_start": load0, "load_average_end": os.getloadavg()}


def benchmark(controllers=None, episodes: int = 20, seed: int = 0, scenario: str = "size",
              keep_episodes: bool = False, speed_rounds: int = 5) -> dict:
    """Run every controller over the same seeds; returns the report (JSON-ready)."""
    from mrinav.controllers.aggregation import AGGREGATION_CONTROLLERS, aggregate_scenario

    names = list(controllers or AGGREGATION_CONTROLLERS)
    scn = aggregate_scenario(scenario)
    seeds = evaluation_seeds(episodes, seed)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    env = scn.make_env()
    by: dict[str, list[dict]] = {}
    for name in names:
        by[name] = [run_episode(scn, name, s, env=env) for s in seeds]
    u = env.unwrapped
    from mrinav.controllers import make_controller
    designs = {n: make_controller(n, scn).describe() for n in names}
    report = {
        "benchmark": "aggregate", "command": f"mrinav bench aggregate --episodes {episodes} --seed {seed}",
        "scenario": {"name": scn.name, "env_id": scn.env_id, "settings": {k: v for k, v in scn.settings().items()},
                     "n": int(u.particles.n), "radius_m": float(u.radius), "b_max_T": u.b0, "dt_s": u.dt,
                     "step_time_s": u.dt * u.steps_per_action, "budget_s": u.dt * u.steps_per_action * u.time_budget_steps,
                     "target_size": u.target_size, "size_tolerance": u.size_tolerance, "backend": u.backend,
                     "tracking": u.tracking.as_dict()},
        "seeds": seeds, "results": [summarise(by[n]) for n in names], "paired": paired(by),
        "controllers": designs,
        "machine": {"load_average_start": load0, "load_average_end": os.getloadavg(),
                    "wall_s": time.perf_counter() - t0},
    }
    report["loop_speed"] = ([backend_speed(i, speed_rounds) for i in SPEED_IDS] if speed_rounds > 0 else None)
    if keep_episodes:
        report["episodes"] = {n: [{k: v for k, v in e.items() if k != "decision_ms"} for e in by[n]] for n in names}
    return report


def _fmt(v, scale=1.0, digits=3):
    return "–" if v is None else f"{v * scale:.{digits}g}"


def markdown_table(report: dict) -> str:
    """The rows as a Markdown table."""
    s = report["scenario"]
    lines = [f"Target ⟨N⟩ = {s['target_size']:g} ± {100 * s['size_tolerance']:.0f} % at the end of "
             f"{1e6 * s['budget_s']:.0f} µs ({s['n']} spheres of a = {1e9 * s['radius_m']:.0f} nm, "
             f"field ≤ {s['b_max_T']:g} T); {report['results'][0]['episodes']} paired seeds.", "",
             "| controller | success | rate [95 % CI] | final ⟨N⟩ mean / median | size error mean | "
             "time into band µs (median) | mean field mT | decision ms median / p99 | outcomes |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in report["results"]:
        lo, hi = r["success_ci"]
        oc = ", ".join(f"{k} {v}" for k, v in sorted(r["outcomes"].items()))
        lines.append(f"| {r['controller']} | {r['successes']}/{r['episodes']} | {r['success_rate']:.2f} "
                     f"[{lo:.2f}, {hi:.2f}] | {r['final_size_mean']:.2f} / {r['final_size_median']:.2f} | "
                     f"{r['size_error_mean']:.2f} | {_fmt(r['time_to_band_s'], 1e6)} | {1e3 * r['field_mean_T']:.0f} | "
                     f"{r['decision_ms_median']:.4f} / {r['decision_ms_p99']:.4f} | {oc} |")
    if report.get("paired"):
        lines.append("")
        lines.append("Paired against " + report["paired"][0]["against"] + " (same seeds): " + "; ".join(
            f"{p['controller']}: both {p['both']}, only {p['against']} {p['only_' + p['against']]}, "
            f"only {p['controller']} {p['only_other']}, neither {p['neither']}" for p in report["paired"]) + ".")
    return "\n".join(lines) + "\n"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", required=True, help="output JSON file (a Markdown table is written next to it, .md)")
    p.add_argument("--episodes", type=int, default=20, help="episodes (paired seeds) per controller")
    p.add_argument("--seed", type=int, default=0, help="evaluation seeds start at 10000 + SEED")
    p.add_argument("--controllers", nargs="+", default=None, help="controllers (default all agg_*)")
    p.add_argument("--keep-episodes", action="store_true", help="store every episode in the JSON")
    p.add_argument("--speed-rounds", type=int, default=5,
                   help="rounds of the compiled-against-Python timing per size id (loop_speed; 0: skip)")


def run(args) -> int:
    if not 1 <= args.episodes <= 100000:
        raise ConfigError(f"--episodes = {args.episodes}: allowed range [1, 100000]")
    if not 0 <= args.speed_rounds <= 1000:
        raise ConfigError(f"--speed-rounds = {args.speed_rounds}: allowed range [0, 1000]")
    report = benchmark(args.controllers, args.episodes, args.seed, keep_episodes=args.keep_episodes,
                       speed_rounds=args.speed_rounds)
    path = Path(args.json)
    table = markdown_table(report)
    report["markdown"] = table
    atomic_write_text(path, json.dumps(report, indent=1))
    atomic_write_text(path.with_suffix(".md"), table)
    print(table, end="")
    for r in report["loop_speed"] or ():
        m = r["median_s_per_step"]
        print(f"{r['env']}: compiled {1e3 * m['compiled']:.3f} ms, python {1e3 * m['python']:.2f} ms per step, "
              f"speed-up {r['speedup']:.1f}x (NumPy's Brownian draws {1e3 * r['noise_s_per_step']:.3f} ms of the python step; "
              f"neighbour list {r['neighbour_list']})")
    print(f"wrote {path} and {path.with_suffix('.md')}")
    return 0
