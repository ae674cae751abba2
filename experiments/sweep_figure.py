"""Figure of the worked example in docs/sweeps.md (the navigate seed sweep).

Usage: python experiments/sweep_figure.py SWEEP_DIR [--png FILE]

Reads SWEEP_DIR/results.parquet (or results.json) of
``mrinav sweep experiments/sweeps/navigate-push-vs-zero.toml --out SWEEP_DIR`` and draws
(a) the success fraction of each scenario × policy over the seeds, with 95 % Wilson
intervals, and (b) each episode's length in cycles (filled: arrived in the target leaf,
open: did not). Prints the table behind it (Markdown). Default FILE:
docs/figures/sweep_navigate.png.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def wilson(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of k/n (the benchmark's, with z = 1.96 as these figures used)."""
    from mrinav.stats import wilson_interval

    return wilson_interval(k, n, z=1.96)


def load_rows(sweep_dir: Path) -> list[dict]:
    """Flat rows: from the Parquet table when pyarrow is there, else from results.json."""
    pq_file = sweep_dir / "results.parquet"
    try:
        import pyarrow.parquet as pq

        if pq_file.exists():
            return pq.read_table(pq_file).to_pylist()
    except ImportError:
        pass
    from mrinav.sweep.table import flatten_row

    return [flatten_row(r) for r in json.loads((sweep_dir / "results.json").read_text())]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep_dir")
    ap.add_argument("--png", default=str(ROOT / "docs" / "figures" / "sweep_navigate.png"))
    args = ap.parse_args()
    rows = [r for r in load_rows(Path(args.sweep_dir)) if r["status"] == "ok"]
    groups: dict = defaultdict(list)
    for r in rows:
        groups[(r["params.scenario"], r["params.policy"])].append(r)
    keys = sorted(groups, key=lambda k: (k[0], k[1] != "zero"))

    from mrinav.viz.plotting import atomic_savefig
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.6))
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    colors = {"zero": "#888888", "push": "#1f77b4"}
    print("| scenario | policy | episodes | successes | fraction (95 % CI) | mean cycles |")
    print("|---|---|---|---|---|---|")
    for i, key in enumerate(keys):
        g = groups[key]
        k, n = sum(bool(r["result.success"]) for r in g), len(g)
        lo, hi = wilson(k, n)
        ax1.bar(i, k / n, color=colors[key[1]], yerr=[[k / n - lo], [hi - k / n]], capsize=4)
        steps = [r["result.steps"] for r in g]
        ok = [bool(r["result.success"]) for r in g]
        xs = [i + 0.25 * ((j % 8) / 7 - 0.5) for j in range(n)]
        ax2.scatter([x for x, s in zip(xs, ok) if s], [v for v, s in zip(steps, ok) if s], s=14,
                    color=colors[key[1]])
        ax2.scatter([x for x, s in zip(xs, ok) if not s], [v for v, s in zip(steps, ok) if not s], s=14,
                    facecolors="none", edgecolors=colors[key[1]])
        print(f"| {key[0]} | {key[1]} | {n} | {k} | {k / n:.2f} ({lo:.2f}–{hi:.2f}) | {sum(steps) / n:.1f} |")
    labels = [f"{s}\n{p}" for s, p in keys]
    for ax in (ax1, ax2):
        ax.set_xticks(range(len(keys)))
        ax.set_xticklabels(labels, fontsize=8)
        ax.grid(True, axis="y", alpha=0.3)
    n_seeds = len(groups[keys[0]]) if keys else 0
    ax1.set_ylim(0, 1.05)
    ax1.set_ylabel("success fraction")
    ax1.set_title(f"(a) arrived in the target leaf ({n_seeds} seeds, 95 % CI)", fontsize=9)
    ax2.set_ylabel("episode length [cycles]")
    ax2.set_title("(b) episode length (filled: success, open: failure)", fontsize=9)
    fig.tight_layout()
    Path(args.png).parent.mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, args.png)
    print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
