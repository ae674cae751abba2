"""``mrinav bench controllers``: the controller benchmark's command line (:mod:`mrinav.bench.controllers`).

Hooked into ``mrinav bench`` by :func:`register_into` (called from :mod:`mrinav.commands.bench`
with the ``bench`` subparsers); :func:`add_arguments` builds the parser, :func:`run` runs
:func:`mrinav.bench.controllers.benchmark` and writes the JSON, the Markdown tables and the
plots (:mod:`mrinav.bench.controllers_report`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mrinav.bench.controllers import (BOLUS_TRAIN, DEFAULT_EPISODES, DEFAULT_SCENARIOS, EVAL_SEED_BASE,
                                      SLOW_EPISODES, BenchTaskError, benchmark, controller_catalog)
from mrinav.bench.controllers_report import (markdown_table, output_paths, plot_decision_times, plot_robustness,
                                             plot_success, robustness_table)
from mrinav.config import ConfigError
from mrinav.fluids import FLUID_OPTION_HELP, fluid_option, fluid_summary
from mrinav.io import atomic_write_json, atomic_write_text, check_out_path
from mrinav.nav.sources import SOURCE_OPTION_HELP, navigation_source_option, source_record

HELP = "controllers: success with Wilson 95%% CIs, gradient, tracking error, decision time per scenario rung"


def register_into(bench_subparsers) -> argparse.ArgumentParser:
    """Add ``controllers`` to the ``mrinav bench`` subparsers; returns its parser."""
    bp = bench_subparsers.add_parser(
        "controllers", help=HELP,
        description="Run every controller on every scenario rung over the same evaluation seeds "
                    "(10000 + S + i) and write JSON, a Markdown table and two plots. " + HELP,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    bp.set_defaults(func=run)
    add_arguments(bp)
    return bp


def _names(values) -> list[str]:
    out = []
    for v in values or []:
        out += [x.strip() for x in str(v).split(",") if x.strip()]
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``mrinav bench controllers``."""
    p.add_argument("--json", default=None,
                   help="output JSON file (a .md table and two .png plots go next to it); required unless --list")
    p.add_argument("--list", action="store_true",
                   help="list the controllers (shipped, registered and installed entry points of the group "
                        "mrinav.controllers): name, privileged flag, source, settings with defaults and ranges; "
                        "then exit")
    p.add_argument("--scenarios", nargs="+", default=list(DEFAULT_SCENARIOS),
                   help="scenario rungs (space- or comma-separated)")
    p.add_argument("--controllers", nargs="+", default=None,
                   help="controllers (space- or comma-separated; default: every registered one and every installed "
                        "entry point of the group mrinav.controllers); py:package.module:factory a factory by import "
                        "path (importable in every worker: installed or on PYTHONPATH); rl:PATH a policy "
                        "trained by `mrinav train` (a zip, a run directory or a shipped name; SB3 zips are pickles: "
                        "give only files you trust), rl:shipped every shipped policy")
    p.add_argument("--episodes", type=int, default=DEFAULT_EPISODES,
                   help="episodes (bolus trains on heat rungs) per rung and controller")
    p.add_argument("--episodes-for", nargs="+", default=None, metavar="NAME=K",
                   help="controllers that run only the first K of the rung's seeds (still paired on those); "
                        "default: " + ", ".join(f"{k}={v}" for k, v in SLOW_EPISODES.items())
                        + " (slow solvers and planners); 'none': every controller runs --episodes")
    p.add_argument("--seed", type=int, default=0, help=f"S: evaluation seeds are {EVAL_SEED_BASE} + S + i")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--jobs", "-j", type=int, default=None, metavar="N",
                   help="run the episodes on the sweep engine's local process pool of N processes "
                        "(default: one per core, os.cpu_count())")
    g.add_argument("--serial", action="store_true",
                   help="run the episodes serially, in this process (no pool)")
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
    p.add_argument("--version", choices=("v0", "v1"), default="v0",
                   help="physics version of the rungs: v0 (the tasks mrinav/Navigate-<scenario>-v0) or v1 (the tasks "
                        "mrinav/Navigate-<scenario>-v1: mrinav.nav.dynamics_v1; controllers built from the v1 scenario)")
    p.add_argument("--tolerance", type=float, default=None,
                   help="--version v1: the v1 integrator's tolerance (default: dynamics_v1.DEFAULT_TOLERANCE)")
    p.add_argument("--fluid", default=None, help=FLUID_OPTION_HELP + " (default: each scenario's)")
    p.add_argument("--source", default=None, help=SOURCE_OPTION_HELP + " (default: each scenario's scanner)")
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


def list_text(catalog: list[dict]) -> str:
    """``--list``: one block per controller (name, privileged flag, source; its settings)."""
    lines = []
    for c in catalog:
        src = c["source"]
        where = src.get("import_path") or src.get("entry_point") or src.get("factory") or "?"
        ver = f" {src['distribution']} {src['version']}" if src.get("distribution") else ""
        lines.append(f"{c['name']}{' (privileged: fed the true position)' if c['privileged'] else ''}"
                     f"  [{src['kind']}: {where}{ver}]")
        if c["settings"] is None:
            lines.append("    settings: not declared (the factory has no Settings record)")
        elif not c["settings"]:
            lines.append("    settings: none declared (its Settings record has no fields)")
        for f in c["settings"] or []:
            rng = f"  range {f['range']}" if f["range"] else ""
            doc = f"  {f['doc']}" if f["doc"] else ""
            lines.append(f"    {f['name']} = {f['default']!r}{rng}{doc}")
    lines.append("Also: rl:PATH (a trained policy), rl:shipped, py:package.module:factory (any factory by import path).")
    return "\n".join(lines)


def run(args) -> int:
    if getattr(args, "list", False):
        names = _names(args.controllers) if args.controllers else None
        print(list_text(controller_catalog(names)))
        return 0
    if not args.json:
        raise ConfigError("--json: required (the output file), or --list")
    out = Path(args.json).expanduser()
    if out.is_dir():
        raise ConfigError(f"--json {args.json}: is a folder; give the output file, e.g. {args.json}/bench.json")
    check_out_path(out.parent, "--json")          # its folder: not a file, writable (an existing JSON is replaced)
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
    episodes_for = None
    if args.episodes_for:
        items = _names(args.episodes_for)
        if items == ["none"]:
            episodes_for = {}
        else:
            episodes_for = {}
            for it in items:
                name, sep, k = it.rpartition("=")
                try:
                    episodes_for[name] = int(k)
                except ValueError:
                    name, sep = "", ""
                if not sep or not name or episodes_for.get(name, 0) < 1:
                    raise ConfigError(f"--episodes-for {it!r}: allowed NAME=K with K an integer ≥ 1, or none")
    jobs = args.jobs
    if not (jobs or args.workers or args.scheduler or args.serial):
        import os
        jobs = os.cpu_count() or 1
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
    overrides = None
    fluid_spec, carrier = fluid_option(args.fluid)
    src_spec, played = navigation_source_option(args.source)
    given = {k: v for k, v in (("fluid", fluid_spec), ("source", src_spec)) if v is not None}
    if given:
        from mrinav.bench.controllers import _scenario_name
        from mrinav.envs.scenarios import SCENARIOS, make_scenario

        overrides = {s: dict(given) for s in scenarios}
        for s in scenarios:
            if _scenario_name(s) in SCENARIOS:
                try:
                    make_scenario(_scenario_name(s), **given)    # the scenario accepts them (one line otherwise)
                except ConfigError as err:
                    raise ConfigError(f"{' and '.join('--' + k for k in given)} on scenario {s!r}: {err}") from None
    if args.tolerance is not None and args.version != "v1":
        raise ConfigError(f"--tolerance = {args.tolerance:g}: applies only with --version v1")
    if args.version == "v1":
        from mrinav._registration import NO_V1
        from mrinav.envs.scenarios import check_physics

        bad = [s for s in scenarios if s in NO_V1]
        if bad:
            raise ConfigError(f"--scenarios: {bad[0]!r} has no v1 task (--version v1)")
        check_physics("v1", args.tolerance)          # one line naming the range
        ov = {"physics": "v1"} if args.tolerance is None else {"physics": "v1", "tolerance": float(args.tolerance)}
        overrides = {s: {**(overrides or {}).get(s, {}), **ov} for s in scenarios}

    def log(msg: str) -> None:      # the engine's few lines: finished tasks reused, Dask address, worker deaths
        print(msg, file=sys.stderr, flush=True)

    try:
        report, times = benchmark(scenarios, controllers, args.episodes, args.seed, workers=args.workers,
                                  jobs=jobs, scheduler=args.scheduler, chunk=args.chunk, episodes_for=episodes_for,
                                  sweep_dir=args.sweep_dir, max_steps=args.max_steps,
                                  progress=not args.no_progress, controller_settings=settings,
                                  conditions=conditions, boluses=boluses, log=log, scenario_overrides=overrides)
    except BenchTaskError as err:
        tb = (err.rows[0].get("error") or {}).get("traceback")
        if tb:
            print(tb.rstrip(), file=sys.stderr)
        print(f"mrinav bench controllers: {err}", file=sys.stderr)
        return 1
    from mrinav._registration import NO_V0
    from mrinav.nav.dynamics_v1 import DEFAULT_TOLERANCE

    # the rungs without a v0 task (NO_V0) run their v1 task under either version
    report["protocol"]["physics"] = {"version": args.version, "task_ids": [
        f"mrinav/Navigate-{s}-{'v1' if s in NO_V0 else args.version}" for s in scenarios],
        "tolerance": (args.tolerance if args.tolerance is not None else DEFAULT_TOLERANCE) if args.version == "v1"
        else None}
    # the carrier fluid of every rung: --fluid, or each scenario's own (None)
    report["protocol"]["fluid"] = None if carrier is None else {"spec": fluid_spec, **fluid_summary(carrier)}
    # the actuator of every rung: --source (a static gradient played as a duty-1 scanner), or None
    report["protocol"]["source"] = source_record(src_spec, played)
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

