"""``mrinav demo``: the main job — every analysis mrinav ships, with figures and a summary."""

from __future__ import annotations

import time
from pathlib import Path

from mrinav.commands import add_command, add_overwrite


#: Evaluation seed of the NMPC run: target leaf 9, an alternating route (up, then right),
#: which needs pre-positioning before the first junction.
NMPC_DEMO_SEED = 10_000


def register(sub) -> None:
    p = add_command(
        sub, "demo", help="run the main demonstration (steerability, simulation, navigation)",
        description="Run mrinav's demonstration: (1) the steerability analysis for both models "
                    "(paper Fig. 2); (2) the aggregation simulator on the paper's chains-80 "
                    "scenario (chains forming along a 3 T field in blood flow); (3) one "
                    "closed-loop navigation episode per baseline policy on the feasible "
                    "phantom bifurcation; (4) a closed-loop run of the nonlinear MPC with "
                    "Kalman tracking on the hard rung (tree_lookahead). Navigation runs the v1 "
                    "motion (the -v1 ids; --physics v0 for the v0 ids). Writes figures and "
                    "JSON summaries under --out and prints a summary.")
    p.add_argument("--out", default="mrinav-demo", help="output directory")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--physics", choices=("v0", "v1"), default="v1",
                   help="navigation physics of parts 3 and 4: v1 (the mrinav/Navigate-*-v1 ids, default) or v0")
    add_overwrite(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from mrinav.dem.scene import load_scene
    from mrinav.dem.simulate import simulate
    from mrinav.envs.navigate_run import run_episode
    from mrinav.envs.scenarios import make_scenario
    from mrinav.steerability import SteerabilityConfig, summary_lines, write_outputs

    from mrinav.io import claim_run_dir

    out = Path(args.out)
    progress = False if args.no_progress else None
    scene = load_scene("chains-80")  # validate every input before writing anything
    run_dir = claim_run_dir(out, "demo", overwrite=args.overwrite)
    t0 = time.perf_counter()
    run_dir.start()

    print("== 1. Steerability (paper §III, Fig. 2)")
    for model in ("paper", "corrected"):
        res = write_outputs(SteerabilityConfig(model=model), out / "steerability" / model)
        for line in summary_lines(res):
            print("  " + line)

    print("== 2. Aggregation simulator: chains-80 (paper §V, Figs. 9-14)")
    from mrinav.commands.simulate import announce_dem_compile

    announce_dem_compile()
    s = simulate(scene, out / "chains-80", progress=progress)
    ch = s.get("chains", {})
    print(f"  N = {s['n_particles']}, dim = {s['dim']}, t_end = {s['t_end_s']:.3g} s, "
          f"{s['n_steps']} steps in {s['wall_s']:.2f} s; {ch.get('n_clusters')} clusters, "
          f"{100 * ch.get('fraction_in_chains', 0):.0f} % of spheres in chains, mean chain length "
          f"{ch.get('mean_chain_length', 0):.2f}, mean angle to field "
          f"{ch.get('mean_angle_to_field_deg', 0):.2f} deg")

    physics = getattr(args, "physics", "v1")
    print(f"== 3. Navigation: phantom Y bifurcation, clinical scanner (Navigate-phantom-{physics})")
    for policy in ("zero", "push"):
        e = run_episode(make_scenario("phantom", physics=physics), policy, out / "navigate" / policy, seed=0,
                        progress=not args.no_progress)
        print(f"  policy {policy:>4}: success = {e['success']}, {e['steps']} cycles, "
              f"{e['sim_time_s']:.2f} s simulated, final segment {e['final_segment']} "
              f"(target {e['target_segment']})")
    print(f"== 4. Nonlinear MPC with Kalman tracking: hard rung tree_lookahead (Navigate-tree_lookahead-{physics}; "
          "depth-3 tree, latency 2, pulsatile)")
    from mrinav.controllers.nmpc_run import run_nmpc_episode

    t4 = time.perf_counter()
    e = run_nmpc_episode(out / "nmpc", scenario="tree_lookahead", seed=NMPC_DEMO_SEED, physics=physics)
    tr = e["lateral_error_m"]
    print(f"  target segment {e['target_segment']} (route {'-'.join(str(s) for s in e['route'])}): "
          f"success = {e['success']}, {e['steps']} cycles, {e['sim_time_s']:.2f} s simulated, final segment "
          f"{e['final_segment']}")
    print(f"  decision time median {e['decision_ms_median']:.2f} ms, p99 {e['decision_ms_p99']:.2f} ms "
          f"({e['solves']} solves, {e['solver_failures']} failed or over budget, {e['idle_cycles']} idle); "
          f"error across the axis RMS: Kalman estimate {1e6 * tr['kalman_rms']:.0f} um, NMPC's latency-compensated "
          f"{1e6 * tr['nmpc_latency_compensated_rms']:.0f} um; heating budget min "
          + ", ".join(f"{b:.2f}" for b in e["heating_budget_min"])
          + f"; {time.perf_counter() - t4:.1f} s")
    run_dir.finish()
    print(f"demo finished in {time.perf_counter() - t0:.1f} s; outputs in {out}/")
    return 0
