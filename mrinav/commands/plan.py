"""``mrinav plan SCENE_OR_NAME``: print which terms and approximations a scene runs, and why."""

from __future__ import annotations

from mrinav.commands import add_command


def register(sub) -> None:
    p = add_command(
        sub, "plan", help="print the plan of a scene (terms, approximations, step) with reasons",
        description="Decide, for a scene (TOML file or scenario name), which force terms and "
                    "approximations run, the integrator and the time step, each with its "
                    "reason, and print them (as JSON with --json).")
    p.add_argument("scene", metavar="SCENE_OR_NAME", help="scene TOML file or scenario name")
    p.add_argument("--json", action="store_true", help="print the plan as JSON")
    p.add_argument("--tolerance", metavar="ERR", default=None,
                   help="largest relative error, e.g. 2%% or 0.02: pick the fastest method "
                        "measured within it on a matching benchmark scene (overrides the "
                        "scene's integrator.tolerance)")
    p.add_argument("--accuracy-table", metavar="FILE", default=None,
                   help="measured table to choose from (mrinav bench dem --write-table, or a "
                        "bench JSON; default: the shipped mrinav/data/dem_accuracy.json)")
    p.set_defaults(func=run)


def run(args) -> int:
    import json

    from mrinav.dem.plan import make_plan
    from mrinav.dem.scene import load_scene

    from mrinav.config import ConfigError, parse_quantity

    scene = load_scene(args.scene)
    tol = None
    if args.tolerance is not None:
        try:
            tol = float(parse_quantity(args.tolerance, "-"))
        except ValueError as err:
            raise ConfigError(f"--tolerance {args.tolerance!r}: {err} (e.g. 2% or 0.02)") from None
        if not (0.0 < tol <= 1.0):
            raise ConfigError(f"--tolerance {args.tolerance!r}: allowed (0, 1] (e.g. 2% or 0.02)")
    plan = make_plan(scene, tolerance=tol, accuracy_table=args.accuracy_table)
    if args.json:
        print(json.dumps(plan.to_dict(), indent=1, default=str))
        return 0
    print(f"plan for {scene.name} (dim = {scene.dim}, N = {scene.particles.count}, "
          f"t_end = {scene.t_end:g} s): {plan.n_steps} steps of {plan.dt:.3g} s, "
          f"{plan.integrator}")
    for line in plan.lines():
        print("  " + line)
    return 0
