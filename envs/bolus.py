"""Run a bolus through a scenario: N independent bodies, flow-weighted entry positions, one
common gradient command, the fraction reaching each outlet (``mrinav bench bolus``).

The bodies move with the scenario's own physics — the environments' compiled step
(:class:`mrinav.envs._core.NavigateCore`, the v0 or v1 motion of ``scenario.physics``) with
one body per environment, so bodies do not interact (a dilute bolus). They enter at
``scenario.start_axial`` with lateral offsets drawn from the flow-weighted density of
:func:`mrinav.nav.bolus.inlet_offsets`. The scanner plays one command for all of them (a
bolus is steered open-loop: one gradient waveform acts on every body), held for every cycle
and given in T/m per axis; it is saturated, ramped and derated by the scanner exactly as an
environment's action. A body's outcome is the leaf it leaves the tree through (the outlet
event of the motion), or −1 if it is still in the tree after ``max_cycles``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

from mrinav.config import ConfigError
from mrinav.nav import bolus as nav_bolus

#: Bodies per compiled batch (the core's environments).
CHUNK = 256


@dataclass(frozen=True)
class BolusResult:
    """Outcome of :func:`run_bolus`.

    ``outcome [n]`` leaf segment left through (−1: still in the tree), ``exit_time [n]`` s
    (NaN: none), ``offsets [n, dim − 1]`` entry offsets (fraction of the free radius),
    ``fractions`` (:func:`mrinav.nav.bolus.outlet_fractions`), ``flow_split`` (share of the
    inlet flow per leaf), ``cycles`` run, ``gradient`` [T/m] commanded."""

    outcome: np.ndarray
    exit_time: np.ndarray
    offsets: np.ndarray
    fractions: dict
    flow_split: dict
    cycles: int
    gradient: np.ndarray


def command(scn, gradient) -> np.ndarray:
    """The action (fraction of the scanner's per-axis limit) of a gradient [T/m] per axis;
    one line naming the axis and the allowed range if it exceeds the limit."""
    d = scn.tree.dim
    g = np.zeros(d) if gradient is None else np.asarray(gradient, dtype=float).reshape(-1)
    if g.shape != (d,) or not np.all(np.isfinite(g)):
        raise ConfigError(f"gradient = {np.asarray(gradient).tolist()!r}: allowed {d} finite values [T/m], one per axis")
    gmax = float(scn.scanner.max_gradient)
    for k, v in enumerate(g):
        if abs(v) > gmax * (1.0 + 1e-12):
            raise ConfigError(f"gradient[{k}] = {v:g} T/m: allowed range [-{gmax:g}, {gmax:g}] T/m "
                              f"(the scanner {scn.scanner.name!r})")
    return np.clip(g / gmax, -1.0, 1.0)


def run_bolus(scn, n: int, *, gradient=None, seed: int = 0, max_cycles: int | None = None,
              progress: bool = False, confidence: float = 0.95) -> BolusResult:
    """Inject ``n`` bodies of ``scn.bodies[0]`` into ``scn`` and run them to the outlets.

    ``gradient`` [T/m] per axis (None: zero), held every cycle; ``seed`` sets the entry
    positions and the environments' keys (the same seed gives the same result);
    ``max_cycles`` (default the scenario's ``max_episode_steps``) MRI cycles at most.
    """
    from tqdm import tqdm

    from .navigate import _lateral_basis, core_params
    from .scenarios import apply_overrides
    from ._core import NavigateCore

    if not isinstance(n, (int, np.integer)) or not 1 <= n <= 1_000_000:
        raise ConfigError(f"n = {n!r}: allowed an integer in [1, 1000000]")
    if not 0 <= int(seed) < 2**63:
        raise ConfigError(f"seed = {seed!r}: allowed an integer in [0, 2^63)")
    if scn.swarm is not None:
        raise ConfigError(f"scenario {scn.name!r}: a bolus runs independent bodies; swarm scenarios merge them")
    limit = int(max_cycles or scn.max_episode_steps)
    if not 1 <= limit <= 10**7:
        raise ConfigError(f"max_cycles = {max_cycles!r}: allowed an integer in [1, 1e7]")
    act = command(scn, gradient)
    one = apply_overrides(scn, n_bodies=1) if len(scn.bodies) != 1 else scn
    body = one.bodies[0]
    rng = np.random.default_rng(int(seed))
    offsets = nav_bolus.inlet_offsets(one.tree, int(n), rng, body.hydrodynamic_radius)
    keys = rng.integers(0, 2**63 - 1, size=int(n), dtype=np.int64).astype(np.uint64)
    params = core_params(one)
    tree = one.tree
    root = tree.root
    start, direction = tree.starts[root], tree.directions[root]
    basis = _lateral_basis(direction)
    free = max(float(tree.radii[root]) - body.hydrodynamic_radius, 0.0)
    outcome = -np.ones(int(n), dtype=np.int64)
    exit_time = np.full(int(n), np.nan)
    cycles = 0
    bar = tqdm(total=int(n), desc=f"bolus {scn.name}", unit="body", disable=not (progress and sys.stderr.isatty()))
    for lo in range(0, int(n), CHUNK):
        hi = min(int(n), lo + CHUNK)
        m = hi - lo
        core = NavigateCore(params, m, False, 0)
        core.keys[...] = keys[lo:hi]
        core.episode[...] = np.uint64(0)
        mask = np.ones(m, dtype=np.bool_)
        core.reset(mask)
        x0 = start + one.start_axial * direction
        pos = np.repeat(x0[None], m, axis=0)
        for j, e in enumerate(basis):
            pos = pos + (offsets[lo:hi, j] * free)[:, None] * e[None]
        core.pos[:, 0] = pos
        core.observe(mask)
        actions = np.repeat(act[None], m, axis=0)
        done = np.zeros(m, dtype=bool)
        for c in range(limit):
            core.step(actions)
            new = (core.status[:, 0] != 0) & ~done
            if new.any():
                exit_time[lo:hi][new] = core.time[new]
                outcome[lo:hi][new] = core.seg[new, 0]
                done |= new
            if done.all():
                cycles = max(cycles, c + 1)
                break
        else:
            cycles = limit
        bar.update(m)
    bar.close()
    from mrinav.nav.bolus import flow_split, outlet_fractions

    return BolusResult(outcome=outcome, exit_time=exit_time, offsets=offsets,
                       fractions=outlet_fractions(outcome, tree.leaves, confidence), flow_split=flow_split(tree, one.flow),
                       cycles=int(cycles), gradient=act * float(scn.scanner.max_gradient))
