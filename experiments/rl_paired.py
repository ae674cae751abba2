"""Paired comparison of two controllers in a `mrinav bench controllers` JSON: per condition,
the episodes (seed, bolus) both won, only A won, only B won, neither, the mean over the
perturbed conditions, and the exact two-sided McNemar (binomial sign) p-value on the
discordant pairs.

Usage:
    python experiments/rl_paired.py out/rl_robust_tree.json rl:ppo_tree_lookahead nmpc [more B ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mrinav.stats import sign_test


def outcomes(report: dict, controller: str) -> dict:
    out: dict = {}
    for e in report["episodes"]:
        if e["controller"] == controller:
            out.setdefault(e.get("condition", "nominal"), {})[(e["scenario"], e["seed"], e.get("bolus", 0))] = bool(e["success"])
    if not out:
        names = sorted({e["controller"] for e in report["episodes"]})
        raise SystemExit(f"no episodes of {controller!r} (controllers: {', '.join(names)})")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json")
    ap.add_argument("a")
    ap.add_argument("b", nargs="+")
    args = ap.parse_args()
    rep = json.loads(Path(args.json).read_text())
    A = outcomes(rep, args.a)
    print(f"| A | B | condition | episodes | A rate | B rate | both | only A | only B | neither | McNemar p |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for bname in args.b:
        B = outcomes(rep, bname)
        ra, rb = [], []
        for cond in A:
            if cond not in B:
                continue
            keys = sorted(set(A[cond]) & set(B[cond]))
            a = [A[cond][k] for k in keys]
            b = [B[cond][k] for k in keys]
            both = sum(x and y for x, y in zip(a, b))
            oa = sum(x and not y for x, y in zip(a, b))
            ob = sum(y and not x for x, y in zip(a, b))
            n = len(keys)
            if cond != "nominal":
                ra.append(sum(a) / n)
                rb.append(sum(b) / n)
            print(f"| {args.a} | {bname} | {cond} | {n} | {sum(a) / n:.2f} | {sum(b) / n:.2f} | {both} | {oa} | {ob} | "
                  f"{n - both - oa - ob} | {sign_test(oa, ob):.3g} |")
        if ra:
            print(f"| {args.a} | {bname} | mean of the {len(ra)} perturbed | | {sum(ra) / len(ra):.3f} | "
                  f"{sum(rb) / len(rb):.3f} | | | | | |")


if __name__ == "__main__":
    main()
