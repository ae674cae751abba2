"""One episode of ``mrinav/Navigate-v0`` with outputs (used by ``mrinav navigate``)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mrinav.config import ConfigError
from mrinav.io import atomic_path, atomic_write_json
from mrinav.viz.plotting import atomic_savefig

from .navigate import NavigateEnv
from .policies import POLICIES
from .render import NavigationRenderer, episode_figure
from .scenarios import make_scenario


def play_episode(scn, policy: str, *, seed: int = 0, max_steps: int | None = None, progress: bool = False,
                 desc: str | None = None) -> tuple[dict, list, int]:
    """Play one episode of the scenario ``scn`` with a baseline policy; no file is written.

    Returns ``(summary, history, target_segment)``: the summary dict (the numbers of
    ``summary.json``: success, steps, sim_time_s [s], segments, return, gradient statistics
    [T/m], tracking error [m], scanner, body, feasibility, plan), the environment's per-cycle
    history and the target leaf. Used by :func:`run_episode` and the sweep kind ``navigate``.
    """
    if policy not in POLICIES:
        raise ConfigError(f"policy = {policy!r}: allowed {', '.join(POLICIES)}")
    env = NavigateEnv(scn)
    limit = int(max_steps or scn.max_episode_steps)
    pol = POLICIES[policy]
    d, nb = env.params.dim, env.params.n_bodies
    obs, info = env.reset(seed=seed)
    total = 0.0
    terminated = truncated = False
    bar = tqdm(total=limit, desc=desc or f"{scn.name}/{policy}", disable=not (progress and sys.stderr.isatty()))
    steps = 0
    while not (terminated or truncated):
        obs, r, terminated, _, info = env.step(pol(obs, d, nb))
        total += r
        steps += 1
        truncated = steps >= limit
        bar.update(1)
    bar.close()
    hist = env.history
    target = info["target_segment"]
    g = np.array([h["gradient"] for h in hist[1:]])            # plateau per cycle [T/m]
    gmax = scn.scanner.max_gradient
    est_err = np.array([np.linalg.norm(h["est"] - h["pos"], axis=-1) for h in hist])
    if "units" in hist[0]:   # swarm: the live bodies only (a merged slot's filter is no longer fed)
        est_err = np.where(np.array([h["units"] > 0 for h in hist]), est_err, np.nan)
    summary = {
        "scenario": scn.name, "policy": policy, "seed": seed,
        "success": bool(info["success"]), "terminated": bool(terminated), "truncated": bool(truncated and not terminated),
        "steps": steps, "sim_time_s": float(info["sim_time_s"]),
        "final_segment": [int(s) for s in info["segment"]] if nb > 1 else int(info["segment"][0]),
        "target_segment": int(target), "return": total,
        "gradient": {
            "max_abs_T_per_m": np.abs(g).max(axis=0).tolist() if len(g) else [0.0] * d,
            "mean_abs_T_per_m": np.abs(g).mean(axis=0).tolist() if len(g) else [0.0] * d,
            "rms_plateau_T_per_m": np.sqrt((g**2).mean(axis=0)).tolist() if len(g) else [0.0] * d,
            "fraction_saturated": float(np.mean(np.any(np.abs(g) >= gmax * (1 - 1e-9), axis=1))) if len(g) else 0.0,
            "limit_T_per_m": gmax,
        },
        "tracking_error_m": ({"rms": float(np.sqrt(np.mean(est_err**2))), "final": float(est_err[-1].max())}
                             if "units" not in hist[0] else
                             {"rms": float(np.sqrt(np.nanmean(est_err**2))), "final": float(np.nanmax(est_err[-1]))}),
        "scanner": scn.scanner.model_dump(), "body": scn.bodies[0].model_dump(), "n_bodies": nb,
        "feasibility": scn.feasibility(), "plan": scn.motion_plan()["reasons"],
    }
    if "delivered_fraction" in info:   # swarm tasks: bodies merge and break (mrinav.nav.swarm)
        summary["swarm"] = {"delivered_fraction": info["delivered_fraction"], "lost_fraction": info["lost_fraction"],
                            "merges": info["merges"], "breaks": info["breaks"],
                            "final_units": [int(u) for u in info["units"]],
                            "success_fraction": scn.swarm.success_fraction}
    return summary, hist, target


def run_episode(scenario, policy: str, out: str | Path, *, seed: int = 0, scanner: str | None = None,
                max_steps: int | None = None, frames: int = 60, progress: bool = True, body=None,
                fluid=None) -> dict:
    """Run one episode; write ``episode.png``, ``episode.gif`` and ``summary.json`` into ``out``.

    ``body``: a preset name, a :class:`mrinav.nav.body.Body` or a dict replacing the scenario's
    body (e.g. from :func:`mrinav.nav.bridge.bodies_from_run`); ``fluid``: the carrier
    (:func:`mrinav.fluids.fluid`; default whole blood). ``scenario``: a preset name or a built
    :class:`~mrinav.envs.scenarios.Scenario` (then ``scanner``, ``body`` and ``fluid`` must be
    None). Returns the summary dict.
    """
    from .scenarios import Scenario

    if isinstance(scenario, Scenario):
        if scanner is not None or body is not None or fluid is not None:
            raise ConfigError("run_episode: a built Scenario takes no scanner, body or fluid (apply_overrides)")
        scn = scenario
    else:
        scn = make_scenario(scenario, scanner=scanner, body=body, fluid=fluid)   # validates before anything is written
    summary, hist, target = play_episode(scn, policy, seed=seed, max_steps=max_steps, progress=progress,
                                         desc=f"{scn.name}/{policy}")
    summary["scenario"] = scn.name
    summary["physics"] = scn.physics
    summary["fluid"] = {"name": scn.fluid.name, "viscosity_pa_s": scn.fluid.viscosity,
                        "density_kg_m3": scn.fluid.density}
    write_episode(scn, hist, target, out, frames=frames)
    atomic_write_json(Path(out) / "summary.json", summary)
    return summary


def write_episode(scn, hist: list, target: int, out: str | Path, *, frames: int = 60) -> list[str]:
    """Write ``episode.png`` (tree, paths, gradients) and ``episode.gif`` of a played episode."""
    from PIL import Image

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_savefig(episode_figure(scn, hist, target), out / "episode.png")
    idx = np.unique(np.linspace(1, len(hist), min(frames, len(hist))).astype(int))
    renderer = NavigationRenderer(scn, len(scn.bodies), "rgb_array")     # one figure, updated per frame
    images = [Image.fromarray(renderer.frame(hist[:i], target)) for i in idx]
    renderer.close()
    with atomic_path(out / "episode.gif") as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=80, loop=0)
    return ["episode.png", "episode.gif"]
