"""Wall time of `mrinav bench controllers` through the sweep engine: serial, pool, local Dask.

Usage: python experiments/bench_engine_timing.py [--scenarios tree_lookahead] [--controllers push nmpc]
    [--episodes 50] [--repeat 1] [--out DIR] [--json FILE] [--no-dask] [--settings JSON]

Runs the same benchmark command (a fresh process each time, so start-up, imports and the
building of the controllers count) serially (the default runner), with ``--jobs 1``,
``--jobs 2`` (the engine's local process pool) and ``--workers 2`` (a local Dask cluster),
``--repeat`` times each, alternating. Prints and (with --json) writes, per run: the whole
command's wall time [s], the benchmark's own ``wall_s`` (the episodes, from the first task
submitted to the last result), the number of tasks and the 1-minute load average before
and after; then the speed-ups against the serial run and of 2 over 1 pool processes (from
the fastest run of each), and whether every run gave the same results as the serial one
(the report's cells and episodes without the decision times).

The NMPC replaces a solve that takes longer than its ``time_budget`` (default: TR, 30 ms on
the hard rung) by its fallback command, so under CPU contention its episodes depend on the
load, on any runner; ``--settings '{"nmpc": {"time_budget": 10}}'`` makes them reproducible
(the decision times are still measured).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

TIMING = {"decision_ms_median", "decision_ms_p99", "decision_ms_max", "decision_ms"}


def numbers(report: dict) -> str:
    strip = [[{k: v for k, v in r.items() if k not in TIMING} for r in report[key]] for key in ("results", "episodes")]
    return json.dumps(strip, sort_keys=True)


def one_run(name: str, base: list[str], runner: list[str], out: Path) -> dict:
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "mrinav.cli", *base, "--json", str(out / "b.json"), *runner],
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{name}: exit {proc.returncode}\n{proc.stderr[-3000:]}")
    rep = json.loads((out / "b.json").read_text())
    return {"name": name, "runner": runner, "command_wall_s": wall, "bench_wall_s": rep["wall_s"],
            "tasks": rep["sweep"]["tasks"], "chunk": rep["sweep"]["chunk"], "episodes": len(rep["episodes"]),
            "load_before": list(load0), "load_after": list(os.getloadavg()),
            "success": {f"{r['scenario']}/{r['controller']}": f"{r['successes']}/{r['episodes']}"
                        for r in rep["results"]},
            "decision_ms_median": {r["controller"]: r["decision_ms_median"] for r in rep["results"]},
            "solver_failures": {r["controller"]: r["solver_failures"] for r in rep["results"]},
            "_numbers": numbers(rep)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["tree_lookahead"])
    ap.add_argument("--controllers", nargs="+", default=["push", "nmpc"])
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--out", default="out/bench-engine-timing")
    ap.add_argument("--json", default=None)
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--settings", default=None, help="passed to `mrinav bench controllers --settings`")
    args = ap.parse_args()
    base = ["bench", "controllers", "--scenarios", *args.scenarios, "--controllers", *args.controllers,
            "--episodes", str(args.episodes), "--no-plots", "--no-progress"]
    if args.settings:
        base += ["--settings", args.settings]
    variants = [("serial", []), ("pool1", ["--jobs", "1"]), ("pool2", ["--jobs", "2"])]
    if not args.no_dask:
        variants.append(("dask2", ["--workers", "2"]))
    runs = []
    for k in range(args.repeat):
        for name, runner in variants:
            r = one_run(name, base, runner, Path(args.out) / f"{name}-{k}")
            runs.append(r)
            print(f"{name:7s} command {r['command_wall_s']:7.2f} s  episodes {r['bench_wall_s']:7.2f} s  "
                  f"{r['tasks']} tasks of <= {r['chunk']} seeds  load {r['load_before'][0]:.2f} -> "
                  f"{r['load_after'][0]:.2f}", flush=True)
    ref = next(r["_numbers"] for r in runs if r["name"] == "serial")
    best = {name: min(r["command_wall_s"] for r in runs if r["name"] == name) for name, _ in variants}
    best_bench = {name: min(r["bench_wall_s"] for r in runs if r["name"] == name) for name, _ in variants}
    equal = {f"{r['name']}-{i}": r["_numbers"] == ref for i, r in enumerate(runs)}
    summary = {
        "command": " ".join(["mrinav", *base]), "cpus": os.cpu_count(), "episodes_per_cell": args.episodes,
        "runs": [{k: v for k, v in r.items() if k != "_numbers"} for r in runs],
        "fastest_command_wall_s": best, "fastest_bench_wall_s": best_bench,
        "speedup_vs_serial_command": {n: best["serial"] / w for n, w in best.items()},
        "speedup_vs_serial_episodes": {n: best_bench["serial"] / w for n, w in best_bench.items()},
        "speedup_pool2_over_pool1_command": best["pool1"] / best["pool2"],
        "equal_to_serial": equal,
    }
    print(f"fastest command [s]: {best}; speed-up over serial (command): "
          + ", ".join(f"{n} {v:.2f}x" for n, v in summary["speedup_vs_serial_command"].items())
          + f"; pool2/pool1 {summary['speedup_pool2_over_pool1_command']:.2f}x; "
          f"results equal to serial: {all(equal.values())}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main()
