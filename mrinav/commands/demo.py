"""``mrinav demo``: the main job — every analysis mrinav ships, with figures and a summary."""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser(
        "demo", help="run the main demonstration (steerability, simulation, navigation)",
        description="Run mrinav's demonstration: the steerability analysis for both models "
                    "(paper Fig. 2), and the parts that have landed after it. Writes figures "
                    "and JSON summaries under --out and prints a summary.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", default="mrinav-demo", help="output directory")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..steerability import SteerabilityConfig, summary_lines, write_outputs

    out = Path(args.out)
    t0 = time.perf_counter()
    print("== 1. Steerability (paper §III, Fig. 2)")
    for model in ("paper", "corrected"):
        res = write_outputs(SteerabilityConfig(model=model), out / "steerability" / model)
        for line in summary_lines(res):
            print("  " + line)
    print(f"demo finished in {time.perf_counter() - t0:.1f} s; outputs in {out}/")
    return 0
