"""``mrinav bench env --convergence``: outcome convergence of the v1 body motion against its tolerance.

For every v1 task id (``mrinav/Navigate-<scenario>-v1``, :func:`mrinav._registration.task_ids`;
``mrinav/Navigate-v1`` is the ``phantom`` task with ``scenario=`` free), every controller
(``zero``, ``push``, ``nmpc`` and the shipped PPO policy of the task where there is one,
by default) and every paired seed, one episode at each studied tolerance and one at the
reference tolerance (100× tighter than the tightest studied, unless given), from the same
seed. Per (task, controller, tolerance):

- ``agreement``: fraction of seeds whose outcome (``target``, ``wrong_branch``, ``timeout``)
  equals the reference's, with its Wilson score 95 % interval ``agreement_ci``
  (:func:`mrinav.stats.wilson_interval`);
- ``arrival_diff_median``: median over seeds that arrive in both runs of
  ``|t − t_ref| / t_ref`` (``t``: simulated time at arrival);
- ``path_diff_max_radii``: largest distance between the run's and the reference's true body
  positions at the same cycle (over the cycles both are in the tree), in root lumen radii,
  over all seeds (``…_agreeing``: over the seeds with the reference's outcome only);
- ``cpu_us_per_step``: median over seeds of the episode's process CPU time per step
  (environment and controller; the controller's share is ``controller_cpu_us_per_step``,
  the environment's ``env_cpu_us_per_step``);
- ``accepted_steps_per_cycle``: the integrator's accepted steps per cycle (median over seeds).

**What the controllers see.** A controller is built once from the nominal v1 scenario (the
same controller for every tolerance), reset with :func:`mrinav.bench.rollout.controller_seed`
of the episode seed, and fed the observation array only (read-only: no ``info``, no true
state), as in :mod:`mrinav.bench.rollout`. The runner reads the simulator's true positions
for the path difference. Once two runs differ, the controller's commands can differ too: the
outcome agreement measures the whole closed loop, as a user sees it.

**Seeds.** The evaluation seeds of the controller benchmark, ``10 000 + S + i``
(:func:`mrinav.bench.rollout.evaluation_seeds`), the same for every controller and every
tolerance; training and tuning seeds stay below 10 000. Every seed is a single episode from
the seeded reset (on ``bifurcation_heat`` too: no bolus trains).

**Through the sweep engine.** One task of the kind ``bench_convergence``
(:func:`run_convergence_task`) per task id × controller × chunk of ``chunk`` consecutive
seeds; a task plays, per seed, the reference and then every studied tolerance and returns
per-seed figures (no trajectories), so the pairing stays inside one process. The tasks run
serially, on the engine's process pool (``jobs``) or on Dask, with the engine's progress bar;
with ``sweep_dir`` a rerun reuses finished tasks (their identity includes a digest of the
motion, environment and controller sources, :func:`code_digest`).

**Choosing the default tolerance** (:func:`choose_tolerance`): the loosest studied tolerance
at which, for every required controller (``zero``, ``push``, ``nmpc``) on every task studied,
``agreement`` ≥ 0.995 and ``arrival_diff_median`` ≤ 0.01.
"""

from __future__ import annotations

import hashlib
import math
import statistics
import time
from pathlib import Path

import numpy as np

#: Default controllers of the study (``ppo``: the shipped PPO policy of the task, where one exists).
CONTROLLERS = ("zero", "push", "nmpc", "ppo")
#: Default studied tolerances.
TOLERANCES = (1e-2, 1e-3, 1e-4)
#: Seeds per task of the sweep engine (consecutive; a fixed size, so that a run with more
#: seeds reuses the chunks of a smaller one from ``sweep_dir``).
CHUNK = 25
#: Controllers and thresholds of the default-tolerance rule (:func:`choose_tolerance`).
REQUIRED = ("zero", "push", "nmpc")
AGREEMENT_MIN = 0.995
ARRIVAL_DIFF_MAX = 0.01

#: Name and version of the sweep task kind (raise the version when the task's results change).
KIND = "bench_convergence"
KIND_VERSION = 1

_CODE = ("mrinav/nav", "envs", "controllers")


def code_digest() -> str:
    """SHA-256 of the sources of the body motion (``mrinav/nav``), the environments (``envs``)
    and the controllers (``controllers``): part of every task's identity, so results computed
    by other code are not reused from a sweep folder."""
    import mrinav
    import mrinav.controllers
    import mrinav.envs

    roots = [Path(mrinav.__file__).parent / "nav", Path(mrinav.envs.__file__).parent,
             Path(mrinav.controllers.__file__).parent]
    h = hashlib.sha256()
    for root in roots:
        for f in sorted(root.glob("*.py")):
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def resolve_controller(name: str, scenario: str) -> str | None:
    """The controller name a study row runs: ``ppo`` → ``rl:NAME``, the shipped policy trained
    on the scenario's v1 task, else the one trained on its v0 task (the same observation; the
    study measures the v1 motion's convergence under that closed loop, not the policy's
    score), found by :func:`mrinav.rl.policy.shipped_for`; None: neither is shipped. Other
    names unchanged."""
    if name != "ppo":
        return name
    from mrinav.rl.policy import shipped_for

    found = shipped_for(f"mrinav/Navigate-{scenario}-v1") or shipped_for(f"mrinav/Navigate-{scenario}-v0")
    return None if found is None else f"rl:{found}"


def _settings_key(controller: str) -> str:
    """The settings a study row's controller is built with: a policy (``rl:``) may have been
    trained on the v0 task (:func:`resolve_controller`), so it acts on the v1 rung as a
    transfer (``any_physics``); every other controller its defaults."""
    from mrinav.bench.rollout import _key

    return _key({"any_physics": True}) if controller.startswith("rl:") else "{}"


def _overrides(tolerance: float | None) -> dict:
    return {"physics": "v1"} if tolerance is None else {"physics": "v1", "tolerance": float(tolerance)}


def play(scenario: str, controller: str, seed: int, tolerance: float, max_steps: int | None = None) -> dict:
    """One episode on the v1 scenario at ``tolerance``: outcome, arrival time, the true
    positions per cycle (``path`` [steps + 1, bodies, dim], NaN once a body left the tree),
    CPU times [µs per step] and the integrator's counters per cycle."""
    from mrinav.bench.rollout import _controller, _env, _key, _scenario, controller_seed

    scn = _scenario(scenario, _key(_overrides(tolerance)))
    ctrl = _controller(controller, _settings_key(controller), scenario, _key(_overrides(None)))
    env = _env(scenario, _key(_overrides(tolerance)), bool(ctrl.privileged), "nominal")
    limit = int(max_steps or scn.max_episode_steps)
    obs, info = env.reset(seed=int(seed))
    ctrl.reset(controller_seed(int(seed)))
    core = env.core
    c_start = core.counters[0].copy()
    path = [core.pos[0].copy()]
    t_ctrl = 0.0
    c0 = time.process_time()
    steps, terminated = 0, False
    while not terminated and steps < limit:
        view = obs.copy()
        view.flags.writeable = False
        t1 = time.process_time()
        a = ctrl.act(view)
        t_ctrl += time.process_time() - t1
        obs, _, terminated, _, info = env.step(a)
        steps += 1
        core = env.core
        path.append(np.where((core.status[0] == 0)[:, None], core.pos[0], np.nan))
    cpu = time.process_time() - c0
    counters = env.core.counters[0] - c_start
    success = bool(info["success"])
    outcome = "target" if success else ("wrong_branch" if terminated else "timeout")
    n = max(steps, 1)
    return {"outcome": outcome, "arrival_s": float(info["sim_time_s"]) if success else None, "steps": steps,
            "cpu_us_per_step": 1e6 * cpu / n, "controller_cpu_us_per_step": 1e6 * t_ctrl / n,
            "env_cpu_us_per_step": 1e6 * (cpu - t_ctrl) / n,
            "accepted_steps_per_cycle": float(counters[0]) / n, "rejected_steps_per_cycle": float(counters[1]) / n,
            "path": np.array(path), "root_radius": float(scn.tree.radii[scn.tree.root])}


def path_difference(run: dict, ref: dict) -> float:
    """Largest distance between the true body positions of two episodes at the same cycle,
    over the cycles both have with the body in the tree [root lumen radii] (0 when none)."""
    n = min(len(run["path"]), len(ref["path"]))
    d = np.linalg.norm(run["path"][:n] - ref["path"][:n], axis=-1) / ref["root_radius"]
    return float(np.nanmax(d)) if np.any(np.isfinite(d)) else 0.0


def _summary(r: dict) -> dict:
    return {k: v for k, v in r.items() if k not in ("path", "root_radius")}


def tol_key(tolerance: float) -> str:
    """The JSON key of a tolerance (``f"{tolerance:g}"``)."""
    return f"{float(tolerance):g}"


# ---------------------------------------------------------------------------------------
# The sweep engine's task kind: a chunk of seeds of one task id and controller
# ---------------------------------------------------------------------------------------


def validate_convergence_task(spec: dict) -> dict:
    """Resolve a ``bench_convergence`` task (``scenario``, ``controller``, ``seeds``,
    ``tolerances``, ``reference``, optional ``max_steps``); one-line
    :class:`~mrinav.config.ConfigError` naming the field otherwise."""
    from mrinav._registration import NO_V1, TASK_STEPS
    from mrinav.config import ConfigError
    from mrinav.controllers import get_factory
    from mrinav.nav.dynamics_v1 import TOLERANCE_RANGE

    allowed = {"scenario", "controller", "seeds", "tolerances", "reference", "max_steps", "code_sha256"}
    extra = sorted(set(spec) - allowed)
    if extra:
        raise ConfigError(f"{extra[0]}: unknown field; allowed {', '.join(sorted(allowed))}")
    scn = spec.get("scenario")
    if scn not in TASK_STEPS or scn in NO_V1:
        raise ConfigError(f"scenario = {scn!r}: allowed {', '.join(t for t in TASK_STEPS if t not in NO_V1)}")
    ctrl = spec.get("controller")
    if not isinstance(ctrl, str) or not ctrl:
        raise ConfigError(f"controller = {ctrl!r}: allowed a controller name")
    get_factory(ctrl)
    seeds = spec.get("seeds")
    if (not isinstance(seeds, list) or not seeds or any(isinstance(s, bool) or not isinstance(s, int)
                                                        or not 0 <= s < 2**32 for s in seeds)
            or len(set(seeds)) != len(seeds)):
        raise ConfigError(f"seeds = {seeds!r}: allowed a non-empty list of distinct integers in [0, 2^32)")
    lo, hi = TOLERANCE_RANGE
    tols = spec.get("tolerances")
    ref = spec.get("reference")
    if not isinstance(tols, list) or not tols or any(not isinstance(t, (int, float)) or not lo <= t <= hi
                                                     for t in tols):
        raise ConfigError(f"tolerances = {tols!r}: allowed a non-empty list in [{lo:g}, {hi:g}]")
    if not isinstance(ref, (int, float)) or not lo <= ref <= hi:
        raise ConfigError(f"reference = {ref!r}: allowed [{lo:g}, {hi:g}]")
    ms = spec.get("max_steps")
    if ms is not None and (isinstance(ms, bool) or not isinstance(ms, int) or not 1 <= ms <= 1_000_000):
        raise ConfigError(f"max_steps = {ms!r}: allowed an integer in [1, 1000000] or null")
    return {"scenario": scn, "controller": ctrl, "seeds": [int(s) for s in seeds],
            "tolerances": [float(t) for t in tols], "reference": float(ref), "max_steps": ms,
            "code_sha256": spec.get("code_sha256") or code_digest()}


def run_convergence_task(spec: dict, seed: int | None, task_dir) -> dict:
    """Per seed of the task: the reference episode, then one episode per studied tolerance
    with its path difference against the reference. ``{"seeds": [{"seed", "reference":
    {...}, "runs": {tolerance key: {..., "path_diff_max_radii"}}}], "cpu_s": the task's process
    CPU time}`` (CPU times are measurements: they differ between runs, nothing else does)."""
    rows = []
    c0 = time.process_time()
    for sd in spec["seeds"]:
        ref = play(spec["scenario"], spec["controller"], sd, spec["reference"], spec["max_steps"])
        runs = {}
        for tol in spec["tolerances"]:
            r = play(spec["scenario"], spec["controller"], sd, tol, spec["max_steps"])
            runs[tol_key(tol)] = {**_summary(r), "path_diff_max_radii": path_difference(r, ref)}
        rows.append({"seed": int(sd), "reference": _summary(ref), "runs": runs})
    return {"seeds": rows, "cpu_s": time.process_time() - c0}


def _register_kind() -> None:
    from mrinav.sweep.registry import register_task_kind

    register_task_kind(KIND, run_convergence_task, validate_convergence_task, uses_seed=False, version=KIND_VERSION,
                       description="v1 convergence: task x controller x seeds at several tolerances and a reference")


_register_kind()


# ---------------------------------------------------------------------------------------
# Figures of a cell
# ---------------------------------------------------------------------------------------


def _median(xs):
    xs = [x for x in xs if x is not None]
    return float(statistics.median(xs)) if xs else None


def compare(runs: list[dict], refs: list[dict]) -> dict:
    """The per-(task, controller, tolerance) figures of ``runs`` against ``refs`` (paired
    per-seed summaries; a run carries ``path_diff_max_radii``, a reference compared with
    itself has none and gets 0)."""
    from mrinav.stats import wilson_interval

    agree = [r["outcome"] == q["outcome"] for r, q in zip(runs, refs)]
    arr = [abs(r["arrival_s"] - q["arrival_s"]) / q["arrival_s"] for r, q in zip(runs, refs)
           if r["arrival_s"] is not None and q["arrival_s"] is not None]
    path = [float(r.get("path_diff_max_radii", 0.0)) for r in runs]
    path_ok = [p for p, a in zip(path, agree) if a]
    k, n = int(sum(agree)), len(runs)
    lo, hi = wilson_interval(k, n)
    outcomes: dict = {}
    for r in runs:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    return {"seeds": n, "agreement": k / n if n else 0.0, "agreeing": k, "agreement_ci": [lo, hi],
            "disagreeing_seeds": [i for i, a in enumerate(agree) if not a],
            "disagreeing_seed_values": [r.get("seed") for r, a in zip(runs, agree) if not a],
            "success": float(np.mean([r["outcome"] == "target" for r in runs])), "outcomes": outcomes,
            "arrivals_compared": len(arr),
            "arrival_diff_median": float(statistics.median(arr)) if arr else None,
            "arrival_diff_max": float(max(arr)) if arr else None,
            "path_diff_max_radii": float(max(path)) if path else None,
            "path_diff_median_radii": float(statistics.median(path)) if path else None,
            "path_diff_max_radii_agreeing": float(max(path_ok)) if path_ok else None,
            "cpu_us_per_step": _median(r["cpu_us_per_step"] for r in runs),
            "controller_cpu_us_per_step": _median(r["controller_cpu_us_per_step"] for r in runs),
            "env_cpu_us_per_step": _median(r.get("env_cpu_us_per_step") for r in runs),
            "cpu_s_per_episode": _median(r["cpu_us_per_step"] * r["steps"] * 1e-6 for r in runs),
            "steps_median": _median(r["steps"] for r in runs),
            "accepted_steps_per_cycle": _median(r["accepted_steps_per_cycle"] for r in runs),
            "rejected_steps_per_cycle": _median(r["rejected_steps_per_cycle"] for r in runs)}


def choose_tolerance(report: dict, required=REQUIRED, agreement_min: float = AGREEMENT_MIN,
                     arrival_max: float = ARRIVAL_DIFF_MAX) -> dict:
    """The loosest studied tolerance at which every ``required`` controller on every task of
    ``report`` has ``agreement`` ≥ ``agreement_min`` and ``arrival_diff_median`` ≤
    ``arrival_max`` (None arrivals count as met: no seed arrived in both runs; a controller
    that refused a task, ``report["skipped"]``, is not required there). Returns
    ``{"tolerance": float or None, "rule", "failing": {tolerance key: [task controller: why]},
    "missing": [task controller pairs without a row]}``."""
    failing: dict = {}
    missing = []
    refused = {(f"mrinav/Navigate-{k['scenario']}-v1", k["controller"]) for k in report.get("skipped", [])}
    for task, rows in report["tasks"].items():
        for c in required:
            if c not in rows and (task, c) not in refused:
                missing.append(f"{task} {c}")
    for tol in sorted(report["tolerances"], reverse=True):
        key = tol_key(tol)
        why = []
        for task, rows in report["tasks"].items():
            for c in required:
                row = rows.get(c, {}).get(key)
                if row is None:
                    continue
                if row["agreement"] < agreement_min:
                    why.append(f"{task} {c}: agreement {row['agreement']:.4f} ({row['agreeing']}/{row['seeds']})")
                am = row["arrival_diff_median"]
                if am is not None and am > arrival_max:
                    why.append(f"{task} {c}: median arrival-time difference {am:.4f}")
        failing[key] = why
    ok = [t for t in report["tolerances"] if not failing[tol_key(t)]]
    return {"tolerance": max(ok) if ok and not missing else None,
            "rule": (f"loosest studied tolerance with agreement >= {agreement_min:g} and median arrival-time "
                     f"difference <= {arrival_max:g} for {', '.join(required)} on every task studied"),
            "failing": failing, "missing": missing}


# ---------------------------------------------------------------------------------------
# The study
# ---------------------------------------------------------------------------------------


def plan(scenarios, controllers, seeds: list[int], *, tolerances, reference: float, chunk: int = CHUNK,
         max_steps: int | None = None, seeds_by_controller: dict | None = None) -> tuple[list[dict], list[dict]]:
    """``(specs, skipped)``: the ``bench_convergence`` task specifications (one per task id ×
    controller × chunk of seeds) and the (task, controller) pairs that do not apply (the
    controller's constructor refused the task: ``NotApplicable``, or ``ValueError`` as the
    NMPC's for a multi-body task; the reason is recorded)."""
    from mrinav.bench.rollout import _controller, _key
    from mrinav.controllers.base import NotApplicable

    digest = code_digest()
    specs, skipped = [], []
    for scn in scenarios:
        for c in controllers:
            name = resolve_controller(c, scn)
            if name is None:
                skipped.append({"scenario": scn, "controller": c, "reason": f"no shipped PPO policy for {scn!r}"})
                continue
            try:
                _controller(name, _settings_key(name), scn, _key(_overrides(None)))
            except (NotApplicable, ValueError) as err:     # the NMPC refuses multi-body tasks by ValueError
                skipped.append({"scenario": scn, "controller": name, "reason": f"{type(err).__name__}: {err}"})
                continue
            mine = list(seeds[:int((seeds_by_controller or {}).get(c, len(seeds)))])
            for i in range(0, len(mine), chunk):
                specs.append({"scenario": scn, "controller": name, "seeds": mine[i:i + chunk],
                              "tolerances": [float(t) for t in tolerances], "reference": float(reference),
                              "max_steps": max_steps, "code_sha256": digest})
    return specs, skipped


def study(scenarios, controllers=CONTROLLERS, tolerances=TOLERANCES, seeds: int = 400, seed0: int | None = None,
          reference: float | None = None, seeds_by_controller: dict | None = None, progress=print, *,
          jobs: int | None = None, serial: bool = True, chunk: int = CHUNK, max_steps: int | None = None,
          sweep_dir=None, bar: bool = False, log=None) -> dict:
    """Run the study (see the module docstring); ``seeds_by_controller`` caps the seed count
    per controller (the first K seeds, still paired). ``seed0``: the first seed (default the
    first evaluation seed, 10 000). Serially by default; ``jobs``: the sweep engine's process
    pool. ``progress``: receives one line per (task, controller) when the run ends; ``bar``:
    the engine's progress bar."""
    import shutil
    import tempfile

    from mrinav.bench.rollout import EVAL_SEED_BASE
    from mrinav.sweep import run_tasks

    seed0 = EVAL_SEED_BASE if seed0 is None else int(seed0)
    tolerances = [float(t) for t in tolerances]
    ref_tol = min(tolerances) / 100.0 if reference is None else float(reference)
    seed_list = [seed0 + i for i in range(int(seeds))]
    specs, skipped = plan(scenarios, controllers, seed_list, tolerances=tolerances, reference=ref_tol, chunk=chunk,
                          max_steps=max_steps, seeds_by_controller=seeds_by_controller)
    tmp = None
    if sweep_dir is None:
        tmp = tempfile.mkdtemp(prefix="mrinav-convergence-")
        out_dir = Path(tmp)
    else:
        out_dir = Path(sweep_dir)
    runner = {"jobs": int(jobs)} if jobs else {"serial": True}
    t0, c0 = time.perf_counter(), time.process_time()
    load0 = _load()
    try:
        rows = run_tasks(KIND, specs, out_dir, progress=bool(bar), table=None, log=log, **runner) if specs else []
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    wall = time.perf_counter() - t0
    failed = [r for r in rows if r.get("status") != "ok"]
    if failed:
        e = failed[0].get("error") or {}
        sp = failed[0]["spec"]
        raise RuntimeError(f"{len(failed)} of {len(rows)} convergence tasks raised; the first ({sp['controller']} on "
                           f"{sp['scenario']}, seeds {sp['seeds'][0]}–{sp['seeds'][-1]}): "
                           f"{e.get('type')}: {e.get('message')}")
    per: dict = {}
    task_cpu: dict = {}
    for r in rows:
        sp = r["spec"]
        per.setdefault((sp["scenario"], sp["controller"]), []).extend(r["result"]["seeds"])
        task_cpu[(sp["scenario"], sp["controller"])] = (task_cpu.get((sp["scenario"], sp["controller"]), 0.0)
                                                         + float(r["result"].get("cpu_s") or 0.0))
    from mrinav.nav.dynamics_v1 import DEFAULT_TOLERANCE

    out = {"reference_tolerance": ref_tol, "tolerances": tolerances, "seed0": seed0, "seeds": len(seed_list),
           "seed_rule": (f"paired evaluation seeds {seed0} + i, i < {len(seed_list)}, the same for every controller "
                         f"and tolerance (training and tuning seeds < {EVAL_SEED_BASE}); single episodes from "
                         f"the seeded reset"),
           "seeds_by_controller": {c: int((seeds_by_controller or {}).get(c, len(seed_list))) for c in controllers},
           "default_tolerance": DEFAULT_TOLERANCE, "max_steps": max_steps, "tasks": {}, "skipped": skipped}
    for scn in scenarios:
        task = {}
        for c in controllers:
            name = resolve_controller(c, scn)
            recs = sorted(per.get((scn, name), []), key=lambda x: x["seed"])
            if not recs:
                continue
            refs = [{**x["reference"], "seed": x["seed"]} for x in recs]
            rows_c = {"reference": compare(refs, refs)}
            for tol in tolerances:
                runs = [{**x["runs"][tol_key(tol)], "seed": x["seed"]} for x in recs]
                rows_c[tol_key(tol)] = compare(runs, refs)
            task[name] = rows_c
            if progress:
                progress(f"{scn} {name}: {len(recs)} seeds; " + ", ".join(
                    f"tol {k}: agree {v['agreement']:.3f}, {v['cpu_us_per_step']:.0f} us/step"
                    for k, v in rows_c.items() if k != "reference"))
        out["tasks"][f"mrinav/Navigate-{scn}-v1"] = task
    out["choice"] = choose_tolerance(out)
    out["run"] = {"wall_s": wall, "parent_cpu_s": time.process_time() - c0, "load_start": load0, "load_end": _load(),
                  "tasks": len(specs), "chunk": chunk, "runner": "pool" if jobs else "serial", "jobs": jobs,
                  "reused": getattr(rows, "n_skipped", 0),
                  "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
                  "task_cpu_s": {f"{s} {c}": v for (s, c), v in task_cpu.items()}}
    return out


def _load() -> list[float] | None:
    import os

    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:     # pragma: no cover - not available
        return None


def plot(report: dict, path) -> None:
    """Run time against error, one panel per task: outcome disagreement with the reference
    (left axis, floor 1e-4) and largest path difference (in root lumen radii) against the
    CPU per step, one line per controller through the studied tolerances."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(report["tasks"].items())
    n = max(len(tasks), 1)
    cols = min(n, 4)
    rws = math.ceil(n / cols)
    fig, axes = plt.subplots(2 * rws, cols, figsize=(3.6 * cols, 5.4 * rws), squeeze=False)
    for j, (task, rows) in enumerate(tasks):
        a_dis, a_pth = axes[2 * (j // cols)][j % cols], axes[2 * (j // cols) + 1][j % cols]
        for ctrl, by_tol in rows.items():
            tols = [t for t in by_tol if t != "reference"]
            cpu = [by_tol[t]["cpu_us_per_step"] for t in tols]
            dis = [max(1.0 - by_tol[t]["agreement"], 1e-4) for t in tols]
            pth = [max(by_tol[t]["path_diff_max_radii"] or 0.0, 1e-12) for t in tols]
            label = ctrl.replace("rl:", "")
            a_dis.loglog(cpu, dis, "o-", label=label)
            a_pth.loglog(cpu, pth, "o-", label=label)
            for t, x, y in zip(tols, cpu, dis):
                a_dis.annotate(t, (x, y), fontsize=6)
            for t, x, y in zip(tols, cpu, pth):
                a_pth.annotate(t, (x, y), fontsize=6)
        a_dis.axhline(1.0 - AGREEMENT_MIN, color="grey", lw=0.8, ls="--")
        a_dis.set_title(task.split("/")[-1], fontsize=8)
        a_dis.set_ylabel("outcome disagreement", fontsize=7)
        a_pth.set_ylabel("max path difference [root radii]", fontsize=7)
        a_pth.set_xlabel("CPU per step [µs]", fontsize=7)
        a_dis.legend(fontsize=6)
    for j in range(len(tasks), rws * cols):
        axes[2 * (j // cols)][j % cols].axis("off")
        axes[2 * (j // cols) + 1][j % cols].axis("off")
    fig.suptitle(f"v1 convergence against tolerance {report['reference_tolerance']:g} "
                 f"({report.get('seeds', '?')} paired seeds; dashed: {1 - AGREEMENT_MIN:g})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


__all__ = ["CONTROLLERS", "TOLERANCES", "CHUNK", "REQUIRED", "AGREEMENT_MIN", "ARRIVAL_DIFF_MAX", "KIND",
           "KIND_VERSION", "play", "path_difference", "compare", "choose_tolerance", "plan", "study", "plot",
           "validate_convergence_task", "run_convergence_task", "resolve_controller", "code_digest", "tol_key"]
