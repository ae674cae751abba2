"""``mrinav steerability``: reproduce Fig. 2a–d and write ``steerability.json``."""

from __future__ import annotations

import time

from mrinav.commands import add_command, add_overwrite


def register(sub) -> None:
    p = add_command(
        sub, "steerability", help="steering ratio C_MD against particle size (paper Fig. 2)",
        description="Compute the steering ratio C_MD = F_m/F_d against the diameter ratio "
                    "λ = d/l for the paper's four vessel types and a family of gradients; "
                    "write one PNG per vessel (fig2a..d), required_gradient.png and "
                    "steerability.json into --out.")
    p.add_argument("--out", required=True, help="output directory")
    add_overwrite(p)
    p.add_argument("--model", choices=["paper", "corrected"], default=None,
                   help="'paper': Eqs. 2-3 as printed; 'corrected': Kehlenbeck-Di Felice wall "
                        "factor with Re dependence and finite-Re drag (default: corrected, or "
                        "the config file's value)")
    p.add_argument("--config", help="TOML file with SteerabilityConfig fields")
    p.add_argument("--duty-cycle", type=float, default=None, help="propulsion fraction (0, 1]")
    p.add_argument("--magnetic-fraction", type=float, default=None,
                   help="magnetic volume fraction (0, 1]")
    p.add_argument("--gradients", default=None,
                   help="comma-separated gradients, e.g. '45 mT/m,0.45' (bare numbers in T/m)")
    p.set_defaults(func=run)


def config_from_args(args):
    from mrinav.config import load
    from mrinav.steerability import SteerabilityConfig

    over = {}
    if args.model is not None:
        over["model"] = args.model
    if args.duty_cycle is not None:
        over["duty_cycle"] = args.duty_cycle
    if args.magnetic_fraction is not None:
        over["magnetic_fraction"] = args.magnetic_fraction
    if args.gradients:
        over["gradients"] = [g.strip() for g in args.gradients.split(",") if g.strip()]
    return load(SteerabilityConfig, args.config, **over)


def run(args) -> int:
    from mrinav.steerability import summary_lines, write_outputs

    from mrinav.io import claim_run_dir

    cfg = config_from_args(args)  # validates before anything is written
    run_dir = claim_run_dir(args.out, "steerability", overwrite=args.overwrite)
    t0 = time.perf_counter()
    run_dir.start()
    result = write_outputs(cfg, args.out)
    run_dir.finish()
    for line in summary_lines(result):
        print(line)
    print(f"wrote {len(result['figures'])} figures and steerability.json to {args.out} "
          f"in {time.perf_counter() - t0:.2f} s")
    return 0
