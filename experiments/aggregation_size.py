"""Agglomerate size against Mason number, volume fraction, time and Γ (docs/aggregation.md §2).

Usage::

    python experiments/aggregation_size.py [--quick] [--only CASES] [--json FILE] [--fig FILE]
    python experiments/aggregation_size.py --from-json FILE [--fig FILE]   # figures only

Cases (each job is ``mrinav.aggregation.size_run(config, seed)`` or
``thermal_run(config, seed)``, a pure function of (config, seed), so the job list ports to
``mrinav sweep`` as a grid):

- ``kinetic``: 200 spheres at random, area fraction φ = 0.05–0.2, field 3 T, no flow, 300
  magnetic times: the growth of the mean size with time and φ (fit ⟨N⟩ ∝ t^z, collapse
  in t·φ^β);
- ``shear``: the same in simple shear at Mn = 0.03–1 (field along the gradient axis y,
  in the shear plane), φ = 0.1 and 0.2, run to a strain of 20 (at most 400 t_mag): the
  plateau over strains 8–20 against Mn (fit ⟨N⟩ ∝ Mn^-α where the plateau is flat);
- ``parallel``: shear with the field along the flow (x);
- ``vdw``: shear with the van der Waals attraction of the simulator's composite_50 beads;
- ``collapse``: Mn = 0.3 reached with 4× the viscosity, a 10× radius, or an unsaturated
  field (0.1 T, linear moments);
- ``thermal``: Brownian aggregation in 3-D at Γ = 2–14, φ0 = 0.01 (and 0.03), against
  the aggregation parameter N* = √(φ0 e^(Γ−1)) of Andreu, Camacho & Faraudo (2011).

Writes ``experiments/aggregation_size.json`` and ``docs/figures/aggregation_size.png``,
``docs/figures/aggregation_thermal.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mrinav import aggregation as ag  # noqa: E402
from mrinav import laws  # noqa: E402

N = 200
STRAIN_WINDOW = (8.0, 20.0)


def _shear_cfg(mn, phi, **extra):
    t = min(400.0, STRAIN_WINDOW[1] / mn)
    times = list(np.linspace(STRAIN_WINDOW[0] / mn, STRAIN_WINDOW[1] / mn, 5))
    return {"count": N, "phi": phi, "mason": mn, "t_tmag": t, "frames": 10,
            "extra_times": times, **extra}


def jobs(quick: bool, only: set | None) -> list[tuple[str, str, dict, int]]:
    out = []
    seeds = (1,) if quick else (1, 2)
    phis = (0.1, 0.2) if quick else (0.05, 0.1, 0.15, 0.2)
    for phi in phis:
        for s in seeds:
            out.append(("size", "kinetic", {"count": N, "phi": phi, "mason": 0.0, "t_tmag": 300.0,
                                            "frames": 14}, s))
    mns = (0.05, 0.1, 0.3, 1.0) if quick else (0.03, 0.05, 0.07, 0.1, 0.15, 0.2, 0.3, 0.5, 0.7, 1.0)
    for phi in ((0.2,) if quick else (0.1, 0.2)):
        for mn in mns:
            for s in seeds:
                out.append(("size", "shear", _shear_cfg(mn, phi), s))
    for mn in (0.1, 0.3, 1.0):
        out.append(("size", "parallel", _shear_cfg(mn, 0.2, field_axis=(1.0, 0.0, 0.0)), 1))
    for mn in ((0.3, 1.0) if quick else (0.1, 0.3, 1.0, 3.0)):
        out.append(("size", "vdw", _shear_cfg(mn, 0.2, vdw=True), 1))
    for label, extra in (("viscosity x4", {"viscosity": 14e-3}), ("radius 1 um", {"radius": 1e-6}),
                         ("B = 0.1 T (linear moments)", {"B": 0.1, "magnetization": "linear"})):
        out.append(("size", "collapse", _shear_cfg(0.3, 0.2, label=label, **extra), 1))
    gammas = (2.0, 6.0, 10.0) if quick else (2.0, 4.0, 6.0, 8.0, 10.0, 14.0)
    for g in gammas:
        out.append(("thermal", "thermal", {"count": 120, "phi": 0.01, "Gamma": g, "t_tauD": 40.0,
                                           "frames": 10, "brownian_step": 0.07, "tol": 0.1,
                                           "max_overlap": 0.05, "extra_tols": [0.05, 0.2]}, 1))
    if not quick:
        for g in (4.0, 8.0):
            out.append(("thermal", "thermal", {"count": 120, "phi": 0.03, "Gamma": g, "t_tauD": 40.0,
                                               "frames": 10, "brownian_step": 0.07, "tol": 0.1,
                                               "max_overlap": 0.05, "extra_tols": [0.05, 0.2]}, 1))
    if only:
        out = [j for j in out if j[1] in only]
    return out


def _cost(job):
    kind, case, c, s = job
    if kind == "thermal":
        return 40 * 400 * 1.5
    w = c["t_tmag"] * 44 * (5.5 if c.get("vdw") else 1)
    return w


def run_job(job):
    kind, case, c, seed = job
    t0 = time.process_time()
    cfg = {k: v for k, v in c.items() if k != "label"}
    try:
        r = ag.size_run(cfg, seed) if kind == "size" else ag.thermal_run(cfg, seed)
    except Exception as err:  # a guard refusal is a result too (and must cross the pool)
        print(f"  {case} {c.get('mason', c.get('Gamma'))} phi={c['phi']} seed={seed}: "
              f"{type(err).__name__}: {err}", file=sys.stderr, flush=True)
        return {"case": case, "label": c.get("label"), "config": c, "seed": seed,
                "error": f"{type(err).__name__}: {err}", "cpu_s": time.process_time() - t0}
    r["case"] = case
    r["label"] = c.get("label")
    r["cpu_s"] = time.process_time() - t0
    print(f"  {case} {c.get('mason', c.get('Gamma'))} phi={c['phi']} seed={seed}: "
          f"n_mean(end)={r['stats'][-1]['n_mean']:.2f} ({r['cpu_s']:.1f} s cpu)",
          file=sys.stderr, flush=True)
    return r


def sweep_spec(job) -> dict:
    """One job as a task of the sweep engine's ``aggregation`` kind."""
    kind, case, c, seed = job
    spec = {k: (list(v) if isinstance(v, tuple) else v) for k, v in c.items()}
    return {"study": kind, "case": case, "seed": seed, **spec}


def run_through_sweep(js, out_dir, workers: int, scheduler: str | None) -> list[dict]:
    """The jobs on the sweep engine (``mrinav.sweep.run_tasks``): the same results as
    :func:`run_job` (a task's wall time in one single-threaded worker stands for ``cpu_s``)."""
    from mrinav.sweep import run_tasks

    rows = run_tasks("aggregation", [sweep_spec(j) for j in js], out_dir, jobs=workers, scheduler=scheduler,
                     progress=True)
    out = []
    for job, row in zip(js, rows):
        kind, case, c, seed = job
        if row["status"] != "ok":
            out.append({"case": case, "label": c.get("label"), "config": c, "seed": seed,
                        "error": row.get("error"), "cpu_s": row["provenance"]["wall_s"]})
            continue
        r = dict(row["result"])
        r.setdefault("label", c.get("label"))
        r["cpu_s"] = row["provenance"]["wall_s"]
        out.append(r)
    return out


MEASURES = ("n_mean", "chain_mean", "weight_mean")


def plateau(r: dict) -> dict:
    """Mean of each measure over the frames with strain in the window, and the local
    growth exponent d ln ⟨N⟩ / d ln t over it (flat: |slope| < 0.15)."""
    st = np.array(r["strain"])
    sel = (st >= STRAIN_WINDOW[0] * 0.999) & (st <= STRAIN_WINDOW[1] * 1.001)
    if sel.sum() < 2:
        return {}
    t = np.array(r["t"])[sel]
    out = {}
    for m in MEASURES:
        v = np.array([r["stats"][i][m] for i in np.flatnonzero(sel)])
        out[m] = float(v.mean())
        out[m + "_sd"] = float(v.std())
    v = np.array([r["stats"][i]["n_mean"] for i in np.flatnonzero(sel)])
    out["slope"] = float(np.polyfit(np.log(t), np.log(v), 1)[0])
    out["flat"] = abs(out["slope"]) < 0.15
    hist: dict[int, int] = {}
    for i in np.flatnonzero(sel):
        for k, c in r["hist"][i].items():
            hist[int(k)] = hist.get(int(k), 0) + c
    out["hist"] = {str(k): v for k, v in sorted(hist.items())}
    return out


def analyse(results: list[dict]) -> dict:
    an: dict = {"kinetic": {}, "shear": {}, "fits": {}}
    # kinetic regime (no flow): ⟨N⟩ − 1 = A (t φ^β)^z, t in t_mag (all start at ⟨N⟩ = 1);
    # per φ (fit of ⟨N⟩ − 1 against t) and jointly (bootstrap over all frames of all runs)
    kin = [r for r in results if r["case"] == "kinetic"]
    rows = []
    for phi in sorted({r["config"]["phi"] for r in kin}):
        rs = [r for r in kin if r["config"]["phi"] == phi]
        t = np.array(rs[0]["t"])
        v = np.mean([[s["n_mean"] for s in r["stats"]] for r in rs], axis=0)
        sel = (t >= 1.0) & (v > 1.0)
        f = ag.fit_power_law(t[sel], v[sel] - 1.0)
        an["kinetic"][f"{phi:g}"] = {"t": t.tolist(), "n_mean": v.tolist(), "fit_excess": f}
        for r in rs:
            for ti, st in zip(r["t"], r["stats"]):
                if ti >= 1.0 and st["n_mean"] > 1.0:
                    rows.append((ti, phi, st["n_mean"]))
    if rows:
        a = np.array(rows)
        X = np.column_stack([np.ones(len(a)), np.log(a[:, 0]), np.log(a[:, 1])])
        y = np.log(a[:, 2] - 1.0)
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        rms = float(np.sqrt(np.mean((y - X @ coef) ** 2)))
        rng = np.random.default_rng(0)
        bs = np.array([np.linalg.lstsq(X[i], y[i], rcond=None)[0]
                       for i in (rng.integers(0, len(a), len(a)) for _ in range(2000))])
        beta = bs[:, 2] / bs[:, 1]
        # the dipolar approach time ∝ spacing⁵ ∝ φ^(−5/2) in 2-D: the same law with β fixed
        X5 = np.column_stack([np.ones(len(a)), np.log(a[:, 0] * a[:, 1] ** 2.5)])
        c5, *_ = np.linalg.lstsq(X5, y, rcond=None)
        an["fits"]["kinetic_collapse"] = {
            "law": "n_mean - 1 = A (t phi^beta)^z, t in t_mag, no flow",
            "A": float(np.exp(coef[0])), "z": float(coef[1]),
            "z_ci95": np.percentile(bs[:, 1], [2.5, 97.5]).tolist(),
            "beta": float(coef[2] / coef[1]), "beta_ci95": np.percentile(beta, [2.5, 97.5]).tolist(),
            "A_ci95": np.exp(np.percentile(bs[:, 0], [2.5, 97.5])).tolist(),
            "rms_log": rms, "n": len(a),
            "beta_2.5": {"A": float(np.exp(c5[0])), "z": float(c5[1]),
                         "rms_log": float(np.sqrt(np.mean((y - X5 @ c5) ** 2)))}}
    # shear: plateaus
    for case in ("shear", "parallel", "vdw", "collapse"):
        rs = [r for r in results if r["case"] == case]
        pts = []
        for r in rs:
            p = plateau(r)
            if p:
                pts.append({"mason": r["config"]["mason"], "phi": r["config"]["phi"], "seed": r["seed"],
                            "label": r.get("label"), "rate_per_s": r["rate_per_s"], **p})
        an["shear"][case] = pts
    # per (φ, Mn): the mean over seeds; regime "kinetic" where the size still grows over
    # the window (mean d ln⟨N⟩/d ln t > 0.15), else "shear-limited"
    groups = []
    for phi in sorted({p["phi"] for p in an["shear"].get("shear", [])}):
        for mn in sorted({p["mason"] for p in an["shear"]["shear"] if p["phi"] == phi}):
            ps = [p for p in an["shear"]["shear"] if p["phi"] == phi and p["mason"] == mn]
            g = {"phi": phi, "mason": mn, "seeds": len(ps),
                 "slope": float(np.mean([p["slope"] for p in ps]))}
            for m in MEASURES:
                g[m] = float(np.mean([p[m] for p in ps]))
                g[m + "_seed_spread"] = float(np.ptp([p[m] for p in ps])) if len(ps) > 1 else None
            g["regime"] = "kinetic" if g["slope"] > 0.15 else "shear-limited"
            groups.append(g)
    an["shear_groups"] = groups
    for phi in sorted({g["phi"] for g in groups}):
        sl = [g for g in groups if g["phi"] == phi and g["regime"] == "shear-limited"]
        if len(sl) < 3:
            continue
        for m in MEASURES:
            an["fits"][f"shear_phi{phi:g}_{m}"] = {
                **ag.fit_power_law([g["mason"] for g in sl], [g[m] for g in sl]),
                "mason_range": [min(g["mason"] for g in sl), max(g["mason"] for g in sl)],
                "kinetic": sorted(g["mason"] for g in groups if g["phi"] == phi and g["regime"] == "kinetic"),
                "max_abs_slope": max(abs(g["slope"]) for g in sl)}
    sl = [g for g in groups if g["regime"] == "shear-limited"]
    if len({g["phi"] for g in sl}) >= 2:
        X = np.column_stack([np.ones(len(sl)), np.log([g["mason"] for g in sl]), np.log([g["phi"] for g in sl])])
        y = np.log([g["n_mean"] for g in sl])
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        rng = np.random.default_rng(0)
        bs = np.array([np.linalg.lstsq(X[i], y[i], rcond=None)[0]
                       for i in (rng.integers(0, len(sl), len(sl)) for _ in range(2000))])
        an["fits"]["shear_joint_n_mean"] = {
            "law": "n_mean = A Mn^b phi^c (shear-limited points, both phi)",
            "A": float(np.exp(coef[0])), "b": float(coef[1]), "c": float(coef[2]),
            "b_ci95": np.percentile(bs[:, 1], [2.5, 97.5]).tolist(),
            "c_ci95": np.percentile(bs[:, 2], [2.5, 97.5]).tolist(),
            "A_ci95": np.exp(np.percentile(bs[:, 0], [2.5, 97.5])).tolist(), "n": len(sl)}
    # thermal
    th = [r for r in results if r["case"] == "thermal"]
    an["thermal"] = []
    for r in sorted(th, key=lambda r: (r["config"]["phi"], r["config"]["Gamma"])):
        last = r["stats"][-3:]
        an["thermal"].append({
            "Gamma": r["Gamma_measured"], "phi": r["config"]["phi"], "N_star": r["N_star"],
            "B_T": r["B_T"], "n_mean_end": float(np.mean([s["n_mean"] for s in last])),
            "n_mean_end_tol": {k: float(np.mean([s["n_mean"] for s in v[-3:]])) for k, v in r["stats_tol"].items()},
            "isodesmic": float(laws.isodesmic_mean_size(r["N_star"])),
            "t": r["t"], "n_mean": [s["n_mean"] for s in r["stats"]],
            "slope_end": float(np.polyfit(np.log(r["t"][-4:]), np.log([s["n_mean"] for s in r["stats"][-4:]]), 1)[0])})
    return an


def plot(data: dict, fig_path: Path, thermal_path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mrinav.viz.plotting import atomic_savefig

    an = data["analysis"]
    t_mag = data["t_mag_physical_s"]
    fig, axes = plt.subplots(2, 2, figsize=(12, 9.5))
    # (a) kinetics
    ax = axes[0, 0]
    for i, (phi, k) in enumerate(sorted(an["kinetic"].items(), key=lambda kv: float(kv[0]))):
        t = np.array(k["t"])
        ax.plot(t[1:], np.array(k["n_mean"])[1:], "o-", color=f"C{i}", ms=4, label=f"φ = {phi}, no flow")
        f = k["fit_excess"]
        tt = np.geomspace(1, t.max(), 20)
        ax.plot(tt, 1 + f["A"] * tt ** f["b"], "--", color=f"C{i}", lw=1)
    for r in data["results"]:
        if r["case"] == "shear" and r["config"]["phi"] == 0.2 and r["seed"] == 1 and r["config"]["mason"] in (0.03, 0.1, 0.3, 1.0):
            ax.plot(np.array(r["t"])[1:], [s["n_mean"] for s in r["stats"]][1:], "-", color="k",
                    lw=0.8, alpha=0.3 + 0.7 * r["config"]["mason"])
            ax.annotate(f"Mn {r['config']['mason']:g}", (r["t"][-1], r["stats"][-1]["n_mean"]), fontsize=7)
    cf = an["fits"].get("kinetic_collapse")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("t / t_mag")
    ax.set_ylabel("number-average size ⟨N⟩ (free spheres included)")
    ax.set_title("growth: no flow (colours; dashed: ⟨N⟩ − 1 ∝ t^z per φ)\nand shear at φ = 0.2 (grey, by Mn)",
                 fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    # (b) plateau vs Mn
    ax = axes[0, 1]
    for i, phi in enumerate(sorted({g["phi"] for g in an.get("shear_groups", [])})):
        pts = [g for g in an["shear_groups"] if g["phi"] == phi]
        for m, mk in (("n_mean", "o"), ("weight_mean", "s")):
            x = np.array([p["mason"] for p in pts])
            y = np.array([p[m] for p in pts])
            flat = np.array([p["regime"] == "shear-limited" for p in pts])
            ax.plot(x[flat], y[flat], mk, color=f"C{i}", label=f"φ = {phi:g}, {m}")
            ax.plot(x[~flat], y[~flat], mk, color=f"C{i}", mfc="white")
            f = an["fits"].get(f"shear_phi{phi:g}_{m}")
            if f:
                xx = np.geomspace(*f["mason_range"], 20)
                ax.plot(xx, f["A"] * xx ** f["b"], "-", color=f"C{i}", lw=1)
    for case, mk, col in (("vdw", "^", "C3"), ("parallel", "x", "C4"), ("collapse", "*", "k")):
        pts = an["shear"].get(case, [])
        if pts:
            ax.plot([p["mason"] for p in pts], [p["n_mean"] for p in pts], mk, color=col,
                    label={"vdw": "φ = 0.2, vdW on (Λ = 4.5)", "parallel": "φ = 0.2, field along flow",
                           "collapse": "φ = 0.2, Mn 0.3 via η×4 / a×10 / 0.1 T"}[case])
    bf = data.get("breakup_fit")
    if bf:
        xx = np.geomspace(0.03, 1.0, 20)
        ax.plot(xx, (xx / bf["A"]) ** (1.0 / bf["b"]), ":", color="grey",
                label=f"largest chain that holds (break-up fit, shear)")
    xx = np.geomspace(0.05, 1.0, 10)
    ax.plot(xx, 1.3 * xx ** -0.5, "--", color="grey", lw=0.8, label="slope −1/2")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("Mason number Mn (open: still growing at strain 8–20; mean of 2 seeds)")
    ax.set_ylabel("plateau size over strain 8–20")
    ax.set_title("shear-limited size (field across the flow, in the shear plane)", fontsize=9)
    ax.legend(fontsize=6.5)
    ax.grid(True, which="both", alpha=0.3)
    sec = ax.secondary_xaxis("top", functions=(lambda m: m / t_mag, lambda g: g * t_mag))
    sec.set_xlabel("γ̇ [1/s] for 200 nm composite beads in blood at ≥ 0.2 T", fontsize=8)
    # (c) size distributions at the plateau
    ax = axes[1, 0]
    for i, p in enumerate([p for p in an["shear"].get("shear", []) if p["phi"] == 0.2 and p["seed"] == 1
                           and p["mason"] in (0.05, 0.1, 0.3, 1.0)]):
        h = {int(k): v for k, v in p["hist"].items()}
        s = np.array(sorted(h))
        c = np.array([h[k] for k in s], dtype=float)
        w = s * c / (s * c).sum()
        ax.plot(s, w, "o-", ms=3, label=f"Mn {p['mason']:g}")
    for phi, k in an["kinetic"].items():
        if phi == "0.2":
            r = [r for r in data["results"] if r["case"] == "kinetic" and r["config"]["phi"] == 0.2][0]
            h = {int(q): v for q, v in r["hist"][-1].items()}
            s = np.array(sorted(h))
            c = np.array([h[q] for q in s], dtype=float)
            ax.plot(s, s * c / (s * c).sum(), "k^--", ms=3, label="no flow, 300 t_mag")
    ax.set_yscale("log")
    ax.set_xlabel("cluster size s")
    ax.set_ylabel("fraction of spheres in clusters of size s")
    ax.set_title("size distributions, φ = 0.2 (shear: strain 8–20 pooled)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    # (d) collapse of the no-flow growth in t·φ^β
    ax = axes[1, 1]
    if cf:
        for i, (phi, k) in enumerate(sorted(an["kinetic"].items(), key=lambda kv: float(kv[0]))):
            t = np.array(k["t"])[1:]
            v = np.array(k["n_mean"])[1:]
            ax.plot(t * float(phi) ** cf["beta"], v - 1, "o", color=f"C{i}", ms=4, label=f"φ = {phi}")
        x = np.geomspace(1e-3, 10, 50)
        ax.plot(x, cf["A"] * x ** cf["z"], "k-", lw=1,
                label=f"⟨N⟩ − 1 = {cf['A']:.2f} (t φ^{cf['beta']:.2f})^{cf['z']:.2f}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("t φ^β / t_mag")
        ax.set_ylabel("⟨N⟩ − 1")
        ax.set_title("no flow: growth collapses in t·φ^β (β = %.2f [%.2f, %.2f]; dipolar approach: 5/2)"
                     % (cf["beta"], *cf["beta_ci95"]), fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    atomic_savefig(fig, fig_path)
    plt.close(fig)

    th = an.get("thermal") or []
    if th:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.3))
        ax = axes[0]
        for i, r in enumerate(th):
            ax.plot(r["t"][1:], r["n_mean"][1:], "o-", ms=3, color=f"C{i}",
                    label=f"Γ = {r['Gamma']:.0f}, φ0 = {r['phi']:g}, N* = {r['N_star']:.2g}")
            ax.axhline(r["isodesmic"], color=f"C{i}", ls=":", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylim(0.9, 100)
        ax.set_xlabel("t / τ_D")
        ax.set_ylabel("⟨N⟩ (bond: gap ≤ 0.2 a)")
        ax.set_title("Brownian aggregation (dotted: equilibrium (1 + √(1 + 4N*²))/2)", fontsize=9)
        ax.legend(fontsize=6.5)
        ax.grid(True, which="both", alpha=0.3)
        ax = axes[1]
        ns = np.geomspace(0.05, 200, 100)
        ax.plot(ns, laws.isodesmic_mean_size(ns), "k-", label="isodesmic equilibrium")
        for r in th:
            mk = "o" if r["phi"] == 0.01 else "s"
            ax.plot(r["N_star"], r["n_mean_end"], mk, color="C0" if abs(r["slope_end"]) < 0.1 else "C3",
                    mfc="C0" if abs(r["slope_end"]) < 0.1 else "white")
            lo = min(r["n_mean_end_tol"].values())
            hi = max(r["n_mean_end_tol"].values())
            ax.plot([r["N_star"]] * 2, [lo, hi], "-", color="grey", lw=1)
        ax.axvline(1.0, color="grey", ls="--", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("N* = √(φ0 e^(Γ−1))")
        ax.set_ylabel("⟨N⟩ at 32–40 τ_D")
        ax.set_title("aggregation parameter (o φ0 = 0.01, □ 0.03; open: still growing;\n"
                     "bars: bond tolerance 0.1–0.4 a gap)", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        atomic_savefig(fig, thermal_path)
        plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a small grid")
    ap.add_argument("--only", default=None, help="comma-separated cases")
    ap.add_argument("--json", default=str(ROOT / "experiments" / "aggregation_size.json"))
    ap.add_argument("--fig", default=str(ROOT / "docs" / "figures" / "aggregation_size.png"))
    ap.add_argument("--fig-thermal", default=str(ROOT / "docs" / "figures" / "aggregation_thermal.png"))
    ap.add_argument("--from-json", default=None, help="only redraw the figures from this JSON")
    ap.add_argument("--breakup-json", default=str(ROOT / "experiments" / "aggregation_breakup.json"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sweep", default=None, metavar="DIR",
                    help="run the jobs through the sweep engine (task kind 'aggregation') into DIR: "
                         "resumable, one result folder per job; --workers processes of the local pool")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="with --sweep: a Dask scheduler (tcp://HOST:PORT) instead of the local pool")
    args = ap.parse_args(argv)
    if args.from_json:
        data = json.loads(Path(args.from_json).read_text())
        data["analysis"] = analyse(data["results"])   # fits recomputed from the runs
        if Path(args.json).resolve() == Path(args.from_json).resolve():
            Path(args.json).write_text(json.dumps(data, indent=1))
        plot(data, Path(args.fig), Path(args.fig_thermal))
        report(data)
        return 0
    only = set(args.only.split(",")) if args.only else None
    js = sorted(jobs(args.quick, only), key=_cost, reverse=True)
    t0 = time.time()
    if args.sweep:
        results = run_through_sweep(js, args.sweep, args.workers, args.scheduler)
    else:
        with ProcessPoolExecutor(args.workers) as ex:
            results = list(ex.map(run_job, js))
    errors = [r for r in results if "error" in r]
    results = [r for r in results if "error" not in r]
    phys = ag.scales_of(ag.size_scene({"count": 10, "phi": 0.05}))
    data = {"results": results, "errors": errors, "t_mag_physical_s": phys["t_mag"], "wall_s": time.time() - t0,
            "cpu_s": sum(r["cpu_s"] for r in results + errors), "quick": args.quick,
            "load_average": os.getloadavg()}
    bj = Path(args.breakup_json)
    if bj.exists():
        b = json.loads(bj.read_text())
        data["breakup_fit"] = b.get("analysis", {}).get("fits", {}).get("chain-shear")
    data["analysis"] = analyse(results)
    Path(args.json).write_text(json.dumps(data, indent=1))
    plot(data, Path(args.fig), Path(args.fig_thermal))
    report(data)
    return 0


def report(data: dict) -> None:
    an = data["analysis"]
    for k, f in an["fits"].items():
        print(k, {q: v for q, v in f.items() if q in ("A", "A_ci95", "b", "b_se", "b_ci95", "c", "c_ci95", "z",
                                                      "z_ci95", "beta", "beta_ci95", "mason_range",
                                                      "kinetic", "max_abs_slope", "rms_log", "beta_2.5")})
    for case, pts in an["shear"].items():
        for p in pts:
            print(case, p["phi"], p["mason"], p.get("label") or "", f"n_mean={p['n_mean']:.2f} chain={p['chain_mean']:.2f} "
                  f"w={p['weight_mean']:.2f} slope={p['slope']:.2f}")
    for r in an["thermal"]:
        print("thermal", f"Gamma={r['Gamma']:.1f} phi={r['phi']} N*={r['N_star']:.3g} <N>={r['n_mean_end']:.2f} "
              f"iso={r['isodesmic']:.2f} tol={r['n_mean_end_tol']} slope={r['slope_end']:.2f}")
    for g in an.get("shear_groups", []):
        print("group", g["phi"], g["mason"], g["regime"], f"n_mean={g['n_mean']:.2f} w={g['weight_mean']:.2f} "
              f"slope={g['slope']:.2f} spread={g['n_mean_seed_spread']}")
    print(f"wall {data['wall_s']:.0f} s, cpu {data['cpu_s']:.0f} s")


if __name__ == "__main__":
    raise SystemExit(main())
