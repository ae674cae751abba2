"""``mrinav bench env``: environment throughput and the reduced body against the DEM simulator.

Throughput, all measured in one run with the same loop (``step`` with precomputed actions,
``reset`` when an episode ends; median of ``--repeats`` timed repeats after a warm-up):

- ``single``: ``gym.make("mrinav/Navigate-v0")`` (with its TimeLimit/OrderEnforcing/
  PassiveEnvChecker wrappers and the Kalman filter) — environment steps per second;
- ``vector``: ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` at each
  ``--sizes`` — environment steps per second (``num_envs × steps / time``), with the serial
  driver and, if ``--parallel``, the parallel one;
- ``cartpole``: gymnasium's ``CartPole-v1`` measured the same way (and its vector env).

Reduced body against the simulator: ``reduced_body`` (one composite sphere,
:func:`mrinav.bench.reduced.compare_reduced_body`) and ``reduced_agglomerate`` (a list, one
entry per multi-sphere shape, :func:`mrinav.bench.reduced.compare_reduced_agglomerate`).

``--kernel``: the v1 motion kernel alone, per preset (:mod:`mrinav.bench.kernel_v1`: steps
per environment-cycle, why they were short, CPU time per environment-cycle).

``--convergence``: the v1 body motion's outcome convergence against its tolerance instead
(:mod:`mrinav.bench.convergence`: every v1 task id × controller × paired seed at several
tolerances against a 100× tighter reference, on the sweep engine's process pool; JSON and a
figure next to it).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from pathlib import Path

import gymnasium as gym
import numba
import numpy as np

from mrinav._registration import NO_V1, TASK_STEPS, task_ids
from mrinav.config import ConfigError
from mrinav.fluids import FLUID_OPTION_HELP, fluid_option, fluid_summary
from mrinav.io import atomic_write_json, check_out_path
from mrinav.nav.sources import SOURCE_OPTION_HELP, navigation_source_option, source_record
from mrinav.sweep.engine import default_jobs


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", required=True, help="output JSON file")
    p.add_argument("--scenario", default="phantom", help="Navigate-v0 scenario")
    p.add_argument("--fluid", default=None, help=FLUID_OPTION_HELP + " (default: each scenario's)")
    p.add_argument("--source", default=None, help=SOURCE_OPTION_HELP + " (default: each scenario's scanner)")
    p.add_argument("--sizes", default="64,256,1024,4096", help="vector env sizes")
    p.add_argument("--repeats", type=int, default=5, help="timed repeats (median reported)")
    p.add_argument("--seconds", type=float, default=0.5, help="target duration of one timed repeat [s]")
    p.add_argument("--parallel", action="store_true", help="also time the parallel vector driver")
    p.add_argument("--no-compare", action="store_true", help="skip the reduced-body vs simulator comparison")
    p.add_argument("--ids", default=None,
                   help="comma-separated env ids to time instead of Navigate-v0 with --scenario (e.g. "
                        "mrinav/Navigate-v1,mrinav/Navigate-tree_lookahead-v1); each timed single and vector")
    p.add_argument("--kernel", action="store_true",
                   help="the v1 motion kernel alone per preset instead of the throughput (mrinav.bench.kernel_v1: "
                        "steps per cycle, why they were short, CPU per environment-cycle)")
    p.add_argument("--kernel-envs", type=int, default=64, help="--kernel: environments per preset")
    p.add_argument("--kernel-cycles", type=int, default=40, help="--kernel: cycles per run")
    p.add_argument("--convergence", action="store_true",
                   help="the v1 convergence study instead of the throughput (mrinav.bench.convergence)")
    p.add_argument("--tasks", default=None,
                   help="--convergence: scenarios (or their v1 ids) studied, comma-separated (default: every v1 "
                        "task id, mrinav._registration.task_ids(1))")
    p.add_argument("--controllers", default="zero,push,nmpc,ppo",
                   help="--convergence: controllers (ppo: the shipped PPO policy of the task, where one exists)")
    p.add_argument("--tolerances", default="1e-2,1e-3,1e-4", help="--convergence: studied tolerances")
    p.add_argument("--reference", type=float, default=None,
                   help="--convergence: reference tolerance (default: 100x tighter than the tightest studied)")
    p.add_argument("--seeds", type=int, default=400, help="--convergence: paired seeds per task and controller")
    p.add_argument("--seed", type=int, default=0,
                   help="--convergence: S, the seeds are 10000 + S + i (the evaluation seeds; training < 10000)")
    p.add_argument("--nmpc-seeds", type=int, default=None,
                   help="--convergence: seeds for nmpc (the first K of --seeds; default --seeds)")
    p.add_argument("--seeds-for", nargs="+", default=None, metavar="NAME=K",
                   help="--convergence: controllers that run only the first K of the seeds (still paired on those), "
                        "e.g. ppo=100")
    p.add_argument("--max-steps", type=int, default=None,
                   help="--convergence: time limit in cycles (default: each task's own)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--jobs", "-j", type=int, default=None, metavar="N",
                   help="--convergence: the sweep engine's process pool of N processes (default: one per usable CPU)")
    g.add_argument("--serial", action="store_true", help="--convergence: run in this process (no pool)")
    p.add_argument("--chunk", type=int, default=None, metavar="K",
                   help="--convergence: seeds per task of the sweep engine (default 25)")
    p.add_argument("--sweep-dir", default=None, metavar="DIR",
                   help="--convergence: keep the task folders in DIR (a rerun reuses finished tasks); default: a "
                        "temporary folder")
    p.add_argument("--no-progress", action="store_true", help="--convergence: no progress bar")
    p.add_argument("--figure", default=None, help="--convergence: figure path (default: next to --json, .png)")


def _timed_repeats(loop, seconds: float, repeats: int, warmup: int, n0: int, n_max: int) -> tuple[int, list]:
    """Calibrate and time ``loop(n)`` (the seconds ``n`` iterations take): one warm-up call
    of ``warmup`` iterations, then ``n`` doubled from ``n0`` (up to ``n_max``) until a call
    lasts at least a fifth of ``seconds`` and scaled to last about ``seconds`` (at least
    ``n0``); returns ``(n, [iterations per second of each of the repeats])``."""
    loop(warmup)
    n = n0
    while loop(n) < 0.2 * seconds and n < n_max:
        n *= 2
    n = max(n0, int(n * seconds / max(loop(n), 1e-9)))
    return n, [n / loop(n) for _ in range(repeats)]


def _time_single(env, actions, seconds: float, repeats: int) -> dict:
    env.reset(seed=0)
    n_act = len(actions)

    def loop(n):
        t0 = time.perf_counter()
        for i in range(n):
            _, _, term, trunc, _ = env.step(actions[i % n_act])
            if term or trunc:
                env.reset()
        return time.perf_counter() - t0

    n, rates = _timed_repeats(loop, seconds, repeats, warmup=200, n0=1000, n_max=10_000_000)
    return {"steps_per_s": statistics.median(rates), "repeats": rates, "steps_per_repeat": n}


def _time_vector(venv, actions, seconds: float, repeats: int) -> dict:
    venv.reset(seed=0)
    n_env = venv.num_envs

    def loop(n):
        t0 = time.perf_counter()
        for i in range(n):
            venv.step(actions[i % len(actions)])
        return time.perf_counter() - t0

    n, steps = _timed_repeats(loop, seconds, repeats, warmup=3, n0=5, n_max=1_000_000)
    rates = [n_env * r for r in steps]
    return {"num_envs": n_env, "steps_per_s": statistics.median(rates), "repeats": rates, "steps_per_repeat": n}


def throughput_ids(ids, sizes=(1024,), repeats: int = 5, seconds: float = 0.5, progress=print, fluid=None,
                   source=None) -> dict:
    """Steps per second of each env id (single, and vector at ``sizes``) and of CartPole-v1,
    in one run (medians of ``repeats``); ``fluid``: a fluid spec of :func:`mrinav.fluids.fluid`
    given to every id (None: each id's own); ``source``: a static gradient spec of
    :func:`mrinav.nav.sources.source` in place of every id's scanner (None: each id's own)."""
    rng = np.random.default_rng(0)
    out: dict = {"ids": {}}
    kw = {k: v for k, v in (("fluid", fluid), ("source", source)) if v is not None}
    cp = gym.make("CartPole-v1")
    out["cartpole"] = _time_single(cp, rng.integers(0, 2, 1024), seconds, repeats)
    progress(f"CartPole-v1: {out['cartpole']['steps_per_s']:.3g} steps/s")
    out["cartpole_vector"] = []
    for n in sizes:
        cv = gym.make_vec("CartPole-v1", num_envs=n, vectorization_mode="vector_entry_point")
        r = _time_vector(cv, rng.integers(0, 2, (8, n)), seconds, repeats)
        out["cartpole_vector"].append(r)
        progress(f"vector CartPole-v1 x{n}: {r['steps_per_s']:.3g} env-steps/s")
    for env_id in ids:
        env = gym.make(env_id, **kw)
        d = env.action_space.shape[0]
        acts = rng.uniform(-1, 1, (1024, d)).astype(np.float32)
        row = {"single": _time_single(env, acts, seconds, repeats), "vector": []}
        progress(f"single {env_id}: {row['single']['steps_per_s']:.3g} steps/s")
        for n in sizes:
            venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw)
            r = _time_vector(venv, rng.uniform(-1, 1, (8, n, d)).astype(np.float32), seconds, repeats)
            row["vector"].append(r)
            progress(f"vector {env_id} x{n}: {r['steps_per_s']:.3g} env-steps/s")
        out["ids"][env_id] = row
    out["conditions"] = {"numba_threads": numba.get_num_threads(),
                         "note": "machine shared with other jobs; medians of repeats in one run"}
    return out


def throughput(scenario: str = "phantom", sizes=(64, 256, 1024, 4096), repeats: int = 5, seconds: float = 0.5,
               parallel: bool = False, progress=print, fluid=None, source=None) -> dict:
    """Steps per second of the single and vector environments and of CartPole-v1 (``fluid``:
    a fluid spec of :func:`mrinav.fluids.fluid`, None: the scenario's; ``source``: a static
    gradient spec of :func:`mrinav.nav.sources.source` in place of the scanner, None: the
    scenario's scanner)."""
    rng = np.random.default_rng(0)
    out: dict = {"scenario": scenario}
    kw = {k: v for k, v in (("fluid", fluid), ("source", source)) if v is not None}
    warnings.filterwarnings("ignore", "mrinav/Navigate-", DeprecationWarning)   # v0 on purpose
    env = gym.make("mrinav/Navigate-v0", scenario=scenario, **kw)
    d = env.action_space.shape[0]
    acts = rng.uniform(-1, 1, (1024, d)).astype(np.float32)
    out["single"] = _time_single(env, acts, seconds, repeats)
    progress(f"single Navigate-v0: {out['single']['steps_per_s']:.3g} steps/s")
    cp = gym.make("CartPole-v1")
    out["cartpole"] = _time_single(cp, rng.integers(0, 2, 1024), seconds, repeats)
    progress(f"CartPole-v1: {out['cartpole']['steps_per_s']:.3g} steps/s")
    out["vector"], out["vector_parallel"], out["cartpole_vector"] = [], [], []
    for n in sizes:
        for par in ((False, True) if parallel else (False,)):
            venv = gym.make_vec("mrinav/Navigate-v0", num_envs=n, vectorization_mode="vector_entry_point",
                                scenario=scenario, parallel=par, **kw)
            va = rng.uniform(-1, 1, (8, n, d)).astype(np.float32)
            r = _time_vector(venv, va, seconds, repeats)
            (out["vector_parallel"] if par else out["vector"]).append(r)
            progress(f"vector Navigate-v0 ({'parallel' if par else 'serial'}) x{n}: {r['steps_per_s']:.3g} env-steps/s")
        cv = gym.make_vec("CartPole-v1", num_envs=n, vectorization_mode="vector_entry_point")
        r = _time_vector(cv, rng.integers(0, 2, (8, n)), seconds, repeats)
        out["cartpole_vector"].append(r)
        progress(f"vector CartPole-v1 x{n}: {r['steps_per_s']:.3g} env-steps/s")
    if not parallel:
        del out["vector_parallel"]
    out["conditions"] = {"numba_threads": numba.get_num_threads(),
                         "note": "machine shared with other jobs; medians of repeats in one run"}
    return out


def run(args) -> int:
    try:
        sizes = tuple(int(s) for s in args.sizes.split(",") if s.strip())
    except ValueError:
        raise ConfigError(f"--sizes = {args.sizes!r}: allowed comma-separated integers") from None
    if not sizes or min(sizes) < 1:
        raise ConfigError(f"--sizes = {args.sizes!r}: allowed positive integers")
    spec, carrier = fluid_option(getattr(args, "fluid", None))
    src, played = navigation_source_option(getattr(args, "source", None))
    if args.convergence:
        if spec is not None:
            raise ConfigError("--fluid: not available with --convergence (the study runs the registered v1 tasks "
                              "with their own fluids)")
        if src is not None:
            raise ConfigError("--source: not available with --convergence (the study runs the registered v1 tasks "
                              "with their own scanners)")
        return _run_convergence(args)
    if args.kernel:
        if spec is not None:
            raise ConfigError("--fluid: not available with --kernel (the profile runs each preset with its own fluid)")
        if src is not None:
            raise ConfigError("--source: not available with --kernel (the profile runs each preset with its own "
                              "scanner)")
        return _run_kernel(args)
    fl = None if carrier is None else {"spec": spec, **fluid_summary(carrier)}
    if args.ids:
        ids = [s.strip() for s in args.ids.split(",") if s.strip()]
        res = throughput_ids(ids, sizes, args.repeats, args.seconds, fluid=spec, source=src)
        res["fluid"] = fl      # None: each id's own fluid
        res["source"] = source_record(src, played)      # None: each id's own scanner
        atomic_write_json(args.json, res)
        print(f"wrote {args.json}")
        return 0
    from mrinav.envs.scenarios import make_scenario

    scn = make_scenario(args.scenario, fluid=spec, source=src)      # validates before anything runs
    res = throughput(args.scenario, sizes, args.repeats, args.seconds, args.parallel, fluid=spec, source=src)
    res["fluid"] = {"spec": spec, **fluid_summary(scn.fluid)}   # the reduced-body comparison keeps whole blood
    res["source"] = source_record(src, played)      # None: the scenario's scanner (res["scanner"])
    res["scanner"] = scn.scanner.model_dump()
    if not args.no_compare:
        from mrinav.bench.reduced import SHAPES, compare_reduced_agglomerate, compare_reduced_body
        res["reduced_body"] = compare_reduced_body(progress=print)
        res["reduced_agglomerate"] = [compare_reduced_agglomerate(s, progress=print) for s in SHAPES]
    atomic_write_json(args.json, res)
    print(f"wrote {args.json}")
    return 0


def _run_kernel(args) -> int:
    from mrinav.bench.kernel_v1 import PRESETS, profile

    if args.kernel_envs < 1 or args.kernel_cycles < 1:
        raise ConfigError(f"--kernel-envs = {args.kernel_envs}, --kernel-cycles = {args.kernel_cycles}: allowed >= 1")
    if args.repeats < 1:
        raise ConfigError(f"--repeats = {args.repeats}: allowed >= 1")
    if args.tasks is None:
        presets = PRESETS
    else:
        presets = tuple(t.strip() for t in args.tasks.split(",") if t.strip())
        bad = [t for t in presets if t not in PRESETS]
        if bad:
            raise ConfigError(f"--tasks = {args.tasks!r}: allowed with --kernel {', '.join(PRESETS)}")
    res = profile(presets, envs=args.kernel_envs, cycles=args.kernel_cycles, repeats=args.repeats)
    atomic_write_json(args.json, res)
    print(f"wrote {args.json}")
    return 0


def _run_convergence(args) -> int:
    from mrinav.bench.convergence import CHUNK, plot, study
    from mrinav.controllers import get_factory
    from mrinav.nav.dynamics_v1 import TOLERANCE_RANGE

    allowed = [t for t in TASK_STEPS if t not in NO_V1]
    if args.tasks is None:
        tasks = [t[len("mrinav/Navigate-"):-len("-v1")] for t in task_ids(1)]
    else:
        tasks = []
        for t in (x.strip() for x in args.tasks.split(",") if x.strip()):
            if t.startswith("mrinav/Navigate-") and t.endswith("-v1"):
                t = t[len("mrinav/Navigate-"):-len("-v1")]
            tasks.append(t)
    bad = [t for t in tasks if t not in allowed]
    if bad or not tasks:
        raise ConfigError(f"--tasks: {bad[0] if bad else args.tasks!r} has no v1 id; allowed {', '.join(allowed)}")
    try:
        tols = tuple(float(x) for x in args.tolerances.split(",") if x.strip())
    except ValueError:
        raise ConfigError(f"--tolerances = {args.tolerances!r}: allowed comma-separated numbers") from None
    lo, hi = TOLERANCE_RANGE
    if not tols:
        raise ConfigError(f"--tolerances = {args.tolerances!r}: allowed comma-separated numbers in [{lo:g}, {hi:g}]")
    ref = min(tols) / 100.0 if args.reference is None else args.reference
    if any(not lo <= t <= hi for t in (*tols, ref)):
        raise ConfigError(f"--tolerances / --reference: allowed range [{lo:g}, {hi:g}] (reference {ref:g})")
    if ref >= min(tols):
        raise ConfigError(f"--reference = {ref:g}: allowed below the tightest studied tolerance {min(tols):g}")
    if args.seeds < 1:
        raise ConfigError(f"--seeds = {args.seeds}: allowed ≥ 1")
    if args.seed < 0:
        raise ConfigError(f"--seed = {args.seed}: allowed ≥ 0 (seeds are 10000 + seed + i)")
    if args.nmpc_seeds is not None and args.nmpc_seeds < 1:
        raise ConfigError(f"--nmpc-seeds = {args.nmpc_seeds}: allowed ≥ 1")
    if args.max_steps is not None and not 1 <= args.max_steps <= 1_000_000:
        raise ConfigError(f"--max-steps = {args.max_steps}: allowed an integer in [1, 1000000]")
    for name in ("jobs", "chunk"):
        val = getattr(args, name)
        if val is not None and not 1 <= val <= 4096:
            raise ConfigError(f"--{name} = {val}: allowed an integer in [1, 4096]")
    ctrls = tuple(dict.fromkeys(c.strip() for c in args.controllers.split(",") if c.strip()))
    if not ctrls:
        raise ConfigError("--controllers: at least one controller")
    for c in ctrls:
        if c != "ppo":
            get_factory(c)          # an unknown name: one line naming the registered ones
    out = Path(args.json).expanduser()
    if out.is_dir():
        raise ConfigError(f"--json {args.json}: is a folder; give the output file, e.g. {args.json}/conv.json")
    check_out_path(out.parent, "--json")
    by = {"nmpc": min(args.nmpc_seeds, args.seeds)} if args.nmpc_seeds is not None else {}
    for item in (x.strip() for v in (args.seeds_for or []) for x in v.split(",") if x.strip()):
        name, sep, k = item.rpartition("=")
        if not sep or name not in ctrls or not k.isdigit() or int(k) < 1:
            raise ConfigError(f"--seeds-for {item!r}: allowed NAME=K with NAME one of --controllers "
                              f"({', '.join(ctrls)}) and K an integer ≥ 1")
        by[name] = min(int(k), args.seeds)
    jobs = None if args.serial else (args.jobs or default_jobs())

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    res = study(tasks, ctrls, tols, args.seeds, seed0=10_000 + args.seed, reference=ref, seeds_by_controller=by,
                jobs=jobs, chunk=args.chunk or CHUNK, max_steps=args.max_steps, sweep_dir=args.sweep_dir,
                bar=not args.no_progress, log=log)
    res["command"] = {k: getattr(args, k) for k in ("tasks", "controllers", "tolerances", "reference", "seeds",
                                                     "seed", "nmpc_seeds", "seeds_for", "max_steps", "jobs", "serial", "chunk",
                                                     "sweep_dir")}
    res["command"]["tasks"] = ",".join(tasks)
    atomic_write_json(str(out), res)
    fig = args.figure or str(out.with_suffix(".png"))
    plot(res, fig)
    ch = res["choice"]
    verdict = (f"{ch['tolerance']:g}" if ch["tolerance"] is not None else
               f"undecided (no row for {', '.join(ch['missing'])})" if ch["missing"] else
               "none of the studied tolerances")
    print(f"default-tolerance rule: {ch['rule']}: {verdict}")
    print(f"wrote {out} and {fig}")
    return 0
