"""``mrinav bench {dem,env,aggregate}``: benchmarks that report measured figures as JSON.

``bench dem`` lives in :mod:`mrinav.bench.dem`, ``bench env`` in :mod:`mrinav.bench.env`,
``bench aggregate`` in :mod:`mrinav.bench.aggregate`;
each module provides ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib

TARGETS = {
    "dem": ("mrinav.bench.dem", "aggregation simulator: throughput, run time vs error, stability"),
    "env": ("mrinav.bench.env", "environments: steps/s single and vectorised, reduced-body error"),
    "aggregate": ("mrinav.bench.aggregate", "size regulation (Aggregate-size-v0): controllers on paired seeds, Wilson CIs"),
    "bolus": ("mrinav.bench.bolus", "bolus outlet fractions: N bodies, flow-weighted entry, one held gradient, Wilson CIs"),
}


def register(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks (dem, env, controllers) writing JSON figures",
                       description=__doc__.splitlines()[0])
    bsub = p.add_subparsers(dest="target", metavar="TARGET", required=True)
    for name, (module, help_text) in TARGETS.items():
        bp = bsub.add_parser(name, help=help_text, description=help_text,
                             formatter_class=argparse.ArgumentDefaultsHelpFormatter)
        bp.set_defaults(func=_runner(module))
        importlib.import_module(module).add_arguments(bp)
    from . import bench_controllers
    bench_controllers.register_into(bsub)


def _runner(module: str):
    def run(args) -> int:
        return importlib.import_module(module).run(args)
    return run
