"""``mrinav bench env --convergence``: outcome convergence of the v1 body motion against its tolerance.

For every v1 task id (``mrinav/Navigate-<scenario>-v1``, :func:`mrinav._registration.task_ids`),
every controller (``zero``, ``push``, ``nmpc`` by default) and every paired seed, one episode
at each studied tolerance and one at the reference tolerance (100× tighter than the tightest
studied, unless given), with the same seed. Per (task, controller, tolerance):

- ``agreement``: fraction of seeds whose outcome (``target``, ``wrong_branch``, ``timeout``)
  equals the reference's;
- ``arrival_diff_median``: median over seeds that arrive in both runs of
  ``|t − t_ref| / t_ref``;
- ``path_diff_max_radii``: largest distance between the run's and the reference's true body
  positions at the same cycle (over the cycles both are in the tree), in root lumen radii;
- ``cpu_us_per_step``: median over seeds of the episode's process CPU time per step
  (environment and controller; the controller's share is in ``controller_cpu_us_per_step``);
- ``accepted_steps_per_cycle``: the integrator's accepted steps per cycle.

A controller acts on observations, so once two runs differ the controller's commands can
differ too: the outcome agreement measures the whole closed loop, as a user sees it.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

#: Default controllers of the study.
CONTROLLERS = ("zero", "push", "nmpc")


def play(scenario: str, controller: str, seed: int, tolerance: float) -> dict:
    """One episode on the v1 scenario at ``tolerance``: outcome, arrival time, positions per
    cycle, CPU times and integrator counters."""
    from mrinav.controllers import make_controller
    from mrinav.envs.navigate import NavigateEnv
    from mrinav.envs.scenarios import make_scenario

    scn = make_scenario(scenario, physics="v1", tolerance=tolerance)
    env = NavigateEnv(scn)
    ctrl = make_controller(controller, scn)
    obs, info = env.reset(seed=int(seed))
    ctrl.reset(int(seed))
    core = env.core
    path = [core.pos[0].copy()]
    t_ctrl = 0.0
    c0 = time.process_time()
    steps, terminated = 0, False
    while not terminated and steps < scn.max_episode_steps:
        t1 = time.process_time()
        a = ctrl.act(obs)
        t_ctrl += time.process_time() - t1
        obs, _, terminated, _, info = env.step(a)
        steps += 1
        path.append(np.where((core.status[0] == 0)[:, None], core.pos[0], np.nan))
    cpu = time.process_time() - c0
    success = bool(info["success"])
    outcome = "target" if success else ("wrong_branch" if terminated else "timeout")
    return {"outcome": outcome, "arrival_s": float(info["sim_time_s"]) if success else None, "steps": steps,
            "cpu_us_per_step": 1e6 * cpu / max(steps, 1), "controller_cpu_us_per_step": 1e6 * t_ctrl / max(steps, 1),
            "accepted_steps_per_cycle": float(core.counters[0, 0]) / max(steps, 1),
            "rejected_steps_per_cycle": float(core.counters[0, 1]) / max(steps, 1),
            "path": np.array(path), "root_radius": float(scn.tree.radii[scn.tree.root])}


def compare(runs: list[dict], refs: list[dict]) -> dict:
    """The per-(task, controller, tolerance) figures of ``runs`` against ``refs`` (paired)."""
    agree = [r["outcome"] == q["outcome"] for r, q in zip(runs, refs)]
    arr = [abs(r["arrival_s"] - q["arrival_s"]) / q["arrival_s"] for r, q in zip(runs, refs)
           if r["arrival_s"] is not None and q["arrival_s"] is not None]
    path = []
    for r, q in zip(runs, refs):
        n = min(len(r["path"]), len(q["path"]))
        d = np.linalg.norm(r["path"][:n] - q["path"][:n], axis=-1) / r["root_radius"]
        path.append(float(np.nanmax(d)) if np.any(np.isfinite(d)) else 0.0)
    return {"seeds": len(runs), "agreement": float(np.mean(agree)),
            "disagreeing_seeds": [i for i, a in enumerate(agree) if not a],
            "success": float(np.mean([r["outcome"] == "target" for r in runs])),
            "arrival_diff_median": float(statistics.median(arr)) if arr else None,
            "arrival_diff_max": float(max(arr)) if arr else None,
            "path_diff_max_radii": float(max(path)) if path else None,
            "path_diff_median_radii": float(statistics.median(path)) if path else None,
            "cpu_us_per_step": float(statistics.median(r["cpu_us_per_step"] for r in runs)),
            "controller_cpu_us_per_step": float(statistics.median(r["controller_cpu_us_per_step"] for r in runs)),
            "accepted_steps_per_cycle": float(statistics.median(r["accepted_steps_per_cycle"] for r in runs)),
            "rejected_steps_per_cycle": float(statistics.median(r["rejected_steps_per_cycle"] for r in runs))}


def study(scenarios, controllers=CONTROLLERS, tolerances=(1e-2, 1e-3, 1e-4), seeds: int = 400, seed0: int = 42000,
          reference: float | None = None, seeds_by_controller: dict | None = None, progress=print) -> dict:
    """Run the study (see the module docstring); ``seeds_by_controller`` caps the seed count
    per controller (e.g. fewer for the NMPC)."""
    ref_tol = min(tolerances) / 100.0 if reference is None else float(reference)
    out = {"reference_tolerance": ref_tol, "tolerances": list(tolerances), "seed0": seed0, "tasks": {}}
    for scn in scenarios:
        task = {}
        for ctrl in controllers:
            n = int((seeds_by_controller or {}).get(ctrl, seeds))
            t0 = time.perf_counter()
            refs = [play(scn, ctrl, seed0 + i, ref_tol) for i in range(n)]
            rows = {"reference": compare(refs, refs)}
            for tol in tolerances:
                runs = [play(scn, ctrl, seed0 + i, tol) for i in range(n)]
                rows[f"{tol:g}"] = compare(runs, refs)
            task[ctrl] = rows
            progress(f"{scn} {ctrl}: {n} seeds, {time.perf_counter() - t0:.0f} s; "
                     + ", ".join(f"tol {k}: agree {v['agreement']:.3f}" for k, v in rows.items() if k != "reference"))
        out["tasks"][f"mrinav/Navigate-{scn}-v1"] = task
    return out


def plot(report: dict, path) -> None:
    """Run time against error: CPU per step against outcome disagreement and path difference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for j, (task, rows) in enumerate(report["tasks"].items()):
        for k, (ctrl, by_tol) in enumerate(rows.items()):
            tols = [t for t in by_tol if t != "reference"]
            cpu = [by_tol[t]["cpu_us_per_step"] for t in tols]
            dis = [max(1.0 - by_tol[t]["agreement"], 1e-4) for t in tols]
            pth = [max(by_tol[t]["path_diff_max_radii"] or 0.0, 1e-12) for t in tols]
            label = f"{task.split('/')[-1]} {ctrl}"
            axes[0].loglog(cpu, dis, "o-", label=label)
            axes[1].loglog(cpu, pth, "o-", label=label)
            for t, x, y in zip(tols, cpu, dis):
                axes[0].annotate(t, (x, y), fontsize=6)
    axes[0].set_xlabel("CPU per step [µs] (env + controller)")
    axes[0].set_ylabel("outcome disagreement with the reference (floor 1e-4)")
    axes[1].set_xlabel("CPU per step [µs] (env + controller)")
    axes[1].set_ylabel("largest path difference [root lumen radii]")
    axes[1].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
