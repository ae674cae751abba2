"""``mrinav sweep SPEC.toml --out DIR``: run a grid of tasks locally or on a Dask cluster."""

from __future__ import annotations

from mrinav.commands import add_command


def register(sub) -> None:
    p = add_command(
        sub, "sweep", help="run a grid of tasks (simulate, steerability, navigate, bench_controllers, train) with resume",
        description="Expand SPEC.toml (kind, [base], [grid] cartesian axes, [[zip]] zipped axes; see "
                    "docs/sweeps.md) into tasks, validate them all, and run the unfinished ones: by default "
                    "on a local process pool (one process per core, one thread each), with --workers N on "
                    "a local Dask cluster, with --scheduler on a running Dask cluster. Each task's result "
                    "is DIR/tasks/<hash>/result.json; a rerun skips finished tasks. All rows are gathered "
                    "into DIR/results.json, results.csv and results.parquet (with pyarrow).")
    p.add_argument("spec", metavar="SPEC.toml", nargs="?", help="sweep file")
    p.add_argument("--out", help="output directory")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--jobs", "-j", type=int, default=None,
                   help="processes of the local pool (default: the usable CPUs)")
    g.add_argument("--serial", action="store_true", help="run in this process, one task after another")
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="start a local Dask cluster of N single-threaded worker processes")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on the Dask cluster at ADDRESS (tcp://HOST:PORT); DIR must be shared")
    p.add_argument("--retry-errors", action="store_true", help="run again the tasks recorded as errors")
    p.add_argument("--overwrite", action="store_true",
                   help="--out holds another sweep or run: remove its files first (the same sweep is resumed "
                        "without this)")
    p.add_argument("--dry-run", action="store_true", help="validate and list the tasks; run nothing")
    p.add_argument("--list-kinds", action="store_true", help="list the registered task kinds and exit")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    import sys
    from pathlib import Path

    from mrinav.config import ConfigError
    from mrinav.sweep.engine import RESULT, TASKS, prepare_tasks, run_sweep
    from mrinav.sweep.registry import get_kind, kind_names
    from mrinav.sweep.spec import load_sweep

    if args.list_kinds:
        names = kind_names()
        width = max(len(n) for n in names) + 2
        for name in names:
            print(f"{name:<{width}}{get_kind(name).description}")
        return 0
    if args.spec is None:
        raise ConfigError("SPEC.toml: required (or --list-kinds)")
    if args.out is None and not args.dry_run:
        raise ConfigError("--out: required")
    if args.dry_run:
        sw = load_sweep(args.spec)
        tasks = prepare_tasks(sw.spec.kind, sw.specs, sw.params, sw.base_dir)
        done = 0
        for t in tasks:
            finished = args.out is not None and (Path(args.out) / TASKS / t.task_id / RESULT).exists()
            done += finished
            vals = ", ".join(f"{k}={v!r}" for k, v in t.params.items())
            print(f"{t.task_id}  {'done' if finished else 'todo'}  seed={t.seed}  {vals}")
        print(f"{sw.spec.name}: {len(tasks)} {sw.spec.kind} tasks over axes {', '.join(sw.axes) or '(none)'}"
              + (f"; {done} finished in {args.out}" if args.out else ""))
        return 0
    kw = {}
    if args.serial:
        kw["serial"] = True
    elif args.workers is not None:
        kw["workers"] = args.workers
    elif args.scheduler is not None:
        kw["scheduler"] = args.scheduler
    elif args.jobs is not None:
        kw["jobs"] = args.jobs
    try:
        res = run_sweep(args.spec, args.out, retry_errors=args.retry_errors, overwrite=args.overwrite,
                        progress=False if args.no_progress else None, **kw)
    except KeyboardInterrupt:
        print(f"mrinav sweep: interrupted; finished tasks are kept in {args.out}/tasks: run the same "
              "command again to continue", file=sys.stderr)
        return 130
    n = len(res)
    print(f"{n} tasks: {res.n_run} run now, {res.n_skipped} finished before, {res.n_errors} errors "
          f"({res.wall_s:.1f} s); wrote {', '.join(res.files)} to {args.out}")
    errs = [r for r in res if r.get("status") != "ok"]
    for r in errs[:5]:
        e = r.get("error") or {}
        print(f"  error in task {r['task_id']}: {e.get('type')}: {e.get('message')} "
              f"(see {args.out}/{TASKS}/{r['task_id']}/{RESULT})", file=sys.stderr)
    if len(errs) > 5:
        print(f"  ... and {len(errs) - 5} more errors (column 'error' of the table)", file=sys.stderr)
    return 1 if errs else 0
