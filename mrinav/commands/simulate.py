"""``mrinav simulate SCENE_OR_NAME --out DIR``: run an aggregation scene (paper §V)."""

from __future__ import annotations

from mrinav.commands import add_command, add_overwrite


def register(sub) -> None:
    p = add_command(
        sub, "simulate", help="run an aggregation scene (DEM of magnetic spheres in flow)",
        description="Run a scene (a TOML file or a shipped scenario name such as chains-80 or "
                    "three-particles) and write trajectory.npz, trajectory.xyz, snapshots, force "
                    "histories, animation.gif and summary.json into --out.")
    p.add_argument("scene", metavar="SCENE_OR_NAME", help="scene TOML file or scenario name")
    p.add_argument("--out", required=True, help="output directory")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true",
                   help="continue from DIR/checkpoint.npz if present")
    add_overwrite(g)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-pictures", action="store_true",
                   help="skip PNGs and the GIF (trajectory, XYZ and summary only)")
    p.add_argument("--seed", type=int, default=None, help="override the scene's seed")
    p.add_argument("--t-end", default=None, help="override the duration, e.g. '50 us'")
    p.add_argument("--backend", choices=["numba", "numpy"], default="numba",
                   help="force backend (numpy: the O(N^2) reference)")
    p.set_defaults(func=run)


def run(args) -> int:
    import sys

    from mrinav.dem.scene import load_scene
    from mrinav.dem.simulate import CHECKPOINT, SimulationStopped, simulate
    from mrinav.io import claim_run_dir

    over = {}
    if args.seed is not None:
        over["seed"] = args.seed
    if args.t_end is not None:
        over["t_end"] = args.t_end
    scene = load_scene(args.scene, **over)   # ConfigError -> exit 2 before any output
    run_dir = claim_run_dir(args.out, "simulate", overwrite=args.overwrite, resume=args.resume)
    announce_dem_compile(args.backend)
    try:
        s = simulate(scene, args.out, resume=args.resume,
                     progress=False if args.no_progress else None, backend=args.backend,
                     write_pictures=False if args.no_pictures else None, prepare_out=run_dir.start)
    except SimulationStopped as err:
        print(f"mrinav simulate: stopped: {err}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        from pathlib import Path

        ck = Path(args.out) / CHECKPOINT
        hint = (f"checkpoint {ck} written; continue with --resume" if ck.exists()
                else "no frame completed since the start or the last checkpoint")
        print(f"mrinav simulate: interrupted; {hint}", file=sys.stderr)
        return 130
    run_dir.finish()
    if args.resume:
        print(f"resumed from {args.out}/{CHECKPOINT}" if s["resumed"] else
              f"no checkpoint in {args.out}: ran from t = 0", file=sys.stderr)
    print(f"{s['scene']}: N = {s['n_particles']}, dim = {s['dim']}, t_end = {s['t_end_s']:.4g} s, "
          f"{s['n_steps']} steps ({s['integrator']}, dt = {s['dt_s']:.3g} s) in {s['wall_s']:.2f} s "
          f"wall ({s['particle_steps_per_s']:.3g} particle-steps/s)")
    c = s.get("chains")
    if c:
        ang = c["mean_angle_to_field_deg"]
        print(f"chains: {c['n_chains']} chains in {c['n_clusters']} clusters, "
              f"{100 * c['fraction_in_chains']:.0f} % of spheres in chains, mean length "
              f"{c['mean_chain_length']:.2f}, longest {c['max_chain_length']}, mean angle to field "
              + ("-" if ang is None else f"{ang:.1f} deg"))
    print(f"wrote {', '.join(s['outputs'])} and summary.json to {args.out}")
    return 0


def announce_dem_compile(backend: str = "numba") -> None:
    """One line on standard error before the aggregation kernels' first compile."""
    if backend != "numba":
        return
    from mrinav.dem.multistep import advance_kernel
    from mrinav.jit import DEM_COMPILE_SECONDS, notice_if_uncached

    notice_if_uncached(advance_kernel, "the aggregation simulator's kernels", DEM_COMPILE_SECONDS)
