"""One closed-loop NMPC episode with outputs (used by ``mrinav demo``).

:func:`run_nmpc_episode` runs :class:`mrinav.controllers.nmpc.NMPCController` on a scenario
(default the hard rung ``tree_lookahead``) with the environment's Kalman tracking (the
controller sees the observation only), records per cycle the true and estimated position,
the NMPC's own latency-compensated estimate, its predicted path, the played gradient and
the heating budget, and writes ``nmpc.png`` (tree with the paths; commands; heating
budget), ``nmpc.gif`` (the episode, with the predicted path of each decision) and
``summary.json`` into ``out``. Drawing reuses :mod:`mrinav.envs.render`.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from mrinav.envs.navigate import NavigateEnv
from mrinav.envs.render import _figure, draw_tree
from mrinav.envs.scenarios import make_scenario
from mrinav.io import atomic_path, atomic_write_json
from mrinav.viz.plotting import atomic_savefig

from . import nmpc as _nmpc  # noqa: F401  (registers nmpc)
from .base import make_controller


def _plan_path(core) -> np.ndarray | None:
    """The last solve's predicted positions [N + 1, dim] (now, then each stage) up to the
    end of the last route segment it follows, or None."""
    last = core.last
    if not last or last.get("w") is None:
        return None
    X = np.asarray(core.predict(last["w"], last["p"]))
    route, ta = last["route"], core.ta
    keep = X.shape[1]
    for k in range(X.shape[1]):
        j = int(round(X[core.model.sidx_index, k]))
        if j == len(route) - 1:
            sg = route[j]
            if (X[:core.dim, k] - ta.starts[sg]) @ ta.dirs[sg] > ta.lens[sg]:
                keep = k + 1
                break
    return X[:core.dim, :keep].T.copy()


def run_nmpc_episode(out: str | Path, *, scenario: str = "tree_lookahead", seed: int = 10_000, frames: int = 40,
                     settings: dict | None = None, physics: str = "v0") -> dict:
    """Run one episode; write ``nmpc.png``, ``nmpc.gif`` and ``summary.json``; return the summary.

    ``physics``: the body's motion, ``"v0"`` (the ``-v0`` ids) or ``"v1"`` (the ``-v1`` ids)."""
    from PIL import Image

    scn = make_scenario(scenario, physics=physics)
    t_build = time.perf_counter()
    ctrl = make_controller("nmpc", scn, **(settings or {}))
    t_build = time.perf_counter() - t_build
    core = ctrl.core
    env = NavigateEnv(scn)
    d = scn.tree.dim
    fields = core.fields
    obs, info = env.reset(seed=int(seed))
    ctrl.reset(int(seed))
    target = int(env.params.route.leaves[env.core.target_idx[0]])
    rec = {"belief": [], "plan": [], "budget": [], "ms": []}
    terminated, steps = False, 0
    while not (terminated or steps >= scn.max_episode_steps):
        t0 = time.perf_counter()
        a = ctrl.act(obs)
        rec["ms"].append((time.perf_counter() - t0) * 1e3)
        plan = _plan_path(core) if core.stats["solves"] and core.last.get("ok") else None
        rec["plan"].append(plan)
        rec["belief"].append(plan[0] if plan is not None else None)
        rec["budget"].append(obs[fields["heat_budget"]].astype(float).copy() if "heat_budget" in fields else
                             np.clip(1.0 - core.rms / core.grms2, 0.0, 1.0))
        obs, _, terminated, _, info = env.step(a)
        steps += 1
    hist = env.history
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_savefig(nmpc_figure(scn, hist, target, rec), out / "nmpc.png")
    idx = np.unique(np.linspace(1, len(hist), min(frames, len(hist))).astype(int))
    images = [Image.fromarray(nmpc_frame(scn, hist[:i], target, rec["plan"][min(i - 1, len(rec["plan"]) - 1)]))
              for i in idx]
    with atomic_path(out / "nmpc.gif") as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=120, loop=0)
    ms = np.asarray(rec["ms"])
    # position errors across the true segment's axis (what decides the branch), from the
    # first image on (the first L + 1 decisions have only the filter's prior)
    dirs = core.ta.dirs
    lat_k, lat_n = [], []
    for j, (b, h) in enumerate(zip(rec["belief"], hist[:-1])):
        if j <= scn.tracking.latency_cycles or b is None:
            continue
        dr = dirs[int(h["segment"][0])]
        for est, out_list in ((h["est"][0], lat_k), (b, lat_n)):
            e = est - h["pos"][0]
            out_list.append(float(np.linalg.norm(e - (e @ dr) * dr)))
    lat_k, lat_n = np.array(lat_k or [0.0]), np.array(lat_n or [0.0])
    budget = np.array(rec["budget"])
    st = core.stats
    summary = {
        "scenario": scenario, "physics": scn.physics, "controller": "nmpc", "seed": int(seed), "target_segment": target,
        "route": [int(s) for s in scn.tree.route(target)], "success": bool(info["success"]),
        "final_segment": int(info["segment"][0]), "steps": steps, "sim_time_s": float(info["sim_time_s"]),
        "decision_ms_median": float(np.median(ms)), "decision_ms_p99": float(np.percentile(ms, 99)),
        "decision_ms_max": float(ms.max()), "build_s": t_build, "solves": int(st["solves"]),
        "solver_failures": int(st["failures"] + st["over_budget"]), "fallbacks": int(st["fallbacks"]),
        "idle_cycles": int(st["idle"]),
        "lateral_error_m": {"kalman_rms": float(np.sqrt(np.mean(lat_k**2))),
                            "nmpc_latency_compensated_rms": float(np.sqrt(np.mean(lat_n**2))),
                            "cycles": int(len(lat_n))},
        "heating_budget_min": budget.min(axis=0).tolist(),
        "gradient_max_abs_T_per_m": np.abs(np.array([h["gradient"] for h in hist[1:]])).max(axis=0).tolist(),
        "cardiac_phase_estimate_rad": core.phase(), "settings": ctrl.describe()["settings"],
    }
    atomic_write_json(out / "summary.json", summary)
    return summary


def _draw_paths(ax, scn, history: list[dict], target: int, lw: tuple[float, float], true_label: str) -> np.ndarray:
    """Draw the tree (target segment and route marked) and the true and Kalman-estimated
    paths of the first body so far on ``ax``; returns the true path [n, dim] in mm."""
    tree = scn.tree
    draw_tree(ax, tree, target, tree.route(target))
    pos = np.array([h["pos"][0] for h in history]) * 1e3
    est = np.array([h["est"][0] for h in history]) * 1e3
    ax.plot(pos[:, 0], pos[:, 1], color="tab:blue", lw=lw[0], label=true_label)
    ax.plot(est[:, 0], est[:, 1], color="tab:orange", lw=lw[1], ls="--", label="Kalman estimate")
    return pos


def nmpc_frame(scn, history: list[dict], target: int, plan) -> np.ndarray:
    """One rgb_array frame: tree, true and estimated paths so far, the current predicted path."""
    fig = _figure()
    ax = fig.add_axes([0.1, 0.12, 0.85, 0.8])
    pos = _draw_paths(ax, scn, history, target, lw=(1.0, 0.8), true_label="true")
    ax.plot(pos[-1, 0], pos[-1, 1], "o", color="tab:blue", ms=4)
    if plan is not None:
        ax.plot(plan[:, 0] * 1e3, plan[:, 1] * 1e3, color="tab:purple", lw=0.9, ls=":", label="NMPC prediction")
    g = history[-1]["gradient"]
    ax.set_title(f"{scn.name}  NMPC  t = {history[-1]['t']:.2f} s  G = " + ", ".join(f"{x * 1e3:.0f}" for x in g)
                 + " mT/m", fontsize=9)
    ax.legend(loc="upper left", fontsize=7)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def nmpc_figure(scn, history: list[dict], target: int, rec: dict):
    """Three panels: the tree with the true, estimated and latency-compensated paths and
    some predicted paths; the played gradient; the heating budget per axis."""
    fig = _figure(figsize=(12, 4.4), dpi=110)
    ax = fig.add_axes([0.05, 0.12, 0.42, 0.8])
    pos = _draw_paths(ax, scn, history, target, lw=(1.2, 0.9), true_label="true path")
    bel = np.array([b for b in rec["belief"] if b is not None]) * 1e3
    if len(bel):
        ax.plot(bel[:, 0], bel[:, 1], color="tab:purple", lw=0.9, label="NMPC estimate (latency-compensated)")
    plans = [p for p in rec["plan"] if p is not None]
    for p in plans[::max(1, len(plans) // 4)]:
        ax.plot(p[:, 0] * 1e3, p[:, 1] * 1e3, color="tab:purple", lw=0.6, ls=":", alpha=0.7)
    ax.plot(pos[0, 0], pos[0, 1], "o", color="tab:blue", ms=5, mfc="white", label="start")
    ax.plot(pos[-1, 0], pos[-1, 1], "X", color="tab:blue", ms=7, label=f"end (t = {history[-1]['t']:.2f} s)")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(f"{scn.name}: NMPC, target segment {target} (green); dotted: predicted paths", fontsize=9)
    t = np.array([h["t"] for h in history])
    ax2 = fig.add_axes([0.55, 0.12, 0.19, 0.8])
    g = np.array([h["gradient"] for h in history]) * 1e3
    for k in range(g.shape[1]):
        ax2.step(t, g[:, k], where="post", label="xyz"[k])
    gm = scn.scanner.max_gradient * 1e3
    ax2.axhline(gm, color="0.6", ls=":", lw=0.8)
    ax2.axhline(-gm, color="0.6", ls=":", lw=0.8)
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("gradient plateau [mT/m]")
    ax2.legend(fontsize=8)
    ax3 = fig.add_axes([0.8, 0.12, 0.17, 0.8])
    b = np.array(rec["budget"])
    for k in range(b.shape[1]):
        ax3.plot(t[:len(b)], b[:, k], label="xyz"[k])
    ax3.set_ylim(-0.02, 1.02)
    ax3.set_xlabel("time [s]")
    ax3.set_ylabel("heating budget 1 − ⟨G²⟩/G_rms²")
    ax3.legend(fontsize=8)
    return fig


__all__ = ["run_nmpc_episode", "nmpc_figure", "nmpc_frame"]
