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


_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}


class NavigationRenderer:
    """One figure of an episode, drawn once and updated in place frame by frame.

    ``mode="rgb_array"``: an off-screen Agg figure; :meth:`frame` returns [H, W, 3] uint8.
    ``mode="human"``: a pyplot window (created on the first frame, shown without blocking
    with an interactive backend, paused ``1 / fps`` per frame); :meth:`frame` returns None.
    With a non-interactive backend (Agg, headless) the human figure is still drawn in place,
    only not shown. The tree is redrawn only when the target changes; the paths, the
    markers, the covariance ellipses, the gradient arrow and the title are updated.
    """

    def __init__(self, scenario, n_bodies: int, mode: str = "rgb_array", fps: int = 15,
                 figsize=(6.4, 4.8), dpi=80):
        if mode not in ("rgb_array", "human"):
            raise ValueError(f"mode = {mode!r}: allowed 'rgb_array' or 'human'")
        self.scenario, self.n_bodies, self.mode, self.fps = scenario, int(n_bodies), mode, int(fps)
        if mode == "human":
            import matplotlib.pyplot as plt

            self.fig = plt.figure(figsize=figsize, dpi=dpi)
        else:
            self.fig = _figure(figsize, dpi)
        self.ax = self.fig.add_axes([0.1, 0.12, 0.85, 0.8])
        self._target = None
        self._shown = False

    def _build(self, target: int) -> None:
        ax = self.ax
        ax.cla()
        tree = self.scenario.tree
        draw_tree(ax, tree, target, tree.route(target))
        ax.relim()
        ax.autoscale_view()
        ax.set_autoscale_on(False)
        self.true, self.est, self.dot, self.ell = [], [], [], []
        for i in range(self.n_bodies):
            self.true.append(ax.plot([], [], color="tab:blue", lw=1.0, label="true" if i == 0 else None)[0])
            self.est.append(ax.plot([], [], color="tab:orange", lw=0.8, ls="--",
                                    label="estimate" if i == 0 else None)[0])
            self.dot.append(ax.plot([], [], "o", color="tab:blue", ms=4)[0])
            self.ell.append(ax.plot([], [], color="tab:orange", lw=0.8)[0])
        # swarm tasks: body markers sized and coloured by magnetic volume, merges and breaks marked
        self.merge_marks = ax.plot([], [], "+", color="k", ms=7, mew=1.5, label="merge")[0]
        self.break_marks = ax.plot([], [], "x", color="tab:red", ms=7, mew=1.5, label="break")[0]
        self.arrow = ax.annotate("", xy=(0.0, 0.0), xytext=(0.0, 0.0),
                                 arrowprops=dict(arrowstyle="->", color="tab:red", lw=1.5))
        self.title = ax.set_title("", fontsize=9)
        ax.legend(loc="upper left", fontsize=7)
        self._target = target

    def update(self, history: list[dict], target: int) -> None:
        """Set the artists to the episode so far (``history``: the env's snapshots)."""
        if target != self._target:
            self._build(target)
        if not history:
            return
        sc = self.scenario
        pos, est = _paths(history)                           # [T, nb, dim] mm
        t = np.linspace(0, 2 * np.pi, 40)
        circle = 2 * np.array([np.cos(t), np.sin(t)])
        for i in range(pos.shape[1]):
            self.true[i].set_data(pos[:, i, 0], pos[:, i, 1])
            self.est[i].set_data(est[:, i, 0], est[:, i, 1])
            self.dot[i].set_data([pos[-1, i, 0]], [pos[-1, i, 1]])
            w, v = np.linalg.eigh(history[-1]["cov"][i][:2, :2] * 1e6)
            ell = (v @ (np.sqrt(np.maximum(w, 0))[:, None] * circle)).T
            self.ell[i].set_data(est[-1, i, 0] + ell[:, 0], est[-1, i, 1] + ell[:, 1])
        swarm = "units" in history[-1]
        if swarm:
            self._update_swarm(history, pos)
        g = history[-1]["gradient"]
        gmax = sc.scanner.max_gradient
        span = np.ptp(sc.tree.nodes[:, 0]) * 1e3
        c = np.nanmean(pos[-1, :, :2], axis=0) if swarm else pos[-1, 0, :2]
        self.arrow.xy = (c[0] + 0.15 * span * g[0] / gmax, c[1] + 0.15 * span * g[1] / gmax)
        self.arrow.set_position((c[0], c[1]))
        self.title.set_text(f"{sc.name}  t = {history[-1]['t']:.2f} s  G = "
                            + ", ".join(f"{x * 1e3:.0f}" for x in g) + " mT/m"
                            + (f"  bodies {int((history[-1]['units'] > 0).sum())}, +merge ×break" if swarm else ""))

    def _update_swarm(self, history: list[dict], pos: np.ndarray) -> None:
        """Body markers: area ∝ magnetic volume, colour by the body's share of the dose
        (viridis, 1 unit → 0, all → 1); dead slots hidden; merges (+) and breaks (×) where
        they happened."""
        from matplotlib import cm

        h = history[-1]
        n_units = max(int(history[0]["units"].sum()), 1)
        for i in range(pos.shape[1]):
            k = int(h["units"][i])
            if k == 0:
                self.dot[i].set_data([], [])
                self.ell[i].set_data([], [])
                continue
            self.dot[i].set_markersize(4.0 * np.sqrt(k))
            self.dot[i].set_color(cm.viridis((k - 1) / max(n_units - 1, 1)))
        merges, breaks = [], []
        for hh in history:
            ev = hh.get("events")
            if ev is None:
                continue
            for i in np.flatnonzero(ev == 1):
                merges.append(hh["pos"][i, :2] * 1e3)
            for i in np.flatnonzero(ev == 2):
                breaks.append(hh["pos"][i, :2] * 1e3)
        m = np.array(merges).reshape(-1, 2)
        b = np.array(breaks).reshape(-1, 2)
        self.merge_marks.set_data(m[:, 0], m[:, 1])
        self.break_marks.set_data(b[:, 0], b[:, 1])

    def frame(self, history: list[dict], target: int):
        """Update and draw; the [H, W, 3] uint8 image (``rgb_array``) or None (``human``)."""
        self.update(history, target)
        if self.mode == "human":
            import matplotlib
            import matplotlib.pyplot as plt

            interactive = matplotlib.get_backend().lower() not in _NON_INTERACTIVE
            if interactive and not self._shown:
                plt.show(block=False)
                self._shown = True
            self.fig.canvas.draw_idle() if interactive else self.fig.canvas.draw()
            if interactive:
                self.fig.canvas.flush_events()
                plt.pause(1.0 / max(self.fps, 1))
            return None
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        if self.mode == "human":
            import matplotlib.pyplot as plt

            plt.close(self.fig)
        self.fig = None


def _paths(history: list[dict]):
    """True and estimated paths [T, nb, dim] in mm; a swarm's slots are NaN while dead
    (merged into another body), so that each body's path ends where it merged."""
    pos = np.array([h["pos"] for h in history]) * 1e3
    est = np.array([h["est"] for h in history]) * 1e3
    if history and "units" in history[0]:
        dead = np.array([h["units"] == 0 for h in history])[..., None]
        pos, est = np.where(dead, np.nan, pos), np.where(dead, np.nan, est)
    return pos, est


def draw_navigation(scenario, history: list[dict], target: int) -> np.ndarray:
    """One rgb_array frame [H, W, 3] uint8 of the episode so far (a new figure each call;
    the environments keep one :class:`NavigationRenderer` instead)."""
    n = len(history[0]["pos"]) if history else len(scenario.bodies)
    r = NavigationRenderer(scenario, n, "rgb_array")
    return r.frame(history, target)


def episode_figure(scenario, history: list[dict], target: int):
    """A two-panel summary figure: the tree with both paths, and the gradient over time."""
    fig = _figure(figsize=(10, 4.2), dpi=110)
    ax = fig.add_axes([0.06, 0.12, 0.5, 0.8])
    tree = scenario.tree
    draw_tree(ax, tree, target, tree.route(target))
    pos, est = _paths(history)
    for i in range(pos.shape[1]):
        ax.plot(pos[:, i, 0], pos[:, i, 1], color="tab:blue", lw=1.2, label="true path" if i == 0 else None)
        ax.plot(est[:, i, 0], est[:, i, 1], color="tab:orange", lw=0.9, ls="--",
                label="Kalman estimate" if i == 0 else None)
    ax.plot(pos[0, :, 0], pos[0, :, 1], "o", color="tab:blue", ms=5, mfc="white", label="start")
    if "units" in history[-1]:
        _swarm_marks(ax, history, pos)
    else:
        ax.plot(pos[-1, :, 0], pos[-1, :, 1], "X", color="tab:blue", ms=7,
                label=f"end (t = {history[-1]['t']:.2f} s)")
    ax.legend(loc="upper left", fontsize=8)
    title = f"{scenario.name}: target segment {target} (green)"
    if "units" in history[-1]:
        title += (f"; {sum(int((h['events'] == 1).sum()) for h in history if 'events' in h)} merge events, "
                  f"{sum(int((h['events'] == 2).sum()) for h in history if 'events' in h) // 2} breaks")
    ax.set_title(title, fontsize=9)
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


def _swarm_marks(ax, history: list[dict], pos: np.ndarray) -> None:
    """Swarm episode: end markers sized (area ∝ magnetic volume) and coloured by the body's
    share of the dose, merges (+) and breaks (×) where they happened, and a colour bar."""
    from matplotlib import cm
    from matplotlib.colors import Normalize

    n_units = max(int(history[0]["units"].sum()), 1)
    units = history[-1]["units"]
    live = units > 0
    k = units[live]
    sc = ax.scatter(pos[-1, live, 0], pos[-1, live, 1], s=25.0 * k, c=k / n_units, cmap="viridis",
                    norm=Normalize(0.0, 1.0), edgecolors="k", linewidths=0.5, zorder=5,
                    label=f"bodies at t = {history[-1]['t']:.2f} s (area ∝ magnetic volume)")
    merges = [h["pos"][i, :2] * 1e3 for h in history if "events" in h for i in np.flatnonzero(h["events"] == 1)]
    breaks = [h["pos"][i, :2] * 1e3 for h in history if "events" in h for i in np.flatnonzero(h["events"] == 2)]
    if merges:
        m = np.array(merges)
        ax.plot(m[:, 0], m[:, 1], "+", color="k", ms=8, mew=1.5, label="merge", zorder=6)
    if breaks:
        b = np.array(breaks)
        ax.plot(b[:, 0], b[:, 1], "x", color="tab:red", ms=8, mew=1.5, label="break", zorder=6)
    cax = ax.inset_axes([0.04, 0.08, 0.36, 0.035])
    cb = ax.figure.colorbar(sc, cax=cax, orientation="horizontal")
    cb.set_label("body's share of the dose", fontsize=7)
    cb.ax.tick_params(labelsize=6)
