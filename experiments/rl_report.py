"""Figures and tables of docs/rl.md from `mrinav train` runs and `mrinav bench controllers` JSON.

Usage:
    python experiments/rl_report.py --runs runs/ppo_tree_lookahead_s0 runs/sac_tree_lookahead_s0 ... \
        [--bench out/rl_bench.json] [--oracle-episodes 100] [--figures docs/figures] [--json out/rl_report.json]

- a table of the training runs (algo, task, steps, wall time, load, held-out success with
  its Wilson interval, and the wall time at which validation success first reached 0.8/0.9);
- per task, ``rl_<task>_wall.png``: validation success of every run against wall time and
  against environment steps, with the benchmark's success of ``push``, ``nmpc``, ``oracle``
  (privileged NMPC) and the privileged lookahead oracle (:class:`mrinav.envs.ladder.LookaheadOracle`,
  run here on the benchmark's seeds 10 000 + i; on rungs with coil heat carried over, trains
  of 16 boluses) as horizontal lines;
- with ``--json``, everything as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

import mrinav  # noqa: F401
from mrinav.bench.controllers_report import short_name
from mrinav.bench.rollout import BOLUS_TRAIN, EVAL_SEED_BASE, boluses_for
from mrinav.stats import wilson_interval


def lookahead_oracle(scenario: str, episodes: int, condition: str = "nominal") -> dict:
    """The privileged lookahead oracle on the benchmark's seeds (batched; trains where the rung
    carries heat); under a mismatch condition it is built from the nominal world and steps the
    perturbed one (its true-state input is the perturbed world's)."""
    from mrinav.envs.ladder import LookaheadOracle
    from mrinav.envs.mismatch import condition as get_condition
    from mrinav.envs.sb3 import NavigateSB3VecEnv

    nb = boluses_for(scenario)
    trains = max(1, math.ceil(episodes / nb))
    seeds = [EVAL_SEED_BASE + i for i in range(trains)]
    v = NavigateSB3VecEnv(trains, scenario, world=get_condition(condition))
    v.seed_each(seeds)
    v.reset()
    orc = LookaheadOracle(v.scenario, v.params)      # v.params: the nominal scenario's
    done = np.zeros(trains, dtype=int)
    wins = 0
    while done.min() < nb:
        _, _, d, infos = v.step(orc(v.core))
        for i in np.flatnonzero(d):
            if done[i] < nb:
                wins += bool(infos[i]["is_success"])
            done[i] += 1
    n = trains * nb
    lo, hi = wilson_interval(wins, n)
    return {"controller": "lookahead_oracle", "condition": condition, "successes": wins, "episodes": n, "success_rate": wins / n,
            "success_ci": [lo, hi], "seeds": [seeds[0], seeds[-1]], "boluses": nb}


def load_run(d: Path) -> dict:
    s = json.loads((d / "summary.json").read_text())
    s["records"] = json.loads((d / "evaluations.json").read_text())["records"]
    s["dir"] = str(d)
    return s


def run_label(s: dict) -> str:
    hp = s["hyperparameters"]
    extra = []
    if hp.get("train_length"):
        extra.append("trains as episodes" if hp.get("train_as_episode") else "per-bolus episodes")
    if hp.get("effort_penalty"):
        extra.append(f"effort {hp['effort_penalty']:g}")
    return (s["algo"].upper() + (" + DR" if s.get("domain_randomization") else "")
            + (f" ({', '.join(extra)})" if extra else "") + f", seed {s['seed']}")


def runs_table(runs: list[dict]) -> str:
    lines = ["| run | algo | task | env steps | wall min | steps/s | load (1-min, mean / max) | held-out success "
             "(best policy) [95 % CI] | held-out success (final policy) | validation ≥ 0.8 at min | ≥ 0.9 at min |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for k, s in enumerate(runs, 1):
        def ci(name):
            r = s["heldout"].get(name)
            if r is None:
                return "–"
            return f"{r['successes']}/{r['n']} = {r['success_rate']:.3f} [{r['success_ci'][0]:.3f}, {r['success_ci'][1]:.3f}]"

        at = s["first_validation_at_least"]
        f = (lambda v: "–" if v is None else f"{v / 60:.1f}")
        la = s["load_average"]
        lines.append(f"| {k} | {run_label(s)} | {s['scenario']} | {s['env_steps']:,} | {s['wall_s'] / 60:.1f} | "
                     f"{s['env_steps_per_s']:.0f} | {la['during_1min_mean']:.1f} / {la['during_1min_max']:.1f} | "
                     f"{ci('best_policy')} | {ci('policy')} | {f(at.get('0.80'))} | {f(at.get('0.90'))} |")
    return "\n".join(lines) + "\n"


def references(bench: list[dict], scenario: str) -> dict:
    out = {}
    for rep in bench:
        for r in rep["results"]:
            if r["scenario"] == scenario and r.get("condition", "nominal") == "nominal":
                out[short_name(r["controller"]) + (" †" if r["privileged"] else "")] = r
    return out


def plot_task(runs: list[dict], refs: dict, path: Path, title: str) -> None:
    from matplotlib.figure import Figure

    from mrinav.viz.plotting import atomic_savefig

    fig = Figure(figsize=(10.0, 4.0))
    axes = fig.subplots(1, 2)
    colours = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
               "tab:cyan"]
    for k, s in enumerate(runs):
        rec = s["records"]
        for ax, x in zip(axes, (np.array([r["wall_s"] for r in rec]) / 60, np.array([r["steps"] for r in rec]))):
            y = np.array([r["success_rate"] for r in rec])
            lo = np.array([r["success_ci"][0] for r in rec])
            hi = np.array([r["success_ci"][1] for r in rec])
            ax.fill_between(x, lo, hi, color=colours[k % len(colours)], alpha=0.15, lw=0)
            ax.plot(x, y, "-", color=colours[k % len(colours)], lw=1.2,
                    label=f"{Path(s['dir']).name}: {s['wall_s'] / 60:.1f} min at load "
                          f"{s['load_average']['during_1min_mean']:.1f}")
    styles = {"push": (":", "0.35"), "nmpc": ("--", "black"), "oracle †": ("-.", "tab:gray"),
              "lookahead_oracle †": ((0, (1, 1)), "tab:olive")}
    ref_handles = []
    for name, (ls, colour) in styles.items():
        r = refs.get(name)
        if r is None:
            continue
        n = r.get("episodes", r.get("n"))
        label = f"{name}: {r['success_rate']:.2f}" + (f" ({r['successes']}/{n})" if n else "")
        for k, ax in enumerate(axes):
            h = ax.axhline(r["success_rate"], color=colour, lw=1.0, ls=ls)
            if k == 0:
                ref_handles.append((h, label))
    axes[0].axvline(20.0, color="tab:red", lw=0.6, alpha=0.5)
    if ref_handles:
        axes[0].legend([h for h, _ in ref_handles], [t for _, t in ref_handles], fontsize=7, loc="lower right",
                       title="benchmark's nominal success, seeds 10000+", title_fontsize=7)
    axes[0].set_xlabel("wall time [min] (2-core machine shared with other jobs)")
    axes[1].set_xlabel("environment steps")
    for ax in axes:
        ax.set_ylim(-0.03, 1.03)
        ax.set_ylabel("validation success (seeds 9000+)")
    axes[1].legend(fontsize=7, loc="lower right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    atomic_savefig(fig, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="+", required=True, help="mrinav train output directories")
    ap.add_argument("--bench", nargs="*", default=[], help="mrinav bench controllers JSON files (reference lines)")
    ap.add_argument("--oracle-episodes", type=int, default=100,
                    help="episodes (boluses) of the lookahead oracle per task on seeds 10000+ (0: skip)")
    ap.add_argument("--oracle-conditions", nargs="*", default=[],
                    help="also run the lookahead oracle under these mismatch conditions ('all': every one)")
    ap.add_argument("--figures", default="docs/figures", help="figure directory")
    ap.add_argument("--json", default=None, help="write everything as JSON")
    args = ap.parse_args()
    runs = [load_run(Path(d)) for d in args.runs]
    bench = [json.loads(Path(b).read_text()) for b in args.bench]
    print(runs_table(runs))
    out = {"runs": [{k: v for k, v in s.items() if k != "records"} for s in runs], "oracle": {}}
    for task in dict.fromkeys(s["scenario"] for s in runs):
        refs = references(bench, task)
        if args.oracle_episodes > 0:
            o = lookahead_oracle(task, args.oracle_episodes)
            out["oracle"][task] = o
            refs["lookahead_oracle †"] = o
            print(f"{task}: lookahead oracle † {o['successes']}/{o['episodes']} = {o['success_rate']:.3f} "
                  f"[{o['success_ci'][0]:.3f}, {o['success_ci'][1]:.3f}] (seeds {o['seeds']}, boluses {o['boluses']})")
            conds = args.oracle_conditions
            if "all" in conds:
                from mrinav.envs.mismatch import CONDITIONS
                conds = [c for c in CONDITIONS if c != "nominal"]
            for k in conds:
                ok = lookahead_oracle(task, args.oracle_episodes, k)
                out["oracle"][f"{task}/{k}"] = ok
                print(f"  {k}: {ok['successes']}/{ok['episodes']} = {ok['success_rate']:.3f}")
        path = Path(args.figures) / f"rl_{task}_wall.png"
        nb = boluses_for(task)
        plot_task([s for s in runs if s["scenario"] == task], refs, path,
                  f"{task}: validation success against wall time and steps"
                  + (f" (trains of {BOLUS_TRAIN} boluses)" if nb > 1 else "")
                  + "; lines: the benchmark's nominal success (seeds 10000+)")
        print(f"wrote {path}")
    if args.json:
        from mrinav.io import atomic_write_json
        atomic_write_json(args.json, out)


if __name__ == "__main__":
    main()
