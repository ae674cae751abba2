"""``mrinav bench controllers``: every controller on every scenario rung over paired seeds.

The episode itself (the rollout loop, its seeds, metrics, bolus trains and mismatch
conditions) is :mod:`mrinav.bench.rollout`; the statistics are :mod:`mrinav.stats`; the
tables and figures :mod:`mrinav.bench.controllers_report`; the command line
:mod:`mrinav.commands.bench_controllers`. This module is the benchmark: the sweep task kind
of its episodes, the grid, the per-cell aggregates and the report.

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

**Cells** (:func:`aggregate`, per rung × condition × controller): the episode metrics of
:mod:`mrinav.bench.rollout` pooled; ``success_ci`` is the Wilson score 95 % interval of the
success rate (:func:`mrinav.stats.wilson_interval`), ``time_to_target_s_ci`` a seeded
percentile-bootstrap 95 % interval of the median time to target (:func:`mrinav.stats.bootstrap_ci`;
None below two distinct values); on rungs with bolus trains the cell's
success counts boluses (the Wilson interval treats them as independent, which boluses of one
train are not: the coil's heat and the controller's state carry over), and
``success_ci_trains`` is the 95 % interval clustered by train — a seeded percentile cluster
bootstrap over whole trains of the pooled rate (:func:`mrinav.stats.cluster_bootstrap_ci`; None
for single episodes or fewer than two trains).

**Paired tests** (``report["paired"]``, :func:`paired_tests`): per rung × condition, *every
pair* of controllers that ran there, on the same seeds (boluses), with the 2 × 2 table and the
exact sign (McNemar) test (:func:`mrinav.stats.paired_outcomes`), Holm's adjustment over the
cell's pairs (``p_holm``), and on bolus-train rungs the same test clustered by train
(``trains``: trains where one controller won more boluses than the other;
:func:`mrinav.stats.cluster_sign_test`). ``best_non_privileged`` names the cell's best
non-privileged controller (highest success rate among those that ran every seed of the
cell; the first in table order on ties) and each
row says whether it involves it (``vs_best``), so the comparison against the best is a filter.

**Controllers' seeds.** The controller is reset with a seed of its own
(:func:`mrinav.bench.rollout.controller_seed`), not the environment's episode seed.

**RL over training seeds** (``report["rl_aggregates"]``, :func:`rl_aggregates`): ``rl:``
rows are grouped by recipe (algorithm, task and training command apart from ``--seed`` and
``--out``); a recipe with two or more training seeds gets the aggregate metrics of Agarwal
et al. (NeurIPS 2021; IQM, mean, median, optimality gap with stratified bootstrap 95 %
intervals, performance profile: :func:`mrinav.stats.rl_aggregate_metrics`) over its seeds'
success rates, next to each row's Wilson interval over evaluation seeds; a recipe with one
training seed says so (``metrics`` None) — one seed has no spread across training runs.

**Mismatch conditions** (``--conditions``, :data:`mrinav.envs.mismatch.CONDITIONS`). The
world differs from the one the controllers were built or trained for: body radius or
magnetic volume ±20 %, every mean flow ±20 %, tracking noise ×2, one more cycle of latency.
Controllers are built from the nominal scenario, the episodes run on the perturbed world,
on the same seeds as the nominal cell (paired). ``nominal`` is always run; the robustness
rows (:func:`robustness`) give every controller's success per condition with the paired
change against nominal and the exact sign-test p-value of that change
(:func:`mrinav.stats.sign_test`).

**Controllers from outside mrinav** (:mod:`mrinav.controllers.outside`): a controller name
``py:package.module:factory`` or an installed entry point of the group ``mrinav.controllers``
is resolved by name in every process that builds it — the benchmark's own, each pool
process and each Dask worker — so a user's controller runs on every runner as long as its
package is importable there. ``controllers[name]["source"]`` records where each came from
(:func:`controller_provenance`), ``provenance`` the versions of this run.

**Controllers that do not apply.** A controller whose factory raises
:class:`mrinav.controllers.base.NotApplicable` for a rung (an ``rl:`` policy trained for
another task) is skipped on that rung (``report["skipped"]``).
"""

from __future__ import annotations

import hashlib
import json
import math
import statistics
import time
from typing import Any, Iterable

import annotated_types as at
import numpy as np
from pydantic import Field

from mrinav.config import ConfigError, Record, load
from mrinav.io import work_folder
from mrinav.stats import (Z95, bootstrap_ci, cluster_bootstrap_ci, cluster_sign_test, holm, paired_outcomes,
                          rl_aggregate_metrics, sign_test, wilson_interval)
from mrinav.sweep import run_tasks
from mrinav.sweep.provenance import environment
from mrinav.sweep.registry import register_task_kind

from .controllers_report import (markdown_table, output_paths, plot_decision_times, plot_robustness, plot_success,
                                 robustness_table, short_name)
from .rollout import (BOLUS_TRAIN, CONTROLLER_SEED_STREAM, EVAL_SEED_BASE, _controller, controller_seed, _env, _key, _play, _scenario, boluses_for,
                      evaluation_seeds, heat_carries_over, run_episode, run_train)

#: Default rungs: the whole navigation ladder, easy to hopeless (new rungs are added by name
#: in :data:`mrinav.envs.scenarios.SCENARIOS`; the swarm presets ``phantom_swarm`` and
#: ``swarm_injection`` are run by name).
DEFAULT_SCENARIOS = ("phantom", "bifurcation_heat", "tree_lookahead", "tree_estimation", "tree3d", "artery_clinical",
                     "arteriole_bead")
#: Default evaluation seeds per rung and controller (``--episodes``; bolus-train rungs: trains).
DEFAULT_EPISODES = 100
#: Controllers that run fewer seeds by default (``--episodes-for``; the first K of the rung's
#: seeds, so they stay paired): ``nmpc_ipopt`` solves the NMPC's OCP by ipopt for the solver
#: comparison, ~30 s of CPU per ``tree3d`` episode against 0.14 s for ``nmpc``
#: (docs/controllers.md, "The default benchmark"); ``oracle_plan`` searches by rollouts of the
#: plant, up to its ``budget`` per episode on a rung nobody wins.
SLOW_EPISODES = {"nmpc_ipopt": 10, "oracle_plan": 25}


# ---------------------------------------------------------------------------------------
# The sweep engine's task kind: a chunk of episodes of one cell
# ---------------------------------------------------------------------------------------

#: Name of the sweep task kind of the benchmark's episodes (``mrinav sweep``, :func:`benchmark`).
KIND = "bench_controllers"
#: Raise when a change of the episode runner changes results (part of every task's hash).
KIND_VERSION = 2


class EpisodeTask(Record):
    """Fields of a ``bench_controllers`` task: episodes of one controller on one rung
    under one condition, from the given seeds (one seed, or a chunk of seeds)."""

    scenario: str
    """Scenario rung (a preset name of ``mrinav.envs.scenarios.SCENARIOS``) or its task id
    ``mrinav/Navigate-<scenario>-v0``."""
    controller: str
    """Controller name (``mrinav.controllers.controller_names()``: shipped, registered or an
    installed entry point of the group ``mrinav.controllers``), ``rl:PATH`` or
    ``py:package.module:factory`` (resolved by import in the worker)."""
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
    from mrinav.rl.policy import resolve_path

    z = resolve_path(controller[3:])
    h = hashlib.sha256(z.read_bytes())
    rec = z.with_suffix(".json")
    if rec.exists():
        h.update(rec.read_bytes())
    return h.hexdigest()


def validate_episode_task(spec: dict) -> dict:
    """Resolve a ``bench_controllers`` task: names checked, the controller built once (bad
    settings fail here), ``boluses`` and ``seeds`` made explicit; a controller from outside
    mrinav adds ``controller_module_sha256`` and ``controller_version`` (so a rerun with
    ``--sweep-dir`` after the factory's module file or the package version changed runs the
    task anew), an ``rl:`` policy its ``policy_sha256``. One-line
    :class:`~mrinav.config.ConfigError` naming the field otherwise."""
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
    src = _outside_source(t.controller)
    if src is not None:      # a user's controller: an edited module or a new version is a new task
        out["controller_module_sha256"], out["controller_version"] = src["module_sha256"], src["version"]
    return out


def _outside_source(controller: str) -> dict | None:
    """:func:`mrinav.controllers.controller_source` of a controller from outside mrinav
    (``py:`` import path or entry point), None for the shipped, registered and ``rl:`` ones."""
    if controller.startswith("rl:"):
        return None
    from mrinav.controllers import controller_source

    src = controller_source(controller)
    return src if src["kind"] in ("import_path", "entry_point") else None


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
    register_task_kind(KIND, run_episode_task, validate_episode_task, uses_seed=False, version=KIND_VERSION,
                       description="controller-benchmark episodes: scenario x controller x seed(s) [x condition]")


_register_kind()


# ---------------------------------------------------------------------------------------
# The grid
# ---------------------------------------------------------------------------------------


def scenario_summary(name: str, overrides: dict | None = None) -> dict:
    """Rung record: the worst-case feasibility ratio (docs/physics.md §4), the bound for the
    rung's own start distribution and heat state (:meth:`Scenario.feasibility`'s ``bound``,
    ``success_bound``, ``chance``, ``label``) and an explanation in their terms."""
    scn = _scenario(name, _key(overrides))
    f = scn.feasibility()
    ratio = float(f["min_ratio"])
    worst = min(f["junctions"], key=lambda r: r["ratio"]) if f["junctions"] else None
    out = {"name": name, "overrides": dict(overrides or {}), "feasibility_ratio": ratio,
           "feasible": bool(f["feasible"]), "dim": scn.tree.dim, "max_episode_steps": scn.max_episode_steps,
           "effective_gradient_T_per_m": float(f["effective_gradient_T_per_m"])}
    if worst is None or "bound" not in f:
        out.update(explanation="no bifurcation on the route: nothing to steer", label="feasible",
                   success_bound=1.0, chance=None)
        return out
    b = f["bound"]
    worst_text = (f"worst case (any start in the lumen, the sustained gradient): lateral travel over the "
                  f"parent's transit v·D·L/v̄ = {worst['lateral_speed_m_s']:.3g} m/s × {scn.scanner.duty_cycle:g} × "
                  f"{worst['transit_time_s']:.3g} s = {worst['lateral_travel_m']:.3g} m against the lumen radius "
                  f"R = {worst['radius_m']:.3g} m (segment {worst['segment']}): ratio {ratio:.3g}")
    lad = scn.ladder
    hrange = getattr(lad, "heat_initial", None) if lad is not None else None
    heat = ("a cold coil" if hrange is None else
            f"a coil heat uniform in [{hrange[0]:g}, {hrange[1]:g}] × G_rms² at the seeded reset")
    start = (f"starts {scn.start_axial * 1e3:.3g} mm along the root, lateral offset uniform within "
             f"{b['start_half_width_m'] * 1e3:.3g} mm of the axis ({scn.start_spread:g} of the free radius)")
    rung = (f"this rung ({start}; {heat}): pushing at the full playable command from the true start — the "
            f"scanner's burst, which the heat budget allows above the sustained level — reaches the target side of "
            f"the first divider before the junction from {b['reachable']:.2f} of the starts (the zero command's "
            f"chance level: {b['chance']:.2f})")
    hot = f.get("bound_heat_limit")
    if hot is not None:
        rung += (f"; a later bolus of a train that starts at the heat limit (sustained gradient only) from "
                 f"{hot['reachable']:.2f} of the starts, so how the controller spends the heat budget decides where later boluses "
                 f"fall between")
    if b["later"]:
        rung += ("; later junctions from any entry position: "
                 + ", ".join(f"segment {j['junction']} {j['reachable']:.2f}" for j in b["later"])
                 + " (a controller that pre-positions in the parent chooses its entry, so these do not bound success)")
    label = f["label"]
    verdict = {"feasible": f"feasible: {b['reachable']:.2f} of the starts of this rung can be won",
               "feasible with the heat budget": (f"feasible with the heat budget: {b['reachable']:.2f} of the starts of a "
                                                 f"bolus at the reset's heat can be won, not every bolus that starts "
                                                 f"at the heat limit"),
               "partly feasible": (f"partly feasible: at most {b['reachable']:.2f} of the starts can be won, whatever "
                                   f"the controller does"),
               "infeasible": ("infeasible: the gradient moves the body by a negligible fraction of the lumen before "
                              "the junction; success stays at the zero command's chance level for every controller")}
    out.update(explanation=f"{verdict[label]}. For {rung}. The {worst_text}.", label=label,
               success_bound=float(b["reachable"]), chance=float(b["chance"]),
               success_bound_heat_limit=None if hot is None else float(hot["reachable"]), bound=b)
    return out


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
    per_train: dict = {}
    for e in episodes:
        kt, nt = per_train.get(e["seed"], (0, 0))
        per_train[e["seed"]] = (kt + int(bool(e["success"])), nt + 1)
    clustered = None
    if n > trains:          # bolus trains: whole trains resampled
        seeds_sorted = sorted(per_train)
        ci = cluster_bootstrap_ci([per_train[q][0] for q in seeds_sorted], [per_train[q][1] for q in seeds_sorted])
        clustered = None if ci is None else [ci[0], ci[1]]
    return {
        "scenario": e0["scenario"], "condition": e0.get("condition", "nominal"), "controller": e0["controller"],
        "privileged": e0["privileged"], "trains": trains, "boluses": n // max(trains, 1),
        "scenario_overrides": e0["scenario_overrides"], "controller_settings": e0["controller_settings"],
        "episodes": n, "successes": k, "success_rate": k / n if n else 0.0, "success_ci": [lo, hi],
        "success_ci_method": "wilson over boluses (as if independent)" if n > trains else "wilson over episodes",
        "success_ci_trains": clustered,
        "time_to_target_s": statistics.median(ttt) if ttt else None,
        "time_to_target_s_mean": statistics.fmean(ttt) if ttt else None,
        "time_to_target_s_ci": bootstrap_ci(ttt, np.median),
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


def episode_specs(scenarios, controllers, conditions, seeds, *, chunk: int | None, boluses: dict,
                  scenario_overrides: dict | None = None, controller_settings: dict | None = None,
                  max_steps: int | None = None, applicable: dict | None = None,
                  episodes_by_controller: dict | None = None) -> list[dict]:
    """The benchmark's ``bench_controllers`` task specifications: one per rung × condition ×
    controller × chunk of ``chunk`` consecutive seeds (in that order; ``chunk`` None: a
    quarter of each cell's seeds, :func:`default_chunk`). ``episodes_by_controller``
    ``{name: K}``: that controller runs the first K seeds only."""
    sovs, csets = scenario_overrides or {}, controller_settings or {}
    per = episodes_by_controller or {}
    out = []
    for s in scenarios:
        for k in conditions:
            for c in controllers:
                if applicable is not None and not applicable.get((s, c), True):
                    continue
                mine = list(seeds[:per[c]]) if c in per else list(seeds)
                ck = default_chunk(len(mine)) if chunk is None else chunk
                for i in range(0, len(mine), ck):
                    out.append({"scenario": s, "controller": c, "seeds": list(mine[i:i + ck]), "condition": k,
                                "boluses": boluses[s], "max_steps": max_steps,
                                "scenario_overrides": dict(sovs.get(s) or {}),
                                "controller_settings": dict(csets.get(c) or {}), "decision_times": True})
    return out


class BenchTaskError(RuntimeError):
    """Episodes of the benchmark raised (recorded by the sweep engine); ``rows``: the failed rows."""

    def __init__(self, message: str, rows: list[dict]):
        super().__init__(message)
        self.rows = rows


def default_controllers() -> list[str]:
    """The default benchmark's controllers: every registered controller and installed entry
    point (privileged references last) and every shipped ``rl:`` policy (each on its rung)."""
    from mrinav.controllers import controller_names

    return expand_controllers(_default_controllers(controller_names()) + [SHIPPED])


def resolve_episodes(episodes: int, controllers: list[str], episodes_for: dict | None) -> dict:
    """``{controller: seeds it runs}`` for the controllers that run fewer than ``episodes``
    (``episodes_for``: ``{name: K}``, default :data:`SLOW_EPISODES`; K ≥ 1)."""
    per = dict(SLOW_EPISODES if episodes_for is None else episodes_for)
    for name, k in per.items():
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ConfigError(f"--episodes-for {name}={k!r}: allowed an integer ≥ 1")
    return {c: min(int(per[c]), int(episodes)) for c in controllers if c in per and per[c] < episodes}


def benchmark(scenarios=DEFAULT_SCENARIOS, controllers=None, episodes: int = 50, seed: int = 0, *,
              workers: int | None = None, max_steps: int | None = None, progress: bool = True,
              controller_settings: dict | None = None, scenario_overrides: dict | None = None,
              conditions=("nominal",), boluses: int | str = "auto", jobs: int | None = None,
              scheduler: str | None = None, client=None, chunk: int | None = None, sweep_dir=None,
              log=None, episodes_for: dict | None = None) -> tuple[dict, dict]:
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
    controller, reason}], "paired": [paired_tests], "rl_aggregates": [rl_aggregates],
    "robustness": [...] (with conditions beyond nominal), "sweep":
    {runner, tasks, run, skipped, chunk, dir}, "wall_s"}``; ``decision_times``:
    ``{(scenario, controller): [ms, …]}`` (for plots, pooled over conditions).
    ``controller_settings`` / ``scenario_overrides``: ``{name: dict}``. ``conditions``: mismatch
    conditions (``nominal`` is always included, first). ``boluses``: per seed, ``"auto"`` or an int.

    Raises :class:`~mrinav.config.ConfigError` for bad input before any episode runs, and
    :class:`BenchTaskError` if episodes raised.
    """
    from mrinav.controllers.base import NotApplicable
    from mrinav.envs.mismatch import CONDITIONS

    scenarios = list(scenarios)
    controllers = list(controllers) if controllers is not None else default_controllers()
    controllers = expand_controllers(controllers)
    validate(scenarios, controllers, episodes, seed)
    conditions = ["nominal"] + [c for c in dict.fromkeys(conditions or ()) if c != "nominal"]
    for c in conditions:
        if c not in CONDITIONS:
            raise ConfigError(f"--conditions: {c!r}: allowed {', '.join(CONDITIONS)} or all")
    if boluses != "auto" and (int(boluses) < 1):
        raise ConfigError(f"--boluses = {boluses}: allowed 'auto' or ≥ 1")
    if chunk is not None and (isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1):
        raise ConfigError(f"--chunk = {chunk!r}: allowed an integer ≥ 1 (seeds per task)")
    fewer = resolve_episodes(episodes, controllers, episodes_for)
    cell_chunk = chunk
    chunk = default_chunk(episodes) if chunk is None else chunk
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
                                             "source": controller_provenance(c, desc.get("settings")),
                                             "design": {}})
            entry["design"][s] = desc["design"]
    nbol = {s: boluses_for(s, boluses, sovs.get(s)) for s in scenarios}
    specs = episode_specs(scenarios, controllers, conditions, seeds, chunk=cell_chunk, boluses=nbol,
                          scenario_overrides=sovs, controller_settings=csets, max_steps=max_steps,
                          applicable=applicable, episodes_by_controller=fewer)
    if log is not None:       # the plan, once the input is valid
        how = (f"a process pool of {jobs}" if jobs else f"Dask ({workers} local workers)" if workers
               else "a Dask cluster" if (scheduler or client) else "serially, in this process")
        log(f"mrinav bench controllers: {len(scenarios)} rungs ({', '.join(scenarios)}) x {len(controllers)} "
            f"controllers, {episodes} seeds per rung" + "".join(f"; {c}: the first {k}" for c, k in fewer.items())
            + f"; {len(specs)} tasks on {how}")
    runner = {"serial": True} if not (jobs or workers or scheduler or client) else {
        k: v for k, v in (("jobs", jobs), ("workers", workers), ("scheduler", scheduler), ("client", client))
        if v is not None}
    t0 = time.perf_counter()
    with work_folder(sweep_dir, "mrinav-bench-") as out_dir:    # a temporary folder unless --sweep-dir
        rows = run_tasks(KIND, specs, out_dir, progress=None if progress else False, table=None, log=log,
                         **runner) if specs else []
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
        "provenance": _provenance(),
        "protocol": {"seeds": seeds, "seed_rule": f"evaluation seeds {EVAL_SEED_BASE} + S + i, i < N (S = {seed}); "
                     f"tuning/training seeds < {EVAL_SEED_BASE}; paired: the same seeds for every controller "
                     f"and every condition", "episodes": episodes, "max_steps": max_steps, "workers": workers,
                     "jobs": jobs, "scheduler": scheduler, "chunk": chunk,
                     "episodes_by_controller": {c: fewer.get(c, episodes) for c in controllers},
                     "fewer_episodes": {c: f"{k} of the rung's {episodes} seeds (the first {k}: paired with the "
                                           f"others on those)" for c, k in fewer.items()},
                     "boluses": {s: nbol[s] for s in scenarios}, "conditions": conditions,
                     "condition_text": {k: _condition_text(k) for k in conditions},
                     "mrinav_version": _provenance()["mrinav"],
                     "controller_seed_rule": (f"Controller.reset gets controller_seed(seed, bolus) = "
                                              f"SeedSequence(seed, spawn_key=({CONTROLLER_SEED_STREAM:#x}, bolus))"
                                              f".generate_state(1)[0], a stream independent of the environment's "
                                              f"reset(seed=seed); never the episode seed"),
                     "controller_seed_changes_numbers": (
                         "no: no shipped controller draws random numbers (baselines, nmpc, nmpc_ipopt, oracle "
                         "deterministic; rl: policies act deterministically), so every registered task's numbers are "
                         "those of the former protocol (controllers reset with the episode seed)"),
                     "privileged": PRIVILEGED_TEXT,
                     "paired_tests": ("every pair of controllers per rung x condition on the same seeds (boluses): "
                                      "exact sign (McNemar) test on the discordant pairs, Holm-adjusted over the "
                                      "cell's pairs; on bolus-train rungs also clustered by train (trains won by "
                                      "more boluses); best_non_privileged names the reference"),
                     "success_ci": ("success_ci: Wilson 95 % over episodes (boluses); success_ci_trains: percentile "
                                    "cluster bootstrap 95 % over whole trains (bolus-train rungs)")},
        "skipped": skipped,
        "sweep": {"kind": KIND, "kind_version": KIND_VERSION,
                  "runner": "serial" if "serial" in runner else "pool" if "jobs" in runner else "dask",
                  "tasks": len(rows),
                  "run": getattr(rows, "n_run", 0), "skipped": getattr(rows, "n_skipped", 0), "chunk": chunk,
                  "dir": None if sweep_dir is None else str(sweep_dir)},
        "episodes": results, "wall_s": wall,
    }
    report["paired"] = paired_tests(report)
    report["rl_aggregates"] = rl_aggregates(report)
    if len(conditions) > 1:
        report["robustness"] = robustness(report)
    return report, times


def settings_sha256(settings: dict | None) -> str:
    """SHA-256 of a controller's validated settings as canonical JSON (sorted keys): two rows
    with the same hash ran the same settings, defaults included."""
    text = json.dumps(settings or {}, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def controller_provenance(controller: str, settings: dict | None) -> dict:
    """The report's ``controllers[name]["source"]``: where the controller comes from
    (:func:`mrinav.controllers.controller_source`: ``kind`` import_path / entry_point /
    mrinav / registered, the import path or entry point, distribution, version, module hash),
    the ``settings_sha256`` of its validated settings and, for ``rl:`` policies, the
    ``policy_sha256`` of the policy file and record."""
    from mrinav.controllers import controller_source

    out = dict(controller_source(controller))
    out["settings_sha256"] = settings_sha256(settings)
    digest = _policy_digest(controller)
    if digest is not None:
        out["kind"], out["policy"], out["policy_sha256"] = "rl_policy", controller[3:], digest
    return out


def _provenance() -> dict:
    return dict(environment())


def _settings_fields(settings_cls) -> list[dict]:
    """Fields of a settings record: name, type, default, allowed range and docstring."""
    rows = []
    for fname, f in settings_cls.model_fields.items():
        lo = hi = None
        lo_open = hi_open = False
        for m in f.metadata:
            if isinstance(m, at.Ge):
                lo = m.ge
            elif isinstance(m, at.Gt):
                lo, lo_open = m.gt, True
            elif isinstance(m, at.Le):
                hi = m.le
            elif isinstance(m, at.Lt):
                hi, hi_open = m.lt, True
        rng = None
        if lo is not None or hi is not None:
            rng = (("(" if lo_open else "[") + ("-inf" if lo is None else f"{lo:g}") + ", "
                   + ("inf" if hi is None else f"{hi:g}") + (")" if hi_open else "]"))
        ann = f.annotation
        rows.append({"name": fname, "type": getattr(ann, "__name__", None) or str(ann).replace("typing.", ""),
                     "default": f.get_default(call_default_factory=True), "range": rng,
                     "doc": (f.description or "").strip().split("\n")[0]})
    return rows


def controller_catalog(names: list[str] | None = None) -> list[dict]:
    """Every controller name (default: :func:`mrinav.controllers.controller_names`) with
    ``privileged``, ``source`` (:func:`mrinav.controllers.controller_source`, without building
    it) and ``settings`` (:func:`_settings_fields` of the factory's ``Settings`` record; None
    when the factory declares none)."""
    from mrinav.controllers import controller_names, controller_source, get_factory, is_privileged

    out = []
    for n in (controller_names() if names is None else names):
        f = get_factory(n)
        settings_cls = getattr(f, "Settings", None)
        fields = _settings_fields(settings_cls) if hasattr(settings_cls, "model_fields") else None
        out.append({"name": n, "privileged": bool(is_privileged(n)), "source": controller_source(n),
                    "settings": fields})
    return out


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


def paired_tests(report: dict) -> list[dict]:
    """Every pair of controllers per rung × condition on the same seeds (the module
    docstring's **Paired tests**): one row per pair ``(a, b)`` in table order with
    ``pairs``, ``both``, ``only_a``, ``only_b``, ``neither``, ``p_value`` (exact sign /
    McNemar test), ``p_holm`` (Holm over the cell's pairs), ``vs_best`` and, on bolus-train
    rungs, ``trains`` (:func:`mrinav.stats.cluster_sign_test`)."""
    eps: dict = {}
    for e in report["episodes"]:
        eps.setdefault((e["scenario"], e["condition"], e["controller"]), {})[(e["seed"], e.get("bolus", 0))] = \
            bool(e["success"])
    cells: dict = {}
    for r in report["results"]:
        cells.setdefault((r["scenario"], r["condition"]), []).append(r)
    rows: list[dict] = []
    for (s, k), rs in cells.items():
        full = max(r["episodes"] for r in rs)      # a controller on fewer seeds is not the reference
        free = [r for r in rs if not r["privileged"] and r["episodes"] == full]
        best = max(free, key=lambda r: r["success_rate"])["controller"] if free else None   # first on ties
        trains = any(r["episodes"] > r["trains"] for r in rs)
        cell_rows = []
        for i, ra in enumerate(rs):
            for rb in rs[i + 1:]:
                a, b = eps[(s, k, ra["controller"])], eps[(s, k, rb["controller"])]
                row = {"scenario": s, "condition": k, "a": ra["controller"], "b": rb["controller"],
                       "a_privileged": ra["privileged"], "b_privileged": rb["privileged"],
                       "best_non_privileged": best, "vs_best": best in (ra["controller"], rb["controller"]),
                       "unit": "bolus" if trains else "episode", **paired_outcomes(a, b)}
                if trains:
                    row["trains"] = cluster_sign_test(a, b)
                cell_rows.append(row)
        for row, ph in zip(cell_rows, holm([r["p_value"] for r in cell_rows])):
            row["p_holm"] = ph
        rows += cell_rows
    return rows


def _rl_recipe(design: dict) -> str:
    """An ``rl:`` policy's recipe: its training command without ``--seed N`` and ``--out X``."""
    words = str(design.get("command") or "").split()
    out, skip = [], False
    for w in words:
        if skip:
            skip = False
            continue
        if w in ("--seed", "--out"):
            skip = True
            continue
        if w.startswith(("--seed=", "--out=")):
            continue
        out.append(w)
    return " ".join(out)


def rl_aggregates(report: dict) -> list[dict]:
    """``rl:`` rows over training seeds (the module docstring's **RL over training seeds**):
    per rung × condition × recipe, ``policies``, ``training_seeds``, each seed's
    ``success_rate`` and, with two or more training seeds,
    ``metrics`` = :func:`mrinav.stats.rl_aggregate_metrics` of the seeds' success rates
    (runs = training seeds, one task = the rung); else ``metrics`` None and ``note``."""
    groups: dict = {}
    for r in report["results"]:
        c = r["controller"]
        if not c.startswith("rl:"):
            continue
        design = report["controllers"].get(c, {}).get("design", {}).get(r["scenario"], {}) or {}
        key = (r["scenario"], r["condition"], _rl_recipe(design))
        groups.setdefault(key, []).append((design.get("seed"), c, r["success_rate"]))
    rows = []
    for (s, k, recipe), members in groups.items():
        seeds = [m[0] for m in members]
        row = {"scenario": s, "condition": k, "recipe": recipe, "policies": [m[1] for m in members],
               "training_seeds": seeds, "success_rate": [m[2] for m in members]}
        if len(set(seeds)) >= 2:
            row["metrics"] = rl_aggregate_metrics([[m[2]] for m in members])
        else:
            row["metrics"] = None
            row["note"] = (f"one training seed ({seeds[0]}) of this recipe: no aggregate over training seeds "
                           f"(IQM, optimality gap and their intervals need two or more); the row's Wilson interval "
                           f"is over evaluation seeds only")
        rows.append(row)
    return rows


#: How the report describes the privileged reference rows (``protocol["privileged"]``).
PRIVILEGED_TEXT = (
    "privileged rows (oracle, push_oracle, oracle_plan; marked †) are fed the privileged observation: each body's "
    "true position in its true segment (true axial position s/L, true lateral offset, whether that segment is on the "
    "route) in place of the delayed, noisy, dropped-out image. For oracle and push_oracle that is the true position, "
    "not the whole state: they do not see the flow's pulsatile phase, or the perturbed world's body and flow under a "
    "mismatch condition (they are built from the nominal scenario like every controller); the oracle NMPC estimates "
    "the flow phase from the true positions. oracle_plan also reads, every cycle, a copy of the whole plant state "
    "(position, velocity, segment, time and so the cardiac phase, coil heat, target, the episode's body; the world's "
    "kernel records) and plans by rolling out the plant with the project's own step, with measurement draws of its "
    "own (not the episode's future noise, which does not move the plant). They are upper references, not "
    "controllers.")


def robustness(report: dict) -> list[dict]:
    """Per rung × controller × condition: success and the paired comparison with nominal on
    the same seeds (``gained``: failures at nominal that succeed here, ``lost``: the reverse;
    ``p_value``: the exact two-sided sign test of gained against lost, :func:`mrinav.stats.sign_test`)."""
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
                     "change": (r["successes"] - sum(base[q] for q in common)) if common else None,
                     "p_value": sign_test(gained, lost) if common else None})
    return rows


def _default_controllers(names: list[str]) -> list[str]:
    """Every registered controller, privileged references last."""
    from mrinav.controllers import is_privileged

    return [n for n in names if not is_privileged(n)] + [n for n in names if is_privileged(n)]




__all__ = ["KIND", "KIND_VERSION", "EVAL_SEED_BASE", "BOLUS_TRAIN", "DEFAULT_SCENARIOS", "Z95", "EpisodeTask",
           "BenchTaskError", "benchmark", "aggregate", "robustness", "paired_tests", "rl_aggregates", "PRIVILEGED_TEXT",
           "scenario_summary", "validate", "default_chunk", "controller_seed", "CONTROLLER_SEED_STREAM",
           "DEFAULT_EPISODES", "SLOW_EPISODES", "default_controllers", "resolve_episodes",
           "episode_specs", "expand_controllers", "validate_episode_task", "run_episode_task", "run_episode",
           "run_train", "evaluation_seeds", "boluses_for", "heat_carries_over", "wilson_interval", "markdown_table",
           "robustness_table", "short_name", "plot_success", "plot_decision_times", "plot_robustness",
           "output_paths", "controller_catalog", "controller_provenance", "settings_sha256"]
