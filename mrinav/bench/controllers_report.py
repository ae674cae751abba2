"""Tables and figures of a controller-benchmark report (:func:`mrinav.bench.controllers.benchmark`):
the Markdown results and robustness tables, the success, decision-time and robustness plots,
and the files written next to the JSON."""

from __future__ import annotations

from pathlib import Path

import numpy as np

def _fmt(v, scale=1.0, digits=3):
    return "–" if v is None else f"{v * scale:.{digits}g}"


def markdown_table(report: dict) -> str:
    """The results as a Markdown table (privileged rows marked †)."""
    feas = {s["name"]: s for s in report["scenarios"]}
    lines = ["| scenario (travel/R) | controller | success | rate [95 % CI] | time to target s (median) | "
             "gradient RMS mT/m | derated % | tracking error RMS mm | decision ms median / p99 | solver failures |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    trains = False
    for r in report["results"]:
        if r.get("condition", "nominal") != "nominal":
            continue
        f = feas.get(r["scenario"], {})
        name = short_name(r["controller"]) + (" †" if r.get("privileged") else "")
        lo, hi = r["success_ci"]
        nb = int(f.get("boluses", 1) or 1)
        trains |= nb > 1
        label = f"{r['scenario']} ({_fmt(f.get('feasibility_ratio'))}" + (f"; {r['trains']} trains × {nb})" if nb > 1 else ")")
        lines.append(
            f"| {label} | {name} | {r['successes']}/{r['episodes']} | "
            f"{r['success_rate']:.2f} [{lo:.2f}, {hi:.2f}] | {_fmt(r['time_to_target_s'])} | "
            f"{_fmt(r['gradient_rms_T_per_m'], 1e3)} | {100 * r['derated_fraction']:.1f} | "
            f"{_fmt(r['tracking_error_rms_m'], 1e3)} | {r['decision_ms_median']:.3f} / {r['decision_ms_p99']:.3f} | "
            f"{r['solver_failures']} |")
    lines.append("")
    lines.append("† fed the privileged observation (true position; oracle_plan also the whole plant state): a reference, "
                 "not a controller. "
                 "travel/R: lateral travel over the parent's transit relative to the lumen radius "
                 "(docs/physics.md §4); < 1: the rung cannot be won from every start."
                 + (" trains × K: each seed a train of K boluses from one seeded reset, coil heat carried over; "
                    "success counts boluses." if trains else ""))
    skipped = report.get("skipped") or []
    if skipped:
        lines.append("")
        lines.append("Not run (the controller does not apply to the rung): "
                     + "; ".join(f"{k['controller']} on {k['scenario']}" for k in skipped) + ".")
    return "\n".join(lines) + "\n"


def short_name(controller: str) -> str:
    """A table label: ``rl:`` paths shortened to their file or directory name."""
    if controller.startswith("rl:"):
        from pathlib import PurePath

        p = PurePath(controller[3:])
        if p.stem == "best_policy" and p.parent.name:
            return "rl:" + p.parent.name
        if p.stem == "policy" and p.parent.name:
            return "rl:" + p.parent.name + "/final"
        return "rl:" + p.stem
    return controller


def robustness_table(report: dict) -> str:
    """Success per rung × controller (rows) and mismatch condition (columns): rate and, for
    the perturbed conditions, the paired change in successes against nominal on the same
    seeds (``−lost/+gained``)."""
    rows = report.get("robustness") or []
    if not rows:
        return ""
    conds = report["protocol"]["conditions"]
    head = "| scenario | controller | " + " | ".join(conds) + " |"
    lines = [head, "|---|---|" + "---|" * len(conds)]
    keys = list(dict.fromkeys((r["scenario"], r["controller"]) for r in rows))
    cell = {(r["scenario"], r["controller"], r["condition"]): r for r in rows}
    for s, c in keys:
        out = []
        for k in conds:
            r = cell.get((s, c, k))
            if r is None:
                out.append("–")
                continue
            txt = f"{r['success_rate']:.2f}"
            if k != "nominal" and r["paired"]:
                txt += f" (−{r['lost']}/+{r['gained']})"
            out.append(txt)
        priv = " †" if any(r["privileged"] for r in rows if r["controller"] == c) else ""
        lines.append(f"| {s} | {short_name(c)}{priv} | " + " | ".join(out) + " |")
    per = "; ".join(f"{s} {next(r['episodes'] for r in rows if r['scenario'] == s)}"
                    for s in dict.fromkeys(r["scenario"] for r in rows))
    lines.append("")
    lines.append(f"Success rate per condition (episodes per cell: {per}; the same seeds in every column); "
                 "(−lost/+gained): episodes won at nominal and lost under the condition / lost at nominal and won. "
                 "Conditions: " + "; ".join(f"{k}: {report['protocol']['condition_text'][k]}" for k in conds if k != "nominal")
                 + ". Controllers built from the nominal scenario (policies trained on it).")
    return "\n".join(lines) + "\n"


def _series_style(j: int, n: int) -> dict:
    """Colour and marker of series ``j`` of ``n``: distinct colours for up to 20 series
    (tab10, then tab20), a second marker shape beyond 10."""
    import matplotlib

    cmap = matplotlib.colormaps["tab10" if n <= 10 else "tab20"]
    return {"color": cmap(j % cmap.N), "fmt": "o" if j < 10 else "s"}


def _success_bars(ax, rows: list, ctrls: list, groups: list, match, **style) -> None:
    """One error-bar series per controller of ``ctrls`` on ``ax``: at x position ``i`` (group
    ``groups[i]``, the bars of a group side by side) the success rate of the first row ``r``
    of ``rows`` with ``match(r, controller, group)``, with its Wilson 95 % interval; a
    controller privileged in any row of ``rows`` is labelled with a dagger."""
    width = 0.8 / max(len(ctrls), 1)
    for j, c in enumerate(ctrls):
        xs, ys, lo, hi = [], [], [], []
        for i, g in enumerate(groups):
            r = next((r for r in rows if match(r, c, g)), None)
            if r is None:
                continue
            xs.append(i - 0.4 + width * (j + 0.5))
            ys.append(r["success_rate"])
            lo.append(r["success_rate"] - r["success_ci"][0])
            hi.append(r["success_ci"][1] - r["success_rate"])
        priv = any(r["privileged"] for r in rows if r["controller"] == c)
        ax.errorbar(xs, ys, yerr=[lo, hi], label=short_name(c) + (" †" if priv else ""),
                    **style, **_series_style(j, len(ctrls)))


def plot_success(report: dict, path) -> None:
    """Success rate with Wilson 95 % intervals per rung and controller."""
    from mrinav.viz.plotting import atomic_savefig, new_figure

    scn = [s["name"] for s in report["scenarios"]]
    ctrls = list(dict.fromkeys(r["controller"] for r in report["results"]))
    fig, ax = new_figure(figsize=(1.6 + 1.5 * len(scn), 4.0))
    _success_bars(ax, report["results"], ctrls, scn,
                  lambda r, c, s: r["scenario"] == s and r["controller"] == c
                  and r.get("condition", "nominal") == "nominal", capsize=3)
    ax.set_xticks(range(len(scn)))
    ax.set_xticklabels([f"{s['name']}\n(travel/R {s['feasibility_ratio']:.2g})" for s in report["scenarios"]],
                       fontsize=8)
    ax.set_ylim(-0.05, 1.05)
    ax.set_ylabel("success rate (Wilson 95 % CI)")
    n = report["protocol"]["episodes"]
    ax.set_title(f"Navigate-v0 controllers, {n} paired episodes per cell", fontsize=10)
    ax.axhline(0.5, color="0.8", lw=0.8, zorder=0)
    ax.legend(fontsize=7, ncol=min(len(ctrls), 4), loc="lower left")
    fig.tight_layout()
    atomic_savefig(fig, path)


def plot_decision_times(times: dict, path) -> None:
    """Distribution of the ``act`` wall time per controller (all rungs pooled), log scale."""
    from mrinav.viz.plotting import atomic_savefig, new_figure

    ctrls = list(dict.fromkeys(c for _, c in times))
    data = [np.maximum(np.concatenate([np.asarray(v) for (s, c), v in times.items() if c == name] or [[np.nan]]),
                       1e-4) for name in ctrls]
    fig, ax = new_figure(figsize=(1.5 + 1.1 * len(ctrls), 3.8))
    ax.boxplot(data, whis=(1, 99), showfliers=False)
    ax.set_xticks(range(1, len(ctrls) + 1))
    ax.set_xticklabels([short_name(c) for c in ctrls], fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("act() wall time per cycle [ms]")
    ax.set_title("decision time (box: quartiles, whiskers: 1st–99th percentile)", fontsize=9)
    fig.tight_layout()
    atomic_savefig(fig, path)


def plot_robustness(report: dict, path) -> None:
    """Success (Wilson 95 %) per mismatch condition, one panel per rung, one series per controller."""
    from matplotlib.figure import Figure

    from mrinav.viz.plotting import atomic_savefig

    rows = report.get("robustness") or []
    scn = list(dict.fromkeys(r["scenario"] for r in rows))
    conds = report["protocol"]["conditions"]
    fig = Figure(figsize=(1.5 + 0.75 * len(conds), 3.2 * len(scn)))
    axes = fig.subplots(len(scn), 1, squeeze=False)[:, 0]
    for ax, s in zip(axes, scn):
        ctrls = list(dict.fromkeys(r["controller"] for r in rows if r["scenario"] == s))
        _success_bars(ax, rows, ctrls, conds,
                      lambda r, c, k, s=s: (r["scenario"], r["controller"], r["condition"]) == (s, c, k),
                      ms=3, capsize=2)
        ax.set_xticks(range(len(conds)))
        ax.set_xticklabels(conds, fontsize=8)
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel("success (Wilson 95 %)")
        ax.set_title(f"{s}: mismatch conditions, paired seeds", fontsize=9)
        ax.legend(fontsize=7, ncol=min(len(ctrls), 5), loc="lower left")
    fig.tight_layout()
    atomic_savefig(fig, path)


def output_paths(json_path) -> dict:
    """The files written next to the JSON: ``{"json", "markdown", "success_plot", "decision_plot",
    "robustness_plot"}`` (the last only with mismatch conditions)."""
    p = Path(json_path)
    stem = p.with_suffix("")
    return {"json": p, "markdown": stem.with_suffix(".md"), "success_plot": Path(f"{stem}_success.png"),
            "decision_plot": Path(f"{stem}_decision_ms.png"), "robustness_plot": Path(f"{stem}_robustness.png")}


__all__ = ["markdown_table", "robustness_table", "short_name", "plot_success", "plot_decision_times",
           "plot_robustness", "output_paths"]
