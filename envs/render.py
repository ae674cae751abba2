"""Pictures of a navigation episode: the tree, true and estimated paths, the gradient command."""

from __future__ import annotations

import numpy as np


def _figure(figsize=(6.4, 4.8), dpi=80):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def draw_tree(ax, tree, target: int | None = None, route: list[int] | None = None) -> None:
    """Draw the vessel segments (x–y projection, mm) as lumen outlines."""
    route = set(route or [])
    for s in range(tree.n_segments):
        a, b = tree.starts[s, :2] * 1e3, tree.ends[s, :2] * 1e3
        d = tree.directions[s, :2]
        nrm = np.array([-d[1], d[0]])
        nn = np.linalg.norm(nrm)
        nrm = nrm / nn if nn > 0 else np.array([0.0, 1.0])
        r = tree.radii[s] * 1e3
        colour = "tab:green" if s == target else ("0.45" if s in route else "0.7")
        for sgn in (1, -1):
            ax.plot([a[0] + sgn * r * nrm[0], b[0] + sgn * r * nrm[0]],
                    [a[1] + sgn * r * nrm[1], b[1] + sgn * r * nrm[1]], color=colour, lw=1.2)
        ax.plot([a[0], b[0]], [a[1], b[1]], color=colour, lw=0.5, ls=":")
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")


def draw_navigation(scenario, history: list[dict], target: int) -> np.ndarray:
    """One rgb_array frame [H, W, 3] uint8 of the episode so far."""
    fig = _figure()
    ax = fig.add_axes([0.1, 0.12, 0.85, 0.8])
    tree = scenario.tree
    draw_tree(ax, tree, target, tree.route(target))
    if history:
        pos = np.array([h["pos"] for h in history]) * 1e3   # [T, nb, dim]
        est = np.array([h["est"] for h in history]) * 1e3
        for i in range(pos.shape[1]):
            ax.plot(pos[:, i, 0], pos[:, i, 1], color="tab:blue", lw=1.0, label="true" if i == 0 else None)
            ax.plot(est[:, i, 0], est[:, i, 1], color="tab:orange", lw=0.8, ls="--",
                    label="estimate" if i == 0 else None)
            ax.plot(pos[-1, i, 0], pos[-1, i, 1], "o", color="tab:blue", ms=4)
            cov = history[-1]["cov"][i][:2, :2] * 1e6
            w, v = np.linalg.eigh(cov)
            t = np.linspace(0, 2 * np.pi, 40)
            ell = (v @ (np.sqrt(np.maximum(w, 0))[:, None] * 2 * np.array([np.cos(t), np.sin(t)]))).T
            ax.plot(est[-1, i, 0] + ell[:, 0], est[-1, i, 1] + ell[:, 1], color="tab:orange", lw=0.8)
        g = history[-1]["gradient"]
        gmax = scenario.scanner.max_gradient
        span = np.ptp(tree.nodes[:, 0]) * 1e3
        c = pos[-1, 0, :2]
        ax.annotate("", xy=(c[0] + 0.15 * span * g[0] / gmax, c[1] + 0.15 * span * g[1] / gmax), xytext=tuple(c),
                    arrowprops=dict(arrowstyle="->", color="tab:red", lw=1.5))
        ax.set_title(f"{scenario.name}  t = {history[-1]['t']:.2f} s  G = "
                     + ", ".join(f"{x * 1e3:.0f}" for x in g) + " mT/m", fontsize=9)
        ax.legend(loc="upper left", fontsize=7)
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    return img


def episode_figure(scenario, history: list[dict], target: int):
    """A two-panel summary figure: the tree with both paths, and the gradient over time."""
    fig = _figure(figsize=(10, 4.2), dpi=110)
    ax = fig.add_axes([0.06, 0.12, 0.5, 0.8])
    tree = scenario.tree
    draw_tree(ax, tree, target, tree.route(target))
    pos = np.array([h["pos"] for h in history]) * 1e3
    est = np.array([h["est"] for h in history]) * 1e3
    for i in range(pos.shape[1]):
        ax.plot(pos[:, i, 0], pos[:, i, 1], color="tab:blue", lw=1.2, label="true path" if i == 0 else None)
        ax.plot(est[:, i, 0], est[:, i, 1], color="tab:orange", lw=0.9, ls="--",
                label="Kalman estimate" if i == 0 else None)
    ax.plot(pos[0, :, 0], pos[0, :, 1], "o", color="tab:blue", ms=5, mfc="white", label="start")
    ax.plot(pos[-1, :, 0], pos[-1, :, 1], "X", color="tab:blue", ms=7, label=f"end (t = {history[-1]['t']:.2f} s)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"{scenario.name}: target segment {target} (green)", fontsize=9)
    ax2 = fig.add_axes([0.64, 0.12, 0.33, 0.8])
    t = np.array([h["t"] for h in history])
    g = np.array([h["gradient"] for h in history]) * 1e3
    for k in range(g.shape[1]):
        ax2.step(t, g[:, k], where="post", label="xyz"[k])
    ax2.axhline(scenario.scanner.max_gradient * 1e3, color="0.6", ls=":", lw=0.8)
    ax2.axhline(-scenario.scanner.max_gradient * 1e3, color="0.6", ls=":", lw=0.8)
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("gradient plateau [mT/m]")
    ax2.legend(fontsize=8)
    return fig
