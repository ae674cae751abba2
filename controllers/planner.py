"""``oracle_plan``: a planning reference that rolls out the true plant (privileged).

What it sees. Each cycle, before it acts, a read-only copy of the environment's whole
plant state (:meth:`mrinav.envs.navigate.NavigateEnv.plant_view`, handed over by the
benchmark loop :mod:`mrinav.bench.rollout` to controllers with :attr:`PlanningOracle.plant_access`):
the body's true position, velocity and segment, the simulated time (hence the flow's
cardiac phase), the coil-heating state, the target leaf, the cycle counter, the episode's
body (its mobility, on a rung that draws it) and the kernel records of the plant (vessel map,
flow, scanner, body, integrator). What it does not see: the future tracking noise and
dropouts — its rollouts draw their measurements from a hash key of its own
(from the controller's seed, independent of the environment's); they do not matter to the
plant, whose motion is deterministic given the state and the commands, so the rollouts
predict the plant exactly (:attr:`stats` counts the cycles where the plant moved otherwise
than the rollout of the command played, ``prediction_mismatches``; 0 expected).

How it plans. A candidate is a command sequence over the rest of the episode (at most
``horizon`` cycles), piecewise constant over blocks of ``block`` cycles, each command in
the scanner's playable set (:class:`mrinav.controllers.base.CommandLimits`). Candidates are
scored by stepping a copy of the plant state with the project's own compiled step
(:class:`mrinav.envs._core.NavigateCore` on the environment's kernel records, one row per
candidate): arrival at the target leaf scores ``1 − t/T`` (earlier is better), a wrong
branch ``−2 + progress/route length + min(z, 0)`` with ``z`` the body's side of the divider
it missed in units of that segment's radius, an undecided rollout ``progress/route length −
1``. The search is a cross-entropy method (Rubinstein 1999; de Boer et al. 2005) over the
blocks' commands: the first population holds the previous plan shifted by one cycle, the
zero command, a full push toward the target side of each divider on the route, and
switching sequences (full push toward the target side of divider j from a random cycle on),
the rest Gaussian around the previous plan; then ``iterations`` rounds refit mean and
standard deviation to the ``elites`` best and resample (the best candidate so far kept).
A plan whose rollout from the current true state reaches the target is kept and played
on without a search (the plant being deterministic, it stays a winning plan); the search
runs only while no winning plan is known, and stops at the first population that holds one.
An episode's searches step at most ``budget`` rollout cycles (then the best plan found is
played on), which bounds its cost on rungs nobody wins.

It is a reference, not a controller: no scanner has the plant state. Its losses say that
no sequence of the searched family won from where the search started; they are not a proof
of infeasibility (the family is piecewise constant and the search is sampled).
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from mrinav.config import ConfigError, Record
from mrinav.envs._core import NavigateCore

from .base import Controller, NotApplicable, register_controller


class PlannerSettings(Record):
    """Settings of ``oracle_plan`` (:class:`PlanningOracle`)."""

    horizon: int = Field(40, ge=1, le=1000)
    """Longest plan [cycles] (capped by the cycles left in the episode)."""
    block: int = Field(2, ge=1, le=100)
    """Cycles per piecewise-constant block of a candidate [cycles]."""
    population: int = Field(96, ge=4, le=4096)
    """Candidates per cross-entropy round [-]."""
    elites: int = Field(6, ge=1, le=1024)
    """Best candidates the next round's distribution is fitted to [-]."""
    iterations: int = Field(8, ge=1, le=100)
    """Cross-entropy rounds per cycle while no winning plan is known [-]."""
    switching: float = Field(0.5, ge=0.0, le=1.0)
    """Share of the first round's population drawn as switching sequences [-]."""
    std: float = Field(0.6, gt=0.0, le=2.0)
    """Initial standard deviation of a block's command / the command amplitude [-]."""
    std_min: float = Field(0.05, gt=0.0, le=2.0)
    """Floor of the refitted standard deviation / the command amplitude [-]."""
    budget: int = Field(200_000, ge=1)
    """Largest number of rollout cycles (candidates × cycles stepped) an episode's searches
    may use [-]; once spent, the best plan found is played on without a search (counted in
    ``stats["budget_exhausted"]``). A verification of the kept plan is not counted."""


class PlanningOracle(Controller):
    """Receding-horizon planner on the true plant (see the module docstring): a reference
    row (†), fed the privileged observation and, through :meth:`bind_plant`, the plant
    state; not the future measurement noise."""

    name = "oracle_plan"
    privileged = True
    #: the benchmark loop hands such a controller the plant (:meth:`bind_plant`)
    plant_access = True
    Settings = PlannerSettings

    def check_scenario(self, scenario) -> None:
        super().check_scenario(scenario)
        if len(scenario.bodies) != 1 or getattr(scenario, "swarm", None) is not None:
            raise NotApplicable(f"controller {self.name!r} plans for one body (scenario {scenario.name!r} has "
                                f"{len(scenario.bodies)})")

    def build(self) -> None:
        s = self.settings
        if s.elites >= s.population:
            raise ConfigError(f"elites = {s.elites}: allowed 1 to population - 1 = {s.population - 1}")
        self.plant = None
        self._cores: dict = {}
        self._rng = np.random.default_rng(0)
        self._key = np.uint64(0)
        self.plan = None

    # -- the plant ------------------------------------------------------------------------
    def bind_plant(self, view) -> None:
        """Use ``view`` (:class:`mrinav.envs.navigate.PlantView`) as the plant of this episode."""
        self.plant = view

    def _core(self, rows: int):
        """A core of ``rows`` environments on the plant's kernel records (built once per records)."""
        p = self.plant.params
        key = (id(p), rows)
        c = self._cores.get(key)
        if c is None or c[0] is not p:
            rt, ti = self.plant.target_mode
            c = (p, NavigateCore(p, rows, rt, ti, ladder=self.plant.ladder))
            self._cores[key] = c
        return c[1]

    # -- episode --------------------------------------------------------------------------
    def on_reset(self, seed) -> None:
        self._rng = np.random.default_rng(seed)
        self._key = np.uint64(self._rng.integers(1, 2 ** 63))
        self.plan = None
        self._expect = None
        self.stats = {"solver_failures": 0, "searches": 0, "rollouts": 0, "prediction_mismatches": 0,
                      "winning_plan_cycle": None, "best": None, "first_best": None,
                      "search_cycles": 0, "budget_exhausted": False}
        self._stepped = 0

    # -- rollouts -------------------------------------------------------------------------
    def _limit(self, u):
        """Commands limited as :meth:`CommandLimits.apply` does (float32, |a_i| ≤ amplitude)."""
        amp = self.limits.amplitude
        a = np.minimum(np.maximum(np.where(np.isfinite(u), u, 0.0), -amp), amp).astype(np.float32)
        over = np.abs(a.astype(np.float64)) > amp
        a[over] = np.nextafter(a[over], np.float32(0.0))
        return a

    def _rollout(self, st, U, route):
        """Scores [K] and whether each candidate wins, for command sequences ``U`` [K, P, dim]
        (limited) from the plant state ``st`` (a :meth:`PlantView.state` copy)."""
        K, P, _ = U.shape
        core = self._core(K)
        for name, arr in core.state_arrays().items():
            arr[...] = st[name]
        core.keys[...] = self._key          # the rollouts' own measurement draws
        p = core.p
        ti = int(st["target_idx"][0])
        decided_at = np.full(K, -1)
        outcome = np.zeros(K, dtype=np.int64)
        pos_at = np.zeros((K, p.dim))
        seg_at = np.zeros(K, dtype=np.int64)
        prog_at = np.zeros(K)
        for j in range(P):
            core.step(U[:, j])
            self._stepped += K
            new = (decided_at < 0) & (core.decided[:, 0] != 0)
            if new.any():
                decided_at[new] = j
                outcome[new] = core.decided[new, 0]
                pos_at[new] = core.pos[new, 0]
                seg_at[new] = core.seg[new, 0]
                prog_at[new] = core.progress[new, 0]
            if (decided_at >= 0).all():
                break
        self.stats["rollouts"] += K
        und = decided_at < 0
        prog_at[und] = core.progress[und, 0]
        L = float(p.route.route_len[ti])
        score = prog_at / L - 1.0
        win = outcome == 1
        score[win] = 1.0 - decided_at[win] / max(P, 1)
        lost = np.flatnonzero(outcome == -1)
        ta = p.tree
        zs = np.full(K, np.nan)
        for r in lost:
            z = -1.0
            par = int(ta.parent[seg_at[r]])
            if par >= 0 and par in route:
                ch = int(p.route.route_next[ti, par])
                n = ta.div_n[par]
                if ch >= 0 and np.any(n != 0.0):
                    sgn = 1.0 if float(ta.dirs[ch] @ n) > 0.0 else -1.0
                    z = sgn * (float((pos_at[r] - ta.starts[par]) @ n) - float(ta.div_c[par])) / float(ta.radii[par])
            zs[r] = z
            score[r] = -2.0 + prog_at[r] / L + min(z, 0.0)
        #: the last population's outcomes (1 arrived, −1 lost, 0 undecided), the cycle of
        #: the decision (−1: none), the segment then and the side z of a missed divider [R]
        self.detail = {"outcome": outcome, "cycle": decided_at, "segment": seg_at, "z": zs}
        return score, win, core

    # -- candidates -----------------------------------------------------------------------
    def _route(self, st):
        p = self.plant.params
        leaf = int(p.route.leaves[int(st["target_idx"][0])])
        return self.knowledge.tree.route(leaf)

    def _pushes(self, route):
        """Full pushes toward the target side of each divider on the route [J, dim], and the
        same pushes braked (turned half against the segment's flow) [J, dim]."""
        ta = self.plant.params.tree
        amp = self.limits.amplitude
        out, braked = [], []
        for seg, nxt in zip(route[:-1], route[1:]):
            n = ta.div_n[seg]
            if not np.any(n != 0.0):
                continue
            v = (1.0 if float(ta.dirs[nxt] @ n) > 0.0 else -1.0) * n
            w = v / max(float(np.linalg.norm(v)), 1e-12) - ta.dirs[seg]
            out.append(amp * v / max(float(np.max(np.abs(v))), 1e-12))
            braked.append(amp * w / max(float(np.max(np.abs(w))), 1e-12))
        d = self.knowledge.dim
        return np.array(out).reshape(-1, d), np.array(braked).reshape(-1, d)

    def _expand(self, B, P):
        """Blocks [K, nb, dim] -> per-cycle commands [K, P, dim] (limited)."""
        return self._limit(np.repeat(B, self.settings.block, axis=1)[:, :P])

    def _first_population(self, nb, pushes, mean):
        s, d, rng = self.settings, self.knowledge.dim, self._rng
        amp = self.limits.amplitude
        K = s.population
        pushes, braked = pushes
        fixed = [np.zeros((nb, d))] + [np.repeat(v[None], nb, axis=0) for v in (*pushes, *braked)]
        if mean is not None:
            fixed.insert(0, mean)
        fixed = fixed[:K]
        n_sw = min(int(round(s.switching * K)), K - len(fixed)) if len(pushes) else 0
        sw = np.zeros((n_sw, nb, d))
        for r in range(n_sw):
            cut = np.sort(rng.integers(0, nb + 1, size=len(pushes)))
            cut[0] = 0
            for j in range(len(pushes)):
                v = braked[j] if rng.uniform() < 0.5 else pushes[j]
                sw[r, cut[j]:] = v * rng.uniform(0.5, 1.0)
        n_g = K - len(fixed) - n_sw
        centre = mean if mean is not None else (np.repeat(pushes[:1], nb, axis=0) if len(pushes) else np.zeros((nb, d)))
        g = centre[None] + s.std * amp * rng.standard_normal((n_g, nb, d))
        return np.concatenate([np.array(fixed).reshape(-1, nb, d), sw, g])[:K]

    # -- the decision ---------------------------------------------------------------------
    def command(self, observation):
        if self.plant is None:
            raise RuntimeError("oracle_plan needs the plant: run it through mrinav.bench.rollout (run_episode, "
                               "mrinav bench controllers), which calls bind_plant(env.plant_view())")
        s, d = self.settings, self.knowledge.dim
        st = self.plant.state()
        if self._expect is not None and not (np.array_equal(self._expect[0], st["pos"][0, 0])
                                             and self._expect[1] == st["seg"][0, 0]):
            self.stats["prediction_mismatches"] += 1
        k = int(st["k"][0])
        P = max(1, min(s.horizon, int(self.plant.max_steps) - k))
        nb = -(-P // s.block)
        route = self._route(st)
        mean = None
        if self.plan is not None:       # the previous plan shifted by one cycle
            prev = self.plan[1:]
            if len(prev) == 0:
                prev = self.plan[-1:]
            prev = np.concatenate([prev, np.repeat(prev[-1:], P - len(prev), axis=0)])[:P] if len(prev) < P else prev[:P]
            sc, win, _ = self._rollout(st, prev[None], route)
            if win[0]:
                return self._play(prev, st)
            mean = prev[::s.block][:nb]
        if self.stats["search_cycles"] >= s.budget and mean is not None:
            self.stats["budget_exhausted"] = True
            return self._play(prev, st)
        self.stats["searches"] += 1
        pushes = self._pushes(route)
        B = self._first_population(nb, pushes, mean)
        best_u, best_s = None, -np.inf
        amp = self.limits.amplitude
        for it in range(s.iterations):
            U = self._expand(B, P)
            self._stepped = 0
            sc, win, _ = self._rollout(st, U, route)
            self.stats["search_cycles"] += self._stepped
            i = int(np.argmax(sc))
            if sc[i] > best_s:
                best_s, best_u = float(sc[i]), U[i].copy()
                dt = self.detail
                self.stats["best"] = {"cycle": k, "score": best_s, "outcome": int(dt["outcome"][i]),
                                      "decided_cycle": int(k + dt["cycle"][i]) if dt["cycle"][i] >= 0 else None,
                                      "segment": int(dt["segment"][i]),
                                      "z_missed_R": None if np.isnan(dt["z"][i]) else float(dt["z"][i])}
            if win.any() or it == s.iterations - 1 or self.stats["search_cycles"] >= s.budget:
                break
            el = B[np.argsort(sc)[::-1][:s.elites]]
            mu, sd = el.mean(axis=0), np.maximum(el.std(axis=0), s.std_min * amp)
            fresh = mu[None] + sd[None] * self._rng.standard_normal((s.population - s.elites, nb, d))
            B = np.concatenate([el, fresh])
        if self.stats["searches"] == 1:
            self.stats["first_best"] = dict(self.stats["best"])
        if best_s > 0.0 and self.stats["winning_plan_cycle"] is None:
            self.stats["winning_plan_cycle"] = k
        return self._play(best_u, st)

    def _play(self, plan, st):
        """Keep ``plan`` and remember where its first command takes the plant."""
        self.plan = plan
        _, _, core = self._rollout(st, plan[:1][None], [])
        self._expect = (core.pos[0, 0].copy(), core.seg[0, 0].copy())
        return plan[0].astype(np.float64)

    def design(self) -> dict:
        return {"sees": "the plant state (privileged), not the future measurement noise"}


register_controller("oracle_plan", PlanningOracle, replace=True)

__all__ = ["PlanningOracle", "PlannerSettings"]
