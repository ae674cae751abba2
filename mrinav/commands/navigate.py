"""``mrinav navigate``: run one Navigate-v0 episode and write a plot, a GIF and summary.json, or
(``--bolus N``) a bolus of N bodies under a held gradient and write its outlet fractions."""

from __future__ import annotations

from mrinav.commands import add_command, add_overwrite
from mrinav.fluids import FLUID_OPTION_HELP, fluid_option
from mrinav.nav.sources import HELD_SOURCE_OPTION_HELP, SOURCE_OPTION_HELP


def register(sub) -> None:
    p = add_command(
        sub, "navigate", help="run one navigation episode (plot, animation, summary.json)",
        description="Run one episode of mrinav/Navigate-v0 with a baseline policy and write "
                    "DIR/episode.png (tree, true and estimated path, commanded gradient), "
                    "DIR/episode.gif and DIR/summary.json (success, steps, sim_time_s, "
                    "final_segment, target_segment, gradient statistics, feasibility). With --bolus N: "
                    "inject N independent bodies at flow-weighted entry positions under one held gradient "
                    "(--gradient) and write DIR/bolus.json (per outlet count, fraction, Wilson 95%% CI, flow "
                    "split) and DIR/bolus.png, as `mrinav bench bolus`.")
    p.add_argument("--scenario", default="phantom",
                   help="phantom, phantom_swarm, tree3d, artery_clinical, arteriole_bead, bifurcation_heat, "
                        "tree_lookahead, swarm_injection")
    p.add_argument("--policy", default=None, choices=["zero", "push"],
                   help="baseline policy of the episode (default push; not with --bolus)")
    p.add_argument("--out", required=True, help="output directory")
    add_overwrite(p)
    p.add_argument("--seed", type=int, default=0, help="episode seed")
    act = p.add_mutually_exclusive_group()
    act.add_argument("--scanner", default=None, help="override the scanner preset (clinical, enhanced, insert)")
    act.add_argument("--source", default=None, help=SOURCE_OPTION_HELP)
    p.add_argument("--held-source", default=None, help=HELD_SOURCE_OPTION_HELP)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--body", default=None,
                   help="override the body preset (agglomerate_300um, agglomerate_100um, bead_200nm)")
    g.add_argument("--body-from", default=None, metavar="RUN_DIR",
                   help="use the largest agglomerate of a `mrinav simulate` run (its trajectory.npz; RPY drag, "
                        "anisotropic about the run's B0)")
    p.add_argument("--fluid", default=None, help=FLUID_OPTION_HELP)
    p.add_argument("--max-steps", type=int, default=None, help="time limit in cycles (default: the scenario's)")
    p.add_argument("--frames", type=int, default=60, help="largest number of GIF frames")
    p.add_argument("--physics", default="v0", choices=["v0", "v1"],
                   help="body motion: v0 (fixed sub-steps, the Navigate-v0 tasks) or v1 (mrinav.nav.dynamics_v1)")
    p.add_argument("--bolus", type=int, default=None, metavar="N",
                   help="run a bolus of N bodies (flow-weighted entry, one held gradient) instead of an episode")
    p.add_argument("--gradient", default=None,
                   help="--bolus: held gradient per axis, e.g. '0,-40 mT/m' or '0,-0.04' (T/m); default zero")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from mrinav.config import ConfigError
    from mrinav.envs.navigate_run import run_episode
    from mrinav.envs.scenarios import make_scenario
    from mrinav.io import claim_run_dir

    if not 0 <= args.seed < 2**63:
        raise ConfigError(f"--seed {args.seed}: allowed an integer in [0, 2^63)")
    if args.max_steps is not None and not 1 <= args.max_steps <= 10**7:
        raise ConfigError(f"--max-steps {args.max_steps}: allowed an integer in [1, 1e7]")
    if not 1 <= args.frames <= 10_000:
        raise ConfigError(f"--frames {args.frames}: allowed an integer in [1, 10000]")
    body = args.body
    if args.body_from is not None:
        from mrinav.nav.bridge import bodies_from_run
        body = bodies_from_run(args.body_from)[0]
        print(f"body: {body.name}, a_h = {body.hydrodynamic_radius:.3g} m, drag factors along / across B0 "
              f"{body.drag_along_field:.3f} / {body.drag_across_field:.3f}")
    from mrinav.nav.sources import held_source_option, navigation_source_option

    fluid, _ = fluid_option(args.fluid)
    src, _ = navigation_source_option(args.source)
    held, _ = held_source_option(args.held_source)
    if args.bolus is not None:
        return _run_bolus(args, body, fluid, src, held)
    if args.gradient is not None:
        raise ConfigError("--gradient: applies only with --bolus N (an episode's gradient comes from --policy)")
    policy = args.policy or "push"
    scn = make_scenario(args.scenario, scanner=args.scanner, source=src, held_source=held, body=body, fluid=fluid,
                        physics=args.physics)   # validates before anything is written
    run_dir = claim_run_dir(args.out, "navigate", overwrite=args.overwrite)
    run_dir.start()
    summary = run_episode(scn, policy, args.out, seed=args.seed, max_steps=args.max_steps, frames=args.frames,
                          progress=not args.no_progress)
    run_dir.finish()
    print(f"{args.scenario} / {policy}: success={summary['success']} steps={summary['steps']} "
          f"t={summary['sim_time_s']:.2f} s final_segment={summary['final_segment']} "
          f"target_segment={summary['target_segment']} feasible={summary['feasibility']['feasible']} "
          f"(ratio {summary['feasibility']['min_ratio']:.3g}); wrote {args.out}/episode.png, episode.gif, summary.json")
    return 0


def _run_bolus(args, body, fluid, src, held=None) -> int:
    """``--bolus N``: the bolus of :func:`mrinav.bench.bolus.write_bolus` into ``--out``."""
    from pathlib import Path

    from mrinav.bench.bolus import parse_gradient, write_bolus
    from mrinav.config import ConfigError
    from mrinav.envs.bolus import command
    from mrinav.envs.scenarios import make_scenario
    from mrinav.io import claim_run_dir

    if not 1 <= args.bolus <= 1_000_000:
        raise ConfigError(f"--bolus {args.bolus}: allowed an integer in [1, 1000000]")
    if args.policy is not None:
        raise ConfigError(f"--policy {args.policy}: not with --bolus (the bolus is steered open-loop by one held "
                          "gradient, --gradient)")
    scn = make_scenario(args.scenario, scanner=args.scanner, source=src, held_source=held, body=body, fluid=fluid,
                        physics=args.physics)
    g = parse_gradient(args.gradient, scn.tree.dim)
    command(scn, g)                         # within the scanner's limits, before anything is written
    run_dir = claim_run_dir(args.out, "navigate", overwrite=args.overwrite)
    run_dir.start()
    out = Path(args.out)
    write_bolus(scn, args.bolus, g, out / "bolus.json", out / "bolus.png", seed=args.seed,
                max_cycles=args.max_steps, progress=not args.no_progress)
    run_dir.finish()
    return 0
