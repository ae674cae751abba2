"""The NMPC's state estimate from the observation (:class:`NMPCEstimator`).

The observation (read through :class:`mrinav.envs.ObservationLayout`) gives the tracker's
estimate in its segment; the estimator places it on the vessel map (descriptor match and
continuity), learns the route from the route-oriented divider fields, recovers the
tracker's filtered position of ``L + 1`` cycles ago (its linear model is known) and the
commands to predict through, and estimates the flow's cardiac phase from the observed axial
progress. A mixin of :class:`mrinav.controllers.nmpc.NMPC`.
"""

from __future__ import annotations

import math

import numpy as np

from mrinav import laws

from .base import route_child

#: The phases φ [rad] the cardiac-phase estimate searches (:meth:`NMPCEstimator.phase`).
_PHASE_GRID = np.linspace(0.0, 2.0 * math.pi, 256, endpoint=False)


class NMPCEstimator:
    """Observation → the OCP's start (position, route, past commands, uncertainty)."""

    def _place(self, o):
        """The estimate's segment (descriptor match, continuity with the last estimate) and
        world position [m]."""
        f, ta = self.fields, self.ta
        dirn = o[f["direction"][0]]
        rr = o[f["radius"][0]][0] * self.r0
        ll = o[f["length"][0]][0] * self.l0
        score = (np.abs(ta.dirs - dirn).sum(axis=1) + np.abs(ta.radii - rr) / self.r0
                 + np.abs(ta.lens - ll) / self.l0)
        cand = np.flatnonzero(score <= score.min() + 1e-4)
        ax, lat = o[f["axial"][0]][0], o[f["lateral"][0]]
        recon = {int(c): ta.starts[c] + ax * ta.lens[c] * ta.dirs[c] + lat * ta.radii[c]
                 for c in cand}
        if len(cand) == 1 or self.prev_pos is None:
            sg = int(cand[0])
        else:
            sg = min(recon, key=lambda c: float(np.linalg.norm(recon[c] - self.prev_pos)))
        return sg, recon[sg]

    def _place_true(self, o, near):
        """The true segment and position from the privileged fields: the segment whose
        reconstruction of the true point lies nearest ``near`` (the last true position)."""
        f, ta = self.fields, self.ta
        ax, lat = o[f["true_axial"][0]][0], o[f["true_lateral"][0]]
        pts = ta.starts + (ax * ta.lens)[:, None] * ta.dirs + lat[None, :] * ta.radii[:, None]
        c = int(np.argmin(np.linalg.norm(pts - near, axis=1)))
        return c, pts[c], bool(o[f["true_on_route"][0]][0] > 0.5)

    def _learn_route(self, o, sg):
        """Route memory from the route-oriented divider fields of the estimate's segment."""
        f, ta = self.fields, self.ta
        if o[f["on_route"][0]][0] < 0.5:
            return
        c1 = route_child(ta.children, ta.dirs, sg, o[f["divider_normal"][0]])
        if c1 is None:
            return
        self.route_next[sg] = c1
        if "next2_divider_normal" in f:
            c2 = route_child(ta.children, ta.dirs, c1, o[f["next2_divider_normal"][0]])
            if c2 is not None:
                self.route_next[c1] = c2

    def _flow_velocity(self, seg, pos):
        """Mean-flow velocity [m/s] at ``pos`` in ``seg`` (the model's initial velocity)."""
        ta, a_h = self.ta, self.model.hydrodynamic_radius
        R, vbar, dr = ta.radii[seg], ta.vmean[seg], ta.dirs[seg]
        rel = pos - ta.starts[seg]
        xi = min(float(np.linalg.norm(rel - (rel @ dr) * dr)) / R, 1.0)
        lam = a_h / R
        if self._pipe:
            u = laws.poiseuille_pipe_speed(xi, 0.0, vbar, 2.0) + self._faxen * laws.faxen_correction_pipe(vbar, lam)
        else:
            u = laws.poiseuille_channel_speed(xi, vbar, 2.0) + self._faxen * laws.faxen_correction_channel(vbar, lam)
        return float(u) * dr

    def _filtered(self, o, pos_est):
        """The tracker's filtered position of cycle ``m = n − L − 1`` recovered from the
        estimate (``n`` the current cycle): ``x̂_{m|m} = x̂ − (L + 1) T v̂ − μ Σ u_j``
        (the tracker's straight-line prediction undone, ``u_j`` the impulses it was fed).
        Returns the cycle of the last filtered position that had a measurement and the
        list kept in :attr:`post`, or None before the first measurement arrived."""
        n, L, T = self.k, self.latency, self.tr
        m = n - L - 1
        if m < 0:
            return None
        v = o[self.fields["velocity"][0]] * self.v0
        p = pos_est - (L + 1) * T * v - self.mobility * np.sum(self.impulses[m:n], axis=0)
        measured = True
        if m - 1 in self.post:          # a lost image: the filter only predicted
            pp, vp, _ = self.post[m - 1]
            pred = pp + T * vp + self.mobility * self.impulses[m - 1]
            measured = bool(np.max(np.abs(p - pred)) > 1e-7 * self.r0 + 1e-9)
        self.post[m] = (p, v, measured)
        best = m
        for j in range(m, m - self.settings.max_dropouts - 1, -1):
            if j in self.post and self.post[j][2]:
                best = j
                break
        return best

    def _segment_of(self, pos, sg):
        """The segment of ``pos`` on the way to the estimate's segment ``sg`` (walk up while
        behind a segment's start)."""
        ta = self.ta
        while True:
            s_ax = (pos - ta.starts[sg]) @ ta.dirs[sg]
            par = int(ta.parent[sg])
            if s_ax >= 0.0 or par < 0:
                break
            sg = par
        s_ax = (pos - ta.starts[sg]) @ ta.dirs[sg]
        if s_ax > ta.lens[sg] and sg in self.route_next:
            sg = self.route_next[sg]
        return sg

    def observe(self, obs):
        """Parse an observation into the OCP's start: a dict with the route segments (the
        first one the start's), the start position [m] and velocity, the past commands to
        predict through (``past``: list of (cycle, plateau / G_max)), and the lateral
        uncertainty [m]; ``None`` when no divider on the route lies ahead (idle)."""
        s, f, ta = self.settings, self.fields, self.ta
        o = np.asarray(obs, dtype=float)
        sg, pos = self._place(o)
        self.prev_pos = pos
        self._learn_route(o, sg)
        past = []
        scale = 1.0
        if s.oracle:
            near = self.prev_true if self.prev_true is not None else pos
            sg, pos, onr = self._place_true(o, near)
            self.prev_true = pos
            if self._true_prev is not None and self._true_prev[0] == self.k - 1:
                self._phase_sample(self.k - 1, self._true_prev[1], pos, self._true_prev[2])
            self._true_prev = (self.k, pos, sg)
            sigma = 0.0
            if not onr:
                return None
        else:
            onr = o[f["on_route"][0]][0] > 0.5
            sigma = self.noise_std
            m = self._filtered(o, pos) if s.latency_model else None
            if m is None:        # no measurement yet (or no latency model): the filter's spread;
                # with a hot coil no margin at all (a push for the worst start costs heat in
                # every bolus; the first image comes L + 1 cycles later)
                sigma = max(sigma, s.blind_sigma * float(np.max(o[f["position_std"][0]])) * ta.radii[sg])
                n = np.abs(o[f["divider_normal"][0]])
                hot = self.hotness(s.blind_hot_from)
                scale = 1.0 - float(hot @ n / max(n.sum(), 1e-12))   # the axes that push across
                if not onr:
                    return None
            else:
                mm = self.k - self.latency - 1           # the newest filtered position
                if self.post[mm][2] and mm - 1 in self.post and self.post[mm - 1][2]:
                    p_prev = self.post[mm - 1][0]
                    self._phase_sample(mm - 1, p_prev, self.post[mm][0], self._segment_of(p_prev, sg))
                pos = self.post[m][0]
                past = [(j, self.sent[j]) for j in range(m, self.k)]
                sg = self._segment_of(pos, sg)
                if sg not in self.route_next:      # the start is in a segment without a known divider
                    return None
        route = self._route_ahead(sg)
        if route is None:
            return None
        return {"route": route, "pos": pos, "past": past, "sigma": sigma, "margin_scale": scale}

    def _route_ahead(self, sg: int):
        """The OCP's route from segment ``sg``: at most ``n_slots`` segments along the learnt
        route; ``None`` when no divider lies ahead (fewer than two segments)."""
        route = [sg]
        while len(route) < self.settings.n_slots and route[-1] in self.route_next:
            route.append(self.route_next[route[-1]])
        return route if len(route) >= 2 else None

    def pulse_model(self) -> tuple[float, float]:
        """(amplitude A, time offset φ/(2π f) [s]) of the model's pulsatile factor
        ``1 + A sin(2π f (t + offset))`` on the controller's clock (cycles since reset × TR)."""
        s, A = self.settings, self.amplitude
        if s.pulsatile == "mean" or A == 0.0:
            return 0.0, 0.0
        if s.pulsatile == "clock":
            return A, 0.0
        ph = self.phase()
        if ph is None:
            return 0.0, 0.0
        return A, ph / (2.0 * math.pi * self.frequency)

    def phase(self) -> float | None:
        """The cardiac phase φ [rad] on the controller's clock, or None (too few samples).

        Each observed cycle gives the ratio ``r`` of the body's axial progress to the one
        the mean flow at its lateral position would give (plus the command's own axial
        part); the pulsatile factor averaged over the cycle is ``r``. ``φ`` minimises
        ``Σ (r − 1 − A sin(ω t + φ))²`` (``ω = 2π f``, ``t`` the cycle's mid time, A the
        nominal amplitude) on a grid of 256 phases (two samples resolve the ambiguity of one)."""
        data = self._phase_data
        if len(data) < self.settings.phase_samples:
            return None
        if self._phase_cache[0] == len(data):
            return self._phase_cache[1]
        t = np.array([d[0] for d in data])
        r = np.array([d[1] for d in data]) - 1.0
        w = 2.0 * math.pi * self.frequency
        grid = _PHASE_GRID
        cost = ((r[None, :] - self.amplitude * np.sin(w * t[None, :] + grid[:, None])) ** 2).sum(axis=1)
        ph = float(grid[int(np.argmin(cost))])
        self._phase_cache = (len(data), ph)
        return ph

    def _phase_sample(self, cycle: int, p0, p1, seg: int) -> None:
        """Record the axial progress ratio of ``cycle`` (position ``p0`` at its start in
        ``seg``, ``p1`` at its end)."""
        ta = self.ta
        dr, L, R = ta.dirs[seg], ta.lens[seg], ta.radii[seg]
        s0, s1 = (p0 - ta.starts[seg]) @ dr, (p1 - ta.starts[seg]) @ dr
        if not (0.0 <= s0 and s1 <= L):      # crossed a junction or the inlet: skip
            return
        expect = float(self._flow_velocity(seg, p0) @ dr) * self.tr
        if len(self.impulses) > cycle:       # the command's own axial push (nominal mobility)
            expect += self.mobility * float(self.impulses[cycle] @ dr)
        if expect > 1e-12:
            self._phase_data.append(((cycle + 0.5) * self.tr, (s1 - s0) / expect))


__all__ = ["NMPCEstimator"]
