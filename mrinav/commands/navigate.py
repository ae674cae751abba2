"""``mrinav navigate``: run one Navigate-v0 episode and write a plot, a GIF and summary.json."""

from __future__ import annotations

from mrinav.commands import add_command, add_overwrite


def register(sub) -> None:
    p = add_command(
        sub, "navigate", help="run one navigation episode (plot, animation, summary.json)",
        description="Run one episode of mrinav/Navigate-v0 with a baseline policy and write "
                    "DIR/episode.png (tree, true and estimated path, commanded gradient), "
                    "DIR/episode.gif and DIR/summary.json (success, steps, sim_time_s, "
                    "final_segment, target_segment, gradient statistics, feasibility).")
    p.add_argument("--scenario", default="phantom",
                   help="phantom, phantom_swarm, tree3d, artery_clinical, arteriole_bead, bifurcation_heat, "
                        "tree_lookahead, swarm_injection")
    p.add_argument("--policy", default="push", choices=["zero", "push"], help="baseline policy")
    p.add_argument("--out", required=True, help="output directory")
    add_overwrite(p)
    p.add_argument("--seed", type=int, default=0, help="episode seed")
    p.add_argument("--scanner", default=None, help="override the scanner preset (clinical, enhanced, insert)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--body", default=None,
                   help="override the body preset (agglomerate_300um, agglomerate_100um, bead_200nm)")
    g.add_argument("--body-from", default=None, metavar="RUN_DIR",
                   help="use the largest agglomerate of a `mrinav simulate` run (its trajectory.npz; RPY drag, "
                        "anisotropic about the run's B0)")
    p.add_argument("--fluid", default=None,
                   help="carrier fluid: blood (default), plasma, water (20 °C), or a JSON dict such as "
                        "'{\"name\": \"glycerol_water\", \"mass_fraction\": 0.6, \"temperature\": \"20 degC\"}' "
                        "(mrinav.fluids.fluid)")
    p.add_argument("--max-steps", type=int, default=None, help="time limit in cycles (default: the scenario's)")
    p.add_argument("--frames", type=int, default=60, help="largest number of GIF frames")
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
    fluid = args.fluid
    if fluid is not None and fluid.lstrip().startswith("{"):
        import json

        try:
            fluid = json.loads(fluid)
        except json.JSONDecodeError as e:
            raise ConfigError(f"--fluid {args.fluid!r}: not a JSON dict ({e.msg})") from None
    make_scenario(args.scenario, scanner=args.scanner, body=body, fluid=fluid)   # validates before anything is written
    run_dir = claim_run_dir(args.out, "navigate", overwrite=args.overwrite)
    run_dir.start()
    summary = run_episode(args.scenario, args.policy, args.out, seed=args.seed, scanner=args.scanner,
                          max_steps=args.max_steps, frames=args.frames, progress=not args.no_progress, body=body,
                          fluid=fluid)
    run_dir.finish()
    print(f"{args.scenario} / {args.policy}: success={summary['success']} steps={summary['steps']} "
          f"t={summary['sim_time_s']:.2f} s final_segment={summary['final_segment']} "
          f"target_segment={summary['target_segment']} feasible={summary['feasibility']['feasible']} "
          f"(ratio {summary['feasibility']['min_ratio']:.3g}); wrote {args.out}/episode.png, episode.gif, summary.json")
    return 0
